//! Server-rendered SVG plots for rrlab (issue 5).
//!
//! Every public function here is a pure function from plain input structs to a complete,
//! self-contained SVG document (`<svg …>…</svg>`, [`WIDTH_PX`] × [`HEIGHT_PX`] with a `viewBox`,
//! an accessible `<title>` and `role="img"`). They never panic: non-finite or absurdly large
//! values (|v| > 1e100) are left out and counted in a grey note at the top right, an input with
//! nothing left to draw gives a framed plot with a "no data" note, and mismatched column lengths
//! give a [`PlotError::LengthMismatch`]. As a last line of defence, a panic inside the drawing
//! library is caught and returned as [`PlotError::Internal`] (with `panic = "unwind"`).
//!
//! Text: plotters is built without its `ttf` / `ab_glyph` features, so it measures text with its
//! built-in *naive* estimate (≈ 0.57 × font size per byte of UTF-8, 1 × font size high), which
//! needs no font files or fontconfig at run time. The SVG backend writes real `<text>` elements
//! with `text-anchor`, so the viewer's own `sans-serif` font draws them and the estimate only
//! sizes the legend box and the label areas. Do not enable plotters' `ttf` feature anywhere in
//! the dependency tree (it would load system fonts through font-kit/fontconfig).
//!
//! Big traces are reduced before drawing: lines keep the minimum and the maximum of every pixel
//! column (so peaks survive), marker series keep the minimum and maximum of every 4-pixel
//! column. A 1,000,000-sample pendulum trace renders to ≈ 20 KB.
//!
//! Colours are the Okabe–Ito colour-blind-safe palette (yellow left out: too pale on white).

use std::fmt::Write as _;
use std::panic::{AssertUnwindSafe, catch_unwind};

use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint};
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};

/// Width of every plot in pixels (the SVG also carries a `viewBox`, so it scales).
pub const WIDTH_PX: u32 = 720;
/// Height of every plot in pixels.
pub const HEIGHT_PX: u32 = 420;

/// Why a plot could not be rendered.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum PlotError {
    /// Two columns that must pair up value by value have different lengths.
    #[error("{series}: `{field}` has {found} values but `{reference}` has {expected}")]
    LengthMismatch {
        /// Which plot and series (e.g. `coast-down speed, run "warm 1"`).
        series: String,
        /// The column whose length is wrong.
        field: &'static str,
        /// The column it must match.
        reference: &'static str,
        /// Length of `reference`.
        expected: usize,
        /// Length of `field`.
        found: usize,
    },
    /// The drawing library reported an error.
    #[error("drawing the plot failed: {0}")]
    Drawing(String),
    /// The drawing library panicked (a bug; the input is echoed nowhere).
    #[error("internal error while drawing the plot: {0}")]
    Internal(String),
}

impl<E: std::error::Error + Send + Sync> From<DrawingAreaErrorKind<E>> for PlotError {
    fn from(e: DrawingAreaErrorKind<E>) -> Self {
        PlotError::Drawing(e.to_string())
    }
}

/// One half-swing of a pendulum run, for [`pendulum_apparent_cr`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingPoint {
    /// Half-swing length d: distance rolled between two turning points, in metres.
    pub length_m: f64,
    /// Apparent rolling-resistance coefficient of that half-swing (dimensionless, e.g. 0.0065).
    pub apparent_cr: f64,
}

/// The fitted pendulum model `Cr(d) = Cr1 + ℓ2 / d`, with the 2 × 2 block of the parameter
/// covariance so that the plot can draw a pointwise 95 % confidence band:
/// `Cr(d) ± t_95 · sqrt(var_cr1 + var_l2_m2 / d² + 2 · cov_cr1_l2_m / d)`.
/// Set the variances to `NaN` to draw the curve without a band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrCurve {
    /// Steady-state coefficient Cr1 (dimensionless).
    pub cr1: f64,
    /// Transient length ℓ2 = Cr2 · L_cp, in metres.
    pub l2_m: f64,
    /// Variance of Cr1 (dimensionless²).
    pub var_cr1: f64,
    /// Variance of ℓ2, in m².
    pub var_l2_m2: f64,
    /// Covariance of Cr1 and ℓ2, in m (typically strongly negative).
    pub cov_cr1_l2_m: f64,
    /// Two-sided 95 % Student-t quantile for the fit's degrees of freedom (1.96 for many).
    pub t_95: f64,
}

/// One coast-down run for [`coastdown_speed`]; all columns have the length of `time_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedRun {
    /// Legend text, e.g. `"run 2 (warm, 6 kN)"`.
    pub label: String,
    /// Sample times since the start of the run, in seconds.
    pub time_s: Vec<f64>,
    /// Measured speed at each sample, in m/s (shown in km/h).
    pub measured_speed_m_s: Vec<f64>,
    /// Speed given by the fitted model at each sample, in m/s, if a fit exists.
    pub fitted_speed_m_s: Option<Vec<f64>>,
}

/// A fitted force-vs-speed curve of one coast-down run for [`coastdown_force`].
/// `force_n` has the length of `speed_m_s`; `lo_n` and `hi_n` (the pointwise 95 % confidence
/// band) have that length too, or are both empty for a curve without a band.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceCurve {
    /// Legend text, e.g. `"run 1"` or `"road load"`.
    pub label: String,
    /// Speeds at which the curve is evaluated, in m/s (shown in km/h); any order.
    pub speed_m_s: Vec<f64>,
    /// Fitted resistance force at each speed, in newtons.
    pub force_n: Vec<f64>,
    /// Lower end of the 95 % confidence band at each speed, in newtons.
    pub lo_n: Vec<f64>,
    /// Upper end of the 95 % confidence band at each speed, in newtons.
    pub hi_n: Vec<f64>,
}

/// One result in a tyre's history, for [`history`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// When the run was measured, in seconds since 1970-01-01T00:00:00Z (axis labels in UTC).
    pub time_unix_s: f64,
    /// Steady-state rolling-resistance coefficient, in N/kN (= 1000 · Cr).
    pub value_n_per_kn: f64,
    /// Lower end of its 95 % interval, in N/kN (`NaN` to draw no bar).
    pub lo_n_per_kn: f64,
    /// Upper end of its 95 % interval, in N/kN (`NaN` to draw no bar).
    pub hi_n_per_kn: f64,
}

/// The history of one method (pendulum, drum, vehicle, external, …) for [`history`].
#[derive(Debug, Clone, PartialEq)]
pub struct HistorySeries {
    /// Legend text: the method, e.g. `"pendulum"`.
    pub label: String,
    /// Results, in any order.
    pub points: Vec<HistoryPoint>,
}

// ---------------------------------------------------------------------------------------------
// Public plots
// ---------------------------------------------------------------------------------------------

/// Pendulum angle vs time, with the turning points marked.
///
/// `time_s` and `angle_rad` are the trace columns (same length, any size: the line is reduced
/// to the min and max of each pixel column); `turning_points` are `(t_s, angle_rad)` pairs.
pub fn pendulum_trace(
    time_s: &[f64],
    angle_rad: &[f64],
    turning_points: &[(f64, f64)],
) -> Result<String, PlotError> {
    check_len(
        "pendulum trace",
        "angle_rad",
        angle_rad.len(),
        "time_s",
        time_s.len(),
    )?;
    guarded(|| {
        // The trace may be huge: stream over it twice instead of copying it.
        let trace = || {
            time_s
                .iter()
                .copied()
                .zip(angle_rad.iter().copied())
                .filter(|&(x, y)| plottable(x) && plottable(y))
        };
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        let mut n_trace = 0usize;
        for (x, y) in trace() {
            n_trace += 1;
            xr.add(x);
            yr.add(y);
        }
        let mut skipped = time_s.len() - n_trace;
        let tps = finite_pairs(turning_points.iter().copied(), &mut skipped);
        for &(x, y) in &tps {
            xr.add(x);
            yr.add(y);
        }
        let empty = n_trace == 0 && tps.is_empty();
        let x = Axis::linear(xr.padded(0.0, 1.0), false);
        let y = Axis::linear(yr.padded(0.08, 0.1), false);
        let spec = Spec {
            title: "Pendulum angle vs time",
            x_desc: "time t (s)",
            y_desc: "angle θ (rad)",
            x,
            y,
            notes: skipped_note(skipped, "values"),
            empty,
            legend: Some(SeriesLabelPosition::UpperRight),
        };
        render(spec, |chart, plot_w| {
            let (x0, x1) = chart_x_range(chart);
            if n_trace > 0 {
                let line = minmax_reduce(trace(), n_trace, x0, x1, plot_w.max(1));
                let c = palette(0);
                chart
                    .draw_series(std::iter::once(PathElement::new(line, c.stroke_width(SU))))?
                    .label("angle θ")
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20 * S, y)], c.stroke_width(2 * SU))
                    });
            }
            if !tps.is_empty() {
                let marks = minmax_decimate(&tps, x0, x1, (plot_w / 4).max(1));
                let c = palette(1);
                chart
                    .draw_series(marks.into_iter().map(|p| Circle::new(p, 4 * S, c.filled())))?
                    .label("turning points")
                    .legend(move |(x, y)| Circle::new((x + 10 * S, y), 4 * S, c.filled()));
            }
            Ok(())
        })
    })
}

