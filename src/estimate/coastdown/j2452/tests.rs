//! Tests of the J2452 fit on simulated multi-condition coast-downs: the drum simulator
//! (`crate::sim::coastdown`) at effective loads, and an independently written RK4
//! generator with quantised speeds.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use super::*;
use crate::estimate::coastdown::{DrumSettings, fit_drum};
use crate::sim::coastdown::{CoastdownSampling, DrumCoastdownSim, simulate_drum};

const KMH: f64 = 1.0 / 3.6;

fn rig() -> DrumRig {
    DrumRig {
        drum_radius_m: 0.854,
        drum_inertia_kg_m2: 60.0,
        tyre_inertia_kg_m2: 1.0,
        tyre_rolling_radius_m: 0.31,
    }
}

fn equivalent_mass(rig: &DrumRig) -> f64 {
    rig.drum_inertia_kg_m2 / rig.drum_radius_m.powi(2)
        + rig.tyre_inertia_kg_m2 / rig.tyre_rolling_radius_m.powi(2)
}

/// A simulated tyre and rig loss.
#[derive(Debug, Clone, Copy)]
struct Truth {
    alpha: f64,
    beta: f64,
    /// Reference Cr polynomial `[A, B, C]` (SI).
    cr: [f64; 3],
    /// Rig loss `[p0, p1, p2]` (SI).
    parasitic: [f64; 3],
    reference: ReferenceCondition,
}

impl Truth {
    fn effective_load(&self, p: f64, z: f64) -> f64 {
        self.reference.effective_load_n(p, z, self.alpha, self.beta)
    }

    /// Tyre force at `(P, Z, v)`, N.
    fn tyre_force(&self, p: f64, z: f64, v: f64) -> f64 {
        self.effective_load(p, z) * (self.cr[0] + self.cr[1] * v + self.cr[2] * v * v)
    }

    fn rig_force(&self, v: f64) -> f64 {
        self.parasitic[0] + self.parasitic[1] * v + self.parasitic[2] * v * v
    }
}

/// A passenger tyre: α −0.35, β 0.9, Cr(80 km/h) ≈ 0.0104, at 220 kPa and 4000 N; a light
/// drum's rig loss of about 10 N.
fn passenger() -> Truth {
    Truth {
        alpha: -0.35,
        beta: 0.9,
        cr: [9e-3, 2e-5, 1.5e-6],
        parasitic: [6.0, 0.15, 4e-3],
        reference: ReferenceCondition::new(220.0, 4000.0),
    }
}

/// 3 loads × 3 pressures about the reference.
fn matrix_3x3() -> Vec<(f64, f64)> {
    let mut out = Vec::new();
    for z in [2500.0, 4000.0, 5500.0] {
        for p in [180.0, 220.0, 260.0] {
            out.push((p, z));
        }
    }
    out
}

/// Runs of a series: `(pressure, load, times, speeds)`.
struct Series {
    runs: Vec<(f64, f64, Vec<f64>, Vec<f64>)>,
}

impl Series {
    fn j2452_runs(&self) -> Vec<J2452Run<'_>> {
        self.runs
            .iter()
            .map(|(p, z, t, v)| J2452Run {
                run: CoastdownRun::new(t, v, *z),
                pressure_kpa: *p,
            })
            .collect()
    }
}

/// One noise-free drum-simulator run per condition at its effective load (times a tyre
/// factor, 1 for a matching condition), `v_start → v_end` km/h at `rate_hz`.
fn simulator_truths(
    truth: &Truth,
    conditions: &[(f64, f64)],
    tyre_factor: &dyn Fn(usize) -> f64,
    speeds_kmh: (f64, f64),
    rate_hz: f64,
) -> Series {
    let rig = rig();
    let runs = conditions
        .iter()
        .enumerate()
        .map(|(i, &(p, z))| {
            let sim = DrumCoastdownSim {
                drum_radius_m: rig.drum_radius_m,
                drum_inertia_kg_m2: rig.drum_inertia_kg_m2,
                tyre_inertia_kg_m2: rig.tyre_inertia_kg_m2,
                tyre_rolling_radius_m: rig.tyre_rolling_radius_m,
                load_n: truth.effective_load(p, z) * tyre_factor(i),
                a: truth.cr[0],
                b: truth.cr[1],
                c: truth.cr[2],
                d: 0.0,
                tau_s: 0.0,
                p0_n: truth.parasitic[0],
                p1_n_s_per_m: truth.parasitic[1],
                p2_n_s2_per_m2: truth.parasitic[2],
                t_since_warmup_s: 3600.0,
                sampling: CoastdownSampling {
                    max_step_s: 0.01,
                    ..CoastdownSampling::kmh(speeds_kmh.0, speeds_kmh.1, rate_hz, 0.0, 0)
                },
            };
            let trace = simulate_drum(&sim).unwrap();
            (p, z, trace.time_s, trace.true_speed_m_s)
        })
        .collect();
    Series { runs }
}

