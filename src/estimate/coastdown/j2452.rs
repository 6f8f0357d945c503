//! SAE J2452 multi-condition drum coast-downs (`docs/j2452.md`): one tyre coasted down at
//! several loads Z and inflation pressures P, fitted with the J2452 force law, and the
//! single numbers J2452 derives from it (the value at a reference condition, MERF over a
//! speed schedule, SMERF over the EPA urban and highway cycles).
//!
//! # Model and reparametrisation
//!
//! J2452 writes the tyre's rolling-resistance force as `Fr = P^α Z^β (a + b V + c V²)`. Its
//! `a, b, c` carry units of `N / (kPa^α N^β)` and are strongly correlated with α and β, so the
//! fit works about a reference condition `(P_ref, Z_ref)` instead:
//!
//! ```text
//! Fr(P, Z, v) = (P / P_ref)^α (Z / Z_ref)^β · Z_ref · (A + B v + C v²)      (v in m/s)
//! ```
//!
//! so that `A + B v + C v²` is the Cr polynomial at the reference condition. [`to_j2452_units`]
//! converts back to J2452's own coefficients.
//!
//! # The fit as a profile over (α, β)
//!
//! For fixed (α, β) the model is exactly the drum model of [`super`] with each run's load Z_r
//! replaced by its effective load `w_r = (P_r / P_ref)^α (Z_r / Z_ref)^β Z_ref`:
//!
//! ```text
//! m_eq dv/dt = −[w_r (A + B v + C v²) + w_r D e^(−t/τ) + p0 + p1 v + p2 v²]
//! ```
//!
//! (the transient, when fitted, scales with the tyre's force; the rig's parasitic loss
//! does not depend on the tyre's condition). The weighted RSS of that linear (cumulative
//! energy) fit is profiled over (α, β): a grid on the search box, then Gauss–Newton steps
//! from the best grid point (the exponents' columns below, each step halved until the RSS
//! does not increase), with Nelder–Mead (golden section for one exponent) only if those
//! stall. Gauss–Newton needs two to four steps where Nelder–Mead needs some sixty inner
//! fits, and each inner fit is a QR of the whole design.
//!
//! # Uncertainty
//!
//! At the optimum the design is augmented with the Gauss–Newton columns of α and β: the
//! fitted tyre force of each run (steady and transient part) times `ln(P_r / P_ref)`, and
//! times `ln(Z_r / Z_ref)` (`∂w_r/∂α = ln(P_r/P_ref) w_r`). Their coefficients are steps
//! (≈ 0 at the optimum) whose covariance is that of (α, β), and the standard errors of A,
//! B, C, of the reference values and of MERF include the exponents' uncertainty (a
//! linearisation, as for τ). 95 % intervals are `value ± t_{0.975, n−p} se`.
//!
//! # Identifiability
//!
//! The structural rules are applied to the distinct conditions before any fit:
//!
//! - at least two loaded conditions (otherwise refused, `too_few_conditions`);
//! - with the parasitic loss fitted, the effective loads must differ by more than 5 % at
//!   the typical exponents (otherwise refused, `tyre_parasitic_inseparable`);
//! - an exponent is fitted when its variable has two levels more than 5 % apart and the
//!   condition-level matrix `[w, (1), w ln(P/P_ref), w ln(Z/Z_ref)]` (the column `1` when the
//!   parasitic loss is fitted) gains rank with its column; both together need the full
//!   rank. Without the parasitic loss that is the familiar rule (α: two pressures, β: two
//!   loads, both: three conditions not on a line in (ln P, ln Z)); with it each exponent
//!   needs one condition more, because the rig's loss absorbs one direction.
//!
//! An exponent that fails is fixed at its typical value ([`ExponentSearch::typical_alpha`],
//! [`ExponentSearch::typical_beta`]) with an `exponent_unidentifiable` warning, and every
//! other value is conditional on that assumption.
//!
//! # Adequacy
//!
//! The inner drum fit's checks (lack of fit, residual structure, influence) run on the
//! final fit. In addition each condition is tested against the scaling: its own scale
//! column (its runs' fitted tyre force) is added to the final design and tested by the t
//! (single-column F) test, and its departure δ_j is expressed relative to the law the other
//! conditions follow. A condition with `p < 10⁻³ / m` (Bonferroni over the m conditions
//! tested) and `|δ_j| > 2 %` raises `condition_off_scaling`; the test is sequential (the
//! worst condition is freed and the others tested again), so that one bad condition does
//! not make its neighbours look off. A flagged condition's δ is then measured against a
//! second fit of the law without the flagged conditions, since the linear test reads it off
//! a fit that the condition itself distorts.
//!
//! # MERF and SMERF
//!
//! [`merf`] is the distance-weighted mean force over a speed schedule,
//! `∫ Fr(V(t)) V dt / ∫ V dt`, by the trapezoid rule on the schedule's samples. SMERF is MERF
//! at the standard reference condition over the EPA urban (UDDS) and highway (HWFET)
//! cycles ([`Cycle::udds`], [`Cycle::hwfet`]), combined 55 % urban / 45 % highway.

use serde::{Deserialize, Serialize};
use statrs::distribution::{ContinuousCDF, FisherSnedecor, StudentsT};
use utoipa::ToSchema;

use super::design::{Design, Term};
use super::setup::{self, LoadDesign, RunData, Setup};
use super::{
    CoastdownFitError, CoastdownRun, DISTINCT_LOAD_RATIO, DrumOptions, DrumRig, RssSummary, Solved,
    drum_rss, finish, identify, shapes, solve,
};
use crate::estimate::lsq::{LsqOptions, student_t_95, weighted_lsq};
use crate::estimate::report::{FitReport, ModelDetails, NamedMatrix, Warning, WarningCode};

/// Model name of J2452 fits.
pub const J2452_MODEL_NAME: &str = "sae_j2452_coastdown";
/// Version of the J2452 estimator; stored with every fit.
pub const J2452_MODEL_VERSION: &str = "j2452-effective-load/1";
/// Default reference speed, m/s (80 km/h, the speed of J2452's single-point values).
pub const DEFAULT_REFERENCE_SPEED_M_S: f64 = 80.0 / 3.6;
/// Typical pressure exponent α of passenger-car tyres. *Typical*, an engineering
/// rule-of-thumb value, not taken from the text of J2452: it is used only when the
/// conditions cannot identify α, and every value is then conditional on it.
pub const TYPICAL_ALPHA: f64 = -0.4;
/// Typical load exponent β of passenger-car tyres (*typical*, as [`TYPICAL_ALPHA`]).
pub const TYPICAL_BETA: f64 = 0.85;
/// Weight of the urban cycle in the combined SMERF (the EPA's 55 % city / 45 % highway
/// split of combined fuel economy; the highway weight is `1 − SMERF_URBAN_WEIGHT`).
pub const SMERF_URBAN_WEIGHT: f64 = 0.55;
/// Runs whose pressures and loads both agree within this ratio are one condition.
const SAME_CONDITION_RATIO: f64 = 1.01;
/// Family-wise significance of the per-condition scaling test (Bonferroni-divided by the
/// number of conditions tested).
const OFF_SCALING_P: f64 = 1e-3;
/// Smallest relative departure from the scaling worth a warning: with many samples a
/// 0.5 % departure can be "significant" and still well inside a lab's repeatability.
const OFF_SCALING_MIN: f64 = 0.02;
/// Position within the search range, as a fraction of its width, below which an estimate
/// counts as at the bound.
const AT_BOUND_FRACTION: f64 = 0.01;
/// One mile per hour in m/s (exact).
const MPH_M_S: f64 = 0.447_04;

/// One run of a J2452 series: a drum coast-down at the run's load (`run.load_n`) and the
/// tyre's inflation pressure.
#[derive(Debug, Clone)]
pub struct J2452Run<'a> {
    /// The coast-down (times, speeds, load Z, time since warm-up, …), as for [`super::fit_drum`].
    pub run: CoastdownRun<'a>,
    /// Inflation pressure P, kPa (the pressure the lab's practice controls; J2452 sets a
    /// capped pressure, see `docs/j2452.md`).
    pub pressure_kpa: f64,
}

fn default_reference_speed() -> f64 {
    DEFAULT_REFERENCE_SPEED_M_S
}

/// The reference condition `(P_ref, Z_ref, V_ref)` the coefficients are expressed at and
/// the single numbers are evaluated at. For J2452's standard reference condition pass its
/// load and pressure (see `docs/j2452.md`: a fixed fraction of the tyre's maximum load and
/// a pressure tied to its base inflation pressure).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ReferenceCondition {
    /// Reference inflation pressure P_ref, kPa.
    pub pressure_kpa: f64,
    /// Reference load Z_ref, N.
    pub load_n: f64,
    /// Reference speed V_ref, m/s (80 km/h when not given).
    #[serde(default = "default_reference_speed")]
    pub speed_m_s: f64,
}

impl ReferenceCondition {
    /// A reference condition at `pressure_kpa` and `load_n`, at 80 km/h.
    pub fn new(pressure_kpa: f64, load_n: f64) -> Self {
        Self {
            pressure_kpa,
            load_n,
            speed_m_s: DEFAULT_REFERENCE_SPEED_M_S,
        }
    }

    /// The effective load `w = (P / P_ref)^α (Z / Z_ref)^β Z_ref`, N: the load at which the
    /// reference Cr polynomial gives the force at `(P, Z)`. Zero for a lifted run (`Z = 0`).
    pub fn effective_load_n(&self, pressure_kpa: f64, load_n: f64, alpha: f64, beta: f64) -> f64 {
        match self.log_ratios(pressure_kpa, load_n) {
            (x, Some(y)) => self.load_n * (alpha * x + beta * y).exp(),
            (_, None) => 0.0,
        }
    }

    /// `(ln(P / P_ref), ln(Z / Z_ref))`, the second `None` for a lifted run (`Z = 0`).
    fn log_ratios(&self, pressure_kpa: f64, load_n: f64) -> (f64, Option<f64>) {
        let y = (load_n > 0.0).then(|| (load_n / self.load_n).ln());
        ((pressure_kpa / self.pressure_kpa).ln(), y)
    }
}

