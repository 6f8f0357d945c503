//! Coast-down estimation on a drum (ISO 28580:2018 deceleration method) and for a whole
//! vehicle, with the standards layer of `docs/standards.md` and the statistics of
//! `docs/statistics.md`. The derivations are in `docs/coastdown.md`.
//!
//! # Model
//!
//! Drum, force at the drum surface, `m_eq = I_D / R² + I_T / R_r²` per run:
//!
//! ```text
//! m_eq dv/dt = − F(v, t)
//! F(v, t) = Z (A + B v + C v²) + Z D e^(−t/τ) + p0 + p1 v + p2 v²
//! ```
//!
//! with `t` the time since warm-up start (the run's `t_since_warmup_s` plus the time
//! within the run). The tyre's steady-state coefficient is `Cr(v) = A + B v + C v²`, the
//! quadratic speed dependence of SAE J2452's stepwise coast-down at fixed pressure and
//! load; the single-point value is taken at the ISO 28580 reference speed. Vehicle,
//! `m_e = M + m_r` (3 % of M when m_r is not given), with the road-load polynomial:
//!
//! ```text
//! m_e dv/dt = − (f0 + f1 v + f2 v²) − M g sin φ
//! ```
//!
//! # Cumulative energy form
//!
//! Speed is never differentiated and rows are never differenced. For every sample k of
//! run r, with trapezoid integrals from the run's start,
//!
//! ```text
//! ½ m_r v_k² = E_r − Σ_j β_j X_j,k
//! X = [Z s, Z ∫v² dt, Z ∫v³ dt, Z ∫e^(−t/τ) v dt, s, ∫v² dt, ∫v³ dt]      (drum)
//! X = [s, ∫v² dt, ∫v³ dt (, M g σ_r s)]                                   (vehicle)
//! ```
//!
//! one row per sample and one energy unknown E_r per run (`s` is the distance rolled).
//! A known grade is moved to the left-hand side (`+ M g sin φ_r s_k`); a fitted grade
//! is one unknown `sin φ` with the sign σ_r = ±1 of the run's direction label.
//!
//! # Error model and weights (assumptions)
//!
//! The regressors are integrals of the measured speed, so their noise is a slow random
//! walk of size `√k σ_v Δt` — far below the noise of the left-hand side, whose error
//! `m_r v_k ε_k` (ε_k the speed noise) is independent from row to row. The weights are
//! therefore `1 / ((m_r σ_v)² (v_k² + v_floor²))` (`v_floor` = 0.5 m/s keeps rows near
//! standstill from dominating). Only their ratios matter for the estimates; the
//! covariance uses `s² = RSS_w / (n − p)`, so `s · σ_v` is the speed noise the data
//! show (reported, with `σ_v` = 1 m/s nominal when none is given). The bias
//! `E[(v + ε)²] − v² = σ_v²` is a constant absorbed by E_r. Runs are assumed monotone
//! coast-downs with the drive disengaged, and the speed noise white; sections where the
//! speed does not fall (drive engaged) are cut before integrating (`powered`).
//!
//! # τ
//!
//! τ enters one column. It is profiled on a log grid between `tau_min_s` and
//! `tau_max_s` (RSS of the linear fit at each τ, computed by projecting that column on
//! the fixed design, [`ProjectionBasis`](crate::estimate::lsq::ProjectionBasis)), refined
//! by Brent's method in ln τ. Its 95 % profile interval is
//! `{τ : RSS(τ) − RSS(τ̂) ≤ s² t²_{0.975, n−p}}` (the F-test with one numerator degree of
//! freedom). The reported covariance adds the Gauss–Newton column `D̂ ∂X_D/∂τ` at τ̂, so
//! the standard errors of D and the others include τ's uncertainty (a linearisation; when
//! that column is rank deficient the standard errors are conditional on τ̂ and the report
//! says so).
//!
//! # Identifiability: what is returned when the data cannot answer
//!
//! In one monotone coast-down, time and speed are one-to-one and at one load `Z · 1` is
//! `1` times a constant, so two structural rules are applied before any fit:
//!
//! - tyre vs parasitic needs at least two loads differing by more than 5 %; otherwise
//!   only the total force `f0 + f1 v + f2 v²` is fitted (`tyre_parasitic_inseparable`),
//!   and A, B, C follow from a stored parasitic calibration when there is one;
//! - the transient needs runs with different thermal histories: the per-run matrix
//!   with columns `[Z_r]` (tyre constant), `[1]` (parasitic or total constant) and
//!   `[Z_r t̄_r]` (the transient linearised in the run's mid time since warm-up) must
//!   have full column rank; otherwise D and τ are not fitted
//!   (`transient_unidentifiable`).
//!
//! The design (weighted, columns scaled) is then rank-checked by
//! [`weighted_lsq`](crate::estimate::lsq::weighted_lsq); any further dependent column is
//! dropped with a warning naming it. A parameter that is not identified is absent from the
//! report, never a number. Inputs that cannot be fitted at all (no runs, a run that does
//! not decelerate, invalid rig values, too few samples) are refused with a
//! [`CoastdownFitError`] listing every reason with its [`WarningCode`].
//!
//! # Outputs
//!
//! Parameters `a`, `b`, `c`, `d`, `tau_s`, `p0`, `p1`, `p2` (drum, separated), `f0`,
//! `f1`, `f2` (drum total force at one load, or vehicle road load), `grade_sin`
//! (vehicle). Total force curves with a 95 % band by the delta method
//! `se(F) = √(gᵀ Σ g)`, `g = ∂F/∂θ`; Cr(v) = A + B v + C v² (steady state); the ISO
//! single-point value at the reference speed with the temperature and 2.0 m-drum
//! corrections of ISO 28580 and the indicative label class.
//!
//! With a parasitic calibration taken from a skim run at load `z` (the same tyre, or
//! `z = 0` for a tyre-lifted run), the skim force is `S(v) = z Cr(v) + P(v)`, so the
//! single-load fit gives `Cr(v) = (F(v) − S(v)) / (Z − z)` exactly when the skim tyre is
//! the test tyre; the calibration's covariance is added:
//! `Σ_abc = (Σ_f + Σ_S) / (Z − z)²`.
//!
//! # Layout
//!
//! `setup` validates and integrates the runs (after `powered` has cut any section where the
//! drive was engaged), `identify` applies the rules above,
//! `design` builds and solves the linear problem, `profile` profiles τ, `report`
//! assembles the [`FitReport`]; [`ForceModel`] evaluates F(v) and Cr(v) with bands.
//! [`j2452`] fits SAE J2452 multi-condition series (several loads and pressures,
//! `docs/j2452.md`) as a profile of this drum fit over the exponents that scale the loads.

