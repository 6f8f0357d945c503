//! Fit time of the estimators on simulated traces. Figures in `benches/README.md`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rrlab::estimate::pendulum::{PendulumOptions, fit_pendulum};
use rrlab::sim::pendulum::{PendulumSimConfig, simulate};

fn pendulum(c: &mut Criterion) {
    let mut group = c.benchmark_group("pendulum_fit");
    // The issue-3 reference rig, sampled so that the run has 15,000 and 1,000,000 samples.
    let base = PendulumSimConfig::reference(1);
    let Ok(probe) = simulate(&base) else { return };
    let duration_s = probe.t_s.last().copied().unwrap_or(1.0) - probe.t_s[0];
    let at = |samples: f64| PendulumSimConfig {
        sample_rate_hz: samples / duration_s,
        ..base.clone()
    };
    let (reference, dense) = (at(15_000.0), at(1_000_000.0));
    for (name, config) in [("15k_samples", reference), ("1m_samples", dense)] {
        let Ok(sim) = simulate(&config) else { continue };
        eprintln!("{name}: {} samples", sim.t_s.len());
        let options = PendulumOptions::default();
        group.sample_size(if sim.t_s.len() > 100_000 { 20 } else { 100 });
        group.bench_function(name, |b| {
            b.iter(|| {
                fit_pendulum(
                    &config.rig,
                    0.22,
                    black_box(&sim.t_s),
                    black_box(&sim.angle_rad),
                    &options,
                )
                .is_ok()
            })
        });
    }
    group.finish();
}

/// Issue 4: a four-run drum fit with τ profiling (10 Hz, each run cut to its first 80 s, and
/// the whole runs) and one 100 Hz vehicle run. The same fits (seeds, options) as the unit
/// tests of `estimate::coastdown`, whose former timing assertion (< 20 ms) lives here now.
fn coastdown(c: &mut Criterion) {
    use rrlab::estimate::coastdown::{
        CoastdownRun, DrumOptions, DrumRig, DrumSettings, VehicleOptions, VehicleRig, fit_drum,
        fit_vehicle,
    };
    use rrlab::sim::coastdown::{
        CoastdownSampling, DrumCoastdownSim, VehicleCoastdownSim, simulate_drum, simulate_vehicle,
    };
    let mut group = c.benchmark_group("coastdown_fit");
    let full = 0.85 * 4000.0 * rrlab::estimate::constants::GRAVITY_M_S2;
    let design = [
        (full, 0.0),
        (0.6 * full, 600.0),
        (full, 3000.0),
        (1000.0, 3600.0),
    ];
    let mut traces = Vec::new();
    let mut whole = Vec::new();
    for (i, (load, warm)) in design.into_iter().enumerate() {
        let seed = 21 + i as u64;
        let Ok(trace) = simulate_drum(&DrumCoastdownSim::truck_reference(load, warm, seed)) else {
            return;
        };
        let keep = trace
            .time_s
            .iter()
            .take_while(|t| **t <= trace.time_s[0] + 80.0)
            .count();
        traces.push((
            trace.time_s[..keep].to_vec(),
            trace.speed_m_s[..keep].to_vec(),
            load,
            warm,
        ));
        whole.push((trace.time_s, trace.speed_m_s, load, warm));
    }
    let runs = to_runs(&traces);
    let whole_runs = to_runs(&whole);
    let rig = DrumRig {
        drum_radius_m: 1.0,
        drum_inertia_kg_m2: 1000.0,
        tyre_inertia_kg_m2: 20.0,
        tyre_rolling_radius_m: 0.52,
    };
    let options = DrumOptions {
        settings: DrumSettings {
            transient: true,
            speed_noise_m_s: Some(0.01 / 3.6),
            ..DrumSettings::default()
        },
        ..DrumOptions::default()
    };
    eprintln!(
        "drum: {} samples in 4 runs",
        runs.iter().map(|r| r.time_s.len()).sum::<usize>()
    );
    group.bench_function("drum_4_runs_tau_profile", |b| {
        b.iter(|| fit_drum(black_box(&runs), &rig, &options).is_ok())
    });
    eprintln!(
        "drum, whole runs: {} samples in 4 runs",
        whole_runs.iter().map(|r| r.time_s.len()).sum::<usize>()
    );
    group.bench_function("drum_4_runs_whole_tau_profile", |b| {
        b.iter(|| fit_drum(black_box(&whole_runs), &rig, &options).is_ok())
    });

    let mph = 0.447_04;
    let vehicle = VehicleCoastdownSim {
        mass_kg: 1600.0,
        rotating_mass_kg: 48.0,
        f0_n: 130.0,
        f1_n_s_per_m: 1.5,
        f2_n_s2_per_m2: 0.40,
        grade_rad: 0.0,
        headwind_m_s: 0.0,
        sampling: CoastdownSampling {
            v_start_m_s: 80.0 * mph,
            v_end_m_s: 15.0 * mph,
            sample_rate_hz: 100.0,
            noise_sigma_m_s: 0.05 * mph,
            seed: 5,
            max_step_s: 1e-3,
            max_duration_s: 3600.0,
        },
    };
    let Ok(trace) = simulate_vehicle(&vehicle) else {
        return;
    };
    eprintln!("vehicle: {} samples", trace.time_s.len());
    let run = [CoastdownRun::new(&trace.time_s, &trace.speed_m_s, 0.0)];
    let rig = VehicleRig {
        mass_kg: 1600.0,
        rotating_mass_kg: Some(48.0),
    };
    group.bench_function("vehicle_1_run_100hz", |b| {
        b.iter(|| fit_vehicle(black_box(&run), &rig, &VehicleOptions::default()).is_ok())
    });
    group.finish();
}

/// Runs of `(time, speed, load, time since warm-up)` traces.
fn to_runs(
    traces: &[(Vec<f64>, Vec<f64>, f64, f64)],
) -> Vec<rrlab::estimate::coastdown::CoastdownRun<'_>> {
    traces
        .iter()
        .map(
            |(t, v, load, warm)| rrlab::estimate::coastdown::CoastdownRun {
                t_since_warmup_s: Some(*warm),
                ..rrlab::estimate::coastdown::CoastdownRun::new(t, v, *load)
            },
        )
        .collect()
}

criterion_group!(benches, pendulum, coastdown);
criterion_main!(benches);