/// How the exponents are searched, and the typical values an unidentifiable exponent is
/// fixed at.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct ExponentSearch {
    /// Search range of the pressure exponent α `[lo, hi]`.
    pub alpha_range: [f64; 2],
    /// Search range of the load exponent β `[lo, hi]`.
    pub beta_range: [f64; 2],
    /// Grid points of α across its range (at least 3).
    pub alpha_grid_points: usize,
    /// Grid points of β across its range (at least 3).
    pub beta_grid_points: usize,
    /// Value α is fixed at when the conditions cannot identify it (*typical*, see
    /// [`TYPICAL_ALPHA`]); also where the identifiability rules are evaluated.
    pub typical_alpha: f64,
    /// Value β is fixed at when the conditions cannot identify it (*typical*).
    pub typical_beta: f64,
    /// The refinement stops when the exponents are known to this (absolute) precision.
    pub tolerance: f64,
}

impl Default for ExponentSearch {
    fn default() -> Self {
        Self {
            alpha_range: [-1.0, 0.3],
            beta_range: [0.5, 1.5],
            alpha_grid_points: 7,
            beta_grid_points: 6,
            typical_alpha: TYPICAL_ALPHA,
            typical_beta: TYPICAL_BETA,
            tolerance: 1e-4,
        }
    }
}

/// Options of a J2452 fit: the drum fit's options (transient, speed terms, parasitic
/// loss, speed noise), the reference condition and the exponent search.
///
/// The drum options' ISO information (`tyre`, used only for the warm-up check here) gives
/// no ISO value, and a stored parasitic calibration is not subtracted (`docs/j2452.md`).
#[derive(Debug, Clone, PartialEq, Serialize, ToSchema)]
pub struct J2452Options {
    /// Options of the inner drum fit.
    pub drum: DrumOptions,
    /// Reference condition of the coefficients and single numbers.
    pub reference: ReferenceCondition,
    /// Exponent search.
    pub search: ExponentSearch,
}

impl J2452Options {
    /// Default drum options and search at `reference`.
    pub fn new(reference: ReferenceCondition) -> Self {
        Self {
            drum: DrumOptions::default(),
            reference,
            search: ExponentSearch::default(),
        }
    }
}

/// A value with its standard error and 95 % interval `value ± t_{0.975, n−p} se`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Estimate {
    /// Value.
    pub value: f64,
    /// Standard error.
    pub std_error: f64,
    /// 95 % interval `[lo, hi]`.
    pub ci95: [f64; 2],
}

/// A J2452 exponent: fitted (with its uncertainty) or fixed at its typical value.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ExponentEstimate {
    /// Estimate, or the typical value it was fixed at.
    pub value: f64,
    /// Whether the data determined it; `false`: fixed (an assumption, see the warnings).
    pub fitted: bool,
    /// Standard error (Gauss–Newton); absent when fixed or when its column was dropped.
    pub std_error: Option<f64>,
    /// 95 % interval; absent as the standard error.
    pub ci95: Option<[f64; 2]>,
    /// Whether the estimate lies at the edge of the search range (`exponent_at_search_bound`).
    pub at_search_bound: bool,
}

/// The steady-state force and Cr at the reference condition.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct ReferenceValues {
    /// The reference condition.
    pub condition: ReferenceCondition,
    /// `Fr = Z_ref (A + B v + C v²)` at `V_ref`, N.
    pub force_n: Estimate,
    /// `Cr = A + B v + C v²` at `V_ref`.
    pub cr: Estimate,
}

/// Mean equivalent rolling force over the EPA urban and highway cycles at one condition
/// (SMERF when the condition is the standard reference condition).
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct MerfValues {
    /// Inflation pressure, kPa.
    pub pressure_kpa: f64,
    /// Load, N.
    pub load_n: f64,
    /// MERF over the UDDS (urban), N.
    pub urban_n: Estimate,
    /// MERF over the HWFET (highway), N.
    pub highway_n: Estimate,
    /// `w_u MERF_urban + (1 − w_u) MERF_highway`, N.
    pub combined_n: Estimate,
    /// Urban weight w_u of `combined_n` ([`SMERF_URBAN_WEIGHT`]).
    pub urban_weight: f64,
}

/// J2452's own coefficients: `Fr [N] = P[kPa]^α Z[N]^β (a + b V + c V²)` with V in km/h
/// ([`to_j2452_units`]), with their covariance by the delta method.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct J2452Coefficients {
    /// Pressure exponent α.
    pub alpha: f64,
    /// Load exponent β.
    pub beta: f64,
    /// a, N / (kPa^α N^β).
    pub a: f64,
    /// b, N h / (km kPa^α N^β).
    pub b: f64,
    /// c, N h² / (km² kPa^α N^β).
    pub c: f64,
    /// Covariance of `[alpha, beta, a, b, c]` (a fixed exponent has zero variance).
    pub covariance: NamedMatrix,
}

/// What the fit found for one condition.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ConditionSummary {
    /// Condition index (order of first appearance).
    pub index: usize,
    /// Mean inflation pressure of its runs, kPa.
    pub pressure_kpa: f64,
    /// Mean load of its runs, N.
    pub load_n: f64,
    /// Indices of its runs (request order).
    pub runs: Vec<usize>,
    /// Effective load `w` at the fitted exponents, N.
    pub effective_load_n: f64,
    /// Root mean square of its runs' speed residuals, m/s.
    pub rmse_speed_m_s: f64,
    /// Relative departure δ of its tyre force from the `P^α Z^β` scaling the other
    /// conditions follow (its "mean residual": the runs' energies absorb any mean energy
    /// residual, so the departure is expressed as a work ratio − 1). For a flagged condition
    /// it is measured against a refit without the flagged conditions (that law's own
    /// uncertainty not included); otherwise it is the linearised estimate of the test.
    /// Absent when the other conditions cannot check it (too few conditions, or a lifted
    /// run).
    pub scaling_deviation: Option<Estimate>,
    /// Two-sided p-value of δ = 0 (F test of the condition's scale column).
    pub scaling_p_value: Option<f64>,
    /// Whether `condition_off_scaling` was raised for it.
    pub off_scaling: bool,
}

/// The weighted-RSS profile over the exponent grid.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct ExponentProfile {
    /// α grid (one point, the fixed value, when α is not fitted).
    pub alpha: Vec<f64>,
    /// β grid.
    pub beta: Vec<f64>,
    /// Weighted RSS at each `(alpha[i], beta[j])`, rows by α; absent where the inner fit
    /// failed.
    pub rss: Vec<Vec<Option<f64>>>,
    /// RSS at the refined optimum.
    pub rss_min: f64,
    /// Residual degrees of freedom of the full model (exponents counted); absent when no
    /// exponent is fitted.
    pub dof: Option<usize>,
    /// Threshold of the joint 95 % profile region of the fitted exponents,
    /// `RSS(α, β) − RSS_min ≤ k s² F_{k, n−p−k}(0.95)` (k fitted exponents): drawn on the
    /// grid, it shows the shape of their uncertainty beyond the linearised covariance.
    pub delta_rss_95: Option<f64>,
    /// Inner drum fits made (grid and refinement).
    pub inner_fits: usize,
}

/// The result of a J2452 fit: the campaign's values ([`J2452Summary`]) and the inner drum
/// fit they came from.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct J2452Report {
    /// [`J2452_MODEL_NAME`].
    pub model: String,
    /// The exponents, the reference values, MERF, the per-condition summaries and the
    /// profile. Its covariance holds `alpha`, `beta` (the fitted ones) and `a`, `b`, `c`
    /// (the reference Cr polynomial, SI units), including the exponents' uncertainty.
    #[serde(flatten)]
    pub summary: J2452Summary,
    /// The inner drum fit at the optimum: `a`, `b`, `c` are the reference condition's Cr
    /// polynomial, p0, p1, p2 the rig's loss, and every `load_n` in it is an effective
    /// load. Its covariance also holds `alpha` and `beta` (as Gauss–Newton steps).
    pub drum: FitReport,
    /// Warnings of the J2452 layer, then the inner drum fit's (`drum.warnings`).
    pub warnings: Vec<Warning>,
}

/// What a J2452 campaign fit asks for, as a drum fit's option (`options.j2452`): the
/// reference condition, with the default exponent search.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct J2452Settings {
    /// Reference inflation pressure P_ref, kPa.
    pub reference_pressure_kpa: f64,
    /// Reference load Z_ref, N.
    pub reference_load_n: f64,
    /// Reference speed, km/h (80 when absent).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub reference_speed_kmh: Option<f64>,
}

impl J2452Settings {
    /// The reference condition in SI.
    pub fn reference(&self) -> ReferenceCondition {
        ReferenceCondition {
            speed_m_s: self
                .reference_speed_kmh
                .map_or(DEFAULT_REFERENCE_SPEED_M_S, |v| v / 3.6),
            ..ReferenceCondition::new(self.reference_pressure_kpa, self.reference_load_n)
        }
    }
}

/// A J2452 report without its inner drum fit (which a stored fit carries as its report):
/// what a drum fit's details add for a campaign.
#[derive(Debug, Clone, Serialize, Deserialize, ToSchema)]
pub struct J2452Summary {
    /// [`J2452_MODEL_VERSION`].
    pub model_version: String,
    /// Pressure exponent α.
    pub alpha: ExponentEstimate,
    /// Load exponent β.
    pub beta: ExponentEstimate,
    /// Covariance of the exponents and the reference Cr polynomial.
    pub covariance: NamedMatrix,
    /// Force and Cr at the reference condition.
    pub at_reference: ReferenceValues,
    /// MERF over UDDS and HWFET at the reference condition.
    pub merf: MerfValues,
    /// The model in J2452's own units.
    pub j2452_coefficients: J2452Coefficients,
    /// Per-condition summaries.
    pub conditions: Vec<ConditionSummary>,
    /// The RSS profile over the exponents.
    pub profile: ExponentProfile,
    /// How the uncertainties were computed.
    pub uncertainty_note: String,
}

impl J2452Report {
    /// The inner drum fit (with the J2452 layer's warnings) and the rest.
    pub fn into_parts(self) -> (FitReport, J2452Summary, Vec<Warning>) {
        (self.drum, self.summary, self.warnings)
    }

    /// Whether a warning with `code` was raised.
    pub fn has_warning(&self, code: WarningCode) -> bool {
        self.warnings.iter().any(|w| w.code == code)
    }