/// Apparent Cr per half-swing vs half-swing length d (points, in N/kN), the fitted curve
/// `Cr1 + ℓ2 / d` with its pointwise 95 % band for `d ≥ L_cp` (see [`CrCurve`]), and a vertical
/// marker at `d = contact_patch_m` (L_cp, metres; not drawn when not finite and positive).
pub fn pendulum_apparent_cr(
    swings: &[SwingPoint],
    fit: Option<CrCurve>,
    contact_patch_m: f64,
) -> Result<String, PlotError> {
    guarded(|| {
        let mut skipped = 0usize;
        let pts = finite_pairs(
            swings.iter().map(|s| (s.length_m, s.apparent_cr * 1000.0)),
            &mut skipped,
        );
        let l_cp =
            (contact_patch_m.is_finite() && contact_patch_m > 0.0 && contact_patch_m < 1e100)
                .then_some(contact_patch_m);
        let fit = fit.filter(|f| {
            [f.cr1, f.l2_m]
                .iter()
                .all(|v| v.is_finite() && v.abs() < 1e100)
        });

        let mut xr = Extent::default();
        xr.add(0.0);
        for &(x, _) in &pts {
            xr.add(x);
        }
        if let Some(l) = l_cp {
            xr.add(l * 1.2);
        }
        let x_hi = if xr.hi > 0.0 { xr.hi * 1.05 } else { 1.0 };
        // The curve starts at L_cp (the model holds for d ≥ L_cp), or at the shortest swing.
        let d_min_pts = pts
            .iter()
            .map(|p| p.0)
            .filter(|&d| d > 0.0)
            .fold(f64::INFINITY, f64::min);
        let d_start = l_cp
            .or(d_min_pts.is_finite().then_some(d_min_pts))
            .unwrap_or(x_hi * 0.1);
        let (curve, band) = match fit {
            Some(f) if d_start < x_hi => cr_curve(&f, d_start, x_hi),
            _ => (Vec::new(), Vec::new()),
        };

        let mut yr = Extent::default();
        for &(_, y) in pts.iter().chain(curve.iter()) {
            yr.add(y);
        }
        // The band may widen the y range, but by no more than the data span on either side.
        let core = yr.padded(0.0, 0.5);
        let span = core.1 - core.0;
        for &(_, lo, hi) in &band {
            yr.add(lo.max(core.0 - span));
            yr.add(hi.min(core.1 + span));
        }
        let empty = pts.is_empty() && curve.is_empty();
        let x = Axis::linear((0.0, x_hi), false);
        let y = Axis::linear(yr.padded(0.12, 0.5), false);
        let (y0, y1) = (y.lo, y.hi);
        let spec = Spec {
            title: "Apparent rolling resistance per half-swing",
            x_desc: "half-swing length d (m)",
            y_desc: "apparent Cr (N/kN)",
            x,
            y,
            notes: skipped_note(skipped, "swings"),
            empty,
            legend: Some(SeriesLabelPosition::UpperRight),
        };
        render(spec, |chart, _| {
            if let Some(l) = l_cp {
                // Shade the region d < L_cp where the model does not hold.
                chart.draw_series(std::iter::once(Rectangle::new(
                    [(0.0, y0), (l, y1)],
                    GREY_SHADE.filled(),
                )))?;
            }
            if !band.is_empty() {
                let c = palette(0);
                let mut poly: Vec<(f64, f64)> = band
                    .iter()
                    .map(|&(d, _, hi)| (d, hi.clamp(y0, y1)))
                    .collect();
                poly.extend(band.iter().rev().map(|&(d, lo, _)| (d, lo.clamp(y0, y1))));
                chart
                    .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))?
                    .label("95 % confidence band")
                    .legend(move |(x, y)| {
                        Rectangle::new(
                            [(x, y - 5 * S), (x + 20 * S, y + 5 * S)],
                            c.mix(0.2).filled(),
                        )
                    });
            }
            if let (Some(f), false) = (fit, curve.is_empty()) {
                let c = palette(0);
                let clipped: Vec<(f64, f64)> =
                    curve.iter().map(|&(d, v)| (d, v.clamp(y0, y1))).collect();
                let label = format!(
                    "fit Cr1 + ℓ2/d: Cr1 = {:.2} N/kN, ℓ2 = {:.2} mm",
                    f.cr1 * 1000.0,
                    f.l2_m * 1000.0
                );
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        clipped,
                        c.stroke_width(2 * SU),
                    )))?
                    .label(label)
                    .legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 20 * S, y)], c.stroke_width(2 * SU))
                    });
            }
            if !pts.is_empty() {
                let (x0, x1) = chart_x_range(chart);
                let marks = minmax_decimate(&pts, x0, x1, 160);
                let c = palette(1);
                chart
                    .draw_series(marks.into_iter().map(|p| Circle::new(p, 4 * S, c.filled())))?
                    .label("half-swings")
                    .legend(move |(x, y)| Circle::new((x + 10 * S, y), 4 * S, c.filled()));
            }
            if let Some(l) = l_cp {
                let c = BLACK.mix(0.7);
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        vec![(l, y0), (l, y1)],
                        c.stroke_width(SU),
                    )))?
                    .label(format!("contact patch L_cp = {l:.3} m (shaded: d < L_cp)"))
                    .legend(move |(x, y)| {
                        PathElement::new(
                            vec![(x + 10 * S, y - 7 * S), (x + 10 * S, y + 7 * S)],
                            c.stroke_width(2 * SU),
                        )
                    });
            }
            Ok(())
        })
    })
}

/// Residuals vs swing index, drawn as stems from a zero line. `y_label` is the y-axis
/// description with its unit, e.g. `"energy residual (J)"`.
pub fn residuals(index: &[f64], residual: &[f64], y_label: &str) -> Result<String, PlotError> {
    check_len(
        "residuals",
        "residual",
        residual.len(),
        "index",
        index.len(),
    )?;
    guarded(|| {
        let mut skipped = 0usize;
        let pts = finite_pairs(
            index.iter().copied().zip(residual.iter().copied()),
            &mut skipped,
        );
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        yr.add(0.0);
        for &(x, y) in &pts {
            xr.add(x);
            yr.add(y);
        }
        // Symmetric about zero so that a bias is visible at a glance.
        let m = yr.lo.abs().max(yr.hi.abs());
        if m > 0.0 {
            yr.add(-m);
            yr.add(m);
        }
        // Half an index of room at both ends, so the first and last stems are off the frame.
        let (xlo, xhi) = xr.padded_abs(0.03, 1.0);
        let edge = if xr.is_empty() { 0.0 } else { 0.5 };
        let x = Axis::linear((xlo - edge, xhi + edge), true);
        let y = Axis::linear(yr.padded(0.08, 1.0), false);
        let spec = Spec {
            title: "Fit residuals",
            x_desc: "swing index",
            y_desc: y_label,
            x,
            y,
            notes: skipped_note(skipped, "residuals"),
            empty: pts.is_empty(),
            legend: None,
        };
        render(spec, |chart, _| {
            let (x0, x1) = chart_x_range(chart);
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(SU),
            )))?;
            let marks = minmax_decimate(&pts, x0, x1, 320);
            let c = palette(0);
            chart.draw_series(
                marks.iter().map(|&(x, y)| {
                    PathElement::new(vec![(x, 0.0), (x, y)], c.stroke_width(2 * SU))
                }),
            )?;
            chart.draw_series(marks.iter().map(|&p| Circle::new(p, 4 * S, c.filled())))?;
            Ok(())
        })
    })
}

