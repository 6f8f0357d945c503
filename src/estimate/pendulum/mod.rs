//! Rolling-pendulum estimation of steady-state (Cr1) and transient (ℓ2 = Cr2 · L_cp)
//! rolling resistance. The rig, the model and the estimator are derived in
//! `docs/pendulum.md`; the statistics in `docs/statistics.md`.
//!
//! # Equations
//!
//! Energy balance (exact for the rig's equation of motion, [`angular_acceleration`]):
//!
//! ```text
//! dE/dt = − c(s) N ds/dt,   E = ½ J_P θ̇² + M g e (1 − cos θ),   ds = r_e |θ̇| dt
//! N(t) = M [ g + e (θ̇² cos θ + θ̈ sin θ) ]     (total load on all test tyres)
//! ```
//!
//! At turning points θ̇ = 0, so `E_k = M g e (1 − cos θ_k)` needs no derivative. One row
//! per turning point (release, every reversal, the final stick):
//!
//! ```text
//! E_k = E_0 − Cr1 · S1_k − ℓ2 · S2_k + θ_off · M g e sin θ_k  [− b · V_k]
//! S1_k = Σ_{j<k} ∫_j N ds,   S2_k = Σ_{j<k} ∫_{j, s<L_cp} N ds / L_cp,   V_k = Σ_{j<k} ∫_j v² dt
//! ```
//!
//! solved by weighted least squares (`crate::estimate::lsq`), weights
//! `1 / ((M g e σ_θ)² (sin² θ_k + sin² θ_floor))` (with a floor, `weight_floor_rad`).
//!
//! `∫ N ds` is evaluated without θ̈: within a half-swing θ̇ keeps its sign σ and
//! integrating `θ̈ θ̇ sin θ` by parts gives
//! `∫ θ̈ sin θ |θ̇| dt = σ [½ θ̇² sin θ] − ½ ∫ |θ̇|³ cos θ dt`, so
//!
//! ```text
//! ∫ N ds = M r_e [ g |Δθ| + e ( ½ ∫ |θ̇|³ cos θ dt + σ ½ θ̇_b² sin θ_b ) ]
//! ```
//!
//! where the boundary term vanishes over a whole half-swing (θ̇ = 0 at both ends) and
//! `b` is the end of the transient window (`s = L_cp`). The static part uses the refined
//! turning-point angles; only θ̇ (SG first derivative) enters the dynamic part, so the
//! noisy second derivative never reaches the regressors. θ_off is a first-order term;
//! the fit is repeated with the angles corrected by the estimated offset until the
//! correction is negligible, so its second-order effect on `E_k` is removed.
//!
//! `Cr2 = ℓ2 / L_cp` with `se(Cr2) = se(ℓ2) / L_cp`.
//!
//! # Assumptions
//!
//! The rig rolls without slipping (checked: the required friction `|F_x| / N` of every
//! half-swing is reported and a `slip_risk` warning raised above `slip_mu_threshold`);
//! the resistance is `Cr1` everywhere plus `Cr2` over the first `L_cp` of each half-swing
//! (the contact patch relaxing after a reversal); the encoder noise is white (its σ is
//! estimated from the Savitzky–Golay residual unless given); the rig values are right
//! (a measured period more than 15 % off the rig's raises `period_mismatch`).
//!
//! # When the data cannot answer
//!
//! When no half-swing is longer than `L_cp`, S2 = S1 / L_cp exactly: only `Cr1 + Cr2` is
//! identified and is reported as `cr_combined`, with a `cannot_separate_transient` warning
//! and no `cr2` / `l2_m`. A dependent viscous column is dropped (`viscous_unidentifiable`).
//! A trace without motion, too short, with too few half-swings for the columns, or with
//! invalid rig values is refused with a [`PendulumFitError`] listing every reason.
//!
//! # Layout
//!
//! `segment` checks the inputs and finds the turning points, `design` builds the
//! cumulative-energy rows, `identify` decides the columns and runs the offset iteration,
//! `report` assembles the [`FitReport`]; `shapes` fits the alternative transient shape
//! (exponential relaxation, `c(s) = Cr1 + Cr2 e^(−s/σ_r)`, σ_r profiled) on the final pass's
//! rows and compares it with the window (`Diagnostics::transient_shapes`,
//! `transient_shape_uncertain`); the rig's mechanics are in `rig`.

