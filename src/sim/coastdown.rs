//! Coast-down simulators (docs/coastdown.md): synthetic time–speed
//! traces with known coefficients, for tests, benchmarks and the demo.
//!
//! Drum (speed `v` at the drum surface, `t` time within the run, `t_w` time since
//! warm-up start at the start of the run):
//!
//! ```text
//! m_eq dv/dt = − F(v, t),   m_eq = I_D / R² + I_T / R_r²
//! F(v, t) = Z (A + B v + C v²) + Z D e^(−(t_w + t)/τ) + p0 + p1 v + p2 v²
//! ```
//!
//! Vehicle (test mass M, equivalent rotating mass m_r, road grade φ, head wind w):
//!
//! ```text
//! (M + m_r) dv/dt = − (f0 + f1 v + f2 (v + w) |v + w|) − M g sin φ
//! ```
//!
//! (with `w = 0` the road load is exactly `f0 + f1 v + f2 v²`; the wind only moves the
//! air speed the quadratic term sees — deliberately simple).
//!
//! Classical RK4 with a fixed step (a sub-multiple of the output interval, at most
//! `max_step_s`). The trace starts at `v_start` at `t = 0` and keeps every sample whose
//! true speed is at least `v_end`. Each sample gets independent Gaussian speed noise
//! from a seeded `StdRng`: same configuration, same trace.

use rand::SeedableRng;
use rand::rngs::StdRng;
use rand_distr::{Distribution, Normal};

use crate::estimate::pendulum::GRAVITY_M_S2;
pub use crate::sim::pendulum::SimError;

/// How a simulated coast-down is sampled.
#[derive(Debug, Clone, Copy)]
pub struct CoastdownSampling {
    /// Speed at the first sample, m/s.
    pub v_start_m_s: f64,
    /// The trace ends with the last sample whose true speed is at least this, m/s.
    pub v_end_m_s: f64,
    /// Output sample rate, Hz.
    pub sample_rate_hz: f64,
    /// Gaussian speed-noise standard deviation, m/s.
    pub noise_sigma_m_s: f64,
    /// Random seed.
    pub seed: u64,
    /// Largest integration step, s.
    pub max_step_s: f64,
    /// Hard limit on the trace length, s.
    pub max_duration_s: f64,
}

impl CoastdownSampling {
    /// `v_start → v_end` (km/h) at `sample_rate_hz` with noise σ in km/h, 1 ms steps,
    /// at most 1 h.
    pub fn kmh(
        v_start_kmh: f64,
        v_end_kmh: f64,
        sample_rate_hz: f64,
        noise_kmh: f64,
        seed: u64,
    ) -> Self {
        Self {
            v_start_m_s: v_start_kmh / 3.6,
            v_end_m_s: v_end_kmh / 3.6,
            sample_rate_hz,
            noise_sigma_m_s: noise_kmh / 3.6,
            seed,
            max_step_s: 1e-3,
            max_duration_s: 3600.0,
        }
    }
}

/// A drum coast-down with the full model of §4.1.
#[derive(Debug, Clone, Copy)]
pub struct DrumCoastdownSim {
    /// Drum radius R, m.
    pub drum_radius_m: f64,
    /// Drum inertia I_D, kg m².
    pub drum_inertia_kg_m2: f64,
    /// Tyre/wheel/spindle inertia I_T, kg m².
    pub tyre_inertia_kg_m2: f64,
    /// Tyre rolling radius R_r, m.
    pub tyre_rolling_radius_m: f64,
    /// Load Z, N.
    pub load_n: f64,
    /// Steady Cr constant A.
    pub a: f64,
    /// Steady Cr linear term B, s/m.
    pub b: f64,
    /// Steady Cr quadratic term C, s²/m².
    pub c: f64,
    /// Transient amplitude D (a coefficient, at warm-up start).
    pub d: f64,
    /// Transient time constant τ, s.
    pub tau_s: f64,
    /// Parasitic constant p0, N.
    pub p0_n: f64,
    /// Parasitic linear term p1, N s/m.
    pub p1_n_s_per_m: f64,
    /// Parasitic quadratic term p2, N s²/m².
    pub p2_n_s2_per_m2: f64,
    /// Time since warm-up start at the first sample, s.
    pub t_since_warmup_s: f64,
    /// Sampling and noise.
    pub sampling: CoastdownSampling,
}

