//! The prediction of a site: the model run from its latest reading after every
//! site write, stored with the alert states it leads to, and served as stored.

use bytes::Bytes;
use chrono::{DateTime, FixedOffset, TimeDelta};

use super::alerts::silenced_for;
use super::cache::{Lookup, Polled};
use super::compute::ModelRuns;
use super::forecast::{RecordUpTo, score_shifts};
use super::{Service, ServiceError, ServiceResult, load};
use caisson_domain::actor::Actor;
use caisson_domain::alert::{
    AlertKind, Dug, Latest, Level, Lookback, Surveyed, Transition, after_prediction, remind_after,
    stuck_window_us,
};
use caisson_domain::audit::{Action, AuditEntry};
use caisson_domain::forecast::{
    ForecastSource, Issued, Observed, RECORD_BAND_SHIFTS, ScoredShift, TREND_SHIFTS, Trend,
    record_band, trend_simulation,
};
use caisson_domain::history::Derived;
use caisson_domain::prediction::{PlanSource, Prediction, default_plan};
use caisson_domain::reading::{Entry, NewReading, Reading, ReadingRef, VolumeLedger};
use caisson_domain::site::{Site, SiteId};
use caisson_domain::time::Clock;
use caisson_model::advice::{Advice, advise_shift};
use caisson_model::band::{Band, FitUncertainty, band};
use caisson_model::request::default_interval;
use caisson_model::validate::validate_plan;
use caisson_model::{
    Assessment, Plan, SimulationRequest, SimulationResponse, State, assess, simulate_until,
};
use caisson_store::{Reads, Writes};

/// A prediction computed for a site write, with the alert transitions it calls
/// for, to be stored in the write's transaction.
pub(super) struct Predicted {
    site: Site,
    /// The reading its state is taken from.
    latest: ReadingRef,
    site_revision: i64,
    computed_at: DateTime<FixedOffset>,
    plan_source: PlanSource,
    forecast_source: ForecastSource,
    /// The record of forecasts is brought up to the new latest reading.
    record: Option<RecordUpTo>,
    run: ModelRun,
    transitions: Vec<Transition>,
    remind_after: Option<TimeDelta>,
}

/// What the model makes of a state and a plan.
struct ModelRun {
    request: SimulationRequest,
    simulation: SimulationResponse,
    current: Assessment,
    advice: Option<Advice>,
    band: Option<Band>,
}

/// What a prediction is run with besides the site's stored state: a plan (else
/// the default plan from the readings), readings checked but not stored yet (in
/// the order they will be stored), and the fit its band is from (else the site's
/// latest back-analysis).
#[derive(Default)]
pub(super) struct RunInputs<'a> {
    pub plan: Option<Plan>,
    pub pending: &'a [&'a NewReading],
    pub fit: Option<FitUncertainty>,
}

/// Runs the model from the site's latest reading, `with` what it says; `None`
/// without readings.
pub(super) async fn predict(
    runs: &ModelRuns,
    clock: &dyn Clock,
    conn: &mut dyn Reads,
    site: &Site,
    with: RunInputs<'_>,
) -> ServiceResult<Option<Predicted>> {
    match model_input(conn, site, with).await? {
        Some(input) => Ok(Some(input.run(runs, clock).await?)),
        None => Ok(None),
    }
}

impl Service {
    /// `predict` in this service's model pool, its time read on its clock.
    pub(super) async fn predict(
        &self,
        conn: &mut dyn Reads,
        site: &Site,
        with: RunInputs<'_>,
    ) -> ServiceResult<Option<Predicted>> {
        predict(&self.model_runs, &*self.clock, conn, site, with).await
    }
}

/// The model's request from the site's latest state, and what its alerts are
/// judged against.
pub(super) struct ModelInput {
    site: Site,
    /// The reading the state is of, and when it was taken.
    latest: (ReadingRef, DateTime<FixedOffset>),
    plan_source: PlanSource,
    forecast_source: ForecastSource,
    record: Option<RecordUpTo>,
    request: SimulationRequest,
    /// The depth and tilt carried on, for a forecast from the depth trend.
    trend: Option<Trend>,
    fit: Option<FitUncertainty>,
    /// The latest scored shifts, newest first, for a trend's band.
    scored: Vec<ScoredShift>,
    open: Vec<(AlertKind, Level)>,
    lookback: Lookback,
}

