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
    // Per curve: its band, the band's two edges, its line and the legend glyph's line.
    for colour in [BLUE, VERMILLION, GREEN] {
        assert_eq!(count_in(&svg, "polygon", colour), 1);
        assert_eq!(count_in(&svg, "polyline", colour), 4);
    }
}

/// The 95 % band is a filled polygon that encloses an area (on screen, not a sliver along the
/// line), in a light tint, with a legend entry of its own that gives the half-widths.
#[test]
fn coastdown_force_band_is_visible_with_a_legend_entry() {
    let curves = force_curves();
    let svg = coastdown_force(&curves).unwrap();
    // Half-widths 3 + 0.4·|v − 19| N over 5.6–33.3 m/s.
    assert_svg(&svg, &["shaded: 95 % confidence band, ±3.01 to ±8.73 N"]);
    for colour in [BLUE, VERMILLION, GREEN] {
        let band = tags(&svg, "polygon")
            .into_iter()
            .find(|t| t.contains(&format!("\"{colour}\"")))
            .expect("a band");
        assert!(band.contains("opacity=\"0.25\""), "{band}");
        let pts = points(band);
        assert!(pts.len() >= 4);
        // At least 2 px high over 500 px of width: 1000 px², 16 000 square drawing units.
        let area = polygon_area(&pts);
        assert!(area > 16_000.0, "band area {area}");
    }
    // The legend glyph of the bands: a light grey box.
    assert!(tags(&svg, "rect").iter().any(|t| t.contains("\"#CCCCCC\"")));
    // A curve without a band gets no band entry.
    let mut bare = force_curves();
    for c in &mut bare {
        c.lo_n.clear();
        c.hi_n.clear();
    }
    let svg = coastdown_force(&bare).unwrap();
    assert!(!svg.contains("confidence band, ±"));
    assert_eq!(count(&svg, "<polygon"), 0);
    // A well-determined fit: bands of hundredths of a newton on a 300 N axis are drawn all
    // the same, and the legend says they are thinner than the line.
    let mut tight = force_curves();
    for c in &mut tight {
        for (i, f) in c.force_n.iter().enumerate() {
            c.lo_n[i] = f - 0.002 - 0.0005 * i as f64;
            c.hi_n[i] = f + 0.002 + 0.0005 * i as f64;
        }
    }
    let svg = coastdown_force(&tight).unwrap();
    assert_svg(
        &svg,
        &["shaded: 95 % confidence band, ±0.0020 to ±0.032 N: narrower than the line"],
    );
    assert_eq!(count(&svg, "<polygon"), 3);
}

/// Every legend sits in a band reserved for it at the top of the plotting area: every mark
/// of the data (markers, lines, bands, bars) lies below the legend's box, however many
/// entries it has and wherever the data are highest; only the legend's own glyphs are inside.
#[test]
fn legends_are_in_a_band_of_their_own_and_hide_no_data() {
    let (t, a, tps) = trace(3_000, 30.0);
    let (sw, fit) = swings();
    let mut history_s = history_series();
    // The highest point at the right, where legends used to be drawn over the data.
    history_s[0].points[8].value_n_per_kn = 9.0;
    let cases = [
        ("trace", pendulum_trace(&t, &a, &tps).unwrap(), 2),
        (
            "apparent cr",
            pendulum_apparent_cr(&sw, Some(fit), 0.25).unwrap(),
            4,
        ),
        ("speed", coastdown_speed(&speed_runs()).unwrap(), 3),
        ("force", coastdown_force(&force_curves()).unwrap(), 4),
        (
            "residuals",
            coastdown_residuals(&residual_runs(), Some(0.02)).unwrap(),
            4,
        ),
        ("history", history(&history_s).unwrap(), 3),
    ];
    for (what, svg, rows) in cases {
        let (top, bottom) = legend_box(&svg).unwrap_or_else(|| panic!("{what}: no legend"));
        // A row of 12.5 px text per entry, and not much more.
        let per_row = (bottom - top) / rows as f64 / 4.0;
        assert!(
            (15.0..=30.0).contains(&per_row),
            "{what}: {per_row} px per row"
        );
        let inside = |y: f64| y >= top && y <= bottom;
        let mut below = 0;
        for tag in tags(&svg, "circle") {
            let cy = attr(tag, "cy").expect("cy");
            let r = attr(tag, "r").expect("r");
            assert!(cy - r > bottom || inside(cy), "{what}: circle at {cy}");
            below += usize::from(cy > bottom);
        }
        assert!(below > 0 || what == "force", "{what}: no markers");
        for tag in tags(&svg, "polyline")
            .into_iter()
            .chain(tags(&svg, "polygon"))
        {
            // Axes and ticks are black, grid lines light grey; the frame may pass the legend.
            if tag.contains("\"#DDDDDD\"")
                || (tag.contains("\"#000000\"") && tag.contains("opacity=\"1\""))
            {
                continue;
            }
            let pts = points(tag);
            let data = pts.iter().all(|p| p.1 > bottom);
            let glyph = pts.iter().all(|p| inside(p.1));
            assert!(data || glyph, "{what}: {tag}");
        }
        // No tick label in the band: the y labels (right-aligned left of the plot) are below
        // the legend's top.
        for tag in tags(&svg, "text") {
            if tag.contains("text-anchor=\"end\"") {
                let y = attr(tag, "y").expect("y");
                assert!(
                    y > bottom - 40.0,
                    "{what}: a y tick label at {y} in the band"
                );
            }
        }
    }
    // A plot without a legend has no band.
    let svg = residuals(&[1.0, 2.0], &[0.1, -0.1], "r (J)").unwrap();
    assert!(legend_box(&svg).is_none());
}

