//! Locating an event to a tolerance: the first instant (or amount) at which a
//! condition starts to hold, bracketed by one point where it does not and one
//! where it does.

/// Shrinks `[lo, hi]` (each `(x, margin)`) to `tol` around the first event and
/// returns its upper end. There is no event at `lo` and one at `hi`; `probe(x)` tells
/// whether there is one at `x`, and a margin, continuous in `x`, that is ideally
/// ≥ 0 without the event and ≤ 0 with it. The event test alone decides which side
/// of the event a probe is on, so the result is bisection's to `tol` whatever the
/// margins; they only choose where to probe: Brent's method (zeroin: inverse
/// quadratic and secant steps, bisection where those would not gain), which takes
/// a handful of probes where bisection takes twenty or more.
pub fn locate(
    tol: f64,
    lo: (f64, f64),
    hi: (f64, f64),
    mut probe: impl FnMut(f64) -> (bool, f64),
) -> f64 {
    let half = 0.5 * tol;
    // `b` is the best estimate so far, `c` the end of the bracket across the event
    // from it, `a` the estimate before `b`; `eb`, `ec` tell which side is the event.
    let (mut a, mut fa) = lo;
    let (mut b, mut fb, mut eb) = (hi.0, hi.1, true);
    let (mut c, mut fc, mut ec) = (a, fa, false);
    let mut d = b - a;
    let mut e = d;
    loop {
        if eb == ec {
            (c, fc, ec) = (a, fa, !eb);
            d = b - a;
            e = d;
        }
        if fc.abs() < fb.abs() {
            (a, fa) = (b, fb);
            (b, fb, c, fc) = (c, fc, b, fb);
            (eb, ec) = (ec, eb);
        }
        let xm = 0.5 * (c - b);
        if xm.abs() <= half {
            break;
        }
        // A zero margin without an event says nothing about the slope: bisect then.
        if e.abs() >= half && fa.abs() > fb.abs() && fb != 0.0 && fc != 0.0 {
            let s = fb / fa;
            let (mut p, mut q) = if a == c {
                (2.0 * xm * s, 1.0 - s)
            } else {
                let (q, r) = (fa / fc, fb / fc);
                (
                    s * (2.0 * xm * q * (q - r) - (b - a) * (r - 1.0)),
                    (q - 1.0) * (r - 1.0) * (s - 1.0),
                )
            };
            if p > 0.0 {
                q = -q;
            } else {
                p = -p;
            }
            let last = e;
            e = d;
            if 2.0 * p < 3.0 * xm * q - (half * q).abs() && p < (0.5 * last * q).abs() {
                d = p / q;
            } else {
                d = xm;
                e = d;
            }
        } else {
            d = xm;
            e = d;
        }
        (a, fa) = (b, fb);
        b += if d.abs() > half { d } else { half.copysign(xm) };
        (eb, fb) = probe(b);
    }
    if eb { b } else { c }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `locate` on an event at `root` with `margin`, counting the probes.
    fn run(root: f64, margin: impl Fn(f64) -> f64, lo: f64, hi: f64) -> (f64, usize) {
        let mut probes = 0;
        let x = locate(1e-7, (lo, margin(lo)), (hi, margin(hi)), |x| {
            probes += 1;
            (x >= root, margin(x))
        });
        (x, probes)
    }

    #[test]
    fn the_upper_end_is_within_the_tolerance_above_the_event() {
        type Margin = fn(f64) -> f64;
        let cases: [(f64, Margin); 4] = [
            // smooth: a blade nearing a layer boundary
            (0.3, |x| 0.3 - x),
            (0.3, |x| (0.3 - x) * (1.0 + 5.0 * x * x)),
            // a slide from rest that stops again: 0 at the start, a hump, then down
            (0.5f64.sqrt(), |x| x * (0.5 - x * x)),
            // a margin that says nothing: bisection's result all the same
            (0.3, |_| 1.0),
        ];
        for (root, margin) in cases {
            let (x, probes) = run(root, margin, 0.0, 1.0);
            assert!(x >= root && x - root <= 1e-7, "{x} vs {root}");
            // Bisection's 24 plus a few where the margin misleads.
            assert!(probes <= 30, "{probes} probes for {root}");
        }
    }

    #[test]
    fn a_smooth_margin_takes_a_handful_of_probes() {
        let (x, probes) = run(0.3, |x| (0.3 - x) * (1.0 + 5.0 * x * x), 0.0, 1.0);
        assert!(x >= 0.3 && x - 0.3 <= 1e-7);
        assert!(probes <= 8, "{probes}");
    }
}
