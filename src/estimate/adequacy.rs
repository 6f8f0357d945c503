//! Adequacy checks of a weighted least-squares fit (`docs/statistics.md#adequacy`): does the
//! model explain the data, or is a precise number hiding a wrong shape?
//!
//! Three checks, all from the fit's own residuals and design, computed on top of the fit
//! (nothing here changes a fitted value or standard error):
//!
//! 1. **Lack of fit.** `χ² = RSS_w / ρ`, where `ρ` is the noise variance measured from the
//!    trace itself (independently of the fit) relative to the variance the weights assume.
//!    Under the model `χ² ~ κ · χ²_{n−p}`, with `κ` a per-model calibration factor ≥ 1 that
//!    absorbs what the noise estimate does not see (the cumulative regressors' own noise,
//!    the smoothing filter's bias). The p-value is `P(χ²_{n−p} > χ² / κ)`; **misfit** when
//!    it is below [`Thresholds::misfit_p`] *and* the excess `χ²/dof / κ` exceeds
//!    [`Thresholds::misfit_ratio`] (with thousands of rows a 2 % excess is "significant" but
//!    harmless: both conditions are required).
//! 2. **Structure.** The Durbin–Watson statistic of the weighted residuals in time order,
//!    pooled over segments (runs): `DW = Σ_segments Σ_i (r̃_i − r̃_{i−1})² / Σ r̃_i²`
//!    (≈ 2 (1 − ρ₁); 2 for independent residuals, → 0 for a smooth systematic misfit).
//!    **Structured** when `DW` is below [`Thresholds::dw_min`].
//! 3. **Influence.** Leverage `h_i`, Cook's distance
//!    `D_i = r̃_i² h_i / (p s² (1 − h_i)²)` and the exact change of the steady coefficient
//!    when row i is left out, `Δβ_j(i) = [(XᵀWX)⁻¹ x_i]_j w_i r_i / (1 − h_i)`
//!    (`(XᵀWX)⁻¹ = Cov / s²`), in units of its standard error. **Influential** when the
//!    largest `|Δβ_j(i)| / se_j` exceeds [`Thresholds::influence_se`] for a row whose
//!    standardised residual `r̃_i / (s √(1 − h_i))` exceeds [`Thresholds::influence_residual`]
//!    (a row far from the fit, not merely one the design leans on).
//!
//! The thresholds are calibrated per model by seeded Monte-Carlo runs on traces that match
//! the model (the tests of each model assert a false-alarm rate ≤ 5 %).

use std::ops::Range;

use faer::MatRef;
use serde::{Deserialize, Serialize};
use statrs::distribution::{ChiSquared, ContinuousCDF};
use utoipa::ToSchema;

use crate::estimate::lsq::LsqFit;
use crate::estimate::report::{Warning, WarningCode};

/// Thresholds of the adequacy checks (one set per model, calibrated by Monte Carlo).
#[derive(Debug, Clone, Copy)]
pub struct Thresholds {
    /// κ: the null expectation of `χ²/dof` (≥ 1; see the module docs).
    pub null_scale: f64,
    /// p-value below which the misfit is significant.
    pub misfit_p: f64,
    /// Smallest `χ²/dof / κ` that counts as a misfit worth a warning.
    pub misfit_ratio: f64,
    /// Durbin–Watson statistic below which the residuals are structured.
    pub dw_min: f64,
    /// Change of the steady coefficient, in standard errors, above which one
    /// observation is influential.
    pub influence_se: f64,
    /// Smallest |standardised residual| `r̃_i / (s √(1 − h_i))` of an influential
    /// observation: a row that moves the coefficient because of its position alone (high
    /// partial leverage, an ordinary residual) is how the design works, not a fault.
    pub influence_residual: f64,
}

/// The adequacy of one fit: the statistics and the verdicts.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
pub struct Adequacy {
    /// `χ² / (n − p)` with χ² = RSS_w over the noise variance measured from the trace (≈ 1
    /// when the model explains the data down to the noise; see `docs/statistics.md`).
    pub chi2_per_dof: f64,
    /// `P(χ²_{n−p} > χ² / κ)` with the model's calibration factor κ.
    pub chi2_p_value: f64,
    /// `√(χ²/dof)`: how much larger the scatter about the fit is than the measured noise
    /// (the standard errors already scale with it, through s²).
    pub misfit_factor: f64,
    /// Durbin–Watson statistic of the weighted residuals in time order, pooled over runs.
    pub durbin_watson: f64,
    /// Largest Cook's distance.
    pub max_cooks_distance: f64,
    /// Row (observation index in the design) of the largest change of the steady
    /// coefficient when left out.
    pub most_influential_row: usize,
    /// That change, in standard errors of the steady coefficient (signed: the
    /// coefficient without the row minus with it).
    pub steady_shift_std_errors: f64,
    /// The lack-of-fit test failed.
    pub misfit: bool,
    /// The residuals are structured (Durbin–Watson below threshold).
    pub structured: bool,
    /// One observation with an outlying residual moves the steady coefficient by more than
    /// the threshold.
    pub influential: bool,
}

