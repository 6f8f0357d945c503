//! Each figure kind on typical data: a well-formed SVG with its title, axis descriptions
//! (with units) and legend, and the number of marks the data calls for.

use std::time::Instant;

use super::*;
use crate::figures::plots::data::minmax_decimate;

/// The tick labels of `svg` that look like `pattern` (digits as `9`).
fn labels_like<'a>(svg: &'a str, pattern: &str) -> Vec<&'a str> {
    let shape = |s: &str| -> String {
        s.chars()
            .map(|c| if c.is_ascii_digit() { '9' } else { c })
            .collect()
    };
    texts(svg)
        .into_iter()
        .filter(|t| shape(t) == pattern)
        .collect()
}

#[test]
fn pendulum_trace_renders_line_and_every_turning_point() {
    let (t, a, tps) = trace(15_000, 30.0);
    let svg = pendulum_trace(&t, &a, &tps).unwrap();
    assert_svg(
        &svg,
        &[
            "Pendulum angle vs time",
            "time t (s)",
            "angle θ (rad)",
            "turning points",
        ],
    );
    // The trace and its legend glyph; a marker per turning point and one in the legend.
    assert_eq!(count_in(&svg, "polyline", BLUE), 2);
    assert_eq!(count_in(&svg, "circle", VERMILLION), tps.len() + 1);
    assert_eq!(count(&svg, "<circle"), tps.len() + 1);
    assert!(!texts(&svg).iter().any(|t| t.contains("not shown")));
}

#[test]
#[expect(
    clippy::float_cmp,
    reason = "the reduction copies values; the test checks the maximum is among them"
)]
fn million_sample_trace_is_small_and_fast() {
    let (t, a, tps) = trace(1_000_000, 30.0);
    let start = Instant::now();
    let svg = pendulum_trace(&t, &a, &tps).unwrap();
    let took = start.elapsed();
    assert!(svg.len() < 300_000, "svg is {} bytes", svg.len());
    assert!(took.as_secs_f64() < 1.0, "took {took:?}");
    assert_svg(&svg, &["angle θ"]);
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
            "Apparent rolling resistance per half-swing",
            "half-swing length d (m)",
            "apparent Cr (N/kN)",
            "95 % confidence band",
            "fit Cr1 + ℓ2/d: Cr1 = 6.10 N/kN, ℓ2 = 0.90 mm",
            "contact patch L_cp = 0.250 m (shaded: d < L_cp)",
            "half-swings",
        ],
    );
    assert_eq!(count_in(&svg, "circle", VERMILLION), sw.len() + 1);
    assert_eq!(count_in(&svg, "polygon", BLUE), 1, "band");
    // The curve and its legend glyph; the L_cp marker (70 % black) and its glyph.
    assert_eq!(count_in(&svg, "polyline", BLUE), 2);
    assert_eq!(count(&svg, "opacity=\"0.7\""), 2);
    let no_fit = pendulum_apparent_cr(&sw, None, f64::NAN).unwrap();
    assert_svg(&no_fit, &["half-swings"]);
    assert_eq!(count(&no_fit, "<polygon"), 0);
    assert_eq!(count_in(&no_fit, "polyline", BLUE), 0);
    assert!(!no_fit.contains("L_cp"));
    assert_eq!(count_in(&no_fit, "circle", VERMILLION), sw.len() + 1);
}

#[test]
fn residuals_render_one_stem_per_swing() {
    let idx: Vec<f64> = (1..=20).map(f64::from).collect();
    let mut rng = Lcg(9);
    let r: Vec<f64> = idx.iter().map(|_| 0.4 * rng.next()).collect();
    let svg = residuals(&idx, &r, "energy residual (J)").unwrap();
    assert_svg(
        &svg,
        &["Fit residuals", "swing index", "energy residual (J)"],
    );
    // Twenty stems with a dot each; no legend.
    assert_eq!(count_in(&svg, "circle", BLUE), 20);
    assert_eq!(count_in(&svg, "polyline", BLUE), 20);
    assert_eq!(count(&svg, "<circle"), 20);
}

#[test]
fn coastdown_speed_renders_runs() {
    let runs = speed_runs();
    let svg = coastdown_speed(&runs).unwrap();
    let labels: Vec<&str> = RUNS.iter().map(|r| r.0).collect();
    assert_svg(&svg, &labels);
    assert_svg(
        &svg,
        &[
            "Coast-down speed vs time (points: measured, lines: fitted)",
            "speed v (km/h)",
            "time since start of run t (s)",
        ],
    );
    // Per run: the fitted line and the legend glyph's, pale points (one or two per 5-pixel
    // column) and the glyph's point.
    for (run, colour) in runs.iter().zip([BLUE, VERMILLION, GREEN]) {
        assert_eq!(count_in(&svg, "polyline", colour), 2);
        let points = count_in(&svg, "circle", colour);
        assert!(points > 50 && points <= run.time_s.len() + 1, "{points}");
    }
    assert!(svg.len() < 300_000);
}

