//! Model curves for plots: what a fitted model predicts over a run, so it can be drawn over
//! the measurement.
//!
//! Coast-down speed (`docs/coastdown.md`): the fitted force model integrated forward,
//! `m_eq dv/dt = −F(v, t)`, from the speed the fitted run energy implies,
//! `v₀ = √(2 E_r / m_eq)`, with classical RK4 between the sample times (sub-stepped to at
//! most 0.1 s). `t` in the transient is the run's time since warm-up plus the time in the run.

use crate::estimate::coastdown::{CoastdownRunResult, ForceModel};

/// Largest RK4 step, s: far below the seconds-to-minutes time scale of a coast-down.
const MAX_STEP_S: f64 = 0.1;

/// The speed the fitted model predicts at each of `time_s` (m/s); empty when the run's
/// fitted energy or mass is not positive. Speeds stop at zero (the drum or vehicle is at rest).
pub fn coastdown_speed(model: &ForceModel, run: &CoastdownRunResult, time_s: &[f64]) -> Vec<f64> {
    let mass = run.equivalent_mass_kg;
    let (Some(&t0), true) = (time_s.first(), mass > 0.0 && run.fitted_energy_j > 0.0) else {
        return Vec::new();
    };
    let decel = |v: f64, t: f64| {
        let warm = run.t_since_warmup_s.map(|w| w + (t - t0));
        -model.total_force(v.max(0.0), run.load_n, warm).value / mass
    };
    let mut v = (2.0 * run.fitted_energy_j / mass).sqrt();
    let mut t = t0;
    let mut out = Vec::with_capacity(time_s.len());
    for &target in time_s {
        while t < target && v > 0.0 {
            let h = (target - t).min(MAX_STEP_S);
            let k1 = decel(v, t);
            let k2 = decel(v + 0.5 * h * k1, t + 0.5 * h);
            let k3 = decel(v + 0.5 * h * k2, t + 0.5 * h);
            let k4 = decel(v + h * k3, t + h);
            v = (v + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)).max(0.0);
            t += h;
        }
        out.push(v);
    }
    out
}
