//! Coast-down estimation on a drum (ISO 28580 deceleration method, DESIGN.md §4.1) and
//! for a whole vehicle (§4.2), with the standards layer of §5 and the statistics of §6.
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
//! within the run). Vehicle, `m_e = M + m_r` (3 % of M when m_r is not given):
//!
//! ```text
//! m_e dv/dt = − (f0 + f1 v + f2 v²) − M g sin φ
//! ```
//!
//! # Cumulative energy form (§4.1)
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
//! # Error model and weights
//!
//! The regressors are integrals of the measured speed, so their noise is a slow random
//! walk of size `√k σ_v Δt` — far below the noise of the left-hand side, whose error
//! `m_r v_k ε_k` (ε_k the speed noise) is independent from row to row. The weights are
//! therefore `1 / ((m_r σ_v)² (v_k² + v_floor²))` (`v_floor` = 0.5 m/s keeps rows near
//! standstill from dominating). Only their ratios matter for the estimates; the
//! covariance uses `s² = RSS_w / (n − p)`, so `s · σ_v` is the speed noise the data
//! show (reported, with `σ_v` = 1 m/s nominal when none is given). The bias
//! `E[(v + ε)²] − v² = σ_v²` is a constant absorbed by E_r.
//!
//! # τ (§4.1)
//!
//! τ enters one column. It is profiled on a log grid between `tau_min_s` and
//! `tau_max_s` (RSS of the linear fit at each τ, computed by projecting that column on
//! the fixed design, [`ProjectionBasis`]), refined by golden section in ln τ. Its 95 %
//! profile interval is `{τ : RSS(τ) − RSS(τ̂) ≤ s² t²_{0.975, n−p}}` (the F-test with one
//! numerator degree of freedom). The reported covariance adds the Gauss–Newton column
//! `D̂ ∂X_D/∂τ` at τ̂, so the standard errors of D and the others include τ's
//! uncertainty (a linearisation; when that column is rank deficient the standard
//! errors are conditional on τ̂ and the report says so).
//!
//! # Identifiability (§4.1)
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
//! The design (weighted, columns scaled) is then rank-checked by [`weighted_lsq`]; any
//! further dependent column is dropped with a warning naming it. A parameter that is
//! not identified is absent from the report, never a number.
//!
//! # Outputs
//!
//! Parameters `a`, `b`, `c`, `d`, `tau_s`, `p0`, `p1`, `p2` (drum, separated), `f0`,
//! `f1`, `f2` (drum total force at one load, or vehicle road load), `grade_sin`
//! (vehicle). Total force curves with a 95 % band by the delta method
//! `se(F) = √(gᵀ Σ g)`, `g = ∂F/∂θ`; Cr(v) = A + B v + C v² (steady state); the ISO
//! single-point value at the reference speed with the §5 temperature and 2.0 m-drum
//! corrections and the indicative label class.
//!
//! With a parasitic calibration taken from a skim run at load `z` (the same tyre, or
//! `z = 0` for a tyre-lifted run), the skim force is `S(v) = z Cr(v) + P(v)`, so the
//! single-load fit gives `Cr(v) = (F(v) − S(v)) / (Z − z)` exactly when the skim tyre is
//! the test tyre; the calibration's covariance is added:
//! `Σ_abc = (Σ_f + Σ_S) / (Z − z)²`.

use faer::Mat;
use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::estimate::lsq::{
    LsqError, LsqFit, LsqOptions, ProjectionBasis, correlation_from_covariance, student_t_quantile,
    weighted_lsq,
};
use crate::estimate::pendulum::GRAVITY_M_S2;
use crate::estimate::report::{
    Diagnostics, FitReport, ModelDetails, NamedMatrix, Parameter, Warning,
};
use crate::estimate::standards::{
    LabelClass, TyreClass, correct_to_25c, cr_n_per_kn_rounded, drum_to_drum, label_class,
    reference_speed_kmh,
};

/// Model name of drum fits.
pub const DRUM_MODEL_NAME: &str = "drum_coastdown";
/// Model name of vehicle fits.
pub const VEHICLE_MODEL_NAME: &str = "vehicle_coastdown";
/// Version of the drum estimator; stored with every fit.
pub const DRUM_MODEL_VERSION: &str = "drum-coastdown-energy/1";
/// Version of the vehicle estimator; stored with every fit.
pub const VEHICLE_MODEL_VERSION: &str = "vehicle-coastdown-energy/1";
/// Default equivalent rotating mass of a vehicle as a fraction of its mass (§2).
pub const DEFAULT_ROTATING_MASS_FRACTION: f64 = 0.03;
/// Speed floor in the weights, m/s.
const WEIGHT_FLOOR_M_S: f64 = 0.5;
/// Relative spread of loads below which runs count as one load.
const DISTINCT_LOAD_RATIO: f64 = 1.05;
/// Condition number of the scaled design above which a warning is raised.
const ILL_CONDITIONED: f64 = 1e8;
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

/// Options of a drum fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default)]
pub struct DrumOptions {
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
    /// A stored parasitic calibration of the rig.
    pub parasitic_calibration: Option<ParasiticCalibration>,
    /// Tyre class and load index for the ISO value and label class.
    pub tyre: Option<TyreInfo>,
    /// Ambient temperature during the test, °C (temperature correction to 25 °C).
    pub ambient_c: Option<f64>,
}

impl Default for DrumOptions {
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
            parasitic_calibration: None,
            tyre: None,
            ambient_c: None,
        }
    }
}

/// Options of a vehicle fit.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default)]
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
    fn one(code: &str, message: impl Into<String>) -> Self {
        Self {
            reasons: vec![Warning::new(code, message)],
        }
    }
}

/// Per-run summary in the report.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct RunSummary {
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

/// ISO 28580 single-point value (§4.1, §5); *indicative*.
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

/// The τ profile (§4.1).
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
    pub runs: Vec<RunSummary>,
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
}

// ---------------------------------------------------------------------------------
// Internal design.

/// One unknown of the linear design.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Term {
    Energy(usize),
    A,
    B,
    C,
    D,
    P0,
    P1,
    P2,
    F0,
    F1,
    F2,
    Grade,
    TauStep,
}

impl Term {
    fn name(self) -> String {
        match self {
            Term::Energy(r) => format!("e_run{r}_j"),
            Term::A => "a".into(),
            Term::B => "b".into(),
            Term::C => "c".into(),
            Term::D => "d".into(),
            Term::P0 => "p0".into(),
            Term::P1 => "p1".into(),
            Term::P2 => "p2".into(),
            Term::F0 => "f0".into(),
            Term::F1 => "f1".into(),
            Term::F2 => "f2".into(),
            Term::Grade => "grade_sin".into(),
            Term::TauStep => "tau_s".into(),
        }
    }

    fn unit(self) -> &'static str {
        match self {
            Term::Energy(_) => "J",
            Term::A | Term::D | Term::Grade => "1",
            Term::B => "s/m",
            Term::C => "s2/m2",
            Term::P0 | Term::F0 => "N",
            Term::P1 | Term::F1 => "N s/m",
            Term::P2 | Term::F2 => "N s2/m2",
            Term::TauStep => "s",
        }
    }

    fn from_name(name: &str) -> Option<Self> {
        [
            Term::A,
            Term::B,
            Term::C,
            Term::D,
            Term::P0,
            Term::P1,
            Term::P2,
            Term::F0,
            Term::F1,
            Term::F2,
            Term::Grade,
            Term::TauStep,
        ]
        .into_iter()
        .find(|t| t.name() == name)
    }

    /// Warning raised when the rank check drops this term.
    fn drop_warning(self) -> Warning {
        match self {
            Term::D | Term::TauStep => Warning::new(
                "transient_unidentifiable",
                "the transient cannot be separated from speed dependence with these runs: add \
                 a run at a different time since warm-up",
            ),
            Term::P0 | Term::P1 | Term::P2 => Warning::new(
                "tyre_parasitic_inseparable",
                format!(
                    "the parasitic term {} cannot be separated from the tyre's with these loads: \
                     add a skim run at low load",
                    self.name()
                ),
            ),
            Term::Grade => Warning::new(
                "grade_unidentifiable",
                "the road grade cannot be separated from f0: add runs in the opposite direction",
            ),
            _ => Warning::new(
                "speed_term_unidentifiable",
                format!(
                    "the term {} cannot be separated from the other speed terms in this speed \
                     range and was dropped: cover a wider speed range",
                    self.name()
                ),
            ),
        }
    }
}

/// A run with its integrals from the run's start.
struct RunData {
    load_n: f64,
    mass_kg: f64,
    t_warm: Option<f64>,
    direction: Option<String>,
    /// Time within the run, s.
    t: Vec<f64>,
    v: Vec<f64>,
    s: Vec<f64>,
    i2: Vec<f64>,
    i3: Vec<f64>,
    /// Left-hand side `½ m v² (+ M g sin φ s)`.
    y: Vec<f64>,
    w: Vec<f64>,
    direction_sign: f64,
}

impl RunData {
    fn n(&self) -> usize {
        self.v.len()
    }

    fn duration_s(&self) -> f64 {
        self.t.last().copied().unwrap_or(0.0)
    }

    fn mid_time_since_warmup_s(&self) -> Option<f64> {
        self.t_warm.map(|t| t + 0.5 * self.duration_s())
    }

    /// `Z ∫ e^(−t/τ) v dt` and `Z ∫ (t/τ²) e^(−t/τ) v dt` (trapezoid, from the start).
    /// `e^(−t_k/τ)` is updated by the factor `e^(−Δt/τ)`, recomputed only when the
    /// sample interval changes (one `exp` per run for uniform sampling).
    fn transient(&self, tau: f64) -> (Vec<f64>, Vec<f64>) {
        let t0 = self.t_warm.unwrap_or(0.0);
        let n = self.n();
        let mut col = vec![0.0; n];
        let mut dcol = vec![0.0; n];
        let mut decay = (-t0 / tau).exp();
        let mut last_dt = f64::NAN;
        let mut factor = 1.0;
        let inv_tau2 = 1.0 / (tau * tau);
        let mut prev = (decay * self.v[0], decay * self.v[0] * t0 * inv_tau2);
        for k in 1..n {
            let dt = self.t[k] - self.t[k - 1];
            if dt.to_bits() != last_dt.to_bits() {
                factor = (-dt / tau).exp();
                last_dt = dt;
            }
            decay *= factor;
            let ta = t0 + self.t[k];
            let e = decay * self.v[k];
            let cur = (e, e * ta * inv_tau2);
            col[k] = col[k - 1] + 0.5 * dt * (prev.0 + cur.0);
            dcol[k] = dcol[k - 1] + 0.5 * dt * (prev.1 + cur.1);
            prev = cur;
        }
        for k in 0..n {
            col[k] *= self.load_n;
            dcol[k] *= self.load_n;
        }
        (col, dcol)
    }
}