    /// `θ = (α, β, A, B, C)` with the covariance of those estimated.
    fn theta(&self) -> Theta {
        Theta::new(
            [self.summary.alpha.value, self.summary.beta.value],
            &self.drum,
            &self.summary.covariance,
            self.summary.at_reference.condition,
        )
    }

    /// Steady-state rolling-resistance force at `(P, Z)` and speed `v`, N, with its
    /// standard error (delta method over α, β, A, B, C):
    /// `Fr = w(P, Z) (A + B v + C v²)`, `∂Fr/∂α = ln(P/P_ref) Fr`, `∂Fr/∂β = ln(Z/Z_ref) Fr`.
    pub fn force_at(&self, pressure_kpa: f64, load_n: f64, speed_m_s: f64) -> Estimate {
        self.theta().force(pressure_kpa, load_n, speed_m_s)
    }

    /// MERF over `cycle` at `(P, Z)`, N, with its standard error: MERF is linear in the Cr
    /// polynomial, `w(P, Z) (A + B m₁ + C m₂)` with `m_k = merf(v ↦ v^k, cycle)`, so the
    /// delta method is exact in A, B, C and linearised in α, β.
    pub fn merf_at(&self, cycle: &Cycle, pressure_kpa: f64, load_n: f64) -> Estimate {
        self.theta()
            .scaled(pressure_kpa, load_n, cycle_moments(cycle))
    }

    /// MERF over UDDS and HWFET at `(P, Z)`, and their combination
    /// `w_u MERF_urban + (1 − w_u) MERF_highway` ([`SMERF_URBAN_WEIGHT`]), whose standard
    /// error follows from the joint gradient (the two MERFs are strongly correlated).
    pub fn merf_epa(&self, pressure_kpa: f64, load_n: f64) -> MerfValues {
        self.theta().merf_epa(pressure_kpa, load_n)
    }
}

/// `θ = (α, β, A, B, C)` with covariance, for derived values.
struct Theta {
    values: Vec<f64>,
    cov: Vec<Vec<f64>>,
    t: f64,
    reference: ReferenceCondition,
}

impl Theta {
    /// θ from the exponents' values, the drum fit's `a`, `b`, `c` (an unfitted speed term
    /// is 0) and the covariance `cov` over (some of) the names `alpha beta a b c`; absent
    /// entries (a fixed exponent, an unfitted term) have no variance.
    fn new(
        exponents: [f64; 2],
        drum: &FitReport,
        cov: &NamedMatrix,
        reference: ReferenceCondition,
    ) -> Self {
        let names = ["alpha", "beta", "a", "b", "c"];
        let mut values = exponents.to_vec();
        values.extend(
            names[2..]
                .iter()
                .map(|n| drum.parameter(n).map_or(0.0, |p| p.value)),
        );
        let index: Vec<Option<usize>> = names
            .iter()
            .map(|n| cov.names.iter().position(|m| m == n))
            .collect();
        let cov = (0..5)
            .map(|i| {
                (0..5)
                    .map(|j| match (index[i], index[j]) {
                        (Some(a), Some(b)) => cov.matrix[a][b],
                        _ => 0.0,
                    })
                    .collect()
            })
            .collect();
        Self {
            values,
            cov,
            t: student_t_95(drum.diagnostics.dof.max(1)),
            reference,
        }
    }

    /// Steady-state force at `(P, Z, v)` ([`J2452Report::force_at`]).
    fn force(&self, pressure_kpa: f64, load_n: f64, v: f64) -> Estimate {
        self.scaled(pressure_kpa, load_n, [1.0, v, v * v])
    }

    /// `Cr = A + B v + C v²` at speed `v`.
    fn cr(&self, v: f64) -> Estimate {
        let g = [0.0, 0.0, 1.0, v, v * v];
        let value = (2..5).map(|i| g[i] * self.values[i]).sum();
        self.estimate(value, &g)
    }

    /// [`J2452Report::merf_epa`].
    fn merf_epa(&self, pressure_kpa: f64, load_n: f64) -> MerfValues {
        let (mu, mh) = (
            cycle_moments(&Cycle::udds()),
            cycle_moments(&Cycle::hwfet()),
        );
        let wu = SMERF_URBAN_WEIGHT;
        let combined: [f64; 3] = std::array::from_fn(|k| wu * mu[k] + (1.0 - wu) * mh[k]);
        MerfValues {
            pressure_kpa,
            load_n,
            urban_n: self.scaled(pressure_kpa, load_n, mu),
            highway_n: self.scaled(pressure_kpa, load_n, mh),
            combined_n: self.scaled(pressure_kpa, load_n, combined),
            urban_weight: wu,
        }
    }

    /// `w(P, Z) (A g₀ + B g₁ + C g₂)` with its delta-method standard error: the force at a
    /// speed (`g = [1, v, v²]`) or a MERF (`g` the cycle's moments) at a condition.
    fn scaled(&self, pressure_kpa: f64, load_n: f64, g: [f64; 3]) -> Estimate {
        let [alpha, beta, a, b, c] = [0, 1, 2, 3, 4].map(|i| self.values[i]);
        let w = self
            .reference
            .effective_load_n(pressure_kpa, load_n, alpha, beta);
        let value = w * (a * g[0] + b * g[1] + c * g[2]);
        let (x, y) = self.reference.log_ratios(pressure_kpa, load_n);
        let gradient = [
            x * value,
            y.map_or(0.0, |y| y * value),
            w * g[0],
            w * g[1],
            w * g[2],
        ];
        self.estimate(value, &gradient)
    }

    fn estimate(&self, value: f64, gradient: &[f64; 5]) -> Estimate {
        let var: f64 = (0..5)
            .flat_map(|i| (0..5).map(move |j| (i, j)))
            .map(|(i, j)| gradient[i] * self.cov[i][j] * gradient[j])
            .sum();
        estimate(value, var.max(0.0).sqrt(), self.t)
    }
}

fn estimate(value: f64, std_error: f64, t: f64) -> Estimate {
    Estimate {
        value,
        std_error,
        ci95: [value - t * std_error, value + t * std_error],
    }
}

/// J2452's own coefficients `[a, b, c]` of `Fr [N] = P[kPa]^α Z[N]^β (a + b V + c V²)`, V in
/// km/h, from the reference-condition form `Fr = (P/P_ref)^α (Z/Z_ref)^β Z_ref (A + B v +
/// C v²)`, v in m/s (`cr = [A, B, C]` in SI units):
///
/// ```text
/// K = Z_ref^(1−β) P_ref^(−α),   a = K A,   b = K B / 3.6,   c = K C / 3.6²
/// ```
///
/// ```
/// use rrlab::estimate::coastdown::j2452::{ReferenceCondition, to_j2452_units};
///
/// let reference = ReferenceCondition::new(240.0, 4000.0);
/// let (alpha, beta, cr) = (-0.4, 0.9, [0.009, 2e-5, 1e-6]);
/// let [a, b, c] = to_j2452_units(&reference, alpha, beta, cr);
/// // 200 kPa, 5000 N, 90 km/h both ways.
/// let v = 90.0 / 3.6;
/// let ours = reference.effective_load_n(200.0, 5000.0, alpha, beta) * (cr[0] + cr[1] * v + cr[2] * v * v);
/// let theirs = 200f64.powf(alpha) * 5000f64.powf(beta) * (a + b * 90.0 + c * 90.0 * 90.0);
/// assert!((ours / theirs - 1.0).abs() < 1e-12);
/// ```
pub fn to_j2452_units(
    reference: &ReferenceCondition,
    alpha: f64,
    beta: f64,
    cr: [f64; 3],
) -> [f64; 3] {
    let k = j2452_scale(reference, alpha, beta);
    [k * cr[0], k * cr[1] / 3.6, k * cr[2] / (3.6 * 3.6)]
}

/// `K = Z_ref^(1−β) P_ref^(−α)` of [`to_j2452_units`].
fn j2452_scale(reference: &ReferenceCondition, alpha: f64, beta: f64) -> f64 {
    reference.load_n.powf(1.0 - beta) * reference.pressure_kpa.powf(-alpha)
}

/// [`J2452Coefficients`] with the delta-method covariance of `[α, β, a, b, c]`
/// (`∂a/∂α = −ln P_ref · a`, `∂a/∂β = −ln Z_ref · a`, `∂a/∂A = K`, and so on).
fn j2452_coefficients(theta: &Theta) -> J2452Coefficients {
    let [alpha, beta] = [theta.values[0], theta.values[1]];
    let cr = [theta.values[2], theta.values[3], theta.values[4]];
    let reference = &theta.reference;
    let abc = to_j2452_units(reference, alpha, beta, cr);
    let k = j2452_scale(reference, alpha, beta);
    let unit = [1.0, 1.0 / 3.6, 1.0 / (3.6 * 3.6)];
    let (lp, lz) = (reference.pressure_kpa.ln(), reference.load_n.ln());
    let mut jac = vec![vec![0.0; 5]; 5];
    jac[0][0] = 1.0;
    jac[1][1] = 1.0;
    for i in 0..3 {
        jac[2 + i][0] = -lp * abc[i];
        jac[2 + i][1] = -lz * abc[i];
        jac[2 + i][2 + i] = k * unit[i];
    }
    let cov: Vec<Vec<f64>> = (0..5)
        .map(|i| {
            (0..5)
                .map(|j| {
                    (0..5)
                        .flat_map(|p| (0..5).map(move |q| (p, q)))
                        .map(|(p, q)| jac[i][p] * theta.cov[p][q] * jac[j][q])
                        .sum()
                })
                .collect()
        })
        .collect();
    J2452Coefficients {
        alpha,
        beta,
        a: abc[0],
        b: abc[1],
        c: abc[2],
        covariance: NamedMatrix {
            names: ["alpha", "beta", "a", "b", "c"].map(String::from).to_vec(),
            matrix: cov,
        },
    }
}

/// A speed schedule: speed against time, sampled (the EPA schedules at 1 Hz).
#[derive(Debug, Clone, PartialEq)]
pub struct Cycle {
    /// Name (`udds`, `hwfet`, or the caller's).
    pub name: String,
    /// Times, s (increasing).
    pub time_s: Vec<f64>,
    /// Speeds, m/s.
    pub speed_m_s: Vec<f64>,
}

