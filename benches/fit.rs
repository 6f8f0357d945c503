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

criterion_group!(benches, pendulum);
criterion_main!(benches);
