//! Rolling-pendulum estimation of steady-state (Cr1) and transient (ℓ2 = Cr2 · L_cp)
//! rolling resistance (DESIGN.md §3.1 for the rig, §3.2 for the model, §3.3 for the
//! estimator; statistics per §6).
//!
//! Energy balance (exact for the equation of motion of §3.1):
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
//! `1 / ((M g e σ_θ)² (sin² θ_k + sin² θ_floor))` (§3.3 step 4, with a floor).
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
//! `Cr2 = ℓ2 / L_cp` with `se(Cr2) = se(ℓ2) / L_cp`. When no half-swing is longer than
//! `L_cp`, S2 = S1 / L_cp exactly: only `Cr1 + Cr2` is identified and is reported as
//! `cr_combined`, with a `cannot_separate_transient` warning and no `cr2` / `l2_m`.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::estimate::lsq::{LsqError, LsqFit, LsqOptions, LsqProblem};
use crate::estimate::report::{
    Diagnostics, FitReport, ModelDetails, NamedMatrix, Parameter, Termination, Warning, WarningCode,
};
use crate::estimate::signal::{
    SignalError, TurningPointAnalysis, TurningPointKind, TurningPointOptions, find_turning_points,
};

/// Version of this estimator; stored with every fit.
pub const MODEL_VERSION: &str = "pendulum-energy/1";
/// Model name in reports.
pub const MODEL_NAME: &str = "pendulum";
/// Standard gravity, m/s² (defined in [`crate::estimate::constants`]; re-exported here
/// for the simulators and older imports).
pub use crate::estimate::constants::GRAVITY_M_S2;

