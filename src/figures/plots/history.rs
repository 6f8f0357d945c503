//! A tyre's history: the steady-state coefficient of every run over calendar time.

use plotters::prelude::*;

use super::chart::{Chart, Spec, chart_x_range, guarded, render};
use super::data::{Extent, minmax_decimate, plottable, skipped_note};
use super::error::PlotError;
use super::inputs::{HistoryPoint, HistorySeries, Surface};
use super::scale::Axis;
use super::style::{S, SU, palette};
use super::time_axis::{MAX_UNIX_S, MIN_UNIX_S};

/// Seconds in a day.
const DAY_S: f64 = 86_400.0;

/// The shortest time axis: runs seconds or milliseconds apart (uploads of one session) get
/// ten minutes around them, so that the axis has minute ticks with the date rather than one
/// second tick or none.
const MIN_SPAN_S: f64 = 600.0;

/// Steady-state coefficient (N/kN) ± its 95 % interval over time, one colour per method and
/// one marker per [`Surface`], with dates (UTC) on the x axis. When the series lie on more
/// than one surface, a subtitle says that their values are not directly comparable.
pub fn history(series: &[HistorySeries]) -> Result<String, PlotError> {
    guarded(|| {
        let mut skipped = 0usize;
        let data: Vec<(&str, Surface, Vec<HistoryPoint>)> = series
            .iter()
            .map(|s| {
                (
                    s.label.as_str(),
                    s.surface,
                    drawable(&s.points, &mut skipped),
                )
            })
            .collect();
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        for p in data.iter().flat_map(|(_, _, pts)| pts) {
            xr.add(p.time_unix_s);
            yr.add(p.value_n_per_kn);
            if has_bar(p) {
                yr.add(p.lo_n_per_kn);
                yr.add(p.hi_n_per_kn);
            }
        }
        let empty = data.iter().all(|(_, _, p)| p.is_empty());
        let legend_rows = data.iter().filter(|(_, _, p)| !p.is_empty()).count();
        let (ylo, yhi) = yr.padded(0.08, 0.5);
        // A single time gets four days around it: a readable day axis, not a second's.
        let (mut xlo, mut xhi) = xr.padded_abs(0.04, 4.0 * DAY_S);
        if xhi - xlo < MIN_SPAN_S {
            let mid = xlo / 2.0 + xhi / 2.0;
            (xlo, xhi) = (mid - MIN_SPAN_S / 2.0, mid + MIN_SPAN_S / 2.0);
        }
        let (xlo, xhi) = (xlo.max(MIN_UNIX_S), xhi.min(MAX_UNIX_S));
        let surfaces: Vec<Surface> = data
            .iter()
            .filter(|(_, _, p)| !p.is_empty())
            .map(|&(_, s, _)| s)
            .collect();
        let spec = Spec {
            title: "Steady-state rolling resistance over time (bars: 95 % interval)",
            x_desc: "date of run (UTC)",
            y_desc: "steady-state Cr (N/kN)",
            x: Axis::time(xlo, xhi),
            y: Axis::linear((ylo, yhi), false),
            notes: skipped_note(skipped, "results"),
            subtitle: surface_note(&surfaces),
            empty,
            legend_rows,
        };
        render(spec, |chart, _| {
            for (i, (label, surface, pts)) in data.iter().enumerate() {
                if !pts.is_empty() {
                    draw_series(chart, label, *surface, pts, palette(i))?;
                }
            }
            Ok(())
        })
    })
}

/// Characters of grey note text that fit one line of the chart's width.
const NOTE_LINE_CHARS: usize = 96;

/// The subtitle of a chart whose series lie on more than one surface: what each surface is and
/// that the values are not directly comparable; empty for one surface.
fn surface_note(surfaces: &[Surface]) -> Vec<String> {
    let mut present: Vec<Surface> = Vec::new();
    for &s in surfaces {
        if !present.contains(&s) {
            present.push(s);
        }
    }
    if present.len() < 2 {
        return Vec::new();
    }
    let order = [Surface::Flat, Surface::Drum, Surface::Road, Surface::Other];
    let parts: Vec<&str> = order
        .iter()
        .filter(|s| present.contains(s))
        .map(|s| match s {
            Surface::Flat => "● pendulum values are on a flat surface",
            Surface::Drum => "■ drum values on the drum's curvature",
            Surface::Road => "▲ vehicle values on a road",
            Surface::Other => "◆ other results on their own rig",
        })
        .collect();
    // Whole phrases per line, as many as fit the width (≈ 100 characters of note text).
    let last = parts.len() - 1;
    let phrases = parts.iter().enumerate().map(|(i, p)| {
        if i == last {
            format!("{p}:")
        } else {
            format!("{p},")
        }
    });
    let mut lines: Vec<String> = Vec::new();
    for phrase in phrases.chain(std::iter::once(
        "not directly comparable; the standards block converts pendulum and drum values to a \
         2.0 m drum"
            .to_string(),
    )) {
        match lines.last_mut() {
            Some(line) if line.chars().count() + 1 + phrase.chars().count() <= NOTE_LINE_CHARS => {
                line.push(' ');
                line.push_str(&phrase);
            }
            _ => lines.push(phrase),
        }
    }
    lines
}

/// A marker's two parts, one of them transparent (see [`marker`]).
type Marker = (Circle<(i32, i32), i32>, Polygon<(i32, i32)>);

/// The marker of `surface` centred `dx` drawing units right of `(0, 0)`, 8 px across: a
/// circle, or a square, triangle or diamond polygon. One element type for every surface (the
/// part a surface does not use is transparent, which the SVG backend leaves out), so that a
/// series' markers and its legend glyph are one plotters series.
fn marker(surface: Surface, c: RGBColor, dx: i32) -> Marker {
    let r = 4 * S;
    let shape: Vec<(i32, i32)> = match surface {
        Surface::Flat => Vec::new(),
        Surface::Drum => vec![(-r, -r), (r, -r), (r, r), (-r, r)],
        Surface::Road => vec![(0, -r - S), (r + S, r), (-r - S, r)],
        Surface::Other => vec![(0, -r - S), (r + S, 0), (0, r + S), (-r - S, 0)],
    };
    let (circle, polygon) = if surface == Surface::Flat {
        (c.filled(), TRANSPARENT.filled())
    } else {
        (TRANSPARENT.filled(), c.filled())
    };
    let shape = shape
        .into_iter()
        .map(|(x, y)| (x + dx, y))
        .collect::<Vec<_>>();
    (
        Circle::new((dx, 0), r, circle),
        Polygon::new(shape, polygon),
    )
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

/// One method: interval bars, a pale line joining the results in time order, and its
/// surface's marker per result.
fn draw_series(
    chart: &mut Chart<'_>,
    label: &str,
    surface: Surface,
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
        .draw_series(keep.iter().map(|p| {
            let (circle, polygon) = marker(surface, c, 0);
            EmptyElement::at((p.time_unix_s, p.value_n_per_kn)) + circle + polygon
        }))?
        .label(label)
        .legend(move |(x, y)| {
            EmptyElement::at((x, y))
                + PathElement::new(
                    vec![(10 * S, -7 * S), (10 * S, 7 * S)],
                    c.stroke_width(2 * SU),
                )
                + marker(surface, c, 10 * S).0
                + marker(surface, c, 10 * S).1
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