mod adequacy;
mod design;
mod force;
mod identify;
pub mod j2452;
mod powered;
mod profile;
mod report;
mod setup;
#[cfg(test)]
mod shape_tests;
mod shapes;
#[cfg(test)]
mod tests;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use self::design::{Design, Term};
pub use self::force::{cr_band, force_band};
use self::profile::FittedTransient;
use self::report::FitOutcome;
use self::setup::{Prepared, RunData, Setup, SpeedNoise};
use crate::estimate::lsq::LsqFit;
use crate::estimate::report::{FitReport, Parameter, Warning, WarningCode};
use crate::estimate::standards::{LabelClass, TyreClass, iso_max_skim_load_n};

/// Model name of drum fits.
pub const DRUM_MODEL_NAME: &str = "drum_coastdown";
/// Model name of vehicle fits.
pub const VEHICLE_MODEL_NAME: &str = "vehicle_coastdown";
/// Version of the drum estimator; stored with every fit.
pub const DRUM_MODEL_VERSION: &str = "drum-coastdown-energy/1";
/// Version of the vehicle estimator; stored with every fit.
pub const VEHICLE_MODEL_VERSION: &str = "vehicle-coastdown-energy/1";
/// Default equivalent rotating mass of a vehicle as a fraction of its mass
/// (`docs/quantities.md`).
pub const DEFAULT_ROTATING_MASS_FRACTION: f64 = 0.03;
/// Speed floor in the weights, m/s.
const WEIGHT_FLOOR_M_S: f64 = 0.5;
/// Relative spread of loads below which runs count as one load.
const DISTINCT_LOAD_RATIO: f64 = 1.05;
/// Fewest samples per run.
const MIN_SAMPLES_PER_RUN: usize = 10;

/// One coast-down run, already validated by the trace layer (sorted, finite, equal
/// lengths). Speeds are at the drum surface (drum) or of the vehicle.
#[derive(Debug, Clone)]
pub struct CoastdownRun<'a> {
    /// Sample times, s (any origin; integrals start at the first sample).
    pub time_s: &'a [f64],
    /// Speed, m/s.
    pub speed_m_s: &'a [f64],
    /// Tyre load Z, N (drum); ignored for a vehicle.
    pub load_n: f64,
    /// Time since warm-up start at the first sample, s.
    pub t_since_warmup_s: Option<f64>,
    /// Direction label (vehicle runs in both directions, e.g. `"north"`, `"south"`).
    pub direction: Option<String>,
    /// Tyre inertia I_T for this run, kg m² (overrides the rig's).
    pub tyre_inertia_kg_m2: Option<f64>,
    /// Tyre rolling radius R_r for this run, m (overrides the rig's).
    pub tyre_rolling_radius_m: Option<f64>,
    /// Known road grade φ in the direction of travel, rad (vehicle; uphill positive).
    pub grade_rad: Option<f64>,
}