/// What the checks need besides the fit.
pub struct AdequacyInput<'a> {
    /// The unweighted design the fit was made on (`n × p`, columns in the fit's order).
    pub design: MatRef<'a, f64>,
    /// Row weights the fit used.
    pub weights: &'a [f64],
    /// The fit.
    pub fit: &'a LsqFit,
    /// Measured noise variance over the variance the weights assume (1 when the weights
    /// already use a noise level measured from the trace).
    pub noise_variance_ratio: f64,
    /// Time-ordered segments of rows (runs); residuals of different segments are not
    /// compared with each other.
    pub segments: &'a [Range<usize>],
    /// Index of the steady coefficient in the fit.
    pub steady: usize,
}

/// Runs the three checks.
pub fn assess(input: &AdequacyInput<'_>, th: &Thresholds) -> Adequacy {
    let fit = input.fit;
    let n = fit.residuals.len();
    let p = fit.coefficients.len();
    let dof = fit.dof.max(1) as f64;
    let rw: Vec<f64> = (0..n)
        .map(|i| fit.residuals[i] * input.weights.get(i).copied().unwrap_or(0.0).sqrt())
        .collect();
    let rss: f64 = rw.iter().map(|r| r * r).sum();

    // 1. Lack of fit against the measured noise.
    let rho = if input.noise_variance_ratio.is_finite() && input.noise_variance_ratio > 0.0 {
        input.noise_variance_ratio
    } else {
        1.0
    };
    let chi2 = rss / rho;
    let chi2_per_dof = chi2 / dof;
    let chi2_p_value = match ChiSquared::new(dof) {
        Ok(d) => 1.0 - d.cdf(chi2 / th.null_scale),
        Err(_) => 1.0,
    };
    let misfit = chi2_p_value < th.misfit_p && chi2_per_dof / th.null_scale > th.misfit_ratio;

    // 2. Durbin–Watson in time order within segments.
    let mut num = 0.0;
    for seg in input.segments {
        let seg = seg.start.min(n)..seg.end.min(n);
        for i in seg.start + 1..seg.end {
            num += (rw[i] - rw[i - 1]).powi(2);
        }
    }
    let durbin_watson = if rss > 0.0 { num / rss } else { 2.0 };
    let structured = durbin_watson < th.dw_min;

    // 3. Influence on the steady coefficient.
    let s2 = fit.sigma2;
    let se = fit.std_errors.get(input.steady).copied().unwrap_or(0.0);
    let cov_row = fit.covariance.get(input.steady);
    let mut max_cooks_distance: f64 = 0.0;
    let mut most_influential_row = 0;
    let mut steady_shift_std_errors = 0.0;
    let mut influential = false;
    if let Some(cov_row) = cov_row
        && s2 > 0.0
        && se > 0.0
        && input.design.ncols() == p
        && input.design.nrows() == n
    {
        for (i, &r_i) in rw.iter().enumerate() {
            let h = fit.leverage[i];
            // A row with leverage ~1 has no residual to judge: skip it.
            if h.is_nan() || h >= 1.0 - 1e-9 {
                continue;
            }
            let cooks = r_i * r_i * h / (p as f64 * s2 * (1.0 - h).powi(2));
            max_cooks_distance = max_cooks_distance.max(cooks);
            let gx: f64 = (0..p)
                .map(|k| cov_row[k] * input.design[(i, k)])
                .sum::<f64>()
                / s2;
            let w = input.weights.get(i).copied().unwrap_or(0.0);
            // β(without i) − β = −(XᵀWX)⁻¹ x_i w_i r_i / (1 − h_i).
            let shift = -gx * w * fit.residuals[i] / (1.0 - h) / se;
            let standardised = r_i / (s2 * (1.0 - h)).sqrt();
            let flag = shift.abs() > th.influence_se && standardised.abs() > th.influence_residual;
            // A flagged row takes precedence; otherwise the largest shift is reported.
            if (flag && !influential)
                || (flag == influential && shift.abs() > f64::abs(steady_shift_std_errors))
            {
                steady_shift_std_errors = shift;
                most_influential_row = i;
                influential |= flag;
            }
        }
    }
    // Reports are stored as JSON, where a NaN would not read back: every statistic is
    // finite (a degenerate fit gives the neutral values).
    let finite = |x: f64, neutral: f64| if x.is_finite() { x } else { neutral };
    Adequacy {
        chi2_per_dof: finite(chi2_per_dof, 1.0),
        chi2_p_value: finite(chi2_p_value, 1.0),
        misfit_factor: finite(chi2_per_dof.sqrt(), 1.0),
        durbin_watson: finite(durbin_watson, 2.0),
        max_cooks_distance: finite(max_cooks_distance, 0.0),
        most_influential_row,
        steady_shift_std_errors: finite(steady_shift_std_errors, 0.0),
        misfit,
        structured,
        influential,
    }
}

