//! The pendulum figures: the angle trace with its turning points, and the apparent rolling
//! resistance per half-swing with the fitted `Cr1 + ℓ2 / d`.

use crate::estimate::units::Cr;
use plotters::prelude::*;

use super::chart::{Chart, Spec, chart_x_range, guarded, render};
use super::data::{Extent, finite_pairs, minmax_decimate, minmax_reduce, plottable, skipped_note};
use super::error::{PlotError, check_len};
use super::inputs::{CrCurve, SwingPoint};
use super::scale::Axis;
use super::style::{GREY_SHADE, S, SU, palette};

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
        let spec = Spec {
            title: "Pendulum angle vs time",
            x_desc: "time t (s)",
            y_desc: "angle θ (rad)",
            x: Axis::linear(xr.padded(0.0, 1.0), false),
            y: Axis::linear(yr.padded(0.08, 0.1), false),
            notes: skipped_note(skipped, "values"),
            subtitle: Vec::new(),
            empty: n_trace == 0 && tps.is_empty(),
            legend_rows: usize::from(n_trace > 0) + usize::from(!tps.is_empty()),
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
                // Markers are 8 px wide: one per 4-pixel column is all that can show.
                let marks = minmax_decimate(&tps, x0, x1, (plot_w / 4).max(1));
                draw_marks(chart, marks, palette(1), "turning points")?;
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
        let layout = CrLayout::new(swings, fit, contact_patch_m);
        let spec = Spec {
            title: "Apparent rolling resistance per half-swing",
            x_desc: "half-swing length d (m)",
            y_desc: "apparent Cr (N/kN)",
            x: Axis::linear((0.0, layout.x_hi), false),
            y: Axis::linear(layout.y_range, false),
            notes: skipped_note(layout.skipped, "swings"),
            subtitle: Vec::new(),
            empty: layout.pts.is_empty() && layout.curve.is_empty(),
            legend_rows: layout.legend_rows(),
        };
        let (y0, y1) = (spec.y.lo, spec.y.hi);
        render(spec, |chart, _| layout.draw(chart, y0, y1))
    })
}

/// A point of a confidence band: `(x, lower end, upper end)`.
type BandPoint = (f64, f64, f64);

/// What [`pendulum_apparent_cr`] draws, in plot units (metres, N/kN).
struct CrLayout {
    /// The half-swings `(d, Cr)`.
    pts: Vec<(f64, f64)>,
    skipped: usize,
    /// L_cp, if it can be drawn.
    l_cp: Option<f64>,
    fit: Option<CrCurve>,
    curve: Vec<(f64, f64)>,
    band: Vec<BandPoint>,
    x_hi: f64,
    y_range: (f64, f64),
}