/// Coast-down speed (km/h) vs time: measured samples as points, the fitted model as a line of
/// the same colour, one colour per run.
pub fn coastdown_speed(runs: &[SpeedRun]) -> Result<String, PlotError> {
    for r in runs {
        let series = format!("coast-down speed, run {:?}", r.label);
        check_len(
            &series,
            "measured_speed_m_s",
            r.measured_speed_m_s.len(),
            "time_s",
            r.time_s.len(),
        )?;
        if let Some(f) = &r.fitted_speed_m_s {
            check_len(
                &series,
                "fitted_speed_m_s",
                f.len(),
                "time_s",
                r.time_s.len(),
            )?;
        }
    }
    guarded(|| {
        let mut skipped = 0usize;
        let mut data = Vec::with_capacity(runs.len());
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        yr.add(0.0);
        for r in runs {
            let meas = finite_pairs(
                r.time_s
                    .iter()
                    .copied()
                    .zip(r.measured_speed_m_s.iter().map(|v| v * 3.6)),
                &mut skipped,
            );
            let fitted = r.fitted_speed_m_s.as_ref().map_or_else(Vec::new, |f| {
                finite_pairs(
                    r.time_s.iter().copied().zip(f.iter().map(|v| v * 3.6)),
                    &mut skipped,
                )
            });
            for &(x, y) in meas.iter().chain(fitted.iter()) {
                xr.add(x);
                yr.add(y);
            }
            data.push((r.label.as_str(), meas, fitted));
        }
        let empty = data.iter().all(|(_, m, f)| m.is_empty() && f.is_empty());
        if !empty {
            xr.add(0.0);
        }
        let spec = Spec {
            title: "Coast-down speed vs time (points: measured, lines: fitted)",
            x_desc: "time since start of run t (s)",
            y_desc: "speed v (km/h)",
            x: Axis::linear(xr.padded_hi(0.03, 1.0), false),
            y: Axis::linear(yr.padded_hi(0.05, 10.0), false),
            notes: skipped_note(skipped, "values"),
            empty,
            legend: Some(SeriesLabelPosition::UpperRight),
        };
        render(spec, |chart, plot_w| {
            let (x0, x1) = chart_x_range(chart);
            for (i, (label, meas, fitted)) in data.iter().enumerate() {
                let c = palette(i);
                let has_fit = !fitted.is_empty();
                if !meas.is_empty() {
                    let marks = minmax_decimate(meas, x0, x1, (plot_w / 5).max(1));
                    chart.draw_series(
                        marks
                            .into_iter()
                            .map(|p| Circle::new(p, 3 * S, c.mix(0.3).filled())),
                    )?;
                }
                if has_fit {
                    let line = minmax_decimate(fitted, x0, x1, plot_w.max(1));
                    chart.draw_series(std::iter::once(PathElement::new(
                        line,
                        c.stroke_width(2 * SU),
                    )))?;
                }
                if meas.is_empty() && !has_fit {
                    continue;
                }
                // A legend-only series: the glyph shows a point and, if fitted, the line.
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                    .label(label.to_string())
                    .legend(move |(x, y)| {
                        let w = if has_fit { 2 } else { 0 };
                        EmptyElement::at((x, y))
                            + PathElement::new(vec![(0, 0), (20 * S, 0)], c.stroke_width(w * SU))
                            + Circle::new((10 * S, 0), 4 * S, c.mix(0.3).filled())
                    });
            }
            Ok(())
        })
    })
}

/// Coast-down resistance force vs speed (km/h), one line per curve with its 95 % confidence
/// band shaded in the same colour.
pub fn coastdown_force(curves: &[ForceCurve]) -> Result<String, PlotError> {
    for c in curves {
        let series = format!("coast-down force, curve {:?}", c.label);
        let n = c.speed_m_s.len();
        check_len(&series, "force_n", c.force_n.len(), "speed_m_s", n)?;
        if !(c.lo_n.is_empty() && c.hi_n.is_empty()) {
            check_len(&series, "lo_n", c.lo_n.len(), "speed_m_s", n)?;
            check_len(&series, "hi_n", c.hi_n.len(), "speed_m_s", n)?;
        }
    }
    guarded(|| {
        let mut skipped = 0usize;
        let mut data = Vec::with_capacity(curves.len());
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        for c in curves {
            let mut line = finite_pairs(
                c.speed_m_s
                    .iter()
                    .map(|v| v * 3.6)
                    .zip(c.force_n.iter().copied()),
                &mut skipped,
            );
            line.sort_by(|a, b| a.0.total_cmp(&b.0));
            let mut band: Vec<(f64, f64, f64)> = Vec::new();
            if !c.lo_n.is_empty() {
                for ((v, lo), hi) in c.speed_m_s.iter().zip(&c.lo_n).zip(&c.hi_n) {
                    let v = v * 3.6;
                    if [v, *lo, *hi].iter().all(|x| plottable(*x)) {
                        band.push((v, lo.min(*hi), lo.max(*hi)));
                    }
                }
                band.sort_by(|a, b| a.0.total_cmp(&b.0));
            }
            for &(x, y) in &line {
                xr.add(x);
                yr.add(y);
            }
            for &(x, lo, hi) in &band {
                xr.add(x);
                yr.add(lo);
                yr.add(hi);
            }
            data.push((c.label.as_str(), line, band));
        }
        let empty = data.iter().all(|(_, l, b)| l.is_empty() && b.is_empty());
        if !empty {
            xr.add(0.0);
            yr.add(0.0);
        }
        let spec = Spec {
            title: "Coast-down resistance force vs speed (shaded: 95 % confidence band)",
            x_desc: "speed v (km/h)",
            y_desc: "resistance force F (N)",
            x: Axis::linear(xr.padded_hi(0.03, 10.0), false),
            y: Axis::linear(yr.padded_hi(0.1, 10.0), false),
            notes: skipped_note(skipped, "values"),
            empty,
            legend: Some(SeriesLabelPosition::UpperLeft),
        };
        render(spec, |chart, plot_w| {
            let (x0, x1) = chart_x_range(chart);
            for (i, (label, line, band)) in data.iter().enumerate() {
                let c = palette(i);
                if band.len() >= 2 {
                    let step = band.len().div_ceil(plot_w.max(1));
                    let thin: Vec<_> = band.iter().step_by(step.max(1)).copied().collect();
                    let mut poly: Vec<(f64, f64)> =
                        thin.iter().map(|&(x, _, hi)| (x, hi)).collect();
                    poly.extend(thin.iter().rev().map(|&(x, lo, _)| (x, lo)));
                    chart.draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))?;
                }
                if line.is_empty() && band.is_empty() {
                    continue;
                }
                let has_band = band.len() >= 2;
                let pts = minmax_decimate(line, x0, x1, plot_w.max(1));
                let single = pts.len() == 1;
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        pts.clone(),
                        c.stroke_width(2 * SU),
                    )))?
                    .label(label.to_string())
                    .legend(move |(x, y)| {
                        let a = if has_band { 0.2 } else { 0.0 };
                        EmptyElement::at((x, y))
                            + Rectangle::new([(0, -6 * S), (20 * S, 6 * S)], c.mix(a).filled())
                            + PathElement::new(vec![(0, 0), (20 * S, 0)], c.stroke_width(2 * SU))
                    });
                if single {
                    chart
                        .draw_series(pts.into_iter().map(|p| Circle::new(p, 3 * S, c.filled())))?;
                }
            }
            Ok(())
        })
    })
}