/// Three runs of speed residuals: noise of 0.02 m/s and, in the third run, a drift.
fn residual_runs() -> Vec<ResidualRun> {
    let mut rng = Lcg(13);
    (0..3)
        .map(|r| {
            let time_s: Vec<f64> = (0..400).map(|i| f64::from(i) * 0.25).collect();
            let residual_m_s = time_s
                .iter()
                .map(|t| 0.02 * rng.next() + if r == 2 { 0.001 * t } else { 0.0 })
                .collect();
            ResidualRun {
                label: format!("run {} (4000 N)", r + 1),
                time_s,
                residual_m_s,
            }
        })
        .collect()
}

#[test]
fn coastdown_residuals_render_points_zero_line_and_two_sigma() {
    let runs = residual_runs();
    let svg = coastdown_residuals(&runs, Some(0.02)).unwrap();
    assert_svg(
        &svg,
        &[
            "Coast-down speed residuals (measured − fitted) vs time",
            "time since start of run t (s)",
            "speed residual v − v̂ (km/h)",
            "run 1 (4000 N)",
            "run 3 (4000 N)",
            "±2σ = ±0.144 km/h (σ: the fit's speed noise)",
        ],
    );
    // Per run: pale points (at most two per 3-pixel column) and the legend's dot.
    for colour in [BLUE, VERMILLION, GREEN] {
        let n = count_in(&svg, "circle", colour);
        assert!(n > 100 && n <= 401, "{n}");
    }
    // The zero line and the ±2σ lines span the plot at their heights: find the y of the
    // tick label "0.00" and check the zero line is there, and the ±2σ lines symmetric about it.
    let (_, legend_bottom) = legend_box(&svg).expect("a legend");
    let dashed: Vec<f64> = tags(&svg, "polyline")
        .into_iter()
        .filter(|t| t.contains("opacity=\"0.6\"") && t.contains("\"#000000\""))
        .filter_map(|t| points(t).first().map(|p| p.1))
        .filter(|&y| y > legend_bottom)
        .collect();
    assert!(dashed.len() > 20, "dashed segments: {}", dashed.len());
    let (hi, lo) = (
        dashed.iter().copied().fold(f64::INFINITY, f64::min),
        dashed.iter().copied().fold(f64::NEG_INFINITY, f64::max),
    );
    // The zero line: black, level, across the plot, between the ±2σ lines.
    let zero: Vec<f64> = tags(&svg, "polyline")
        .into_iter()
        .filter(|t| t.contains("\"#000000\"") && !t.contains("opacity=\"0.6\""))
        .filter_map(|t| {
            let pts = points(t);
            let level = pts.len() >= 2 && pts.iter().all(|p| (p.1 - pts[0].1).abs() < 0.5);
            let wide = pts.last()?.0 - pts[0].0 > 1600.0;
            (level && wide && pts[0].1 > hi && pts[0].1 < lo).then_some(pts[0].1)
        })
        .collect();
    assert_eq!(zero.len(), 1, "{zero:?}");
    let zero = zero[0];
    assert!(((zero - hi) - (lo - zero)).abs() <= 4.0, "{hi} {zero} {lo}");
    assert!(zero - hi > 80.0, "{hi} {zero}");
    // Without the fit's σ, the residuals' RMS; the legend says so.
    let svg = coastdown_residuals(&runs, None).unwrap();
    assert!(svg.contains("(σ: RMS of these residuals)"));
    let svg = coastdown_residuals(&runs, Some(f64::NAN)).unwrap();
    assert!(svg.contains("(σ: RMS of these residuals)"));
    // Mismatched columns are an error; nothing gives "no data".
    let mut bad = residual_runs();
    bad[0].time_s.pop();
    assert!(coastdown_residuals(&bad, Some(0.02)).is_err());
    assert_svg(&coastdown_residuals(&[], None).unwrap(), &["no data"]);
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
    // Per method: its surface's marker (pendulum circles, drum squares, external diamonds),
    // a bar and two caps per result, a line joining them, and the legend glyph (a marker and
    // a bar).
    assert_eq!(count_in(&svg, "circle", BLUE), 9 + 1);
    assert_eq!(count_in(&svg, "polygon", BLUE), 0);
    for colour in [VERMILLION, GREEN] {
        assert_eq!(count_in(&svg, "circle", colour), 0);
        assert_eq!(count_in(&svg, "polygon", colour), 9 + 1);
    }
    let squares = tags(&svg, "polygon")
        .into_iter()
        .filter(|t| t.contains(VERMILLION))
        .all(|t| points(t).len() == 4);
    assert!(squares);
    for colour in [BLUE, VERMILLION, GREEN] {
        assert_eq!(count_in(&svg, "polyline", colour), 9 * 3 + 1 + 1);
    }
    // Three surfaces: the subtitle says the values are not directly comparable.
    assert_svg(
        &svg,
        &[
            "● pendulum values are on a flat surface, ■ drum values on the drum's curvature,",
            "◆ other results on their own rig:",
            "not directly comparable; the standards block converts pendulum and drum values to a 2.0 m drum",
        ],
    );
    // Every line of it fits the width (≈ 0.57 em per character of 12 px text, 692 px).
    for line in texts(&svg)
        .iter()
        .filter(|t| t.contains("values") || t.contains("results"))
    {
        assert!(line.chars().count() <= 96, "{line}");
    }
    // One surface: no subtitle.
    let one = history(&history_series()[..1]).unwrap();
    assert!(!one.contains("not directly comparable"));
}