/// What [`predict`] reads before the model runs: the queries, without the CPU
/// work, so that a write can read them in a rehearsal and run the model after it
/// (see `void_reading`).
pub(super) async fn model_input(
    conn: &mut dyn Reads,
    site: &Site,
    with: RunInputs<'_>,
) -> ServiceResult<Option<ModelInput>> {
    let RunInputs { plan, pending, fit } = with;
    let fit = match fit {
        Some(fit) => Some(fit),
        None => conn
            .latest_calibration(&site.id)
            .await?
            .map(|f| f.uncertainty),
    };
    let stored = conn.latest_reading(&site.id).await?;
    let Some(latest) = stored
        .iter()
        .map(Reading::entry)
        .chain(pending.iter().map(|p| p.pending()))
        .max_by_key(Entry::position)
    else {
        return Ok(None);
    };
    // A new latest reading passes the shifts that ended since the one before it,
    // shifts counted from the first reading (read now, with the model's input).
    let record = match (latest.reading, stored.as_ref()) {
        (ReadingRef::Pending, Some(before)) => {
            let stored_first = conn.extent(&site.id, 1).await?.1.map(|(first, _)| first);
            let pending_first = pending.iter().map(|p| p.taken_at.timestamp_micros()).min();
            Some(RecordUpTo {
                first_us: stored_first.into_iter().chain(pending_first).min(),
                after_us: before.taken_at.timestamp_micros(),
                to_us: latest.taken_at.timestamp_micros(),
            })
        }
        _ => None,
    };
    let (state, plan, plan_source, trend) = match plan {
        Some(plan) => {
            let [state] = states_at(conn, site, [latest], pending).await?;
            (state, plan, PlanSource::Override, None)
        }
        None => {
            let lookback = TimeDelta::milliseconds((site.config.plan_lookback_h * 3.6e6) as i64);
            let since = latest.taken_at - lookback;
            // Volumes within the lookback: the model digs the default plan. Else the
            // trend, of the longer record it reads.
            let with_volumes = observed(conn, site, since, pending)
                .await?
                .iter()
                .any(|o| o.has_volumes);
            let trend = match with_volumes {
                true => None,
                false => {
                    let reach_h = TREND_SHIFTS * site.config.shift_hours;
                    let from = latest.taken_at - TimeDelta::milliseconds((reach_h * 3.6e6) as i64);
                    let recent = observed(conn, site, from, pending).await?;
                    Some(Trend::of(&recent, site.config.shift_hours))
                }
            };
            let stored_first = conn.first_reading_since(&site.id, since).await?;
            let first = stored_first
                .iter()
                .map(Reading::entry)
                .chain(
                    pending
                        .iter()
                        .filter(|p| p.taken_at >= since)
                        .map(|p| p.pending()),
                )
                .min_by_key(Entry::position)
                .unwrap_or(latest);
            let [state, earlier] = states_at(conn, site, [latest, first], pending).await?;
            let span_h = (latest.taken_at - first.taken_at).as_seconds_f64() / 3600.0;
            let plan = default_plan(&site.config, span_h, &earlier, &state);
            (state, plan, PlanSource::Default, trend)
        }
    };
    let forecast_source = match (plan_source, &trend) {
        (PlanSource::Override, _) => ForecastSource::Plan,
        (PlanSource::Default, Some(_)) => ForecastSource::DepthTrend,
        (PlanSource::Default, None) => ForecastSource::Volumes,
    };
    // The fit's band runs the model's plan, which a trend does not follow: a trend's
    // band is from the site's record of them.
    let (fit, scored) = match trend {
        Some(_) => {
            let scored = conn
                .scored_shifts(&site.id, Some(RECORD_BAND_SHIFTS as u32))
                .await?;
            (None, scored)
        }
        None => (fit, Vec::new()),
    };
    let open = conn.open_alert_levels(&site.id).await?;
    let lookback = lookback(conn, site, &latest, pending).await?;
    Ok(Some(ModelInput {
        site: site.clone(),
        latest: (latest.reading, latest.taken_at),
        plan_source,
        forecast_source,
        record,
        request: SimulationRequest {
            site: site.config.clone(),
            state,
            plan,
            output_interval_min: default_interval(),
        },
        trend,
        fit,
        scored,
        open,
        lookback,
    }))
}

