//! Adequacy checks of a coast-down fit (`docs/statistics.md#adequacy`): the χ² lack-of-fit
//! test against the speed noise measured from each run's own second differences, the
//! Durbin–Watson statistic of the residuals per run in time order, and the influence of
//! single samples on the steady coefficient (A, or f0 for a total-force or vehicle fit).

use std::ops::Range;

use super::design::{Design, Term};
use super::setup::{RunData, SpeedNoise};
use crate::estimate::adequacy::{self, Adequacy, AdequacyInput, Thresholds};
use crate::estimate::lsq::LsqFit;
use crate::estimate::report::Warning;

/// Adequacy thresholds of the coast-down fits, calibrated on `crate::sim::coastdown`
/// (drum warm-up series, single runs, vehicle pairs; several seeds and noise levels; tests
/// `adequacy_false_alarm_rate_*` in `tests.rs`). Reasoning:
///
/// - κ = 1: the measured noise (second differences) is independent of the fit and the
///   weights make `RSS_w / ρ` a sum of `n − p` squared unit normals under the model; the
///   regressors' own noise is a slow random walk far below the speed noise.
/// - `misfit_p` 1e-3 and `misfit_ratio` 1.5: with thousands of rows a χ²/dof of 1.1 is
///   already "significant"; a scatter 1.22 times (√1.5) the noise is the smallest misfit
///   worth a warning, and matching traces stay below 1.1.
/// - `dw_min` 1.5: independent residuals give DW ≈ 2 ± 2/√n (± 0.07 for 800 samples); a
///   smooth misfit drives it towards 0. Matching traces stay above 1.8.
/// - `influence_se` 1 (the brief: one observation moving the steady coefficient by its
///   standard error) with a standardised residual above 5 (Bonferroni-like for thousands
///   of samples: no matching sample reaches it).
pub(super) const ADEQUACY: Thresholds = Thresholds {
    null_scale: 1.0,
    misfit_p: 1e-3,
    misfit_ratio: 1.5,
    dw_min: 1.5,
    influence_se: 1.0,
    influence_residual: 5.0,
};

/// Speed-noise variance of one run from its second differences,
/// `σ² = Σ (v_{k+1} − 2 v_k + v_{k−1})² / (6 (n − 2))` (Var of a second difference of white
/// noise is 6σ²; the true signal's curvature adds `v̈ Δt²`, negligible at test sample rates).
fn local_noise_variance(v: &[f64]) -> Option<f64> {
    if v.len() < 5 {
        return None;
    }
    let sum: f64 = v
        .windows(3)
        .map(|w| (w[2] - 2.0 * w[1] + w[0]).powi(2))
        .sum();
    Some(sum / (6.0 * (v.len() - 2) as f64))
}

/// Sample-weighted mean of the runs' measured noise variances over the variance the
/// weights assume.
fn noise_ratio(runs: &[RunData], noise: SpeedNoise) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for run in runs {
        if let Some(var) = local_noise_variance(&run.v) {
            num += var * run.n() as f64;
            den += run.n() as f64;
        }
    }
    let assumed = noise.sigma_m_s * noise.sigma_m_s;
    if den > 0.0 && num > 0.0 && assumed > 0.0 {
        num / den / assumed
    } else {
        1.0
    }
}

/// The checks on the final fit, and their warnings.
pub(super) fn assess(
    design: &Design<'_>,
    terms: &[Term],
    fit: &LsqFit,
    tau_d: (f64, f64),
    noise: SpeedNoise,
) -> (Adequacy, Vec<Warning>) {
    let x = design.matrix(terms, tau_d.0, tau_d.1);
    let w = design.w();
    let mut segments: Vec<Range<usize>> = Vec::with_capacity(design.runs.len());
    let mut start = 0;
    for run in design.runs {
        segments.push(start..start + run.n());
        start += run.n();
    }
    let steady_term = [Term::A, Term::F0]
        .into_iter()
        .find(|t| terms.contains(t))
        .unwrap_or(Term::Energy(0));
    let steady = terms.iter().position(|t| *t == steady_term).unwrap_or(0);
    let a = adequacy::assess(
        &AdequacyInput {
            design: x.as_ref(),
            weights: &w,
            fit,
            noise_variance_ratio: noise_ratio(design.runs, noise),
            segments: &segments,
            steady,
        },
        &ADEQUACY,
    );
    let row = a.most_influential_row;
    let observation = segments
        .iter()
        .enumerate()
        .find(|(_, s)| s.contains(&row))
        .map_or_else(
            || format!("sample {row}"),
            |(r, s)| {
                let t = design.runs[r]
                    .t
                    .get(row - s.start)
                    .copied()
                    .unwrap_or(f64::NAN);
                format!("run {r} at t = {t:.1} s (sample {})", row - s.start)
            },
        );
    let warnings = adequacy::warnings(&a, &steady_term.name(), &observation);
    (a, warnings)
}
