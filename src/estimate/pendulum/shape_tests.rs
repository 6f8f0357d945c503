//! Tests of the alternative transient shape (exponential relaxation) and of the shape
//! comparison on pendulum fits.

use super::shapes::RelaxationDesign;
use super::tests::{fit_sim, independent_pendulum, independent_rig, value};
use super::*;
use crate::estimate::comparison::ShapeComparison;
use crate::estimate::report::{ModelDetails, Parameter};
use crate::sim::pendulum::PendulumSimConfig;

/// The mid rig: M 6000 kg, e 0.22 m, J_cm 700 kg m², r_e 0.52 m, two tyres, Cr1 0.006,
/// Cr2 0.003, L_cp 0.24 m, released from 0.62 rad.
fn mid_rig(seed: u64) -> PendulumSimConfig {
    let mut cfg = PendulumSimConfig::reference(seed);
    cfg.rig.mass_kg = 6000.0;
    cfg.rig.cg_offset_m = 0.22;
    cfg.rig.inertia_cm_kg_m2 = 700.0;
    cfg.rig.rolling_radius_m = 0.52;
    cfg.rig.test_tyres = 2;
    cfg.cr1 = 0.006;
    cfg.cr2 = 0.003;
    cfg.contact_patch_m = 0.24;
    cfg.release_angle_rad = 0.62;
    cfg
}

fn shapes_of(r: &FitReport) -> &ShapeComparison {
    r.diagnostics
        .transient_shapes
        .as_ref()
        .expect("a separated fit reports both shapes")
}

/// One matching trace (the reference rig, `rig == 0`, or the mid rig): whether
/// `transient_shape_uncertain` was raised. Also checks the comparison's bookkeeping.
fn matching_warns(rig: usize, noise: f64, seed: u64) -> bool {
    let mut cfg = if rig == 0 {
        PendulumSimConfig::reference(20_000 + seed)
    } else {
        mid_rig(30_000 + seed)
    };
    cfg.noise_sigma_rad = noise;
    if noise >= 1e-3 {
        // Beyond the 17-bit encoder's step: MEMS-grade noise on an unquantised angle.
        cfg.encoder_bits = None;
    }
    let r = fit_sim(&cfg, &PendulumOptions::default());
    let c = shapes_of(&r);
    let (cr1, _) = value(&r, "cr1");
    assert_eq!(c.steady_parameter, "cr1");
    assert_eq!(c.shapes[0].shape, "window");
    assert!(c.shapes[0].default && !c.shapes[1].default);
    assert_eq!(c.shapes[1].shape, "exponential_relaxation");
    assert!(c.nested_test.is_none());
    // The window shape is the fit's answer.
    assert_eq!(c.shapes[0].steady.value.to_bits(), cr1.to_bits());
    assert_eq!(c.shapes[1].n_parameters, c.shapes[0].n_parameters + 1);
    let warned = r.has_warning(WarningCode::TransientShapeUncertain);
    assert_eq!(warned, c.uncertain);
    warned
}

/// Alarms of `transient_shape_uncertain` over both rigs, the given noises and seeds.
fn matching_alarms(noises: &[f64], seeds: std::ops::Range<u64>) -> (usize, usize) {
    let mut alarms = 0;
    let mut n = 0;
    for rig in 0..2 {
        for &noise in noises {
            for seed in seeds.clone() {
                n += 1;
                if matching_warns(rig, noise, seed) {
                    alarms += 1;
                }
            }
        }
    }
    (alarms, n)
}

#[test]
fn matching_traces_rarely_doubt_the_window_shape() {
    // 2 rigs × 2 noise levels × 5 seeds = 20 traces: at most one alarm (5 %).
    let (alarms, n) = matching_alarms(&[1e-4, 1e-3], 0..5);
    assert!(alarms * 20 <= n, "{alarms} alarms in {n} matching traces");
}

