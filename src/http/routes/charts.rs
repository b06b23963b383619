//! A site's charts as SVG, drawn here with plotters so that the page needs no chart
//! library and no build step: depth against time, depth against cumulative
//! excavation (the paper's Fig. 8) and K_s against time, each with the stored
//! prediction's shift drawn on as a dashed line, and on the depth chart its band
//! (p10–p90, once the site has a back-analysis) shaded.

use std::ops::Range;

use axum::extract::{Path, Query, State};
use axum::http::header;
use axum::response::IntoResponse;
use chrono::{DateTime, FixedOffset};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use serde::Deserialize;
use utoipa::IntoParams;
use utoipa_axum::router::OpenApiRouter;
use utoipa_axum::routes;

use crate::domain::history::{Span, line};
use crate::domain::prediction::Prediction;
use crate::http::AppState;
use crate::http::error::{AppError, ErrorBody};
use crate::http::extract::{Authorized, Viewer};
use crate::http::i18n::{self, Lang};
use crate::model::SiteConfig;
use crate::service::ChartData;

pub fn router() -> OpenApiRouter<AppState> {
    OpenApiRouter::new().routes(routes!(get_chart))
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Chart {
    DepthTime,
    DepthExcavation,
    KsTime,
}

impl std::str::FromStr for Chart {
    type Err = AppError;

    fn from_str(name: &str) -> Result<Self, AppError> {
        match name {
            "depth-time.svg" => Ok(Chart::DepthTime),
            "depth-excavation.svg" => Ok(Chart::DepthExcavation),
            "ks-time.svg" => Ok(Chart::KsTime),
            _ => Err(AppError::not_found(format!("chart {name:?}"))),
        }
    }
}

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct ChartParams {
    /// Only the readings of this many hours up to the latest (all when absent).
    pub hours: Option<f64>,
}

/// A chart of the site's readings and of its stored prediction, as SVG.
#[utoipa::path(get, path = "/sites/{site}/charts/{chart}", tag = "charts",
    params(("site" = String, Path, description = "Site id"),
           ("chart" = String, Path,
            description = "`depth-time.svg`, `depth-excavation.svg` or `ks-time.svg`"),
           ChartParams,
           ("lang" = Option<String>, Query,
            description = "`en` or `zh-CN` (else the request's `Accept-Language`, else English)")),
    responses(
        (status = 200, content_type = "image/svg+xml", body = String),
        (status = 404, description = "No such site or chart, or no reading yet", body = ErrorBody),
        (status = 422, description = "`hours` is not a positive number, or `lang` no known language", body = ErrorBody),
    ))]
async fn get_chart(
    State(app): State<AppState>,
    _: Authorized<Viewer>,
    Path((site, chart)): Path<(String, String)>,
    Query(params): Query<ChartParams>,
    lang: Lang,
) -> Result<impl IntoResponse, AppError> {
    let chart: Chart = chart.parse()?;
    if params.hours.is_some_and(|h| !(h.is_finite() && h > 0.0)) {
        return Err(AppError::invalid(
            "hours",
            "must be a positive number of hours",
        ));
    }
    let data = app.service.chart_data(&site, params.hours).await?;
    let svg = draw(chart, &data, lang)?;
    Ok(([(header::CONTENT_TYPE, "image/svg+xml")], svg))
}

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

const INK: RGBColor = RGBColor(17, 17, 17);
const PREDICTED: RGBColor = RGBColor(0, 80, 200);
const LIMIT: RGBColor = RGBColor(190, 0, 0);
const CAUTION: RGBColor = RGBColor(150, 85, 0);
const GRID: RGBColor = RGBColor(220, 220, 220);
/// About the width the page gives a chart on a tablet, so its text stays as large.
const SIZE: (u32, u32) = (800, 380);
const FONT: &str = "sans-serif";
/// Readings drawn as dots up to this many; more would merge into a smear.
const MARKED_AT_MOST: usize = 200;
const TEXT_SIZE: f64 = 22.0;

enum XAxis {
    /// Unix seconds, labelled in the site's time zone.
    Time(FixedOffset),
    /// Cubic metres.
    Volume,
}