/// The counted readings taken from `from` on, with `pending` counted as stored,
/// oldest first.
async fn observed(
    conn: &mut dyn Reads,
    site: &Site,
    from: DateTime<FixedOffset>,
    pending: &[&NewReading],
) -> ServiceResult<Vec<Observed>> {
    let mut recent = conn
        .observed_since(&site.id, from.timestamp_micros())
        .await?;
    let pending = pending
        .iter()
        .filter(|p| p.taken_at >= from)
        .map(|p| Observed {
            taken_at_us: p.taken_at.timestamp_micros(),
            depth_m: p.depth_m,
            tilt_ns_deg: p.tilt_ns_deg,
            tilt_ew_deg: p.tilt_ew_deg,
            has_volumes: !p.chambers.is_empty(),
        });
    recent.extend(pending);
    // Stable: a pending reading taken with a stored one comes after it, as stored.
    recent.sort_by_key(|o| o.taken_at_us);
    Ok(recent)
}

/// What the rates and `stuck` read of the history before `latest`, for the kinds
/// the site has on: one reading, and the readings of `stuck`'s window.
async fn lookback(
    conn: &mut dyn Reads,
    site: &Site,
    latest: &Entry<'_>,
    pending: &[&NewReading],
) -> ServiceResult<Lookback> {
    let alerts = &site.config.alerts;
    let latest_us = latest.taken_at.timestamp_micros();
    let mut lookback = Lookback::default();
    if alerts.sinking_rate_m_per_day.is_some() || alerts.tilt_rate_mm_per_day.is_some() {
        let until_us = latest_us - (alerts.rate_window_h * 3.6e9) as i64;
        let stored = conn.last_before(&site.id, until_us + 1).await?;
        let from = stored
            .iter()
            .map(Reading::entry)
            .chain(
                pending
                    .iter()
                    .map(|p| p.pending())
                    .filter(|p| p.taken_at.timestamp_micros() <= until_us),
            )
            .max_by_key(Entry::position);
        let diameter = site.config.caisson.outer_diameter_m;
        lookback.rate_from = from.map(|e| {
            Surveyed::of(
                e.taken_at.timestamp_micros(),
                e.depth_m,
                (e.tilt_ns_deg, e.tilt_ew_deg),
                diameter,
            )
        });
    }
    if let Some(window_us) = stuck_window_us(alerts) {
        // Readings still pending (an import's) are not derived yet: passed over, as
        // stored ones not derived are.
        let spans = conn
            .spans(&site.id, latest_us - window_us, latest_us - 1, 1)
            .await?;
        lookback.dug = spans
            .iter()
            .map(|s| Dug {
                taken_at_us: s.first_us,
                ks: s.ks.map(|(lo, _)| lo),
                excavated_m3: s.excavated_m3.map(|(lo, _)| lo),
            })
            .collect();
    }
    Ok(lookback)
}