#[allow(clippy::too_many_arguments)]
fn prepare_run(
    index: usize,
    run: &CoastdownRun<'_>,
    mass_kg: f64,
    grade_force_n: f64,
    load_n: f64,
    sigma_v: f64,
    direction_sign: f64,
    reasons: &mut Vec<Warning>,
) -> Option<RunData> {
    let n = run.speed_m_s.len();
    if run.time_s.len() != n {
        reasons.push(Warning::new(
            "invalid_run",
            format!("run {index}: {} times for {n} speeds", run.time_s.len()),
        ));
        return None;
    }
    if n < MIN_SAMPLES_PER_RUN {
        reasons.push(Warning::new(
            "run_too_short",
            format!("run {index} has {n} samples; at least {MIN_SAMPLES_PER_RUN} are needed"),
        ));
        return None;
    }
    let finite = run
        .time_s
        .iter()
        .chain(run.speed_m_s)
        .all(|v| v.is_finite());
    let sorted = run.time_s.windows(2).all(|p| p[1] > p[0]);
    if !finite || !sorted {
        reasons.push(Warning::new(
            "invalid_run",
            format!("run {index}: times must be increasing and all values finite"),
        ));
        return None;
    }
    let (v0, v1) = (run.speed_m_s[0], run.speed_m_s[n - 1]);
    if v1 >= v0 {
        reasons.push(Warning::new(
            "no_deceleration",
            format!(
                "run {index}: the speed does not fall ({v0:.3} → {v1:.3} m/s): this is not a \
                 coast-down"
            ),
        ));
        return None;
    }
    let t: Vec<f64> = run.time_s.iter().map(|&x| x - run.time_s[0]).collect();
    let v = run.speed_m_s.to_vec();
    let (mut s, mut i2, mut i3) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    for k in 1..n {
        let h = 0.5 * (t[k] - t[k - 1]);
        let (a, b) = (v[k - 1], v[k]);
        s[k] = s[k - 1] + h * (a + b);
        i2[k] = i2[k - 1] + h * (a * a + b * b);
        i3[k] = i3[k - 1] + h * (a * a * a + b * b * b);
    }
    let y: Vec<f64> = (0..n)
        .map(|k| 0.5 * mass_kg * v[k] * v[k] + grade_force_n * s[k])
        .collect();
    let w: Vec<f64> = v
        .iter()
        .map(|&vk| 1.0 / ((mass_kg * sigma_v).powi(2) * (vk * vk + WEIGHT_FLOOR_M_S.powi(2))))
        .collect();
    Some(RunData {
        load_n,
        mass_kg,
        t_warm: run.t_since_warmup_s,
        direction: run.direction.clone(),
        t,
        v,
        s,
        i2,
        i3,
        y,
        w,
        direction_sign,
    })
}

/// The stacked problem: runs, the unknowns and (when fitted) τ.
struct Design<'a> {
    runs: &'a [RunData],
    grade_mass_kg: f64,
}

impl Design<'_> {
    fn n(&self) -> usize {
        self.runs.iter().map(RunData::n).sum()
    }

    fn y(&self) -> Vec<f64> {
        self.runs.iter().flat_map(|r| r.y.iter().copied()).collect()
    }

    fn w(&self) -> Vec<f64> {
        self.runs.iter().flat_map(|r| r.w.iter().copied()).collect()
    }

    /// Column of `term` (the design carries `−X_j` so that β_j are the physical,
    /// positive coefficients). `tau` is needed for D and the τ step; `d_hat` for the
    /// τ step.
    fn column(&self, term: Term, tau: f64, d_hat: f64) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.n());
        for (r, run) in self.runs.iter().enumerate() {
            match term {
                Term::Energy(q) => {
                    out.extend(std::iter::repeat_n(if q == r { 1.0 } else { 0.0 }, run.n()))
                }
                Term::A => out.extend(run.s.iter().map(|x| -run.load_n * x)),
                Term::B => out.extend(run.i2.iter().map(|x| -run.load_n * x)),
                Term::C => out.extend(run.i3.iter().map(|x| -run.load_n * x)),
                Term::P0 | Term::F0 => out.extend(run.s.iter().map(|x| -x)),
                Term::P1 | Term::F1 => out.extend(run.i2.iter().map(|x| -x)),
                Term::P2 | Term::F2 => out.extend(run.i3.iter().map(|x| -x)),
                Term::Grade => {
                    let k = self.grade_mass_kg * GRAVITY_M_S2 * run.direction_sign;
                    out.extend(run.s.iter().map(|x| -k * x));
                }
                Term::D => {
                    if run.t_warm.is_some() {
                        out.extend(run.transient(tau).0.iter().map(|x| -x));
                    } else {
                        out.extend(std::iter::repeat_n(0.0, run.n()));
                    }
                }
                Term::TauStep => {
                    if run.t_warm.is_some() {
                        out.extend(run.transient(tau).1.iter().map(|x| -d_hat * x));
                    } else {
                        out.extend(std::iter::repeat_n(0.0, run.n()));
                    }
                }
            }
        }
        out
    }

    fn matrix(&self, terms: &[Term], tau: f64, d_hat: f64) -> Mat<f64> {
        let cols: Vec<Vec<f64>> = terms.iter().map(|&t| self.column(t, tau, d_hat)).collect();
        Mat::from_fn(self.n(), terms.len(), |i, j| cols[j][i])
    }

    fn solve(&self, terms: &[Term], tau: f64, d_hat: f64) -> Result<LsqFit, LsqError> {
        let x = self.matrix(terms, tau, d_hat);
        let names: Vec<String> = terms.iter().map(|t| t.name()).collect();
        weighted_lsq(
            x.as_ref(),
            &self.y(),
            Some(&self.w()),
            &names,
            &LsqOptions::default(),
        )
    }

    /// Solves, dropping dependent columns (never an energy unknown) with a warning each.
    fn solve_dropping(
        &self,
        terms: &mut Vec<Term>,
        tau: f64,
        d_hat: f64,
        warnings: &mut Vec<Warning>,
    ) -> Result<LsqFit, CoastdownFitError> {
        for _ in 0..terms.len() {
            match self.solve(terms, tau, d_hat) {
                Ok(fit) => return Ok(fit),
                Err(LsqError::RankDeficient {
                    dependent_indices, ..
                }) => {
                    let named: Vec<Term> = dependent_indices
                        .iter()
                        .filter_map(|&j| terms.get(j).copied())
                        .filter(|t| !matches!(t, Term::Energy(_)))
                        .collect();
                    // When the QR blames an energy unknown, drop the highest-order
                    // optional term instead.
                    let to_drop = if named.is_empty() {
                        DROP_ORDER.iter().copied().find(|t| terms.contains(t))
                    } else {
                        named.first().copied()
                    };
                    let Some(t) = to_drop else {
                        return Err(CoastdownFitError::one(
                            "fit_failed",
                            "the design is rank deficient in its per-run energies: check that \
                             every run really is a coast-down",
                        ));
                    };
                    terms.retain(|&x| x != t);
                    let w = t.drop_warning();
                    if !warnings.contains(&w) {
                        warnings.push(w);
                    }
                }
                Err(e) => {
                    return Err(CoastdownFitError::one(
                        "fit_failed",
                        format!("the least-squares fit could not be made: {e}"),
                    ));
                }
            }
        }
        Err(CoastdownFitError::one(
            "fit_failed",
            "no identifiable term is left",
        ))
    }
}

/// Order in which optional terms are dropped when the rank check cannot say which.
const DROP_ORDER: [Term; 10] = [
    Term::TauStep,
    Term::D,
    Term::Grade,
    Term::C,
    Term::P2,
    Term::F2,
    Term::B,
    Term::P1,
    Term::F1,
    Term::P0,
];

/// Numerical rank of a small matrix after scaling its columns to unit norm.
fn structural_rank(rows: &[Vec<f64>]) -> usize {
    let n = rows.len();
    let p = rows.first().map_or(0, Vec::len);
    if n == 0 || p == 0 {
        return 0;
    }
    let mut m = Mat::from_fn(n, p, |i, j| rows[i][j]);
    for j in 0..p {
        let norm = m.col(j).norm_l2();
        if norm > 0.0 {
            for i in 0..n {
                m[(i, j)] /= norm;
            }
        }
    }
    match m.as_ref().singular_values() {
        Ok(sv) => {
            let max = sv.iter().copied().fold(0.0, f64::max);
            sv.iter().filter(|&&s| s > 1e-6 * max && s > 0.0).count()
        }
        Err(_) => 0,
    }
}

/// Result of the τ profile.
struct ProfileOutcome {
    tau_hat: f64,
    /// D̂ at τ̂ (the coefficient of the transient column).
    d_hat: f64,
    profile: TauProfile,
}

/// Profiles τ (see the module docs). `fixed` are the terms other than D.
fn profile_tau(
    design: &Design<'_>,
    fixed: &[Term],
    options: &DrumOptions,
) -> Result<Option<ProfileOutcome>, LsqError> {
    let x0 = design.matrix(fixed, 1.0, 0.0);
    let y = design.y();
    let w = design.w();
    let basis = ProjectionBasis::new(x0.as_ref(), &y, Some(&w))?;
    let rss0 = basis.rss();
    let rss_at = |tau: f64| {
        basis
            .rss_with_column(&design.column(Term::D, tau, 0.0))
            .unwrap_or(rss0)
    };
    let (lo, hi) = (options.tau_min_s.ln(), options.tau_max_s.ln());
    let m = options.tau_grid_points.max(5);
    let grid: Vec<f64> = (0..m)
        .map(|i| (lo + (hi - lo) * i as f64 / (m - 1) as f64).exp())
        .collect();
    let rss: Vec<f64> = grid.iter().map(|&t| rss_at(t)).collect();
    let (i_min, _) =
        rss.iter().enumerate().fold(
            (0, f64::INFINITY),
            |acc, (i, &r)| if r < acc.1 { (i, r) } else { acc },
        );
    // Golden section in ln τ on the bracket around the grid minimum.
    let (mut a, mut b) = (
        grid[i_min.saturating_sub(1)].ln(),
        grid[(i_min + 1).min(m - 1)].ln(),
    );
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (rss_at(c.exp()), rss_at(d.exp()));
    while b - a > 1e-4 {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = rss_at(c.exp());
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = rss_at(d.exp());
        }
    }
    let tau_hat = (0.5 * (a + b)).exp();
    let rss_min = rss_at(tau_hat).min(rss[i_min]);
    let dof = design.n().saturating_sub(fixed.len() + 2).max(1);
    let t = student_t_quantile(0.95, dof);
    let delta = rss_min / dof as f64 * t * t;
    // Interval ends by bisection in ln τ between τ̂ and the first grid point beyond.
    let crossing = |from: f64, to: f64| {
        let (mut inside, mut outside) = (from.ln(), to.ln());
        for _ in 0..20 {
            let mid = 0.5 * (inside + outside);
            if rss_at(mid.exp()) - rss_min <= delta {
                inside = mid;
            } else {
                outside = mid;
            }
        }
        (0.5 * (inside + outside)).exp()
    };
    let below = grid
        .iter()
        .zip(&rss)
        .rev()
        .find(|(g, r)| **g < tau_hat && **r - rss_min > delta);
    let above = grid
        .iter()
        .zip(&rss)
        .find(|(g, r)| **g > tau_hat && **r - rss_min > delta);
    let (lo_end, open_below) = match below {
        Some((&g, _)) => (crossing(tau_hat, g), false),
        None => (grid[0], true),
    };
    let (hi_end, open_above) = match above {
        Some((&g, _)) => (crossing(tau_hat, g), false),
        None => (grid[m - 1], true),
    };
    if open_below && open_above {
        return Ok(None);
    }
    let d_hat = basis
        .fit_column(&design.column(Term::D, tau_hat, 0.0))
        .map_or(0.0, |(_, d)| d);
    Ok(Some(ProfileOutcome {
        tau_hat,
        d_hat,
        profile: TauProfile {
            tau_s: grid,
            rss,
            tau_hat_s: tau_hat,
            rss_min,
            delta_rss_95: delta,
            interval_s: [lo_end, hi_end],
            open_below,
            open_above,
            std_errors_conditional_on_tau: false,
        },
    }))
}

