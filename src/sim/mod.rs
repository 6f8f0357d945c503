//! Simulators that make synthetic traces with known parameters (tests, benchmarks,
//! the demo), DESIGN.md §8.
//!
//! - [`pendulum`]: rolling pendulum with steady and transient resistance (§3.1–3.2).

pub mod pendulum;

/// Writes a simulated trace as CSV with a unit-carrying header, every value in the shortest
/// form that parses back to the same f64 (so an upload of it fits exactly what was simulated).
pub fn to_csv(time_header: &str, signal_header: &str, time_s: &[f64], signal: &[f64]) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(time_s.len() * 28 + 32);
    let _ = writeln!(out, "{time_header},{signal_header}");
    for (t, x) in time_s.iter().zip(signal) {
        let _ = writeln!(out, "{t},{x}");
    }
    out
}

/// The reference run of [`pendulum::PendulumSimConfig::reference`] as an uploadable CSV, with a comment
/// header stating the truth (what `rrlab simulate-pendulum` prints and `examples/` holds).
pub fn reference_pendulum_csv(seed: u64) -> Result<String, pendulum::SimError> {
    let config = pendulum::PendulumSimConfig::reference(seed);
    let sim = pendulum::simulate(&config)?;
    let mut out = format!(
        "# rrlab simulated pendulum run (seed {seed}): M {} kg on {} tyres, e {} m, J_cm {} kg m2, r_e {} m\n\
         # truth: Cr1 {}, Cr2 {}, L_cp {} m, release {} rad, {} Hz, 17-bit encoder + {} rad noise\n",
        config.rig.mass_kg,
        config.rig.test_tyres,
        config.rig.cg_offset_m,
        config.rig.inertia_cm_kg_m2,
        config.rig.rolling_radius_m,
        config.cr1,
        config.cr2,
        config.contact_patch_m,
        config.release_angle_rad,
        config.sample_rate_hz,
        config.noise_sigma_rad,
    );
    out.push_str(&to_csv("t_s", "angle_rad", &sim.t_s, &sim.angle_rad));
    Ok(out)
}
