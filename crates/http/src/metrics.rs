//! `GET /metrics` (API.md, "Dashboards"): the Prometheus text format, encoded by
//! `prometheus-client`. The per-site gauges and the delivery counters are read
//! from the store at each scrape; the HTTP request counters and latencies are
//! counted here, by a middleware around every route.

use std::sync::Arc;

use axum::extract::{MatchedPath, Request, State};
use axum::http::header;
use axum::middleware::Next;
use axum::response::{IntoResponse, Response};
use prometheus_client::encoding::{EncodeLabelSet, prometheus_text};
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::metrics::histogram::{Histogram, exponential_buckets};
use prometheus_client::registry::Registry;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use super::AppState;
use super::error::AppError;
use super::extract::{Authorized, Viewer};
use caisson_domain::alert::{AlertKind, Level};
use caisson_domain::dashboard::Dashboard;
use caisson_domain::time::SharedClock;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(get_metrics))
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RequestLabels {
    route: String,
    status: u16,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RouteLabels {
    route: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct SiteLabels {
    site: String,
}

/// A window of the forecast record: `10`, `30` or `all` of the latest shifts.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct WindowLabels {
    site: String,
    last: String,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct AxisLabels {
    site: String,
    axis: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct AlertLabels {
    site: String,
    kind: String,
    level: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct RunStateLabels {
    state: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct OutcomeLabels {
    outcome: &'static str,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
struct FeedLabels {
    feed: &'static str,
    outcome: &'static str,
}

/// The requests answered since the start, by route.
#[derive(Debug)]
pub struct HttpMetrics {
    requests: Family<RequestLabels, Counter>,
    duration: Family<RouteLabels, Histogram>,
    /// What a request's time is read on.
    clock: SharedClock,
}

/// 0.5 ms to about 16 s: a poll from memory to a request at its timeout.
fn duration_histogram() -> Histogram {
    Histogram::new(exponential_buckets(0.0005, 2.0, 16))
}

impl HttpMetrics {
    pub fn new(clock: SharedClock) -> Self {
        Self {
            requests: Family::default(),
            duration: Family::new_with_constructor(duration_histogram),
            clock,
        }
    }
}

/// Counts and times every request by the route it matched: the route's pattern
/// (`/api/v1/sites/{site}/prediction`), never the path, so a scanner's paths
/// add no series.
pub async fn count_requests(
    State(metrics): State<Arc<HttpMetrics>>,
    request: Request,
    next: Next,
) -> Response {
    let route = request
        .extensions()
        .get::<MatchedPath>()
        .map_or("unmatched", MatchedPath::as_str)
        .to_string();
    let started = metrics.clock.instant();
    let response = next.run(request).await;
    metrics
        .duration
        .get_or_create(&RouteLabels {
            route: route.clone(),
        })
        .observe((metrics.clock.instant() - started).as_secs_f64());
    metrics
        .requests
        .get_or_create(&RequestLabels {
            route,
            status: response.status().as_u16(),
        })
        .inc();
    response
}

/// The site gauges, webhook delivery counters and HTTP request metrics, in the
/// Prometheus text format (0.0.4). Prometheus sends the viewer token with its
/// `authorization` scrape setting.
#[utoipa::path(get, path = "/metrics", tag = "dashboards",
    responses(
        (status = 200, content_type = "text/plain", body = String,
         description = "Prometheus text format 0.0.4"),
    ))]
async fn get_metrics(
    State(app): State<AppState>,
    auth: Authorized<Viewer>,
) -> Result<Response, AppError> {
    let dashboard = app.service.dashboard(auth.caller()).await?;
    let mut registry = Registry::default();
    register_stored(&mut registry, &dashboard);
    let model_runs = Family::<RunStateLabels, Gauge>::default();
    let load = app.service.model_load();
    for (state, n) in [("running", load.running), ("waiting", load.waiting)] {
        model_runs
            .get_or_create(&RunStateLabels { state })
            .set(n as i64);
    }
    registry.register(
        "caisson_model_runs",
        "Runs of the model now: running, and waiting for their turn",
        model_runs,
    );
    let storage = app.service.storage_state().await;
    let full = Gauge::<i64>::default();
    full.set(i64::from(storage.full));
    registry.register(
        "caisson_storage_full",
        "1 while a write has failed for a full disk and the disk has had no room since (probed when asked)",
        full,
    );
    let unrecorded = Counter::<u64>::default();
    unrecorded.inc_by(storage.unrecorded_tries);
    registry.register(
        "caisson_webhook_unrecorded_tries",
        "Webhook tries sent whose outcome could not be recorded after retries (each is sent again)",
        unrecorded,
    );
    let feed_messages = Family::<FeedLabels, Counter>::default();
    for (feed, outcome, n) in app.service.feed_status().messages() {
        feed_messages
            .get_or_create(&FeedLabels { feed, outcome })
            .inc_by(n);
    }
    registry.register(
        "caisson_feed_messages",
        "Messages and files of the feeds (feed: mqtt, file), by outcome (stored, rejected)",
        feed_messages,
    );
    registry.register(
        "http_requests",
        "HTTP requests answered, by route pattern and status",
        app.metrics.requests.clone(),
    );
    registry.register(
        "http_request_duration_seconds",
        "Time to the response's head, by route pattern",
        app.metrics.duration.clone(),
    );
    let mut text = String::new();
    prometheus_text::encode(&mut text, &registry).map_err(anyhow::Error::from)?;
    Ok((
        [(header::CONTENT_TYPE, prometheus_text::CONTENT_TYPE)],
        text,
    )
        .into_response())
}

/// What the service stores, as this scrape's metrics.
fn register_stored(registry: &mut Registry, dashboard: &Dashboard) {
    let gauge = || Family::<SiteLabels, Gauge<f64, std::sync::atomic::AtomicU64>>::default();
    let [depth, ks, predicted_depth, predicted_ks_max, age, ks_high] =
        std::array::from_fn(|_| gauge());
    let level_diff = Family::<AxisLabels, Gauge<f64, std::sync::atomic::AtomicU64>>::default();
    let readings = Family::<SiteLabels, Counter>::default();
    let underived = Family::<SiteLabels, Gauge>::default();
    let alert_open = Family::<AlertLabels, Gauge>::default();
    let window = || Family::<WindowLabels, Gauge<f64, std::sync::atomic::AtomicU64>>::default();
    let [forecast_mae, forecast_skill, forecast_coverage] = std::array::from_fn(|_| window());
    for site in &dashboard.sites {
        for w in &site.forecast {
            let labels = WindowLabels {
                site: site.site.clone(),
                last: w.last.map_or("all".to_string(), |n| n.to_string()),
            };
            // A window with nothing scored in it has no value, rather than a 0.
            for (family, value) in [
                (&forecast_mae, w.mae_m),
                (&forecast_skill, w.skill),
                (&forecast_coverage, w.band_coverage),
            ] {
                if let Some(value) = value {
                    family.get_or_create(&labels).set(value);
                }
            }
        }
        let of_site = SiteLabels {
            site: site.site.clone(),
        };
        readings
            .get_or_create(&of_site)
            .inc_by(site.readings.max(0) as u64);
        underived.get_or_create(&of_site).set(site.underived);
        ks_high.get_or_create(&of_site).set(site.ks_high);
        for kind in AlertKind::ALL {
            for level in [Level::Amber, Level::Red] {
                let labels = AlertLabels {
                    site: site.site.clone(),
                    kind: kind.to_string(),
                    level: level.into(),
                };
                alert_open
                    .get_or_create(&labels)
                    .set(i64::from(site.open_alerts.contains(&(kind, level))));
            }
        }
        let Some(latest) = &site.latest else {
            continue;
        };
        for (family, value) in [
            (&depth, latest.depth_m),
            (&ks, latest.ks),
            (&predicted_depth, latest.predicted_depth_m),
            (&predicted_ks_max, latest.predicted_ks_max),
            (&age, latest.reading_age_s),
        ] {
            family.get_or_create(&of_site).set(value);
        }
        for (axis, value) in [
            ("ns", latest.level_diff_ns_m),
            ("ew", latest.level_diff_ew_m),
        ] {
            let labels = AxisLabels {
                site: site.site.clone(),
                axis,
            };
            level_diff.get_or_create(&labels).set(value);
        }
    }
    let deliveries = Family::<OutcomeLabels, Counter>::default();
    for (outcome, n) in [
        ("delivered", dashboard.tries.delivered),
        ("failed", dashboard.tries.failed),
    ] {
        deliveries
            .get_or_create(&OutcomeLabels { outcome })
            .inc_by(n.max(0) as u64);
    }
    registry.register(
        "caisson_depth_m",
        "Depth of the blade tip at the latest reading (m)",
        depth,
    );
    registry.register(
        "caisson_ks",
        "Sinking coefficient K_s at the latest reading",
        ks,
    );
    registry.register(
        "caisson_ks_high_limit",
        "The site's alerts.ks_high: K_s at or above it raises ks_high",
        ks_high,
    );
    registry.register(
        "caisson_predicted_depth_m",
        "Predicted depth at the end of the shift (m)",
        predicted_depth,
    );
    registry.register(
        "caisson_predicted_ks_max",
        "Largest K_s at the latest reading or in the predicted shift",
        predicted_ks_max,
    );
    registry.register(
        "caisson_level_diff_m",
        "Level difference across the diameter at the latest reading (m): ns = north minus south, ew = east minus west",
        level_diff,
    );
    registry.register(
        "caisson_reading_age_seconds",
        "Time since the latest reading was taken (s)",
        age,
    );
    registry.register("caisson_readings", "Readings stored", readings);
    registry.register(
        "caisson_readings_underived",
        "Readings whose chart values (K_s, volume dug) are still to be computed in the background",
        underived,
    );
    registry.register(
        "caisson_alert_open",
        "1 while the site's alert of this kind is open at this level",
        alert_open,
    );
    registry.register(
        "caisson_forecast_mae_m",
        "Mean absolute error of the next shift's forecast penetration over the latest `last` scored shifts (m)",
        forecast_mae,
    );
    registry.register(
        "caisson_forecast_skill",
        "1 - the forecast's MAE / that of the same as last shift, over the latest `last` scored shifts",
        forecast_skill,
    );
    registry.register(
        "caisson_forecast_band_coverage",
        "Share of the latest `last` banded shifts whose outcome lay within p10-p90",
        forecast_coverage,
    );
    registry.register(
        "caisson_webhook_deliveries",
        "Webhook delivery tries, by outcome (delivered: answered 2xx)",
        deliveries,
    );
}