impl DrumCoastdownSim {
    /// Issue 4's truck case: 2 m drum (R 1 m, I_D 1000 kg m²), I_T 20 kg m², R_r 0.52 m,
    /// A 5e-3, B 1e-5, C 5e-7, D 1e-3, τ 900 s, parasitic 15 N + 0.5 v + 0.02 v²,
    /// 80 → 20 km/h at 10 Hz with σ 0.01 km/h, at load `load_n`.
    pub fn truck_reference(load_n: f64, t_since_warmup_s: f64, seed: u64) -> Self {
        Self {
            drum_radius_m: 1.0,
            drum_inertia_kg_m2: 1000.0,
            tyre_inertia_kg_m2: 20.0,
            tyre_rolling_radius_m: 0.52,
            load_n,
            a: 5e-3,
            b: 1e-5,
            c: 5e-7,
            d: 1e-3,
            tau_s: 900.0,
            p0_n: 15.0,
            p1_n_s_per_m: 0.5,
            p2_n_s2_per_m2: 0.02,
            t_since_warmup_s,
            sampling: CoastdownSampling::kmh(80.0, 20.0, 10.0, 0.01, seed),
        }
    }

    /// Equivalent mass at the drum surface `I_D / R² + I_T / R_r²`, kg.
    pub fn equivalent_mass_kg(&self) -> f64 {
        self.drum_inertia_kg_m2 / self.drum_radius_m.powi(2)
            + self.tyre_inertia_kg_m2 / self.tyre_rolling_radius_m.powi(2)
    }

    /// Tyre steady-state force `Z (A + B v + C v²)`, N.
    pub fn tyre_steady_force_n(&self, v: f64) -> f64 {
        self.load_n * (self.a + self.b * v + self.c * v * v)
    }

    /// Parasitic force `p0 + p1 v + p2 v²`, N.
    pub fn parasitic_force_n(&self, v: f64) -> f64 {
        self.p0_n + self.p1_n_s_per_m * v + self.p2_n_s2_per_m2 * v * v
    }

    /// Total resisting force at speed `v` and time `t_in_run_s` within the run, N.
    pub fn resisting_force_n(&self, v: f64, t_in_run_s: f64) -> f64 {
        let transient = if self.tau_s > 0.0 {
            self.load_n * self.d * (-(self.t_since_warmup_s + t_in_run_s) / self.tau_s).exp()
        } else {
            0.0
        };
        self.tyre_steady_force_n(v) + transient + self.parasitic_force_n(v)
    }
}

/// A vehicle coast-down with the model of §4.2.
#[derive(Debug, Clone, Copy)]
pub struct VehicleCoastdownSim {
    /// Test mass M, kg.
    pub mass_kg: f64,
    /// Equivalent rotating mass m_r, kg.
    pub rotating_mass_kg: f64,
    /// Constant road-load term f0, N.
    pub f0_n: f64,
    /// Linear road-load term f1, N s/m.
    pub f1_n_s_per_m: f64,
    /// Quadratic road-load term f2, N s²/m².
    pub f2_n_s2_per_m2: f64,
    /// Road grade φ in the direction of travel, rad (uphill positive).
    pub grade_rad: f64,
    /// Head wind along the direction of travel, m/s (negative: tail wind).
    pub headwind_m_s: f64,
    /// Sampling and noise.
    pub sampling: CoastdownSampling,
}

impl VehicleCoastdownSim {
    /// Road load on a level road in still air `f0 + f1 v + f2 v²`, N.
    pub fn road_load_n(&self, v: f64) -> f64 {
        self.f0_n + self.f1_n_s_per_m * v + self.f2_n_s2_per_m2 * v * v
    }

    /// Total resisting force in the simulated conditions (wind, grade), N.
    pub fn resisting_force_n(&self, v: f64) -> f64 {
        let air = v + self.headwind_m_s;
        self.f0_n
            + self.f1_n_s_per_m * v
            + self.f2_n_s2_per_m2 * air * air.abs()
            + self.mass_kg * GRAVITY_M_S2 * self.grade_rad.sin()
    }
}