impl XAxis {
    /// Round values within `range`, at most seven: local hours or days, or
    /// 1, 2, 5 × 10ⁿ m³. (plotters' own ticks are round numbers of seconds.)
    fn ticks(&self, range: &Range<f64>) -> Vec<f64> {
        const MAX_TICKS: f64 = 7.0;
        let (steps, origin): (Vec<f64>, f64) = match self {
            XAxis::Time(offset) => (
                [1, 2, 3, 6, 12, 24, 48, 96, 168, 336, 672, 1344]
                    .map(|h| f64::from(h) * 3600.0)
                    .to_vec(),
                // Ticks fall on the site's own hours and midnights.
                -f64::from(offset.local_minus_utc()),
            ),
            XAxis::Volume => (
                (-1..8)
                    .flat_map(|k| [1.0, 2.0, 5.0].map(|m| m * 10f64.powi(k)))
                    .collect(),
                0.0,
            ),
        };
        let span = range.end - range.start;
        let step = steps
            .iter()
            .copied()
            .find(|s| span / s <= MAX_TICKS)
            .unwrap_or(span);
        let first = ((range.start - origin) / step).ceil() * step + origin;
        (0..)
            .map(|i| first + f64::from(i) * step)
            .take_while(|t| *t <= range.end)
            .collect()
    }

    /// A time as its date at midnight and as its hour otherwise.
    fn label(&self, v: f64, lang: Lang) -> String {
        match self {
            XAxis::Time(offset) => DateTime::from_timestamp_millis((v * 1000.0) as i64)
                .map(|t| {
                    let t = t.with_timezone(offset);
                    let format = if t.format("%H%M").to_string() == "0000" {
                        i18n::text(lang, "chart.time.day")
                    } else {
                        i18n::text(lang, "chart.time.hour")
                    };
                    t.format(format).to_string()
                })
                .unwrap_or_default(),
            XAxis::Volume => format!("{v}"),
        }
    }

    fn desc(&self, lang: Lang) -> &'static str {
        match self {
            XAxis::Time(_) => "",
            XAxis::Volume => i18n::text(lang, "chart.axis.excavated"),
        }
    }
}

/// What one chart draws, in plot coordinates.
struct Figure {
    title: &'static str,
    lang: Lang,
    x_axis: XAxis,
    y_desc: &'static str,
    /// Depth grows downwards, as on a section: y is plotted negated.
    y_down: bool,
    /// `None` where the line breaks (a gap in the readings).
    measured: Vec<Option<(f64, f64)>>,
    predicted: Vec<(f64, f64)>,
    /// Horizontal rules, each labelled: (y, label, colour).
    limits: Vec<(f64, String, RGBColor)>,
    /// Shaded between two values at each x: (x, y from, y to).
    band: Vec<(f64, f64, f64)>,
}

fn draw(chart: Chart, data: &ChartData, lang: Lang) -> Result<String, AppError> {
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
    render(figure).map_err(|e| AppError::Internal(anyhow::anyhow!("drawing a chart: {e}")))
}

/// `lo..hi` of the values, widened by 5 % each side (and to a unit when flat).
fn padded(values: impl Iterator<Item = f64>) -> Range<f64> {
    let (lo, hi) = values
        .filter(|v| v.is_finite())
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
            (lo.min(v), hi.max(v))
        });
    if !lo.is_finite() {
        return 0.0..1.0;
    }
    let pad = if hi > lo { (hi - lo) * 0.05 } else { 0.5 };
    lo - pad..hi + pad
}