impl Cycle {
    /// The EPA Urban Dynamometer Driving Schedule (UDDS, FTP-72): 1369 s, 7.45 mi
    /// (11.99 km), shipped in `cycles/udds.csv` (1 Hz, mph; its header names the source).
    pub fn udds() -> Self {
        Self::from_mph_csv("udds", include_str!("cycles/udds.csv"))
            .expect("the shipped UDDS schedule parses (tested)")
    }

    /// The EPA Highway Fuel Economy Test schedule (HWFET): 765 s, 10.26 mi (16.5 km),
    /// shipped in `cycles/hwfet.csv`.
    pub fn hwfet() -> Self {
        Self::from_mph_csv("hwfet", include_str!("cycles/hwfet.csv"))
            .expect("the shipped HWFET schedule parses (tested)")
    }

    /// A schedule from CSV text with `#` comment lines, a `time_s,speed_mph` header and one
    /// `time, speed` row per sample; an error names the first bad line.
    pub fn from_mph_csv(name: &str, text: &str) -> Result<Self, String> {
        let mut time_s = Vec::new();
        let mut speed_m_s = Vec::new();
        let mut header = false;
        for (i, line) in text.lines().enumerate() {
            let line = line.trim();
            if line.is_empty() || line.starts_with('#') {
                continue;
            }
            if !header {
                if line != "time_s,speed_mph" {
                    return Err(format!(
                        "line {}: expected the header time_s,speed_mph",
                        i + 1
                    ));
                }
                header = true;
                continue;
            }
            let parsed = line.split_once(',').and_then(|(t, v)| {
                Some((t.trim().parse::<f64>().ok()?, v.trim().parse::<f64>().ok()?))
            });
            match parsed {
                Some((t, v)) if t.is_finite() && v.is_finite() && v >= 0.0 => {
                    if time_s.last().is_some_and(|&last| t <= last) {
                        return Err(format!("line {}: times must increase", i + 1));
                    }
                    time_s.push(t);
                    speed_m_s.push(v * MPH_M_S);
                }
                _ => return Err(format!("line {}: expected time_s,speed_mph", i + 1)),
            }
        }
        if time_s.len() < 2 {
            return Err("a schedule needs at least two samples".into());
        }
        Ok(Self {
            name: name.to_string(),
            time_s,
            speed_m_s,
        })
    }

    /// Duration, s.
    pub fn duration_s(&self) -> f64 {
        match (self.time_s.first(), self.time_s.last()) {
            (Some(a), Some(b)) => b - a,
            _ => 0.0,
        }
    }

    /// Distance `∫ V dt` by the trapezoid rule, m.
    pub fn distance_m(&self) -> f64 {
        trapezoid(&self.time_s, &self.speed_m_s)
    }
}

/// `Σ ½ (f_k + f_{k+1}) (t_{k+1} − t_k)`.
fn trapezoid(t: &[f64], f: &[f64]) -> f64 {
    t.windows(2)
        .zip(f.windows(2))
        .map(|(t, f)| 0.5 * (f[0] + f[1]) * (t[1] - t[0]))
        .sum()
}

/// Mean equivalent rolling force over a speed schedule: the distance-weighted mean
///
/// ```text
/// MERF = ∫ Fr(V(t)) V(t) dt / ∫ V(t) dt
/// ```
///
/// (the energy the tyre dissipates over the schedule per distance travelled; standing
/// time costs nothing), `force` taking the speed in m/s. Both integrals use the trapezoid
/// rule on the schedule's samples (of the product `Fr(V) V`); for a schedule that starts
/// and ends at rest with a uniform step, as the EPA ones do, that equals the rectangle
/// rule `Σ Fr(V_k) V_k / Σ V_k`. A schedule that never moves gives NaN.
///
/// ```
/// use rrlab::estimate::coastdown::j2452::{Cycle, merf};
///
/// let udds = Cycle::udds();
/// assert!((merf(|_| 42.0, &udds) - 42.0).abs() < 1e-9);
/// ```
pub fn merf(force: impl Fn(f64) -> f64, cycle: &Cycle) -> f64 {
    let work: Vec<f64> = cycle.speed_m_s.iter().map(|&v| force(v) * v).collect();
    let distance = cycle.distance_m();
    if distance > 0.0 {
        trapezoid(&cycle.time_s, &work) / distance
    } else {
        f64::NAN
    }
}

/// `[merf(1), merf(v), merf(v²)]`: MERF of the Cr polynomial is `A m₀ + B m₁ + C m₂`.
fn cycle_moments(cycle: &Cycle) -> [f64; 3] {
    [
        merf(|_| 1.0, cycle),
        merf(|v| v, cycle),
        merf(|v| v * v, cycle),
    ]
}

/// Runs at one (pressure, load).
#[derive(Debug, Clone)]
struct Condition {
    pressure_kpa: f64,
    load_n: f64,
    runs: Vec<usize>,
}

impl Condition {
    fn lifted(&self) -> bool {
        self.load_n <= 0.0
    }
}

