//! Axes: the range shown, where the ticks go and how their labels read. Linear axes get
//! "nice" steps (1, 2, 2.5, 5 × 10ⁿ); time axes get calendar steps from [`super::time_axis`].

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};

use super::time_axis::{TimeStep, time_label, widened_time_range};

/// How tick values are written.
#[derive(Debug, Clone, Copy, PartialEq)]
enum TickFormat {
    /// Fixed decimals, or scientific with this many decimals when `sci`.
    Number { decimals: usize, sci: bool },
    /// A UTC date or time, as fine as the tick step needs.
    Time(TimeStep),
}

/// One axis of a plot: its range, its ticks and their format.
#[derive(Debug, Clone)]
pub(super) struct Axis {
    pub(super) lo: f64,
    pub(super) hi: f64,
    pub(super) ticks: Vec<f64>,
    format: TickFormat,
}

impl Axis {
    /// A linear axis with "nice" ticks (1, 2, 2.5, 5 × 10ⁿ); `integer` keeps steps ≥ 1.
    pub(super) fn linear((lo, hi): (f64, f64), integer: bool) -> Axis {
        let (lo, hi) = sane_range(lo, hi);
        let mut step = nice_step((hi - lo) / 6.0);
        if integer {
            step = step.max(1.0).round();
        }
        let ticks = ticks_from(lo, hi, step);
        let mag = lo.abs().max(hi.abs());
        let sci = mag >= 1e6 || (mag < 1e-3 && mag > 0.0);
        let decimals = if sci {
            decimals_for(step / 10f64.powf(mag.log10().floor()))
        } else {
            decimals_for(step)
        };
        Axis {
            lo,
            hi,
            ticks,
            format: TickFormat::Number { decimals, sci },
        }
    }

    /// A time axis over `[lo, hi]` unix seconds with calendar-aligned ticks (UTC), widened
    /// about its middle where needed so that it carries at least three labelled ticks.
    pub(super) fn time(lo: f64, hi: f64) -> Axis {
        let (lo, hi) = sane_range(lo, hi);
        let (lo, hi, step, ticks) = widened_time_range(lo, hi);
        Axis {
            lo,
            hi,
            ticks,
            format: TickFormat::Time(step),
        }
    }

    /// The tick label writer. It owns a copy of the format so that it can outlive the axis
    /// (plotters keeps it while drawing the mesh).
    pub(super) fn formatter(&self) -> impl Fn(&f64) -> String + use<> {
        let format = self.format;
        move |v: &f64| match format {
            TickFormat::Number {
                decimals,
                sci: false,
            } => {
                let s = format!("{v:.decimals$}");
                // "-0.00" would read as a value below zero.
                if s.trim_start_matches('-')
                    .chars()
                    .all(|c| c == '0' || c == '.')
                {
                    format!("{:.decimals$}", 0.0)
                } else {
                    s.replace('-', "−")
                }
            }
            TickFormat::Number {
                decimals,
                sci: true,
            } => {
                if *v == 0.0 {
                    "0".to_string()
                } else {
                    format!("{v:.decimals$e}").replace('-', "−")
                }
            }
            TickFormat::Time(step) => time_label(*v, step),
        }
    }

    /// The axis as a plotters coordinate.
    pub(super) fn range(&self) -> TickRange {
        TickRange {
            lo: self.lo,
            hi: self.hi,
            ticks: self.ticks.clone(),
        }
    }

    /// The axis as a plotters coordinate that runs on to `top` (when above `hi`) with no
    /// ticks past `hi`: room reserved above the data, e.g. for the legend.
    pub(super) fn range_up_to(&self, top: f64) -> TickRange {
        let hi = if top.is_finite() && top > self.hi {
            top
        } else {
            self.hi
        };
        TickRange {
            lo: self.lo,
            hi,
            ticks: self.ticks.clone(),
        }
    }
}

/// A linear f64 coordinate whose grid lines and labels sit exactly at our own `ticks`
/// (plotters' own key points would ignore the calendar and our nice steps).
#[derive(Debug, Clone)]
pub(super) struct TickRange {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
}