/// The series with independent Gaussian speed noise σ (m/s) added, seeded.
fn with_noise(series: &Series, sigma: f64, seed: u64) -> Series {
    let mut rng = StdRng::seed_from_u64(seed);
    let normal = Normal::new(0.0, sigma).unwrap();
    Series {
        runs: series
            .runs
            .iter()
            .map(|(p, z, t, v)| {
                let noisy = v.iter().map(|x| x + normal.sample(&mut rng)).collect();
                (*p, *z, t.clone(), noisy)
            })
            .collect(),
    }
}

fn options(truth: &Truth) -> J2452Options {
    J2452Options::new(truth.reference)
}

/// `(value − truth) / se` of every fitted quantity, each within 3.
fn check_within_3_se(report: &J2452Report, truth: &Truth, label: &str) {
    let mut checks = Vec::new();
    for (name, exponent, want) in [
        ("alpha", report.summary.alpha, truth.alpha),
        ("beta", report.summary.beta, truth.beta),
    ] {
        assert!(
            exponent.fitted,
            "{label}: {name} not fitted: {:?}",
            report.warnings
        );
        checks.push((name, exponent.value, exponent.std_error.unwrap(), want));
    }
    for (name, want) in ["a", "b", "c", "p0", "p1", "p2"]
        .into_iter()
        .zip(truth.cr.iter().chain(&truth.parasitic))
    {
        let p = report.drum.parameter(name).unwrap();
        checks.push((name, p.value, p.std_error, *want));
    }
    for (name, got, se, want) in checks {
        let z = (got - want) / se;
        eprintln!("{label} {name}: {got:.6e} (truth {want:.6e}, se {se:.2e}, z {z:+.2})");
        assert!(z.abs() < 3.0, "{label} {name}: {got} vs {want}, se {se}");
    }
}

/// No warning that doubts the value on data that match the model.
fn assert_clean(report: &J2452Report, label: &str) {
    let doubts: Vec<&Warning> = report
        .warnings
        .iter()
        .filter(|w| w.code.doubts_value() || w.code == WarningCode::ExponentUnidentifiable)
        .collect();
    assert!(doubts.is_empty(), "{label}: {doubts:?}");
}

#[test]
fn cycles_have_their_published_durations_and_distances() {
    const MILE_M: f64 = 1609.344;
    for (cycle, samples, duration, miles, km, top_mph) in [
        (Cycle::udds(), 1370, 1369.0, 7.45, 11.99, 56.7),
        (Cycle::hwfet(), 766, 765.0, 10.26, 16.5, 59.9),
    ] {
        let d = cycle.distance_m();
        eprintln!(
            "{}: {} s, {:.4} mi, {:.3} km",
            cycle.name,
            cycle.duration_s(),
            d / MILE_M,
            d / 1000.0
        );
        assert_eq!(cycle.time_s.len(), samples);
        assert!((cycle.duration_s() - duration).abs() < 1e-12);
        assert!(
            cycle
                .time_s
                .windows(2)
                .all(|t| (t[1] - t[0] - 1.0).abs() < 1e-12)
        );
        assert!((d / MILE_M - miles).abs() < 0.005, "{} mi", d / MILE_M);
        // Published to the digits given: 11.99 km, 16.5 km.
        let km_tol = if cycle.name == "udds" { 0.005 } else { 0.05 };
        assert!((d / 1000.0 - km).abs() < km_tol, "{} km", d / 1000.0);
        let top = cycle.speed_m_s.iter().copied().fold(0.0, f64::max) / MPH_M_S;
        assert!((top - top_mph).abs() < 1e-9, "top speed {top} mph");
        // At rest at both ends: the trapezoid and rectangle rules of `merf` agree.
        assert!(cycle.speed_m_s[0].abs() < 1e-12);
        assert!(cycle.speed_m_s.last().unwrap().abs() < 1e-12);
    }
}

