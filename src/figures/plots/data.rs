//! Preparing data for drawing: what is plottable, the range it spans, and reducing big series
//! to what a pixel grid can show.

/// Largest magnitude drawn; bigger values are counted as skipped.
const MAX_ABS: f64 = 1e100;

/// Finite and no bigger than [`MAX_ABS`]: far-off values would overflow the pixel arithmetic.
pub(super) fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS
}

/// The plottable pairs of `it`; the others are counted in `skipped`.
pub(super) fn finite_pairs(
    it: impl Iterator<Item = (f64, f64)>,
    skipped: &mut usize,
) -> Vec<(f64, f64)> {
    let mut out = Vec::with_capacity(it.size_hint().0);
    for (x, y) in it {
        if plottable(x) && plottable(y) {
            out.push((x, y));
        } else {
            *skipped += 1;
        }
    }
    out
}

/// The grey note saying how many `what` were left out, if any.
pub(super) fn skipped_note(skipped: usize, what: &str) -> Option<String> {
    match skipped {
        0 => None,
        1 => Some(format!("1 of the {what} is not finite: not shown")),
        n => Some(format!("{n} {what} not finite or out of range: not shown")),
    }
}

/// Running min / max of finite values.
#[derive(Debug, Clone, Copy)]
pub(super) struct Extent {
    pub(super) lo: f64,
    pub(super) hi: f64,
}

impl Default for Extent {
    fn default() -> Self {
        Extent {
            lo: f64::INFINITY,
            hi: f64::NEG_INFINITY,
        }
    }
}

impl Extent {
    /// Widen to take in `v`, unless it is not [`plottable`].
    pub(super) fn add(&mut self, v: f64) {
        if plottable(v) {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    /// No value added yet.
    pub(super) fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// Pad by `frac` of the span on both sides. A single value `v` becomes `v ± 10 % of |v|`
    /// (or `± unit_if_zero / 2` at zero); no value gives `[0, unit_if_zero]`.
    pub(super) fn padded(&self, frac: f64, unit_if_zero: f64) -> (f64, f64) {
        self.pad(frac, frac, unit_if_zero, false)
    }

    /// Like [`Extent::padded`] but a single value is padded by `± unit / 2` (for times, indices).
    pub(super) fn padded_abs(&self, frac: f64, unit: f64) -> (f64, f64) {
        self.pad(frac, frac, unit, true)
    }

    /// Pad only the top (for axes that start at zero).
    pub(super) fn padded_hi(&self, frac: f64, unit_if_zero: f64) -> (f64, f64) {
        self.pad(0.0, frac, unit_if_zero, false)
    }

    fn pad(&self, f_lo: f64, f_hi: f64, unit: f64, abs: bool) -> (f64, f64) {
        if self.is_empty() {
            return (0.0, unit);
        }
        let (lo, hi) = (self.lo, self.hi);
        let mag = lo.abs().max(hi.abs());
        let span = hi - lo;
        if span <= mag * 1e-9 || span <= f64::MIN_POSITIVE {
            let mid = lo / 2.0 + hi / 2.0;
            let h = if abs || mid == 0.0 {
                unit / 2.0
            } else {
                mid.abs() * 0.1
            };
            return (mid - h, mid + h);
        }
        (lo - span * f_lo, hi + span * f_hi)
    }
}

/// Reduce `pts` to at most two points per column of `columns` equal slices of `[x0, x1]`: the
/// lowest and the highest y of the column, in x order. Columns are visited left to right, so the
/// result is a valid polyline even for unsorted x. Small inputs are returned as they are.
pub(super) fn minmax_decimate(
    pts: &[(f64, f64)],
    x0: f64,
    x1: f64,
    columns: usize,
) -> Vec<(f64, f64)> {
    minmax_reduce(pts.iter().copied(), pts.len(), x0, x1, columns)
}

/// [`minmax_decimate`] over an iterator of `len` points, so that a huge trace need not be
/// copied first.
pub(super) fn minmax_reduce(
    pts: impl Iterator<Item = (f64, f64)>,
    len: usize,
    x0: f64,
    x1: f64,
    columns: usize,
) -> Vec<(f64, f64)> {
    let columns = columns.max(1);
    let span = x1 - x0;
    if len <= 2 * columns || !(span.is_finite() && span > 0.0) {
        return pts.collect();
    }
    // (min point, max point) per column.
    type MinMax = Option<((f64, f64), (f64, f64))>;
    let mut cols: Vec<MinMax> = vec![None; columns];
    let scale = columns as f64 / span;
    for p in pts {
        let c = (((p.0 - x0) * scale) as usize).min(columns - 1);
        match &mut cols[c] {
            None => cols[c] = Some((p, p)),
            Some((lo, hi)) => {
                if p.1 < lo.1 {
                    *lo = p;
                }
                if p.1 > hi.1 {
                    *hi = p;
                }
            }
        }
    }
    let mut out = Vec::with_capacity(2 * columns);
    for (lo, hi) in cols.into_iter().flatten() {
        if lo == hi {
            out.push(lo);
        } else if lo.0 <= hi.0 {
            out.push(lo);
            out.push(hi);
        } else {
            out.push(hi);
            out.push(lo);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[expect(
        clippy::float_cmp,
        reason = "the reduction copies values; the test checks they are the same values"
    )]
    fn reduction_keeps_extremes_in_x_order() {
        // A sawtooth of 10 000 points over 10 columns: each column keeps its min and max.
        let pts: Vec<(f64, f64)> = (0..10_000)
            .map(|i| (f64::from(i), f64::from(i % 100)))
            .collect();
        let reduced = minmax_decimate(&pts, 0.0, 10_000.0, 10);
        assert_eq!(reduced.len(), 20);
        assert!(reduced.windows(2).all(|w| w[0].0 <= w[1].0));
        assert!(reduced.iter().filter(|p| p.1 == 99.0).count() == 10);
        assert!(reduced.iter().filter(|p| p.1 == 0.0).count() == 10);
        // Small inputs and a degenerate range pass through unchanged.
        assert_eq!(
            minmax_decimate(&pts[..15], 0.0, 1.0, 10),
            pts[..15].to_vec()
        );
        assert_eq!(minmax_decimate(&pts, 5.0, 5.0, 10).len(), pts.len());
    }

    #[test]
    fn extents_pad_single_values_and_skip_non_finite() {
        let mut e = Extent::default();
        assert_eq!(e.padded(0.1, 2.0), (0.0, 2.0));
        e.add(f64::NAN);
        e.add(1e300);
        assert!(e.is_empty());
        e.add(5.0);
        assert_eq!(e.padded(0.1, 2.0), (4.5, 5.5));
        assert_eq!(e.padded_abs(0.1, 2.0), (4.0, 6.0));
        e.add(15.0);
        assert_eq!(e.padded(0.1, 2.0), (4.0, 16.0));
        assert_eq!(e.padded_hi(0.1, 2.0), (5.0, 16.0));
    }
}