impl Ranged for TickRange {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        let f = (v - self.lo) / (self.hi - self.lo);
        let px = f64::from(limit.0) + f * f64::from(limit.1 - limit.0);
        // `as` saturates (and maps NaN to 0); the clamp keeps far-off points from overflowing
        // the backend's i32 arithmetic.
        px.round().clamp(-1e7, 1e7) as i32
    }

    fn key_points<H: KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }

    fn range(&self) -> std::ops::Range<f64> {
        self.lo..self.hi
    }
}

/// A finite range with lo < hi and a span the f64 grid can resolve.
fn sane_range(lo: f64, hi: f64) -> (f64, f64) {
    let (lo, hi) = if lo.is_finite() && hi.is_finite() && lo < hi {
        (lo, hi)
    } else {
        (0.0, 1.0)
    };
    let mag = lo.abs().max(hi.abs());
    if hi - lo < mag * 1e-12 {
        let mid = lo / 2.0 + hi / 2.0;
        let h = mid.abs().max(1e-300) * 1e-6;
        return (mid - h, mid + h);
    }
    (lo, hi)
}

/// Fewest decimals (≤ 9) that write every multiple of `step` exactly.
fn decimals_for(step: f64) -> usize {
    if !(step.is_finite() && step > 0.0) {
        return 0;
    }
    (0..9)
        .find(|&d| {
            let v = step * 10f64.powi(d);
            (v - v.round()).abs() <= v * 1e-6
        })
        .map_or(9, |d| d as usize)
}

/// The smallest of 1, 2, 2.5, 5 × 10ⁿ that is at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let mag = 10f64.powf(raw.log10().floor());
    let norm = raw / mag;
    let m = if norm <= 1.0 {
        1.0
    } else if norm <= 2.0 {
        2.0
    } else if norm <= 2.5 {
        2.5
    } else if norm <= 5.0 {
        5.0
    } else {
        10.0
    };
    m * mag
}

/// The multiples of `step` in `[lo, hi]` (at most 40), or the two ends if there are none.
fn ticks_from(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if !(step.is_finite() && step > 0.0) {
        return vec![lo, hi];
    }
    let first = (lo / step).ceil();
    for i in 0..40 {
        let v = (first + f64::from(i)) * step;
        if v > hi + step * 1e-9 {
            break;
        }
        // Snap rounding noise at zero so that the label reads "0", not "−0".
        let v = if v.abs() < step * 1e-9 { 0.0 } else { v };
        if out.last() != Some(&v) && v >= lo - step * 1e-9 {
            out.push(v.clamp(lo, hi));
        }
    }
    if out.is_empty() {
        out.push(lo);
        out.push(hi);
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn nice_ticks() {
        let a = Axis::linear((0.0, 1.0), false);
        assert_eq!(a.ticks, vec![0.0, 0.2, 0.4, 0.6000000000000001, 0.8, 1.0]);
        let f = a.formatter();
        assert_eq!(f(&0.6000000000000001), "0.6");
        let d = Axis::linear((6.0, 19.0), false);
        assert_eq!(d.ticks, vec![7.5, 10.0, 12.5, 15.0, 17.5]);
        assert_eq!(d.formatter()(&7.5), "7.5");
        assert_eq!(d.formatter()(&10.0), "10.0");
        let b = Axis::linear((-0.004, 0.004), false);
        assert_eq!(b.formatter()(&-0.002), "−0.002");
        assert_eq!(b.formatter()(&-1e-12), "0.000");
        let b = Axis::linear((-4e-5, 4e-5), false);
        assert_eq!(b.formatter()(&-2e-5), "−2e−5");
        assert_eq!(b.formatter()(&0.0), "0");
        let c = Axis::linear((0.5, 20.5), true);
        assert!(c.ticks.iter().all(|t| t.fract() == 0.0));
    }

    #[test]
    fn degenerate_ranges_still_get_ticks() {
        for (lo, hi) in [(f64::NAN, 1.0), (1.0, 1.0), (2.0, 1.0), (1e15, 1e15 + 1e-3)] {
            let a = Axis::linear((lo, hi), false);
            assert!(a.lo < a.hi, "{lo} {hi}");
            assert!(a.ticks.len() >= 2, "{lo} {hi}: {:?}", a.ticks);
            assert!(a.ticks.iter().all(|t| (a.lo..=a.hi).contains(t)));
        }
    }
}
