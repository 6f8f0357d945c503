//! The coast-down figures: speed against time per run, and the fitted resistance force
//! against speed with its confidence band.

use plotters::prelude::*;

use super::chart::{Chart, Spec, chart_x_range, guarded, render};
use super::data::{Extent, finite_pairs, minmax_decimate, plottable, skipped_note};
use super::error::{PlotError, check_len};
use super::inputs::{ForceCurve, SpeedRun};
use super::scale::Axis;
use super::style::{S, SU, palette};

/// km/h per m/s: speeds are entered in SI units and shown the way drivers and standards read them.
const KMH_PER_M_S: f64 = 3.6;

/// One run of [`coastdown_speed`], plottable values only: `(t, km/h)` pairs.
struct SpeedData<'a> {
    label: &'a str,
    measured: Vec<(f64, f64)>,
    fitted: Vec<(f64, f64)>,
}

/// Coast-down speed (km/h) vs time: measured samples as points, the fitted model as a line of
/// the same colour, one colour per run.
pub fn coastdown_speed(runs: &[SpeedRun]) -> Result<String, PlotError> {
    for r in runs {
        let series = format!("coast-down speed, run {:?}", r.label);
        let n = r.time_s.len();
        check_len(
            &series,
            "measured_speed_m_s",
            r.measured_speed_m_s.len(),
            "time_s",
            n,
        )?;
        if let Some(f) = &r.fitted_speed_m_s {
            check_len(&series, "fitted_speed_m_s", f.len(), "time_s", n)?;
        }
    }
    guarded(|| {
        let mut skipped = 0usize;
        let mut data: Vec<SpeedData<'_>> =
            runs.iter().map(|r| speed_data(r, &mut skipped)).collect();
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        yr.add(0.0);
        // The speed axis follows what was measured: a fitted curve that runs away (a model
        // that does not describe the run) must not squash the data into a line at zero.
        let measured_any = data.iter().any(|d| !d.measured.is_empty());
        for &(x, y) in data.iter().flat_map(|d| d.measured.iter()) {
            xr.add(x);
            yr.add(y);
        }
        for &(x, y) in data.iter().flat_map(|d| d.fitted.iter()) {
            xr.add(x);
            if !measured_any {
                yr.add(y);
            }
        }
        let (y_lo, y_hi) = yr.padded_hi(0.05, 10.0);
        let mut cut = 0usize;
        for run in &mut data {
            let before = run.fitted.len();
            run.fitted.retain(|&(_, y)| (y_lo..=y_hi).contains(&y));
            cut += before - run.fitted.len();
        }
        let notes = match (skipped_note(skipped, "values"), cut) {
            (note, 0) => note,
            (note, n) => Some(
                note.map_or_else(String::new, |note| format!("{note}; "))
                    + &format!(
                        "{n} fitted values lie outside the measured speeds and are not drawn: the model does not follow this run"
                    ),
            ),
        };
        let empty = data
            .iter()
            .all(|d| d.measured.is_empty() && d.fitted.is_empty());
        let legend_rows = data
            .iter()
            .filter(|d| !(d.measured.is_empty() && d.fitted.is_empty()))
            .count();
        if !empty {
            xr.add(0.0);
        }
        let spec = Spec {
            title: "Coast-down speed vs time (points: measured, lines: fitted)",
            x_desc: "time since start of run t (s)",
            y_desc: "speed v (km/h)",
            x: Axis::linear(xr.padded_hi(0.03, 1.0), false),
            y: Axis::linear((y_lo, y_hi), false),
            notes,
            subtitle: Vec::new(),
            empty,
            legend_rows,
        };
        render(spec, |chart, plot_w| {
            for (i, run) in data.iter().enumerate() {
                draw_speed_run(chart, run, palette(i), plot_w)?;
            }
            Ok(())
        })
    })
}

fn speed_data<'a>(r: &'a SpeedRun, skipped: &mut usize) -> SpeedData<'a> {
    let kmh = |t: &[f64], v: &[f64], skipped: &mut usize| {
        finite_pairs(
            t.iter().copied().zip(v.iter().map(|v| v * KMH_PER_M_S)),
            skipped,
        )
    };
    SpeedData {
        label: &r.label,
        measured: kmh(&r.time_s, &r.measured_speed_m_s, skipped),
        fitted: r
            .fitted_speed_m_s
            .as_ref()
            .map_or_else(Vec::new, |f| kmh(&r.time_s, f, skipped)),
    }
}