#[test]
#[ignore = "slow: cargo test --release -- --ignored matching_traces_rarely_doubt_the_window_shape_large"]
fn matching_traces_rarely_doubt_the_window_shape_large() {
    // 2 rigs × 3 noise levels × 50 seeds = 300 traces.
    let (alarms, n) = matching_alarms(&[1e-4, 3e-4, 1e-3], 100..150);
    eprintln!("transient_shape_uncertain on matching traces: {alarms}/{n}");
    assert!(alarms * 20 <= n, "{alarms} alarms in {n} matching traces");
}

/// The independent generator with an exponentially relaxing transient, σ_r = 0.08 m:
/// (window z of Cr1, warned, relaxation Cr1 and σ_r with their standard errors,
/// the comparison).
fn relaxation_case(noise: f64, seed: u64) -> (f64, bool, Parameter, Parameter, ShapeComparison) {
    let rig = independent_rig();
    let (cr1, cr2, sigma_r, l_cp) = (0.005, 0.004, 0.08, 0.22);
    let law = move |s: f64| cr1 + cr2 * (-s / sigma_r).exp();
    let (t, a) = independent_pendulum(&rig, &law, 0.6, 500.0, noise, seed);
    let r = fit_pendulum(&rig, l_cp, &t, &a, &PendulumOptions::default()).unwrap();
    let (v, se) = value(&r, "cr1");
    let c = shapes_of(&r);
    let alt = &c.shapes[1];
    let sigma = alt
        .transient
        .iter()
        .find(|p| p.name == "sigma_r_m")
        .expect("σ_r is reported");
    assert!(sigma.ci95[0] <= sigma.value && sigma.value <= sigma.ci95[1]);
    (
        (v - cr1) / se,
        r.has_warning(WarningCode::TransientShapeUncertain),
        alt.steady.clone(),
        sigma.clone(),
        c.clone(),
    )
}

/// Asserts the contract on one relaxation trace: Cr1 within 3 SE or the warning, and the
/// relaxation shape recovers Cr1 and σ_r.
fn check_relaxation(noise: f64, seed: u64) -> (bool, ShapeComparison) {
    let (z, warned, cr1, sigma, c) = relaxation_case(noise, seed);
    assert!(
        z.abs() < 3.0 || warned,
        "σ_θ {noise}, seed {seed}: z = {z}, no warning"
    );
    // Measured: z ≈ −3.6 (Cr1 8.6 % low) under the window shape at every noise level;
    // the relaxation shape gives Cr1 and σ_r within their standard errors, up to the
    // generator's own operator-splitting bias (about 0.05 % of Cr1, allowed for as 0.2 %,
    // and 1 % of σ_r).
    assert!(
        (cr1.value - 0.005).abs() < 4.0 * cr1.std_error + 1e-5,
        "σ_θ {noise}, seed {seed}: relaxation Cr1 {cr1:?}"
    );
    assert!(
        (sigma.value - 0.08).abs() < 4.0 * sigma.std_error + 8e-4,
        "σ_θ {noise}, seed {seed}: σ_r {sigma:?}"
    );
    (warned, c)
}

#[test]
fn exponential_relaxation_is_doubted_and_the_relaxation_shape_recovers_cr1() {
    for (noise, seed) in [(2e-5, 11u64), (1e-4, 13), (1e-3, 14)] {
        assert!(check_relaxation(noise, seed).0, "σ_θ {noise}: no warning");
    }
}

#[test]
#[ignore = "slow: cargo test --release -- --ignored exponential_relaxation_shape_large"]
fn exponential_relaxation_shape_large() {
    let mut warned = 0;
    let (mut shifts, mut d_aic) = (Vec::new(), Vec::new());
    for noise in [1e-4, 3e-4, 1e-3] {
        for seed in 200..240 {
            let (w, c) = check_relaxation(noise, seed);
            warned += usize::from(w);
            shifts.push(c.steady_shift_std_errors);
            d_aic.push(c.shapes[1].aic - c.shapes[0].aic);
        }
    }
    let range = |v: &[f64]| {
        let lo = v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        format!("{lo:.2} … {hi:.2}")
    };
    eprintln!(
        "transient_shape_uncertain on relaxation traces: {warned}/120; shift {} SE, \
         AIC(relaxation) − AIC(window) {}",
        range(&shifts),
        range(&d_aic)
    );
}

