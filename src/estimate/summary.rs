//! Summaries of repeated runs (`docs/statistics.md`; ISO 28580 repeatability): the inverse-variance
//! weighted mean of a coefficient over runs, its standard error, the between-run standard
//! deviation, and the difference of two such means.
//!
//! With values `x_i` and standard errors `s_i`, weights `w_i = 1 / s_i²`:
//!
//! ```text
//! x̄ = Σ w_i x_i / Σ w_i,    se_internal = 1 / √(Σ w_i)
//! sd_between = √( Σ (x_i − x̄_plain)² / (n − 1) )        (plain, unweighted spread)
//! se = max(se_internal, sd_between / √n)
//! ci95 = x̄ ± q · se,   q = t_{0.975, n−1} when the scatter term is the larger, else z_{0.975}
//! ```
//!
//! A run's own standard error only covers the noise within it; mounting, warm-up and
//! alignment vary between runs too. Taking the larger of the internal error and the
//! between-run scatter keeps the mean's uncertainty honest when runs disagree by more than
//! their own errors say. A scatter estimated from n runs has n − 1 degrees of freedom, so its
//! interval takes Student's t (with 2 runs, t_{0.975,1} = 12.7, not 1.96); a run's internal
//! error comes from thousands of samples and takes the normal quantile. The difference of two
//! summaries takes Student's t with the Welch–Satterthwaite degrees of freedom
//! `ν = (se_a² + se_b²)² / (se_a⁴/ν_a + se_b⁴/ν_b)`.
//!
//! A repeatability verdict needs at least [`MIN_RUNS_FOR_REPEATABILITY`] runs: two runs say
//! next to nothing about a standard deviation.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::estimate::constants::Z_975;
use crate::estimate::lsq::student_t_95;
use crate::estimate::standards::TyreClass;

/// Fewest runs from which a between-run σ is judged against the repeatability target.
pub const MIN_RUNS_FOR_REPEATABILITY: usize = 3;

/// The summary of one coefficient over repeated runs, in N/kN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct RunSummary {
    /// Number of runs.
    pub n_runs: usize,
    /// Inverse-variance weighted mean, N/kN.
    pub weighted_mean_n_per_kn: f64,
    /// Standard error of the mean from the runs' own errors, N/kN.
    pub internal_std_error_n_per_kn: f64,
    /// Standard deviation between runs, N/kN (absent for a single run).
    pub between_run_sd_n_per_kn: Option<f64>,
    /// Standard error of the mean used for intervals: the larger of the internal one and
    /// `between_run_sd / √n`, N/kN.
    pub std_error_n_per_kn: f64,
    /// Degrees of freedom of that standard error: `n − 1` when the between-run scatter sets
    /// it, absent when the runs' own errors do (their intervals are normal).
    pub std_error_dof: Option<usize>,
    /// 95 % interval of the mean, N/kN (Student's t with `std_error_dof`, else normal).
    pub ci95_n_per_kn: [f64; 2],
    /// ISO 28580 repeatability target for the tyre's class, N/kN (σ ≤ 0.075 for C1 and C2,
    /// ≤ 0.06 for C3; absent for other tyres).
    pub repeatability_target_n_per_kn: Option<f64>,
    /// Whether the between-run σ meets that target (absent with fewer than
    /// [`MIN_RUNS_FOR_REPEATABILITY`] runs: too few to judge a σ).
    pub meets_repeatability_target: Option<bool>,
}

/// ISO 28580's repeatability target σ for a tyre class, N/kN; `None` outside C1–C3.
pub fn repeatability_target_n_per_kn(class: TyreClass) -> Option<f64> {
    match class {
        TyreClass::C1 | TyreClass::C2 => Some(0.075),
        TyreClass::C3 => Some(0.06),
        TyreClass::Other => None,
    }
}

/// The sums a summary needs, so a database can aggregate them without sending every run:
/// `n`, `Σw`, `Σwx`, `Σx`, `Σx²` with `w = 1/s²` (x and s in N/kN).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct RunTotals {
    /// Number of runs.
    pub n: usize,
    /// Σ 1/s².
    pub sum_w: f64,
    /// Σ x/s².
    pub sum_wx: f64,
    /// Σ x.
    pub sum_x: f64,
    /// Σ x².
    pub sum_xx: f64,
}

