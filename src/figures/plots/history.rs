//! A tyre's history: the steady-state coefficient of every run over calendar time.

use plotters::prelude::*;

use super::chart::{Chart, Spec, chart_x_range, guarded, render};
use super::data::{Extent, minmax_decimate, plottable, skipped_note};
use super::error::PlotError;
use super::inputs::{HistoryPoint, HistorySeries};
use super::scale::Axis;
use super::style::{S, SU, palette};
use super::time_axis::{MAX_UNIX_S, MIN_UNIX_S};

/// Seconds in a day.
const DAY_S: f64 = 86_400.0;

/// Steady-state coefficient (N/kN) ± its 95 % interval over time, one colour per method,
/// with dates (UTC) on the x axis.
pub fn history(series: &[HistorySeries]) -> Result<String, PlotError> {
    guarded(|| {
        let mut skipped = 0usize;
        let data: Vec<(&str, Vec<HistoryPoint>)> = series
            .iter()
            .map(|s| (s.label.as_str(), drawable(&s.points, &mut skipped)))
            .collect();
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        for p in data.iter().flat_map(|(_, pts)| pts) {
            xr.add(p.time_unix_s);
            yr.add(p.value_n_per_kn);
            if has_bar(p) {
                yr.add(p.lo_n_per_kn);
                yr.add(p.hi_n_per_kn);
            }
        }
        let empty = data.iter().all(|(_, p)| p.is_empty());
        let legend_rows = data.iter().filter(|(_, p)| !p.is_empty()).count();
        // Head-room at the top for the legend so that it never hides a point.
        let (ylo, yhi) = yr.padded(0.08, 0.5);
        let head = (legend_rows as f64 * 19.0 + 14.0) / 300.0;
        let yhi = yhi + (yhi - ylo) * head.min(0.6);
        // A single time gets four days around it: a readable day axis, not a second's.
        let (xlo, xhi) = xr.padded_abs(0.04, 4.0 * DAY_S);
        let (xlo, xhi) = (xlo.max(MIN_UNIX_S), xhi.min(MAX_UNIX_S));
        let spec = Spec {
            title: "Steady-state rolling resistance over time (bars: 95 % interval)",
            x_desc: "date of run (UTC)",
            y_desc: "steady-state Cr (N/kN)",
            x: Axis::time(xlo, xhi),
            y: Axis::linear((ylo, yhi), false),
            notes: skipped_note(skipped, "results"),
            empty,
            legend: Some(SeriesLabelPosition::UpperRight),
        };
        render(spec, |chart, _| {
            for (i, (label, pts)) in data.iter().enumerate() {
                if !pts.is_empty() {
                    draw_series(chart, label, pts, palette(i))?;
                }
            }
            Ok(())
        })
    })
}

/// The points with a time the axis can label and a plottable value, sorted by time; the others
/// are counted in `skipped`.
fn drawable(points: &[HistoryPoint], skipped: &mut usize) -> Vec<HistoryPoint> {
    let mut pts: Vec<HistoryPoint> = Vec::with_capacity(points.len());
    for p in points {
        if (MIN_UNIX_S..=MAX_UNIX_S).contains(&p.time_unix_s) && plottable(p.value_n_per_kn) {
            pts.push(*p);
        } else {
            *skipped += 1;
        }
    }
    pts.sort_by(|a, b| a.time_unix_s.total_cmp(&b.time_unix_s));
    pts
}

/// Whether the point's interval can be drawn.
fn has_bar(p: &HistoryPoint) -> bool {
    plottable(p.lo_n_per_kn) && plottable(p.hi_n_per_kn)
}

/// One method: interval bars, a pale line joining the results in time order, and a dot per
/// result.
fn draw_series(
    chart: &mut Chart<'_>,
    label: &str,
    pts: &[HistoryPoint],
    c: RGBColor,
) -> Result<(), PlotError> {
    let (x0, x1) = chart_x_range(chart);
    let keep = decimate_history(pts, x0, x1, 200);
    for p in keep.iter().filter(|p| has_bar(p)) {
        draw_bar(chart, p, c)?;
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
        .draw_series(
            keep.iter()
                .map(|p| Circle::new((p.time_unix_s, p.value_n_per_kn), 4 * S, c.filled())),
        )?
        .label(label)
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(
                    vec![(10 * S, -7 * S), (10 * S, 7 * S)],
                    c.stroke_width(2 * SU),
                )
                + Circle::new((10 * S, 0), 4 * S, c.filled())
        });
    Ok(())
}

/// The 95 % interval of `p` as a vertical bar with 8-pixel caps.
fn draw_bar(chart: &mut Chart<'_>, p: &HistoryPoint, c: RGBColor) -> Result<(), PlotError> {
    let (t, lo, hi) = (p.time_unix_s, p.lo_n_per_kn, p.hi_n_per_kn);
    chart.draw_series(std::iter::once(PathElement::new(
        vec![(t, lo), (t, hi)],
        c.stroke_width(2 * SU),
    )))?;
    let cap = |v: f64| {
        EmptyElement::at((t, v))
            + PathElement::new(vec![(-4 * S, 0), (4 * S, 0)], c.stroke_width(2 * SU))
    };
    chart.draw_series([cap(lo), cap(hi)])?;
    Ok(())
}

/// Keep at most two results (lowest and highest value) per time column; `pts` sorted by time.
#[expect(
    clippy::float_cmp,
    reason = "finds the very points the reduction kept: identity, not closeness"
)]
fn decimate_history(pts: &[HistoryPoint], x0: f64, x1: f64, columns: usize) -> Vec<HistoryPoint> {
    if pts.len() <= 2 * columns {
        return pts.to_vec();
    }
    let xy: Vec<(f64, f64)> = pts
        .iter()
        .map(|p| (p.time_unix_s, p.value_n_per_kn))
        .collect();
    let keep = minmax_decimate(&xy, x0, x1, columns);
    // `keep` is in time order like `pts`: one forward pass finds each kept point.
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