/// The coded warnings of a failed check. `steady` names the steady coefficient (`cr1`,
/// `a`, …); `observation` describes the most influential row for a person (e.g. "turning
/// point 7 (t = 12.3 s)").
pub fn warnings(a: &Adequacy, steady: &str, observation: &str) -> Vec<Warning> {
    let mut out = Vec::new();
    if a.misfit {
        let tail = if a.structured {
            format!(
                "The residuals are also structured in time: the model's shape does not fit \
                 these data, so {steady} may be biased by more than its interval shows — a \
                 wider interval does not fix that. Check the trace and the model's \
                 assumptions (transient shape, rig values, a powered or disturbed section)"
            )
        } else {
            format!(
                "The residuals look like extra random scatter: the standard errors and \
                 intervals are already widened by this factor (they scale with the observed \
                 scatter, s², not with the noise alone), so {steady}'s interval covers it. \
                 Check the sensor and the rig for disturbances"
            )
        };
        out.push(Warning::new(
            WarningCode::ModelMisfit,
            format!(
                "the scatter about the fit is {:.1} times the noise measured from the trace \
                 (χ²/dof = {:.3}, p = {:.1e}). {tail}",
                a.misfit_factor, a.chi2_per_dof, a.chi2_p_value
            ),
        ));
    }
    if a.structured {
        out.push(Warning::new(
            WarningCode::StructuredResiduals,
            format!(
                "the residuals in time order are structured (Durbin–Watson {:.2}; about 2 for \
                 independent residuals): the model misses a systematic part of the data and \
                 {steady} may be biased beyond its interval. Plot the residuals; check the \
                 transient shape, the rig values, and the trace for powered or disturbed \
                 sections",
                a.durbin_watson
            ),
        ));
    }
    if a.influential {
        out.push(Warning::new(
            WarningCode::InfluentialObservation,
            format!(
                "leaving out {observation} moves {steady} by {:+.1} standard errors (Cook's \
                 distance up to {:.2}): the result hangs on that observation. Inspect it \
                 (a disturbance, a slip, a sensor glitch) before using the value",
                a.steady_shift_std_errors, a.max_cooks_distance
            ),
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::lsq::{LsqOptions, LsqProblem};

    fn lenient() -> Thresholds {
        Thresholds {
            null_scale: 1.0,
            misfit_p: 1e-3,
            misfit_ratio: 1.5,
            dw_min: 1.0,
            influence_se: 1.0,
            influence_residual: 2.0,
        }
    }

    fn line_fit(y: Vec<f64>) -> (LsqProblem, LsqFit) {
        let n = y.len();
        let rows: Vec<f64> = (0..n).flat_map(|i| [1.0, i as f64]).collect();
        let w = vec![1.0; n];
        let pb =
            LsqProblem::from_row_major(&rows, y, Some(w), vec!["a".into(), "b".into()]).unwrap();
        let fit = pb.fit(&LsqOptions::default()).unwrap();
        (pb, fit)
    }

    #[test]
    fn leave_one_out_shift_is_exact() {
        // A line with an outlier: the closed-form shift equals a refit without the row.
        let mut y: Vec<f64> = (0..12)
            .map(|i| 1.0 + 0.5 * i as f64 + 0.1 * (i as f64).sin())
            .collect();
        y[11] += 3.0;
        let (pb, fit) = line_fit(y.clone());
        let w = vec![1.0; 12];
        let a = assess(
            &AdequacyInput {
                design: pb.design.as_ref(),
                weights: &w,
                fit: &fit,
                noise_variance_ratio: 1.0,
                segments: std::slice::from_ref(&(0..12)),
                steady: 1,
            },
            &lenient(),
        );
        assert_eq!(a.most_influential_row, 11);
        let (_, fit2) = line_fit(y[..11].to_vec());
        let want = (fit2.coefficients[1] - fit.coefficients[1]) / fit.std_errors[1];
        assert!(
            (a.steady_shift_std_errors - want).abs() < 1e-9,
            "{} vs {want}",
            a.steady_shift_std_errors
        );
        assert!(a.influential);
    }

    #[test]
    fn smooth_misfit_is_structured_and_white_noise_is_not() {
        let y: Vec<f64> = (0..200).map(|i| (i as f64 / 20.0).powi(2)).collect();
        let (pb, fit) = line_fit(y);
        let w = vec![1.0; 200];
        let input = AdequacyInput {
            design: pb.design.as_ref(),
            weights: &w,
            fit: &fit,
            noise_variance_ratio: 1e-4,
            segments: std::slice::from_ref(&(0..200)),
            steady: 1,
        };
        let a = assess(&input, &lenient());
        assert!(a.structured && a.misfit, "{a:?}");
        // Alternating ±1 around a line: DW ≈ 4, χ²/dof ≈ 1 at unit noise.
        let y: Vec<f64> = (0..200)
            .map(|i| i as f64 + if i % 2 == 0 { 1.0 } else { -1.0 })
            .collect();
        let (pb, fit) = line_fit(y);
        let input = AdequacyInput {
            design: pb.design.as_ref(),
            weights: &w,
            fit: &fit,
            noise_variance_ratio: 1.0,
            segments: std::slice::from_ref(&(0..200)),
            steady: 1,
        };
        let a = assess(&input, &lenient());
        assert!(!a.structured && !a.misfit && !a.influential, "{a:?}");
    }
}