/// Steady-state coefficient (N/kN) ± its 95 % interval over time, one colour per method,
/// with dates (UTC) on the x axis.
pub fn history(series: &[HistorySeries]) -> Result<String, PlotError> {
    guarded(|| {
        let mut skipped = 0usize;
        let mut data = Vec::with_capacity(series.len());
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        for s in series {
            let mut pts: Vec<HistoryPoint> = Vec::with_capacity(s.points.len());
            for p in &s.points {
                if (MIN_UNIX_S..=MAX_UNIX_S).contains(&p.time_unix_s) && plottable(p.value_n_per_kn)
                {
                    pts.push(*p);
                } else {
                    skipped += 1;
                }
            }
            pts.sort_by(|a, b| a.time_unix_s.total_cmp(&b.time_unix_s));
            for p in &pts {
                xr.add(p.time_unix_s);
                yr.add(p.value_n_per_kn);
                if plottable(p.lo_n_per_kn) && plottable(p.hi_n_per_kn) {
                    yr.add(p.lo_n_per_kn);
                    yr.add(p.hi_n_per_kn);
                }
            }
            data.push((s.label.as_str(), pts));
        }
        let empty = data.iter().all(|(_, p)| p.is_empty());
        let legend_rows = data.iter().filter(|(_, p)| !p.is_empty()).count();
        // Head-room at the top for the legend so that it never hides a point.
        let (ylo, yhi) = yr.padded(0.08, 0.5);
        let head = (legend_rows as f64 * 19.0 + 14.0) / 300.0;
        let yhi = yhi + (yhi - ylo) * head.min(0.6);
        let (xlo, xhi) = xr.padded_abs(0.04, 4.0 * 86_400.0);
        let (xlo, xhi) = (xlo.max(MIN_UNIX_S), xhi.min(MAX_UNIX_S));
        let spec = Spec {
            title: "Steady-state rolling resistance over time (bars: 95 % interval)",
            x_desc: "date of run (UTC)",
            y_desc: "steady-state Cr (N/kN)",
            x: Axis::dates(xlo, xhi),
            y: Axis::linear((ylo, yhi), false),
            notes: skipped_note(skipped, "results"),
            empty,
            legend: Some(SeriesLabelPosition::UpperRight),
        };
        render(spec, |chart, _| {
            for (i, (label, pts)) in data.iter().enumerate() {
                if pts.is_empty() {
                    continue;
                }
                let c = palette(i);
                let (x0, x1) = chart_x_range(chart);
                let keep = decimate_history(pts, x0, x1, 200);
                let bars = keep
                    .iter()
                    .filter(|p| plottable(p.lo_n_per_kn) && plottable(p.hi_n_per_kn));
                for p in bars {
                    let (t, lo, hi) = (p.time_unix_s, p.lo_n_per_kn, p.hi_n_per_kn);
                    chart.draw_series(std::iter::once(PathElement::new(
                        vec![(t, lo), (t, hi)],
                        c.stroke_width(2 * SU),
                    )))?;
                    chart.draw_series([
                        EmptyElement::at((t, lo))
                            + PathElement::new(
                                vec![(-4 * S, 0), (4 * S, 0)],
                                c.stroke_width(2 * SU),
                            ),
                        EmptyElement::at((t, hi))
                            + PathElement::new(
                                vec![(-4 * S, 0), (4 * S, 0)],
                                c.stroke_width(2 * SU),
                            ),
                    ])?;
                }
                if keep.len() > 1 {
                    let line: Vec<(f64, f64)> = keep
                        .iter()
                        .map(|p| (p.time_unix_s, p.value_n_per_kn))
                        .collect();
                    chart.draw_series(std::iter::once(PathElement::new(
                        line,
                        c.mix(0.5).stroke_width(SU),
                    )))?;
                }
                chart
                    .draw_series(keep.iter().map(|p| {
                        Circle::new((p.time_unix_s, p.value_n_per_kn), 4 * S, c.filled())
                    }))?
                    .label(label.to_string())
                    .legend(move |(x, y)| {
                        EmptyElement::at((x, y))
                            + PathElement::new(
                                vec![(10 * S, -7 * S), (10 * S, 7 * S)],
                                c.stroke_width(2 * SU),
                            )
                            + Circle::new((10 * S, 0), 4 * S, c.filled())
                    });
            }
            Ok(())
        })
    })
}

// ---------------------------------------------------------------------------------------------
// Rendering core
// ---------------------------------------------------------------------------------------------

type Coord = Cartesian2d<TickRange, TickRange>;

/// A linear f64 axis whose grid lines and labels sit exactly at our own `ticks`.
#[derive(Debug, Clone)]
struct TickRange {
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
type Chart<'a> = ChartContext<'a, SVGBackend<'a>, Coord>;

/// Okabe–Ito, without yellow (too pale on white), black last.
const PALETTE: [RGBColor; 7] = [
    RGBColor(0x00, 0x72, 0xB2), // blue
    RGBColor(0xD5, 0x5E, 0x00), // vermillion
    RGBColor(0x00, 0x9E, 0x73), // bluish green
    RGBColor(0xCC, 0x79, 0xA7), // reddish purple
    RGBColor(0xE6, 0x9F, 0x00), // orange
    RGBColor(0x56, 0xB4, 0xE9), // sky blue
    RGBColor(0x00, 0x00, 0x00), // black
];
const GRID: RGBColor = RGBColor(0xDD, 0xDD, 0xDD);
const NOTE: RGBColor = RGBColor(0x55, 0x55, 0x55);
const GREY_SHADE: RGBColor = RGBColor(0xEE, 0xEE, 0xEE);

/// Font sizes as plotters takes them (the SVG gets `font-size` = size / 1.24), in drawing units.
const TITLE_SIZE: f64 = 17.0 * 1.24 * SF;
const DESC_SIZE: f64 = 14.0 * 1.24 * SF;
const TICK_SIZE: f64 = 12.5 * 1.24 * SF;
const LEGEND_SIZE: f64 = 12.5 * 1.24 * SF;
const NOTE_SIZE: f64 = 12.0 * 1.24 * SF;

/// Largest magnitude drawn; bigger values are counted as skipped.
const MAX_ABS: f64 = 1e100;
/// 0001-01-01T00:00:00Z and 9999-12-31T23:59:59Z.
const MIN_UNIX_S: f64 = -62_135_596_800.0;
const MAX_UNIX_S: f64 = 253_402_300_799.0;

/// Drawing units per pixel. plotters' SVG backend writes integer coordinates; drawing at 4×
/// and scaling back with the `viewBox` gives quarter-pixel precision (smooth on hi-DPI screens).
const S: i32 = 4;
const SU: u32 = S as u32;
const SF: f64 = S as f64;

fn palette(i: usize) -> RGBColor {
    PALETTE[i % PALETTE.len()]
}

struct Spec<'a> {
    title: &'a str,
    x_desc: &'a str,
    y_desc: &'a str,
    x: Axis,
    y: Axis,
    notes: Option<String>,
    empty: bool,
    /// Where the legend goes; `None` for no legend.
    legend: Option<SeriesLabelPosition>,
}