/// Groups runs whose pressures and loads agree within 1 % (loads of 0 with loads of 0),
/// in order of first appearance; each condition's P and Z are its runs' means.
fn group_conditions(runs: &[J2452Run<'_>]) -> Vec<Condition> {
    let same = |a: f64, b: f64| {
        (a <= 0.0 && b <= 0.0)
            || (a > 0.0 && b > 0.0 && (a / b).ln().abs() < SAME_CONDITION_RATIO.ln())
    };
    let mut out: Vec<Condition> = Vec::new();
    for (i, r) in runs.iter().enumerate() {
        let (p, z) = (r.pressure_kpa, r.run.load_n);
        let first = |c: &Condition| (runs[c.runs[0]].pressure_kpa, runs[c.runs[0]].run.load_n);
        match out.iter_mut().find(|c| {
            let (p0, z0) = first(c);
            same(z, z0) && (z <= 0.0 || same(p, p0))
        }) {
            Some(c) => c.runs.push(i),
            None => out.push(Condition {
                pressure_kpa: p,
                load_n: z,
                runs: vec![i],
            }),
        }
    }
    for c in &mut out {
        let k = c.runs.len() as f64;
        c.pressure_kpa = c.runs.iter().map(|&i| runs[i].pressure_kpa).sum::<f64>() / k;
        c.load_n = c.runs.iter().map(|&i| runs[i].run.load_n).sum::<f64>() / k;
    }
    out
}

/// Levels among `values` (positive) more than 5 % apart (the drum's distinct-load rule).
fn distinct_levels(values: impl Iterator<Item = f64>) -> usize {
    let mut v: Vec<f64> = values.collect();
    v.sort_by(f64::total_cmp);
    let mut levels = 0;
    let mut start = f64::NAN;
    for x in v {
        if start.is_nan() || x > start * DISTINCT_LOAD_RATIO {
            levels += 1;
            start = x;
        }
    }
    levels
}

/// Which exponents the conditions identify (module docs), with the warnings of those that
/// are fixed.
fn free_exponents(
    conditions: &[Condition],
    reference: &ReferenceCondition,
    search: &ExponentSearch,
    parasitic: bool,
    warnings: &mut Vec<Warning>,
) -> (bool, bool) {
    let loaded = || conditions.iter().filter(|c| !c.lifted());
    let n_pressures = distinct_levels(loaded().map(|c| c.pressure_kpa));
    let n_loads = distinct_levels(loaded().map(|c| c.load_n));
    let (a0, b0) = (search.typical_alpha, search.typical_beta);
    let rows: Vec<[f64; 4]> = conditions
        .iter()
        .map(|c| {
            let w = reference.effective_load_n(c.pressure_kpa, c.load_n, a0, b0) / reference.load_n;
            let (x, y) = reference.log_ratios(c.pressure_kpa, c.load_n);
            [w, 1.0, w * x, y.map_or(0.0, |y| w * y)]
        })
        .collect();
    // Columns: 0 = tyre level, 1 = parasitic (when fitted), 2 = α, 3 = β.
    let base: Vec<usize> = if parasitic { vec![0, 1] } else { vec![0] };
    let rank_with = |extra: &[usize]| {
        let cols: Vec<usize> = base.iter().chain(extra).copied().collect();
        let m: Vec<Vec<f64>> = rows
            .iter()
            .map(|r| cols.iter().map(|&j| r[j]).collect())
            .collect();
        identify::structural_rank(&m) == cols.len()
    };
    let mut alpha = n_pressures >= 2 && rank_with(&[2]);
    let beta = n_loads >= 2 && rank_with(&[3]);
    let m = loaded().count();
    let separate = if parasitic {
        format!(
            "the {m} loaded conditions cannot separate it from the tyre's level and the rig's \
             parasitic loss (fitted): with the loss fitted, each exponent needs one condition \
             more than without it"
        )
    } else {
        format!("the {m} loaded conditions cannot separate it from the tyre's level")
    };
    if !alpha {
        let why = if n_pressures < 2 {
            "all loaded runs are at one inflation pressure (within 5 %)".to_string()
        } else {
            separate.clone()
        };
        warnings.push(fixed_warning(
            "pressure exponent α",
            a0,
            &why,
            "a condition at another pressure",
        ));
    }
    if !beta {
        let why = if n_loads < 2 {
            "all loaded runs are at one load (within 5 %)".to_string()
        } else {
            separate.clone()
        };
        warnings.push(fixed_warning(
            "load exponent β",
            b0,
            &why,
            "a condition at another load",
        ));
    }
    if alpha && beta && !rank_with(&[2, 3]) {
        alpha = false;
        let why = format!(
            "each can be estimated on its own, but the {m} loaded conditions determine only one \
             combination of α and β (they lie on a line in (ln P, ln Z), or there are too few \
             of them for both{}); β is fitted with α fixed",
            if parasitic {
                " beside the rig's parasitic loss"
            } else {
                ""
            }
        );
        warnings.push(fixed_warning(
            "pressure exponent α",
            a0,
            &why,
            "a condition off the line of the others (another pressure at the same load)",
        ));
    }
    (alpha, beta)
}

fn fixed_warning(name: &str, value: f64, why: &str, add: &str) -> Warning {
    Warning::new(
        WarningCode::ExponentUnidentifiable,
        format!(
            "the {name} is not identified by these conditions ({why}): it is fixed at the \
             typical value {value} — an assumption, not a measurement — and every value \
             transferred to the reference condition is conditional on it; add {add} to \
             measure it"
        ),
    )
}

/// Checks the options and the runs' pressures; every reason found.
fn validate(runs: &[J2452Run<'_>], options: &J2452Options) -> Vec<Warning> {
    let mut reasons = Vec::new();
    let mut bad = |ok: bool, message: String| {
        if !ok {
            reasons.push(Warning::new(WarningCode::InvalidOptions, message));
        }
    };
    let r = &options.reference;
    let positive = |v: f64| v.is_finite() && v > 0.0;
    bad(
        positive(r.pressure_kpa),
        format!(
            "reference pressure_kpa must be positive, got {}",
            r.pressure_kpa
        ),
    );
    bad(
        positive(r.load_n),
        format!("reference load_n must be positive, got {}", r.load_n),
    );
    bad(
        positive(r.speed_m_s),
        format!("reference speed_m_s must be positive, got {}", r.speed_m_s),
    );
    let s = &options.search;
    for (name, [lo, hi], points, typical) in [
        ("alpha", s.alpha_range, s.alpha_grid_points, s.typical_alpha),
        ("beta", s.beta_range, s.beta_grid_points, s.typical_beta),
    ] {
        bad(
            lo.is_finite() && hi.is_finite() && lo < hi,
            format!("{name}_range must be finite with lo < hi, got [{lo}, {hi}]"),
        );
        bad(
            (3..=101).contains(&points),
            format!("{name}_grid_points must be 3 to 101, got {points}"),
        );
        bad(
            typical.is_finite(),
            format!("typical_{name} must be finite, got {typical}"),
        );
    }
    bad(
        positive(s.tolerance),
        format!("tolerance must be positive, got {}", s.tolerance),
    );
    for (i, run) in runs.iter().enumerate() {
        if !positive(run.pressure_kpa) {
            reasons.push(Warning::new(
                WarningCode::InvalidRun,
                format!(
                    "run {i}: pressure_kpa must be positive, got {}",
                    run.pressure_kpa
                ),
            ));
        }
    }
    reasons
}

/// The runs with their log ratios and the fit's fixed choices, re-fitted at each
/// (α, β) of the profile.
struct Profiler<'a> {
    setup: Setup<'a>,
    data: Vec<RunData>,
    /// `(ln(P_r/P_ref), ln(Z_r/Z_ref))` per run (`None`: lifted).
    logs: Vec<(f64, Option<f64>)>,
    reference: ReferenceCondition,
    terms: Vec<Term>,
    box_alpha: [f64; 2],
    box_beta: [f64; 2],
    fits: usize,
}

impl Profiler<'_> {
    /// Sets every run's load to its effective load at (α, β).
    fn set_loads(&mut self, alpha: f64, beta: f64) {
        for (run, &(x, y)) in self.data.iter_mut().zip(&self.logs) {
            run.load_n = y.map_or(0.0, |y| {
                self.reference.load_n * (alpha * x + beta * y).exp()
            });
        }
    }

    /// Weighted RSS of the drum fit at (α, β); `None` when it cannot be made, +∞ outside
    /// the search box (so that the refinement stays inside).
    fn rss(&mut self, alpha: f64, beta: f64, free: (bool, bool)) -> Option<f64> {
        let outside = |v: f64, [lo, hi]: [f64; 2]| v < lo - 1e-12 || v > hi + 1e-12;
        if (free.0 && outside(alpha, self.box_alpha)) || (free.1 && outside(beta, self.box_beta)) {
            return Some(f64::INFINITY);
        }
        self.summary(alpha, beta).map(|s| s.rss)
    }

    /// The Gauss–Newton step of the free exponents at (α, β): the coefficients of their
    /// columns (`∂/∂α`, `∂/∂β` of the fitted tyre force) added to the drum fit there.
    /// `None` when a fit cannot be made or a column is dependent.
    fn gauss_newton_step(&mut self, alpha: f64, beta: f64, free: (bool, bool)) -> Option<[f64; 2]> {
        self.set_loads(alpha, beta);
        self.fits += 2;
        let plain = Design {
            runs: &self.data,
            grade_mass_kg: None,
            exponent_steps: None,
        };
        let first = solve(&self.setup, &plain, self.terms.clone(), Vec::new()).ok()?;
        let steps = exponent_columns(&plain, &first, &self.logs);
        let mut terms = first.terms.clone();
        terms.extend(exponent_terms(free));
        let design = Design {
            exponent_steps: Some(&steps),
            ..plain
        };
        let (tau, d_hat) = first
            .transient
            .as_ref()
            .map_or((1.0, 0.0), |t| (t.tau_hat, t.d_hat));
        let fit = design.solve(&terms, tau, d_hat).ok()?;
        let coefficient = |term| {
            terms
                .iter()
                .position(|t| *t == term)
                .map_or(Some(0.0), |i| fit.coefficients.get(i).copied())
        };
        let step = [coefficient(Term::AlphaStep)?, coefficient(Term::BetaStep)?];
        step.iter().all(|s| s.is_finite()).then_some(step)
    }

    /// Gauss–Newton refinement from `start` (RSS `rss`): each step is halved until the
    /// RSS does not increase; converged when an accepted step is below `tolerance` in both
    /// exponents, stalled when no step length helps (or a step cannot be computed) while
    /// the step is still larger than that.
    fn gauss_newton(
        &mut self,
        start: [f64; 2],
        rss: f64,
        free: (bool, bool),
        tolerance: f64,
    ) -> Refined {
        let (mut u, mut r) = (start, rss);
        for _ in 0..20 {
            let Some(step) = self.gauss_newton_step(u[0], u[1], free) else {
                return Refined::Stalled(u, r);
            };
            let mut length = 1.0;
            let mut accepted = None;
            for _ in 0..8 {
                let candidate = [u[0] + length * step[0], u[1] + length * step[1]];
                match self.rss(candidate[0], candidate[1], free) {
                    Some(rc) if rc <= r => {
                        accepted = Some((candidate, rc));
                        break;
                    }
                    _ => length *= 0.5,
                }
            }
            let size = length * step[0].abs().max(step[1].abs());
            match accepted {
                Some((candidate, rc)) => {
                    u = candidate;
                    r = rc;
                    if size < tolerance {
                        return Refined::Converged(u, r);
                    }
                }
                // No length lowers the RSS: at its minimum to within the step, or stuck.
                None if size < tolerance => return Refined::Converged(u, r),
                None => return Refined::Stalled(u, r),
            }
        }
        Refined::Stalled(u, r)
    }

    /// The drum fit's RSS summary at (α, β).
    fn summary(&mut self, alpha: f64, beta: f64) -> Option<RssSummary> {
        self.set_loads(alpha, beta);
        self.fits += 1;
        drum_rss(&self.setup, &self.data, &self.terms)
            .ok()
            .filter(|s| s.rss.is_finite())
    }
}

/// Where a refinement ended: converged, or stalled (to be continued by a derivative-free
/// search), at `(point, RSS)`.
enum Refined {
    Converged([f64; 2], f64),
    Stalled([f64; 2], f64),
}

/// The Gauss–Newton terms of the free exponents.
fn exponent_terms(free: (bool, bool)) -> Vec<Term> {
    [(free.0, Term::AlphaStep), (free.1, Term::BetaStep)]
        .into_iter()
        .filter_map(|(f, t)| f.then_some(t))
        .collect()
}

/// The exponents' Gauss–Newton columns `[∂/∂α, ∂/∂β]` of a solved fit: the fitted tyre
/// force of each row times its run's `ln(P_r/P_ref)`, and times `ln(Z_r/Z_ref)`.
fn exponent_columns(
    design: &Design<'_>,
    solved: &Solved,
    logs: &[(f64, Option<f64>)],
) -> [Vec<f64>; 2] {
    let tyre = tyre_force_column(design, solved);
    [
        per_run(design.runs, &tyre, |r| logs[r].0),
        per_run(design.runs, &tyre, |r| logs[r].1.unwrap_or(0.0)),
    ]
}

/// Evenly spaced points across `[lo, hi]`, or the fixed value alone.
fn grid(free: bool, [lo, hi]: [f64; 2], points: usize, fixed: f64) -> Vec<f64> {
    if free {
        (0..points)
            .map(|i| lo + (hi - lo) * i as f64 / (points - 1) as f64)
            .collect()
    } else {
        vec![fixed]
    }
}

/// Golden-section minimisation of `f` on `[a, b]` to `tolerance`; the best point seen.
fn golden_section(
    mut f: impl FnMut(f64) -> f64,
    mut a: f64,
    mut b: f64,
    tolerance: f64,
) -> (f64, f64) {
    let g = 0.5 * (5f64.sqrt() - 1.0);
    let mut c = b - g * (b - a);
    let mut d = a + g * (b - a);
    let (mut fc, mut fd) = (f(c), f(d));
    while b - a > tolerance {
        if fc < fd {
            b = d;
            d = c;
            fd = fc;
            c = b - g * (b - a);
            fc = f(c);
        } else {
            a = c;
            c = d;
            fc = fd;
            d = a + g * (b - a);
            fd = f(d);
        }
    }
    if fc < fd { (c, fc) } else { (d, fd) }
}