impl RunTotals {
    /// Adds one run.
    pub fn add(&mut self, x: f64, s: f64) {
        let w = 1.0 / (s * s);
        self.n += 1;
        self.sum_w += w;
        self.sum_wx += w * x;
        self.sum_x += x;
        self.sum_xx += x * x;
    }
}

/// Summarises runs given as `(value, std_error)` in N/kN; `None` when there are none or an
/// error is not positive and finite.
pub fn summarise_runs(runs: &[(f64, f64)], class: TyreClass) -> Option<RunSummary> {
    if runs
        .iter()
        .any(|(x, s)| !x.is_finite() || !s.is_finite() || *s <= 0.0)
    {
        return None;
    }
    let mut totals = RunTotals::default();
    runs.iter().for_each(|(x, s)| totals.add(*x, *s));
    summarise_totals(&totals, class)
}

/// Summarises runs from their [`RunTotals`]; `None` without runs or weight.
pub fn summarise_totals(t: &RunTotals, class: TyreClass) -> Option<RunSummary> {
    let n = t.n;
    if n == 0 || !(t.sum_w.is_finite() && t.sum_w > 0.0) {
        return None;
    }
    let mean = t.sum_wx / t.sum_w;
    let internal = 1.0 / t.sum_w.sqrt();
    let between = (n >= 2).then(|| {
        let nf = n as f64;
        ((t.sum_xx - t.sum_x * t.sum_x / nf).max(0.0) / (nf - 1.0)).sqrt()
    });
    let scatter = between.map(|sd| sd / (n as f64).sqrt());
    let (se, dof) = match scatter {
        Some(scatter) if scatter > internal => (scatter, Some(n - 1)),
        _ => (internal, None),
    };
    let q = dof.map_or(Z_975, student_t_95);
    let target = repeatability_target_n_per_kn(class);
    Some(RunSummary {
        n_runs: n,
        weighted_mean_n_per_kn: mean,
        internal_std_error_n_per_kn: internal,
        between_run_sd_n_per_kn: between,
        std_error_n_per_kn: se,
        std_error_dof: dof,
        ci95_n_per_kn: [mean - q * se, mean + q * se],
        repeatability_target_n_per_kn: target,
        meets_repeatability_target: between
            .filter(|_| n >= MIN_RUNS_FOR_REPEATABILITY)
            .zip(target)
            .map(|(sd, target)| sd <= target),
    })
}

/// The difference `a − b` of two summaries with its 95 % interval, N/kN.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct Difference {
    /// `mean(a) − mean(b)`, N/kN.
    pub difference_n_per_kn: f64,
    /// Its standard error `√(se_a² + se_b²)`, N/kN.
    pub std_error_n_per_kn: f64,
    /// 95 % interval, N/kN.
    pub ci95_n_per_kn: [f64; 2],
    /// Whether the interval excludes zero.
    pub significant: bool,
}

