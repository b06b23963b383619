//! A site's charts as SVG (drawn by `http::chart`): depth against time, depth
//! against cumulative excavation (the paper's Fig. 8) and K_s against time, each
//! with the stored prediction's shift drawn on as a dashed line, and on the depth
//! chart its band (p10–p90, once the site has one) shaded; a sparkline; and the
//! record of the forecasts, each scored shift's forecast penetration against what
//! the readings showed.

use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::IntoResponse;
use chrono::{DateTime, FixedOffset};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::AppState;
use crate::chart::{CAUTION, Figure, LIMIT, Size, XAxis, render, sparkline};
use crate::error::{AppError, ErrorBody};
use crate::extract::{Authorized, Viewer};
use crate::i18n::{self, Lang};
use caisson_domain::forecast::{ForecastSkill, ScoredShift};
use caisson_domain::history::{Span, line};
use caisson_domain::prediction::Prediction;
use caisson_domain::site::SiteId;
use caisson_model::SiteConfig;
use caisson_service::ChartData;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(get_chart))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chart {
    DepthTime,
    DepthExcavation,
    KsTime,
    /// The depth of the last 72 h as a line alone, for the site list.
    Sparkline,
    /// The record of the forecasts: each scored shift's forecast and outcome.
    ForecastShifts,
}

impl std::str::FromStr for Chart {
    type Err = AppError;

    fn from_str(name: &str) -> Result<Self, AppError> {
        match name {
            "depth-time.svg" => Ok(Chart::DepthTime),
            "depth-excavation.svg" => Ok(Chart::DepthExcavation),
            "ks-time.svg" => Ok(Chart::KsTime),
            "sparkline.svg" => Ok(Chart::Sparkline),
            "forecast-shifts.svg" => Ok(Chart::ForecastShifts),
            _ => Err(AppError::not_found(format!("chart {name:?}"))),
        }
    }
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ChartParams {
    /// Only the readings of this many hours up to the latest (all when absent).
    pub hours: Option<f64>,
    /// The width it is shown at (CSS pixels, 240–2400; 800 when absent): it is
    /// drawn at that size, so its text is 15 px there.
    pub width: Option<f64>,
}

/// A chart of the site's readings and of its stored prediction, as SVG.
#[utoipa::path(get, path = "/sites/{site}/charts/{chart}", tag = "charts",
    params(("site" = String, Path, description = "Site id"),
           ("chart" = String, Path,
            description = "`depth-time.svg`, `depth-excavation.svg`, `ks-time.svg`, `sparkline.svg` (the depth of the last 72 h, a line alone) or `forecast-shifts.svg` (the latest 100 scored shifts' forecast and outcome; `hours` does not apply)"),
           ChartParams,
           ("lang" = Option<String>, Query,
            description = "`en` or `zh-CN` (else the request's `Accept-Language`, else English)")),
    responses(
        (status = 200, content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such site or chart, or no reading yet", body = ErrorBody),
        (status = 422, description = "`hours` is not a positive number, `width` no whole number of pixels from 240 to 2400, or `lang` no known language", body = ErrorBody),
    ))]
async fn get_chart(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path((site, chart)): Path<(SiteId, String)>,
    Query(params): Query<ChartParams>,
    i18n::Asked(lang): i18n::Asked,
) -> Result<impl IntoResponse, AppError> {
    let chart: Chart = chart.parse()?;
    if params.hours.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
        return Err(AppError::invalid(
            "hours",
            "must be a positive number of hours",
        ));
    }
    let size = match params.width {
        None => Size::default(),
        Some(w) => (w.fract() == 0.0 && w >= 0.0 && w <= f64::from(u32::MAX))
            .then(|| Size::new(w as u32))
            .flatten()
            .ok_or_else(|| {
                let (least, most) = Size::WIDTHS.into_inner();
                AppError::invalid(
                    "width",
                    format!("must be a whole number of pixels from {least} to {most}"),
                )
            })?,
    };
    let hours = match chart {
        Chart::Sparkline => Some(SPARKLINE_H),
        _ => params.hours,
    };
    let svg = if chart == Chart::ForecastShifts {
        let (record, offset) = app.service.forecast_chart(&site).await?;
        draw_record(&record, offset, lang, size)?
    } else {
        let data = app.service.chart_data(&site, hours).await?;
        draw(chart, &data, lang, size)?
    };
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}

/// The span of a sparkline, whatever `hours` says.
const SPARKLINE_H: f64 = 72.0;

/// One point of a chart's data, measured or predicted.
struct Point {
    /// Unix seconds.
    t: f64,
    depth_m: f64,
    /// Total over all chambers.
    excavated_m3: f64,
    ks: f64,
}

/// A reading's line breaks where the readings stopped for longer than the site
/// calls stale, so that a gap shows as one.
fn gap_us(site: &SiteConfig) -> i64 {
    (site.alerts.stale_after_h * 3.6e9) as i64
}