/// Fits the J2452 model to drum coast-downs at several loads and pressures
/// (`docs/j2452.md`): the profile over (α, β) of the drum fit at the runs' effective loads
/// `w_r = (P_r/P_ref)^α (Z_r/Z_ref)^β Z_ref`, with the Gauss–Newton uncertainty of the
/// exponents in every value, the per-condition scaling check, the value at the reference
/// condition and MERF over the EPA cycles there.
///
/// Refuses (with every reason) invalid options, rig or runs, runs at a single condition, and
/// a parasitic loss that the conditions cannot separate; warns and fixes an exponent that
/// the conditions cannot identify.
///
/// ```
/// use rrlab::estimate::coastdown::{CoastdownRun, DrumRig};
/// use rrlab::estimate::coastdown::j2452::{J2452Options, J2452Run, ReferenceCondition, fit_j2452};
/// use rrlab::sim::coastdown::{CoastdownSampling, DrumCoastdownSim, simulate_drum};
///
/// // A tyre with α = −0.4, β = 0.9 at 3 loads × 3 pressures on a light drum.
/// let reference = ReferenceCondition::new(220.0, 4000.0);
/// let mut sims = Vec::new();
/// for (k, &z) in [2500.0, 4000.0, 5500.0].iter().enumerate() {
///     for (j, &p) in [180.0, 220.0, 260.0].iter().enumerate() {
///         let w = reference.effective_load_n(p, z, -0.4, 0.9);
///         let sim = DrumCoastdownSim {
///             drum_radius_m: 0.854, drum_inertia_kg_m2: 60.0, tyre_inertia_kg_m2: 1.0,
///             tyre_rolling_radius_m: 0.31, load_n: w, a: 9e-3, b: 2e-5, c: 1.5e-6, d: 0.0,
///             tau_s: 0.0, p0_n: 6.0, p1_n_s_per_m: 0.15, p2_n_s2_per_m2: 4e-3,
///             t_since_warmup_s: 3600.0,
///             sampling: CoastdownSampling {
///                 max_step_s: 0.01,
///                 ..CoastdownSampling::kmh(110.0, 20.0, 2.0, 0.02, (3 * k + j) as u64)
///             },
///         };
///         sims.push((p, z, simulate_drum(&sim).expect("simulates")));
///     }
/// }
/// let runs: Vec<J2452Run> = sims
///     .iter()
///     .map(|(p, z, t)| J2452Run { run: CoastdownRun::new(&t.time_s, &t.speed_m_s, *z), pressure_kpa: *p })
///     .collect();
/// let rig = DrumRig {
///     drum_radius_m: 0.854, drum_inertia_kg_m2: 60.0, tyre_inertia_kg_m2: 1.0, tyre_rolling_radius_m: 0.31,
/// };
/// let report = fit_j2452(&runs, &rig, &J2452Options::new(reference)).expect("fits");
/// let alpha = report.summary.alpha;
/// assert!((alpha.value + 0.4).abs() < 3.0 * alpha.std_error.expect("fitted"));
/// ```
pub fn fit_j2452(
    runs: &[J2452Run<'_>],
    rig: &DrumRig,
    options: &J2452Options,
) -> Result<J2452Report, CoastdownFitError> {
    fit_impl(runs, rig, options, true)
}

/// [`fit_j2452`]; with `measure_departures`, a condition flagged off the scaling is measured
/// against the law of the others by a second fit without it ([`departure_from`]).
fn fit_impl(
    runs: &[J2452Run<'_>],
    rig: &DrumRig,
    options: &J2452Options,
    measure_departures: bool,
) -> Result<J2452Report, CoastdownFitError> {
    let mut reasons = validate(runs, options);
    // The ISO value belongs to ISO 28580's own condition, and a one-load calibration to the
    // drum's one-load fit: neither applies to the inner fit at effective loads.
    let inner = DrumOptions {
        settings: options.drum.settings.clone(),
        parasitic_calibration: None,
        tyre: None,
        ambient_c: options.drum.ambient_c,
    };
    let drum_runs: Vec<CoastdownRun<'_>> = runs.iter().map(|r| r.run.clone()).collect();
    let mut prepared = match setup::drum_runs(&drum_runs, rig, &inner) {
        Ok(p) if reasons.is_empty() => p,
        Ok(_) => return Err(CoastdownFitError { reasons }),
        Err(e) => {
            reasons.extend(e.reasons);
            return Err(CoastdownFitError { reasons });
        }
    };
    let reference = options.reference;
    let search = &options.search;
    let conditions = checked_conditions(runs, options, inner.parasitic)?;

    let mut j2452_warnings = Vec::new();
    if options.drum.calibration().is_some() {
        j2452_warnings.push(Warning::new(
            WarningCode::CalibrationNotUsed,
            "the J2452 fit does not subtract a stored parasitic calibration: the loss is \
             fitted from the conditions (parasitic = true) or not modelled",
        ));
    }
    let free = free_exponents(
        &conditions,
        &reference,
        search,
        inner.parasitic,
        &mut j2452_warnings,
    );

    // The load design is fixed for the whole profile: the effective loads move with the
    // exponents, and the drum's own choice from them would switch models mid-profile.
    let loads = if inner.parasitic {
        LoadDesign::Separated
    } else {
        LoadDesign::TyreOnly
    };
    let mut drum_warnings = std::mem::take(&mut prepared.warnings);
    let mut profiler = Profiler {
        setup: Setup::Drum {
            rig,
            options: &inner,
            loads,
            transient: false,
        },
        data: prepared.data,
        logs: runs
            .iter()
            .map(|r| reference.log_ratios(r.pressure_kpa, r.run.load_n))
            .collect(),
        reference,
        terms: Vec::new(),
        box_alpha: search.alpha_range,
        box_beta: search.beta_range,
        fits: 0,
    };
    profiler.set_loads(search.typical_alpha, search.typical_beta);
    let transient = inner.transient
        && identify::transient_identifiable(&profiler.data, loads, &mut drum_warnings);
    setup::warm_up_check(
        &profiler.data,
        options.drum.tyre,
        transient,
        &mut drum_warnings,
    );
    profiler.terms = identify::drum_terms(profiler.data.len(), loads, &inner, &mut drum_warnings);
    profiler.setup = Setup::Drum {
        rig,
        options: &inner,
        loads,
        transient,
    };

    let found = search_exponents(&mut profiler, search, free)?;
    let [alpha_hat, beta_hat] = found.hat;
    let bound = bound_warnings(found.hat, free, search, &mut j2452_warnings);

    // The final fit: the drum fit at the optimum, with the exponents' Gauss–Newton columns.
    profiler.set_loads(alpha_hat, beta_hat);
    let Profiler {
        setup,
        data,
        logs,
        terms,
        fits,
        ..
    } = profiler;
    let plain = Design {
        runs: &data,
        grade_mass_kg: None,
        exponent_steps: None,
    };
    let first = solve(&setup, &plain, terms.clone(), Vec::new())?;
    let steps = exponent_columns(&plain, &first, &logs);
    let mut final_terms = terms;
    final_terms.extend(exponent_terms(free));
    let design = Design {
        exponent_steps: Some(&steps),
        ..plain
    };
    let solved = solve(&setup, &design, final_terms, drum_warnings)?;
    let run_condition: Vec<usize> = (0..runs.len())
        .map(|r| {
            conditions
                .iter()
                .position(|c| c.runs.contains(&r))
                .unwrap_or(0)
        })
        .collect();
    let (mut checks, off) = scaling_checks(&design, &solved, &run_condition, conditions.len());
    // The linear test finds a bad condition, but its size is read off a fit that the
    // condition itself distorts: measure it against the law the other conditions follow.
    if measure_departures && off.contains(&true) {
        let others: Vec<J2452Run<'_>> = (0..runs.len())
            .filter(|&r| !off[run_condition[r]])
            .map(|r| runs[r].clone())
            .collect();
        if let Ok(law) = fit_impl(&others, rig, options, false) {
            for j in (0..conditions.len()).filter(|&j| off[j]) {
                let measured = departure_from(&law, &data, &logs, &conditions[j].runs);
                if let (Some(check), Some((delta, se, t95))) = (checks[j].as_mut(), measured) {
                    check.delta = delta;
                    check.se = se;
                    check.t95 = t95;
                }
            }
        }
    }
    j2452_warnings.extend(off_scaling_warnings(&conditions, &checks, &off));
    let steps_kept = (
        solved.terms.contains(&Term::AlphaStep),
        solved.terms.contains(&Term::BetaStep),
    );
    let drum = finish(&setup, &design, prepared.noise, solved);

    let t = student_t_95(drum.diagnostics.dof.max(1));
    let exponent = |free: bool, kept: bool, value: f64, name: &str, at: bool| {
        let se = (free && kept)
            .then(|| covariance_entry(&drum, name, name))
            .flatten()
            .map(|v| v.max(0.0).sqrt());
        ExponentEstimate {
            value,
            fitted: free,
            std_error: se,
            ci95: se.map(|se| [value - t * se, value + t * se]),
            at_search_bound: at,
        }
    };
    let alpha = exponent(free.0, steps_kept.0, alpha_hat, "alpha", bound.0);
    let beta = exponent(free.1, steps_kept.1, beta_hat, "beta", bound.1);
    let covariance = theta_covariance(&drum);
    let rmse = condition_rmse(&drum, &conditions);
    let summaries: Vec<ConditionSummary> = conditions
        .iter()
        .enumerate()
        .map(|(j, c)| ConditionSummary {
            index: j,
            pressure_kpa: c.pressure_kpa,
            load_n: c.load_n,
            runs: c.runs.clone(),
            effective_load_n: reference.effective_load_n(
                c.pressure_kpa,
                c.load_n,
                alpha_hat,
                beta_hat,
            ),
            rmse_speed_m_s: rmse[j],
            scaling_deviation: checks[j].as_ref().map(|c| Estimate {
                value: c.delta,
                std_error: c.se,
                ci95: [c.delta - c.t95 * c.se, c.delta + c.t95 * c.se],
            }),
            scaling_p_value: checks[j].as_ref().map(|c| c.p_value),
            off_scaling: off[j],
        })
        .collect();
    let uncertainty_note = uncertainty_note(free, steps_kept, &drum);
    let theta = Theta::new([alpha_hat, beta_hat], &drum, &covariance, reference);
    let v = reference.speed_m_s;
    let at_reference = ReferenceValues {
        condition: reference,
        force_n: theta.force(reference.pressure_kpa, reference.load_n, v),
        cr: theta.cr(v),
    };
    let merf = theta.merf_epa(reference.pressure_kpa, reference.load_n);
    let j2452_coefficients = j2452_coefficients(&theta);
    let mut warnings = j2452_warnings;
    warnings.extend(drum.warnings.iter().cloned());
    Ok(J2452Report {
        model: J2452_MODEL_NAME.to_string(),
        summary: J2452Summary {
            model_version: J2452_MODEL_VERSION.to_string(),
            alpha,
            beta,
            covariance,
            at_reference,
            merf,
            j2452_coefficients,
            conditions: summaries,
            profile: ExponentProfile {
                alpha: found.alphas,
                beta: found.betas,
                rss: found.table,
                rss_min: found.rss_min,
                dof: found.region.map(|r| r.0),
                delta_rss_95: found.region.map(|r| r.1),
                inner_fits: fits,
            },
            uncertainty_note,
        },
        drum,
        warnings,
    })
}

/// The runs' conditions, refusing a single loaded condition and, with the rig's loss
/// fitted, effective loads (at the typical exponents) within 5 % of each other.
fn checked_conditions(
    runs: &[J2452Run<'_>],
    options: &J2452Options,
    parasitic: bool,
) -> Result<Vec<Condition>, CoastdownFitError> {
    let conditions = group_conditions(runs);
    let loaded = conditions.iter().filter(|c| !c.lifted()).count();
    if loaded < 2 {
        return Err(CoastdownFitError::one(
            WarningCode::TooFewConditions,
            format!(
                "the loaded runs are at {loaded} (pressure, load) condition(s): a J2452 fit needs \
                 runs at two or more conditions (other loads and/or pressures, more than 5 % \
                 apart); fit a single condition with the drum fit"
            ),
        ));
    }
    let (reference, search) = (&options.reference, &options.search);
    let typical_w: Vec<f64> = conditions
        .iter()
        .map(|c| {
            reference.effective_load_n(
                c.pressure_kpa,
                c.load_n,
                search.typical_alpha,
                search.typical_beta,
            )
        })
        .collect();
    let w_max = typical_w.iter().copied().fold(0.0, f64::max);
    let w_min = typical_w.iter().copied().fold(f64::INFINITY, f64::min);
    if parasitic && w_max <= DISTINCT_LOAD_RATIO * w_min {
        return Err(CoastdownFitError::one(
            WarningCode::TyreParasiticInseparable,
            "the conditions' effective loads differ by less than 5 %: the rig's parasitic loss \
             cannot be separated from the tyre's; add a condition at a clearly different load \
             (or a skim run), or fit with parasitic = false when the loss is negligible",
        ));
    }
    Ok(conditions)
}

/// What the exponent search found.
struct Found {
    /// The grids and the RSS on them (the report's profile).
    alphas: Vec<f64>,
    betas: Vec<f64>,
    table: Vec<Vec<Option<f64>>>,
    /// The optimum and its RSS.
    hat: [f64; 2],
    rss_min: f64,
    /// Degrees of freedom and ΔRSS of the joint 95 % profile region.
    region: Option<(usize, f64)>,
}

/// The grid over the free exponents, then the refinement from its best point: Gauss–Newton,
/// and Nelder–Mead (golden section for one exponent) only where that stalls.
fn search_exponents(
    profiler: &mut Profiler<'_>,
    search: &ExponentSearch,
    free: (bool, bool),
) -> Result<Found, CoastdownFitError> {
    let alphas = grid(
        free.0,
        search.alpha_range,
        search.alpha_grid_points,
        search.typical_alpha,
    );
    let betas = grid(
        free.1,
        search.beta_range,
        search.beta_grid_points,
        search.typical_beta,
    );
    let table: Vec<Vec<Option<f64>>> = alphas
        .iter()
        .map(|&a| betas.iter().map(|&b| profiler.rss(a, b, free)).collect())
        .collect();
    let best = (0..alphas.len())
        .flat_map(|i| (0..betas.len()).map(move |j| (i, j)))
        .filter_map(|(i, j)| table[i][j].map(|r| (i, j, r)))
        .min_by(|x, y| x.2.total_cmp(&y.2));
    let Some((bi, bj, grid_rss)) = best else {
        return Err(CoastdownFitError::one(
            WarningCode::FitFailed,
            "the drum fit could not be made at any point of the exponent grid: check the runs",
        ));
    };
    let tol = search.tolerance;
    let start = [alphas[bi], betas[bj]];
    let refined = match free {
        (false, false) => Refined::Converged(start, grid_rss),
        _ => profiler.gauss_newton(start, grid_rss, free, tol),
    };
    let (hat, rss_min) = match refined {
        Refined::Converged(u, r) => (u, r),
        Refined::Stalled(u, r) => {
            let mut f2 = |u: [f64; 2]| profiler.rss(u[0], u[1], free).unwrap_or(f64::INFINITY);
            let (v, rv) = match free {
                (true, true) => {
                    let step = (alphas[1] - alphas[0]).min(betas[1] - betas[0]);
                    shapes::nelder_mead(&mut f2, u, 0.5 * step, r, tol)
                }
                _ => {
                    // One free exponent: half a grid step either side of where it stalled.
                    let (range, grid, k) = if free.0 {
                        (search.alpha_range, &alphas, 0)
                    } else {
                        (search.beta_range, &betas, 1)
                    };
                    let half = 0.5 * (grid[1] - grid[0]);
                    let (lo, hi) = ((u[k] - half).max(range[0]), (u[k] + half).min(range[1]));
                    let at = |x: f64| {
                        let mut p = u;
                        p[k] = x;
                        p
                    };
                    let (x, rx) = golden_section(|x| f2(at(x)), lo, hi, tol);
                    (at(x), rx)
                }
            };
            if rv < r { (v, rv) } else { (u, r) }
        }
    };
    // The joint 95 % profile region of the k fitted exponents,
    // `RSS ≤ RSS_min + k s² F_{k, n−p−k}(0.95)`, with s² of the full model.
    let k = usize::from(free.0) + usize::from(free.1);
    let at_hat = profiler.summary(hat[0], hat[1]);
    let region = at_hat.filter(|_| k > 0).and_then(|at| {
        let dof = at.n.checked_sub(at.p + k).filter(|&d| d > 0)?;
        let s2 = at.sigma2 * (at.n - at.p) as f64 / dof as f64;
        let f = FisherSnedecor::new(k as f64, dof as f64)
            .ok()?
            .inverse_cdf(0.95);
        Some((dof, k as f64 * s2 * f))
    });
    Ok(Found {
        alphas,
        betas,
        table,
        hat,
        rss_min: at_hat.map_or(rss_min, |at| at.rss.min(rss_min)),
        region,
    })
}

/// Whether each fitted exponent lies within 1 % of its search range's edge, with an
/// `exponent_at_search_bound` warning for each that does.
fn bound_warnings(
    hat: [f64; 2],
    free: (bool, bool),
    search: &ExponentSearch,
    warnings: &mut Vec<Warning>,
) -> (bool, bool) {
    let mut at = [false; 2];
    for (k, (is_free, name, [lo, hi])) in [
        (free.0, "pressure exponent α", search.alpha_range),
        (free.1, "load exponent β", search.beta_range),
    ]
    .into_iter()
    .enumerate()
    {
        let v = hat[k];
        let margin = AT_BOUND_FRACTION * (hi - lo);
        at[k] = is_free && (v - lo < margin || hi - v < margin);
        if at[k] {
            warnings.push(Warning::new(
                WarningCode::ExponentAtSearchBound,
                format!(
                    "the {name} comes out at {v:.3}, at the edge of its search range [{lo}, \
                     {hi}]: the data pull it outside the range, so neither it nor the values \
                     that depend on it can be trusted; check the runs' pressures and loads, \
                     and widen the range only if such a value is physical"
                ),
            ));
        }
    }
    (at[0], at[1])
}

/// The `condition_off_scaling` warnings of the flagged conditions.
fn off_scaling_warnings(
    conditions: &[Condition],
    checks: &[Option<ScalingCheck>],
    off: &[bool],
) -> Vec<Warning> {
    conditions
        .iter()
        .zip(checks)
        .zip(off)
        .enumerate()
        .filter_map(|(j, ((cond, check), &off))| {
            let c = check.as_ref().filter(|_| off)?;
            Some(Warning::new(
                WarningCode::ConditionOffScaling,
                format!(
                    "condition {j} ({:.0} kPa, {:.0} N; runs {:?}): its tyre force is {:+.1} % \
                     (± {:.1} %, p = {:.1e}) off the P^α Z^β scaling of the other conditions: \
                     the scaling law does not describe it, and values transferred to other \
                     conditions may be biased beyond their intervals; check that condition's \
                     pressure, load and runs (a warm-up, a pressure drift, a mislabelled run)",
                    cond.pressure_kpa,
                    cond.load_n,
                    cond.runs,
                    100.0 * c.delta,
                    100.0 * c.se,
                    c.p_value
                ),
            ))
        })
        .collect()
}

/// The covariance of `alpha`, `beta`, `a`, `b`, `c` (those in the drum fit) from it.
fn theta_covariance(drum: &FitReport) -> NamedMatrix {
    let names: Vec<String> = ["alpha", "beta", "a", "b", "c"]
        .into_iter()
        .filter(|n| drum.covariance.names.iter().any(|m| m == n))
        .map(String::from)
        .collect();
    NamedMatrix {
        matrix: names
            .iter()
            .map(|a| {
                names
                    .iter()
                    .map(|b| covariance_entry(drum, a, b).unwrap_or(0.0))
                    .collect()
            })
            .collect(),
        names,
    }
}

/// How the uncertainties were computed, for the report.
fn uncertainty_note(free: (bool, bool), kept: (bool, bool), drum: &FitReport) -> String {
    if !free.0 && !free.1 {
        return "both exponents are fixed at typical values (assumed): the standard errors are \
                those of the drum fit at the resulting effective loads and do not hold the \
                exponents' uncertainty"
            .to_string();
    }
    if (free.0 && !kept.0) || (free.1 && !kept.1) {
        return "an exponent's Gauss–Newton column was dropped: the standard errors are \
                conditional on its estimate"
            .to_string();
    }
    let both = free.0 && free.1;
    format!(
        "standard errors of the fitted exponent{} and of A, B, C, the reference values, MERF and \
         J2452's a, b, c include the exponents' uncertainty (Gauss–Newton columns at the \
         optimum of the RSS profile){}; inner drum fit: {}",
        if both { "s" } else { "" },
        if both {
            ""
        } else {
            "; the fixed exponent is an assumption"
        },
        drum_uncertainty_note(drum)
    )
}

/// The drum report's uncertainty note (its τ treatment and noise assumption).
fn drum_uncertainty_note(drum: &FitReport) -> String {
    match &drum.details {
        ModelDetails::Coastdown(d) => d.uncertainty_note.clone(),
        ModelDetails::Pendulum(_) => String::new(),
    }
}

/// `Cov(a, b)` of the drum report, by name.
fn covariance_entry(report: &FitReport, a: &str, b: &str) -> Option<f64> {
    let names = &report.covariance.names;
    let i = names.iter().position(|n| n == a)?;
    let j = names.iter().position(|n| n == b)?;
    Some(report.covariance.matrix[i][j])
}

/// Root mean square speed residual of each condition's runs, m/s.
fn condition_rmse(drum: &FitReport, conditions: &[Condition]) -> Vec<f64> {
    let ModelDetails::Coastdown(details) = &drum.details else {
        return vec![f64::NAN; conditions.len()];
    };
    conditions
        .iter()
        .map(|c| {
            let (mut sum, mut n) = (0.0, 0.0);
            for &r in &c.runs {
                if let Some(run) = details.runs.get(r) {
                    sum += run.rmse_speed_m_s.powi(2) * run.n_samples as f64;
                    n += run.n_samples as f64;
                }
            }
            if n > 0.0 { (sum / n).sqrt() } else { f64::NAN }
        })
        .collect()
}

/// The fitted tyre force's contribution to each row of the design (steady A, B, C and
/// transient D terms: all that scales with the effective load), `Σ_j β_j X_j`.
fn tyre_force_column(design: &Design<'_>, solved: &Solved) -> Vec<f64> {
    let tau = solved.transient.as_ref().map_or(1.0, |t| t.tau_hat);
    let mut out = vec![0.0; design.n()];
    for (k, term) in solved.terms.iter().enumerate() {
        if matches!(term, Term::A | Term::B | Term::C | Term::D) {
            let beta = solved.fit.coefficients[k];
            for (o, x) in out.iter_mut().zip(design.column(*term, tau, 0.0)) {
                *o += beta * x;
            }
        }
    }
    out
}

/// `column` with each run's rows multiplied by `factor(run)`.
fn per_run(data: &[RunData], column: &[f64], factor: impl Fn(usize) -> f64) -> Vec<f64> {
    let mut out = Vec::with_capacity(column.len());
    let mut start = 0;
    for (r, run) in data.iter().enumerate() {
        let f = factor(r);
        out.extend(column[start..start + run.n()].iter().map(|x| f * x));
        start += run.n();
    }
    out
}

/// The per-condition scaling test of one condition.
struct ScalingCheck {
    /// Relative departure δ of the condition's tyre force.
    delta: f64,
    /// Its standard error.
    se: f64,
    /// Two-sided p-value of δ = 0.
    p_value: f64,
    /// Signed t statistic `δ / se`.
    t: f64,
    /// `t_{0.975}` of its degrees of freedom.
    t95: f64,
}

/// The departure δ of the runs `runs` (one condition) from the law of another fit `law`,
/// with its standard error and t quantile: with that law's tyre work `T` (its Cr, exponents
/// and transient at the runs' pressures and loads) and rig work `Q` fixed, the runs'
/// energies satisfy `½ m v_k² = E_r − (1 + δ) T_k − Q_k`, a weighted linear fit in the
/// run energies E_r and δ. The law's own uncertainty is not included.
fn departure_from(
    law: &J2452Report,
    data: &[RunData],
    logs: &[(f64, Option<f64>)],
    runs: &[usize],
) -> Option<(f64, f64, f64)> {
    let value = |name: &str| law.drum.parameter(name).map_or(0.0, |p| p.value);
    let [a, b, c, p0, p1, p2, d] = ["a", "b", "c", "p0", "p1", "p2", "d"].map(value);
    let tau = law.drum.parameter("tau_s").map(|p| p.value);
    let (alpha, beta) = (law.summary.alpha.value, law.summary.beta.value);
    let z_ref = law.summary.at_reference.condition.load_n;
    let (mut rows, mut target, mut weights) = (Vec::new(), Vec::new(), Vec::new());
    for (k, &r) in runs.iter().enumerate() {
        let run = data.get(r)?;
        let w_law = logs[r]
            .1
            .map_or(0.0, |y| z_ref * (alpha * logs[r].0 + beta * y).exp());
        // The drum's transient column carries the run's current load; the law's replaces it.
        let transient: Vec<f64> = match (tau, run.t_warm) {
            (Some(tau), Some(_)) if run.load_n > 0.0 => run
                .transient(tau)
                .0
                .iter()
                .map(|x| d * x / run.load_n)
                .collect(),
            _ => vec![0.0; run.n()],
        };
        for (i, transient) in transient.iter().enumerate() {
            let tyre = w_law * (a * run.s[i] + b * run.i2[i] + c * run.i3[i] + transient);
            let rig = p0 * run.s[i] + p1 * run.i2[i] + p2 * run.i3[i];
            let mut row = vec![0.0; runs.len() + 1];
            row[k] = 1.0;
            row[runs.len()] = -tyre;
            rows.push(row);
            target.push(run.y[i] + tyre + rig);
            weights.push(run.w[i]);
        }
    }
    let p = runs.len() + 1;
    let x = faer::Mat::from_fn(rows.len(), p, |i, j| rows[i][j]);
    let names: Vec<String> = (0..p).map(|j| format!("c{j}")).collect();
    let fit = weighted_lsq(
        x.as_ref(),
        &target,
        Some(&weights),
        &names,
        &LsqOptions::default(),
    )
    .ok()?;
    Some((
        fit.coefficients[p - 1],
        fit.std_errors[p - 1],
        fit.t_quantile,
    ))
}

/// The per-condition scaling test (module docs). For each condition j a column holding its
/// runs' fitted tyre force (zero elsewhere) is added to the final design and the linear fit
/// repeated; the t test of its coefficient (the F test of that one column) says whether the
/// condition departs from the law the others follow. The departure is reported relative to
/// that law: the excess tyre work over the condition's runs (the column's coefficient times
/// the fitted tyre work, read at each run's last row of the cumulative columns) over the
/// work the refitted law predicts for them (its tyre terms and exponent steps).
///
/// Sequential: the condition most clearly off the scaling (`p < OFF_SCALING_P / m` and
/// `|δ| > OFF_SCALING_MIN`) is flagged and its column kept in the design, and the others
/// are tested again — one bad condition drags the fitted law and would make its neighbours
/// look off. Returns each condition's last test (`None` where its column lies in the span
/// of the others, so the other conditions cannot check it, or is zero: a lifted run) and
/// which were flagged.
fn scaling_checks(
    design: &Design<'_>,
    solved: &Solved,
    run_condition: &[usize],
    n_conditions: usize,
) -> (Vec<Option<ScalingCheck>>, Vec<bool>) {
    let (tau, d_hat) = solved
        .transient
        .as_ref()
        .map_or((1.0, 0.0), |t| (t.tau_hat, t.d_hat));
    let x = design.matrix(&solved.terms, tau, d_hat);
    let (y, w) = (design.y(), design.w());
    let tyre = tyre_force_column(design, solved);
    let columns: Vec<Vec<f64>> = (0..n_conditions)
        .map(|j| {
            per_run(design.runs, &tyre, |r| {
                f64::from(u8::from(run_condition[r] == j))
            })
        })
        .collect();
    // Each run's last row: where the cumulative columns hold the run's whole tyre work.
    let last_rows: Vec<usize> = design
        .runs
        .iter()
        .scan(0, |end, run| {
            *end += run.n();
            Some(*end - 1)
        })
        .collect();
    let law_terms: Vec<usize> = (0..solved.terms.len())
        .filter(|&c| {
            matches!(
                solved.terms[c],
                Term::A | Term::B | Term::C | Term::D | Term::AlphaStep | Term::BetaStep
            )
        })
        .collect();
    let names: Vec<String> = (0..x.ncols() + n_conditions + 1)
        .map(|c| format!("c{c}"))
        .collect();
    let mut checks: Vec<Option<ScalingCheck>> = (0..n_conditions).map(|_| None).collect();
    let mut flagged = vec![false; n_conditions];
    let mut tested = None;
    for _ in 0..n_conditions {
        let kept: Vec<usize> = (0..n_conditions).filter(|&j| flagged[j]).collect();
        for j in (0..n_conditions).filter(|&j| !flagged[j]) {
            let extra: Vec<&Vec<f64>> = kept.iter().chain([&j]).map(|&k| &columns[k]).collect();
            let p = x.ncols() + extra.len();
            let xj = faer::Mat::from_fn(x.nrows(), p, |i, c| {
                if c < x.ncols() {
                    x[(i, c)]
                } else {
                    extra[c - x.ncols()][i]
                }
            });
            let fit = weighted_lsq(
                xj.as_ref(),
                &y,
                Some(&w),
                &names[..p],
                &LsqOptions::default(),
            );
            checks[j] = fit.ok().and_then(|fit| {
                let (delta, se) = (fit.coefficients[p - 1], fit.std_errors[p - 1]);
                let runs = || (0..design.runs.len()).filter(|&r| run_condition[r] == j);
                let work_fitted: f64 = runs().map(|r| tyre[last_rows[r]]).sum();
                let work_law: f64 = runs()
                    .map(|r| {
                        law_terms
                            .iter()
                            .map(|&c| fit.coefficients[c] * xj[(last_rows[r], c)])
                            .sum::<f64>()
                    })
                    .sum();
                let scale = work_fitted / work_law;
                let t = delta / se;
                let p_value = StudentsT::new(0.0, 1.0, fit.dof.max(1) as f64)
                    .map_or(1.0, |d| 2.0 * (1.0 - d.cdf(t.abs())));
                (se > 0.0 && t.is_finite() && scale.is_finite() && scale > 0.0).then_some(
                    ScalingCheck {
                        delta: delta * scale,
                        se: se * scale,
                        p_value,
                        t,
                        t95: fit.t_quantile,
                    },
                )
            });
        }
        // The Bonferroni count is that of the first round: the conditions that can be tested.
        let m = *tested.get_or_insert_with(|| checks.iter().flatten().count().max(1));
        let worst = (0..n_conditions)
            .filter(|&j| !flagged[j])
            .filter_map(|j| checks[j].as_ref().map(|c| (j, c)))
            .filter(|(_, c)| {
                c.p_value < OFF_SCALING_P / m as f64 && c.delta.abs() > OFF_SCALING_MIN
            })
            .max_by(|a, b| a.1.t.abs().total_cmp(&b.1.t.abs()));
        match worst {
            Some((j, _)) => flagged[j] = true,
            None => break,
        }
    }
    (checks, flagged)
}

#[cfg(test)]
mod tests;