/// A fitted curve that runs away (here to 10²⁰ km/h) neither sets the axis nor is drawn
/// off the chart: the axis follows the measured speeds and a note says what was left out.
#[test]
fn a_runaway_fitted_speed_does_not_set_the_axis() {
    let mut runs = speed_runs();
    runs.truncate(1);
    let fitted = runs[0].fitted_speed_m_s.as_mut().expect("a fit");
    let n = fitted.len();
    for v in &mut fitted[n - 10..] {
        *v = 1e20;
    }
    let svg = coastdown_speed(&runs).unwrap();
    let labels = texts(&svg);
    assert!(
        !labels
            .iter()
            .any(|t| t.contains("e20") || t.contains("e+20")),
        "{labels:?}"
    );
    // Measured speeds go to 120 km/h; the axis stays within a padded 0–150 km/h.
    let top = labels
        .iter()
        .filter_map(|t| t.parse::<f64>().ok())
        .fold(0.0, f64::max);
    assert!(
        (100.0..=150.0).contains(&top),
        "highest tick label {top}: {labels:?}"
    );
    assert!(
        labels
            .iter()
            .any(|t| t.contains("10 fitted values lie outside")),
        "{labels:?}"
    );
}

#[test]
fn coastdown_force_renders_bands() {
    let curves = force_curves();
    let svg = coastdown_force(&curves).unwrap();
    assert_svg(
        &svg,
        &[
            "Coast-down resistance force vs speed (shaded: 95 % confidence band)",
            "speed v (km/h)",
            "resistance force F (N)",
            "run 2: warm, 40 kN",
        ],
    );
    // Per curve: its band, its line and the legend glyph's line.
    for colour in [BLUE, VERMILLION, GREEN] {
        assert_eq!(count_in(&svg, "polygon", colour), 1);
        assert_eq!(count_in(&svg, "polyline", colour), 2);
    }
}

#[test]
fn history_renders_dates_and_bars() {
    let s = history_series();
    let svg = history(&s).unwrap();
    assert_svg(
        &svg,
        &[
            "Steady-state rolling resistance over time (bars: 95 % interval)",
            "steady-state Cr (N/kN)",
            "date of run (UTC)",
            "drum ISO 28580",
        ],
    );
    // 2024-01-01 to 2025-05-17: quarterly ticks.
    assert_eq!(
        labels_like(&svg, "9999-99-99"),
        [
            "2024-01-01",
            "2024-04-01",
            "2024-07-01",
            "2024-10-01",
            "2025-01-01",
            "2025-04-01"
        ]
    );
    // Per method: a dot, a bar and two caps per result, a line joining them, and the legend
    // glyph (a dot and a bar).
    for colour in [BLUE, VERMILLION, GREEN] {
        assert_eq!(count_in(&svg, "circle", colour), 9 + 1);
        assert_eq!(count_in(&svg, "polyline", colour), 9 * 3 + 1 + 1);
    }
}

/// All runs on one day (the usual first day of a tyre): hour ticks with the date.
#[test]
fn history_of_one_day_has_hour_ticks() {
    // 2024-03-10 09:00, 11:00 and 15:00 UTC.
    let s = series_at(
        "pendulum",
        &[1_710_061_200.0, 1_710_068_400.0, 1_710_082_800.0],
    );
    let svg = history(&[s]).unwrap();
    assert_svg(&svg, &["pendulum"]);
    assert_eq!(
        labels_like(&svg, "99-99 99:99"),
        ["03-10 10:00", "03-10 12:00", "03-10 14:00"]
    );
    // A single run: a day either side, labelled by date.
    let svg = history(&[series_at("pendulum", &[1_710_061_200.0])]).unwrap();
    assert_eq!(
        labels_like(&svg, "9999-99-99"),
        ["2024-03-09", "2024-03-10", "2024-03-11", "2024-03-12"]
    );
}

#[test]
fn history_before_1970_and_over_decades() {
    // 1969-11-01, 1969-12-31 and 1970-03-01.
    let s = series_at("pendulum", &[-5_270_400.0, -86_400.0, 5_097_600.0]);
    let svg = history(&[s]).unwrap();
    assert_eq!(
        labels_like(&svg, "9999-99-99"),
        [
            "1969-11-01",
            "1969-12-01",
            "1970-01-01",
            "1970-02-01",
            "1970-03-01"
        ]
    );
    // 1950, 1970, 2000 and 2024.
    let s = series_at(
        "external",
        &[-631_152_000.0, 0.0, 946_684_800.0, 1_704_067_200.0],
    );
    let svg = history(&[s]).unwrap();
    assert_eq!(labels_like(&svg, "9999"), ["1960", "1980", "2000", "2020"]);
}