/// Named estimates with covariance, extended by derived quantities.
struct Estimates {
    names: Vec<String>,
    values: Vec<f64>,
    cov: Vec<Vec<f64>>,
    ci: Vec<Option<[f64; 2]>>,
}

impl Estimates {
    fn from_fit(fit: &LsqFit) -> Self {
        Self {
            names: fit.names.clone(),
            values: fit.coefficients.clone(),
            cov: fit.covariance.clone(),
            ci: vec![None; fit.names.len()],
        }
    }

    fn index(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }

    fn value(&self, name: &str) -> Option<f64> {
        self.index(name).map(|i| self.values[i])
    }

    /// Appends `θ = g·β + k` with extra independent variance `extra_var` and cross
    /// covariance `extra_cross` with previously derived entries (by index).
    fn derive(
        &mut self,
        name: &str,
        gradient: &[(usize, f64)],
        constant: f64,
        extra: DerivedExtra,
    ) {
        let p = self.names.len();
        let value = gradient
            .iter()
            .map(|&(j, g)| g * self.values[j])
            .sum::<f64>()
            + constant;
        let mut cross: Vec<f64> = (0..p)
            .map(|i| gradient.iter().map(|&(j, g)| g * self.cov[j][i]).sum())
            .collect();
        let var = gradient.iter().map(|&(j, g)| g * cross[j]).sum::<f64>() + extra.variance;
        for &(i, c) in &extra.cross {
            if let Some(x) = cross.get_mut(i) {
                *x += c;
            }
        }
        for (row, c) in self.cov.iter_mut().zip(&cross) {
            row.push(*c);
        }
        cross.push(var);
        self.cov.push(cross);
        self.names.push(name.to_string());
        self.values.push(value);
        self.ci.push(None);
    }

    fn se(&self, i: usize) -> f64 {
        self.cov[i][i].max(0.0).sqrt()
    }

    fn sub(&self, names: &[&str]) -> (Vec<String>, Vec<f64>, Vec<Vec<f64>>) {
        let idx: Vec<usize> = names.iter().filter_map(|n| self.index(n)).collect();
        (
            idx.iter().map(|&i| self.names[i].clone()).collect(),
            idx.iter().map(|&i| self.values[i]).collect(),
            idx.iter()
                .map(|&i| idx.iter().map(|&j| self.cov[i][j]).collect())
                .collect(),
        )
    }
}

/// Extra covariance of a derived quantity from inputs outside the fit (a calibration).
#[derive(Default)]
struct DerivedExtra {
    variance: f64,
    cross: Vec<(usize, f64)>,
}

impl ForceModel {
    fn value(&self, name: &str) -> Option<(usize, f64)> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| (i, self.values[i]))
    }

    /// `value` with the delta-method band of gradient `g` (pairs of index and ∂/∂θ_i).
    fn band(&self, speed_m_s: f64, value: f64, gradient: &[(usize, f64)]) -> BandPoint {
        let var: f64 = gradient
            .iter()
            .map(|&(i, gi)| {
                gradient
                    .iter()
                    .map(|&(j, gj)| gi * gj * self.covariance[i][j])
                    .sum::<f64>()
            })
            .sum();
        let se = var.max(0.0).sqrt();
        let h = self.t_quantile * se;
        BandPoint {
            speed_m_s,
            value,
            std_error: se,
            ci95: [value - h, value + h],
        }
    }

    /// `Σ g_i θ_i` for the linear entries of a gradient.
    fn linear(&self, gradient: &[(usize, f64)]) -> f64 {
        gradient.iter().map(|&(i, g)| g * self.values[i]).sum()
    }

    /// Total resisting force at speed `v` for a run at `load_n` (drum) and, when the
    /// transient was fitted, at time since warm-up `t_since_warmup_s` (omitted: steady
    /// state), with its standard error and 95 % band (delta method).
    pub fn total_force(&self, v: f64, load_n: f64, t_since_warmup_s: Option<f64>) -> BandPoint {
        let mut g: Vec<(usize, f64)> = Vec::new();
        let mut poly = |names: [&str; 3], scale: f64| {
            for (name, x) in names.into_iter().zip([1.0, v, v * v]) {
                if let Some((i, _)) = self.value(name) {
                    g.push((i, scale * x));
                }
            }
        };
        if self.total_is_combined {
            poly(["f0", "f1", "f2"], 1.0);
        } else {
            poly(["a", "b", "c"], load_n);
            poly(["p0", "p1", "p2"], 1.0);
        }
        let mut value = self.linear(&g);
        if let (Some(t), Some((id, d)), Some((it, tau))) =
            (t_since_warmup_s, self.value("d"), self.value("tau_s"))
        {
            let e = (-t / tau).exp();
            value += load_n * d * e;
            g.push((id, load_n * e));
            // ∂(Z d e^(−t/τ))/∂τ = Z d t e^(−t/τ) / τ² (variance only: τ is nonlinear).
            g.push((it, load_n * d * t * e / (tau * tau)));
        }
        self.band(v, value, &g)
    }

    /// Steady-state Cr(v) = A + B v + C v² with its band; `None` when the tyre terms are
    /// not identified (one load without calibration: use [`ForceModel::total_force`] / Z).
    pub fn cr(&self, v: f64) -> Option<BandPoint> {
        let (ia, _) = self.value("a")?;
        let mut g = vec![(ia, 1.0)];
        if let Some((i, _)) = self.value("b") {
            g.push((i, v));
        }
        if let Some((i, _)) = self.value("c") {
            g.push((i, v * v));
        }
        Some(self.band(v, self.linear(&g), &g))
    }
}

/// Total resisting force ± 95 % band over `speeds_m_s`, for plotting (§4.1, §4.2).
pub fn force_band(
    model: &ForceModel,
    speeds_m_s: &[f64],
    load_n: f64,
    t_since_warmup_s: Option<f64>,
) -> Vec<BandPoint> {
    speeds_m_s
        .iter()
        .map(|&v| model.total_force(v, load_n, t_since_warmup_s))
        .collect()
}

/// Steady-state Cr(v) ± 95 % band over `speeds_m_s`; apparent `F_total / Z` (flag it)
/// when the tyre terms are not identified.
pub fn cr_band(model: &ForceModel, speeds_m_s: &[f64], load_n: f64) -> Vec<BandPoint> {
    speeds_m_s
        .iter()
        .map(|&v| {
            model.cr(v).unwrap_or_else(|| {
                let f = model.total_force(v, load_n, None);
                let z = if load_n > 0.0 { load_n } else { f64::NAN };
                BandPoint {
                    speed_m_s: v,
                    value: f.value / z,
                    std_error: f.std_error / z,
                    ci95: [f.ci95[0] / z, f.ci95[1] / z],
                }
            })
        })
        .collect()
}

/// A speed grid in 5 km/h steps covering `[lo, hi]` m/s (ends included).
fn speed_grid(lo: f64, hi: f64) -> Vec<f64> {
    let step = 5.0 / 3.6;
    let mut out = vec![lo];
    let mut v = (lo / step).floor() * step + step;
    while v < hi - 1e-9 {
        if v > lo + 1e-9 {
            out.push(v);
        }
        v += step;
    }
    out.push(hi);
    out
}

/// ISO single-point value at the reference speed (§4.1, §5).
#[allow(clippy::too_many_arguments)]
fn iso_value(
    model: &ForceModel,
    options: &DrumOptions,
    rig: &DrumRig,
    tyre: TyreInfo,
    load_n: f64,
    speed_range_m_s: [f64; 2],
    parasitic_subtracted: bool,
    warnings: &mut Vec<Warning>,
) -> Option<IsoValue> {
    let v_ref_kmh = reference_speed_kmh(tyre.class, tyre.load_index);
    let v_ref = v_ref_kmh / 3.6;
    let point = cr_band(model, &[v_ref], load_n).first().copied()?;
    let within = v_ref >= speed_range_m_s[0] - 1e-6 && v_ref <= speed_range_m_s[1] + 1e-6;
    if !within {
        warnings.push(Warning::new(
            "iso_speed_outside_range",
            format!(
                "the ISO reference speed {v_ref_kmh:.0} km/h is outside the measured range \
                 ({:.1}–{:.1} km/h): the ISO value is extrapolated",
                speed_range_m_s[0] * 3.6,
                speed_range_m_s[1] * 3.6
            ),
        ));
    }
    let mut factor = 1.0;
    let mut temperature_corrected = false;
    if let Some(t) = options.ambient_c {
        match correct_to_25c(1.0, tyre.class, tyre.load_index, t) {
            Ok(f) => {
                factor *= f;
                temperature_corrected = true;
            }
            Err(e) => warnings.push(Warning::new("temperature_not_corrected", e.to_string())),
        }
    }
    match drum_to_drum(1.0, rig.drum_radius_m, 1.0, rig.tyre_rolling_radius_m) {
        Ok(f) => factor *= f,
        Err(e) => warnings.push(Warning::new("drum_not_corrected", e.to_string())),
    }
    let cr = point.value * factor;
    let rounded = cr_n_per_kn_rounded(cr);
    Some(IsoValue {
        reference_speed_kmh: v_ref_kmh,
        within_measured_range: within,
        cr_measured: point.value,
        cr_measured_std_error: point.std_error,
        ambient_c: options.ambient_c,
        temperature_corrected,
        cr,
        cr_std_error: point.std_error * factor,
        cr_n_per_kn: rounded,
        label_class: label_class(tyre.class, rounded),
        parasitic_subtracted,
    })
}

