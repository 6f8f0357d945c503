//! Unit tests of the pendulum fit on simulated traces (`crate::sim::pendulum`).

use super::*;
use crate::estimate::report::ModelDetails;
use crate::sim::pendulum::{PendulumSimConfig, simulate};

fn fit_sim(cfg: &PendulumSimConfig, opts: &PendulumOptions) -> FitReport {
    let tr = simulate(cfg).unwrap();
    fit_pendulum(&cfg.rig, cfg.contact_patch_m, &tr.t_s, &tr.angle_rad, opts).unwrap()
}

fn value(r: &FitReport, name: &str) -> (f64, f64) {
    let p = r.parameter(name).unwrap_or_else(|| panic!("no {name}"));
    (p.value, p.std_error)
}

#[test]
fn reference_rig_recovers_cr1_within_1_percent_and_cr2_within_3_percent() {
    let cfg = PendulumSimConfig::reference(2024);
    let r = fit_sim(&cfg, &PendulumOptions::default());
    let (cr1, se1) = value(&r, "cr1");
    let (cr2, se2) = value(&r, "cr2");
    let e1 = (cr1 - 0.005).abs() / 0.005;
    let e2 = (cr2 - 0.004).abs() / 0.004;
    eprintln!(
        "reference: cr1 {cr1:.6} ± {se1:.2e} ({:.3} %), cr2 {cr2:.6} ± {se2:.2e} ({:.3} %)",
        100.0 * e1,
        100.0 * e2
    );
    assert!(e1 < 0.01, "cr1 error {e1}");
    assert!(e2 < 0.03, "cr2 error {e2}");
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
    assert!(r.parameter("cr_combined").is_none());
    let ModelDetails::Pendulum(d) = &r.details else {
        panic!("not a pendulum report")
    };
    eprintln!(
        "max mu {:.3}, swings {}, period {:?} vs {:.3}, sigma {:.2e}, corr(cr1, l2) {:.3}",
        d.swings
            .iter()
            .map(|s| s.max_mu_required)
            .fold(0.0, f64::max),
        d.swings.len(),
        d.period_measured_s,
        d.period_rig_s,
        d.noise_sigma_rad,
        r.correlation.matrix[1][2]
    );
    assert!(r.diagnostics.condition_number.is_finite());
}

#[test]
fn sweep_of_rigs_is_within_three_standard_errors() {
    // (e, θ₀, fs, Cr1, Cr2, M, J_cm, σ, seed)
    let cases = [
        (0.15, 0.50, 200.0, 0.006, 0.003, 6000.0, 500.0, 2e-5, 1u64),
        (0.35, 0.70, 1000.0, 0.005, -0.002, 8000.0, 1500.0, 2e-5, 2),
        (0.25, 0.35, 500.0, 0.004, 0.0, 4000.0, 300.0, 2e-5, 3),
        (0.20, 0.60, 500.0, 0.008, 0.008, 7000.0, 1000.0, 1e-4, 4),
        (0.30, 0.55, 200.0, 0.005, -0.0025, 5000.0, 800.0, 2e-5, 5),
        (0.18, 0.65, 1000.0, 0.007, 0.0035, 8000.0, 1200.0, 5e-5, 6),
    ];
    for (e, th0, fs, cr1, cr2, m, j, sigma, seed) in cases {
        let mut cfg = PendulumSimConfig::reference(seed);
        cfg.rig.cg_offset_m = e;
        cfg.rig.mass_kg = m;
        cfg.rig.inertia_cm_kg_m2 = j;
        cfg.release_angle_rad = th0;
        cfg.sample_rate_hz = fs;
        cfg.cr1 = cr1;
        cfg.cr2 = cr2;
        cfg.noise_sigma_rad = sigma;
        cfg.encoder_offset_rad = 1e-3 * seed as f64;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        eprintln!(
            "case {seed}: warnings {:?}",
            r.warnings.iter().map(|w| &w.code).collect::<Vec<_>>()
        );
        let truth = [
            ("cr1", cr1),
            ("l2_m", cr2 * cfg.contact_patch_m),
            ("cr2", cr2),
            ("theta_off_rad", cfg.encoder_offset_rad),
        ];
        for (name, want) in truth {
            let (v, se) = value(&r, name);
            eprintln!(
                "case {seed}: {name} {v:.6e} ± {se:.2e} (truth {want:.6e}, z {:.2})",
                (v - want) / se
            );
            assert!(
                (v - want).abs() <= 3.0 * se,
                "case {seed}: {name} = {v} ± {se}, truth {want}"
            );
        }
    }
}