mod design;
mod identify;
mod report;
mod rig;
mod segment;
#[cfg(test)]
mod shape_tests;
mod shapes;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

pub use self::rig::{PendulumRig, angular_acceleration, horizontal_force_n, normal_load_n};
/// Standard gravity, m/s² (defined in [`crate::estimate::constants`]; re-exported here
/// for the simulators and older imports).
pub use crate::estimate::constants::GRAVITY_M_S2;
use crate::estimate::report::{FitReport, Warning, WarningCode};
use crate::estimate::signal::{TurningPointKind, TurningPointOptions};

/// Version of this estimator; stored with every fit.
pub const MODEL_VERSION: &str = "pendulum-energy/1";
/// Model name in reports.
pub const MODEL_NAME: &str = "pendulum";

/// Options of a pendulum fit.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct PendulumOptions {
    /// Encoder noise σ, rad; estimated from the SG residual when absent.
    pub noise_sigma_rad: Option<f64>,
    /// Fit a viscous axle/air loss column `Σ ∫ v² dt` (parameter `viscous_n_s_per_m`).
    pub viscous: bool,
    /// Overrides the contact-patch length L_cp of the trace, m.
    pub contact_patch_m: Option<f64>,
    /// Turning-point detection settings.
    pub turning_points: TurningPointOptions,
    /// Required friction coefficient |F_x|/N above which a half-swing is flagged as at
    /// risk of slipping.
    pub slip_mu_threshold: f64,
    /// Fewer half-swings than this raise `too_few_swings`.
    pub min_half_swings: usize,
    /// Angle floor in the weights, rad: rows near θ = 0 are not given unbounded weight.
    pub weight_floor_rad: f64,
}

impl Default for PendulumOptions {
    fn default() -> Self {
        Self {
            noise_sigma_rad: None,
            viscous: false,
            contact_patch_m: None,
            turning_points: TurningPointOptions::default(),
            slip_mu_threshold: 0.35,
            min_half_swings: 6,
            weight_floor_rad: 0.01,
        }
    }
}

/// A pendulum fit that could not be made, with every reason found.
#[derive(Debug, Clone, thiserror::Error)]
#[error("pendulum fit not possible: {}", reasons.iter().map(|r| r.message.as_str()).collect::<Vec<_>>().join("; "))]
pub struct PendulumFitError {
    /// Reasons, each with a stable code.
    pub reasons: Vec<Warning>,
}

impl PendulumFitError {
    /// A refusal with one reason.
    fn one(code: WarningCode, message: impl Into<String>) -> Self {
        Self {
            reasons: vec![Warning::new(code, message)],
        }
    }
}

/// One turning point in the report.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct TurningPointRow {
    /// Sample index nearest the turning point.
    pub index: usize,
    /// Time, s.
    pub time_s: f64,
    /// Measured angle (before offset correction), rad.
    pub angle_rad: f64,
    /// Potential energy at the offset-corrected angle, J.
    pub energy_j: f64,
    /// Release, reversal or stick.
    pub kind: TurningPointKind,
    /// Fit residual (observed − fitted energy), J.
    pub residual_j: f64,
    /// Leverage of this row in the fit.
    pub leverage: f64,
}

/// One half-swing between consecutive turning points (the differenced view of the energy
/// balance;
/// its losses are correlated, so they are for inspection only, not for the fit).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct SwingRow {
    /// Half-swing number, from 0 (release to first reversal).
    pub index: usize,
    /// Angle at the start, rad (offset-corrected).
    pub start_angle_rad: f64,
    /// Angle at the end, rad (offset-corrected).
    pub end_angle_rad: f64,
    /// Distance rolled d_k = r_e |Δθ|, m.
    pub length_m: f64,
    /// Energy lost ΔE_k = E_k − E_{k+1}, J.
    pub energy_loss_j: f64,
    /// ∫ N ds over the half-swing, N m.
    pub load_integral_n_m: f64,
    /// ∫ N ds over the first L_cp of the half-swing, N m.
    pub window_load_integral_n_m: f64,
    /// Apparent coefficient ΔE_k / ∫ N ds.
    pub apparent_cr: f64,
    /// Largest required friction |F_x| / N during the half-swing.
    pub max_mu_required: f64,
    /// Whether `max_mu_required` exceeds the slip threshold.
    pub slip_risk: bool,
    /// Whether the half-swing is shorter than the contact patch.
    pub shorter_than_contact_patch: bool,
    /// Whether the rig stuck at the end of this half-swing.
    pub stick: bool,
}

