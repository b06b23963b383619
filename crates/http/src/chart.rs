//! The charts drawn as SVG with plotters, so that the page needs no chart library
//! and no build step: a `Figure` (lines, rules and a band in plot coordinates)
//! becomes the SVG text; `routes::charts` maps a site's data to one.

use std::ops::Range;

use chrono::{DateTime, FixedOffset};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

use crate::i18n::{self, Lang};

const INK: RGBColor = RGBColor(17, 17, 17);
const PREDICTED: RGBColor = RGBColor(0, 80, 200);
/// The colours of the rules a figure draws: a limit, and a level to heed.
pub const LIMIT: RGBColor = RGBColor(190, 0, 0);
pub const CAUTION: RGBColor = RGBColor(150, 85, 0);
const GRID: RGBColor = RGBColor(220, 220, 220);
const FONT: &str = "sans-serif";
/// Readings drawn as dots up to this many; more would merge into a smear.
const MARKED_AT_MOST: usize = 200;
/// Pixels: the page asks for a chart as wide as it shows it, so this is the size its
/// text is read at (a tablet held at arm's length).
const TEXT_SIZE: f64 = 15.0;
const TITLE_SIZE: f64 = 18.0;

/// A chart's size in pixels: the width asked for, the height in proportion.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Size {
    width: u32,
    height: u32,
}

impl Size {
    /// The widths a chart is drawn at: narrower leaves no room for the plot beside
    /// its labels; wider would be no screen's.
    pub const WIDTHS: std::ops::RangeInclusive<u32> = 240..=2400;

    /// `width` pixels wide (`None` when it is out of `WIDTHS`), half as high, between
    /// 240 and 420 px: high enough to read a fall, low enough for three on a screen.
    pub fn new(width: u32) -> Option<Self> {
        Self::WIDTHS.contains(&width).then(|| Self {
            width,
            height: (width / 2).clamp(240, 420),
        })
    }
}

impl Default for Size {
    /// What a chart asked for without a width is drawn at: a printed page's width.
    fn default() -> Self {
        Self {
            width: 800,
            height: 400,
        }
    }
}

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