#[test]
fn small_release_cannot_separate_transient() {
    let mut cfg = PendulumSimConfig::reference(9);
    cfg.release_angle_rad = 0.15;
    let r = fit_sim(&cfg, &PendulumOptions::default());
    assert!(r.has_warning(WarningCode::CannotSeparateTransient));
    assert!(r.parameter("cr2").is_none());
    assert!(r.parameter("l2_m").is_none());
    let (c, se) = value(&r, "cr_combined");
    // Every half-swing lies inside the window: the loss rate is Cr1 + Cr2 throughout.
    assert!((c - 0.009).abs() < 3.0 * se.max(1e-5), "{c} ± {se}");
    let ModelDetails::Pendulum(d) = &r.details else {
        panic!("not a pendulum report")
    };
    assert!(!d.separated);
    assert!(d.swings.iter().all(|s| s.shorter_than_contact_patch));
}

#[test]
fn coverage_of_cr1_with_mems_noise_small() {
    let (hits, n) = coverage(40, 1000);
    eprintln!("coverage (small): {hits}/{n}");
    // Binomial(40, 0.95): 33 or more with probability > 0.99.
    assert!(hits >= 33, "{hits} of {n}");
}

#[test]
#[ignore = "slow: run with `cargo test --release -- --ignored coverage_of_cr1_with_mems_noise_full`"]
fn coverage_of_cr1_with_mems_noise_full() {
    let (hits, n) = coverage(200, 5000);
    let pct = 100.0 * hits as f64 / n as f64;
    eprintln!("coverage (full): {hits}/{n} = {pct:.1} %");
    assert!((90.0..=99.0).contains(&pct), "{pct} %");
}

fn coverage(n: usize, seed0: u64) -> (usize, usize) {
    let mut hits = 0;
    for k in 0..n {
        let mut cfg = PendulumSimConfig::reference(seed0 + k as u64);
        cfg.noise_sigma_rad = 1e-3;
        cfg.encoder_bits = None;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        let p = r.parameter("cr1").unwrap();
        if p.ci95[0] <= 0.005 && 0.005 <= p.ci95[1] {
            hits += 1;
        }
    }
    (hits, n)
}

/// Timing note (not a benchmark harness): `cargo test -- --ignored --nocapture
/// fit_timing` (the test profile is opt-level 2).
#[test]
#[ignore = "timing: run with `cargo test -- --ignored --nocapture fit_timing`"]
fn fit_timing() {
    let cases = [
        ("15k samples (30 s at 500 Hz)", 500.0, 30.0),
        ("1M samples (30 s at 33.3 kHz)", 1e6 / 30.0, 30.0),
        ("1M samples (1000 s at 1 kHz)", 1000.0, 1000.0),
    ];
    for (label, fs, dur) in cases {
        let mut cfg = PendulumSimConfig::reference(77);
        cfg.sample_rate_hz = fs;
        cfg.max_duration_s = dur;
        cfg.rest_after_s = dur;
        let t0 = std::time::Instant::now();
        let tr = simulate(&cfg).unwrap();
        let sim = t0.elapsed();
        let opts = PendulumOptions::default();
        let reps = if tr.t_s.len() < 100_000 { 50 } else { 5 };
        let t1 = std::time::Instant::now();
        let mut cr1 = 0.0;
        for _ in 0..reps {
            let r =
                fit_pendulum(&cfg.rig, cfg.contact_patch_m, &tr.t_s, &tr.angle_rad, &opts).unwrap();
            cr1 = r.parameter("cr1").unwrap().value;
        }
        let fit = t1.elapsed() / reps;
        eprintln!(
            "{label}: n = {}, simulate {sim:?}, fit {fit:?} (mean of {reps}), cr1 {cr1:.6}",
            tr.t_s.len()
        );
    }
}

