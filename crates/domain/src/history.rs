//! A site's long history read at a bounded cost (API.md, "Long histories"): what
//! the charts draw of each reading (computed once, when it is stored), a chart's
//! window thinned to its pixel columns with every extreme kept, and the readings a
//! back-analysis samples.

use caisson_model::{SiteConfig, State, assess};

/// What the charts draw of one reading, computed once with the site revision it
/// was stored with, so that no chart runs the model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Derived {
    pub reading_id: i64,
    /// `K_s` at the reading; `None` where the model gives no finite value.
    pub ks: Option<f64>,
    /// Every chamber's volume at the reading, summed.
    pub excavated_total_m3: f64,
}

impl Derived {
    pub fn of(reading_id: i64, site: &SiteConfig, state: &State) -> Self {
        Self::with_ks(reading_id, assess(site, state).ks, state)
    }

    /// With `ks` already assessed at `state` (the prediction after a reading has it).
    pub fn with_ks(reading_id: i64, ks: f64, state: &State) -> Self {
        Self {
            reading_id,
            ks: ks.is_finite().then_some(ks),
            excavated_total_m3: state.excavated_m3.values().sum(),
        }
    }
}

/// The plot's pixel columns at the charts' size: a window is read as at most this
/// many spans of time, each drawn as its two extremes.
pub const CHART_COLUMNS: i64 = 700;

/// The counted readings of one span of a chart's window: their first and last
/// times and the extremes of each value (those not derived yet have no `K_s` or
/// volume, so those may be absent).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Span {
    pub first_us: i64,
    pub last_us: i64,
    pub readings: i64,
    pub depth_m: (f64, f64),
    pub ks: Option<(f64, f64)>,
    pub excavated_m3: Option<(f64, f64)>,
}

/// The length of a span (µs) for a window of `window_us` holding `readings`: one
/// a microsecond (every reading its own span, read as it is) while they fit two to
/// a column, else the window cut into [`CHART_COLUMNS`] spans.
pub fn span_us(window_us: i64, readings: i64) -> i64 {
    if readings <= 2 * CHART_COLUMNS {
        1
    } else {
        (window_us / CHART_COLUMNS).max(1) + 1
    }
}

/// One value of a chart at each span: the span's two extremes at its first and
/// last time (the one reading where it has one), in the order the value went
/// between the spans around it, and `None` between two spans further apart than
/// `gap_us`, where the line breaks. `value` picks a span's extremes (none: the
/// span is passed over).
pub fn line(
    spans: &[Span],
    gap_us: i64,
    value: impl Fn(&Span) -> Option<(f64, f64)>,
) -> Vec<Option<(i64, f64)>> {
    let mut out = Vec::with_capacity(spans.len() * 2);
    let mut last: Option<(i64, f64)> = None;
    for span in spans {
        let Some((lo, hi)) = value(span) else {
            continue;
        };
        if let Some((t, _)) = last
            && span.first_us - t > gap_us
        {
            out.push(None);
        }
        if span.readings == 1 || lo == hi {
            last = Some((span.first_us, lo));
            out.push(last);
            continue;
        }
        // Coming from above, the low extreme is met first; from below, the high.
        let falling = last.is_some_and(|(_, v)| v > (lo + hi) / 2.0);
        let (a, b) = if falling { (hi, lo) } else { (lo, hi) };
        out.push(Some((span.first_us, a)));
        last = Some((span.last_us, b));
        out.push(last);
    }
    out
}

/// A back-analysis fits at most this many readings, so that its cost does not
/// grow with the history (about a millisecond of model work per reading).
pub const FITTED_AT_MOST: usize = 1_000;
/// Readings sampled from a long history are at least this far apart (µs), as
/// the back-analysis was made and tested for (its residual takes the caisson to
/// creep at its balance between two readings that moved; between a 10-minute
/// feed's readings it hangs and falls instead, which skews the fit).
pub const SAMPLED_APART_US: i64 = 12 * 3_600_000_000;

/// How far apart (µs) the readings a back-analysis fits are taken, of `readings`
/// counted readings over `span_us` (the first to the latest): `None` when they
/// are few enough to fit every one; else an even sample in time, the first and
/// the latest among them, each next the first reading at least this long after
/// the one before, each standing for itself and the readings after it up to the
/// next (the store's `surveys_apart`). At most [`FITTED_AT_MOST`] in all: at most
/// `span_us / apart` steps after the first, and the latest.
pub fn sampled_apart_us(readings: i64, span_us: i64) -> Option<i64> {
    let most = FITTED_AT_MOST as i64;
    (readings > most).then(|| (span_us / (most - 2)).max(SAMPLED_APART_US))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn span(first_us: i64, last_us: i64, readings: i64, depth_m: (f64, f64)) -> Span {
        Span {
            first_us,
            last_us,
            readings,
            depth_m,
            ks: None,
            excavated_m3: None,
        }
    }

    #[test]
    fn a_window_is_read_reading_by_reading_while_they_fit_two_to_a_column() {
        assert_eq!(span_us(3_600_000_000, 2 * CHART_COLUMNS), 1);
        let year_us = 365 * 86_400 * 1_000_000;
        let s = span_us(year_us, 52_560);
        assert!(year_us / s < CHART_COLUMNS && year_us / s >= CHART_COLUMNS - 1);
    }

    #[test]
    fn a_line_keeps_both_extremes_of_each_span_and_breaks_at_a_gap() {
        let spans = [
            span(0, 9, 5, (1.0, 2.0)),
            span(10, 19, 5, (2.0, 7.5)),
            span(100, 100, 1, (8.0, 8.0)),
        ];
        let line = line(&spans, 50, |s| Some(s.depth_m));
        assert_eq!(
            line,
            vec![
                Some((0, 1.0)),
                Some((9, 2.0)),
                Some((10, 2.0)),
                Some((19, 7.5)),
                None,
                Some((100, 8.0)),
            ]
        );
    }

    #[test]
    fn a_line_meets_the_high_extreme_first_when_it_comes_from_above() {
        let spans = [span(0, 0, 1, (9.0, 9.0)), span(1, 5, 3, (1.0, 8.0))];
        let line = line(&spans, 50, |s| Some(s.depth_m));
        assert_eq!(line[1..], [Some((1, 8.0)), Some((5, 1.0))]);
    }

    #[test]
    fn a_back_analysis_samples_at_most_1000_readings_of_a_long_history_12_hours_apart() {
        let ten_min = 600_000_000;
        assert_eq!(sampled_apart_us(1_000, 999 * ten_min), None);
        // Ten days of a 10-minute feed: 12 hours apart.
        assert_eq!(
            sampled_apart_us(1_440, 1_439 * ten_min),
            Some(SAMPLED_APART_US)
        );
        for n in [1_001, 20_000, 52_560, 1_000_000] {
            let span = (n - 1) * ten_min;
            let apart = sampled_apart_us(n, span).unwrap();
            assert!(apart >= SAMPLED_APART_US, "{n}");
            // The first, then steps at least `apart` long, and the latest.
            assert!(span / apart + 2 <= FITTED_AT_MOST as i64, "{n}: {apart}");
        }
    }
}