/// A simulated coast-down trace.
#[derive(Debug, Clone)]
pub struct CoastdownSimTrace {
    /// Sample times from the start of the run, s.
    pub time_s: Vec<f64>,
    /// Measured speed (with noise), m/s.
    pub speed_m_s: Vec<f64>,
    /// True speed, m/s.
    pub true_speed_m_s: Vec<f64>,
}

impl CoastdownSimTrace {
    /// Time within the run at which the true speed first falls to `v`, s (linear
    /// interpolation between samples); `None` outside the trace.
    pub fn time_at_speed_s(&self, v: f64) -> Option<f64> {
        let s = &self.true_speed_m_s;
        (1..s.len()).find_map(|i| {
            (s[i - 1] >= v && s[i] <= v).then(|| {
                let f = if s[i - 1] > s[i] {
                    (s[i - 1] - v) / (s[i - 1] - s[i])
                } else {
                    0.0
                };
                self.time_s[i - 1] + f * (self.time_s[i] - self.time_s[i - 1])
            })
        })
    }
}

fn check_sampling(s: &CoastdownSampling) -> Result<(), SimError> {
    for (name, v) in [
        ("v_end_m_s", s.v_end_m_s),
        ("sample_rate_hz", s.sample_rate_hz),
        ("max_step_s", s.max_step_s),
        ("max_duration_s", s.max_duration_s),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(SimError::Invalid(format!(
                "{name} must be positive, got {v}"
            )));
        }
    }
    if !(s.v_start_m_s.is_finite() && s.v_start_m_s > s.v_end_m_s) {
        return Err(SimError::Invalid(format!(
            "v_start_m_s ({}) must be finite and above v_end_m_s ({})",
            s.v_start_m_s, s.v_end_m_s
        )));
    }
    if !(s.noise_sigma_m_s.is_finite() && s.noise_sigma_m_s >= 0.0) {
        return Err(SimError::Invalid("noise_sigma_m_s must be ≥ 0".into()));
    }
    if s.max_duration_s * s.sample_rate_hz > 5.0e7 {
        return Err(SimError::Invalid("more than 5e7 samples requested".into()));
    }
    Ok(())
}

/// Integrates `m dv/dt = −force(v, t)` with RK4 and samples it (see the module docs).
fn integrate(
    mass_kg: f64,
    force: impl Fn(f64, f64) -> f64,
    sampling: &CoastdownSampling,
) -> Result<CoastdownSimTrace, SimError> {
    check_sampling(sampling)?;
    if !(mass_kg.is_finite() && mass_kg > 0.0) {
        return Err(SimError::Invalid(format!(
            "the equivalent mass must be positive, got {mass_kg}"
        )));
    }
    let accel = |t: f64, v: f64| -force(v, t) / mass_kg;
    let dt_out = 1.0 / sampling.sample_rate_hz;
    let n_sub = (dt_out / sampling.max_step_s).ceil().max(1.0) as usize;
    let h = dt_out / n_sub as f64;
    let n_max = (sampling.max_duration_s * sampling.sample_rate_hz).floor() as usize + 1;
    let noise = Normal::new(0.0, sampling.noise_sigma_m_s)
        .map_err(|e| SimError::Invalid(format!("noise: {e}")))?;
    let mut rng = StdRng::seed_from_u64(sampling.seed);

    let mut v = sampling.v_start_m_s;
    let mut truth = vec![v];
    for i in 1..n_max {
        let t0 = (i - 1) as f64 * dt_out;
        for j in 0..n_sub {
            let t = t0 + j as f64 * h;
            let k1 = accel(t, v);
            let k2 = accel(t + 0.5 * h, v + 0.5 * h * k1);
            let k3 = accel(t + 0.5 * h, v + 0.5 * h * k2);
            let k4 = accel(t + h, v + h * k3);
            v += h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4);
        }
        if !v.is_finite() {
            return Err(SimError::Invalid("the speed became non-finite".into()));
        }
        if v < sampling.v_end_m_s {
            break;
        }
        truth.push(v);
    }
    if v >= sampling.v_end_m_s && truth.len() == n_max {
        return Err(SimError::Invalid(format!(
            "the speed did not fall to {} m/s within {} s: is the resisting force positive?",
            sampling.v_end_m_s, sampling.max_duration_s
        )));
    }
    let time_s: Vec<f64> = (0..truth.len()).map(|i| i as f64 * dt_out).collect();
    let speed_m_s: Vec<f64> = truth.iter().map(|&v| v + noise.sample(&mut rng)).collect();
    Ok(CoastdownSimTrace {
        time_s,
        speed_m_s,
        true_speed_m_s: truth,
    })
}