impl<'a> CoastdownRun<'a> {
    /// A run with only times, speeds and load; everything else absent.
    pub fn new(time_s: &'a [f64], speed_m_s: &'a [f64], load_n: f64) -> Self {
        Self {
            time_s,
            speed_m_s,
            load_n,
            t_since_warmup_s: None,
            direction: None,
            tyre_inertia_kg_m2: None,
            tyre_rolling_radius_m: None,
            grade_rad: None,
        }
    }
}

/// A drum rig with the tyre values shared by the runs (each run may override them).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct DrumRig {
    /// Drum radius R, m.
    pub drum_radius_m: f64,
    /// Drum inertia I_D, kg m².
    pub drum_inertia_kg_m2: f64,
    /// Tyre/wheel/spindle inertia I_T, kg m² (0 for a tyre-lifted run).
    pub tyre_inertia_kg_m2: f64,
    /// Tyre rolling radius R_r, m.
    pub tyre_rolling_radius_m: f64,
}

/// A vehicle for road coast-downs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct VehicleRig {
    /// Test mass M, kg.
    pub mass_kg: f64,
    /// Equivalent rotating mass m_r, kg (3 % of M when absent).
    pub rotating_mass_kg: Option<f64>,
}

/// A drum rig's parasitic calibration: the force of a skim run (or a tyre-lifted run,
/// `skim_load_n` = 0), `S(v) = s0 + s1 v + s2 v²` at the drum surface, with covariance.
/// Stored on the rig and subtracted in later single-load fits.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ParasiticCalibration {
    /// Constant term, N.
    pub p0_n: f64,
    /// Linear term, N s/m.
    pub p1_n_s_per_m: f64,
    /// Quadratic term, N s²/m².
    pub p2_n_s2_per_m2: f64,
    /// Covariance of `[p0, p1, p2]` (SI units as above).
    pub covariance: [[f64; 3]; 3],
    /// Load during the calibration run, N (0 for a tyre-lifted run).
    pub skim_load_n: f64,
    /// Speed range the calibration covers, m/s.
    pub speed_range_m_s: [f64; 2],
    /// Drum radius of the rig it was measured on, m.
    pub drum_radius_m: f64,
    /// Model version that produced it.
    pub model_version: String,
}

impl ParasiticCalibration {
    /// `[p0, p1, p2]`.
    fn values(&self) -> [f64; 3] {
        [self.p0_n, self.p1_n_s_per_m, self.p2_n_s2_per_m2]
    }

    /// Calibrated force at speed `v`, N.
    pub fn force_n(&self, v: f64) -> f64 {
        self.p0_n + self.p1_n_s_per_m * v + self.p2_n_s2_per_m2 * v * v
    }
}

/// Tyre information for the ISO single-point value and the label class.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TyreInfo {
    /// Tyre class.
    pub class: TyreClass,
    /// Load index.
    pub load_index: u32,
}

/// What the person running a drum fit chooses: the options a client sends.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct DrumSettings {
    /// Fit the thermal transient `Z D e^(−t/τ)` (needs runs with different times since
    /// warm-up).
    pub transient: bool,
    /// Fit the tyre's linear speed term B.
    pub fit_b: bool,
    /// Fit the tyre's quadratic speed term C.
    pub fit_c: bool,
    /// Model the parasitic loss p0 + p1 v + p2 v² (fitted with ≥ 2 loads; otherwise the
    /// total force is fitted and a calibration, if given, subtracted).
    pub parasitic: bool,
    /// Lower end of the τ grid, s.
    pub tau_min_s: f64,
    /// Upper end of the τ grid, s.
    pub tau_max_s: f64,
    /// Number of log-spaced τ grid points.
    pub tau_grid_points: usize,
    /// Speed-noise standard deviation, m/s (only scales the weights; estimated from the
    /// residuals either way).
    pub speed_noise_m_s: Option<f64>,
    /// Subtract the rig's parasitic calibration when one is given (default true).
    pub subtract_rig_calibration: bool,
    /// Fit the runs as an SAE J2452 multi-condition campaign about this reference condition
    /// (`docs/j2452.md`) instead of one ISO 28580 fit; each run needs its load and pressure.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub j2452: Option<j2452::J2452Settings>,
}

impl Default for DrumSettings {
    fn default() -> Self {
        Self {
            transient: false,
            fit_b: true,
            fit_c: true,
            parasitic: true,
            tau_min_s: 30.0,
            tau_max_s: 30_000.0,
            tau_grid_points: 25,
            speed_noise_m_s: None,
            subtract_rig_calibration: true,
            j2452: None,
        }
    }
}

/// Options of a drum fit: the [`DrumSettings`] chosen, and what the lab knows of the rig, the
/// tyre and the run. Reads as its settings (`options.transient`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, ToSchema)]
pub struct DrumOptions {
    /// What was chosen.
    #[serde(flatten)]
    pub settings: DrumSettings,
    /// A stored parasitic calibration of the rig.
    pub parasitic_calibration: Option<ParasiticCalibration>,
    /// Tyre class and load index for the ISO value and label class.
    pub tyre: Option<TyreInfo>,
    /// Ambient temperature during the test, °C (temperature correction to 25 °C).
    pub ambient_c: Option<f64>,
}