#[test]
fn odd_inputs_never_panic() {
    use rand::{Rng, SeedableRng, rngs::StdRng};
    let rig = PendulumSimConfig::reference(1).rig;
    let opts = PendulumOptions::default();
    let t: Vec<f64> = (0..3000).map(|i| i as f64 * 0.002).collect();
    let mut rng = StdRng::seed_from_u64(99);
    let mut walk = vec![0.0; 3000];
    for i in 1..3000 {
        walk[i] = walk[i - 1] + rng.random_range(-0.01..0.01);
    }
    let inputs: Vec<Vec<f64>> = vec![
        walk,
        t.iter().map(|&x| 0.4 * (3.77 * x).cos()).collect(),
        t.iter().map(|&x| if x > 1.0 { 0.3 } else { 0.0 }).collect(),
        t.iter()
            .map(|&x| if (x - 3.0).abs() < 0.003 { 1.0 } else { 0.0 })
            .collect(),
        t.iter().map(|&x| 0.001 * x).collect(),
        t.iter()
            .map(|&x| 0.6 * (-x).exp() * (3.77 * x).cos())
            .collect(),
    ];
    for (k, theta) in inputs.iter().enumerate() {
        for len in [3, 17, 200, 3000] {
            match fit_pendulum(&rig, 0.22, &t[..len], &theta[..len], &opts) {
                Ok(r) => {
                    for p in &r.parameters {
                        assert!(
                            p.value.is_finite() && p.std_error.is_finite(),
                            "input {k} len {len}: {p:?}"
                        );
                    }
                }
                Err(e) => assert!(!e.reasons.is_empty(), "input {k} len {len}"),
            }
        }
    }
}

#[test]
fn release_at_the_first_sample_warns_no_static_samples() {
    let mut cfg = PendulumSimConfig::reference(41);
    cfg.static_before_s = 0.0;
    let r = fit_sim(&cfg, &PendulumOptions::default());
    assert!(
        r.has_warning(WarningCode::NoStaticSamples),
        "{:?}",
        r.warnings
    );
    let (cr1, se) = value(&r, "cr1");
    assert!((cr1 - 0.005).abs() < 4.0 * se.max(1e-6), "{cr1} ± {se}");
}

#[test]
fn coarse_encoder_warns() {
    let mut cfg = PendulumSimConfig::reference(31);
    cfg.encoder_bits = Some(10);
    cfg.noise_sigma_rad = 0.0;
    let r = fit_sim(&cfg, &PendulumOptions::default());
    assert!(
        r.has_warning(WarningCode::AngleQuantisedCoarsely),
        "{:?}",
        r.warnings
    );
}

#[test]
fn clipped_angle_warns() {
    let cfg = PendulumSimConfig::reference(32);
    let tr = simulate(&cfg).unwrap();
    let clipped: Vec<f64> = tr.angle_rad.iter().map(|v| v.clamp(-0.5, 0.5)).collect();
    match fit_pendulum(
        &cfg.rig,
        cfg.contact_patch_m,
        &tr.t_s,
        &clipped,
        &PendulumOptions::default(),
    ) {
        Ok(r) => assert!(r.has_warning(WarningCode::AngleClipped), "{:?}", r.warnings),
        Err(e) => panic!("clipped trace should still be analysed with a warning: {e}"),
    }
}