/// The figure as an SVG document of `size`, its plot's frame and points in
/// attributes of its root (`data-plot`, `data-x`, `data-y`, `data-measured`,
/// `data-predicted`, `data-band`) so that the page can show the value under a finger.
pub fn render(f: Figure, size: Size) -> Result<String, Box<dyn std::error::Error>> {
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
    let data = padded(all().map(|p| p.1));
    // A depth chart takes in a limit (the design depth) only within one span of its
    // values, so that the last days' band is not squeezed to a line by a depth
    // metres below; K_s always shows its limits.
    let span = data.end - data.start;
    let shown = |l: &&(f64, String, RGBColor)| {
        let v = sign * l.0;
        !f.y_down || (data.start - span..=data.end + span).contains(&v)
    };
    let y = padded(
        all()
            .map(|p| p.1)
            .chain(f.limits.iter().filter(shown).map(|l| sign * l.0)),
    );
    // Rounded so that a tick at 13.600000001 reads 13.6.
    let y_label = |v: &f64| format!("{}", (sign * v * 1000.0).round() / 1000.0);
    let text = |colour: &RGBColor| (FONT, TEXT_SIZE).into_font().color(colour);

    let mut svg = String::new();
    let frame;
    {
        let root = SVGBackend::with_string(&mut svg, (size.width, size.height)).into_drawing_area();
        root.fill(&WHITE)?;
        let mut chart = ChartBuilder::on(&root)
            .caption(f.title, (FONT, TITLE_SIZE).into_font().color(&INK))
            .margin(8)
            .x_label_area_size(if f.x_axis.desc(f.lang).is_empty() {
                26
            } else {
                46
            })
            .y_label_area_size(62)
            .build_cartesian_2d(x.clone(), y.clone())?;
        frame = chart.plotting_area().get_pixel_range();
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
        // Depth falls from the upper left, so the lower left is free for the legend
        // and the limits (the design depth, below) are labelled at the right; K_s
        // keeps near 1 under its upper limit, labelled at the left.
        let (legend_at, label_x, label_pos) = if f.y_down {
            (SeriesLabelPosition::LowerLeft, x.end, HPos::Right)
        } else {
            (SeriesLabelPosition::UpperRight, x.start, HPos::Left)
        };
        // Limits are labelled on their line, so the legend stays small.
        for (value, label, colour) in f.limits.iter().filter(shown) {
            let y = sign * value;
            chart.draw_series(LineSeries::new(
                [(x.start, y), (x.end, y)],
                colour.stroke_width(2),
            ))?;
            chart.draw_series(std::iter::once(Text::new(
                label.clone(),
                (label_x, y),
                text(colour).pos(Pos::new(label_pos, VPos::Bottom)),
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
            // Edged as well as shaded, so that a band of a few pixels still shows.
            let shade = PREDICTED.mix(0.3).filled();
            let edge = PREDICTED.mix(0.8).stroke_width(1);
            chart
                .draw_series(std::iter::once(Polygon::new(outline.clone(), shade)))?
                .label(i18n::text(f.lang, "chart.legend.band"))
                .legend(move |(x, y)| Rectangle::new([(x, y - 6), (x + 24, y + 6)], shade));
            let half = f.band.len();
            for side in [&outline[..half], &outline[half..]] {
                chart.draw_series(LineSeries::new(side.iter().copied(), edge))?;
            }
        }
        let dashed = PREDICTED.stroke_width(4);
        chart
            .draw_series(DashedLineSeries::new(predicted.clone(), 10, 6, dashed))?
            .label(i18n::text(f.lang, "chart.legend.predicted"))
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 24, y)], dashed));
        chart
            .configure_series_labels()
            .position(legend_at)
            .label_font(text(&INK))
            .background_style(WHITE.mix(0.9))
            .border_style(INK)
            .draw()?;
        root.present()?;
    }
    let points = |points: &[(f64, f64)]| {
        let text: Vec<String> = points
            .iter()
            .map(|(x, y)| format!("{x:.1},{:.4}", sign * y))
            .collect();
        text.join(" ")
    };
    let data = format!(
        r#"<svg data-plot="{} {} {} {}" data-x="{} {}" data-y="{} {}" data-measured="{}" data-predicted="{}" data-band="{}" "#,
        frame.0.start,
        frame.1.start,
        frame.0.end,
        frame.1.end,
        x.start,
        x.end,
        sign * y.start,
        sign * y.end,
        points(&measured),
        points(&predicted),
        f.band
            .iter()
            .map(|(x, lo, hi)| format!("{x:.1},{lo:.4},{hi:.4}"))
            .collect::<Vec<_>>()
            .join(" "),
    );
    Ok(svg.replacen("<svg ", &data, 1))
}

/// A line of depth alone (deeper lower), `size.width` wide and 48 px high: how a
/// site has sunk lately, at a glance. Broken where the readings stopped.
pub fn sparkline(line: &[Option<(f64, f64)>], size: Size) -> String {
    const HEIGHT: f64 = 48.0;
    const PAD: f64 = 3.0;
    let width = f64::from(size.width);
    let x = padded(line.iter().flatten().map(|p| p.0));
    let y = padded(line.iter().flatten().map(|p| p.1));
    let at = |(px, py): (f64, f64)| {
        (
            PAD + (px - x.start) / (x.end - x.start) * (width - 2.0 * PAD),
            PAD + (py - y.start) / (y.end - y.start) * (HEIGHT - 2.0 * PAD),
        )
    };
    let runs: Vec<String> = line
        .split(Option::is_none)
        .filter(|run| !run.is_empty())
        .map(|run| {
            let points: Vec<String> = run
                .iter()
                .flatten()
                .map(|&p| {
                    let (px, py) = at(p);
                    format!("{px:.1},{py:.1}")
                })
                .collect();
            match &points[..] {
                // A reading alone between gaps, as a dot.
                [point] => {
                    let (px, py) = point.split_once(',').unwrap_or_default();
                    format!(r#"<circle cx="{px}" cy="{py}" r="2.5" fill="rgb(17,17,17)"/>"#)
                }
                _ => format!(r#"<polyline points="{}"/>"#, points.join(" ")),
            }
        })
        .collect();
    format!(
        r#"<svg xmlns="http://www.w3.org/2000/svg" class="sparkline" width="{width}" height="{HEIGHT}" viewBox="0 0 {width} {HEIGHT}"><g fill="none" stroke="rgb(17,17,17)" stroke-width="2">{}</g></svg>"#,
        runs.concat()
    )
}
