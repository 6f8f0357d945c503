//! The rig: its calibration values, and the equation of motion and contact forces used by
//! the simulator and by the slip check.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::estimate::constants::GRAVITY_M_S2;
use crate::estimate::report::{Warning, WarningCode};

/// Calibration values of a rolling-pendulum rig (`docs/quantities.md`, `docs/pendulum.md`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct PendulumRig {
    /// Total rolling mass M, kg.
    pub mass_kg: f64,
    /// Offset e of the centre of gravity below the axle, m.
    pub cg_offset_m: f64,
    /// Moment of inertia about the centre of gravity J_cm, kg m².
    pub inertia_cm_kg_m2: f64,
    /// Effective rolling radius r_e (axle travel per radian), m.
    pub rolling_radius_m: f64,
    /// Number of test tyres sharing the load.
    pub test_tyres: u32,
}

impl PendulumRig {
    /// Small-swing period `T = 2π √((J_cm + M (r_e − e)²) / (M g e))`, s.
    pub fn small_swing_period_s(&self) -> f64 {
        let (m, e, r) = (self.mass_kg, self.cg_offset_m, self.rolling_radius_m);
        2.0 * std::f64::consts::PI
            * ((self.inertia_cm_kg_m2 + m * (r - e).powi(2)) / (m * GRAVITY_M_S2 * e)).sqrt()
    }

    /// Inertia about the contact point `J_P(θ) = J_cm + M (r_e² + e² − 2 r_e e cos θ)`.
    pub fn contact_inertia_kg_m2(&self, theta_rad: f64) -> f64 {
        let (m, e, r) = (self.mass_kg, self.cg_offset_m, self.rolling_radius_m);
        self.inertia_cm_kg_m2 + m * (r * r + e * e - 2.0 * r * e * theta_rad.cos())
    }

    /// Potential energy `M g e (1 − cos θ)`, J.
    pub fn potential_energy_j(&self, theta_rad: f64) -> f64 {
        self.mass_kg * GRAVITY_M_S2 * self.cg_offset_m * (1.0 - theta_rad.cos())
    }

    /// Every invalid rig value, as `invalid_rig` reasons.
    pub(super) fn problems(&self) -> Vec<Warning> {
        let mut out = Vec::new();
        for (name, v) in [
            ("mass_kg", self.mass_kg),
            ("cg_offset_m", self.cg_offset_m),
            ("rolling_radius_m", self.rolling_radius_m),
        ] {
            if !(v.is_finite() && v > 0.0) {
                out.push(Warning::new(
                    WarningCode::InvalidRig,
                    format!("rig {name} must be a positive number, got {v}"),
                ));
            }
        }
        if !(self.inertia_cm_kg_m2.is_finite() && self.inertia_cm_kg_m2 >= 0.0) {
            out.push(Warning::new(
                WarningCode::InvalidRig,
                format!(
                    "rig inertia_cm_kg_m2 must be ≥ 0, got {}",
                    self.inertia_cm_kg_m2
                ),
            ));
        }
        if self.test_tyres == 0 {
            out.push(Warning::new(
                WarningCode::InvalidRig,
                "rig test_tyres must be at least 1",
            ));
        }
        out
    }
}

/// Angular acceleration θ̈ from the rig's equation of motion (`docs/pendulum.md`) for direction of motion
/// `direction` (±1), resistance coefficient `c` and viscous axle loss `b` (N s/m). The
/// load N contains θ̈; the equation is linear in θ̈ and is solved exactly:
/// `θ̈ = −[M r e sin θ θ̇² + M g e sin θ + σ r c M (g + e θ̇² cos θ) + r² b θ̇] / (J_P + σ r c M e sin θ)`.
pub fn angular_acceleration(
    rig: &PendulumRig,
    theta_rad: f64,
    omega_rad_s: f64,
    direction: f64,
    c: f64,
    viscous_n_s_per_m: f64,
) -> f64 {
    let (m, e, r) = (rig.mass_kg, rig.cg_offset_m, rig.rolling_radius_m);
    let (sn, cs) = theta_rad.sin_cos();
    let w2 = omega_rad_s * omega_rad_s;
    let num = m * r * e * sn * w2
        + m * GRAVITY_M_S2 * e * sn
        + direction * r * c * m * (GRAVITY_M_S2 + e * w2 * cs)
        + r * r * viscous_n_s_per_m * omega_rad_s;
    let den = rig.contact_inertia_kg_m2(theta_rad) + direction * r * c * m * e * sn;
    -num / den
}

/// Total normal load `N = M [g + e (θ̇² cos θ + θ̈ sin θ)]`, N.
pub fn normal_load_n(
    rig: &PendulumRig,
    theta_rad: f64,
    omega_rad_s: f64,
    alpha_rad_s2: f64,
) -> f64 {
    let (sn, cs) = theta_rad.sin_cos();
    rig.mass_kg * (GRAVITY_M_S2 + rig.cg_offset_m * (omega_rad_s.powi(2) * cs + alpha_rad_s2 * sn))
}

/// Horizontal contact force `F_x = M [(r_e − e cos θ) θ̈ + e sin θ θ̇²]`, N.
pub fn horizontal_force_n(
    rig: &PendulumRig,
    theta_rad: f64,
    omega_rad_s: f64,
    alpha_rad_s2: f64,
) -> f64 {
    let (sn, cs) = theta_rad.sin_cos();
    rig.mass_kg
        * ((rig.rolling_radius_m - rig.cg_offset_m * cs) * alpha_rad_s2
            + rig.cg_offset_m * sn * omega_rad_s.powi(2))
}