#[test]
fn relaxation_column_tends_to_the_load_integral_for_a_long_sigma() {
    // As σ_r → ∞ the weight e^(−s/σ_r) → 1 and ∫ N e^(−s/σ_r) ds → ∫ N ds, which the
    // window design computes by its own code path (reported per half-swing).
    let cfg = PendulumSimConfig::reference(5);
    let tr = crate::sim::pendulum::simulate(&cfg).unwrap();
    let opts = PendulumOptions::default();
    let r = fit_pendulum(&cfg.rig, cfg.contact_patch_m, &tr.t_s, &tr.angle_rad, &opts).unwrap();
    let ModelDetails::Pendulum(d) = &r.details else {
        panic!("not a pendulum report")
    };
    let tpa = super::segment::turning_points(&cfg.rig, &tr.t_s, &tr.angle_rad, &opts).unwrap();
    let offset = r.parameter("theta_off_rad").map_or(0.0, |p| p.value);
    let trig = super::design::SampleTrig::new(&tpa);
    let relax = RelaxationDesign::new(&cfg.rig, &tpa, &trig, &tr.t_s, offset);
    let long = relax.swing_integrals(1e7);
    assert_eq!(long.len(), d.swings.len());
    for (k, (l, sw)) in long.iter().zip(&d.swings).enumerate() {
        let rel = (l / sw.load_integral_n_m - 1.0).abs();
        // The offset differs from the final pass's by the last (tiny) step only.
        assert!(
            rel < 1e-5,
            "half-swing {k}: {l} vs {}",
            sw.load_integral_n_m
        );
    }
    // A short σ_r concentrates the weight at the reversal: ∫ N e^(−s/σ) ds ≈ N₀ σ with
    // N₀ within 30 % of the static load M g (less at a large-angle reversal).
    let sigma = 1e-3;
    let short = relax.swing_integrals(sigma);
    let mg = cfg.rig.mass_kg * GRAVITY_M_S2;
    for (k, v) in short.iter().enumerate() {
        let n0 = v / sigma;
        assert!(
            (0.7 * mg..1.05 * mg).contains(&n0),
            "half-swing {k}: N₀ {n0} vs M g {mg}"
        );
    }
}

#[test]
fn relaxation_column_by_blocks_matches_the_sample_by_sample_sum() {
    // The blocks' series (one exponential per block) against one exponential per sample,
    // over the profile's whole range of σ_r and beyond, on two rigs and noise levels.
    for (seed, noise) in [(3u64, 1e-4), (11, 1e-3)] {
        let mut cfg = PendulumSimConfig::reference(seed);
        cfg.noise_sigma_rad = noise;
        let tr = crate::sim::pendulum::simulate(&cfg).unwrap();
        let opts = PendulumOptions::default();
        let tpa = super::segment::turning_points(&cfg.rig, &tr.t_s, &tr.angle_rad, &opts).unwrap();
        let trig = super::design::SampleTrig::new(&tpa);
        let relax = RelaxationDesign::new(&cfg.rig, &tpa, &trig, &tr.t_s, 0.0);
        let mut worst: f64 = 0.0;
        for sigma in [
            super::shapes::SIGMA_MIN_M * 0.999,
            super::shapes::SIGMA_MIN_M,
            0.0071,
            0.013,
            0.05,
            0.2,
            1.0,
            1e4,
        ] {
            let blocks = relax.swing_integrals(sigma);
            let samples = relax.swing_integrals_by_sample(sigma);
            assert_eq!(blocks.len(), samples.len());
            for (b, s) in blocks.iter().zip(&samples) {
                worst = worst.max((b / s - 1.0).abs());
            }
        }
        assert!(
            worst < 1e-10,
            "seed {seed}: worst relative difference {worst:e}"
        );
    }
}