impl CrLayout {
    fn new(swings: &[SwingPoint], fit: Option<CrCurve>, contact_patch_m: f64) -> CrLayout {
        let mut skipped = 0usize;
        let pts = finite_pairs(
            swings
                .iter()
                .map(|s| (s.length_m, Cr(s.apparent_cr).n_per_kn())),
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
        let y_range = cr_y_range(&pts, &curve, &band);
        CrLayout {
            pts,
            skipped,
            l_cp,
            fit,
            curve,
            band,
            x_hi,
            y_range,
        }
    }

    /// The entries [`CrLayout::draw`] puts in the legend.
    fn legend_rows(&self) -> usize {
        usize::from(!self.band.is_empty())
            + usize::from(self.fit.is_some() && !self.curve.is_empty())
            + usize::from(!self.pts.is_empty())
            + usize::from(self.l_cp.is_some())
    }

    /// Everything, back to front, clipped to `[y0, y1]`.
    fn draw(&self, chart: &mut Chart<'_>, y0: f64, y1: f64) -> Result<(), PlotError> {
        if let Some(l) = self.l_cp {
            // Shade the region d < L_cp where the model does not hold.
            chart.draw_series(std::iter::once(Rectangle::new(
                [(0.0, y0), (l, y1)],
                GREY_SHADE.filled(),
            )))?;
        }
        if !self.band.is_empty() {
            self.draw_band(chart, y0, y1)?;
        }
        if let (Some(f), false) = (self.fit, self.curve.is_empty()) {
            self.draw_curve(chart, &f, y0, y1)?;
        }
        if !self.pts.is_empty() {
            let (x0, x1) = chart_x_range(chart);
            let marks = minmax_decimate(&self.pts, x0, x1, 160);
            draw_marks(chart, marks, palette(1), "half-swings")?;
        }
        if let Some(l) = self.l_cp {
            draw_contact_patch(chart, l, y0, y1)?;
        }
        Ok(())
    }

    fn draw_band(&self, chart: &mut Chart<'_>, y0: f64, y1: f64) -> Result<(), PlotError> {
        let c = palette(0);
        let mut poly: Vec<(f64, f64)> = self
            .band
            .iter()
            .map(|&(d, _, hi)| (d, hi.clamp(y0, y1)))
            .collect();
        poly.extend(
            self.band
                .iter()
                .rev()
                .map(|&(d, lo, _)| (d, lo.clamp(y0, y1))),
        );
        chart
            .draw_series(std::iter::once(Polygon::new(poly, c.mix(0.2).filled())))?
            .label("95 % confidence band")
            .legend(move |(x, y)| {
                Rectangle::new(
                    [(x, y - 5 * S), (x + 20 * S, y + 5 * S)],
                    c.mix(0.2).filled(),
                )
            });
        Ok(())
    }

    fn draw_curve(
        &self,
        chart: &mut Chart<'_>,
        f: &CrCurve,
        y0: f64,
        y1: f64,
    ) -> Result<(), PlotError> {
        let c = palette(0);
        let clipped: Vec<(f64, f64)> = self
            .curve
            .iter()
            .map(|&(d, v)| (d, v.clamp(y0, y1)))
            .collect();
        let label = format!(
            "fit Cr1 + ℓ2/d: Cr1 = {:.2} N/kN, ℓ2 = {:.2} mm",
            Cr(f.cr1).n_per_kn(),
            Cr(f.l2_m).n_per_kn()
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
        Ok(())
    }
}

/// The y range: the points and the curve, widened by the band by no more than their span on
/// either side (a band that explodes near d = 0 must not squash the data).
fn cr_y_range(pts: &[(f64, f64)], curve: &[(f64, f64)], band: &[BandPoint]) -> (f64, f64) {
    let mut yr = Extent::default();
    for &(_, y) in pts.iter().chain(curve.iter()) {
        yr.add(y);
    }
    let core = yr.padded(0.0, 0.5);
    let span = core.1 - core.0;
    for &(_, lo, hi) in band {
        yr.add(lo.max(core.0 - span));
        yr.add(hi.min(core.1 + span));
    }
    yr.padded(0.12, 0.5)
}

/// Filled circles at `marks`, labelled `label` in the legend.
fn draw_marks(
    chart: &mut Chart<'_>,
    marks: Vec<(f64, f64)>,
    c: RGBColor,
    label: &str,
) -> Result<(), PlotError> {
    chart
        .draw_series(marks.into_iter().map(|p| Circle::new(p, 4 * S, c.filled())))?
        .label(label)
        .legend(move |(x, y)| Circle::new((x + 10 * S, y), 4 * S, c.filled()));
    Ok(())
}

/// The vertical marker at d = L_cp.
fn draw_contact_patch(chart: &mut Chart<'_>, l: f64, y0: f64, y1: f64) -> Result<(), PlotError> {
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
    Ok(())
}

/// The fitted curve and its band on 240 points of d in `[d0, d1]` (N/kN).
fn cr_curve(f: &CrCurve, d0: f64, d1: f64) -> (Vec<(f64, f64)>, Vec<BandPoint>) {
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
        let v = Cr(f.cr1 + f.l2_m / d).n_per_kn();
        if !plottable(v) {
            continue;
        }
        curve.push((d, v));
        if with_band {
            let var = (f.var_cr1 + f.var_l2_m2 / (d * d) + 2.0 * f.cov_cr1_l2_m / d).max(0.0);
            let h = Cr(f.t_95.abs() * var.sqrt()).n_per_kn();
            if plottable(h) {
                band.push((d, v - h, v + h));
            }
        }
    }
    (curve, band)
}
