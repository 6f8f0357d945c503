//! Fit time of the estimators on simulated traces. Figures in `benches/README.md`.

use std::hint::black_box;

use criterion::{Criterion, criterion_group, criterion_main};
use rrlab::estimate::pendulum::{PendulumOptions, fit_pendulum};
use rrlab::sim::pendulum::{PendulumSimConfig, simulate};

fn pendulum(c: &mut Criterion) {
    let mut group = c.benchmark_group("pendulum_fit");
    // 15,000 samples: the issue-3 reference rig at 500 Hz, cut to 30 s.
    let reference = PendulumSimConfig {
        max_duration_s: 30.0,
        ..PendulumSimConfig::reference(1)
    };
    // 1,000,000 samples: the same run sampled at about 33 kHz.
    let dense = PendulumSimConfig {
        sample_rate_hz: 1.0e6 / 30.0,
        ..reference.clone()
    };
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

criterion_group!(benches, pendulum);
criterion_main!(benches);