/// Draw title, notes, frame, grid and labels, call `draw(chart, plot_width_px)` for the data
/// then the legend (if `spec.legend`; every series drawn must then have a label), and return the finished SVG document.
fn render<F>(spec: Spec<'_>, draw: F) -> Result<String, PlotError>
where
    F: FnOnce(&mut Chart<'_>, usize) -> Result<(), PlotError>,
{
    let mut svg = String::new();
    {
        let root =
            SVGBackend::with_string(&mut svg, (WIDTH_PX * SU, HEIGHT_PX * SU)).into_drawing_area();
        root.fill(&WHITE)?;
        let title_font = FontDesc::new(FontFamily::SansSerif, TITLE_SIZE, FontStyle::Bold);
        root.draw(&Text::new(
            spec.title.to_string(),
            (14 * S, 10 * S),
            title_font
                .color(&BLACK)
                .pos(Pos::new(HPos::Left, VPos::Top)),
        ))?;
        if let Some(note) = &spec.notes {
            root.draw(&Text::new(
                note.clone(),
                ((WIDTH_PX as i32 - 14) * S, 34 * S),
                ("sans-serif", NOTE_SIZE)
                    .into_font()
                    .color(&NOTE)
                    .pos(Pos::new(HPos::Right, VPos::Top)),
            ))?;
        }
        let body_top = if spec.notes.is_some() { 52 * S } else { 38 * S };
        let (_, body) = root.split_vertically(body_top);

        let x_fmt = spec.x.formatter();
        let y_fmt = spec.y.formatter();
        let widest_y = spec
            .y
            .ticks
            .iter()
            .map(|v| y_fmt(v).chars().count())
            .max()
            .unwrap_or(1);
        // ≈ 0.6 em per character of 12.5 px tick text, plus the rotated description.
        let y_area = (widest_y as f64 * 7.8 + 36.0).clamp(52.0, 160.0) as u32 * SU;
        let (x_lo, x_hi, y_lo, y_hi) = (spec.x.lo, spec.x.hi, spec.y.lo, spec.y.hi);
        let mut chart = ChartBuilder::on(&body)
            .margin_top(4 * SU)
            .margin_right(22 * SU)
            .margin_bottom(8 * SU)
            .margin_left(8 * SU)
            .x_label_area_size(46 * SU)
            .y_label_area_size(y_area)
            .build_cartesian_2d(
                TickRange {
                    lo: x_lo,
                    hi: x_hi,
                    ticks: spec.x.ticks.clone(),
                },
                TickRange {
                    lo: y_lo,
                    hi: y_hi,
                    ticks: spec.y.ticks.clone(),
                },
            )?;
        chart
            .configure_mesh()
            .x_desc(spec.x_desc)
            .y_desc(spec.y_desc)
            .x_label_formatter(&x_fmt)
            .y_label_formatter(&y_fmt)
            .bold_line_style(GRID.stroke_width(SU))
            .light_line_style(TRANSPARENT)
            .axis_style(BLACK.stroke_width(SU))
            .label_style(("sans-serif", TICK_SIZE).into_font())
            .axis_desc_style(("sans-serif", DESC_SIZE).into_font())
            .set_all_tick_mark_size(5 * S)
            .draw()?;
        let plot_w = (chart.plotting_area().dim_in_pixel().0 / SU) as usize;

        if spec.empty {
            chart.plotting_area().draw(&Text::new(
                "no data",
                ((x_lo + x_hi) / 2.0, (y_lo + y_hi) / 2.0),
                ("sans-serif", 30.0 * SF)
                    .into_font()
                    .color(&NOTE)
                    .pos(Pos::new(HPos::Center, VPos::Center)),
            ))?;
        } else {
            draw(&mut chart, plot_w)?;
            if let Some(position) = spec.legend {
                chart
                    .configure_series_labels()
                    .position(position)
                    .margin(8 * SU)
                    .legend_area_size(26 * SU)
                    .background_style(WHITE.mix(0.88))
                    .border_style(RGBColor(0xAA, 0xAA, 0xAA).stroke_width(SU))
                    .label_font(("sans-serif", LEGEND_SIZE).into_font())
                    .draw()?;
            }
        }
        root.present()?;
    }
    Ok(finish_svg(svg, spec.title))
}

/// Replace plotters' opening `<svg …>` tag by one that shows the 4× drawing at
/// [`WIDTH_PX`] × [`HEIGHT_PX`], with `role="img"` and a `<title>` (the plot's title). The
/// root `stroke-width` is inherited by the legend border, whose `<rect>` plotters writes
/// without one.
fn finish_svg(svg: String, title: &str) -> String {
    let Some(open_end) = svg.find('>') else {
        return svg;
    };
    let mut out = String::with_capacity(svg.len() + title.len() + 200);
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" role=\"img\" width=\"{WIDTH_PX}\" \
         height=\"{HEIGHT_PX}\" viewBox=\"0 0 {} {}\" stroke-width=\"{}\">\n<title>{}</title>",
        WIDTH_PX * SU,
        HEIGHT_PX * SU,
        SU,
        xml_escape(title)
    );
    out.push_str(&svg[open_end + 1..]);
    out
}

fn xml_escape(s: &str) -> String {
    let mut o = String::with_capacity(s.len());
    for ch in s.chars() {
        match ch {
            '&' => o.push_str("&amp;"),
            '<' => o.push_str("&lt;"),
            '>' => o.push_str("&gt;"),
            '"' => o.push_str("&quot;"),
            '\'' => o.push_str("&apos;"),
            c => o.push(c),
        }
    }
    o
}

/// Run the drawing code, turning a panic inside it into [`PlotError::Internal`].
fn guarded<F: FnOnce() -> Result<String, PlotError>>(f: F) -> Result<String, PlotError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(r) => r,
        Err(payload) => {
            let msg = payload
                .downcast_ref::<&str>()
                .map(|s| (*s).to_string())
                .or_else(|| payload.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "unknown panic".to_string());
            Err(PlotError::Internal(msg))
        }
    }
}

fn check_len(
    series: &str,
    field: &'static str,
    found: usize,
    reference: &'static str,
    expected: usize,
) -> Result<(), PlotError> {
    if found == expected {
        Ok(())
    } else {
        Err(PlotError::LengthMismatch {
            series: series.to_string(),
            field,
            reference,
            expected,
            found,
        })
    }
}

fn chart_x_range(chart: &Chart<'_>) -> (f64, f64) {
    let r = chart.x_range();
    (r.start, r.end)
}

fn plottable(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_ABS
}