/// Simulates one drum coast-down.
pub fn simulate_drum(config: &DrumCoastdownSim) -> Result<CoastdownSimTrace, SimError> {
    for (name, v) in [
        ("drum_radius_m", config.drum_radius_m),
        ("tyre_rolling_radius_m", config.tyre_rolling_radius_m),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(SimError::Invalid(format!(
                "{name} must be positive, got {v}"
            )));
        }
    }
    if !(config.load_n.is_finite() && config.load_n >= 0.0 && config.t_since_warmup_s.is_finite()) {
        return Err(SimError::Invalid(
            "load_n must be ≥ 0 and t_since_warmup_s finite".into(),
        ));
    }
    integrate(
        config.equivalent_mass_kg(),
        |v, t| config.resisting_force_n(v, t),
        &config.sampling,
    )
}

/// Simulates one vehicle coast-down.
pub fn simulate_vehicle(config: &VehicleCoastdownSim) -> Result<CoastdownSimTrace, SimError> {
    let valid = config.rotating_mass_kg.is_finite()
        && config.rotating_mass_kg >= 0.0
        && config.grade_rad.is_finite()
        && config.headwind_m_s.is_finite();
    if !valid {
        return Err(SimError::Invalid(
            "rotating_mass_kg must be ≥ 0; grade and wind finite".into(),
        ));
    }
    integrate(
        config.mass_kg + config.rotating_mass_kg,
        |v, _| config.resisting_force_n(v),
        &config.sampling,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn drum_run_is_deterministic_and_decelerates_as_the_model_says() {
        let cfg = DrumCoastdownSim::truck_reference(0.85 * 4000.0 * GRAVITY_M_S2, 3600.0, 7);
        let a = simulate_drum(&cfg).unwrap();
        let b = simulate_drum(&cfg).unwrap();
        assert_eq!(a.speed_m_s, b.speed_m_s);
        // About 80 s from 80 to 20 km/h for this truck tyre on the 2 m drum.
        let duration = *a.time_s.last().unwrap();
        assert!((60.0..100.0).contains(&duration), "{duration}");
        assert!(*a.true_speed_m_s.last().unwrap() >= 20.0 / 3.6);
        // Energy check on the noise-free speed: ½ m Δv² = ∫ F v dt (trapezoid).
        let m = cfg.equivalent_mass_kg();
        let v = &a.true_speed_m_s;
        let mut work = 0.0;
        for i in 1..v.len() {
            let dt = a.time_s[i] - a.time_s[i - 1];
            work += 0.5
                * dt
                * (cfg.resisting_force_n(v[i - 1], a.time_s[i - 1]) * v[i - 1]
                    + cfg.resisting_force_n(v[i], a.time_s[i]) * v[i]);
        }
        let de = 0.5 * m * (v[0] * v[0] - v[v.len() - 1].powi(2));
        assert!((work - de).abs() < 1e-4 * de, "{work} vs {de}");
    }

    #[test]
    fn bad_settings_are_errors() {
        let mut cfg = DrumCoastdownSim::truck_reference(30_000.0, 0.0, 1);
        cfg.sampling.v_end_m_s = 30.0;
        assert!(simulate_drum(&cfg).is_err());
        let mut veh = VehicleCoastdownSim {
            mass_kg: 1500.0,
            rotating_mass_kg: 45.0,
            f0_n: 0.0,
            f1_n_s_per_m: 0.0,
            f2_n_s2_per_m2: 0.0,
            grade_rad: 0.0,
            headwind_m_s: 0.0,
            sampling: CoastdownSampling::kmh(100.0, 20.0, 10.0, 0.0, 1),
        };
        veh.sampling.max_duration_s = 10.0;
        assert!(simulate_vehicle(&veh).is_err());
    }
}
