//! The charts drawn as SVG with plotters, so that the page needs no chart library
//! and no build step: a `Figure` (lines, rules and a band in plot coordinates)
//! becomes the SVG text; `routes::charts` maps a site's data to one.

use std::ops::Range;

use chrono::{DateTime, FixedOffset};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::http::i18n::{self, Lang};

const INK: RGBColor = RGBColor(17, 17, 17);
const PREDICTED: RGBColor = RGBColor(0, 80, 200);
/// The colours of the rules a figure draws: a limit, and a level to heed.
pub const LIMIT: RGBColor = RGBColor(190, 0, 0);
pub const CAUTION: RGBColor = RGBColor(150, 85, 0);
const GRID: RGBColor = RGBColor(220, 220, 220);
/// About the width the page gives a chart on a tablet, so its text stays as large.
const SIZE: (u32, u32) = (800, 380);
const FONT: &str = "sans-serif";
/// Readings drawn as dots up to this many; more would merge into a smear.
const MARKED_AT_MOST: usize = 200;
const TEXT_SIZE: f64 = 22.0;

/// What a figure's x measures, which sets its ticks and their labels.
pub enum XAxis {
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
pub struct Figure {
    pub title: &'static str,
    pub lang: Lang,
    pub x_axis: XAxis,
    pub y_desc: &'static str,
    /// Depth grows downwards, as on a section: y is plotted negated.
    pub y_down: bool,
    /// `None` where the line breaks (a gap in the readings).
    pub measured: Vec<Option<(f64, f64)>>,
    pub predicted: Vec<(f64, f64)>,
    /// Horizontal rules, each labelled: (y, label, colour).
    pub limits: Vec<(f64, String, RGBColor)>,
    /// Shaded between two values at each x: (x, y from, y to).
    pub band: Vec<(f64, f64, f64)>,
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

/// The figure as an SVG document.
pub fn render(f: Figure) -> Result<String, Box<dyn std::error::Error>> {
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