#[test]
fn a_bad_schedule_is_an_error_naming_its_line() {
    let err = Cycle::from_mph_csv("x", "# c\ntime_s,speed_mph\n0,0\n1,abc\n").unwrap_err();
    assert!(err.contains("line 4"), "{err}");
    assert!(Cycle::from_mph_csv("x", "t,v\n0,0\n1,1\n").is_err());
    assert!(Cycle::from_mph_csv("x", "time_s,speed_mph\n0,0\n0,1\n").is_err());
}

#[test]
fn merf_of_constant_and_linear_forces_matches_a_hand_computation() {
    for cycle in [Cycle::udds(), Cycle::hwfet()] {
        let constant = merf(|_| 37.5, &cycle);
        assert!((constant / 37.5 - 1.0).abs() < 1e-12, "{constant}");
        // a + b V gives a + b ∫V² dt / ∫V dt; the ratio by the rectangle rule on the
        // 1 Hz samples, straight from the schedule.
        let (a, b) = (30.0, 0.8);
        let v = &cycle.speed_m_s;
        let ratio = v.iter().map(|x| x * x).sum::<f64>() / v.iter().sum::<f64>();
        let by_hand = a + b * ratio;
        let got = merf(|x| a + b * x, &cycle);
        eprintln!("{}: ∫V²/∫V = {ratio:.4} m/s, MERF {got:.6} N", cycle.name);
        assert!((got / by_hand - 1.0).abs() < 1e-12, "{got} vs {by_hand}");
    }
    let still = Cycle::from_mph_csv("still", "time_s,speed_mph\n0,0\n1,0\n").unwrap();
    assert!(merf(|_| 1.0, &still).is_nan());
}

#[test]
fn j2452_units_give_the_same_force() {
    let t = passenger();
    let [a, b, c] = to_j2452_units(&t.reference, t.alpha, t.beta, t.cr);
    for (p, z, kmh) in [
        (180.0, 2500.0, 20.0),
        (260.0, 5500.0, 110.0),
        (220.0, 4000.0, 80.0),
    ] {
        let ours = t.tyre_force(p, z, kmh * KMH);
        let theirs = f64::powf(p, t.alpha) * f64::powf(z, t.beta) * (a + b * kmh + c * kmh * kmh);
        assert!((ours / theirs - 1.0).abs() < 1e-12, "{ours} vs {theirs}");
    }
}

#[test]
fn recovers_exponents_cr_and_rig_loss_from_the_drum_simulator() {
    let truth = passenger();
    let clean = simulator_truths(&truth, &matrix_3x3(), &|_| 1.0, (110.0, 20.0), 2.0);
    for seed in 1..=3 {
        let series = with_noise(&clean, 0.02 * KMH, seed);
        let report = fit_j2452(&series.j2452_runs(), &rig(), &options(&truth)).unwrap();
        let label = format!("seed {seed}");
        check_within_3_se(&report, &truth, &label);
        assert_clean(&report, &label);
        assert!(
            report
                .summary
                .conditions
                .iter()
                .all(|c| c.scaling_deviation.is_some())
        );
        // Reference values and SMERF against the truth.
        let v = truth.reference.speed_m_s;
        let (p_ref, z_ref) = (truth.reference.pressure_kpa, truth.reference.load_n);
        let force = report.summary.at_reference.force_n;
        let want = truth.tyre_force(p_ref, z_ref, v);
        assert!(
            (force.value - want).abs() < 3.0 * force.std_error,
            "{force:?} vs {want}"
        );
        let cr = report.summary.at_reference.cr;
        assert!((cr.value * z_ref - want).abs() < 3.0 * cr.std_error * z_ref);
        for (cycle, got) in [
            (Cycle::udds(), report.summary.merf.urban_n),
            (Cycle::hwfet(), report.summary.merf.highway_n),
        ] {
            let want = merf(|v| truth.tyre_force(p_ref, z_ref, v), &cycle);
            eprintln!(
                "{label} MERF {}: {:.3} ± {:.3} N (truth {want:.3})",
                cycle.name, got.value, got.std_error
            );
            assert!((got.value - want).abs() < 3.0 * got.std_error);
        }
        let m = report.summary.merf;
        let combined = 0.55 * m.urban_n.value + 0.45 * m.highway_n.value;
        assert!((m.combined_n.value - combined).abs() < 1e-9 * combined);
        // A value away from the reference uses the exponents too.
        let off = report.force_at(180.0, 5500.0, 50.0 * KMH);
        let want = truth.tyre_force(180.0, 5500.0, 50.0 * KMH);
        assert!(
            (off.value - want).abs() < 3.0 * off.std_error,
            "{off:?} vs {want}"
        );
    }
}