#[test]
fn trace_cut_mid_swing_warns() {
    let mut cfg = PendulumSimConfig::reference(5);
    cfg.max_duration_s = 8.0;
    let r = fit_sim(&cfg, &PendulumOptions::default());
    assert!(r.has_warning(WarningCode::TraceEndsBeforeRest));
    let ModelDetails::Pendulum(d) = &r.details else {
        panic!("not a pendulum report")
    };
    assert!(!d.ends_at_rest);
    assert!(d.rest_angle_rad.is_none());
}

#[test]
fn rest_angle_is_measured_not_zero() {
    let cfg = PendulumSimConfig::reference(12);
    let tr = simulate(&cfg).unwrap();
    let r = fit_pendulum(
        &cfg.rig,
        cfg.contact_patch_m,
        &tr.t_s,
        &tr.angle_rad,
        &PendulumOptions::default(),
    )
    .unwrap();
    let ModelDetails::Pendulum(d) = &r.details else {
        panic!("not a pendulum report")
    };
    let rest = d.rest_angle_rad.unwrap();
    let truth = *tr.truth.turning_angles_rad.last().unwrap();
    assert!((rest - truth).abs() < 1e-4, "{rest} vs {truth}");
    assert!(rest.abs() > 1e-3);
    assert_eq!(d.turning_points.len(), tr.truth.turning_angles_rad.len());
    assert!(d.swings.last().unwrap().stick);
}

#[test]
fn degenerate_traces_are_errors_with_reasons() {
    let rig = PendulumSimConfig::reference(1).rig;
    let opts = PendulumOptions::default();
    let empty = fit_pendulum(&rig, 0.22, &[], &[], &opts).unwrap_err();
    assert_eq!(empty.reasons[0].code, WarningCode::TraceTooShort);
    let t: Vec<f64> = (0..2000).map(|i| i as f64 * 0.002).collect();
    let flat = vec![0.1; 2000];
    let e = fit_pendulum(&rig, 0.22, &t, &flat, &opts).unwrap_err();
    assert_eq!(e.reasons[0].code, WarningCode::NoMotion);
    let mut bad = rig;
    bad.mass_kg = 0.0;
    let e = fit_pendulum(&bad, -1.0, &t, &flat, &opts).unwrap_err();
    assert!(e.reasons.len() >= 2);
    // One swing only: too few swings.
    let one: Vec<f64> = t
        .iter()
        .map(|&x| {
            if x < 1.0 {
                0.3
            } else {
                0.3 * (3.0 * (x - 1.0)).cos().max(-0.29)
            }
        })
        .collect();
    let e = fit_pendulum(&rig, 0.22, &t[..1300], &one[..1300], &opts);
    assert!(e.is_err());
}

#[test]
fn report_serialises_with_snake_case_fields() {
    let r = fit_sim(
        &PendulumSimConfig::reference(8),
        &PendulumOptions::default(),
    );
    let json = serde_json::to_value(&r).unwrap();
    assert_eq!(json["model_version"], MODEL_VERSION);
    assert!(json["details"]["pendulum"]["swings"][0]["max_mu_required"].is_number());
    assert!(json["parameters"][1]["ci95"].is_array());
    let back: FitReport = serde_json::from_value(json).unwrap();
    assert_eq!(back.parameters.len(), r.parameters.len());
}

#[test]
fn viscous_option_adds_a_parameter() {
    let mut cfg = PendulumSimConfig::reference(21);
    cfg.viscous_n_s_per_m = 40.0;
    let opts = PendulumOptions {
        viscous: true,
        ..PendulumOptions::default()
    };
    let r = fit_sim(&cfg, &opts);
    if let Some(p) = r.parameter("viscous_n_s_per_m") {
        assert!(
            (p.value - 40.0).abs() <= 4.0 * p.std_error,
            "{} ± {}",
            p.value,
            p.std_error
        );
    } else {
        assert!(r.has_warning(WarningCode::ViscousUnidentifiable));
    }
    let (cr1, se) = value(&r, "cr1");
    assert!((cr1 - 0.005).abs() <= 4.0 * se);
}