impl std::ops::Deref for DrumOptions {
    type Target = DrumSettings;

    fn deref(&self) -> &DrumSettings {
        &self.settings
    }
}

impl DrumOptions {
    /// The calibration to subtract: the one given, unless the settings say not to.
    pub fn calibration(&self) -> Option<&ParasiticCalibration> {
        self.parasitic_calibration
            .as_ref()
            .filter(|_| self.settings.subtract_rig_calibration)
    }
}

/// Refuses a calibration whose loss `F(v) = p0 + p1 v + p2 v²` is negative beyond two of
/// its standard errors at the ends or the middle of the calibrated speed range: a stored
/// negative loss would be *added* to every later tyre's force.
fn negative_loss_check(
    p: &[f64; 3],
    cov: &[[f64; 3]; 3],
    [lo, hi]: [f64; 2],
) -> Result<(), CoastdownFitError> {
    for v in [lo, 0.5 * (lo + hi), hi] {
        let g = [1.0, v, v * v];
        let force: f64 = (0..3).map(|i| g[i] * p[i]).sum();
        let var: f64 = (0..3)
            .flat_map(|i| (0..3).map(move |j| (i, j)))
            .map(|(i, j)| g[i] * cov[i][j] * g[j])
            .sum();
        if force + 2.0 * var.max(0.0).sqrt() < 0.0 {
            return Err(CoastdownFitError::one(
                WarningCode::NegativeParasiticLoss,
                format!(
                    "the rig's loss comes out at {force:.1} N at {:.1} km/h (±{:.1} N): a free drum's losses cannot be negative; check that the runs are coast-downs of the free drum (no drive, no tyre contact) and the drum inertia. Nothing was stored",
                    v * 3.6,
                    var.max(0.0).sqrt()
                ),
            ));
        }
    }
    Ok(())
}

/// Options of a vehicle fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct VehicleOptions {
    /// Fit the linear term f1.
    pub fit_f1: bool,
    /// Fit the quadratic term f2.
    pub fit_f2: bool,
    /// Fit one road grade (needs runs in two directions); known grades of the runs are
    /// used otherwise.
    pub fit_grade: bool,
    /// Speed-noise standard deviation, m/s (only scales the weights).
    pub speed_noise_m_s: Option<f64>,
}

impl Default for VehicleOptions {
    fn default() -> Self {
        Self {
            fit_f1: true,
            fit_f2: true,
            fit_grade: false,
            speed_noise_m_s: None,
        }
    }
}

/// A coast-down fit that could not be made, with every reason found.
#[derive(Debug, Clone, thiserror::Error)]
#[error("coast-down fit not possible: {}", reasons.iter().map(|r| r.message.as_str()).collect::<Vec<_>>().join("; "))]
pub struct CoastdownFitError {
    /// Reasons, each with a stable code.
    pub reasons: Vec<Warning>,
}

impl CoastdownFitError {
    /// A refusal with one reason.
    fn one(code: WarningCode, message: impl Into<String>) -> Self {
        Self {
            reasons: vec![Warning::new(code, message)],
        }
    }
}

/// What the fit found for one run (`details.runs[]` of a coast-down report). Named apart
/// from [`crate::estimate::summary::RunSummary`] (a tyre history's summary of repeated
/// results), whose OpenAPI schema would otherwise describe this one.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CoastdownRunResult {
    /// Run index (order of the request).
    pub index: usize,
    /// Number of samples.
    pub n_samples: usize,
    /// Duration, s.
    pub duration_s: f64,
    /// Speed at the first sample, m/s.
    pub speed_start_m_s: f64,
    /// Speed at the last sample, m/s.
    pub speed_end_m_s: f64,
    /// Tyre load, N (drum).
    pub load_n: f64,
    /// Time since warm-up start at the first sample, s.
    pub t_since_warmup_s: Option<f64>,
    /// Direction label.
    pub direction: Option<String>,
    /// Equivalent mass used, kg.
    pub equivalent_mass_kg: f64,
    /// Fitted kinetic energy at the start E_r, J.
    pub fitted_energy_j: f64,
    /// Root mean square of the speed residuals (energy residual / (m v)), m/s.
    pub rmse_speed_m_s: f64,
}

/// The fitted force model with its covariance, for evaluating F(v) and Cr(v) with
/// bands (delta method). Names are those of the report's parameters.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ForceModel {
    /// `drum` or `vehicle`.
    pub rig_kind: String,
    /// Whether the total force is the fitted `f0 + f1 v + f2 v²` (one load, or a vehicle)
    /// rather than the sum of tyre and parasitic terms.
    pub total_is_combined: bool,
    /// Whether the parasitic loss was subtracted (fitted or calibrated) so that `a`,
    /// `b`, `c` are the tyre's own.
    pub parasitic_subtracted: bool,
    /// Parameter names (a subset of `a b c d tau_s p0 p1 p2 f0 f1 f2`).
    pub names: Vec<String>,
    /// Values in the order of `names`.
    pub values: Vec<f64>,
    /// Covariance in the order of `names`.
    pub covariance: Vec<Vec<f64>>,
    /// Student-t quantile of the 95 % bands.
    pub t_quantile: f64,
}