/// One run: pale points (one per 5-pixel column), the fitted line, and a legend entry that
/// shows both.
fn draw_speed_run(
    chart: &mut Chart<'_>,
    run: &SpeedData<'_>,
    c: RGBColor,
    plot_w: usize,
) -> Result<(), PlotError> {
    let (x0, x1) = chart_x_range(chart);
    let has_fit = !run.fitted.is_empty();
    if !run.measured.is_empty() {
        let marks = minmax_decimate(&run.measured, x0, x1, (plot_w / 5).max(1));
        chart.draw_series(
            marks
                .into_iter()
                .map(|p| Circle::new(p, 3 * S, c.mix(0.3).filled())),
        )?;
    }
    if has_fit {
        let line = minmax_decimate(&run.fitted, x0, x1, plot_w.max(1));
        chart.draw_series(std::iter::once(PathElement::new(
            line,
            c.stroke_width(2 * SU),
        )))?;
    }
    if run.measured.is_empty() && !has_fit {
        return Ok(());
    }
    // A legend-only series: the glyph shows a point and, if fitted, the line.
    chart
        .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
        .label(run.label)
        .legend(move |(x, y)| {
            let w = if has_fit { 2 } else { 0 };
            EmptyElement::at((x, y))
                + PathElement::new(vec![(0, 0), (20 * S, 0)], c.stroke_width(w * SU))
                + Circle::new((10 * S, 0), 4 * S, c.mix(0.3).filled())
        });
    Ok(())
}

/// One curve of [`coastdown_force`], plottable values only, sorted by speed (km/h).
struct ForceData<'a> {
    label: &'a str,
    line: Vec<(f64, f64)>,
    /// `(speed, lo, hi)` with lo ≤ hi.
    band: Vec<(f64, f64, f64)>,
}

/// Coast-down resistance force vs speed (km/h), one line per curve with its 95 % confidence
/// band shaded in a light tint of the same colour and edged by thin lines, and a legend entry
/// for the bands that gives their half-widths in newtons: a band narrower than the line (a
/// well-determined fit) is then still read off the figure, not lost under the line.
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
        let data: Vec<ForceData<'_>> = curves.iter().map(|c| force_data(c, &mut skipped)).collect();
        let mut xr = Extent::default();
        let mut yr = Extent::default();
        for d in &data {
            for &(x, y) in &d.line {
                xr.add(x);
                yr.add(y);
            }
            for &(x, lo, hi) in &d.band {
                xr.add(x);
                yr.add(lo);
                yr.add(hi);
            }
        }
        let empty = data.iter().all(|d| d.line.is_empty() && d.band.is_empty());
        if !empty {
            xr.add(0.0);
            yr.add(0.0);
        }
        let band_label = band_label(&data, (yr.hi.max(0.0) - yr.lo.min(0.0)).max(1e-9));
        let legend_rows = data
            .iter()
            .filter(|d| !(d.line.is_empty() && d.band.is_empty()))
            .count()
            + usize::from(band_label.is_some());
        let spec = Spec {
            title: "Coast-down resistance force vs speed (shaded: 95 % confidence band)",
            x_desc: "speed v (km/h)",
            y_desc: "resistance force F (N)",
            x: Axis::linear(xr.padded_hi(0.03, 10.0), false),
            y: Axis::linear(yr.padded_hi(0.1, 10.0), false),
            notes: skipped_note(skipped, "values"),
            subtitle: Vec::new(),
            empty,
            legend_rows,
        };
        render(spec, |chart, plot_w| {
            for (i, curve) in data.iter().enumerate() {
                draw_force_band(chart, curve, palette(i), plot_w)?;
            }
            for (i, curve) in data.iter().enumerate() {
                draw_force_curve(chart, curve, palette(i), plot_w)?;
            }
            if let Some(label) = band_label {
                // A legend-only series for the bands of every curve.
                chart
                    .draw_series(std::iter::empty::<Circle<(f64, f64), i32>>())?
                    .label(label)
                    .legend(|(x, y)| {
                        Rectangle::new(
                            [(x, y - 6 * S), (x + 20 * S, y + 6 * S)],
                            BAND_GLYPH.filled(),
                        )
                    });
            }
            Ok(())
        })
    })
}