/// What the fit core needs to know about the rig and options.
struct Setup<'a> {
    model_name: &'static str,
    model_version: &'static str,
    rig_kind: &'static str,
    terms: Vec<Term>,
    transient: bool,
    drum_options: Option<&'a DrumOptions>,
    drum_rig: Option<&'a DrumRig>,
    vehicle_mass_kg: f64,
    sigma_v: f64,
    sigma_given: bool,
    warnings: Vec<Warning>,
    separated: bool,
    combined_load_n: f64,
}

fn invalid_positive(name: &str, v: f64, reasons: &mut Vec<Warning>) {
    if !(v.is_finite() && v > 0.0) {
        reasons.push(Warning::new(
            "invalid_rig",
            format!("{name} must be a positive number, got {v}"),
        ));
    }
}

fn noise_sigma(given: Option<f64>, reasons: &mut Vec<Warning>) -> (f64, bool) {
    match given {
        Some(s) if s.is_finite() && s > 0.0 => (s, true),
        Some(s) => {
            reasons.push(Warning::new(
                "invalid_options",
                format!("speed_noise_m_s must be positive, got {s}"),
            ));
            (1.0, false)
        }
        None => (1.0, false),
    }
}

/// Fits a drum coast-down model to one or more runs (DESIGN.md §4.1): the multi-run
/// joint fit, and with one run and default options the single-trace default fit.
pub fn fit_drum(
    runs: &[CoastdownRun<'_>],
    rig: &DrumRig,
    options: &DrumOptions,
) -> Result<FitReport, CoastdownFitError> {
    let mut reasons = Vec::new();
    invalid_positive("drum_radius_m", rig.drum_radius_m, &mut reasons);
    invalid_positive("drum_inertia_kg_m2", rig.drum_inertia_kg_m2, &mut reasons);
    let tau_ok = options.tau_min_s.is_finite()
        && options.tau_min_s > 0.0
        && options.tau_max_s.is_finite()
        && options.tau_max_s > options.tau_min_s;
    if options.transient && !tau_ok {
        reasons.push(Warning::new(
            "invalid_options",
            "tau_min_s and tau_max_s must be positive with tau_min_s < tau_max_s",
        ));
    }
    let (sigma_v, sigma_given) = noise_sigma(options.speed_noise_m_s, &mut reasons);
    if runs.is_empty() {
        reasons.push(Warning::new(
            "no_runs",
            "at least one coast-down run is needed",
        ));
    }
    let mut data = Vec::with_capacity(runs.len());
    for (i, run) in runs.iter().enumerate() {
        let i_t = run.tyre_inertia_kg_m2.unwrap_or(rig.tyre_inertia_kg_m2);
        let r_r = run
            .tyre_rolling_radius_m
            .unwrap_or(rig.tyre_rolling_radius_m);
        if !(i_t.is_finite() && i_t >= 0.0) {
            reasons.push(Warning::new(
                "invalid_run",
                format!("run {i}: tyre inertia must be ≥ 0, got {i_t}"),
            ));
            continue;
        }
        if !(r_r.is_finite() && r_r > 0.0) {
            reasons.push(Warning::new(
                "invalid_run",
                format!("run {i}: tyre rolling radius must be positive, got {r_r}"),
            ));
            continue;
        }
        if !(run.load_n.is_finite() && run.load_n >= 0.0) {
            reasons.push(Warning::new(
                "invalid_run",
                format!("run {i}: load must be ≥ 0 N, got {}", run.load_n),
            ));
            continue;
        }
        if run.t_since_warmup_s.is_some_and(|t| !t.is_finite()) {
            reasons.push(Warning::new(
                "invalid_run",
                format!("run {i}: t_since_warmup_s must be finite"),
            ));
            continue;
        }
        let m_eq = rig.drum_inertia_kg_m2 / rig.drum_radius_m.powi(2) + i_t / (r_r * r_r);
        if let Some(d) = prepare_run(i, run, m_eq, 0.0, run.load_n, sigma_v, 1.0, &mut reasons) {
            data.push(d);
        }
    }
    if !reasons.is_empty() {
        return Err(CoastdownFitError { reasons });
    }

    let mut warnings = Vec::new();
    let loads: Vec<f64> = data.iter().map(|r| r.load_n).collect();
    let max_load = loads.iter().copied().fold(0.0, f64::max);
    let min_load = loads.iter().copied().fold(f64::INFINITY, f64::min);
    let separated = options.parasitic && max_load > DISTINCT_LOAD_RATIO * min_load;
    let combined = options.parasitic && !separated;
    if max_load <= 0.0 && !combined {
        return Err(CoastdownFitError::one(
            "no_load",
            "every run has zero load: only a parasitic calibration can be fitted",
        ));
    }
    let mut terms: Vec<Term> = (0..data.len()).map(Term::Energy).collect();
    if combined {
        terms.extend([Term::F0, Term::F1, Term::F2]);
        if options.parasitic_calibration.is_none() {
            warnings.push(Warning::new(
                "tyre_parasitic_inseparable",
                "tyre and parasitic losses are not separable at a single load: add a skim run \
                 at low load (or store a parasitic calibration on the rig); f0, f1, f2 are the \
                 total force and the apparent Cr(v) includes the parasitic loss",
            ));
            warnings.push(Warning::new(
                "parasitic_not_subtracted",
                "the apparent Cr(v) = F(v) / Z includes the rig's parasitic losses and overstates \
                 the tyre's rolling resistance",
            ));
        }
    } else {
        terms.push(Term::A);
        if options.fit_b {
            terms.push(Term::B);
        }
        if options.fit_c {
            terms.push(Term::C);
        }
        if separated {
            terms.extend([Term::P0, Term::P1, Term::P2]);
        } else {
            warnings.push(Warning::new(
                "parasitic_not_modelled",
                "the parasitic loss is not modelled (option parasitic = false): the whole force \
                 is attributed to the tyre",
            ));
        }
        if separated && options.parasitic_calibration.is_some() {
            warnings.push(Warning::new(
                "calibration_not_used",
                "the runs separate tyre and parasitic losses themselves: the stored parasitic \
                 calibration was not subtracted",
            ));
        }
    }
    let mut transient = false;
    if options.transient {
        if data.iter().any(|r| r.t_warm.is_none()) {
            warnings.push(Warning::new(
                "transient_unidentifiable",
                "the transient needs the time since warm-up start of every run \
                 (t_since_warmup_s): it was not fitted",
            ));
        } else {
            // Structural rule of the module docs: constant-force unknowns per run.
            let rows: Vec<Vec<f64>> = data
                .iter()
                .map(|r| {
                    let t_mid = r.mid_time_since_warmup_s().unwrap_or(0.0);
                    let mut row = Vec::new();
                    if !combined {
                        row.push(r.load_n);
                    }
                    if separated || combined {
                        row.push(1.0);
                    }
                    row.push(r.load_n * t_mid);
                    row
                })
                .collect();
            let p = rows.first().map_or(0, Vec::len);
            if structural_rank(&rows) < p {
                let message = if data.len() == 1 {
                    "the transient cannot be separated from speed dependence in one coast-down: \
                     add a run at a different time since warm-up"
                        .to_string()
                } else {
                    "the transient cannot be separated from the steady and parasitic losses with \
                     these runs (their times since warm-up and loads do not differ enough): add \
                     a run at a different time since warm-up"
                        .to_string()
                };
                warnings.push(Warning::new("transient_unidentifiable", message));
            } else {
                transient = true;
            }
        }
    }
    let setup = Setup {
        model_name: DRUM_MODEL_NAME,
        model_version: DRUM_MODEL_VERSION,
        rig_kind: "drum",
        terms,
        transient,
        drum_options: Some(options),
        drum_rig: Some(rig),
        vehicle_mass_kg: 0.0,
        sigma_v,
        sigma_given,
        warnings,
        separated,
        combined_load_n: if combined {
            loads.iter().sum::<f64>() / loads.len() as f64
        } else {
            0.0
        },
    };
    fit_core(&data, setup)
}

/// Fits a vehicle coast-down (DESIGN.md §4.2) to one or more runs, ideally in both
/// directions.
pub fn fit_vehicle(
    runs: &[CoastdownRun<'_>],
    rig: &VehicleRig,
    options: &VehicleOptions,
) -> Result<FitReport, CoastdownFitError> {
    let mut reasons = Vec::new();
    invalid_positive("mass_kg", rig.mass_kg, &mut reasons);
    let m_r = rig
        .rotating_mass_kg
        .unwrap_or(DEFAULT_ROTATING_MASS_FRACTION * rig.mass_kg);
    if !(m_r.is_finite() && m_r >= 0.0) {
        reasons.push(Warning::new(
            "invalid_rig",
            format!("rotating_mass_kg must be ≥ 0, got {m_r}"),
        ));
    }
    let (sigma_v, sigma_given) = noise_sigma(options.speed_noise_m_s, &mut reasons);
    if runs.is_empty() {
        reasons.push(Warning::new(
            "no_runs",
            "at least one coast-down run is needed",
        ));
    }
    let mut labels: Vec<String> = Vec::new();
    for run in runs {
        if let Some(d) = &run.direction
            && !labels.contains(d)
        {
            labels.push(d.clone());
        }
    }
    let mut warnings = Vec::new();
    let mut fit_grade = options.fit_grade;
    if fit_grade && (labels.len() != 2 || runs.iter().any(|r| r.direction.is_none())) {
        warnings.push(Warning::new(
            "grade_unidentifiable",
            "the road grade cannot be separated from f0 without runs labelled in exactly two \
             opposite directions: add runs in the opposite direction (grade not fitted)",
        ));
        fit_grade = false;
    }
    if labels.len() < 2 {
        warnings.push(Warning::new(
            "single_direction",
            "all runs are in one direction: grade and wind are not averaged out of f0, f1, f2; \
             add runs in the opposite direction",
        ));
    }
    let mut data = Vec::with_capacity(runs.len());
    for (i, run) in runs.iter().enumerate() {
        let grade = run.grade_rad.unwrap_or(0.0);
        if !grade.is_finite() {
            reasons.push(Warning::new(
                "invalid_run",
                format!("run {i}: grade_rad must be finite"),
            ));
            continue;
        }
        let known = if fit_grade { 0.0 } else { grade };
        let sign = match (&run.direction, labels.first()) {
            (Some(d), Some(first)) if d != first => -1.0,
            _ => 1.0,
        };
        let grade_force = rig.mass_kg * GRAVITY_M_S2 * known.sin();
        if let Some(d) = prepare_run(
            i,
            run,
            rig.mass_kg + m_r,
            grade_force,
            0.0,
            sigma_v,
            sign,
            &mut reasons,
        ) {
            data.push(d);
        }
    }
    if !reasons.is_empty() {
        return Err(CoastdownFitError { reasons });
    }
    let mut terms: Vec<Term> = (0..data.len()).map(Term::Energy).collect();
    terms.push(Term::F0);
    if options.fit_f1 {
        terms.push(Term::F1);
    }
    if options.fit_f2 {
        terms.push(Term::F2);
    }
    if fit_grade {
        terms.push(Term::Grade);
    }
    let setup = Setup {
        model_name: VEHICLE_MODEL_NAME,
        model_version: VEHICLE_MODEL_VERSION,
        rig_kind: "vehicle",
        terms,
        transient: false,
        drum_options: None,
        drum_rig: None,
        vehicle_mass_kg: rig.mass_kg,
        sigma_v,
        sigma_given,
        warnings,
        separated: false,
        combined_load_n: 0.0,
    };
    fit_core(&data, setup)
}

/// Fits a skim run (or tyre-lifted run, load 0) and returns the rig's parasitic
/// calibration with the fit report. All runs must share one load.
pub fn calibrate_parasitic(
    runs: &[CoastdownRun<'_>],
    rig: &DrumRig,
    speed_noise_m_s: Option<f64>,
) -> Result<(ParasiticCalibration, FitReport), CoastdownFitError> {
    let options = DrumOptions {
        speed_noise_m_s,
        ..DrumOptions::default()
    };
    let loads: Vec<f64> = runs.iter().map(|r| r.load_n).collect();
    let max = loads.iter().copied().fold(0.0, f64::max);
    let min = loads.iter().copied().fold(f64::INFINITY, f64::min);
    if !runs.is_empty() && max > DISTINCT_LOAD_RATIO * min {
        return Err(CoastdownFitError::one(
            "calibration_needs_one_load",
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
            "calibration_incomplete",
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

fn fit_core(data: &[RunData], setup: Setup<'_>) -> Result<FitReport, CoastdownFitError> {
    let Setup {
        model_name,
        model_version,
        rig_kind,
        mut terms,
        transient,
        drum_options,
        drum_rig,
        vehicle_mass_kg,
        sigma_v,
        sigma_given,
        mut warnings,
        separated,
        combined_load_n,
    } = setup;
    let design = Design {
        runs: data,
        grade_mass_kg: vehicle_mass_kg,
    };
    if design.n() < terms.len() + 3 {
        return Err(CoastdownFitError::one(
            "too_few_samples",
            format!(
                "{} samples are too few for {} unknowns",
                design.n(),
                terms.len() + 2
            ),
        ));
    }
    // Fixed terms first: settles the speed terms before τ is profiled.
    let mut fit = design.solve_dropping(&mut terms, 1.0, 0.0, &mut warnings)?;
    let mut tau_profile = None;
    let mut tau_hat = f64::NAN;
    if let (true, Some(opts)) = (transient, drum_options) {
        let outcome = profile_tau(&design, &terms, opts).map_err(|e| {
            CoastdownFitError::one("fit_failed", format!("the τ profile failed: {e}"))
        })?;
        match outcome {
            None => warnings.push(Warning::new(
                "transient_unidentifiable",
                format!(
                    "the residual does not depend on τ anywhere in {:.0}–{:.0} s: the transient \
                     cannot be separated with these runs; add a run at a different time since \
                     warm-up (or earlier after warm-up start)",
                    opts.tau_min_s, opts.tau_max_s
                ),
            )),
            Some(out) => {
                let mut with_d = terms.clone();
                with_d.push(Term::D);
                let mut augmented = with_d.clone();
                augmented.push(Term::TauStep);
                let mut profile = out.profile;
                // Gauss–Newton covariance at τ̂ directly; the conditional fit (with its
                // own rank check on D) only when that is not possible.
                let direct = if out.d_hat != 0.0 {
                    design.solve(&augmented, out.tau_hat, out.d_hat).ok()
                } else {
                    None
                };
                let mut w2 = Vec::new();
                let chosen = match direct {
                    Some(f) => Some((augmented, f)),
                    None => {
                        let f = design.solve_dropping(&mut with_d, out.tau_hat, 0.0, &mut w2)?;
                        profile.std_errors_conditional_on_tau = true;
                        with_d.contains(&Term::D).then_some((with_d, f))
                    }
                };
                if let Some((t, f)) = chosen {
                    terms = t;
                    fit = f;
                    tau_hat = out.tau_hat;
                    if profile.open_below || profile.open_above {
                        warnings.push(Warning::new(
                            "tau_interval_open",
                            format!(
                                "the 95 % profile interval of τ reaches the end of the grid \
                                 ({:.0}–{:.0} s): τ is only loosely determined; a warm-up series \
                                 (runs at several times since warm-up start) pins it",
                                profile.interval_s[0], profile.interval_s[1]
                            ),
                        ));
                    }
                    tau_profile = Some(profile);
                }
                warnings.extend(w2);
            }
        }
    }
    if fit.condition_number > ILL_CONDITIONED {
        warnings.push(Warning::new(
            "ill_conditioned",
            format!(
                "the scaled design has condition number {:.1e}: some parameters are nearly \
                 confounded; check their correlations",
                fit.condition_number
            ),
        ));
    }

    // Estimates: the fit, with τ's value at τ̂ (its column is the Gauss–Newton step).
    let mut est = Estimates::from_fit(&fit);
    if let Some(i) = est.index("tau_s") {
        est.values[i] = tau_hat;
        if let Some(p) = &tau_profile {
            est.ci[i] = Some(p.interval_s);
        }
    }
    let calibration = drum_options.and_then(|o| o.parasitic_calibration.clone());
    let combined = terms.contains(&Term::F0) && rig_kind == "drum";
    let mut parasitic_subtracted = separated;
    let mut calibration_used = None;
    if let (true, Some(cal)) = (combined, &calibration) {
        let z_eff = combined_load_n - cal.skim_load_n;
        if z_eff > 0.0 {
            let cal_values = cal.values();
            // (estimate index, calibration slot) of the a, b, c derived so far.
            let mut derived: Vec<(usize, usize)> = Vec::new();
            for (k, (f, out)) in ["f0", "f1", "f2"].iter().zip(["a", "b", "c"]).enumerate() {
                let Some(i) = est.index(f) else { continue };
                let z2 = z_eff * z_eff;
                est.derive(
                    out,
                    &[(i, 1.0 / z_eff)],
                    -cal_values[k] / z_eff,
                    DerivedExtra {
                        variance: cal.covariance[k][k] / z2,
                        cross: derived
                            .iter()
                            .map(|&(j, m)| (j, cal.covariance[k][m] / z2))
                            .collect(),
                    },
                );
                derived.push((est.names.len() - 1, k));
            }
            parasitic_subtracted = true;
            calibration_used = Some(cal.clone());
            if data.iter().any(|r| {
                let lo = r.v.iter().copied().fold(f64::INFINITY, f64::min);
                let hi = r.v.iter().copied().fold(0.0, f64::max);
                lo < cal.speed_range_m_s[0] - 0.5 || hi > cal.speed_range_m_s[1] + 0.5
            }) {
                warnings.push(Warning::new(
                    "calibration_extrapolated",
                    "the run's speed range exceeds the calibration's: the parasitic loss is \
                     extrapolated",
                ));
            }
        } else {
            warnings.push(Warning::new(
                "calibration_not_used",
                "the test load does not exceed the calibration's skim load: calibration ignored",
            ));
        }
        if calibration_used.is_none() {
            warnings.push(Warning::new(
                "parasitic_not_subtracted",
                "the apparent Cr(v) = F(v) / Z includes the rig's parasitic losses",
            ));
        }
    }

    // Vehicle: f0 / (M g) bounds the tyres' Cr from above.
    let cr_upper_bound = if rig_kind == "vehicle" {
        est.index("f0").map(|i| {
            let mg = vehicle_mass_kg * GRAVITY_M_S2;
            let v = est.values[i] / mg;
            let se = est.se(i) / mg;
            Parameter {
                name: "cr_upper_bound".into(),
                value: v,
                std_error: se,
                ci95: [v - fit.t_quantile * se, v + fit.t_quantile * se],
                unit: "1".into(),
            }
        })
    } else {
        None
    };

    // Public parameters: every non-energy estimate, in a fixed order.
    let order = [
        "a",
        "b",
        "c",
        "d",
        "tau_s",
        "p0",
        "p1",
        "p2",
        "f0",
        "f1",
        "f2",
        "grade_sin",
    ];
    let mut parameters = Vec::new();
    for name in order {
        let Some(i) = est.index(name) else { continue };
        let se = est.se(i);
        let h = fit.t_quantile * se;
        let unit = Term::from_name(name).map_or("1", Term::unit);
        parameters.push(Parameter {
            name: name.to_string(),
            value: est.values[i],
            std_error: se,
            ci95: est.ci[i].unwrap_or([est.values[i] - h, est.values[i] + h]),
            unit: unit.to_string(),
        });
    }
    let (fm_names, fm_values, fm_cov) = est.sub(&order);
    let force_model = ForceModel {
        rig_kind: rig_kind.to_string(),
        total_is_combined: terms.contains(&Term::F0),
        parasitic_subtracted,
        names: fm_names,
        values: fm_values,
        covariance: fm_cov,
        t_quantile: fit.t_quantile,
    };

    // Per-run summaries and curves.
    let mut runs = Vec::with_capacity(data.len());
    let mut force_curves = Vec::with_capacity(data.len());
    let mut offset = 0;
    let (mut v_lo, mut v_hi) = (f64::INFINITY, 0.0f64);
    for (r, run) in data.iter().enumerate() {
        let n = run.n();
        let res = &fit.residuals[offset..offset + n];
        let rmse_v = (res
            .iter()
            .zip(&run.v)
            .map(|(e, &v)| (e / (run.mass_kg * v.max(WEIGHT_FLOOR_M_S))).powi(2))
            .sum::<f64>()
            / n as f64)
            .sqrt();
        offset += n;
        let lo = run.v.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = run.v.iter().copied().fold(0.0, f64::max);
        v_lo = v_lo.min(lo);
        v_hi = v_hi.max(hi);
        let t_mid = run.mid_time_since_warmup_s();
        runs.push(RunSummary {
            index: r,
            n_samples: n,
            duration_s: run.duration_s(),
            speed_start_m_s: run.v[0],
            speed_end_m_s: run.v[n - 1],
            load_n: run.load_n,
            t_since_warmup_s: run.t_warm,
            direction: run.direction.clone(),
            equivalent_mass_kg: run.mass_kg,
            fitted_energy_j: est.value(&Term::Energy(r).name()).unwrap_or(f64::NAN),
            rmse_speed_m_s: rmse_v,
        });
        force_curves.push(ForceCurve {
            run: r,
            load_n: run.load_n,
            t_since_warmup_s: t_mid,
            points: force_band(&force_model, &speed_grid(lo, hi), run.load_n, t_mid),
        });
    }

    let mut cr_curve = None;
    let mut iso = None;
    if let (Some(opts), Some(rig)) = (drum_options, drum_rig) {
        let load = data.iter().map(|r| r.load_n).fold(0.0, f64::max);
        let subtracted = force_model.cr(1.0).is_some() && parasitic_subtracted;
        if load > 0.0 {
            cr_curve = Some(CrCurve {
                load_n: load,
                parasitic_subtracted: subtracted,
                points: cr_band(&force_model, &speed_grid(v_lo, v_hi), load),
            });
        }
        if let Some(tyre) = opts.tyre
            && load > 0.0
        {
            iso = iso_value(
                &force_model,
                opts,
                rig,
                tyre,
                load,
                [v_lo, v_hi],
                subtracted,
                &mut warnings,
            );
        }
    }

    let s = fit.sigma2.sqrt();
    let uncertainty_note = if tau_profile
        .as_ref()
        .is_some_and(|p| p.std_errors_conditional_on_tau)
    {
        "standard errors are conditional on τ = τ̂ (the Gauss–Newton τ column could not be \
         added); the τ interval is the 95 % profile interval"
    } else if tau_profile.is_some() {
        "standard errors include τ's uncertainty (Gauss–Newton linearisation at τ̂); the τ \
         interval is the 95 % profile interval; covariance scaled by s² = RSS/(n − p)"
    } else {
        "covariance s² (RᵀR)⁻¹ of the weighted cumulative-energy fit, s² = RSS/(n − p)"
    };
    let noise_note = if sigma_given {
        ""
    } else {
        " (no speed noise given: weights use 1 m/s nominal)"
    };
    let mut cov_names = fit.names.clone();
    let mut cov = fit.covariance.clone();
    // The covariance carries the derived a, b, c too (calibration included).
    if est.names.len() > cov_names.len() {
        cov_names = est.names.clone();
        cov = est.cov.clone();
    }
    let correlation = correlation_from_covariance(&cov);
    let details = CoastdownDetails {
        rig_kind: rig_kind.to_string(),
        runs,
        tyre_parasitic_separated: separated,
        transient_fitted: tau_profile.is_some(),
        force_model,
        force_curves,
        cr_curve,
        iso,
        tau_profile,
        parasitic_calibration: calibration_used,
        speed_noise_m_s: s * sigma_v,
        speed_noise_assumed_m_s: sigma_v,
        cr_upper_bound,
        uncertainty_note: format!("{uncertainty_note}{noise_note}"),
    };
    Ok(FitReport {
        model: model_name.to_string(),
        model_version: model_version.to_string(),
        parameters,
        covariance: NamedMatrix {
            names: cov_names.clone(),
            matrix: cov,
        },
        correlation: NamedMatrix {
            names: cov_names,
            matrix: correlation,
        },
        diagnostics: Diagnostics::from_fit(&fit, "J", "solved"),
        warnings,
        details: ModelDetails::Coastdown(Box::new(details)),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::coastdown::{
        CoastdownSampling, CoastdownSimTrace, DrumCoastdownSim, VehicleCoastdownSim, simulate_drum,
        simulate_vehicle,
    };

    const KMH: f64 = 1.0 / 3.6;
    /// 85 % of a 4000 kg load capacity.
    fn full_load() -> f64 {
        0.85 * 4000.0 * GRAVITY_M_S2
    }

    fn rig() -> DrumRig {
        DrumRig {
            drum_radius_m: 1.0,
            drum_inertia_kg_m2: 1000.0,
            tyre_inertia_kg_m2: 20.0,
            tyre_rolling_radius_m: 0.52,
        }
    }

    struct Sim {
        cfg: DrumCoastdownSim,
        trace: CoastdownSimTrace,
    }

    fn sim(load_n: f64, t_since_warmup_s: f64, seed: u64) -> Sim {
        let cfg = DrumCoastdownSim::truck_reference(load_n, t_since_warmup_s, seed);
        let trace = simulate_drum(&cfg).unwrap();
        Sim { cfg, trace }
    }

    fn runs(sims: &[Sim]) -> Vec<CoastdownRun<'_>> {
        sims.iter()
            .map(|s| CoastdownRun {
                t_since_warmup_s: Some(s.cfg.t_since_warmup_s),
                ..CoastdownRun::new(&s.trace.time_s, &s.trace.speed_m_s, s.cfg.load_n)
            })
            .collect()
    }

    fn details(r: &FitReport) -> &CoastdownDetails {
        match &r.details {
            ModelDetails::Coastdown(d) => d,
            other => panic!("not a coast-down report: {other:?}"),
        }
    }

    fn value(r: &FitReport, name: &str) -> (f64, f64) {
        let p = r
            .parameter(name)
            .unwrap_or_else(|| panic!("{name} missing; warnings {:?}", r.warnings));
        (p.value, p.std_error)
    }

    fn transient_options() -> DrumOptions {
        DrumOptions {
            transient: true,
            speed_noise_m_s: Some(0.01 * KMH),
            ..DrumOptions::default()
        }
    }

    /// Relative error and error in standard errors of every drum parameter.
    fn check_within_3_se(r: &FitReport, truth: &DrumCoastdownSim) {
        for (name, want) in [
            ("a", truth.a),
            ("b", truth.b),
            ("c", truth.c),
            ("d", truth.d),
            ("tau_s", truth.tau_s),
            ("p0", truth.p0_n),
            ("p1", truth.p1_n_s_per_m),
            ("p2", truth.p2_n_s2_per_m2),
        ] {
            let (got, se) = value(r, name);
            let z = (got - want) / se;
            eprintln!("{name}: {got:.6e} (truth {want:.6e}, se {se:.2e}, z {z:+.2})");
            assert!(z.abs() < 3.0, "{name}: {got} vs {want}, se {se}");
        }
    }

    #[test]
    fn single_drum_run_gives_total_force_within_half_a_percent() {
        let s = sim(full_load(), 3600.0, 11);
        let report = fit_drum(
            &runs(std::slice::from_ref(&s)),
            &rig(),
            &DrumOptions::default(),
        )
        .unwrap();
        assert_eq!(report.model, DRUM_MODEL_NAME);
        assert!(report.has_warning("tyre_parasitic_inseparable"));
        assert!(report.has_warning("parasitic_not_subtracted"));
        let d = details(&report);
        for kmh in [30.0, 50.0, 70.0] {
            let v = kmh * KMH;
            let t = s.trace.time_at_speed_s(v).unwrap();
            let want = s.cfg.resisting_force_n(v, t);
            let got = d.force_model.total_force(v, s.cfg.load_n, None);
            let rel = (got.value - want) / want;
            eprintln!(
                "F({kmh} km/h) = {:.3} N (truth {want:.3}, {:+.4} %, se {:.3} N)",
                got.value,
                rel * 100.0,
                got.std_error
            );
            assert!(rel.abs() < 0.005);
            assert!(got.ci95[0] < got.value && got.value < got.ci95[1]);
        }
        // The apparent Cr includes the parasitic loss and says so.
        let cr = d.cr_curve.as_ref().unwrap();
        assert!(!cr.parasitic_subtracted);
        assert!(d.runs[0].rmse_speed_m_s < 0.02 * KMH);
    }

    #[test]
    fn four_run_design_recovers_a_and_d_within_three_standard_errors() {
        let z = full_load();
        let sims = [
            sim(z, 0.0, 21),
            sim(0.6 * z, 600.0, 22),
            sim(z, 3000.0, 23),
            sim(1000.0, 3600.0, 24),
        ];
        let report = fit_drum(&runs(&sims), &rig(), &transient_options()).unwrap();
        eprintln!("warnings {:?}", report.warnings);
        let truth = &sims[0].cfg;
        let (a, _) = value(&report, "a");
        let (d, _) = value(&report, "d");
        eprintln!(
            "A {:+.3} %, D {:+.3} %",
            (a / truth.a - 1.0) * 100.0,
            (d / truth.d - 1.0) * 100.0
        );
        assert!((a / truth.a - 1.0).abs() < 0.025);
        assert!((d / truth.d - 1.0).abs() < 0.08);
        check_within_3_se(&report, truth);
        let det = details(&report);
        assert!(det.tyre_parasitic_separated && det.transient_fitted);
        let prof = det.tau_profile.as_ref().unwrap();
        eprintln!("tau profile interval {:?}", prof.interval_s);
        assert!(prof.interval_s[0] < truth.tau_s && truth.tau_s < prof.interval_s[1]);
    }

    #[test]
    fn warm_up_series_pins_the_transient() {
        let z = full_load();
        let mut sims: Vec<Sim> = [0.0, 300.0, 900.0, 1800.0, 3600.0]
            .iter()
            .enumerate()
            .map(|(i, &t)| sim(z, t, 31 + i as u64))
            .collect();
        sims.push(sim(0.6 * z, 1200.0, 41));
        sims.push(sim(1000.0, 4000.0, 42));
        let report = fit_drum(&runs(&sims), &rig(), &transient_options()).unwrap();
        eprintln!("warnings {:?}", report.warnings);
        let truth = &sims[0].cfg;
        let (a, _) = value(&report, "a");
        let (d, _) = value(&report, "d");
        let (tau, _) = value(&report, "tau_s");
        eprintln!(
            "A {:+.3} %, D {:+.3} %, tau {:+.3} %",
            (a / truth.a - 1.0) * 100.0,
            (d / truth.d - 1.0) * 100.0,
            (tau / truth.tau_s - 1.0) * 100.0
        );
        assert!((a / truth.a - 1.0).abs() < 0.015);
        assert!((d / truth.d - 1.0).abs() < 0.02);
        assert!((tau / truth.tau_s - 1.0).abs() < 0.05);
        check_within_3_se(&report, truth);
    }

    #[test]
    fn single_run_cannot_separate_the_transient() {
        let s = sim(full_load(), 0.0, 51);
        let report = fit_drum(
            &runs(std::slice::from_ref(&s)),
            &rig(),
            &transient_options(),
        )
        .unwrap();
        assert!(report.has_warning("transient_unidentifiable"));
        assert!(report.parameter("d").is_none());
        assert!(report.parameter("tau_s").is_none());
        assert!(!details(&report).transient_fitted);
        let w = report
            .warnings
            .iter()
            .find(|w| w.code == "transient_unidentifiable")
            .unwrap();
        assert!(
            w.message.contains("different time since warm-up"),
            "{}",
            w.message
        );
    }

    #[test]
    fn two_loads_at_one_thermal_state_cannot_separate_the_transient() {
        // Full load and skim, both long after warm-up: tyre and parasitic separate, but
        // nothing tells the transient from the steady loss.
        let sims = [sim(full_load(), 3600.0, 131), sim(1000.0, 3600.0, 132)];
        let report = fit_drum(&runs(&sims), &rig(), &transient_options()).unwrap();
        assert!(report.has_warning("transient_unidentifiable"));
        assert!(report.parameter("d").is_none() && report.parameter("tau_s").is_none());
        assert!(!report.has_warning("tyre_parasitic_inseparable"));
        let (a, se) = value(&report, "a");
        // The unmodelled transient (Z D e^(−4) ≈ 0.6 N ≈ 1.8e-5 in Cr) biases A slightly.
        assert!((a / 5e-3 - 1.0).abs() < 0.01, "{a} ± {se}");
    }

    #[test]
    fn single_load_without_skim_cannot_separate_parasitic_losses() {
        let z = full_load();
        let sims = [sim(z, 0.0, 61), sim(z, 3000.0, 62)];
        let report = fit_drum(&runs(&sims), &rig(), &transient_options()).unwrap();
        assert!(report.has_warning("tyre_parasitic_inseparable"));
        for name in ["p0", "p1", "p2", "a", "b", "c"] {
            assert!(report.parameter(name).is_none(), "{name} must be absent");
        }
        // The total force and the transient (two thermal states at one load) remain.
        assert!(report.parameter("f0").is_some());
        let (d, se) = value(&report, "d");
        assert!((d - 1e-3).abs() < 3.0 * se, "{d} ± {se}");
    }

    const MPH: f64 = 0.44704;

    fn vehicle(f1: f64, grade_rad: f64, seed: u64) -> VehicleCoastdownSim {
        VehicleCoastdownSim {
            mass_kg: 1600.0,
            rotating_mass_kg: 48.0,
            f0_n: 130.0,
            f1_n_s_per_m: f1,
            f2_n_s2_per_m2: 0.40,
            grade_rad,
            headwind_m_s: 0.0,
            sampling: CoastdownSampling {
                v_start_m_s: 80.0 * MPH,
                v_end_m_s: 15.0 * MPH,
                sample_rate_hz: 10.0,
                noise_sigma_m_s: 0.05 * MPH,
                seed,
                max_step_s: 1e-3,
                max_duration_s: 3600.0,
            },
        }
    }

    /// Two pairs of runs in opposite directions on a road with grade ±`grade_rad`.
    fn vehicle_pairs(f1: f64, grade_rad: f64, seed: u64) -> (Vec<CoastdownSimTrace>, Vec<f64>) {
        let grades = [grade_rad, -grade_rad, grade_rad, -grade_rad];
        let traces = grades
            .iter()
            .enumerate()
            .map(|(i, &g)| simulate_vehicle(&vehicle(f1, g, seed + i as u64)).unwrap())
            .collect();
        (traces, grades.to_vec())
    }

    fn vehicle_runs<'a>(
        traces: &'a [CoastdownSimTrace],
        grades: &[f64],
        known: bool,
    ) -> Vec<CoastdownRun<'a>> {
        traces
            .iter()
            .zip(grades)
            .enumerate()
            .map(|(i, (t, &g))| CoastdownRun {
                direction: Some(if i % 2 == 0 { "east" } else { "west" }.to_string()),
                grade_rad: known.then_some(g),
                ..CoastdownRun::new(&t.time_s, &t.speed_m_s, 0.0)
            })
            .collect()
    }

    fn vehicle_rig() -> VehicleRig {
        VehicleRig {
            mass_kg: 1600.0,
            rotating_mass_kg: Some(48.0),
        }
    }

    fn check_road_load(report: &FitReport, truth: &VehicleCoastdownSim) {
        let d = details(report);
        for mph in [20.0, 40.0, 60.0] {
            let v = mph * MPH;
            let want = truth.road_load_n(v);
            let got = d.force_model.total_force(v, 0.0, None);
            let rel = (got.value - want) / want;
            eprintln!(
                "road load {mph} mph: {:.3} N (truth {want:.3}, {:+.4} %, se {:.3})",
                got.value,
                rel * 100.0,
                got.std_error
            );
            assert!(rel.abs() < 0.005);
        }
    }

    #[test]
    fn vehicle_coastdowns_in_both_directions_recover_the_road_load() {
        let (traces, grades) = vehicle_pairs(1.5, 0.0, 71);
        let opts = VehicleOptions {
            speed_noise_m_s: Some(0.05 * MPH),
            ..VehicleOptions::default()
        };
        let report =
            fit_vehicle(&vehicle_runs(&traces, &grades, true), &vehicle_rig(), &opts).unwrap();
        assert_eq!(report.model, VEHICLE_MODEL_NAME);
        assert!(report.warnings.is_empty(), "{:?}", report.warnings);
        let truth = vehicle(1.5, 0.0, 0);
        check_road_load(&report, &truth);
        for (name, want) in [("f0", 130.0), ("f1", 1.5), ("f2", 0.40)] {
            let (got, se) = value(&report, name);
            eprintln!(
                "{name}: {got:.4} (truth {want}, {:+.3} %, se {se:.4})",
                (got / want - 1.0) * 100.0
            );
            assert!((got - want).abs() < 3.0 * se);
        }
        let (f0, _) = value(&report, "f0");
        let (f2, _) = value(&report, "f2");
        assert!((f0 / 130.0 - 1.0).abs() < 0.02);
        assert!((f2 / 0.40 - 1.0).abs() < 0.02);
        let d = details(&report);
        let bound = d.cr_upper_bound.as_ref().unwrap();
        assert!((bound.value - f0 / (1600.0 * GRAVITY_M_S2)).abs() < 1e-12);
        let noise = d.speed_noise_m_s / (0.05 * MPH);
        assert!((0.9..1.1).contains(&noise), "noise ratio {noise}");
    }

    #[test]
    fn vehicle_grade_is_fitted_from_opposite_directions() {
        let (traces, grades) = vehicle_pairs(1.5, 0.002, 81);
        let opts = VehicleOptions {
            fit_grade: true,
            ..VehicleOptions::default()
        };
        let report = fit_vehicle(
            &vehicle_runs(&traces, &grades, false),
            &vehicle_rig(),
            &opts,
        )
        .unwrap();
        let truth = vehicle(1.5, 0.0, 0);
        check_road_load(&report, &truth);
        let (g, se) = value(&report, "grade_sin");
        eprintln!("grade {g:.6} ± {se:.6}");
        assert!((g - 0.002f64.sin()).abs() < 3.0 * se);
        // One direction only: the grade is not identifiable.
        let one = vehicle_runs(&traces[..1], &grades[..1], false);
        let r1 = fit_vehicle(&one, &vehicle_rig(), &opts).unwrap();
        assert!(r1.has_warning("grade_unidentifiable") && r1.has_warning("single_direction"));
        assert!(r1.parameter("grade_sin").is_none());
    }

    /// "Not significant" is a 95 % statement, so one seed would fail by design one time
    /// in twenty (seed 91 gives z = 2.8, a tail draw: the 200-campaign coverage test
    /// shows sd(z) ≈ 0.85). Ten seeded campaigns: nearly all must leave 0 inside the
    /// interval, and the pooled estimate must be consistent with 0.
    #[test]
    fn vehicle_without_linear_loss_does_not_invent_one() {
        let (mut inside, mut sw, mut swx) = (0, 0.0, 0.0);
        for campaign in 0..10u64 {
            let (traces, grades) = vehicle_pairs(0.0, 0.0, 300 + 10 * campaign);
            let report = fit_vehicle(
                &vehicle_runs(&traces, &grades, true),
                &vehicle_rig(),
                &VehicleOptions::default(),
            )
            .unwrap();
            let p = report.parameter("f1").unwrap();
            let z = p.value / p.std_error;
            eprintln!(
                "campaign {campaign}: f1 = {:+.4} ± {:.4} (z {z:+.2})",
                p.value, p.std_error
            );
            if z.abs() < 2.0 && p.ci95[0] < 0.0 && 0.0 < p.ci95[1] {
                inside += 1;
            }
            let w = p.std_error.powi(-2);
            sw += w;
            swx += w * p.value;
            if campaign == 0 {
                check_road_load(&report, &vehicle(0.0, 0.0, 0));
            }
        }
        let pooled = swx / sw;
        let pooled_se = sw.powf(-0.5);
        eprintln!("pooled f1 = {pooled:+.4} ± {pooled_se:.4}; {inside}/10 intervals contain 0");
        assert!(inside >= 8, "{inside}/10");
        assert!(pooled.abs() < 2.5 * pooled_se);
    }

    #[test]
    fn parasitic_calibration_round_trip_carries_its_uncertainty() {
        let skim = sim(1000.0, 3600.0, 101);
        let (cal, cal_report) =
            calibrate_parasitic(&runs(std::slice::from_ref(&skim)), &rig(), Some(0.01 * KMH))
                .unwrap();
        assert!(cal_report.has_warning("tyre_parasitic_inseparable"));
        // The calibration is the skim-run force: parasitic + the tyre at 1 kN.
        let v = 50.0 * KMH;
        let want_skim = skim.cfg.resisting_force_n(v, 40.0);
        assert!((cal.force_n(v) - want_skim).abs() < 0.01 * want_skim);
        let json = serde_json::to_string(&cal).unwrap();
        let cal: ParasiticCalibration = serde_json::from_str(&json).unwrap();

        let full = sim(full_load(), 7200.0, 102);
        let full_runs = runs(std::slice::from_ref(&full));
        let tyre = TyreInfo {
            class: TyreClass::C3,
            load_index: 156,
        };
        let with = fit_drum(
            &full_runs,
            &rig(),
            &DrumOptions {
                parasitic_calibration: Some(cal.clone()),
                tyre: Some(tyre),
                ambient_c: Some(25.0),
                ..DrumOptions::default()
            },
        )
        .unwrap();
        let without = fit_drum(&full_runs, &rig(), &DrumOptions::default()).unwrap();
        assert!(
            !with.has_warning("parasitic_not_subtracted"),
            "{:?}",
            with.warnings
        );
        assert!(without.has_warning("parasitic_not_subtracted"));
        let dw = details(&with);
        let dwo = details(&without);
        assert!(dw.cr_curve.as_ref().unwrap().parasitic_subtracted);
        for kmh in [30.0, 50.0, 70.0] {
            let v = kmh * KMH;
            let truth = full.cfg.a + full.cfg.b * v + full.cfg.c * v * v;
            let got = dw.force_model.cr(v).unwrap();
            let apparent = cr_band(&dwo.force_model, &[v], full.cfg.load_n)[0];
            eprintln!(
                "Cr({kmh}) = {:.5e} ± {:.2e} (truth {truth:.5e}, {:+.3} %); without calibration \
                 {:.5e} ± {:.2e}",
                got.value,
                got.std_error,
                (got.value / truth - 1.0) * 100.0,
                apparent.value,
                apparent.std_error
            );
            assert!((got.value / truth - 1.0).abs() < 0.005);
            assert!((got.value - truth).abs() < 3.0 * got.std_error);
            assert!(got.std_error > apparent.std_error);
            assert!(apparent.value > 1.1 * truth);
        }
        let (a, se_a) = value(&with, "a");
        assert!((a - full.cfg.a).abs() < 3.0 * se_a);
        assert!(with.parameter("p0").is_none());
        // ISO value: C3 LI 156 → 60 km/h; 2 m drum and 25 °C need no correction.
        let iso = dw.iso.as_ref().unwrap();
        let v = 60.0 * KMH;
        let truth = full.cfg.a + full.cfg.b * v + full.cfg.c * v * v;
        assert!((iso.reference_speed_kmh - 60.0).abs() < 1e-12);
        assert!(iso.within_measured_range && iso.temperature_corrected && iso.parasitic_subtracted);
        assert!((iso.cr / truth - 1.0).abs() < 0.005);
        assert!((iso.cr_n_per_kn - 5.3).abs() < 1e-9, "{}", iso.cr_n_per_kn);
        assert_eq!(iso.label_class, LabelClass::C);
    }

    #[test]
    fn iso_value_applies_temperature_and_drum_corrections() {
        let s = sim(full_load(), 7200.0, 111);
        let small_drum = DrumRig {
            drum_radius_m: 0.854,
            ..rig()
        };
        let opts = DrumOptions {
            tyre: Some(TyreInfo {
                class: TyreClass::C3,
                load_index: 156,
            }),
            ambient_c: Some(28.0),
            parasitic: false,
            ..DrumOptions::default()
        };
        let r = fit_drum(&runs(std::slice::from_ref(&s)), &small_drum, &opts).unwrap();
        assert!(r.has_warning("parasitic_not_modelled"));
        let iso = details(&r).iso.clone().unwrap();
        let want = iso.cr_measured
            * (1.0 + 0.006 * 3.0)
            * (0.854f64 / 1.0 * (1.0 + 0.52) / (0.854 + 0.52)).sqrt();
        assert!((iso.cr - want).abs() < 1e-12);
        let r = fit_drum(
            &runs(std::slice::from_ref(&s)),
            &small_drum,
            &DrumOptions {
                ambient_c: Some(35.0),
                ..opts
            },
        )
        .unwrap();
        assert!(r.has_warning("temperature_not_corrected"));
        assert!(!details(&r).iso.as_ref().unwrap().temperature_corrected);
    }

    #[test]
    fn bad_inputs_are_reasons_not_panics() {
        let t = [0.0, 1.0, 2.0];
        let v = [10.0, 9.0, 8.0];
        let err = fit_drum(
            &[CoastdownRun::new(&t, &v, 1000.0)],
            &rig(),
            &DrumOptions::default(),
        )
        .unwrap_err();
        assert_eq!(err.reasons[0].code, "run_too_short");
        let t: Vec<f64> = (0..20).map(f64::from).collect();
        let up: Vec<f64> = (0..20).map(|i| 5.0 + f64::from(i)).collect();
        let err = fit_drum(
            &[CoastdownRun::new(&t, &up, 1000.0)],
            &rig(),
            &DrumOptions::default(),
        )
        .unwrap_err();
        assert_eq!(err.reasons[0].code, "no_deceleration");
        assert!(fit_drum(&[], &rig(), &DrumOptions::default()).is_err());
        let bad_rig = DrumRig {
            drum_radius_m: -1.0,
            ..rig()
        };
        let down: Vec<f64> = (0..20).map(|i| 25.0 - f64::from(i)).collect();
        assert!(
            fit_drum(
                &[CoastdownRun::new(&t, &down, 1000.0)],
                &bad_rig,
                &DrumOptions::default()
            )
            .is_err()
        );
        let err = fit_vehicle(
            &[CoastdownRun::new(&t, &down, 0.0)],
            &VehicleRig {
                mass_kg: f64::NAN,
                rotating_mass_kg: None,
            },
            &VehicleOptions::default(),
        )
        .unwrap_err();
        assert_eq!(err.reasons[0].code, "invalid_rig");
    }

    #[test]
    fn report_serialises_as_a_coastdown_variant() {
        let s = sim(full_load(), 3600.0, 121);
        let r = fit_drum(
            &runs(std::slice::from_ref(&s)),
            &rig(),
            &DrumOptions::default(),
        )
        .unwrap();
        let json = serde_json::to_value(&r).unwrap();
        assert!(json["details"]["coastdown"]["force_curves"].is_array());
        if std::env::var_os("PRINT_REPORT").is_some() {
            eprintln!("{}", serde_json::to_string_pretty(&json).unwrap());
        }
        assert_eq!(json["model"], "drum_coastdown");
        assert!(
            json["parameters"]
                .as_array()
                .unwrap()
                .iter()
                .any(|p| p["name"] == "f0")
        );
    }

    /// Fit times (test profile, opt-level 2): four-run drum fit with τ profiling
    /// (10 Hz, ~4 × 80 s) and one 100 Hz vehicle run.
    #[test]
    #[ignore]
    fn fit_timing() {
        let z = full_load();
        let sims = [
            sim(z, 0.0, 21),
            sim(0.6 * z, 600.0, 22),
            sim(z, 3000.0, 23),
            sim(1000.0, 3600.0, 24),
        ];
        // The issue's benchmark: 4 × 80 s at 10 Hz (each run cut to its first 80 s).
        let rs: Vec<CoastdownRun<'_>> = runs(&sims)
            .into_iter()
            .map(|r| CoastdownRun {
                time_s: &r.time_s[..r.time_s.len().min(801)],
                speed_m_s: &r.speed_m_s[..r.speed_m_s.len().min(801)],
                ..r
            })
            .collect();
        let cut: usize = rs.iter().map(|r| r.time_s.len()).sum();
        let opts = transient_options();
        let n = 20;
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            let r = fit_drum(&rs, &rig(), &opts).unwrap();
            assert!(r.parameter("tau_s").is_some());
            std::hint::black_box(r);
        }
        let drum_ms = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
        let full = runs(&sims);
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            std::hint::black_box(fit_drum(&full, &rig(), &opts).unwrap());
        }
        let full_ms = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
        let samples: usize = sims.iter().map(|s| s.trace.time_s.len()).sum();
        eprintln!("whole four-run design ({samples} samples): {full_ms:.2} ms");
        let mut cfg = vehicle(1.5, 0.0, 5);
        cfg.sampling.sample_rate_hz = 100.0;
        let tr = simulate_vehicle(&cfg).unwrap();
        let vr = [CoastdownRun::new(&tr.time_s, &tr.speed_m_s, 0.0)];
        let t0 = std::time::Instant::now();
        for _ in 0..n {
            std::hint::black_box(
                fit_vehicle(&vr, &vehicle_rig(), &VehicleOptions::default()).unwrap(),
            );
        }
        let veh_ms = t0.elapsed().as_secs_f64() * 1e3 / n as f64;
        eprintln!(
            "drum 4-run τ-profiled fit ({cut} samples, ≤ 80 s each): {drum_ms:.2} ms; vehicle 100 Hz run \
             ({} samples): {veh_ms:.2} ms",
            tr.time_s.len()
        );
        assert!(drum_ms < 20.0 && veh_ms < 20.0);
    }

    /// Standard deviation of z-scores and 95 % coverage over `reps` seeded replicates.
    fn z_stats(z: &[f64]) -> (f64, f64) {
        let n = z.len() as f64;
        let sd = (z.iter().map(|v| v * v).sum::<f64>() / n).sqrt();
        let cover = z.iter().filter(|v| v.abs() < 1.96).count() as f64 / n;
        (sd, cover)
    }

    #[test]
    #[ignore]
    fn coverage_of_vehicle_coefficients() {
        let mut z: [Vec<f64>; 3] = Default::default();
        for rep in 0..200u64 {
            let (traces, grades) = vehicle_pairs(0.0, 0.0, 1000 + 10 * rep);
            let r = fit_vehicle(
                &vehicle_runs(&traces, &grades, true),
                &vehicle_rig(),
                &VehicleOptions::default(),
            )
            .unwrap();
            for (k, (name, want)) in [("f0", 130.0), ("f1", 0.0), ("f2", 0.40)]
                .iter()
                .enumerate()
            {
                let (v, se) = value(&r, name);
                z[k].push((v - want) / se);
            }
        }
        for (k, name) in ["f0", "f1", "f2"].iter().enumerate() {
            let (sd, cover) = z_stats(&z[k]);
            eprintln!("{name}: sd(z) {sd:.3}, 95 % coverage {cover:.3}");
        }
    }

    #[test]
    #[ignore]
    fn coverage_of_the_four_run_design() {
        let z_full = full_load();
        let names = ["a", "b", "c", "d", "tau_s", "p0", "p1", "p2"];
        let mut z: Vec<Vec<f64>> = vec![Vec::new(); names.len()];
        for rep in 0..60u64 {
            let s0 = 5000 + 10 * rep;
            let sims = [
                sim(z_full, 0.0, s0),
                sim(0.6 * z_full, 600.0, s0 + 1),
                sim(z_full, 3000.0, s0 + 2),
                sim(1000.0, 3600.0, s0 + 3),
            ];
            let r = fit_drum(&runs(&sims), &rig(), &transient_options()).unwrap();
            let t = &sims[0].cfg;
            let truth = [
                t.a,
                t.b,
                t.c,
                t.d,
                t.tau_s,
                t.p0_n,
                t.p1_n_s_per_m,
                t.p2_n_s2_per_m2,
            ];
            for (k, name) in names.iter().enumerate() {
                let (v, se) = value(&r, name);
                z[k].push((v - truth[k]) / se);
            }
        }
        for (k, name) in names.iter().enumerate() {
            let (sd, cover) = z_stats(&z[k]);
            eprintln!("{name}: sd(z) {sd:.3}, 95 % coverage {cover:.3}");
        }
    }
}