/// A value with its standard error and 95 % band.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct BandPoint {
    /// Speed, m/s.
    pub speed_m_s: f64,
    /// Value (force in N, or Cr dimensionless).
    pub value: f64,
    /// Standard error.
    pub std_error: f64,
    /// 95 % confidence band `[lo, hi]`.
    pub ci95: [f64; 2],
}

/// Total resisting force over a speed grid for one run's conditions.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ForceCurve {
    /// Run index.
    pub run: usize,
    /// Load, N.
    pub load_n: f64,
    /// Time since warm-up at which the transient is evaluated (the run's mid time), s.
    pub t_since_warmup_s: Option<f64>,
    /// Points, N.
    pub points: Vec<BandPoint>,
}

/// Steady-state apparent rolling-resistance coefficient over a speed grid.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CrCurve {
    /// Load the apparent Cr refers to, N.
    pub load_n: f64,
    /// Whether the parasitic loss is subtracted (if not, Cr = F_total / Z is flagged
    /// `parasitic_not_subtracted` and overstates the tyre).
    pub parasitic_subtracted: bool,
    /// Points (dimensionless Cr).
    pub points: Vec<BandPoint>,
}

/// ISO 28580 single-point value (`docs/coastdown.md`, `docs/standards.md`); *indicative*.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct IsoValue {
    /// Reference speed, km/h.
    pub reference_speed_kmh: f64,
    /// Whether the reference speed lies within the measured speed range.
    pub within_measured_range: bool,
    /// Cr at the reference speed as measured (this drum, this ambient).
    pub cr_measured: f64,
    /// Its standard error.
    pub cr_measured_std_error: f64,
    /// Ambient temperature used, °C.
    pub ambient_c: Option<f64>,
    /// Whether the temperature correction to 25 °C was applied.
    pub temperature_corrected: bool,
    /// Cr corrected to 25 °C (when applied) and to a 2.0 m drum.
    pub cr: f64,
    /// Its standard error.
    pub cr_std_error: f64,
    /// `cr` in N/kN rounded to 0.1.
    pub cr_n_per_kn: f64,
    /// Indicative EU label class of `cr_n_per_kn`.
    pub label_class: LabelClass,
    /// Whether the parasitic loss was subtracted (otherwise the value is flagged).
    pub parasitic_subtracted: bool,
}

/// The τ profile (`docs/coastdown.md`).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct TauProfile {
    /// Grid values τ, s.
    pub tau_s: Vec<f64>,
    /// Weighted RSS at each grid τ.
    pub rss: Vec<f64>,
    /// Profile minimum τ̂, s.
    pub tau_hat_s: f64,
    /// RSS at τ̂.
    pub rss_min: f64,
    /// ΔRSS threshold of the 95 % profile interval, `s² t²_{0.975, n−p}`.
    pub delta_rss_95: f64,
    /// 95 % profile interval, s (clipped to the grid when open).
    pub interval_s: [f64; 2],
    /// Whether the interval reaches the lower grid end (open below).
    pub open_below: bool,
    /// Whether the interval reaches the upper grid end (open above).
    pub open_above: bool,
    /// Whether the reported standard errors are conditional on τ̂ (Gauss–Newton
    /// augmentation not possible); otherwise they include τ's uncertainty.
    pub std_errors_conditional_on_tau: bool,
}

/// Coast-down-specific details of a fit (drum and vehicle).
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct CoastdownDetails {
    /// `drum` or `vehicle`.
    pub rig_kind: String,
    /// Per-run summaries.
    pub runs: Vec<CoastdownRunResult>,
    /// Whether tyre and parasitic losses were separated by the data (≥ 2 loads).
    pub tyre_parasitic_separated: bool,
    /// Whether the transient D, τ was fitted.
    pub transient_fitted: bool,
    /// The fitted force model (for [`force_band`] and [`cr_band`]).
    pub force_model: ForceModel,
    /// Total resisting force with its 95 % band, per run.
    pub force_curves: Vec<ForceCurve>,
    /// Steady-state (apparent) Cr(v) with its band (drum).
    pub cr_curve: Option<CrCurve>,
    /// ISO single-point value (drum, when the tyre class is given).
    pub iso: Option<IsoValue>,
    /// τ profile, when the transient was fitted.
    pub tau_profile: Option<TauProfile>,
    /// Calibration subtracted, if any.
    pub parasitic_calibration: Option<ParasiticCalibration>,
    /// Speed noise the residuals show, m/s.
    pub speed_noise_m_s: f64,
    /// Speed noise assumed in the weights, m/s (1 m/s nominal when not given).
    pub speed_noise_assumed_m_s: f64,
    /// Vehicle: `f0 / (M g)`, an upper bound of the tyres' Cr (f0 also holds other
    /// speed-independent losses).
    pub cr_upper_bound: Option<Parameter>,
    /// How the uncertainties were computed.
    pub uncertainty_note: String,
    /// An SAE J2452 campaign fit: the exponents, the reference condition's values, MERF and
    /// the per-condition checks (the rest of this report is the inner drum fit at the
    /// optimum, its loads effective loads).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub j2452: Option<Box<j2452::J2452Summary>>,
}