/// One measured value of the spans as a line of (x, y) in plot units, `None`
/// where it breaks: against time, or against the volume dug (`by_volume`).
fn measured(
    spans: &[Span],
    gap_us: i64,
    by_volume: bool,
    value: fn(&Span) -> Option<(f64, f64)>,
) -> Vec<Option<(f64, f64)>> {
    if by_volume {
        // Depth at each extreme of the volume dug: a span's least volume goes with
        // its least depth (both grow as the caisson is dug down).
        return line(spans, gap_us, |s| s.excavated_m3)
            .into_iter()
            .zip(line(spans, gap_us, |s| s.excavated_m3.map(|_| s.depth_m)))
            .map(|(x, y)| x.zip(y).map(|((_, x), (_, y))| (x, y)))
            .collect();
    }
    line(spans, gap_us, value)
        .into_iter()
        .map(|p| p.map(|(t, v)| (t as f64 / 1e6, v)))
        .collect()
}

/// The prediction's trajectory, placed in time after the reading it starts from.
fn predicted(prediction: &Prediction, start: &DateTime<FixedOffset>) -> Vec<Point> {
    prediction
        .simulation
        .trajectory
        .iter()
        .map(|p| Point {
            t: unix_s(start) + p.t_h * 3600.0,
            depth_m: p.depth_m,
            excavated_m3: p.excavated_m3,
            ks: p.ks,
        })
        .collect()
}

fn unix_s(t: &DateTime<FixedOffset>) -> f64 {
    t.timestamp_millis() as f64 / 1000.0
}

fn draw(chart: Chart, data: &ChartData, lang: Lang, size: Size) -> Result<String, AppError> {
    let (site, prediction, start) = (&data.site.config, &data.prediction, data.start);
    let gap = gap_us(site);
    let predicted = predicted(prediction, &start);
    let pick = |points: &[Point], f: fn(&Point) -> (f64, f64)| points.iter().map(f).collect();
    let spans = &data.spans;
    let design = (
        site.caisson.design_depth_m,
        i18n::format(
            lang,
            "chart.limit.design_depth",
            &[("depth", &site.caisson.design_depth_m)],
        ),
        CAUTION,
    );
    let figure = match chart {
        Chart::ForecastShifts => {
            return Err(AppError::Internal(anyhow::anyhow!(
                "the record's chart is drawn from the record, not the readings"
            )));
        }
        Chart::Sparkline => {
            return Ok(sparkline(
                &measured(spans, gap, false, |s| Some(s.depth_m)),
                size,
            ));
        }
        Chart::DepthTime => Figure {
            title: i18n::text(lang, "chart.depth_time.title"),
            lang,
            x_axis: XAxis::Time(*start.offset()),
            y_desc: i18n::text(lang, "chart.axis.depth"),
            y_down: true,
            measured: measured(spans, gap, false, |s| Some(s.depth_m)),
            predicted: pick(&predicted, |p| (p.t, p.depth_m)),
            limits: vec![design],
            band: prediction.band.as_ref().map_or_else(Vec::new, |b| {
                b.over_shift
                    .iter()
                    .map(|p| (unix_s(&start) + p.t_h * 3600.0, p.p10_m, p.p90_m))
                    .collect()
            }),
        },
        Chart::DepthExcavation => Figure {
            title: i18n::text(lang, "chart.depth_excavation.title"),
            lang,
            x_axis: XAxis::Volume,
            y_desc: i18n::text(lang, "chart.axis.depth"),
            y_down: true,
            measured: measured(spans, gap, true, |s| Some(s.depth_m)),
            predicted: pick(&predicted, |p| (p.excavated_m3, p.depth_m)),
            limits: vec![design],
            band: Vec::new(),
        },
        Chart::KsTime => Figure {
            title: i18n::text(lang, "chart.ks_time.title"),
            lang,
            x_axis: XAxis::Time(*start.offset()),
            y_desc: i18n::text(lang, "chart.axis.ks"),
            y_down: false,
            measured: measured(spans, gap, false, |s| s.ks),
            predicted: pick(&predicted, |p| (p.t, p.ks)),
            limits: vec![
                (1.0, i18n::text(lang, "chart.limit.ks_one").into(), CAUTION),
                (
                    site.alerts.ks_high,
                    i18n::format(
                        lang,
                        "chart.limit.ks_high",
                        &[("limit", &site.alerts.ks_high)],
                    ),
                    LIMIT,
                ),
            ],
            band: Vec::new(),
        },
    };
    rendered(figure, size)
}

fn rendered(figure: Figure, size: Size) -> Result<String, AppError> {
    render(figure, size).map_err(|e| AppError::Internal(anyhow::anyhow!("drawing a chart: {e}")))
}

/// Each scored shift's penetration at its end: what the readings showed, solid;
/// its forecast, dashed; the forecast's band, shaded.
fn draw_record(
    record: &ForecastSkill,
    offset: FixedOffset,
    lang: Lang,
    size: Size,
) -> Result<String, AppError> {
    let oldest_first = || record.shifts.iter().rev();
    let end = |s: &ScoredShift| unix_s(&s.end);
    let figure = Figure {
        title: i18n::text(lang, "chart.forecast_shifts.title"),
        lang,
        x_axis: XAxis::Time(offset),
        y_desc: i18n::text(lang, "chart.axis.penetration"),
        y_down: false,
        measured: oldest_first().map(|s| Some((end(s), s.actual_m))).collect(),
        predicted: oldest_first().map(|s| (end(s), s.predicted_m)).collect(),
        limits: Vec::new(),
        band: oldest_first()
            .filter_map(|s| Some((end(s), s.p10_m?, s.p90_m?)))
            .collect(),
    };
    rendered(figure, size)
}