fn force_data<'a>(c: &'a ForceCurve, skipped: &mut usize) -> ForceData<'a> {
    let mut line = finite_pairs(
        c.speed_m_s
            .iter()
            .map(|v| v * KMH_PER_M_S)
            .zip(c.force_n.iter().copied()),
        skipped,
    );
    line.sort_by(|a, b| a.0.total_cmp(&b.0));
    let mut band: Vec<(f64, f64, f64)> = Vec::new();
    if !c.lo_n.is_empty() {
        for ((v, lo), hi) in c.speed_m_s.iter().zip(&c.lo_n).zip(&c.hi_n) {
            let v = v * KMH_PER_M_S;
            if [v, *lo, *hi].iter().all(|x| plottable(*x)) {
                band.push((v, lo.min(*hi), lo.max(*hi)));
            }
        }
        band.sort_by(|a, b| a.0.total_cmp(&b.0));
    }
    ForceData {
        label: &c.label,
        line,
        band,
    }
}

/// The legend glyph of the bands: a neutral light grey, since each curve's band has its
/// curve's tint.
const BAND_GLYPH: RGBColor = RGBColor(0xCC, 0xCC, 0xCC);

/// Opacity of a band's fill: light enough for the line and the other bands to show through,
/// dark enough to be seen on white.
const BAND_ALPHA: f64 = 0.25;

/// Nominal height of the plotting area, pixels: enough to tell a band thinner than the line.
const NOMINAL_PLOT_H_PX: f64 = 300.0;

/// The legend text of the bands, with the smallest and largest half-width over every curve
/// (two significant digits), and a warning when even the widest band is narrower than the
/// 2-px line on a y axis spanning `y_span_n` newtons; `None` when no curve has a band.
fn band_label(data: &[ForceData<'_>], y_span_n: f64) -> Option<String> {
    let mut half = Extent::default();
    for d in data.iter().filter(|d| d.band.len() >= 2) {
        for &(_, lo, hi) in &d.band {
            half.add((hi - lo) / 2.0);
        }
    }
    if half.is_empty() {
        return None;
    }
    let widest_px = 2.0 * half.hi / y_span_n * NOMINAL_PLOT_H_PX;
    let thin = if widest_px < 2.0 {
        ": narrower than the line"
    } else {
        ""
    };
    Some(format!(
        "shaded: 95 % confidence band, ±{} to ±{} N{thin}",
        two_digits(half.lo),
        two_digits(half.hi)
    ))
}

/// `v` with two significant digits (at least two decimals, at most six).
fn two_digits(v: f64) -> String {
    let decimals = if v > 0.0 && v.is_finite() {
        (1.0 - v.log10().floor()).clamp(2.0, 6.0) as usize
    } else {
        2
    };
    format!("{v:.decimals$}")
}

/// One curve's band (thinned to one point per pixel column): a light fill and thin edges.
fn draw_force_band(
    chart: &mut Chart<'_>,
    curve: &ForceData<'_>,
    c: RGBColor,
    plot_w: usize,
) -> Result<(), PlotError> {
    let band = &curve.band;
    if band.len() < 2 {
        return Ok(());
    }
    let step = band.len().div_ceil(plot_w.max(1));
    let thin: Vec<_> = band.iter().step_by(step.max(1)).copied().collect();
    let upper: Vec<(f64, f64)> = thin.iter().map(|&(x, _, hi)| (x, hi)).collect();
    let lower: Vec<(f64, f64)> = thin.iter().map(|&(x, lo, _)| (x, lo)).collect();
    let mut poly = upper.clone();
    poly.extend(lower.iter().rev());
    chart.draw_series(std::iter::once(Polygon::new(
        poly,
        c.mix(BAND_ALPHA).filled(),
    )))?;
    chart.draw_series(
        [upper, lower]
            .into_iter()
            .map(|edge| PathElement::new(edge, c.mix(0.6).stroke_width(SU))),
    )?;
    Ok(())
}

/// One curve: its line and a legend entry. A single point is drawn as a dot, since a
/// one-point line is invisible.
fn draw_force_curve(
    chart: &mut Chart<'_>,
    curve: &ForceData<'_>,
    c: RGBColor,
    plot_w: usize,
) -> Result<(), PlotError> {
    let (x0, x1) = chart_x_range(chart);
    if curve.line.is_empty() && curve.band.is_empty() {
        return Ok(());
    }
    let pts = minmax_decimate(&curve.line, x0, x1, plot_w.max(1));
    let single = pts.len() == 1;
    chart
        .draw_series(std::iter::once(PathElement::new(
            pts.clone(),
            c.stroke_width(2 * SU),
        )))?
        .label(curve.label)
        .legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 20 * S, y)], c.stroke_width(2 * SU))
        });
    if single {
        chart.draw_series(pts.into_iter().map(|p| Circle::new(p, 3 * S, c.filled())))?;
    }
    Ok(())
}