/// Classical RK4 on the autonomous `m dv/dt = −F(v)` with step `h`, from `v0` until the
/// speed falls below `v_end`, sampled every `1/fs` (`fs h` a whole number).
fn rk4_coastdown(
    mass: f64,
    force: &dyn Fn(f64) -> f64,
    v0: f64,
    v_end: f64,
    fs: f64,
    h: f64,
) -> (Vec<f64>, Vec<f64>) {
    let f = |v: f64| -force(v) / mass;
    let per_sample = (1.0 / (fs * h)).round() as usize;
    let (mut t, mut v) = (0.0, v0);
    let (mut ts, mut vs) = (vec![0.0], vec![v0]);
    loop {
        for _ in 0..per_sample {
            let k1 = f(v);
            let k2 = f(v + 0.5 * h * k1);
            let k3 = f(v + 0.5 * h * k2);
            let k4 = f(v + h * k3);
            v += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        t += 1.0 / fs;
        if v < v_end {
            return (ts, vs);
        }
        ts.push(t);
        vs.push(v);
    }
}

/// A speed encoder: Gaussian jitter σ, then quantised to `quantum` (m/s).
fn encode(v: &[f64], sigma: f64, quantum: f64, rng: &mut StdRng) -> Vec<f64> {
    let jitter = Normal::new(0.0, sigma).unwrap();
    v.iter()
        .map(|x| ((x + jitter.sample(rng)) / quantum).round() * quantum)
        .collect()
}

#[test]
fn recovers_the_model_from_an_independent_generator_with_quantised_speeds() {
    // Other values, rig and matrix than the simulator test: a J2452-like set of five
    // conditions (the corners of a load × pressure box and its centre), 1 Hz.
    let truth = Truth {
        alpha: -0.5,
        beta: 0.8,
        cr: [0.011, 4e-5, 1e-6],
        parasitic: [4.0, 0.25, 2e-3],
        reference: ReferenceCondition::new(250.0, 5000.0),
    };
    let rig = DrumRig {
        drum_radius_m: 0.854,
        drum_inertia_kg_m2: 80.0,
        tyre_inertia_kg_m2: 1.3,
        tyre_rolling_radius_m: 0.33,
    };
    let mass = equivalent_mass(&rig);
    let conditions = [
        (210.0, 3500.0),
        (210.0, 6500.0),
        (250.0, 5000.0),
        (290.0, 3500.0),
        (290.0, 6500.0),
    ];
    for seed in [11, 12] {
        let mut rng = StdRng::seed_from_u64(seed);
        let runs: Vec<(f64, f64, Vec<f64>, Vec<f64>)> = conditions
            .iter()
            .flat_map(|&(p, z)| {
                // Two runs per condition.
                [0, 1].map(|_| (p, z))
            })
            .map(|(p, z)| {
                let force = |v: f64| truth.tyre_force(p, z, v) + truth.rig_force(v);
                let (t, v) = rk4_coastdown(mass, &force, 115.0 * KMH, 15.0 * KMH, 1.0, 0.02);
                (p, z, t, encode(&v, 0.005, 0.05 * KMH, &mut rng))
            })
            .collect();
        let series = Series { runs };
        let report = fit_j2452(&series.j2452_runs(), &rig, &options(&truth)).unwrap();
        let label = format!("independent seed {seed}");
        check_within_3_se(&report, &truth, &label);
        assert_clean(&report, &label);
        assert_eq!(report.summary.conditions.len(), 5);
        assert!(report.summary.conditions.iter().all(|c| c.runs.len() == 2));
    }
}

#[test]
fn the_profile_is_the_drum_fit_at_effective_loads() {
    let truth = passenger();
    let series = with_noise(
        &simulator_truths(&truth, &matrix_3x3(), &|_| 1.0, (100.0, 30.0), 2.0),
        0.02 * KMH,
        5,
    );
    let report = fit_j2452(&series.j2452_runs(), &rig(), &options(&truth)).unwrap();
    let (a, b) = (report.summary.alpha.value, report.summary.beta.value);
    let loads: Vec<f64> = series
        .runs
        .iter()
        .map(|(p, z, _, _)| truth.reference.effective_load_n(*p, *z, a, b))
        .collect();
    let runs: Vec<CoastdownRun<'_>> = series
        .runs
        .iter()
        .zip(&loads)
        .map(|((_, _, t, v), &w)| CoastdownRun::new(t, v, w))
        .collect();
    let drum = fit_drum(&runs, &rig(), &DrumOptions::default()).unwrap();
    let rss = drum.diagnostics.residual_scale.powi(2) * drum.diagnostics.dof as f64;
    let rel = rss / report.summary.profile.rss_min - 1.0;
    eprintln!(
        "profile RSS {} vs drum fit {rss} ({rel:+.2e})",
        report.summary.profile.rss_min
    );
    assert!(rel.abs() < 1e-8);
    // The exponent steps at the optimum are far inside their standard errors.
    let cov = &report.drum.covariance;
    for name in ["alpha", "beta"] {
        assert!(cov.names.iter().any(|n| n == name));
    }
    // The grid holds the optimum's neighbourhood and the refinement improved on it.
    let grid_min = report
        .summary
        .profile
        .rss
        .iter()
        .flatten()
        .flatten()
        .copied()
        .fold(f64::INFINITY, f64::min);
    assert!(report.summary.profile.rss_min <= grid_min);
    eprintln!("{} inner fits", report.summary.profile.inner_fits);
    assert!(
        report.summary.profile.inner_fits < 80,
        "{} inner fits",
        report.summary.profile.inner_fits
    );
    let delta = report.summary.profile.delta_rss_95.unwrap();
    assert!(delta > 0.0 && report.summary.profile.dof.unwrap() > 0);
    // JSON round trip: every number finite.
    let json = serde_json::to_string(&report).unwrap();
    let back: J2452Report = serde_json::from_str(&json).unwrap();
    assert_eq!(back.summary.alpha, report.summary.alpha);
    assert_eq!(back.summary.conditions.len(), 9);
}

/// Misses of the 95 % intervals of α and β over `seeds`, and the fits with a warning that
/// doubts the value (false alarms: the data match the model): 3 loads × 2 pressures, short
/// runs (100 → 30 km/h) at 1 Hz, about 230 rows per fit, searched on a 5 × 5 grid
/// (Gauss–Newton refines from there).
fn exponent_interval_misses(seeds: std::ops::Range<u64>) -> (usize, usize, usize, usize) {
    let truth = passenger();
    let conditions: Vec<(f64, f64)> = [2500.0, 4000.0, 5500.0]
        .into_iter()
        .flat_map(|z| [190.0, 250.0].map(|p| (p, z)))
        .collect();
    let clean = simulator_truths(&truth, &conditions, &|_| 1.0, (100.0, 30.0), 1.0);
    let mut options = options(&truth);
    options.search.alpha_grid_points = 5;
    options.search.beta_grid_points = 5;
    let (mut miss_a, mut miss_b, mut alarms, mut n) = (0, 0, 0, 0);
    for seed in seeds {
        let series = with_noise(&clean, 0.05 * KMH, 1000 + seed);
        let report = fit_j2452(&series.j2452_runs(), &rig(), &options).unwrap();
        let covers = |e: ExponentEstimate, want: f64| {
            let [lo, hi] = e.ci95.unwrap();
            lo <= want && want <= hi
        };
        miss_a += usize::from(!covers(report.summary.alpha, truth.alpha));
        miss_b += usize::from(!covers(report.summary.beta, truth.beta));
        alarms += usize::from(report.warnings.iter().any(|w| w.code.doubts_value()));
        n += 1;
    }
    (miss_a, miss_b, alarms, n)
}

#[test]
fn exponent_intervals_cover_at_the_nominal_rate() {
    // 40 seeds: a 95 % interval misses Binomial(40, 0.05) times, 2 ± 1.4; three standard
    // deviations allow up to 6 misses (coverage ≥ 85 %).
    // The adequacy checks (the drum's and the per-condition scaling test) raise no alarm on
    // more than 5 % of these matching series.
    let started = std::time::Instant::now();
    let (miss_a, miss_b, alarms, n) = exponent_interval_misses(0..40);
    eprintln!(
        "α missed {miss_a}/{n}, β missed {miss_b}/{n}, {alarms} false alarms ({:.1} s)",
        started.elapsed().as_secs_f64()
    );
    assert!(miss_a <= 6 && miss_b <= 6, "α {miss_a}, β {miss_b} of {n}");
    assert!(alarms * 20 <= n, "{alarms} false alarms in {n}");
}

#[test]
#[ignore = "about a minute in a debug build: cargo test --release --lib -- --ignored exponent_intervals_cover_over_200_seeds"]
fn exponent_intervals_cover_over_200_seeds() {
    // Binomial(200, 0.05): 10 ± 3.1 misses; three standard deviations allow 3 to 19.
    let (miss_a, miss_b, alarms, n) = exponent_interval_misses(100..300);
    eprintln!("α missed {miss_a}/{n}, β missed {miss_b}/{n}, {alarms} false alarms");
    for miss in [miss_a, miss_b] {
        assert!((1..=19).contains(&miss), "α {miss_a}, β {miss_b} of {n}");
    }
    assert!(alarms * 20 <= n, "{alarms} false alarms in {n}");
}

#[test]
fn a_condition_off_the_scaling_is_flagged() {
    let truth = passenger();
    // Condition 4 (220 kPa, 4000 N: the reference itself) rolls 10 % harder than the law.
    let bad = 4;
    let clean = simulator_truths(
        &truth,
        &matrix_3x3(),
        &|i| if i == bad { 1.10 } else { 1.0 },
        (110.0, 20.0),
        2.0,
    );
    let report = fit_j2452(
        &with_noise(&clean, 0.02 * KMH, 3).j2452_runs(),
        &rig(),
        &options(&truth),
    )
    .unwrap();
    for c in &report.summary.conditions {
        eprintln!(
            "condition {} ({} kPa, {} N): δ {:?}, p {:?}, off {}",
            c.index,
            c.pressure_kpa,
            c.load_n,
            c.scaling_deviation,
            c.scaling_p_value,
            c.off_scaling
        );
    }
    assert!(
        report.has_warning(WarningCode::ConditionOffScaling),
        "{:?}",
        report.warnings
    );
    assert!(report.summary.conditions[bad].off_scaling);
    let worst = report
        .summary
        .conditions
        .iter()
        .max_by(|a, b| {
            let d = |c: &ConditionSummary| c.scaling_deviation.map_or(0.0, |d| d.value.abs());
            d(a).total_cmp(&d(b))
        })
        .unwrap();
    assert_eq!(worst.index, bad);
    // Measured against the law of the other conditions: the 10 % simulated.
    let delta = worst.scaling_deviation.unwrap();
    assert!((delta.value - 0.10).abs() < 0.01, "{delta:?}");
    // The neighbours the bad condition drags are not blamed (sequential test).
    let flagged: Vec<usize> = report
        .summary
        .conditions
        .iter()
        .filter(|c| c.off_scaling)
        .map(|c| c.index)
        .collect();
    assert_eq!(flagged, [bad]);
    let warned = report
        .warnings
        .iter()
        .filter(|w| w.code == WarningCode::ConditionOffScaling)
        .count();
    assert_eq!(warned, 1);
}

#[test]
fn one_condition_is_refused_and_too_few_fix_the_exponents() {
    let truth = passenger();
    let fit = |conditions: &[(f64, f64)], parasitic: bool| {
        let mut t = truth;
        if !parasitic {
            t.parasitic = [0.0; 3];
        }
        let series = with_noise(
            &simulator_truths(&t, conditions, &|_| 1.0, (100.0, 30.0), 2.0),
            0.02 * KMH,
            9,
        );
        let mut options = options(&t);
        options.drum.settings.parasitic = parasitic;
        (fit_j2452(&series.j2452_runs(), &rig(), &options), t)
    };
    // All runs at one condition.
    let err = fit(&[(220.0, 4000.0), (220.5, 4010.0)], true)
        .0
        .unwrap_err();
    assert!(
        err.reasons
            .iter()
            .any(|r| r.code == WarningCode::TooFewConditions),
        "{err}"
    );
    // Two loads at one pressure, the rig's loss fitted: neither exponent.
    let (report, _) = fit(&[(220.0, 2500.0), (220.0, 5500.0)], true);
    let report = report.unwrap();
    let fixed = report
        .warnings
        .iter()
        .filter(|w| w.code == WarningCode::ExponentUnidentifiable)
        .count();
    assert_eq!(fixed, 2, "{:?}", report.warnings);
    assert!(!report.summary.alpha.fitted && report.summary.alpha.std_error.is_none());
    assert!(!report.summary.beta.fitted && report.summary.beta.ci95.is_none());
    assert!((report.summary.alpha.value - TYPICAL_ALPHA).abs() < 1e-15);
    assert!(report.drum.parameter("a").is_some());
    // Three loads at the reference pressure: β is fitted, α fixed without biasing A.
    let (report, t) = fit(&[(220.0, 2500.0), (220.0, 4000.0), (220.0, 5500.0)], true);
    let report = report.unwrap();
    assert!(
        !report.summary.alpha.fitted && report.summary.beta.fitted,
        "{:?}",
        report.warnings
    );
    let (b, se) = (
        report.summary.beta.value,
        report.summary.beta.std_error.unwrap(),
    );
    assert!((b - t.beta).abs() < 3.0 * se, "β {b} ± {se}");
    let a = report.drum.parameter("a").unwrap();
    assert!((a.value - t.cr[0]).abs() < 3.0 * a.std_error, "{a:?}");
    // Without the rig's loss, three conditions off a line identify both.
    let (report, t) = fit(&[(190.0, 3000.0), (250.0, 3000.0), (220.0, 5500.0)], false);
    let report = report.unwrap();
    assert!(
        report.summary.alpha.fitted && report.summary.beta.fitted,
        "{:?}",
        report.warnings
    );
    assert!(report.has_warning(WarningCode::ParasiticNotModelled));
    for (e, want) in [
        (report.summary.alpha, t.alpha),
        (report.summary.beta, t.beta),
    ] {
        assert!(
            (e.value - want).abs() < 3.0 * e.std_error.unwrap(),
            "{e:?} vs {want}"
        );
    }
    // Conditions on a line in (ln P, ln Z) (P and Z in geometric steps): one exponent.
    let line: Vec<(f64, f64)> = (0..3)
        .map(|k| (190.0 * 1.15f64.powi(k), 3000.0 * 1.3f64.powi(k)))
        .collect();
    let (report, _) = fit(&line, false);
    let report = report.unwrap();
    assert!(
        !report.summary.alpha.fitted && report.summary.beta.fitted,
        "{:?}",
        report.warnings
    );
}

#[test]
fn invalid_options_and_pressures_are_refused_with_every_reason() {
    let truth = passenger();
    let series = simulator_truths(&truth, &matrix_3x3()[..2], &|_| 1.0, (100.0, 30.0), 2.0);
    let mut runs = series.j2452_runs();
    runs[1].pressure_kpa = f64::NAN;
    let mut options = options(&truth);
    options.reference.load_n = -1.0;
    options.search.alpha_range = [0.3, -1.0];
    let err = fit_j2452(&runs, &rig(), &options).unwrap_err();
    let codes: Vec<WarningCode> = err.reasons.iter().map(|r| r.code).collect();
    assert_eq!(
        codes,
        [
            WarningCode::InvalidOptions,
            WarningCode::InvalidOptions,
            WarningCode::InvalidRun
        ],
        "{err}"
    );
}

#[test]
fn the_transient_is_fitted_when_asked_and_identifiable() {
    // 2 loads × 2 pressures plus a skim-like light load, two warm-up states each.
    let truth = passenger();
    let rig = rig();
    let conditions = [
        (190.0, 2500.0),
        (250.0, 2500.0),
        (190.0, 5500.0),
        (250.0, 5500.0),
        (220.0, 1000.0),
    ];
    let mut runs = Vec::new();
    let mut warm = Vec::new();
    for (i, &(p, z)) in conditions.iter().enumerate() {
        for (k, t_warm) in [600.0, 2400.0].into_iter().enumerate() {
            let sim = DrumCoastdownSim {
                drum_radius_m: rig.drum_radius_m,
                drum_inertia_kg_m2: rig.drum_inertia_kg_m2,
                tyre_inertia_kg_m2: rig.tyre_inertia_kg_m2,
                tyre_rolling_radius_m: rig.tyre_rolling_radius_m,
                load_n: truth.effective_load(p, z),
                a: truth.cr[0],
                b: truth.cr[1],
                c: truth.cr[2],
                d: 2e-3,
                tau_s: 600.0,
                p0_n: truth.parasitic[0],
                p1_n_s_per_m: truth.parasitic[1],
                p2_n_s2_per_m2: truth.parasitic[2],
                t_since_warmup_s: t_warm,
                sampling: CoastdownSampling {
                    max_step_s: 0.01,
                    ..CoastdownSampling::kmh(100.0, 30.0, 2.0, 0.02, (10 * i + k) as u64)
                },
            };
            let trace = simulate_drum(&sim).unwrap();
            runs.push((p, z, trace.time_s, trace.speed_m_s));
            warm.push(t_warm);
        }
    }
    let series = Series { runs };
    let j2452_runs: Vec<J2452Run<'_>> = series
        .j2452_runs()
        .into_iter()
        .zip(&warm)
        .map(|(mut r, &t)| {
            r.run.t_since_warmup_s = Some(t);
            r
        })
        .collect();
    let mut options = options(&truth);
    options.drum.settings = DrumSettings {
        transient: true,
        ..DrumSettings::default()
    };
    let report = fit_j2452(&j2452_runs, &rig, &options).unwrap();
    let d = report.drum.parameter("d");
    assert!(d.is_some(), "{:?}", report.warnings);
    for (e, want) in [
        (report.summary.alpha, truth.alpha),
        (report.summary.beta, truth.beta),
    ] {
        let se = e.std_error.unwrap();
        eprintln!("{e:?} (truth {want})");
        assert!((e.value - want).abs() < 3.0 * se);
    }
    let a = report.drum.parameter("a").unwrap();
    assert!((a.value - truth.cr[0]).abs() < 3.0 * a.std_error, "{a:?}");
}

#[test]
fn an_estimate_held_by_the_search_range_is_flagged() {
    // The tyre's α of −0.35 lies outside a search range of [−0.3, 0.3].
    let truth = passenger();
    let series = with_noise(
        &simulator_truths(&truth, &matrix_3x3(), &|_| 1.0, (100.0, 30.0), 2.0),
        0.02 * KMH,
        21,
    );
    let mut options = options(&truth);
    options.search.alpha_range = [-0.3, 0.3];
    let report = fit_j2452(&series.j2452_runs(), &rig(), &options).unwrap();
    assert!(
        report.summary.alpha.at_search_bound,
        "{:?}",
        report.summary.alpha
    );
    assert!(
        (report.summary.alpha.value + 0.3).abs() < 0.01,
        "{:?}",
        report.summary.alpha
    );
    assert!(!report.summary.beta.at_search_bound);
    assert!(report.has_warning(WarningCode::ExponentAtSearchBound));
    assert!(WarningCode::ExponentAtSearchBound.doubts_value());
}

#[test]
fn two_loads_and_a_lifted_run_identify_beta_beside_the_rig_loss() {
    // With the rig's loss fitted, two loads alone cannot give β; a lifted run (load 0)
    // measures the loss and supplies the missing condition.
    let truth = passenger();
    let conditions = [(220.0, 2500.0), (220.0, 5500.0), (220.0, 0.0)];
    let series = with_noise(
        &simulator_truths(&truth, &conditions, &|_| 1.0, (100.0, 30.0), 2.0),
        0.02 * KMH,
        22,
    );
    let report = fit_j2452(&series.j2452_runs(), &rig(), &options(&truth)).unwrap();
    assert!(
        report.summary.beta.fitted && !report.summary.alpha.fitted,
        "{:?}",
        report.warnings
    );
    let (b, se) = (
        report.summary.beta.value,
        report.summary.beta.std_error.unwrap(),
    );
    assert!((b - truth.beta).abs() < 3.0 * se, "β {b} ± {se}");
    let lifted = &report.summary.conditions[2];
    assert!(lifted.effective_load_n.abs() < 1e-12 && lifted.scaling_deviation.is_none());
    let p0 = report.drum.parameter("p0").unwrap();
    assert!(
        (p0.value - truth.parasitic[0]).abs() < 3.0 * p0.std_error,
        "{p0:?}"
    );
}