/// Fits a drum coast-down model to one or more runs (`docs/coastdown.md`): the multi-run
/// joint fit, and with one run and default options the single-trace default fit.
///
/// Refuses (with every reason) when the rig, options or runs are invalid; warns, and
/// leaves the parameter out, when the runs cannot separate a term.
///
/// ```
/// use rrlab::estimate::coastdown::{CoastdownRun, DrumOptions, DrumRig, fit_drum};
/// use rrlab::sim::coastdown::{DrumCoastdownSim, simulate_drum};
///
/// // Full load and a 1 kN skim run, both long after warm-up: tyre and parasitic separate.
/// let (full, skim) = (0.85 * 4000.0 * 9.80665, 1000.0);
/// let sims: Vec<_> = [(full, 1u64), (skim, 2)]
///     .into_iter()
///     .map(|(load, seed)| DrumCoastdownSim::truck_reference(load, 7200.0, seed))
///     .collect();
/// let traces: Vec<_> = sims.iter().map(|s| simulate_drum(s).expect("simulates")).collect();
/// let runs: Vec<_> = sims
///     .iter()
///     .zip(&traces)
///     .map(|(s, t)| CoastdownRun::new(&t.time_s, &t.speed_m_s, s.load_n))
///     .collect();
/// let rig = DrumRig {
///     drum_radius_m: 1.0,
///     drum_inertia_kg_m2: 1000.0,
///     tyre_inertia_kg_m2: 20.0,
///     tyre_rolling_radius_m: 0.52,
/// };
/// let report = fit_drum(&runs, &rig, &DrumOptions::default()).expect("fits");
/// let a = report.parameter("a").expect("A is identified");
/// assert!((a.value / sims[0].a - 1.0).abs() < 0.02, "A = {} ± {}", a.value, a.std_error);
/// ```
pub fn fit_drum(
    runs: &[CoastdownRun<'_>],
    rig: &DrumRig,
    options: &DrumOptions,
) -> Result<FitReport, CoastdownFitError> {
    let mut runs = setup::drum_runs(runs, rig, options)?;
    let mut warnings = std::mem::take(&mut runs.warnings);
    let loads = identify::load_design(&runs.data, options)?;
    let terms = identify::drum_terms(runs.data.len(), loads, options, &mut warnings);
    let transient =
        options.transient && identify::transient_identifiable(&runs.data, loads, &mut warnings);
    setup::warm_up_check(&runs.data, options.tyre, transient, &mut warnings);
    fit_core(Prepared {
        setup: Setup::Drum {
            rig,
            options,
            loads,
            transient,
        },
        runs,
        terms,
        warnings,
    })
}

/// Fits a vehicle coast-down (`docs/coastdown.md`) to one or more runs, ideally in both
/// directions: the road load `f0 + f1 v + f2 v²` and, when asked and identifiable, the
/// road grade.
///
/// ```
/// use rrlab::estimate::coastdown::{CoastdownRun, VehicleOptions, VehicleRig, fit_vehicle};
/// use rrlab::sim::coastdown::{CoastdownSampling, VehicleCoastdownSim, simulate_vehicle};
///
/// let mph = 0.447_04;
/// let sim = |seed| VehicleCoastdownSim {
///     mass_kg: 1600.0,
///     rotating_mass_kg: 48.0,
///     f0_n: 130.0,
///     f1_n_s_per_m: 1.5,
///     f2_n_s2_per_m2: 0.40,
///     grade_rad: 0.0,
///     headwind_m_s: 0.0,
///     sampling: CoastdownSampling {
///         v_start_m_s: 80.0 * mph,
///         v_end_m_s: 15.0 * mph,
///         sample_rate_hz: 10.0,
///         noise_sigma_m_s: 0.05 * mph,
///         seed,
///         max_step_s: 1e-3,
///         max_duration_s: 3600.0,
///     },
/// };
/// let traces: Vec<_> = (0..2).map(|i| simulate_vehicle(&sim(70 + i)).expect("simulates")).collect();
/// let runs: Vec<_> = traces
///     .iter()
///     .zip(["east", "west"])
///     .map(|(t, dir)| CoastdownRun {
///         direction: Some(dir.to_string()),
///         ..CoastdownRun::new(&t.time_s, &t.speed_m_s, 0.0)
///     })
///     .collect();
/// let rig = VehicleRig { mass_kg: 1600.0, rotating_mass_kg: Some(48.0) };
/// let report = fit_vehicle(&runs, &rig, &VehicleOptions::default()).expect("fits");
/// let f2 = report.parameter("f2").expect("f2 is identified");
/// assert!((f2.value / 0.40 - 1.0).abs() < 0.03, "f2 = {} ± {}", f2.value, f2.std_error);
/// ```
pub fn fit_vehicle(
    runs: &[CoastdownRun<'_>],
    rig: &VehicleRig,
    options: &VehicleOptions,
) -> Result<FitReport, CoastdownFitError> {
    let labels = setup::direction_labels(runs);
    let mut warnings = Vec::new();
    let fit_grade = identify::vehicle_grade(runs, &labels, options, &mut warnings);
    let mut runs = setup::vehicle_runs(runs, rig, options, &labels, fit_grade)?;
    warnings.append(&mut runs.warnings);
    let terms = identify::vehicle_terms(runs.data.len(), options, fit_grade);
    fit_core(Prepared {
        setup: Setup::Vehicle {
            mass_kg: rig.mass_kg,
        },
        runs,
        terms,
        warnings,
    })
}

/// Fits a skim run (or tyre-lifted run, load 0) and returns the rig's parasitic
/// calibration with the fit report. All runs must share one load, and that load must be a
/// skim load: at most [`iso_max_skim_load_n`] of the tyre's class (100 N for C1/C2, 500 N
/// for C3, 500 N when the class is not given), or 0 (lifted). A run in full contact would
/// book the tyre's own loss `Z Cr` as the rig's and is refused (`calibration_load_not_skim`).
pub fn calibrate_parasitic(
    runs: &[CoastdownRun<'_>],
    rig: &DrumRig,
    speed_noise_m_s: Option<f64>,
    tyre_class: Option<TyreClass>,
) -> Result<(ParasiticCalibration, FitReport), CoastdownFitError> {
    let max_skim = iso_max_skim_load_n(tyre_class);
    let heavy: Vec<String> = runs
        .iter()
        .enumerate()
        // NaN is not a skim load either.
        .filter(|(_, r)| {
            !matches!(
                r.load_n.partial_cmp(&max_skim),
                Some(std::cmp::Ordering::Less | std::cmp::Ordering::Equal)
            )
        })
        .map(|(i, r)| format!("run {i} at {:.0} N", r.load_n))
        .collect();
    if !heavy.is_empty() {
        return Err(CoastdownFitError::one(
            WarningCode::CalibrationLoadNotSkim,
            format!(
                "{} is not a skim or lifted run (ISO 28580 skim load at most {max_skim:.0} N for \
                 this tyre class): the tyre's own loss would be stored as the rig's. Calibrate \
                 with the tyre lifted (load 0) or at skim load. Nothing was stored",
                heavy.join(", ")
            ),
        ));
    }
    let options = DrumOptions {
        settings: DrumSettings {
            speed_noise_m_s,
            ..DrumSettings::default()
        },
        ..DrumOptions::default()
    };
    let loads: Vec<f64> = runs.iter().map(|r| r.load_n).collect();
    let max = loads.iter().copied().fold(0.0, f64::max);
    let min = loads.iter().copied().fold(f64::INFINITY, f64::min);
    if !runs.is_empty() && max > DISTINCT_LOAD_RATIO * min {
        return Err(CoastdownFitError::one(
            WarningCode::CalibrationNeedsOneLoad,
            "a parasitic calibration is fitted from runs at one (skim or zero) load",
        ));
    }
    let report = fit_drum(runs, rig, &options)?;
    let names = ["f0", "f1", "f2"];
    let idx: Vec<usize> = names
        .iter()
        .filter_map(|n| report.covariance.names.iter().position(|m| m == n))
        .collect();
    if idx.len() != 3 {
        return Err(CoastdownFitError::one(
            WarningCode::CalibrationIncomplete,
            "the calibration run does not identify all of p0, p1, p2: cover a wider speed range",
        ));
    }
    let mut cov = [[0.0; 3]; 3];
    let mut values = [0.0; 3];
    for (a, &i) in idx.iter().enumerate() {
        values[a] = report.parameter(names[a]).map_or(0.0, |p| p.value);
        for (b, &j) in idx.iter().enumerate() {
            cov[a][b] = report.covariance.matrix[i][j];
        }
    }
    let (lo, hi) = runs.iter().fold((f64::INFINITY, 0.0f64), |(lo, hi), r| {
        let mn = r.speed_m_s.iter().copied().fold(f64::INFINITY, f64::min);
        let mx = r.speed_m_s.iter().copied().fold(0.0, f64::max);
        (lo.min(mn), hi.max(mx))
    });
    negative_loss_check(&values, &cov, [lo, hi])?;
    Ok((
        ParasiticCalibration {
            p0_n: values[0],
            p1_n_s_per_m: values[1],
            p2_n_s2_per_m2: values[2],
            covariance: cov,
            skim_load_n: loads.iter().sum::<f64>() / loads.len().max(1) as f64,
            speed_range_m_s: [lo, hi],
            drum_radius_m: rig.drum_radius_m,
            model_version: DRUM_MODEL_VERSION.to_string(),
        },
        report,
    ))
}

/// The phases common to drum and vehicle: sample-count check, fit of the fixed terms (the
/// speed terms settle before τ is profiled), the τ profile, the conditioning check, and
/// the report.
fn fit_core(prepared: Prepared<'_>) -> Result<FitReport, CoastdownFitError> {
    let Prepared {
        setup,
        runs,
        terms,
        warnings,
    } = prepared;
    let design = Design {
        runs: &runs.data,
        grade_mass_kg: setup.grade_mass_kg(),
        exponent_steps: None,
    };
    let solved = solve(&setup, &design, terms, warnings)?;
    Ok(finish(&setup, &design, runs.noise, solved))
}

/// What the solve phases give: the final unknowns, their fit and (drum) the transient.
struct Solved {
    /// Unknowns of the final fit.
    terms: Vec<Term>,
    /// The final fit.
    fit: LsqFit,
    /// τ̂ and its profile, when the transient was fitted.
    transient: Option<FittedTransient>,
    /// Warnings so far, in the order raised.
    warnings: Vec<Warning>,
}

/// Sample-count check, fit of the fixed terms (the speed terms settle before τ is
/// profiled) and, on a drum with the transient, the τ profile.
fn solve(
    setup: &Setup<'_>,
    design: &Design<'_>,
    mut terms: Vec<Term>,
    mut warnings: Vec<Warning>,
) -> Result<Solved, CoastdownFitError> {
    identify::enough_samples(design, &terms)?;
    let mut fit = design.solve_dropping(&mut terms, 1.0, 0.0, &mut warnings)?;
    let transient = match setup {
        Setup::Drum {
            options,
            transient: true,
            ..
        } => profile::fit_transient(design, options, &mut terms, &mut fit, &mut warnings)?,
        _ => None,
    };
    Ok(Solved {
        terms,
        fit,
        transient,
        warnings,
    })
}

/// The diagnostics of a solved fit (transient shapes, conditioning, adequacy) and its
/// report.
fn finish(setup: &Setup<'_>, design: &Design<'_>, noise: SpeedNoise, solved: Solved) -> FitReport {
    let Solved {
        terms,
        fit,
        transient,
        mut warnings,
    } = solved;
    // The alternative transient shape, when the runs' thermal states can identify it.
    let transient_shapes = match (setup, &transient) {
        (Setup::Drum { options, loads, .. }, Some(t))
            if identify::two_exponentials_identifiable(design.runs, *loads) =>
        {
            shapes::compare(design, options, &terms, &fit, t, &mut warnings)
        }
        _ => None,
    };
    identify::warn_if_ill_conditioned(&fit, &mut warnings);
    let tau_d = transient
        .as_ref()
        .map_or((1.0, 0.0), |t| (t.tau_hat, t.d_hat));
    let (adequacy, adequacy_warnings) = adequacy::assess(design, &terms, &fit, tau_d, noise);
    warnings.extend(adequacy_warnings);
    let outcome = FitOutcome {
        terms,
        fit,
        transient,
        warnings,
        adequacy,
        transient_shapes,
    };
    report::assemble(setup, design.runs, noise, outcome)
}

/// The weighted residual sum of squares of a fit, with its scale and size.
#[derive(Debug, Clone, Copy)]
struct RssSummary {
    /// `RSS_w = Σ w r²`.
    rss: f64,
    /// `s² = RSS_w / (n − p)`.
    sigma2: f64,
    /// Rows.
    n: usize,
    /// Fitted linear coefficients (the τ column included when the transient is fitted).
    p: usize,
}

/// The weighted RSS (with s², n, p) of a drum fit of `runs` as they stand — their loads
/// may be J2452 effective loads (`j2452`) — with the unknowns `terms` and the load design
/// and transient choice of `setup`, without the diagnostics and report: what a profile
/// over parameters that scale the loads needs at each point.
fn drum_rss(
    setup: &Setup<'_>,
    runs: &[RunData],
    terms: &[Term],
) -> Result<RssSummary, CoastdownFitError> {
    let design = Design {
        runs,
        grade_mass_kg: None,
        exponent_steps: None,
    };
    let solved = solve(setup, &design, terms.to_vec(), Vec::new())?;
    Ok(RssSummary {
        rss: solved.fit.rss,
        sigma2: solved.fit.sigma2,
        n: solved.fit.n_observations,
        p: solved.fit.coefficients.len(),
    })
}