/// Calibration values of a rolling-pendulum rig (DESIGN.md §2, §3.1).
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

    fn problems(&self) -> Vec<Warning> {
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

/// Angular acceleration θ̈ from the equation of motion of §3.1 for direction of motion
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

/// One half-swing between consecutive turning points (the differenced view of §3.3;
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

/// Integrals of one half-swing.
#[derive(Debug, Clone, Copy)]
struct SwingIntegrals {
    load: f64,
    window_load: f64,
    viscous: f64,
}

/// `∫ N ds`, `∫_{s<L} N ds` and `∫ v² dt` between turning points `a` and `b` (see the
/// module docs for the by-parts form), with angles corrected by `offset`.
#[allow(clippy::too_many_arguments)]
fn swing_integrals(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    t: &[f64],
    ia: usize,
    ib: usize,
    theta_a: f64,
    theta_b: f64,
    l_cp: f64,
    offset: f64,
) -> SwingIntegrals {
    let (m, e, r) = (rig.mass_kg, rig.cg_offset_m, rig.rolling_radius_m);
    let s = &tpa.sg.smooth;
    let w = &tpa.sg.d1;
    let sigma = if theta_b >= theta_a { 1.0 } else { -1.0 };
    let f = |i: usize| w[i].abs().powi(3) * (s[i] - offset).cos();
    let mut dyn_total = 0.0;
    let mut visc = 0.0;
    let mut dyn_window = 0.0;
    let mut window_done = false;
    let mut window_boundary = 0.0;
    let d = r * (theta_b - theta_a).abs();
    for i in ia..ib {
        let h = t[i + 1] - t[i];
        let (fa, fb) = (f(i), f(i + 1));
        dyn_total += 0.5 * (fa + fb) * h;
        visc += 0.5 * (w[i] * w[i] + w[i + 1] * w[i + 1]) * h;
        if !window_done && d > l_cp {
            let sa = r * (s[i] - theta_a).abs();
            let sb = r * (s[i + 1] - theta_a).abs();
            if sb < l_cp {
                dyn_window += 0.5 * (fa + fb) * h;
            } else {
                let phi = if sb > sa {
                    ((l_cp - sa) / (sb - sa)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let f_end = fa + phi * (fb - fa);
                dyn_window += 0.5 * (fa + f_end) * h * phi;
                let w_end = w[i] + phi * (w[i + 1] - w[i]);
                let theta_end = theta_a + sigma * l_cp / r - offset;
                window_boundary = sigma * 0.5 * w_end * w_end * theta_end.sin();
                window_done = true;
            }
        }
    }
    let load = m * r * (GRAVITY_M_S2 * (theta_b - theta_a).abs() + 0.5 * e * dyn_total);
    let window_load = if d > l_cp {
        m * r * (GRAVITY_M_S2 * l_cp / r + e * (0.5 * dyn_window + window_boundary))
    } else {
        load
    };
    SwingIntegrals {
        load,
        window_load,
        viscous: r * r * visc,
    }
}

/// Column layout of one fit variant.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Layout {
    separated: bool,
    viscous: bool,
}

impl Layout {
    fn names(&self) -> Vec<String> {
        let mut v = vec!["e0_j".to_string()];
        if self.separated {
            v.push("cr1".into());
            v.push("l2_m".into());
        } else {
            v.push("cr_combined".into());
        }
        v.push("theta_off_rad".into());
        if self.viscous {
            v.push("viscous_n_s_per_m".into());
        }
        v
    }
}

struct PassResult {
    fit: LsqFit,
    layout: Layout,
    integrals: Vec<SwingIntegrals>,
    energies: Vec<f64>,
}

/// Builds and solves the cumulative-energy problem once for a given angle offset.
fn solve_pass(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    t: &[f64],
    l_cp: f64,
    offset: f64,
    layout: Layout,
    floor_sin2: f64,
) -> Result<PassResult, LsqError> {
    let tps = &tpa.turning_points;
    let mge = rig.mass_kg * GRAVITY_M_S2 * rig.cg_offset_m;
    let integrals: Vec<SwingIntegrals> = tps
        .windows(2)
        .map(|p| {
            swing_integrals(
                rig,
                tpa,
                t,
                p[0].index,
                p[1].index,
                p[0].angle_rad,
                p[1].angle_rad,
                l_cp,
                offset,
            )
        })
        .collect();
    // Reversal precision as the floor for every row: release and stick angles are
    // averages of many static samples, but their rows also carry the accumulated
    // regressor error, so they must not dominate the fit.
    let mut precs: Vec<f64> = tps
        .iter()
        .filter(|p| p.kind == TurningPointKind::Reversal)
        .map(|p| p.precision_rad)
        .collect();
    precs.sort_by(f64::total_cmp);
    let typical = precs
        .get(precs.len() / 2)
        .copied()
        .unwrap_or(tpa.noise_sigma_rad);
    let names = layout.names();
    let p = names.len();
    let mut rows = Vec::with_capacity(tps.len() * p);
    let mut y = Vec::with_capacity(tps.len());
    let mut w = Vec::with_capacity(tps.len());
    let (mut s1, mut s2, mut sv) = (0.0, 0.0, 0.0);
    for (k, tp) in tps.iter().enumerate() {
        if k > 0 {
            let ig = integrals[k - 1];
            s1 += ig.load;
            s2 += ig.window_load / l_cp;
            sv += ig.viscous;
        }
        let th = tp.angle_rad - offset;
        y.push(rig.potential_energy_j(th));
        rows.push(1.0);
        rows.push(-s1);
        if layout.separated {
            rows.push(-s2);
        }
        rows.push(mge * th.sin());
        if layout.viscous {
            rows.push(-sv);
        }
        let sig = tp.precision_rad.max(typical);
        w.push(1.0 / ((mge * sig).powi(2) * (th.sin().powi(2) + floor_sin2)));
    }
    let energies = y.clone();
    let problem = LsqProblem::from_row_major(&rows, y, Some(w), names)?;
    let fit = problem.fit(&LsqOptions::default())?;
    Ok(PassResult {
        fit,
        layout,
        integrals,
        energies,
    })
}

fn signal_error(e: SignalError) -> PendulumFitError {
    match e {
        SignalError::NoMotion { threshold_rad } => PendulumFitError::one(
            WarningCode::NoMotion,
            format!(
                "the angle never moves more than {threshold_rad:.2e} rad from its start: \
                 the rig was not released, or the angle column is not the swing angle"
            ),
        ),
        SignalError::TooShort { n, needed } => PendulumFitError::one(
            WarningCode::TraceTooShort,
            format!("the trace has {n} samples; at least {needed} are needed"),
        ),
        other => PendulumFitError::one(WarningCode::InvalidInput, other.to_string()),
    }
}

/// Fits Cr1, ℓ2 (→ Cr2), E_0 and θ_off (and optionally a viscous term) to one pendulum
/// trace. `t_s` and `angle_rad` are SI, sorted and finite (a validated trace);
/// `contact_patch_m` is the measured L_cp (overridable in `options`).
pub fn fit_pendulum(
    rig: &PendulumRig,
    contact_patch_m: f64,
    t_s: &[f64],
    angle_rad: &[f64],
    options: &PendulumOptions,
) -> Result<FitReport, PendulumFitError> {
    let mut reasons = rig.problems();
    let l_cp = options.contact_patch_m.unwrap_or(contact_patch_m);
    if !(l_cp.is_finite() && l_cp > 0.0) {
        reasons.push(Warning::new(
            WarningCode::InvalidContactPatch,
            format!("the contact-patch length must be a positive number of metres, got {l_cp}"),
        ));
    }
    let options_valid = options.slip_mu_threshold.is_finite()
        && options.slip_mu_threshold > 0.0
        && options.weight_floor_rad.is_finite()
        && options.weight_floor_rad >= 0.0;
    if !options_valid {
        reasons.push(Warning::new(
            WarningCode::InvalidOptions,
            "slip_mu_threshold must be positive and weight_floor_rad non-negative",
        ));
    }
    if !reasons.is_empty() {
        return Err(PendulumFitError { reasons });
    }
    let period_rig = rig.small_swing_period_s();
    let tpa = find_turning_points(
        t_s,
        angle_rad,
        period_rig,
        options.noise_sigma_rad,
        &options.turning_points,
    )
    .map_err(signal_error)?;
    let tps = &tpa.turning_points;
    let n_half = tps.len().saturating_sub(1);
    let mut warnings = Vec::new();

    let separated = tps
        .windows(2)
        .any(|p| rig.rolling_radius_m * (p[1].angle_rad - p[0].angle_rad).abs() > l_cp);
    let mut layout = Layout {
        separated,
        viscous: options.viscous,
    };
    let needed_rows = layout.names().len() + 1;
    if tps.len() < needed_rows {
        return Err(PendulumFitError::one(
            WarningCode::TooFewSwings,
            format!(
                "only {n_half} half-swings were found; at least {} are needed for this fit. \
                 Release from a larger angle, or record until the rig stops",
                needed_rows - 1
            ),
        ));
    }
    if n_half < options.min_half_swings {
        warnings.push(Warning::new(
            WarningCode::TooFewSwings,
            format!(
                "only {n_half} half-swings were found (at least {} recommended): the \
                 uncertainties are large",
                options.min_half_swings
            ),
        ));
    }
    if !separated {
        warnings.push(Warning::new(
            WarningCode::CannotSeparateTransient,
            format!(
                "no half-swing is longer than the contact patch ({l_cp:.3} m), so steady-state \
                 and transient resistance cannot be told apart: only their sum is reported as \
                 cr_combined. Release from a larger angle (0.5–0.7 rad for a truck tyre) to \
                 separate them"
            ),
        ));
    }
    if !tpa.ends_at_rest {
        warnings.push(Warning::new(
            WarningCode::TraceEndsBeforeRest,
            "the trace ends while the rig is still swinging: the last partial half-swing was \
             dropped. Record until the rig has stopped",
        ));
    }
    if tpa.clipped {
        warnings.push(Warning::new(
            WarningCode::AngleClipped,
            "the angle stays at its extreme value for a long time at a reversal, as if the \
             encoder or its range clipped it: check the sensor range",
        ));
    }
    if let Some(measured) = tpa.measured_period_s
        && (measured - period_rig).abs() > 0.15 * period_rig
    {
        warnings.push(Warning::new(
            WarningCode::PeriodMismatch,
            format!(
                "the measured period ({measured:.3} s) differs from the rig's small-swing period                  ({period_rig:.3} s) by more than 15 %: check the rig values (mass, c.g. offset,                  inertia, rolling radius) — the energy balance depends on them"
            ),
        ));
    }
    if tpa.static_samples == 0 {
        warnings.push(Warning::new(
            WarningCode::NoStaticSamples,
            "no static samples before the release: the release angle is taken from the first \
             samples. Start recording before releasing the rig",
        ));
    }
    if let Some(q) = tpa.quantisation_step_rad {
        let mut decrements: Vec<f64> = tps
            .windows(2)
            .map(|p| (p[0].angle_rad.abs() - p[1].angle_rad.abs()).abs())
            .collect();
        decrements.sort_by(f64::total_cmp);
        if let Some(&dec) = decrements.get(decrements.len() / 2)
            && q > 0.05 * dec
        {
            warnings.push(Warning::new(
                WarningCode::AngleQuantisedCoarsely,
                format!(
                    "the angle is quantised in steps of {q:.2e} rad, more than 5 % of the typical \
                     amplitude loss per half-swing ({dec:.2e} rad): use a finer encoder"
                ),
            ));
        }
    }

    let floor_sin2 = options.weight_floor_rad.sin().powi(2);
    let mut offset = 0.0;
    let mut passes = 0;
    let mut converged = false;
    let mut result: Option<PassResult> = None;
    for _ in 0..6 {
        passes += 1;
        let pass = match solve_pass(rig, &tpa, t_s, l_cp, offset, layout, floor_sin2) {
            Ok(p) => p,
            Err(LsqError::RankDeficient { dependent, .. })
                if layout.viscous && dependent.iter().any(|d| d == "viscous_n_s_per_m") =>
            {
                warnings.push(Warning::new(
                    WarningCode::ViscousUnidentifiable,
                    "the viscous loss term cannot be separated from the others in this trace \
                     and was dropped",
                ));
                layout.viscous = false;
                continue;
            }
            Err(LsqError::RankDeficient { dependent, .. }) if layout.separated => {
                warnings.push(Warning::new(
                    WarningCode::CannotSeparateTransient,
                    format!(
                        "the fit cannot separate {}: only cr_combined is reported",
                        dependent.join(", ")
                    ),
                ));
                layout.separated = false;
                continue;
            }
            Err(e) => {
                return Err(PendulumFitError::one(
                    WarningCode::FitFailed,
                    format!("the least-squares fit could not be made: {e}"),
                ));
            }
        };
        let j_off = pass.fit.index_of("theta_off_rad").unwrap_or(0);
        let step = pass.fit.coefficients[j_off];
        result = Some(pass);
        if step.abs() < 1e-10 {
            converged = true;
            break;
        }
        offset += step;
    }
    let Some(pass) = result else {
        return Err(PendulumFitError::one(
            WarningCode::FitFailed,
            "no fit pass completed",
        ));
    };
    let fit = &pass.fit;
    let layout = pass.layout;
    let names = layout.names();
    // The last pass estimates the residual offset on top of the corrections applied.
    let j_off = fit.index_of("theta_off_rad").unwrap_or(0);
    let last_offset_step = fit.coefficients[j_off];
    let offset_used = offset - if converged { 0.0 } else { last_offset_step };
    let total_offset = offset_used + last_offset_step;

    let mut parameters = Vec::new();
    for (j, name) in names.iter().enumerate() {
        let unit = match name.as_str() {
            "e0_j" => "J",
            "l2_m" => "m",
            "theta_off_rad" => "rad",
            "viscous_n_s_per_m" => "N s/m",
            _ => "1",
        };
        let Some(mut p) = Parameter::from_fit(fit, j, name, unit) else {
            continue;
        };
        if name == "theta_off_rad" {
            p.value = total_offset;
            p.ci95 = [p.ci95[0] + offset_used, p.ci95[1] + offset_used];
        }
        parameters.push(p.clone());
        if name == "l2_m" {
            parameters.push(Parameter {
                name: "cr2".into(),
                value: p.value / l_cp,
                std_error: p.std_error / l_cp,
                ci95: [p.ci95[0] / l_cp, p.ci95[1] / l_cp],
                unit: "1".into(),
            });
        }
    }
    // Covariance and correlation extended with the derived cr2 = ℓ2 / L_cp.
    let (covariance, correlation) = extend_with_cr2(fit, &names, l_cp);

    // Per-turning-point and per-swing tables at the offset the final pass used.
    let rows: Vec<TurningPointRow> = tps
        .iter()
        .enumerate()
        .map(|(k, tp)| TurningPointRow {
            index: tp.index,
            time_s: tp.time_s,
            angle_rad: tp.angle_rad,
            energy_j: pass.energies[k],
            kind: tp.kind,
            residual_j: fit.residuals[k],
            leverage: fit.leverage[k],
        })
        .collect();
    let (cr1, cr2) = match (
        fit.index_of("cr1"),
        fit.index_of("l2_m"),
        fit.index_of("cr_combined"),
    ) {
        (Some(a), Some(b), _) => (fit.coefficients[a], fit.coefficients[b] / l_cp),
        (_, _, Some(c)) => (fit.coefficients[c], 0.0),
        _ => (0.0, 0.0),
    };
    let viscous = fit
        .index_of("viscous_n_s_per_m")
        .map_or(0.0, |j| fit.coefficients[j]);
    let mut swings = Vec::with_capacity(n_half);
    for (k, pair) in tps.windows(2).enumerate() {
        let ig = pass.integrals[k];
        let (a, b) = (
            pair[0].angle_rad - offset_used,
            pair[1].angle_rad - offset_used,
        );
        let d = rig.rolling_radius_m * (b - a).abs();
        let loss = pass.energies[k] - pass.energies[k + 1];
        let mu = max_mu_required(
            rig,
            &tpa,
            pair[0].index,
            pair[1].index,
            a,
            l_cp,
            cr1,
            cr2,
            viscous,
            offset_used,
        );
        swings.push(SwingRow {
            index: k,
            start_angle_rad: a,
            end_angle_rad: b,
            length_m: d,
            energy_loss_j: loss,
            load_integral_n_m: ig.load,
            window_load_integral_n_m: ig.window_load,
            apparent_cr: if ig.load > 0.0 { loss / ig.load } else { 0.0 },
            max_mu_required: mu,
            slip_risk: mu > options.slip_mu_threshold,
            shorter_than_contact_patch: d < l_cp,
            stick: pair[1].kind == TurningPointKind::Stick,
        });
    }
    let slip: Vec<usize> = swings
        .iter()
        .filter(|s| s.slip_risk)
        .map(|s| s.index)
        .collect();
    if !slip.is_empty() {
        let worst = swings.iter().map(|s| s.max_mu_required).fold(0.0, f64::max);
        warnings.push(Warning::new(
            WarningCode::SlipRisk,
            format!(
                "half-swings {slip:?} need a friction coefficient up to {worst:.2} (threshold \
                 {:.2}): the tyre may have slipped; release from a smaller angle",
                options.slip_mu_threshold
            ),
        ));
    }

    let all_finite = parameters.iter().all(|p| {
        p.value.is_finite() && p.std_error.is_finite() && p.ci95.iter().all(|v| v.is_finite())
    });
    if !all_finite {
        return Err(PendulumFitError::one(
            WarningCode::NonFiniteResult,
            "the fit produced non-finite values: the trace does not constrain the model",
        ));
    }

    let termination = if converged {
        Termination::OffsetIterationConverged
    } else {
        Termination::OffsetIterationLimit
    };
    Ok(FitReport {
        model: MODEL_NAME.into(),
        model_version: MODEL_VERSION.into(),
        parameters,
        covariance,
        correlation,
        diagnostics: Diagnostics::from_fit(fit, "J", termination),
        warnings,
        details: ModelDetails::Pendulum(PendulumDetails {
            release_angle_rad: tps[0].angle_rad,
            rest_angle_rad: tps
                .last()
                .filter(|p| p.kind == TurningPointKind::Stick)
                .map(|p| p.angle_rad),
            ends_at_rest: tpa.ends_at_rest,
            static_samples: tpa.static_samples,
            period_rig_s: period_rig,
            period_measured_s: tpa.measured_period_s,
            sample_interval_s: tpa.dt_s,
            sg_half_width_samples: tpa.sg.half_width,
            noise_sigma_rad: tpa.noise_sigma_rad,
            noise_estimated: tpa.noise_estimated,
            quantisation_step_rad: tpa.quantisation_step_rad,
            motion_threshold_rad: tpa.motion_threshold_rad,
            contact_patch_m: l_cp,
            test_tyres: rig.test_tyres,
            static_load_per_tyre_n: rig.mass_kg * GRAVITY_M_S2 / f64::from(rig.test_tyres.max(1)),
            separated: layout.separated,
            offset_passes: passes,
            turning_points: rows,
            swings,
        }),
    })
}

/// Covariance and correlation of the fitted coefficients, with a derived `cr2` row and
/// column (`cov(cr2, x) = cov(ℓ2, x) / L_cp`) inserted after `l2_m` when present.
fn extend_with_cr2(fit: &LsqFit, names: &[String], l_cp: f64) -> (NamedMatrix, NamedMatrix) {
    let Some(jl) = names.iter().position(|n| n == "l2_m") else {
        return (
            NamedMatrix::covariance_of(fit, names),
            NamedMatrix::correlation_of(fit, names),
        );
    };
    // Map from extended index to (source index, scale).
    let mut map: Vec<(usize, f64, String)> = Vec::new();
    for (j, n) in names.iter().enumerate() {
        map.push((j, 1.0, n.clone()));
        if j == jl {
            map.push((j, 1.0 / l_cp, "cr2".into()));
        }
    }
    let cov: Vec<Vec<f64>> = map
        .iter()
        .map(|(a, sa, _)| {
            map.iter()
                .map(|(b, sb, _)| fit.covariance[*a][*b] * sa * sb)
                .collect()
        })
        .collect();
    let cor: Vec<Vec<f64>> = map
        .iter()
        .map(|(a, _, _)| {
            map.iter()
                .map(|(b, _, _)| fit.correlation[*a][*b])
                .collect()
        })
        .collect();
    let ext_names: Vec<String> = map.into_iter().map(|(_, _, n)| n).collect();
    (
        NamedMatrix {
            names: ext_names.clone(),
            matrix: cov,
        },
        NamedMatrix {
            names: ext_names,
            matrix: cor,
        },
    )
}

/// Largest `|F_x| / N` over a half-swing. θ̈ comes from the equation of motion with the
/// fitted coefficients (and the smoothed θ, θ̇), not from the SG second derivative,
/// whose noise would otherwise dominate the maximum.
#[allow(clippy::too_many_arguments)]
fn max_mu_required(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    ia: usize,
    ib: usize,
    theta_start: f64,
    l_cp: f64,
    cr1: f64,
    cr2: f64,
    viscous: f64,
    offset: f64,
) -> f64 {
    let s = &tpa.sg.smooth;
    let w = &tpa.sg.d1;
    let direction = if s[ib] >= s[ia] { 1.0 } else { -1.0 };
    let mut best: f64 = 0.0;
    for i in ia..=ib {
        let th = s[i] - offset;
        let in_window = rig.rolling_radius_m * (th - theta_start).abs() < l_cp;
        let c = cr1 + if in_window { cr2 } else { 0.0 };
        let alpha = angular_acceleration(rig, th, w[i], direction, c, viscous);
        let n = normal_load_n(rig, th, w[i], alpha);
        if n > 0.0 {
            best = best.max(horizontal_force_n(rig, th, w[i], alpha).abs() / n);
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::pendulum::{PendulumSimConfig, simulate};

    fn fit_sim(cfg: &PendulumSimConfig, opts: &PendulumOptions) -> FitReport {
        let tr = simulate(cfg).unwrap();
        fit_pendulum(&cfg.rig, cfg.contact_patch_m, &tr.t_s, &tr.angle_rad, opts).unwrap()
    }

    fn value(r: &FitReport, name: &str) -> (f64, f64) {
        let p = r.parameter(name).unwrap_or_else(|| panic!("no {name}"));
        (p.value, p.std_error)
    }

    #[test]
    fn reference_rig_recovers_cr1_within_1_percent_and_cr2_within_3_percent() {
        let cfg = PendulumSimConfig::reference(2024);
        let r = fit_sim(&cfg, &PendulumOptions::default());
        let (cr1, se1) = value(&r, "cr1");
        let (cr2, se2) = value(&r, "cr2");
        let e1 = (cr1 - 0.005).abs() / 0.005;
        let e2 = (cr2 - 0.004).abs() / 0.004;
        eprintln!(
            "reference: cr1 {cr1:.6} ± {se1:.2e} ({:.3} %), cr2 {cr2:.6} ± {se2:.2e} ({:.3} %)",
            100.0 * e1,
            100.0 * e2
        );
        assert!(e1 < 0.01, "cr1 error {e1}");
        assert!(e2 < 0.03, "cr2 error {e2}");
        assert!(r.warnings.is_empty(), "{:?}", r.warnings);
        assert!(r.parameter("cr_combined").is_none());
        let ModelDetails::Pendulum(d) = &r.details else {
            panic!("not a pendulum report")
        };
        eprintln!(
            "max mu {:.3}, swings {}, period {:?} vs {:.3}, sigma {:.2e}, corr(cr1, l2) {:.3}",
            d.swings
                .iter()
                .map(|s| s.max_mu_required)
                .fold(0.0, f64::max),
            d.swings.len(),
            d.period_measured_s,
            d.period_rig_s,
            d.noise_sigma_rad,
            r.correlation.matrix[1][2]
        );
        assert!(r.diagnostics.condition_number.is_finite());
    }

    #[test]
    fn sweep_of_rigs_is_within_three_standard_errors() {
        // (e, θ₀, fs, Cr1, Cr2, M, J_cm, σ, seed)
        let cases = [
            (0.15, 0.50, 200.0, 0.006, 0.003, 6000.0, 500.0, 2e-5, 1u64),
            (0.35, 0.70, 1000.0, 0.005, -0.002, 8000.0, 1500.0, 2e-5, 2),
            (0.25, 0.35, 500.0, 0.004, 0.0, 4000.0, 300.0, 2e-5, 3),
            (0.20, 0.60, 500.0, 0.008, 0.008, 7000.0, 1000.0, 1e-4, 4),
            (0.30, 0.55, 200.0, 0.005, -0.0025, 5000.0, 800.0, 2e-5, 5),
            (0.18, 0.65, 1000.0, 0.007, 0.0035, 8000.0, 1200.0, 5e-5, 6),
        ];
        for (e, th0, fs, cr1, cr2, m, j, sigma, seed) in cases {
            let mut cfg = PendulumSimConfig::reference(seed);
            cfg.rig.cg_offset_m = e;
            cfg.rig.mass_kg = m;
            cfg.rig.inertia_cm_kg_m2 = j;
            cfg.release_angle_rad = th0;
            cfg.sample_rate_hz = fs;
            cfg.cr1 = cr1;
            cfg.cr2 = cr2;
            cfg.noise_sigma_rad = sigma;
            cfg.encoder_offset_rad = 1e-3 * seed as f64;
            let r = fit_sim(&cfg, &PendulumOptions::default());
            eprintln!(
                "case {seed}: warnings {:?}",
                r.warnings.iter().map(|w| &w.code).collect::<Vec<_>>()
            );
            let truth = [
                ("cr1", cr1),
                ("l2_m", cr2 * cfg.contact_patch_m),
                ("cr2", cr2),
                ("theta_off_rad", cfg.encoder_offset_rad),
            ];
            for (name, want) in truth {
                let (v, se) = value(&r, name);
                eprintln!(
                    "case {seed}: {name} {v:.6e} ± {se:.2e} (truth {want:.6e}, z {:.2})",
                    (v - want) / se
                );
                assert!(
                    (v - want).abs() <= 3.0 * se,
                    "case {seed}: {name} = {v} ± {se}, truth {want}"
                );
            }
        }
    }

    #[test]
    fn small_release_cannot_separate_transient() {
        let mut cfg = PendulumSimConfig::reference(9);
        cfg.release_angle_rad = 0.15;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        assert!(r.has_warning(WarningCode::CannotSeparateTransient));
        assert!(r.parameter("cr2").is_none());
        assert!(r.parameter("l2_m").is_none());
        let (c, se) = value(&r, "cr_combined");
        // Every half-swing lies inside the window: the loss rate is Cr1 + Cr2 throughout.
        assert!((c - 0.009).abs() < 3.0 * se.max(1e-5), "{c} ± {se}");
        let ModelDetails::Pendulum(d) = &r.details else {
            panic!("not a pendulum report")
        };
        assert!(!d.separated);
        assert!(d.swings.iter().all(|s| s.shorter_than_contact_patch));
    }

    #[test]
    fn coverage_of_cr1_with_mems_noise_small() {
        let (hits, n) = coverage(40, 1000);
        eprintln!("coverage (small): {hits}/{n}");
        // Binomial(40, 0.95): 33 or more with probability > 0.99.
        assert!(hits >= 33, "{hits} of {n}");
    }

    #[test]
    #[ignore = "slow: run with `cargo test --release -- --ignored coverage_of_cr1_with_mems_noise_full`"]
    fn coverage_of_cr1_with_mems_noise_full() {
        let (hits, n) = coverage(200, 5000);
        let pct = 100.0 * hits as f64 / n as f64;
        eprintln!("coverage (full): {hits}/{n} = {pct:.1} %");
        assert!((90.0..=99.0).contains(&pct), "{pct} %");
    }

    fn coverage(n: usize, seed0: u64) -> (usize, usize) {
        let mut hits = 0;
        for k in 0..n {
            let mut cfg = PendulumSimConfig::reference(seed0 + k as u64);
            cfg.noise_sigma_rad = 1e-3;
            cfg.encoder_bits = None;
            let r = fit_sim(&cfg, &PendulumOptions::default());
            let p = r.parameter("cr1").unwrap();
            if p.ci95[0] <= 0.005 && 0.005 <= p.ci95[1] {
                hits += 1;
            }
        }
        (hits, n)
    }

    /// Timing note (not a benchmark harness): `cargo test -- --ignored --nocapture
    /// fit_timing` (the test profile is opt-level 2).
    #[test]
    #[ignore = "timing: run with `cargo test -- --ignored --nocapture fit_timing`"]
    fn fit_timing() {
        let cases = [
            ("15k samples (30 s at 500 Hz)", 500.0, 30.0),
            ("1M samples (30 s at 33.3 kHz)", 1e6 / 30.0, 30.0),
            ("1M samples (1000 s at 1 kHz)", 1000.0, 1000.0),
        ];
        for (label, fs, dur) in cases {
            let mut cfg = PendulumSimConfig::reference(77);
            cfg.sample_rate_hz = fs;
            cfg.max_duration_s = dur;
            cfg.rest_after_s = dur;
            let t0 = std::time::Instant::now();
            let tr = simulate(&cfg).unwrap();
            let sim = t0.elapsed();
            let opts = PendulumOptions::default();
            let reps = if tr.t_s.len() < 100_000 { 50 } else { 5 };
            let t1 = std::time::Instant::now();
            let mut cr1 = 0.0;
            for _ in 0..reps {
                let r = fit_pendulum(&cfg.rig, cfg.contact_patch_m, &tr.t_s, &tr.angle_rad, &opts)
                    .unwrap();
                cr1 = r.parameter("cr1").unwrap().value;
            }
            let fit = t1.elapsed() / reps;
            eprintln!(
                "{label}: n = {}, simulate {sim:?}, fit {fit:?} (mean of {reps}), cr1 {cr1:.6}",
                tr.t_s.len()
            );
        }
    }

    #[test]
    fn odd_inputs_never_panic() {
        use rand::{Rng, SeedableRng, rngs::StdRng};
        let rig = PendulumSimConfig::reference(1).rig;
        let opts = PendulumOptions::default();
        let t: Vec<f64> = (0..3000).map(|i| i as f64 * 0.002).collect();
        let mut rng = StdRng::seed_from_u64(99);
        let mut walk = vec![0.0; 3000];
        for i in 1..3000 {
            walk[i] = walk[i - 1] + rng.random_range(-0.01..0.01);
        }
        let inputs: Vec<Vec<f64>> = vec![
            walk,
            t.iter().map(|&x| 0.4 * (3.77 * x).cos()).collect(),
            t.iter().map(|&x| if x > 1.0 { 0.3 } else { 0.0 }).collect(),
            t.iter()
                .map(|&x| if (x - 3.0).abs() < 0.003 { 1.0 } else { 0.0 })
                .collect(),
            t.iter().map(|&x| 0.001 * x).collect(),
            t.iter()
                .map(|&x| 0.6 * (-x).exp() * (3.77 * x).cos())
                .collect(),
        ];
        for (k, theta) in inputs.iter().enumerate() {
            for len in [3, 17, 200, 3000] {
                match fit_pendulum(&rig, 0.22, &t[..len], &theta[..len], &opts) {
                    Ok(r) => {
                        for p in &r.parameters {
                            assert!(
                                p.value.is_finite() && p.std_error.is_finite(),
                                "input {k} len {len}: {p:?}"
                            );
                        }
                    }
                    Err(e) => assert!(!e.reasons.is_empty(), "input {k} len {len}"),
                }
            }
        }
    }

    #[test]
    fn release_at_the_first_sample_warns_no_static_samples() {
        let mut cfg = PendulumSimConfig::reference(41);
        cfg.static_before_s = 0.0;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        assert!(
            r.has_warning(WarningCode::NoStaticSamples),
            "{:?}",
            r.warnings
        );
        let (cr1, se) = value(&r, "cr1");
        assert!((cr1 - 0.005).abs() < 4.0 * se.max(1e-6), "{cr1} ± {se}");
    }

    #[test]
    fn coarse_encoder_warns() {
        let mut cfg = PendulumSimConfig::reference(31);
        cfg.encoder_bits = Some(10);
        cfg.noise_sigma_rad = 0.0;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        assert!(
            r.has_warning(WarningCode::AngleQuantisedCoarsely),
            "{:?}",
            r.warnings
        );
    }

    #[test]
    fn clipped_angle_warns() {
        let cfg = PendulumSimConfig::reference(32);
        let tr = simulate(&cfg).unwrap();
        let clipped: Vec<f64> = tr.angle_rad.iter().map(|v| v.clamp(-0.5, 0.5)).collect();
        match fit_pendulum(
            &cfg.rig,
            cfg.contact_patch_m,
            &tr.t_s,
            &clipped,
            &PendulumOptions::default(),
        ) {
            Ok(r) => assert!(r.has_warning(WarningCode::AngleClipped), "{:?}", r.warnings),
            Err(e) => panic!("clipped trace should still be analysed with a warning: {e}"),
        }
    }

    #[test]
    fn trace_cut_mid_swing_warns() {
        let mut cfg = PendulumSimConfig::reference(5);
        cfg.max_duration_s = 8.0;
        let r = fit_sim(&cfg, &PendulumOptions::default());
        assert!(r.has_warning(WarningCode::TraceEndsBeforeRest));
        let ModelDetails::Pendulum(d) = &r.details else {
            panic!("not a pendulum report")
        };
        assert!(!d.ends_at_rest);
        assert!(d.rest_angle_rad.is_none());
    }

    #[test]
    fn rest_angle_is_measured_not_zero() {
        let cfg = PendulumSimConfig::reference(12);
        let tr = simulate(&cfg).unwrap();
        let r = fit_pendulum(
            &cfg.rig,
            cfg.contact_patch_m,
            &tr.t_s,
            &tr.angle_rad,
            &PendulumOptions::default(),
        )
        .unwrap();
        let ModelDetails::Pendulum(d) = &r.details else {
            panic!("not a pendulum report")
        };
        let rest = d.rest_angle_rad.unwrap();
        let truth = *tr.truth.turning_angles_rad.last().unwrap();
        assert!((rest - truth).abs() < 1e-4, "{rest} vs {truth}");
        assert!(rest.abs() > 1e-3);
        assert_eq!(d.turning_points.len(), tr.truth.turning_angles_rad.len());
        assert!(d.swings.last().unwrap().stick);
    }

    #[test]
    fn degenerate_traces_are_errors_with_reasons() {
        let rig = PendulumSimConfig::reference(1).rig;
        let opts = PendulumOptions::default();
        let empty = fit_pendulum(&rig, 0.22, &[], &[], &opts).unwrap_err();
        assert_eq!(empty.reasons[0].code, WarningCode::TraceTooShort);
        let t: Vec<f64> = (0..2000).map(|i| i as f64 * 0.002).collect();
        let flat = vec![0.1; 2000];
        let e = fit_pendulum(&rig, 0.22, &t, &flat, &opts).unwrap_err();
        assert_eq!(e.reasons[0].code, WarningCode::NoMotion);
        let mut bad = rig;
        bad.mass_kg = 0.0;
        let e = fit_pendulum(&bad, -1.0, &t, &flat, &opts).unwrap_err();
        assert!(e.reasons.len() >= 2);
        // One swing only: too few swings.
        let one: Vec<f64> = t
            .iter()
            .map(|&x| {
                if x < 1.0 {
                    0.3
                } else {
                    0.3 * (3.0 * (x - 1.0)).cos().max(-0.29)
                }
            })
            .collect();
        let e = fit_pendulum(&rig, 0.22, &t[..1300], &one[..1300], &opts);
        assert!(e.is_err());
    }

    #[test]
    fn report_serialises_with_snake_case_fields() {
        let r = fit_sim(
            &PendulumSimConfig::reference(8),
            &PendulumOptions::default(),
        );
        let json = serde_json::to_value(&r).unwrap();
        assert_eq!(json["model_version"], MODEL_VERSION);
        assert!(json["details"]["pendulum"]["swings"][0]["max_mu_required"].is_number());
        assert!(json["parameters"][1]["ci95"].is_array());
        let back: FitReport = serde_json::from_value(json).unwrap();
        assert_eq!(back.parameters.len(), r.parameters.len());
    }

    #[test]
    fn viscous_option_adds_a_parameter() {
        let mut cfg = PendulumSimConfig::reference(21);
        cfg.viscous_n_s_per_m = 40.0;
        let opts = PendulumOptions {
            viscous: true,
            ..PendulumOptions::default()
        };
        let r = fit_sim(&cfg, &opts);
        if let Some(p) = r.parameter("viscous_n_s_per_m") {
            assert!(
                (p.value - 40.0).abs() <= 4.0 * p.std_error,
                "{} ± {}",
                p.value,
                p.std_error
            );
        } else {
            assert!(r.has_warning(WarningCode::ViscousUnidentifiable));
        }
        let (cr1, se) = value(&r, "cr1");
        assert!((cr1 - 0.005).abs() <= 4.0 * se);
    }
}
