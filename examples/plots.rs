//! Renders every kind of figure of `rrlab::figures::plots` from fixed, synthetic inputs and writes
//! them as SVG files, for looking at the plots in a browser and for comparing the output of two
//! versions of the plotting code file by file.
//!
//! ```text
//! cargo run --example plots -- <output directory>
//! ```

use std::path::PathBuf;
use std::process::ExitCode;

use rrlab::figures::plots::{
    self, CrCurve, ForceCurve, HistoryPoint, HistorySeries, PlotError, SpeedRun, SwingPoint,
};

fn main() -> ExitCode {
    let Some(dir) = std::env::args_os().nth(1).map(PathBuf::from) else {
        eprintln!("usage: cargo run --example plots -- <output directory>");
        return ExitCode::from(2);
    };
    if let Err(e) = std::fs::create_dir_all(&dir) {
        eprintln!("cannot create {}: {e}", dir.display());
        return ExitCode::FAILURE;
    }
    let mut failed = false;
    for (name, svg) in figures() {
        let path = dir.join(format!("{name}.svg"));
        let written = svg
            .map_err(|e| e.to_string())
            .and_then(|svg| std::fs::write(&path, svg).map_err(|e| e.to_string()));
        match written {
            Ok(()) => println!("{}", path.display()),
            Err(e) => {
                eprintln!("{name}: {e}");
                failed = true;
            }
        }
    }
    if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

/// Every figure kind on typical data, then the awkward cases: degenerate inputs and time axes
/// from hours to centuries, across a leap day, a year boundary and 1970.
fn figures() -> Vec<(&'static str, Result<String, PlotError>)> {
    let (t, a, tps) = trace(15_000, 30.0);
    let (sw, fit) = swings();
    let idx: Vec<f64> = (1..=sw.len()).map(|i| i as f64).collect();
    let mut rng = Lcg(21);
    let res: Vec<f64> = idx.iter().map(|_| 0.35 * rng.next()).collect();
    let one_swing = [SwingPoint {
        length_m: 0.4,
        apparent_cr: 0.007,
    }];
    let day = 86_400.0;
    vec![
        ("pendulum_trace", plots::pendulum_trace(&t, &a, &tps)),
        (
            "pendulum_apparent_cr",
            plots::pendulum_apparent_cr(&sw, Some(fit), 0.25),
        ),
        (
            "residuals",
            plots::residuals(&idx, &res, "energy residual (J)"),
        ),
        ("coastdown_speed", plots::coastdown_speed(&speed_runs())),
        ("coastdown_force", plots::coastdown_force(&force_curves())),
        ("history", plots::history(&history_series())),
        (
            "degenerate_empty_trace",
            plots::pendulum_trace(&[], &[], &[]),
        ),
        (
            "degenerate_one_swing",
            plots::pendulum_apparent_cr(&one_swing, None, 0.25),
        ),
        (
            "degenerate_nan_residuals",
            plots::residuals(
                &[1.0, 2.0, 3.0],
                &[f64::NAN, 2.0, 2.0],
                "energy residual (J)",
            ),
        ),
        (
            "degenerate_one_history",
            plots::history(&[series("pendulum", &[1.7e9])]),
        ),
        // 2024-03-10, every run within six hours.
        (
            "history_one_day",
            plots::history(&[series(
                "pendulum",
                &[1_710_061_200.0, 1_710_068_400.0, 1_710_082_800.0],
            )]),
        ),
        // 2024-02-27 to 2024-03-02, across the leap day.
        (
            "history_leap_day",
            plots::history(&[series(
                "pendulum",
                &[1_708_992_000.0, 1_709_164_800.0, 1_709_337_600.0],
            )]),
        ),
        // 2023-12-20 to 2024-01-15.
        (
            "history_year_boundary",
            plots::history(&[series(
                "drum",
                &[1_703_030_400.0, 1_703_980_800.0, 1_705_276_800.0],
            )]),
        ),
        // 1969-11-01 to 1970-03-01.
        (
            "history_across_1970",
            plots::history(&[series("pendulum", &[-5_270_400.0, -86_400.0, 5_097_600.0])]),
        ),
        // 1950 to 2024.
        (
            "history_decades",
            plots::history(&[series(
                "external",
                &[-631_152_000.0, 0.0, 946_684_800.0, 1_704_067_200.0],
            )]),
        ),
        // A fortnight in 2024: daily or weekly ticks.
        (
            "history_fortnight",
            plots::history(&[series(
                "pendulum",
                &[1_704_067_200.0, 1_704_067_200.0 + 13.0 * day],
            )]),
        ),
    ]
}

/// One series with a result at each of `times` (unix seconds).
fn series(label: &str, times: &[f64]) -> HistorySeries {
    HistorySeries {
        label: label.into(),
        points: times
            .iter()
            .enumerate()
            .map(|(i, &t)| {
                let v = 6.2 + 0.05 * i as f64;
                HistoryPoint {
                    time_unix_s: t,
                    value_n_per_kn: v,
                    lo_n_per_kn: v - 0.2,
                    hi_n_per_kn: v + 0.2,
                }
            })
            .collect(),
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

/// Half-swings of [`trace`] with a known `Cr1 + ℓ2 / d` and its fit.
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

/// Three coast-downs from 120 to 20 km/h under a quadratic road load.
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

/// The road loads of [`speed_runs`] with a band that is narrowest near 70 km/h.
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

/// Three methods, nine results each, every 55 days from 2024-01-01.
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
