//! Fit residuals as stems from a zero line.

use plotters::prelude::*;

use super::chart::{Spec, chart_x_range, guarded, render};
use super::data::{Extent, finite_pairs, minmax_decimate, skipped_note};
use super::error::{PlotError, check_len};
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
