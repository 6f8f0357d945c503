//! Fit residuals: a pendulum fit's per swing as stems from a zero line, a coast-down fit's
//! per sample as points around a zero line with ±2σ lines.

use plotters::element::DashedPathElement;
use plotters::prelude::*;

use super::chart::{Spec, chart_x_range, guarded, render};
use super::data::{Extent, finite_pairs, minmax_decimate, plottable, skipped_note};
use super::error::{PlotError, check_len};
use super::inputs::ResidualRun;
use super::scale::Axis;
use super::style::{S, SU, palette};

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
        let spec = Spec {
            title: "Fit residuals",
            x_desc: "swing index",
            y_desc: y_label,
            x: Axis::linear((xlo - edge, xhi + edge), true),
            y: Axis::linear(yr.padded(0.08, 1.0), false),
            notes: skipped_note(skipped, "residuals"),
            subtitle: Vec::new(),
            empty: pts.is_empty(),
            legend_rows: 0,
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

/// km/h per m/s: the speed residuals are shown in the unit of the speed figure.
const KMH_PER_M_S: f64 = 3.6;

/// Coast-down speed residuals (measured − fitted, km/h) vs time since the start of each run,
/// one colour per run, with a zero line and dashed lines at ±2σ.
///
/// `sigma_m_s` is the speed noise σ the fit estimated (m/s); when it is absent, not finite or
/// not positive, σ is the root mean square of the residuals drawn, and the legend says which.
pub fn coastdown_residuals(
    runs: &[ResidualRun],
    sigma_m_s: Option<f64>,
) -> Result<String, PlotError> {
    for r in runs {
        check_len(
            &format!("coast-down residuals, run {:?}", r.label),
            "residual_m_s",
            r.residual_m_s.len(),
            "time_s",
            r.time_s.len(),
        )?;
    }
    guarded(|| {
        let mut skipped = 0usize;
        let data: Vec<(&str, Vec<(f64, f64)>)> = runs
            .iter()
            .map(|r| {
                let pts = finite_pairs(
                    r.time_s
                        .iter()
                        .copied()
                        .zip(r.residual_m_s.iter().map(|v| v * KMH_PER_M_S)),
                    &mut skipped,
                );
                (r.label.as_str(), pts)
            })
            .collect();
        let all = || data.iter().flat_map(|(_, p)| p.iter());
        let n = all().count();
        let (sigma, from_fit) = match sigma_m_s.map(|s| s * KMH_PER_M_S) {
            Some(s) if plottable(s) && s > 0.0 => (Some(s), true),
            _ if n > 0 => {
                let rms = (all().map(|p| p.1 * p.1).sum::<f64>() / n as f64).sqrt();
                ((plottable(rms) && rms > 0.0).then_some(rms), false)
            }
            _ => (None, false),
        };
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        yr.add(0.0);
        for &(x, y) in all() {
            xr.add(x);
            yr.add(y);
        }
        if let Some(s) = sigma {
            yr.add(2.4 * s);
        }
        // Symmetric about zero so that a bias is visible at a glance.
        let m = yr.lo.abs().max(yr.hi.abs());
        if m > 0.0 {
            yr.add(-m);
            yr.add(m);
        }
        if n > 0 {
            xr.add(0.0);
        }
        let with_data = data.iter().filter(|(_, p)| !p.is_empty()).count();
        let sigma_label = sigma.map(|s| {
            let source = if from_fit {
                "the fit's speed noise"
            } else {
                "RMS of these residuals"
            };
            format!("±2σ = ±{:.3} km/h (σ: {source})", 2.0 * s)
        });
        let spec = Spec {
            title: "Coast-down speed residuals (measured − fitted) vs time",
            x_desc: "time since start of run t (s)",
            y_desc: "speed residual v − v̂ (km/h)",
            x: Axis::linear(xr.padded_hi(0.03, 1.0), false),
            y: Axis::linear(yr.padded(0.08, 1.0), false),
            notes: skipped_note(skipped, "residuals"),
            subtitle: Vec::new(),
            empty: n == 0,
            legend_rows: with_data + usize::from(sigma_label.is_some()),
        };
        render(spec, |chart, plot_w| {
            let (x0, x1) = chart_x_range(chart);
            chart.draw_series(std::iter::once(PathElement::new(
                vec![(x0, 0.0), (x1, 0.0)],
                BLACK.stroke_width(SU),
            )))?;
            if let (Some(s), Some(label)) = (sigma, sigma_label) {
                let grey = BLACK.mix(0.6);
                chart
                    .draw_series([2.0 * s, -2.0 * s].map(|y| {
                        DashedPathElement::new(
                            vec![(x0, y), (x1, y)],
                            6 * SU,
                            4 * SU,
                            grey.stroke_width(SU),
                        )
                    }))?
                    .label(label)
                    .legend(move |(x, y)| {
                        DashedPathElement::new(
                            vec![(x, y), (x + 20 * S, y)],
                            6 * SU,
                            4 * SU,
                            grey.stroke_width(2 * SU),
                        )
                    });
            }
            for (i, (label, pts)) in data.iter().enumerate() {
                if pts.is_empty() {
                    continue;
                }
                let c = palette(i);
                // Points 6 px wide: one or two per 3-pixel column is all that can show.
                let marks = minmax_decimate(pts, x0, x1, (plot_w / 3).max(1));
                chart
                    .draw_series(
                        marks
                            .into_iter()
                            .map(|p| Circle::new(p, 2 * S, c.mix(0.6).filled())),
                    )?
                    .label(*label)
                    .legend(move |(x, y)| Circle::new((x + 10 * S, y), 4 * S, c.filled()));
            }
            Ok(())
        })
    })
}