fn render(f: Figure) -> Result<String, Box<dyn std::error::Error>> {
    let sign = if f.y_down { -1.0 } else { 1.0 };
    let flip = |points: &[(f64, f64)]| -> Vec<(f64, f64)> {
        points.iter().map(|&(x, y)| (x, sign * y)).collect()
    };
    // The readings' line in its unbroken runs.
    let runs: Vec<Vec<(f64, f64)>> = f
        .measured
        .split(Option::is_none)
        .map(|run| flip(&run.iter().flatten().copied().collect::<Vec<_>>()))
        .filter(|run| !run.is_empty())
        .collect();
    let measured: Vec<(f64, f64)> = runs.iter().flatten().copied().collect();
    let predicted = flip(&f.predicted);
    // The band's outline: one edge forwards, the other back.
    let outline: Vec<(f64, f64)> = f
        .band
        .iter()
        .map(|&(x, lo, _)| (x, sign * lo))
        .chain(f.band.iter().rev().map(|&(x, _, hi)| (x, sign * hi)))
        .collect();
    let all = || measured.iter().chain(&predicted).chain(&outline);
    let x = padded(all().map(|p| p.0));
    let y = padded(
        all()
            .map(|p| p.1)
            .chain(f.limits.iter().map(|l| sign * l.0)),
    );
    // Rounded so that a tick at 13.600000001 reads 13.6.
    let y_label = |v: &f64| format!("{}", (sign * v * 1000.0).round() / 1000.0);
    let text = |colour: &RGBColor| (FONT, TEXT_SIZE).into_font().color(colour);

    let mut svg = String::new();
    {
        let root = SVGBackend::with_string(&mut svg, SIZE).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(f.title, (FONT, 26.0).into_font().color(&INK))
            .margin(12)
            .x_label_area_size(if f.x_axis.desc(f.lang).is_empty() {
                36
            } else {
                64
            })
            .y_label_area_size(80)
            .build_cartesian_2d(x.clone(), y.clone())?;
        chart
            .configure_mesh()
            .x_desc(f.x_axis.desc(f.lang))
            .y_desc(f.y_desc)
            .disable_x_mesh()
            .x_labels(0)
            .y_labels(6)
            .y_label_formatter(&y_label)
            .label_style(text(&INK))
            .axis_desc_style(text(&INK))
            .bold_line_style(GRID)
            .max_light_lines(0)
            .axis_style(INK.stroke_width(2))
            .draw()?;
        for tick in f.x_axis.ticks(&x) {
            chart.draw_series(LineSeries::new([(tick, y.start), (tick, y.end)], GRID))?;
            let (px, py) = chart.backend_coord(&(tick, y.start));
            root.draw(&Text::new(
                f.x_axis.label(tick, f.lang),
                (px, py + 8),
                text(&INK).pos(Pos::new(HPos::Center, VPos::Top)),
            ))?;
        }
        // Limits are labelled on their line, so the legend stays small.
        for (value, label, colour) in &f.limits {
            let at = (x.start, sign * value);
            chart.draw_series(LineSeries::new([at, (x.end, at.1)], colour.stroke_width(2)))?;
            chart.draw_series(std::iter::once(Text::new(
                label.clone(),
                at,
                text(colour).pos(Pos::new(HPos::Left, VPos::Bottom)),
            )))?;
        }
        let ink = INK.stroke_width(3);
        for (i, run) in runs.iter().enumerate() {
            let series = chart.draw_series(LineSeries::new(run.iter().copied(), ink))?;
            if i == 0 {
                series
                    .label(i18n::text(f.lang, "chart.legend.readings"))
                    .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], ink));
            }
        }
        // Each reading marked while they are few enough to tell apart.
        if measured.len() <= MARKED_AT_MOST {
            chart.draw_series(measured.iter().map(|&p| Circle::new(p, 3, INK.filled())))?;
        }
        if !outline.is_empty() {
            let shade = PREDICTED.mix(0.2).filled();
            chart
                .draw_series(std::iter::once(Polygon::new(outline, shade)))?
                .label(i18n::text(f.lang, "chart.legend.band"))
                .legend(move |(x, y)| Rectangle::new([(x, y - 8), (x + 24, y + 8)], shade));
        }
        let dashed = PREDICTED.stroke_width(4);
        chart
            .draw_series(DashedLineSeries::new(predicted, 10, 6, dashed))?
            .label(i18n::text(f.lang, "chart.legend.predicted"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], dashed));
        chart
            .configure_series_labels()
            // Depth falls to the lower right; K_s keeps near 1 under its upper limit.
            .position(SeriesLabelPosition::UpperRight)
            .label_font(text(&INK))
            .background_style(WHITE.mix(0.9))
            .border_style(INK)
            .draw()?;
        root.present()?;
    }
    Ok(svg)
}