/// The difference of two summaries (independent runs of two tyres).
pub fn difference(a: &RunSummary, b: &RunSummary) -> Difference {
    let d = a.weighted_mean_n_per_kn - b.weighted_mean_n_per_kn;
    let se = a.std_error_n_per_kn.hypot(b.std_error_n_per_kn);
    // Welch–Satterthwaite: a side whose error is internal counts as infinitely many dof.
    let part = |s: &RunSummary| {
        s.std_error_dof
            .map_or(0.0, |v| s.std_error_n_per_kn.powi(4) / v as f64)
    };
    let denominator = part(a) + part(b);
    let q = if denominator > 0.0 {
        let nu = se.powi(4) / denominator;
        // The quantile decreases with ν: flooring ν keeps the interval on the safe side.
        student_t_95((nu.floor() as usize).max(1))
    } else {
        Z_975
    };
    let ci = [d - q * se, d + q * se];
    Difference {
        difference_n_per_kn: d,
        std_error_n_per_kn: se,
        ci95_n_per_kn: ci,
        significant: ci[0] > 0.0 || ci[1] < 0.0,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weighted_mean_and_spread_match_a_hand_computed_case() {
        // x = 5.0 ± 0.1, 5.2 ± 0.2, 5.1 ± 0.1 (N/kN). w = 100, 25, 100; Σw = 225.
        // x̄ = (500 + 130 + 510) / 225 = 5.066667; internal se = 1/15 = 0.066667.
        // plain mean 5.1, sd = √((0.01 + 0.01 + 0) / 2) = 0.1; sd/√3 = 0.057735 < 0.066667.
        let s =
            summarise_runs(&[(5.0, 0.1), (5.2, 0.2), (5.1, 0.1)], TyreClass::C3).expect("summary");
        assert_eq!(s.n_runs, 3);
        assert!((s.weighted_mean_n_per_kn - 1140.0 / 225.0).abs() < 1e-12);
        assert!((s.internal_std_error_n_per_kn - 1.0 / 15.0).abs() < 1e-12);
        assert!((s.between_run_sd_n_per_kn.unwrap_or(0.0) - 0.1).abs() < 1e-12);
        assert!((s.std_error_n_per_kn - 1.0 / 15.0).abs() < 1e-12);
        assert_eq!(
            s.meets_repeatability_target,
            Some(false),
            "σ 0.1 > 0.06 for C3"
        );
        assert_eq!(s.std_error_dof, None, "internal errors set the interval");
        assert!((s.ci95_n_per_kn[1] - s.weighted_mean_n_per_kn - Z_975 / 15.0).abs() < 1e-12);
        let c1 = summarise_runs(&[(5.0, 0.01), (5.05, 0.01)], TyreClass::C1).expect("summary");
        assert_eq!(
            c1.meets_repeatability_target, None,
            "two runs are too few to judge a σ"
        );
        assert!(
            (c1.std_error_n_per_kn - 0.025).abs() < 1e-12,
            "scatter dominates: sd/√n"
        );
        // t_{0.975, 1} = 12.706: the interval of two scattered runs is wide, as it must be.
        assert_eq!(c1.std_error_dof, Some(1));
        let half = (c1.ci95_n_per_kn[1] - c1.ci95_n_per_kn[0]) / 2.0;
        assert!((half / 0.025 - 12.706).abs() < 1e-3, "{half}");
        let c1_3 =
            summarise_runs(&[(5.0, 0.01), (5.05, 0.01), (5.02, 0.01)], TyreClass::C1).expect("3");
        assert_eq!(
            c1_3.meets_repeatability_target,
            Some(true),
            "σ 0.025 ≤ 0.075"
        );
    }

    #[test]
    fn differences_of_scattered_summaries_take_welch_degrees_of_freedom() {
        let a = summarise_runs(&[(5.0, 0.01), (5.1, 0.01)], TyreClass::C1).expect("a");
        let b = summarise_runs(&[(5.0, 0.5)], TyreClass::C1).expect("b");
        // b's error is internal (ν = ∞), a's from 1 dof: ν = se⁴ / (se_a⁴ / 1) ≥ 1.
        let d = difference(&a, &b);
        let half = (d.ci95_n_per_kn[1] - d.ci95_n_per_kn[0]) / 2.0;
        assert!(half > Z_975 * d.std_error_n_per_kn, "wider than normal");
        let internal_only = difference(&b, &b);
        let half = (internal_only.ci95_n_per_kn[1] - internal_only.ci95_n_per_kn[0]) / 2.0;
        assert!((half - Z_975 * internal_only.std_error_n_per_kn).abs() < 1e-12);
    }

    #[test]
    fn differences_are_significant_only_beyond_their_interval() {
        let a = summarise_runs(&[(5.0, 0.05)], TyreClass::C3).expect("a");
        let b = summarise_runs(&[(5.4, 0.05)], TyreClass::C3).expect("b");
        let d = difference(&a, &b);
        assert!((d.difference_n_per_kn + 0.4).abs() < 1e-12);
        assert!(d.significant);
        let c = summarise_runs(&[(5.05, 0.05)], TyreClass::C3).expect("c");
        assert!(!difference(&a, &c).significant);
        assert!(summarise_runs(&[], TyreClass::C1).is_none());
        assert!(summarise_runs(&[(1.0, 0.0)], TyreClass::C1).is_none());
    }
}