/// Runs uploaded seconds apart (a demo, a script) get ten minutes of axis with at least three
/// minute ticks that carry the date, not a few seconds of axis with one tick or none.
#[test]
fn history_of_runs_a_moment_apart_has_minute_ticks() {
    // 2024-03-10 09:00:00.5, 09:00:02 and 09:00:04 UTC.
    let t0 = 1_710_061_200.0;
    let s = series_at("pendulum", &[t0 + 0.5, t0 + 2.0, t0 + 4.0]);
    let svg = history(&[s]).unwrap();
    let ticks = labels_like(&svg, "99-99 99:99");
    assert!(ticks.len() >= 3, "{ticks:?} {:?}", texts(&svg));
    assert!(ticks.iter().all(|t| t.starts_with("03-10 ")), "{ticks:?}");
    assert!(ticks.contains(&"03-10 09:00"), "{ticks:?}");
    // Three runs, three markers and the legend's.
    assert_eq!(count_in(&svg, "circle", BLUE), 3 + 1);
    // Within a second of each other: one moment, a day either side, labelled by date.
    let s = series_at("pendulum", &[t0 + 0.1, t0 + 0.4, t0 + 0.9]);
    let svg = history(&[s]).unwrap();
    assert!(labels_like(&svg, "9999-99-99").len() >= 3);
    // Runs minutes apart on one day.
    let s = series_at("pendulum", &[t0, t0 + 60.0, t0 + 120.0, t0 + 180.0]);
    let svg = history(&[s]).unwrap();
    assert!(labels_like(&svg, "99-99 99:99").len() >= 3);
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