fn finite_pairs(it: impl Iterator<Item = (f64, f64)>, skipped: &mut usize) -> Vec<(f64, f64)> {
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

fn skipped_note(skipped: usize, what: &str) -> Option<String> {
    match skipped {
        0 => None,
        1 => Some(format!("1 of the {what} is not finite: not shown")),
        n => Some(format!("{n} {what} not finite or out of range: not shown")),
    }
}

/// Reduce `pts` to at most two points per column of `columns` equal slices of `[x0, x1]`: the
/// lowest and the highest y of the column, in x order. Columns are visited left to right, so the
/// result is a valid polyline even for unsorted x. Small inputs are returned as they are.
fn minmax_decimate(pts: &[(f64, f64)], x0: f64, x1: f64, columns: usize) -> Vec<(f64, f64)> {
    minmax_reduce(pts.iter().copied(), pts.len(), x0, x1, columns)
}

/// [`minmax_decimate`] over an iterator of `len` points.
fn minmax_reduce(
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

/// Keep at most two results (lowest and highest value) per time column; `pts` sorted by time.
fn decimate_history(pts: &[HistoryPoint], x0: f64, x1: f64, columns: usize) -> Vec<HistoryPoint> {
    if pts.len() <= 2 * columns {
        return pts.to_vec();
    }
    let xy: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| (p.time_unix_s, p.value_n_per_kn))
        .collect();
    let keep = minmax_decimate(&xy, x0, x1, columns);
    let mut out = Vec::with_capacity(keep.len());
    let mut j = 0;
    for (t, v) in keep {
        while j < pts.len() && !(pts[j].time_unix_s == t && pts[j].value_n_per_kn == v) {
            j += 1;
        }
        if let Some(p) = pts.get(j) {
            out.push(*p);
        }
    }
    out
}

/// The fitted curve and its band on 240 points of d in `[d0, d1]` (N/kN).
#[allow(clippy::type_complexity)]
fn cr_curve(f: &CrCurve, d0: f64, d1: f64) -> (Vec<(f64, f64)>, Vec<(f64, f64, f64)>) {
    const N: usize = 240;
    let mut curve = Vec::with_capacity(N);
    let mut band = Vec::with_capacity(N);
    let with_band = [f.var_cr1, f.var_l2_m2, f.cov_cr1_l2_m, f.t_95]
        .iter()
        .all(|v| v.is_finite());
    for i in 0..N {
        let d = d0 + (d1 - d0) * i as f64 / (N - 1) as f64;
        if d <= 0.0 {
            continue;
        }
        let v = (f.cr1 + f.l2_m / d) * 1000.0;
        if !plottable(v) {
            continue;
        }
        curve.push((d, v));
        if with_band {
            let var = (f.var_cr1 + f.var_l2_m2 / (d * d) + 2.0 * f.cov_cr1_l2_m / d).max(0.0);
            let h = f.t_95.abs() * var.sqrt() * 1000.0;
            if plottable(h) {
                band.push((d, v - h, v + h));
            }
        }
    }
    (curve, band)
}

// ---------------------------------------------------------------------------------------------
// Ranges, ticks and labels
// ---------------------------------------------------------------------------------------------

/// Running min / max of finite values.
#[derive(Debug, Clone, Copy)]
struct Extent {
    lo: f64,
    hi: f64,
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
    fn add(&mut self, v: f64) {
        if plottable(v) {
            self.lo = self.lo.min(v);
            self.hi = self.hi.max(v);
        }
    }

    fn is_empty(&self) -> bool {
        self.lo > self.hi
    }

    /// Pad by `frac` of the span on both sides. A single value `v` becomes `v ± 10 % of |v|`
    /// (or `± unit_if_zero / 2` at zero); no value gives `[0, unit_if_zero]`.
    fn padded(&self, frac: f64, unit_if_zero: f64) -> (f64, f64) {
        self.pad(frac, frac, unit_if_zero, false)
    }

    /// Like [`Extent::padded`] but a single value is padded by `± unit / 2` (for times, indices).
    fn padded_abs(&self, frac: f64, unit: f64) -> (f64, f64) {
        self.pad(frac, frac, unit, true)
    }

    /// Pad only the top (for axes that start at zero).
    fn padded_hi(&self, frac: f64, unit_if_zero: f64) -> (f64, f64) {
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

enum TickFormat {
    /// Fixed decimals, or scientific with this many decimals when `sci`.
    Number {
        decimals: usize,
        sci: bool,
    },
    Date(DateStep),
}

struct Axis {
    lo: f64,
    hi: f64,
    ticks: Vec<f64>,
    format: TickFormat,
}

impl Axis {
    /// A linear axis with "nice" ticks (1, 2, 5 × 10ⁿ); `integer` keeps steps ≥ 1.
    fn linear((lo, hi): (f64, f64), integer: bool) -> Axis {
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

    /// A time axis in unix seconds with calendar-aligned ticks.
    fn dates(lo: f64, hi: f64) -> Axis {
        let (lo, hi) = sane_range(lo, hi);
        let (step, ticks) = date_ticks(lo, hi);
        Axis {
            lo,
            hi,
            ticks,
            format: TickFormat::Date(step),
        }
    }

    fn formatter(&self) -> impl Fn(&f64) -> String + use<> {
        let fmt = match self.format {
            TickFormat::Number { decimals, sci } => Fmt::Num(decimals, sci),
            TickFormat::Date(s) => Fmt::Date(s),
        };
        move |v: &f64| match fmt {
            Fmt::Num(d, false) => {
                let s = format!("{:.*}", d, v);
                if s.trim_start_matches('-')
                    .chars()
                    .all(|c| c == '0' || c == '.')
                {
                    format!("{:.*}", d, 0.0)
                } else {
                    s.replace('-', "−")
                }
            }
            Fmt::Num(d, true) => {
                if *v == 0.0 {
                    "0".to_string()
                } else {
                    format!("{:.*e}", d, v).replace('-', "−")
                }
            }
            Fmt::Date(step) => format_date(*v, step),
        }
    }
}

#[derive(Clone, Copy)]
enum Fmt {
    Num(usize, bool),
    Date(DateStep),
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

fn ticks_from(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let mut out = Vec::new();
    if !(step.is_finite() && step > 0.0) {
        return vec![lo, hi];
    }
    let first = (lo / step).ceil();
    for i in 0..40 {
        let v = (first + i as f64) * step;
        if v > hi + step * 1e-9 {
            break;
        }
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

// --- dates -----------------------------------------------------------------------------------

#[derive(Debug, Clone, Copy, PartialEq)]
enum DateStep {
    Seconds(i64),
    Months(i64),
}

const DAY_S: i64 = 86_400;

/// Calendar-aligned ticks for `[lo, hi]` unix seconds: ≤ 7 ticks at hours, days, weeks,
/// months or years.
fn date_ticks(lo: f64, hi: f64) -> (DateStep, Vec<f64>) {
    let span = hi - lo;
    let fixed = [
        3_600,
        2 * 3_600,
        3 * 3_600,
        6 * 3_600,
        12 * 3_600,
        DAY_S,
        2 * DAY_S,
        7 * DAY_S,
        14 * DAY_S,
    ];
    for s in fixed {
        if span / s as f64 <= 6.0 {
            let first = (lo / s as f64).ceil() as i64;
            let ticks: Vec<f64> = (0..8)
                .map(|i| ((first + i) * s) as f64)
                .filter(|&t| t <= hi)
                .collect();
            return (DateStep::Seconds(s), ticks);
        }
    }
    let months = [
        1, 2, 3, 6, 12, 24, 60, 120, 240, 600, 1200, 2400, 6000, 12000,
    ];
    let mut chosen = 12000;
    for m in months {
        if span / (m as f64 * 30.44 * DAY_S as f64) <= 6.0 {
            chosen = m;
            break;
        }
    }
    let (y, mo, _) = civil_from_days((lo / DAY_S as f64).floor() as i64);
    let idx0 = y * 12 + mo as i64 - 1;
    let mut idx = idx0.div_euclid(chosen) * chosen;
    let mut ticks = Vec::new();
    for _ in 0..20 {
        let t = (days_from_civil(idx.div_euclid(12), (idx.rem_euclid(12) + 1) as u32, 1) * DAY_S)
            as f64;
        if t > hi {
            break;
        }
        if t >= lo {
            ticks.push(t);
        }
        idx += chosen;
    }
    (DateStep::Months(chosen), ticks)
}

fn format_date(t: f64, step: DateStep) -> String {
    if !(MIN_UNIX_S..=MAX_UNIX_S).contains(&t) {
        return String::new();
    }
    let secs = t.floor() as i64;
    let days = secs.div_euclid(DAY_S);
    let sod = secs.rem_euclid(DAY_S);
    let (y, m, d) = civil_from_days(days);
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = match step {
        DateStep::Seconds(st) if st < DAY_S => {
            write!(
                s,
                "{m:02}-{d:02} {:02}:{:02}",
                sod / 3600,
                (sod % 3600) / 60
            )
        }
        DateStep::Months(st) if st >= 12 => write!(s, "{y:04}"),
        _ => write!(s, "{y:04}-{m:02}-{d:02}"),
    };
    s
}

/// Proleptic Gregorian date of a day count since 1970-01-01 (H. Hinnant's algorithm).
fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z.clamp(-1_000_000_000, 1_000_000_000) + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    let y = yoe + era * 400 + i64::from(m <= 2);
    (y, m, d)
}

/// Days since 1970-01-01 of a proleptic Gregorian date (`m` in 1..=12).
fn days_from_civil(y: i64, m: u32, d: u32) -> i64 {
    let y = y.clamp(-2_000_000, 2_000_000) - i64::from(m <= 2);
    let era = y.div_euclid(400);
    let yoe = y.rem_euclid(400);
    let m = i64::from(m.clamp(1, 12));
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + i64::from(d) - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

// ---------------------------------------------------------------------------------------------
// Tests
// ---------------------------------------------------------------------------------------------

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn count(svg: &str, tag: &str) -> usize {
        svg.matches(tag).count()
    }

    fn assert_svg(svg: &str, texts: &[&str]) {
        assert!(
            svg.starts_with("<svg"),
            "not an svg: {}",
            &svg[..svg.len().min(80)]
        );
        assert!(svg.trim_end().ends_with("</svg>"));
        assert!(svg.contains("<title>"));
        for t in texts {
            assert!(svg.contains(&xml_escape(t)), "missing text {t:?}");
        }
    }

    /// Deterministic pseudo-random numbers in [-1, 1).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            ((self.0 >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    /// A Coulomb-damped pendulum: amplitude falls linearly, period 1.8 s.
    fn trace(n: usize, dur_s: f64) -> (Vec<f64>, Vec<f64>, Vec<(f64, f64)>) {
        let period = 1.8;
        let w = 2.0 * std::f64::consts::PI / period;
        let amp = |t: f64| (0.6 - 0.018 * t).max(0.0);
        let mut rng = Lcg(7);
        let t: Vec<f64> = (0..n).map(|i| i as f64 * dur_s / n as f64).collect();
        let a: Vec<f64> = t
            .iter()
            .map(|&t| amp(t) * (w * t).cos() + 2e-4 * rng.next())
            .collect();
        let tps = (0..)
            .map(|k| k as f64 * period / 2.0)
            .take_while(|&tk| tk < dur_s && amp(tk) > 0.01)
            .map(|tk| (tk, amp(tk) * (w * tk).cos()))
            .collect();
        (t, a, tps)
    }

    fn swings() -> (Vec<SwingPoint>, CrCurve) {
        let (_, _, tps) = trace(2000, 30.0);
        let mut rng = Lcg(3);
        let (cr1, l2) = (0.0061, 0.0009);
        let sw = tps
            .windows(2)
            .map(|w| {
                let d = 0.52 * (w[0].1 - w[1].1).abs();
                SwingPoint {
                    length_m: d,
                    apparent_cr: cr1 + l2 / d + 1.5e-4 * rng.next(),
                }
            })
            .collect();
        let (s1, s2) = (4e-5, 3e-5);
        let fit = CrCurve {
            cr1,
            l2_m: l2,
            var_cr1: s1 * s1,
            var_l2_m2: s2 * s2,
            cov_cr1_l2_m: -0.95 * s1 * s2,
            t_95: 2.05,
        };
        (sw, fit)
    }

    fn speed_runs() -> Vec<SpeedRun> {
        let mut rng = Lcg(11);
        [
            ("run 1: cold, 40 kN", 1.0),
            ("run 2: warm, 40 kN", 0.85),
            ("run 3: skim, 1 kN", 0.35),
        ]
        .iter()
        .map(|&(label, k)| {
            let m_eq = 600.0;
            let (mut v, dt) = (120.0 / 3.6, 0.1);
            let (mut t, mut ts, mut vs) = (0.0, vec![], vec![]);
            while v > 20.0 / 3.6 {
                ts.push(t);
                vs.push(v);
                let f = k * (180.0 + 1.5 * v + 0.08 * v * v) + 20.0;
                v -= f / m_eq * dt;
                t += dt;
            }
            let meas = vs.iter().map(|v| v + 0.05 * rng.next()).collect();
            SpeedRun {
                label: label.into(),
                time_s: ts,
                measured_speed_m_s: meas,
                fitted_speed_m_s: Some(vs),
            }
        })
        .collect()
    }

    fn force_curves() -> Vec<ForceCurve> {
        [
            ("run 1: cold, 40 kN", 1.0),
            ("run 2: warm, 40 kN", 0.85),
            ("run 3: skim, 1 kN", 0.35),
        ]
        .iter()
        .map(|&(label, k)| {
            let v: Vec<f64> = (0..=60)
                .map(|i| 20.0 / 3.6 + i as f64 * (100.0 / 3.6) / 60.0)
                .collect();
            let f: Vec<f64> = v
                .iter()
                .map(|v| k * (180.0 + 1.5 * v + 0.08 * v * v) + 20.0)
                .collect();
            let h: Vec<f64> = v.iter().map(|v| 3.0 + 0.4 * (v - 19.0).abs()).collect();
            ForceCurve {
                label: label.into(),
                lo_n: f.iter().zip(&h).map(|(f, h)| f - h).collect(),
                hi_n: f.iter().zip(&h).map(|(f, h)| f + h).collect(),
                speed_m_s: v,
                force_n: f,
            }
        })
        .collect()
    }

    fn history_series() -> Vec<HistorySeries> {
        let mut rng = Lcg(5);
        let t0 = 1_704_067_200.0; // 2024-01-01
        [
            ("pendulum", 6.1, 0.12),
            ("drum ISO 28580", 6.5, 0.08),
            ("external (lab B)", 6.35, 0.2),
        ]
        .iter()
        .enumerate()
        .map(|(j, &(label, base, half))| HistorySeries {
            label: label.into(),
            points: (0..9)
                .map(|i| {
                    let v = base + 0.1 * rng.next() + 0.01 * i as f64;
                    HistoryPoint {
                        time_unix_s: t0 + (i as f64 * 55.0 + j as f64 * 9.0) * 86_400.0,
                        value_n_per_kn: v,
                        lo_n_per_kn: v - half,
                        hi_n_per_kn: v + half,
                    }
                })
                .collect(),
        })
        .collect()
    }

    #[test]
    fn pendulum_trace_renders_data() {
        let (t, a, tps) = trace(15_000, 30.0);
        let svg = pendulum_trace(&t, &a, &tps).unwrap();
        assert_svg(&svg, &["time t (s)", "angle θ (rad)", "turning points"]);
        assert!(count(&svg, "<polyline") >= 1);
        assert!(count(&svg, "<circle") >= tps.len());
    }

    #[test]
    fn million_sample_trace_is_small_and_fast() {
        let (t, a, tps) = trace(1_000_000, 30.0);
        let start = Instant::now();
        let svg = pendulum_trace(&t, &a, &tps).unwrap();
        let took = start.elapsed();
        eprintln!("1M-sample trace: {} bytes in {:?}", svg.len(), took);
        assert!(svg.len() < 300_000, "svg is {} bytes", svg.len());
        assert!(took.as_secs_f64() < 1.0, "took {took:?}");
        // The first peak (0.6 rad at t = 0) survives the reduction.
        let max = a.iter().copied().fold(f64::MIN, f64::max);
        let reduced = minmax_decimate(
            &t.iter().copied().zip(a.iter().copied()).collect::<Vec<_>>(),
            0.0,
            30.0,
            600,
        );
        assert!(reduced.len() <= 1200);
        assert!(reduced.iter().any(|p| p.1 == max));
    }

    #[test]
    fn apparent_cr_renders_curve_band_and_marker() {
        let (sw, fit) = swings();
        let svg = pendulum_apparent_cr(&sw, Some(fit), 0.25).unwrap();
        assert_svg(
            &svg,
            &[
                "half-swing length d (m)",
                "apparent Cr (N/kN)",
                "L_cp = 0.250 m",
            ],
        );
        assert!(count(&svg, "<circle") >= sw.len());
        assert!(count(&svg, "<polygon") >= 1, "band");
        assert!(count(&svg, "<polyline") >= 2, "curve and marker");
        let no_fit = pendulum_apparent_cr(&sw, None, f64::NAN).unwrap();
        assert!(count(&no_fit, "<polygon") == 0);
    }

    #[test]
    fn residuals_render_stems() {
        let idx: Vec<f64> = (1..=20).map(f64::from).collect();
        let mut rng = Lcg(9);
        let r: Vec<f64> = idx.iter().map(|_| 0.4 * rng.next()).collect();
        let svg = residuals(&idx, &r, "energy residual (J)").unwrap();
        assert_svg(&svg, &["swing index", "energy residual (J)"]);
        assert!(count(&svg, "<circle") >= 20);
        assert!(count(&svg, "<polyline") >= 21);
    }

    #[test]
    fn coastdown_speed_renders_runs() {
        let runs = speed_runs();
        let svg = coastdown_speed(&runs).unwrap();
        assert_svg(
            &svg,
            &[
                "speed v (km/h)",
                "time since start of run t (s)",
                "run 3: skim, 1 kN",
            ],
        );
        assert!(count(&svg, "<polyline") >= 3);
        assert!(count(&svg, "<circle") >= 3 * 50);
        assert!(svg.len() < 300_000);
    }

    #[test]
    fn coastdown_force_renders_bands() {
        let curves = force_curves();
        let svg = coastdown_force(&curves).unwrap();
        assert_svg(
            &svg,
            &[
                "speed v (km/h)",
                "resistance force F (N)",
                "run 2: warm, 40 kN",
            ],
        );
        assert!(count(&svg, "<polygon") >= 3);
        assert!(count(&svg, "<polyline") >= 3);
    }

    #[test]
    fn history_renders_dates_and_bars() {
        let s = history_series();
        let svg = history(&s).unwrap();
        assert_svg(
            &svg,
            &[
                "steady-state Cr (N/kN)",
                "date of run (UTC)",
                "drum ISO 28580",
            ],
        );
        assert!(
            svg.contains("2024-") || svg.contains("2025-"),
            "date labels"
        );
        assert!(count(&svg, "<circle") >= 27);
        assert!(count(&svg, "<polyline") >= 27 * 3);
    }

    #[test]
    fn mismatched_lengths_are_errors() {
        let e = pendulum_trace(&[0.0, 1.0], &[0.0], &[]).unwrap_err();
        assert!(matches!(
            e,
            PlotError::LengthMismatch {
                found: 1,
                expected: 2,
                ..
            }
        ));
        assert!(e.to_string().contains("angle_rad"));
        assert!(residuals(&[1.0], &[], "r").is_err());
        let mut run = speed_runs().remove(0);
        run.fitted_speed_m_s = Some(vec![1.0]);
        assert!(coastdown_speed(&[run]).is_err());
        let mut c = force_curves().remove(0);
        c.lo_n.pop();
        assert!(coastdown_force(&[c]).is_err());
    }

    /// Every plot on empty, single-point, NaN-only, all-equal, huge and mixed inputs: an SVG,
    /// never a panic.
    #[test]
    fn degenerate_inputs_do_not_panic() {
        let n = f64::NAN;
        let inf = f64::INFINITY;
        let cases: Vec<Vec<(f64, f64)>> = vec![
            vec![],
            vec![(1.0, 2.0)],
            vec![(n, n), (n, 1.0)],
            vec![(3.0, 5.0); 10],
            vec![(0.0, 0.0); 3],
            vec![(-1e300, 1e300), (1e300, -1e300)],
            vec![(-1e99, 1e99), (1e99, -1e99)],
            vec![(1e-300, 1e-300), (2e-300, 3e-300)],
            vec![(1e15, 1.0), (1e15 + 1.0, 1.0 + 1e-15)],
            vec![(0.0, inf), (1.0, -inf), (2.0, 1.0), (n, 0.0)],
            vec![(5.0, 1.0), (1.0, 2.0), (3.0, -1.0)],
        ];
        for pts in &cases {
            let (xs, ys): (Vec<f64>, Vec<f64>) = pts.iter().copied().unzip();
            let check = |r: Result<String, PlotError>, what: &str| {
                let svg = r.unwrap_or_else(|e| panic!("{what} {pts:?}: {e}"));
                assert!(svg.starts_with("<svg"), "{what} {pts:?}");
            };
            check(pendulum_trace(&xs, &ys, pts), "trace");
            let sw: Vec<SwingPoint> = pts
                .iter()
                .map(|&(d, c)| SwingPoint {
                    length_m: d,
                    apparent_cr: c,
                })
                .collect();
            let fits = [
                None,
                Some(swings().1),
                Some(CrCurve {
                    cr1: n,
                    l2_m: 1.0,
                    var_cr1: n,
                    var_l2_m2: 1.0,
                    cov_cr1_l2_m: 0.0,
                    t_95: 2.0,
                }),
                Some(CrCurve {
                    cr1: 1e90,
                    l2_m: -1e90,
                    var_cr1: 1e200,
                    var_l2_m2: 1e200,
                    cov_cr1_l2_m: -1e200,
                    t_95: inf,
                }),
            ];
            for fit in fits {
                for lcp in [0.25, 0.0, -1.0, n, 1e300, 1e-300] {
                    check(pendulum_apparent_cr(&sw, fit, lcp), "apparent cr");
                }
            }
            check(residuals(&xs, &ys, "r (J)"), "residuals");
            let run = SpeedRun {
                label: "r".into(),
                time_s: xs.clone(),
                measured_speed_m_s: ys.clone(),
                fitted_speed_m_s: Some(ys.clone()),
            };
            check(coastdown_speed(std::slice::from_ref(&run)), "speed");
            check(coastdown_speed(&[]), "speed none");
            let curve = ForceCurve {
                label: "c".into(),
                speed_m_s: xs.clone(),
                force_n: ys.clone(),
                lo_n: ys.iter().map(|y| y - 1.0).collect(),
                hi_n: ys.clone(),
            };
            check(coastdown_force(std::slice::from_ref(&curve)), "force");
            check(coastdown_force(&[]), "force none");
            let hs = HistorySeries {
                label: "h".into(),
                points: pts
                    .iter()
                    .map(|&(t, v)| HistoryPoint {
                        time_unix_s: t,
                        value_n_per_kn: v,
                        lo_n_per_kn: v - 1.0,
                        hi_n_per_kn: n,
                    })
                    .collect(),
            };
            check(history(std::slice::from_ref(&hs)), "history");
            let hs2 = HistorySeries {
                label: "h2".into(),
                points: pts
                    .iter()
                    .map(|&(t, v)| HistoryPoint {
                        time_unix_s: t * 1e9,
                        value_n_per_kn: v,
                        lo_n_per_kn: v - 1.0,
                        hi_n_per_kn: v + 1.0,
                    })
                    .collect(),
            };
            check(history(&[hs, hs2]), "history 2");
            check(history(&[]), "history none");
        }
    }

    #[test]
    fn empty_input_says_no_data() {
        for svg in [
            pendulum_trace(&[], &[], &[]).unwrap(),
            pendulum_apparent_cr(&[], None, 0.25).unwrap(),
            residuals(&[], &[], "r (J)").unwrap(),
            coastdown_speed(&[]).unwrap(),
            coastdown_force(&[]).unwrap(),
            history(&[]).unwrap(),
        ] {
            assert_svg(&svg, &["no data"]);
        }
        let svg = residuals(&[1.0, 2.0], &[f64::NAN, f64::NAN], "r (J)").unwrap();
        assert_svg(&svg, &["no data", "2 residuals not finite"]);
    }

    #[test]
    fn many_markers_are_reduced() {
        let tps: Vec<(f64, f64)> = (0..1_000_000).map(|i| (i as f64, (i % 7) as f64)).collect();
        let svg = pendulum_trace(&[], &[], &tps).unwrap();
        assert!(svg.len() < 300_000, "{}", svg.len());
        let hs = HistorySeries {
            label: "many".into(),
            points: (0..100_000)
                .map(|i| HistoryPoint {
                    time_unix_s: 1.6e9 + i as f64 * 600.0,
                    value_n_per_kn: 6.0 + (i % 13) as f64 * 0.01,
                    lo_n_per_kn: 5.9,
                    hi_n_per_kn: 6.2,
                })
                .collect(),
        };
        let svg = history(&[hs]).unwrap();
        assert!(svg.len() < 600_000, "{}", svg.len());
    }

    #[test]
    fn user_text_is_escaped() {
        let svg = residuals(&[1.0], &[0.5], "<script>alert(1)</script> & (J)").unwrap();
        assert!(!svg.contains("<script>"));
        assert!(svg.contains("&lt;script&gt;"));
        let hs = HistorySeries {
            label: "a\"<b>'&".into(),
            points: history_series().remove(0).points,
        };
        let svg = history(&[hs]).unwrap();
        assert!(!svg.contains("<b>"));
    }

    #[test]
    fn calendar_conversions() {
        assert_eq!(civil_from_days(0), (1970, 1, 1));
        assert_eq!(civil_from_days(951_782_400 / DAY_S), (2000, 2, 29));
        assert_eq!(civil_from_days(-1), (1969, 12, 31));
        for d in [-800_000, -1, 0, 59, 10_957, 19_723, 2_932_896] {
            let (y, m, dd) = civil_from_days(d);
            assert_eq!(days_from_civil(y, m, dd), d);
        }
        assert_eq!(
            format_date(1_709_164_800.0, DateStep::Seconds(DAY_S)),
            "2024-02-29"
        );
        assert_eq!(
            format_date(1_709_164_800.0 + 5400.0, DateStep::Seconds(3600)),
            "02-29 01:30"
        );
        assert_eq!(format_date(1_709_164_800.0, DateStep::Months(12)), "2024");
        let (_, ticks) = date_ticks(1_704_067_200.0, 1_704_067_200.0 + 400.0 * 86_400.0);
        assert!(!ticks.is_empty() && ticks.len() <= 7);
        for t in ticks {
            assert!(format_date(t, DateStep::Months(1)).ends_with("-01"));
        }
    }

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
        let b = Axis::linear((-4e-5, 4e-5), false);
        assert_eq!(b.formatter()(&-2e-5), "−2e−5");
        let c = Axis::linear((0.5, 20.5), true);
        assert!(c.ticks.iter().all(|t| t.fract() == 0.0));
    }

    /// Writes the example plots to `$PLOTS_OUT_DIR/*.svg` when that variable is set.
    #[test]
    fn write_examples() {
        let (t, a, tps) = trace(15_000, 30.0);
        let (sw, fit) = swings();
        let idx: Vec<f64> = (1..=sw.len()).map(|i| i as f64).collect();
        let mut rng = Lcg(21);
        let res: Vec<f64> = idx.iter().map(|_| 0.35 * rng.next()).collect();
        let plots = [
            ("pendulum_trace", pendulum_trace(&t, &a, &tps)),
            (
                "pendulum_apparent_cr",
                pendulum_apparent_cr(&sw, Some(fit), 0.25),
            ),
            ("residuals", residuals(&idx, &res, "energy residual (J)")),
            ("coastdown_speed", coastdown_speed(&speed_runs())),
            ("coastdown_force", coastdown_force(&force_curves())),
            ("history", history(&history_series())),
        ];
        let one = [SwingPoint {
            length_m: 0.4,
            apparent_cr: 0.007,
        }];
        let plots = [
            plots[0].clone(),
            plots[1].clone(),
            plots[2].clone(),
            plots[3].clone(),
            plots[4].clone(),
            plots[5].clone(),
            ("degenerate_empty_trace", pendulum_trace(&[], &[], &[])),
            (
                "degenerate_one_swing",
                pendulum_apparent_cr(&one, None, 0.25),
            ),
            (
                "degenerate_nan_residuals",
                residuals(
                    &[1.0, 2.0, 3.0],
                    &[f64::NAN, 2.0, 2.0],
                    "energy residual (J)",
                ),
            ),
            (
                "degenerate_one_history",
                history(&[HistorySeries {
                    label: "pendulum".into(),
                    points: vec![HistoryPoint {
                        time_unix_s: 1.7e9,
                        value_n_per_kn: 6.2,
                        lo_n_per_kn: 6.0,
                        hi_n_per_kn: 6.4,
                    }],
                }]),
            ),
        ];
        let dir = std::env::var_os("PLOTS_OUT_DIR");
        for (name, svg) in plots {
            let svg = svg.unwrap();
            if let Some(dir) = &dir {
                let path = std::path::Path::new(dir).join(format!("{name}.svg"));
                std::fs::create_dir_all(dir).unwrap();
                std::fs::write(path, svg).unwrap();
            }
        }
    }
}