impl ModelInput {
    pub(super) async fn run(self, runs: &ModelRuns, clock: &dyn Clock) -> ServiceResult<Predicted> {
        let Self {
            site,
            latest,
            plan_source,
            forecast_source,
            record,
            request,
            trend,
            fit,
            scored,
            open,
            lookback,
        } = self;
        let run = run_model(runs, request, trend, fit, scored).await?;
        let computed_at = clock.now();
        let (current, state) = (&run.current, &run.request.state);
        let taken_at_us = latest.1.timestamp_micros();
        let judged = Latest {
            taken_at: latest.1,
            surveyed: Surveyed {
                taken_at_us,
                depth_m: state.depth_m,
                level_diff_ns_m: current.level_diff_ns_m,
                level_diff_ew_m: current.level_diff_ew_m,
            },
            dug: Dug {
                taken_at_us,
                ks: current.ks.is_finite().then_some(current.ks),
                excavated_m3: Some(state.excavated_m3.values().sum()),
            },
        };
        let transitions = after_prediction(
            &site.config,
            &open,
            current,
            &run.simulation,
            &judged,
            &lookback,
            computed_at,
        );
        Ok(Predicted {
            remind_after: remind_after(&site.config.alerts),
            latest: latest.0,
            site_revision: site.revision,
            site,
            computed_at,
            plan_source,
            forecast_source,
            record,
            run,
            transitions,
        })
    }
}

