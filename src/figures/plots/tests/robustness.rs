//! Inputs no caller should send but some will: mismatched columns, empty, non-finite, huge,
//! degenerate and hostile values. Every plot must answer with an SVG or an error, never panic.

use super::*;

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
    let e = coastdown_speed(&[run]).unwrap_err();
    assert!(e.to_string().contains("fitted_speed_m_s"), "{e}");
    let mut c = force_curves().remove(0);
    c.lo_n.pop();
    let e = coastdown_force(&[c]).unwrap_err();
    assert!(e.to_string().contains("`lo_n`"), "{e}");
}

/// The point sets every plot is tried on.
fn degenerate_cases() -> Vec<Vec<(f64, f64)>> {
    let n = f64::NAN;
    let inf = f64::INFINITY;
    vec![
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
    ]
}

/// Fits that are fine, half missing, and absurd.
fn degenerate_fits() -> [Option<CrCurve>; 4] {
    let n = f64::NAN;
    [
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
            t_95: f64::INFINITY,
        }),
    ]
}

/// An SVG with finite coordinates, whatever the input.
fn check(r: Result<String, PlotError>, what: &str, pts: &[(f64, f64)]) {
    let svg = r.unwrap_or_else(|e| panic!("{what} {pts:?}: {e}"));
    assert_svg(&svg, &[]);
}

#[test]
fn degenerate_pendulum_inputs_do_not_panic() {
    for pts in &degenerate_cases() {
        let (xs, ys): (Vec<f64>, Vec<f64>) = pts.iter().copied().unzip();
        check(pendulum_trace(&xs, &ys, pts), "trace", pts);
        let sw: Vec<SwingPoint> = pts
            .iter()
            .map(|&(d, c)| SwingPoint {
                length_m: d,
                apparent_cr: c,
            })
            .collect();
        for fit in degenerate_fits() {
            for lcp in [0.25, 0.0, -1.0, f64::NAN, 1e300, 1e-300] {
                check(pendulum_apparent_cr(&sw, fit, lcp), "apparent cr", pts);
            }
        }
        check(residuals(&xs, &ys, "r (J)"), "residuals", pts);
    }
}

#[test]
fn degenerate_coastdown_inputs_do_not_panic() {
    for pts in &degenerate_cases() {
        let (xs, ys): (Vec<f64>, Vec<f64>) = pts.iter().copied().unzip();
        let run = SpeedRun {
            label: "r".into(),
            time_s: xs.clone(),
            measured_speed_m_s: ys.clone(),
            fitted_speed_m_s: Some(ys.clone()),
        };
        check(coastdown_speed(std::slice::from_ref(&run)), "speed", pts);
        let curve = ForceCurve {
            label: "c".into(),
            speed_m_s: xs.clone(),
            force_n: ys.clone(),
            lo_n: ys.iter().map(|y| y - 1.0).collect(),
            hi_n: ys.clone(),
        };
        check(coastdown_force(std::slice::from_ref(&curve)), "force", pts);
    }
    check(coastdown_speed(&[]), "speed none", &[]);
    check(coastdown_force(&[]), "force none", &[]);
}

#[test]
fn degenerate_history_inputs_do_not_panic() {
    for pts in &degenerate_cases() {
        let points = |scale: f64, hi: Option<f64>| -> Vec<HistoryPoint> {
            pts.iter()
                .map(|&(t, v)| HistoryPoint {
                    time_unix_s: t * scale,
                    value_n_per_kn: v,
                    lo_n_per_kn: v - 1.0,
                    hi_n_per_kn: hi.map_or(f64::NAN, |h| v + h),
                })
                .collect()
        };
        let hs = HistorySeries {
            label: "h".into(),
            surface: Surface::Flat,
            points: points(1.0, None),
        };
        check(history(std::slice::from_ref(&hs)), "history", pts);
        // Scaled past year 9999: skipped, not wrapped round.
        let hs2 = HistorySeries {
            label: "h2".into(),
            surface: Surface::Drum,
            points: points(1e9, Some(1.0)),
        };
        check(history(&[hs, hs2]), "history 2", pts);
    }
    check(history(&[]), "history none", &[]);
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
        assert_eq!(count(&svg, "<circle"), 0);
    }
    let svg = residuals(&[1.0, 2.0], &[f64::NAN, f64::NAN], "r (J)").unwrap();
    assert_svg(&svg, &["no data", "2 residuals not finite"]);
    let svg = residuals(&[1.0, 2.0], &[f64::NAN, 1.0], "r (J)").unwrap();
    assert_svg(&svg, &["1 of the residuals is not finite"]);
}

#[test]
fn many_markers_are_reduced() {
    let tps: Vec<(f64, f64)> = (0..1_000_000).map(|i| (i as f64, (i % 7) as f64)).collect();
    let svg = pendulum_trace(&[], &[], &tps).unwrap();
    assert!(svg.len() < 300_000, "{}", svg.len());
    let hs = HistorySeries {
        label: "many".into(),
        surface: Surface::Flat,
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
    // Two per time column at most, plus the legend's.
    assert!(count(&svg, "<circle") <= 2 * 200 + 1);
}

#[test]
fn user_text_is_escaped() {
    let svg = residuals(&[1.0], &[0.5], "<script>alert(1)</script> & (J)").unwrap();
    assert!(!svg.contains("<script>"));
    assert!(svg.contains("&lt;script&gt;"));
    let hs = HistorySeries {
        label: "a\"<b>'&".into(),
        surface: Surface::Other,
        points: history_series().remove(0).points,
    };
    let svg = history(&[hs]).unwrap();
    assert!(!svg.contains("<b>"));
    assert_svg(&svg, &["a\"<b>'&"]);
}