/// Pendulum-specific details of a fit.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct PendulumDetails {
    /// Release angle θ₀ from the static samples (measured, before offset correction), rad.
    pub release_angle_rad: f64,
    /// Final rest angle where the rig stuck (measured), rad; absent if it never stopped.
    pub rest_angle_rad: Option<f64>,
    /// Whether the rig came to rest before the trace ended.
    pub ends_at_rest: bool,
    /// Number of static samples before release used for θ₀.
    pub static_samples: usize,
    /// Small-swing period from the rig values, s.
    pub period_rig_s: f64,
    /// Period measured from the turning-point spacing, s.
    pub period_measured_s: Option<f64>,
    /// Nominal sample interval, s.
    pub sample_interval_s: f64,
    /// Savitzky–Golay half-width used, samples.
    pub sg_half_width_samples: usize,
    /// Encoder noise σ used in the weights, rad.
    pub noise_sigma_rad: f64,
    /// Whether the noise was estimated from the data (otherwise it was given).
    pub noise_estimated: bool,
    /// Encoder quantisation step found in the data, rad.
    pub quantisation_step_rad: Option<f64>,
    /// Motion threshold of the turning-point detector, rad.
    pub motion_threshold_rad: f64,
    /// Contact-patch length L_cp used, m.
    pub contact_patch_m: f64,
    /// Number of test tyres sharing the load.
    pub test_tyres: u32,
    /// Static load per tyre M g / tyres, N.
    pub static_load_per_tyre_n: f64,
    /// Whether Cr1 and Cr2 were separated (otherwise only `cr_combined` is given).
    pub separated: bool,
    /// Offset-correction passes made.
    pub offset_passes: usize,
    /// Turning points with energies, residuals and leverage.
    pub turning_points: Vec<TurningPointRow>,
    /// Per-half-swing table.
    pub swings: Vec<SwingRow>,
}

/// Fits Cr1, ℓ2 (→ Cr2), E_0 and θ_off (and optionally a viscous term) to one pendulum
/// trace. `t_s` and `angle_rad` are SI, sorted and finite (a validated trace);
/// `contact_patch_m` is the measured L_cp (overridable in `options`).
///
/// ```
/// use rrlab::estimate::pendulum::{PendulumOptions, fit_pendulum};
/// use rrlab::sim::pendulum::{PendulumSimConfig, simulate};
///
/// // The reference rig, simulated with Cr1 = 0.005 and Cr2 = 0.004.
/// let config = PendulumSimConfig::reference(2024);
/// let trace = simulate(&config).expect("simulates");
/// let report = fit_pendulum(
///     &config.rig,
///     config.contact_patch_m,
///     &trace.t_s,
///     &trace.angle_rad,
///     &PendulumOptions::default(),
/// )
/// .expect("fits");
/// let cr1 = report.parameter("cr1").expect("Cr1 is identified");
/// assert!((cr1.value / config.cr1 - 1.0).abs() < 0.01, "Cr1 = {} ± {}", cr1.value, cr1.std_error);
/// ```
pub fn fit_pendulum(
    rig: &PendulumRig,
    contact_patch_m: f64,
    t_s: &[f64],
    angle_rad: &[f64],
    options: &PendulumOptions,
) -> Result<FitReport, PendulumFitError> {
    let l_cp = segment::check_inputs(rig, contact_patch_m, options)?;
    let tpa = segment::turning_points(rig, t_s, angle_rad, options)?;
    let mut warnings = Vec::new();
    let layout = identify::initial_layout(rig, &tpa, l_cp, options, &mut warnings)?;
    segment::quality_warnings(&tpa, rig.small_swing_period_s(), &mut warnings);
    let trig = design::SampleTrig::new(&tpa);
    let fitted =
        identify::iterate_offset(rig, &tpa, &trig, t_s, l_cp, layout, options, &mut warnings)?;
    let ctx = report::Context {
        rig,
        l_cp,
        options,
        tpa: &tpa,
        trig: &trig,
        t_s,
    };
    report::assemble(&ctx, fitted, warnings)
}