/// The caisson's state at each of `at`, with every chamber of the site's config at
/// its latest volume up to there, counting `pending` as stored; in one query.
async fn states_at<const N: usize>(
    conn: &mut dyn Reads,
    site: &Site,
    at: [Entry<'_>; N],
    pending: &[&NewReading],
) -> ServiceResult<[State; N]> {
    let chambers: Vec<&str> = site.config.chambers.iter().map(|c| c.id.as_str()).collect();
    let positions = at.map(|e| e.position());
    let mut posted = conn
        .posted_volumes(&site.id, &chambers, &positions)
        .await?
        .into_iter();
    Ok(std::array::from_fn(|i| {
        let mut ledger = VolumeLedger::new(posted.next().unwrap_or_default());
        for p in pending
            .iter()
            .filter(|p| p.pending().position() <= positions[i])
        {
            ledger.post(&p.chambers);
        }
        ledger.state_at(&site.config, &at[i])
    }))
}

/// The model is CPU work (about a millisecond, and one more for a band): it runs
/// off the async threads, in turn. The shift is the trend carried on where there
/// is one, else the model's run of the plan.
async fn run_model(
    runs: &ModelRuns,
    request: SimulationRequest,
    trend: Option<Trend>,
    fit: Option<FitUncertainty>,
    scored: Vec<ScoredShift>,
) -> ServiceResult<ModelRun> {
    runs.run(move |stop| {
        let simulation = match trend {
            Some(trend) => trend_simulation(
                &request.site,
                &request.state,
                &trend,
                request.output_interval_min,
            ),
            None => simulate_until(&request, stop)?,
        };
        let current = assess(&request.site, &request.state);
        let advice = advise_shift(&request.site, &request.state);
        let band = match fit {
            Some(fit) => band(&request, &simulation, &fit),
            None => record_band(&request.site, &request.state, &simulation, &scored),
        };
        Ok(ModelRun {
            request,
            simulation,
            current,
            advice,
            band,
        })
    })
    .await?
}

impl Predicted {
    /// What the charts draw of the reading `reading_id`, when the prediction is
    /// from its state (it was the pending reading, stored as `reading_id`).
    pub(super) fn derived(&self, reading_id: i64) -> Option<Derived> {
        (self.latest == ReadingRef::Pending)
            .then(|| Derived::with_ks(reading_id, self.run.current.ks, &self.run.request.state))
    }

    /// Stores it as the site's prediction with the alert transitions it calls for;
    /// `pending`: the id the latest of the pending readings is stored under.
    pub(super) async fn store(
        self,
        tx: &mut dyn Writes,
        pending: Option<i64>,
    ) -> ServiceResult<Prediction> {
        let reading_id = match (self.latest, pending) {
            (ReadingRef::Stored(id), _) => id,
            (ReadingRef::Pending, Some(id)) => id,
            (ReadingRef::Pending, None) => {
                return Err(ServiceError::internal(
                    "a prediction from a reading not stored",
                ));
            }
        };
        let ModelRun {
            request,
            simulation,
            current,
            advice,
            band,
        } = self.run;
        let issued = Issued::of(&request.state, &simulation, band.as_ref());
        let prediction = Prediction {
            reading_id,
            site_revision: self.site_revision,
            computed_at: self.computed_at,
            plan_source: self.plan_source,
            forecast_source: self.forecast_source,
            state: request.state,
            plan: request.plan,
            warnings: simulation.warnings.clone(),
            simulation,
            current,
            advice,
            band,
        };
        let json = serde_json::to_string(&prediction)?;
        // serde_json writes a number that is not finite as `null`, which would never
        // read back: such a result is refused, not stored.
        if serde_json::from_str::<Prediction>(&json).is_err() {
            return Err(ServiceError::Invalid {
                field: None,
                message: "the model's result from this state is not a finite number".into(),
            });
        }
        tx.put_prediction(&self.site.id, &prediction, &json).await?;
        tx.put_forecast(reading_id, &issued).await?;
        if let Some(record) = self.record {
            score_shifts(tx, &self.site, record).await?;
        }
        let silenced = silenced_for(tx, &self.site.id, self.computed_at, &self.transitions).await?;
        tx.record_transitions(
            &self.site.id,
            Some(reading_id),
            &self.transitions,
            self.computed_at,
            self.remind_after,
            &silenced,
        )
        .await?;
        Ok(prediction)
    }
}

/// Stores `predicted`, if there is a prediction (a site with readings).
pub(super) async fn store(
    tx: &mut dyn Writes,
    predicted: Option<Predicted>,
) -> ServiceResult<Option<Prediction>> {
    match predicted {
        Some(p) => Ok(Some(p.store(tx, None).await?)),
        None => Ok(None),
    }
}

/// The stored prediction, read back.
pub(super) async fn stored(
    conn: &mut dyn Reads,
    site_id: &SiteId,
) -> ServiceResult<Option<Prediction>> {
    match conn.prediction_json(site_id).await? {
        Some(json) => Ok(Some(serde_json::from_str(&json)?)),
        None => Ok(None),
    }
}

impl Service {
    /// The stored prediction as the JSON text it was stored as, with its entity
    /// tag: polling computes nothing, and after the first poll of a change reads
    /// nothing either.
    pub async fn prediction_json(&self, site_id: &SiteId) -> ServiceResult<Polled> {
        let seen = match self.predictions.get(site_id) {
            Lookup::Hit(body) => return Ok(body),
            Lookup::Miss(seen) => seen,
        };
        let mut conn = self.store.read().await?;
        let site = load(&mut *conn, site_id).await?;
        let body = Bytes::from(conn.prediction_json(&site.id).await?.ok_or_else(|| {
            ServiceError::not_found(format!("prediction for {:?} (no reading yet)", site.id))
        })?);
        let polled = Polled::new(body);
        self.predictions.fill(site.id, polled.clone(), seen);
        Ok(polled)
    }

    /// Re-runs the model from the latest reading with `plan`; it stands until the
    /// next reading, which brings back the default plan.
    pub async fn set_plan(
        &self,
        site_id: &SiteId,
        plan: Plan,
        by: &Actor,
    ) -> ServiceResult<Prediction> {
        let (service, site_id, by) = (self.clone(), site_id.clone(), by.clone());
        self.detached(async move {
            let (site, mut write) = service.begin(&site_id).await?;
            validate_plan(&site.config, &plan)?;
            let with = RunInputs {
                plan: Some(plan),
                ..RunInputs::default()
            };
            let predicted = service
                .predict(write.reads(), &site, with)
                .await?
                .ok_or_else(|| ServiceError::Conflict("no reading to predict from yet".into()))?;
            let mut tx = write.transaction().await?;
            let p = predicted.store(&mut *tx, None).await?;
            let detail = format!("{} steps over {} h", p.plan.steps.len(), p.plan.horizon_h());
            let entry = AuditEntry::new(p.computed_at, &by, Action::PlanSet, p.reading_id, detail);
            tx.record_audit(Some(&site.id), &entry).await?;
            tx.commit().await?;
            Ok(p)
        })
        .await
    }
}