#[test]
fn unseparated_fit_reports_no_shape_comparison() {
    let mut cfg = PendulumSimConfig::reference(9);
    cfg.release_angle_rad = 0.15;
    let r = fit_sim(&cfg, &PendulumOptions::default());
    assert!(r.has_warning(WarningCode::CannotSeparateTransient));
    assert!(r.diagnostics.transient_shapes.is_none());
}

#[test]
fn window_sweep_raises_no_shape_doubt() {
    // Window-model traces over a range of rigs, both signs of Cr2, encoder-grade noise
    // (where the shapes are easiest to tell apart and a spurious doubt would show).
    // (e, θ₀, Cr1, Cr2, M, J_cm, σ_θ, seed)
    let cases = [
        (0.15, 0.50, 0.006, 0.003, 6000.0, 500.0, 2e-5, 1u64),
        (0.35, 0.70, 0.005, -0.002, 8000.0, 1500.0, 2e-5, 2),
        (0.20, 0.60, 0.008, 0.008, 7000.0, 1000.0, 1e-4, 4),
        (0.30, 0.55, 0.005, -0.0025, 5000.0, 800.0, 2e-5, 5),
        (0.18, 0.65, 0.007, 0.0035, 8000.0, 1200.0, 5e-5, 6),
    ];
    for (e, th0, cr1, cr2, m, j, sigma, seed) in cases {
        let mut cfg = PendulumSimConfig::reference(seed);
        cfg.rig.cg_offset_m = e;
        cfg.rig.mass_kg = m;
        cfg.rig.inertia_cm_kg_m2 = j;
        cfg.release_angle_rad = th0;
        cfg.cr1 = cr1;
        cfg.cr2 = cr2;
        cfg.noise_sigma_rad = sigma;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        let c = shapes_of(&r);
        assert!(
            !r.has_warning(WarningCode::TransientShapeUncertain),
            "case {seed}: {:?}",
            c
        );
    }
}

#[test]
fn other_relaxations_are_recovered_or_flagged() {
    let rig = independent_rig();
    for (cr2, sigma_r, noise, seed) in [
        (0.004, 0.03, 1e-4, 51u64),
        (0.004, 0.15, 1e-4, 52),
        (0.004, 0.3, 1e-4, 53),
        (-0.002, 0.08, 1e-4, 54),
        (0.004, 0.15, 1e-3, 55),
        (0.004, 0.3, 1e-3, 56),
    ] {
        let cr1 = 0.005;
        let law = move |s: f64| cr1 + cr2 * (-s / sigma_r).exp();
        let (t, a) = independent_pendulum(&rig, &law, 0.6, 500.0, noise, seed);
        let r = fit_pendulum(&rig, 0.22, &t, &a, &PendulumOptions::default()).unwrap();
        let (v, se) = value(&r, "cr1");
        let z = (v - cr1) / se;
        let c = shapes_of(&r);
        let warned = r.has_warning(WarningCode::TransientShapeUncertain);
        assert_eq!(warned, c.uncertain);
        let alt = &c.shapes[1].steady;
        // Measured: the window's Cr1 stays within 3 SE for σ_r 0.03 and 0.15 m; it is
        // +15 SE off for σ_r 0.3 m and +4.6 SE for a negative Cr2, and those warn.
        assert!(
            (alt.value - cr1).abs() < 4.0 * alt.std_error + 1e-5,
            "σ_r {sigma_r}, Cr2 {cr2}: relaxation Cr1 {alt:?}"
        );
        assert!(
            z.abs() < 3.0 || warned,
            "σ_r {sigma_r}, Cr2 {cr2}: z = {z}, no warning"
        );
    }
}
