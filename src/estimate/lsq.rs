//! Weighted linear least squares on faer's column-pivoted QR (`docs/statistics.md`).
//!
//! Solves `min_β Σ_i w_i (y_i − x_iᵀ β)²` for an `n × p` design `X`:
//!
//! 1. rows are multiplied by `√w_i` (`X_w`, `y_w`);
//! 2. columns are scaled to unit Euclidean norm, `X_s = X_w D` with `D = diag(1/‖X_w e_j‖)`,
//!    so that the rank decision and the condition number do not depend on the units of
//!    the columns;
//! 3. `X_s P = Q R` (Householder QR with column pivoting); `XᵀX` is never formed;
//! 4. the numerical rank is the number of singular values of `R` (the same as those of
//!    `X_s`) above `rank_tolerance · σ_max`; columns pivoted past the rank are the
//!    unidentifiable ones and are reported by name, never silently zeroed;
//! 5. `β_s = R⁻¹ Qᵀ y_w` (back substitution), `β = D P β_s`;
//! 6. `Cov(β) = s² D P (R⁻¹ R⁻ᵀ) Pᵀ D`, with `R⁻¹` from a triangular solve and
//!    `s² = RSS_w / (n − p)`;
//! 7. 95 % intervals `β ± t_{0.975, n−p} · se` (Student t, statrs), correlation
//!    `C_ij / √(C_ii C_jj)`, leverage `h_i = ‖Q_{i,·}‖²` (diagonal of the hat matrix of
//!    the weighted problem), lag-1 autocorrelation of the weighted residuals.
//!
//! The same core serves the pendulum (`docs/pendulum.md`) and the coast-down fits
//! (`docs/coastdown.md`): it knows
//! nothing about either.

use faer::linalg::triangular_solve::solve_upper_triangular_in_place;
use faer::{Mat, MatRef, Par};
use statrs::distribution::{ContinuousCDF, StudentsT};

use crate::estimate::constants::{CONFIDENCE_95, Z_975};

/// Default relative tolerance on singular values of the scaled design below which a
/// direction counts as unidentifiable (a condition number above 10¹⁰ is treated as
/// rank deficiency: the coefficients would carry no usable digits).
pub const DEFAULT_RANK_TOLERANCE: f64 = 1e-10;

/// Why a least-squares problem could not be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LsqError {
    /// Fewer observations than unknowns plus one: no degree of freedom is left for `s²`.
    #[error("{n_rows} observations are too few for {n_columns} unknowns (need at least {needed})")]
    TooFewRows {
        /// Number of rows supplied.
        n_rows: usize,
        /// Number of columns (unknowns).
        n_columns: usize,
        /// Minimum number of rows required.
        needed: usize,
    },
    /// A design entry, observation or weight is NaN or infinite, or a weight is negative.
    #[error("non-finite or invalid input in {what} at index {index}")]
    NonFinite {
        /// Which input (`design`, `y` or `weights`).
        what: &'static str,
        /// Row index of the first offending value.
        index: usize,
    },
    /// The lengths of the inputs disagree.
    #[error("shape mismatch: {detail}")]
    ShapeMismatch {
        /// Human-readable description of the disagreement.
        detail: String,
    },
    /// The scaled design has numerical rank below its number of columns.
    #[error("design is rank deficient (rank {rank} of {n_columns}); unidentifiable: {}", dependent.join(", "))]
    RankDeficient {
        /// Numerical rank of the scaled design.
        rank: usize,
        /// Number of columns.
        n_columns: usize,
        /// Names of the columns that the pivoted QR placed past the rank: dropping these
        /// leaves a full-rank problem.
        dependent: Vec<String>,
        /// Indices (into the columns of this problem) of the dependent columns.
        dependent_indices: Vec<usize>,
        /// Condition number of the scaled design (may be infinite).
        condition_number: f64,
    },
}

/// A weighted linear least-squares problem `y ≈ X β` with named columns.
///
/// The design is an owned `faer::Mat<f64>` with one row per observation and one
/// column per unknown; `weights` (if any) are inverse variances, one per row.
#[derive(Debug, Clone)]
pub struct LsqProblem {
    /// Design matrix, `n × p`.
    pub design: Mat<f64>,
    /// Observations, length `n`.
    pub y: Vec<f64>,
    /// Optional non-negative weights (inverse variances), length `n`.
    pub weights: Option<Vec<f64>>,
    /// Column names, length `p`.
    pub names: Vec<String>,
}

/// Options of the least-squares solve.
#[derive(Debug, Clone, Copy)]
pub struct LsqOptions {
    /// Relative singular-value tolerance for the numerical rank.
    pub rank_tolerance: f64,
    /// Two-sided confidence level for the intervals (0.95 for 95 %).
    pub confidence: f64,
}

impl Default for LsqOptions {
    fn default() -> Self {
        Self {
            rank_tolerance: DEFAULT_RANK_TOLERANCE,
            confidence: CONFIDENCE_95,
        }
    }
}

/// Result of a full-rank weighted least-squares fit. Matrices are row-major `p × p`
/// `Vec<Vec<f64>>` in the order of `names`.
#[derive(Debug, Clone)]
pub struct LsqFit {
    /// Column names, in the order of the coefficients.
    pub names: Vec<String>,
    /// Estimated coefficients.
    pub coefficients: Vec<f64>,
    /// Standard errors `√Cov_jj`.
    pub std_errors: Vec<f64>,
    /// Confidence intervals `[lo, hi]` at `confidence`.
    pub intervals: Vec<[f64; 2]>,
    /// Confidence level used for `intervals`.
    pub confidence: f64,
    /// Student-t quantile used for `intervals`.
    pub t_quantile: f64,
    /// Covariance matrix of the coefficients.
    pub covariance: Vec<Vec<f64>>,
    /// Correlation matrix of the coefficients.
    pub correlation: Vec<Vec<f64>>,
    /// Residuals `y − X β` (unweighted, in the units of `y`).
    pub residuals: Vec<f64>,
    /// Fitted values `X β`.
    pub fitted: Vec<f64>,
    /// Weighted residual sum of squares `Σ w r²`.
    pub rss: f64,
    /// `s² = RSS / (n − p)`.
    pub sigma2: f64,
    /// Root mean square of the unweighted residuals.
    pub rmse: f64,
    /// Weighted coefficient of determination (uninformative for cumulative fits, never
    /// the only figure).
    pub r_squared: f64,
    /// Lag-1 autocorrelation of the weighted residuals.
    pub lag1_autocorrelation: f64,
    /// Leverage (diagonal of the hat matrix of the weighted problem), one per row.
    pub leverage: Vec<f64>,
    /// Condition number of the column-scaled weighted design.
    pub condition_number: f64,
    /// Numerical rank (equal to the number of columns for a successful fit).
    pub rank: usize,
    /// Number of observations.
    pub n_observations: usize,
    /// Degrees of freedom `n − p`.
    pub dof: usize,
}

impl LsqFit {
    /// Index of the coefficient called `name`, if present.
    pub fn index_of(&self, name: &str) -> Option<usize> {
        self.names.iter().position(|n| n == name)
    }
}

impl LsqProblem {
    /// Builds a problem from a row-major slice (`n` rows of `names.len()` values).
    pub fn from_row_major(
        rows: &[f64],
        y: Vec<f64>,
        weights: Option<Vec<f64>>,
        names: Vec<String>,
    ) -> Result<Self, LsqError> {
        let p = names.len();
        let n = y.len();
        if rows.len() != n * p {
            return Err(LsqError::ShapeMismatch {
                detail: format!("{} design values for {n} rows of {p} columns", rows.len()),
            });
        }
        let design = Mat::from_fn(n, p, |i, j| rows[i * p + j]);
        Ok(Self {
            design,
            y,
            weights,
            names,
        })
    }

    /// Solves the problem with all its columns.
    pub fn fit(&self, options: &LsqOptions) -> Result<LsqFit, LsqError> {
        let all: Vec<usize> = (0..self.design.ncols()).collect();
        self.fit_columns(&all, options)
    }

    /// Solves the problem using only the listed columns (in that order), e.g. after
    /// dropping the columns a [`LsqError::RankDeficient`] named.
    pub fn fit_columns(&self, columns: &[usize], options: &LsqOptions) -> Result<LsqFit, LsqError> {
        let n = self.design.nrows();
        let p_all = self.design.ncols();
        if self.names.len() != p_all {
            return Err(LsqError::ShapeMismatch {
                detail: format!("{} names for {p_all} columns", self.names.len()),
            });
        }
        if self.y.len() != n {
            return Err(LsqError::ShapeMismatch {
                detail: format!("{} observations for {n} design rows", self.y.len()),
            });
        }
        if let Some(w) = &self.weights
            && w.len() != n
        {
            return Err(LsqError::ShapeMismatch {
                detail: format!("{} weights for {n} rows", w.len()),
            });
        }
        if let Some(&bad) = columns.iter().find(|&&c| c >= p_all) {
            return Err(LsqError::ShapeMismatch {
                detail: format!("column index {bad} out of range (p = {p_all})"),
            });
        }
        let sub = Mat::from_fn(n, columns.len(), |i, j| self.design[(i, columns[j])]);
        let names: Vec<String> = columns.iter().map(|&c| self.names[c].clone()).collect();
        weighted_lsq(
            sub.as_ref(),
            &self.y,
            self.weights.as_deref(),
            &names,
            options,
        )
    }
}

/// Weighted least squares of `y` on the columns of `design` (see the module docs).
///
/// `design` is `n × p` (one row per observation), `weights` are inverse variances
/// (zero allowed: the row then carries no information but still counts in `n`).
pub fn weighted_lsq(
    design: MatRef<'_, f64>,
    y: &[f64],
    weights: Option<&[f64]>,
    names: &[String],
    options: &LsqOptions,
) -> Result<LsqFit, LsqError> {
    let n = design.nrows();
    let p = design.ncols();
    check_inputs(design, y, weights, names)?;

    let sqrt_w: Vec<f64> = match weights {
        Some(w) => w.iter().map(|v| v.sqrt()).collect(),
        None => vec![1.0; n],
    };
    let (xs, scale) = scaled_design(design, &sqrt_w, names)?;
    let yw: Vec<f64> = (0..n).map(|i| y[i] * sqrt_w[i]).collect();

    let qr = xs.as_ref().col_piv_qr();
    let r_full = qr.thin_R();
    let r = Mat::from_fn(p, p, |i, j| if i <= j { r_full[(i, j)] } else { 0.0 });
    let (condition_number, rank) = condition_and_rank(&r, options.rank_tolerance);
    let (perm_fwd, _) = qr.P().arrays();
    if rank < p {
        // Pivoted QR moves the columns it could not use to the end: those past the
        // rank depend on the ones before them.
        let dependent_indices: Vec<usize> = perm_fwd[rank..].to_vec();
        return Err(LsqError::RankDeficient {
            rank,
            n_columns: p,
            dependent: dependent_indices
                .iter()
                .map(|&j| names[j].clone())
                .collect(),
            dependent_indices,
            condition_number,
        });
    }

    let q = qr.compute_thin_Q();
    // Qᵀ y_w, then back substitution R β_perm = Qᵀ y_w.
    let mut qty = Mat::from_fn(p, 1, |j, _| (0..n).map(|i| q[(i, j)] * yw[i]).sum::<f64>());
    solve_upper_triangular_in_place(r.as_ref(), qty.as_mut(), Par::Seq);
    let mut coefficients = vec![0.0; p];
    for k in 0..p {
        let j = perm_fwd[k];
        coefficients[j] = qty[(k, 0)] * scale[j];
    }

    // R⁻¹ by solving R X = I; (RᵀR)⁻¹ = R⁻¹ R⁻ᵀ.
    let mut r_inv = Mat::<f64>::identity(p, p);
    solve_upper_triangular_in_place(r.as_ref(), r_inv.as_mut(), Par::Seq);

    let mut fitted = vec![0.0; n];
    let mut residuals = vec![0.0; n];
    let mut rss = 0.0;
    for i in 0..n {
        let f: f64 = (0..p).map(|j| design[(i, j)] * coefficients[j]).sum();
        fitted[i] = f;
        residuals[i] = y[i] - f;
        let rw = residuals[i] * sqrt_w[i];
        rss += rw * rw;
    }
    let dof = n - p;
    let sigma2 = rss / dof as f64;

    let covariance = covariance_from_r_inv(&r_inv, perm_fwd, &scale, sigma2);
    let std_errors: Vec<f64> = (0..p).map(|j| covariance[j][j].max(0.0).sqrt()).collect();
    let correlation = correlation_from_covariance(&covariance);

    let t_quantile = student_t_quantile(options.confidence, dof);
    let intervals: Vec<[f64; 2]> = (0..p)
        .map(|j| {
            let h = t_quantile * std_errors[j];
            [coefficients[j] - h, coefficients[j] + h]
        })
        .collect();

    let leverage: Vec<f64> = (0..n)
        .map(|i| (0..p).map(|j| q[(i, j)] * q[(i, j)]).sum())
        .collect();

    let r_squared = weighted_r_squared(y, &sqrt_w, rss);
    let lag1_autocorrelation = lag1_autocorrelation(&residuals, &sqrt_w, rss);
    let rmse = (residuals.iter().map(|r| r * r).sum::<f64>() / n as f64).sqrt();

    Ok(LsqFit {
        names: names.to_vec(),
        coefficients,
        std_errors,
        intervals,
        confidence: options.confidence,
        t_quantile,
        covariance,
        correlation,
        residuals,
        fitted,
        rss,
        sigma2,
        rmse,
        r_squared,
        lag1_autocorrelation,
        leverage,
        condition_number,
        rank,
        n_observations: n,
        dof,
    })
}

/// Rejects inconsistent shapes, too few rows and non-finite or negative inputs.
fn check_inputs(
    design: MatRef<'_, f64>,
    y: &[f64],
    weights: Option<&[f64]>,
    names: &[String],
) -> Result<(), LsqError> {
    let n = design.nrows();
    let p = design.ncols();
    if y.len() != n || names.len() != p || weights.is_some_and(|w| w.len() != n) {
        return Err(LsqError::ShapeMismatch {
            detail: format!(
                "design {n}×{p}, {} observations, {} names, {} weights",
                y.len(),
                names.len(),
                weights.map_or(n, <[f64]>::len)
            ),
        });
    }
    if p == 0 || n < p + 1 {
        return Err(LsqError::TooFewRows {
            n_rows: n,
            n_columns: p,
            needed: p + 1,
        });
    }
    for i in 0..n {
        if !y[i].is_finite() {
            return Err(LsqError::NonFinite {
                what: "y",
                index: i,
            });
        }
        if let Some(w) = weights
            && (!w[i].is_finite() || w[i] < 0.0)
        {
            return Err(LsqError::NonFinite {
                what: "weights",
                index: i,
            });
        }
        for j in 0..p {
            if !design[(i, j)].is_finite() {
                return Err(LsqError::NonFinite {
                    what: "design",
                    index: i,
                });
            }
        }
    }
    Ok(())
}

/// The weighted design `X_w` with unit-norm columns, and the scales `D` (1/‖X_w e_j‖).
/// A zero column is refused as rank deficient: it carries no information at all.
fn scaled_design(
    design: MatRef<'_, f64>,
    sqrt_w: &[f64],
    names: &[String],
) -> Result<(Mat<f64>, Vec<f64>), LsqError> {
    let (n, p) = (design.nrows(), design.ncols());
    // Weighted design, then unit-norm columns. A zero column gets scale 1 so that it
    // shows up as a zero singular value (rank deficiency) instead of a division by 0.
    let mut xs = Mat::from_fn(n, p, |i, j| design[(i, j)] * sqrt_w[i]);
    let mut scale = vec![1.0; p];
    let mut zero_columns = Vec::new();
    for (j, s) in scale.iter_mut().enumerate() {
        let norm = xs.col(j).norm_l2();
        if norm > 0.0 && norm.is_finite() {
            *s = 1.0 / norm;
            for i in 0..n {
                xs[(i, j)] *= *s;
            }
        } else {
            zero_columns.push(j);
        }
    }
    // A column that is identically zero (after weighting) carries no information at all.
    if !zero_columns.is_empty() {
        return Err(LsqError::RankDeficient {
            rank: p - zero_columns.len(),
            n_columns: p,
            dependent: zero_columns.iter().map(|&j| names[j].clone()).collect(),
            dependent_indices: zero_columns,
            condition_number: f64::INFINITY,
        });
    }
    Ok((xs, scale))
}

/// Condition number and numerical rank of the scaled design from the singular values of R.
fn condition_and_rank(r: &Mat<f64>, rank_tolerance: f64) -> (f64, usize) {
    let p = r.ncols();
    // Singular values of R equal those of X_s (Q has orthonormal columns): a p×p SVD.
    // Should the SVD not converge, the pivoted diagonal |R_ii| (non-increasing) is the
    // fallback estimate; it under-states the condition number but never hides a zero.
    let sv = match r.as_ref().singular_values() {
        Ok(sv) if sv.iter().all(|v| v.is_finite()) => sv,
        _ => (0..p).map(|k| r[(k, k)].abs()).collect(),
    };
    let s_max = sv.iter().copied().fold(0.0, f64::max);
    let s_min = sv.iter().copied().fold(f64::INFINITY, f64::min);
    let condition_number = if s_min > 0.0 {
        s_max / s_min
    } else {
        f64::INFINITY
    };
    let rank = sv.iter().filter(|&&s| s > rank_tolerance * s_max).count();
    (condition_number, rank)
}

/// `Cov(β) = s² D P (R⁻¹ R⁻ᵀ) Pᵀ D` in the original column order.
fn covariance_from_r_inv(
    r_inv: &Mat<f64>,
    perm_fwd: &[usize],
    scale: &[f64],
    sigma2: f64,
) -> Vec<Vec<f64>> {
    let p = scale.len();
    let mut covariance = vec![vec![0.0; p]; p];
    for a in 0..p {
        for b in 0..p {
            let c: f64 = (a.max(b)..p).map(|k| r_inv[(a, k)] * r_inv[(b, k)]).sum();
            let (ja, jb) = (perm_fwd[a], perm_fwd[b]);
            covariance[ja][jb] = sigma2 * c * scale[ja] * scale[jb];
        }
    }
    covariance
}

/// Weighted R² `1 − RSS_w / TSS_w` (0 when undefined).
fn weighted_r_squared(y: &[f64], sqrt_w: &[f64], rss: f64) -> f64 {
    let n = y.len();
    let w_sum: f64 = sqrt_w.iter().map(|s| s * s).sum();
    if w_sum > 0.0 {
        let mean = (0..n).map(|i| sqrt_w[i] * sqrt_w[i] * y[i]).sum::<f64>() / w_sum;
        let tss: f64 = (0..n)
            .map(|i| sqrt_w[i] * sqrt_w[i] * (y[i] - mean).powi(2))
            .sum();
        if tss > 0.0 { 1.0 - rss / tss } else { 0.0 }
    } else {
        0.0
    }
}

/// Lag-1 autocorrelation of the weighted residuals (0 when the residuals vanish).
fn lag1_autocorrelation(residuals: &[f64], sqrt_w: &[f64], rss: f64) -> f64 {
    let n = residuals.len();
    if rss > 0.0 {
        (1..n)
            .map(|i| residuals[i] * sqrt_w[i] * residuals[i - 1] * sqrt_w[i - 1])
            .sum::<f64>()
            / rss
    } else {
        0.0
    }
}

/// Residual sums of squares when one extra column is added to a fixed weighted design,
/// for many candidate columns: the profile of a nonlinear parameter that enters a
/// single column (the transient time constant τ of `docs/coastdown.md`).
///
/// With the weighted, column-scaled fixed design `X_w = Q R` (thin QR, Q orthonormal)
/// and the residual `r = y_w − Q Qᵀ y_w`, adding a column `x` gives
/// `RSS(x) = ‖r‖² − (qᵀ r)² / ‖q‖²` with `q = x_w − Q Qᵀ x_w` (`r` is projected twice, for
/// orthogonality of the residual). One evaluation costs `O(n p)`,
/// against `O(n p²)` for a refit. The fixed design must have full rank (check it with
/// [`weighted_lsq`] first); the result is the same RSS a full fit would report.
#[derive(Debug, Clone)]
pub struct ProjectionBasis {
    q: Mat<f64>,
    sqrt_w: Vec<f64>,
    residual: Vec<f64>,
    rss: f64,
}

impl ProjectionBasis {
    /// Factors the fixed `n × p` design (rows weighted by `√w`, columns scaled).
    pub fn new(
        design: MatRef<'_, f64>,
        y: &[f64],
        weights: Option<&[f64]>,
    ) -> Result<Self, LsqError> {
        let n = design.nrows();
        let p = design.ncols();
        if y.len() != n || weights.is_some_and(|w| w.len() != n) {
            return Err(LsqError::ShapeMismatch {
                detail: format!("design {n}×{p}, {} observations", y.len()),
            });
        }
        if p == 0 || n < p + 1 {
            return Err(LsqError::TooFewRows {
                n_rows: n,
                n_columns: p,
                needed: p + 1,
            });
        }
        let sqrt_w: Vec<f64> = match weights {
            Some(w) => w.iter().map(|v| v.max(0.0).sqrt()).collect(),
            None => vec![1.0; n],
        };
        let mut xs = Mat::from_fn(n, p, |i, j| design[(i, j)] * sqrt_w[i]);
        for j in 0..p {
            let norm = xs.col(j).norm_l2();
            if !(norm > 0.0 && norm.is_finite()) {
                return Err(LsqError::NonFinite {
                    what: "design",
                    index: 0,
                });
            }
            for i in 0..n {
                xs[(i, j)] /= norm;
            }
        }
        let q = xs.as_ref().col_piv_qr().compute_thin_Q();
        let mut residual: Vec<f64> = (0..n).map(|i| y[i] * sqrt_w[i]).collect();
        project_out(q.as_ref(), &mut residual);
        project_out(q.as_ref(), &mut residual);
        let rss = residual.iter().map(|r| r * r).sum();
        Ok(Self {
            q,
            sqrt_w,
            residual,
            rss,
        })
    }

    /// Weighted RSS of the fixed design alone.
    pub fn rss(&self) -> f64 {
        self.rss
    }

    /// Weighted RSS with `column` (unweighted, length `n`) added; `None` when the column
    /// is numerically in the span of the fixed design (it adds nothing identifiable) or
    /// has the wrong length or non-finite entries.
    pub fn rss_with_column(&self, column: &[f64]) -> Option<f64> {
        self.fit_column(column).map(|(rss, _)| rss)
    }

    /// `(RSS, coefficient of column)` of the fit with `column` added (the coefficient
    /// is `qᵀ r / qᵀ q`, in the units of the unweighted column); `None` as for
    /// [`ProjectionBasis::rss_with_column`]. One pass: `c = Qᵀ x_w`,
    /// `‖q‖² = ‖x_w‖² − ‖c‖²`, `qᵀ r = x_wᵀ r` (r ⟂ Q).
    pub fn fit_column(&self, column: &[f64]) -> Option<(f64, f64)> {
        if column.len() != self.sqrt_w.len() || column.iter().any(|v| !v.is_finite()) {
            return None;
        }
        let x: Vec<f64> = column
            .iter()
            .zip(&self.sqrt_w)
            .map(|(c, w)| c * w)
            .collect();
        let norm2: f64 = x.iter().map(|v| v * v).sum();
        let mut in_span = 0.0;
        for j in 0..self.q.ncols() {
            let c = match self.q.col(j).try_as_col_major() {
                Some(col) => col
                    .as_slice()
                    .iter()
                    .zip(&x)
                    .map(|(a, b)| a * b)
                    .sum::<f64>(),
                None => {
                    let col = self.q.col(j);
                    (0..x.len()).map(|i| col[i] * x[i]).sum::<f64>()
                }
            };
            in_span += c * c;
        }
        let qq = norm2 - in_span;
        // Below ~1e-12 of ‖x‖² the difference has no reliable digits left.
        if norm2.is_nan() || norm2 <= 0.0 || qq <= 1e-12 * norm2 {
            return None;
        }
        let qr: f64 = x.iter().zip(&self.residual).map(|(a, b)| a * b).sum();
        Some(((self.rss - qr * qr / qq).max(0.0), qr / qq))
    }
}

/// `v ← v − Q (Qᵀ v)` for orthonormal columns `Q`.
fn project_out(q: MatRef<'_, f64>, v: &mut [f64]) {
    for j in 0..q.ncols() {
        // Columns of an owned `Mat` are contiguous; the strided path is a fallback.
        match q.col(j).try_as_col_major() {
            Some(col) => {
                let col = col.as_slice();
                let c: f64 = col.iter().zip(v.iter()).map(|(a, b)| a * b).sum();
                for (vi, qi) in v.iter_mut().zip(col) {
                    *vi -= c * qi;
                }
            }
            None => {
                let col = q.col(j);
                let c: f64 = (0..v.len()).map(|i| col[i] * v[i]).sum();
                for (i, vi) in v.iter_mut().enumerate() {
                    *vi -= c * col[i];
                }
            }
        }
    }
}

/// Correlation matrix `C_ij / √(C_ii C_jj)` of a square covariance (1 on the diagonal,
/// 0 where a variance is not positive).
pub fn correlation_from_covariance(covariance: &[Vec<f64>]) -> Vec<Vec<f64>> {
    let se: Vec<f64> = (0..covariance.len())
        .map(|j| covariance[j].get(j).map_or(0.0, |v| v.max(0.0).sqrt()))
        .collect();
    covariance
        .iter()
        .enumerate()
        .map(|(a, row)| {
            row.iter()
                .enumerate()
                .map(|(b, &c)| {
                    let d = se[a] * se.get(b).copied().unwrap_or(0.0);
                    if d > 0.0 {
                        c / d
                    } else if a == b {
                        1.0
                    } else {
                        0.0
                    }
                })
                .collect()
        })
        .collect()
}

/// Minimises `f(e^x)` over `x ∈ [a, b]` by Brent's method (R. P. Brent, *Algorithms for
/// Minimization without Derivatives*, 1973, ch. 5): golden-section steps, and a parabola
/// through the three best points wherever its vertex falls safely inside the bracket. On a
/// smooth profile the parabolic steps converge superlinearly, so it needs about half the
/// evaluations of golden section alone for the same `tolerance` (in `x`). Returns the best
/// point as `e^x` and its value, so the caller need not evaluate it again. Used where one
/// evaluation is a whole least-squares fit (the profiled τ and σ_r).
#[expect(
    clippy::float_cmp,
    reason = "Brent's bookkeeping asks whether two of its points are the same point, not close"
)]
pub fn brent_min_ln(a: f64, b: f64, tolerance: f64, f: &impl Fn(f64) -> f64) -> (f64, f64) {
    const GOLDEN: f64 = 0.381_966_011_250_105_1; // (3 − √5) / 2
    let (mut a, mut b) = (a.min(b), a.max(b));
    let mut x = a + GOLDEN * (b - a);
    let (mut w, mut v) = (x, x);
    let mut fx = f(x.exp());
    let (mut fw, mut fv) = (fx, fx);
    // `d` is the last step, `e` the one before: a parabolic step must be less than half of
    // `e`, or the method falls back to golden section (Brent's safeguard against cycling).
    let (mut d, mut e) = (0.0_f64, 0.0_f64);
    let eps = f64::EPSILON.sqrt();
    for _ in 0..200 {
        let m = 0.5 * (a + b);
        let tol1 = eps * x.abs() + tolerance / 3.0;
        let tol2 = 2.0 * tol1;
        if (x - m).abs() <= tol2 - 0.5 * (b - a) {
            break;
        }
        let mut parabolic = false;
        if e.abs() > tol1 {
            let r = (x - w) * (fx - fv);
            let q = (x - v) * (fx - fw);
            let mut p = (x - v) * q - (x - w) * r;
            let mut q = 2.0 * (q - r);
            if q > 0.0 {
                p = -p;
            } else {
                q = -q;
            }
            let previous = e;
            e = d;
            if p.abs() < (0.5 * q * previous).abs() && p > q * (a - x) && p < q * (b - x) {
                d = p / q;
                let u = x + d;
                // Not closer to an end than the tolerance: f is not evaluated there twice.
                if u - a < tol2 || b - u < tol2 {
                    d = if x < m { tol1 } else { -tol1 };
                }
                parabolic = true;
            }
        }
        if !parabolic {
            e = if x < m { b - x } else { a - x };
            d = GOLDEN * e;
        }
        let u = if d.abs() >= tol1 {
            x + d
        } else {
            x + tol1.copysign(d)
        };
        let fu = f(u.exp());
        if fu <= fx {
            if u < x {
                b = x;
            } else {
                a = x;
            }
            (v, fv) = (w, fw);
            (w, fw) = (x, fx);
            (x, fx) = (u, fu);
        } else {
            if u < x {
                a = u;
            } else {
                b = u;
            }
            if fu <= fw || w == x {
                (v, fv) = (w, fw);
                (w, fw) = (u, fu);
            } else if fu <= fv || v == x || v == w {
                (v, fv) = (u, fu);
            }
        }
    }
    (x.exp(), fx)
}

/// The 95 % profile interval of a scale parameter profiled on `grid` (ascending, `rss` its
/// weighted RSS at each point, `hat` the refined minimum with `rss_min`): the values where
/// `RSS(x) − RSS_min = delta` on either side, each found in `ln x` between `hat` and the first
/// grid point beyond `delta` to the precision of `bisections` halvings of that bracket. The
/// root is found by false position with the Illinois modification (the end kept twice has
/// its value halved), which converges superlinearly on a smooth profile and so needs a few
/// evaluations where bisection needs `bisections`; it is capped at `2 · bisections` and then
/// ends with the bracket's mid-point. An end with no such grid point is the grid's end and is
/// reported open. Returns `([lo, hi], open_below, open_above)`.
pub fn profile_interval_ln(
    grid: &[f64],
    rss: &[f64],
    (hat, rss_min): (f64, f64),
    delta: f64,
    bisections: usize,
    rss_at: &impl Fn(f64) -> f64,
) -> ([f64; 2], bool, bool) {
    // g(x) = RSS(e^x) − RSS_min − delta: −delta at the minimum, > 0 at the grid point
    // beyond (its RSS is known), so the root is bracketed from the start.
    let crossing = |to: f64, rss_to: f64| {
        let (mut inside, mut g_in) = (hat.ln(), -delta);
        let (mut outside, mut g_out) = (to.ln(), rss_to - rss_min - delta);
        let tolerance = (outside - inside).abs() / 2_f64.powi(bisections as i32);
        let mut kept = 0_i8;
        // No estimate yet: the first interpolation cannot pass for converged.
        let mut estimate = f64::NAN;
        for _ in 0..2 * bisections {
            if (outside - inside).abs() <= tolerance || g_out <= g_in {
                break;
            }
            let x = outside - g_out * (outside - inside) / (g_out - g_in);
            let g = rss_at(x.exp()) - rss_min - delta;
            let step = (x - estimate).abs();
            estimate = x;
            if g <= 0.0 {
                (inside, g_in) = (x, g);
                if kept == 1 {
                    g_out *= 0.5;
                }
                kept = 1;
            } else {
                (outside, g_out) = (x, g);
                if kept == -1 {
                    g_in *= 0.5;
                }
                kept = -1;
            }
            // Converged: the estimate moved less than the precision asked, or hit the root.
            if step <= tolerance || g == 0.0 {
                return estimate.exp();
            }
        }
        (0.5 * (inside + outside)).exp()
    };
    let below = grid
        .iter()
        .zip(rss)
        .rev()
        .find(|(g, r)| **g < hat && **r - rss_min > delta);
    let above = grid
        .iter()
        .zip(rss)
        .find(|(g, r)| **g > hat && **r - rss_min > delta);
    let first = grid.first().copied().unwrap_or(hat);
    let last = grid.last().copied().unwrap_or(hat);
    let lo = below.map_or(first, |(&g, &r)| crossing(g, r));
    let hi = above.map_or(last, |(&g, &r)| crossing(g, r));
    ([lo, hi], below.is_none(), above.is_none())
}

/// Two-sided Student-t quantile `t_{(1+confidence)/2, dof}`; falls back to the normal
/// quantile 1.96-style value if statrs rejects the arguments (it cannot for dof ≥ 1 and
/// a confidence in (0, 1), which the callers guarantee).
pub fn student_t_quantile(confidence: f64, dof: usize) -> f64 {
    let level = confidence.clamp(1e-6, 1.0 - 1e-12);
    match StudentsT::new(0.0, 1.0, dof.max(1) as f64) {
        Ok(t) => t.inverse_cdf(0.5 + 0.5 * level),
        // Unreachable for dof ≥ 1; the normal 97.5 % point keeps the contract "no panic".
        Err(_) => Z_975,
    }
}

/// The 95 % two-sided Student-t quantile `t_{0.975, dof}` of interval half-widths
/// `t · se`.
pub fn student_t_95(dof: usize) -> f64 {
    student_t_quantile(crate::estimate::constants::CONFIDENCE_95, dof)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// The golden section search that Brent's method replaced, as the reference of its test:
    /// minimises `f(e^x)` over `x ∈ [a, b]` until the bracket is narrower than `tolerance`
    /// (in `x`); the bracket's mid-point, as `e^x`.
    fn golden_section_ln(mut a: f64, mut b: f64, tolerance: f64, f: &impl Fn(f64) -> f64) -> f64 {
        let g = 0.5 * (5f64.sqrt() - 1.0);
        let mut c = b - g * (b - a);
        let mut d = a + g * (b - a);
        let (mut fc, mut fd) = (f(c.exp()), f(d.exp()));
        while b - a > tolerance {
            if fc < fd {
                b = d;
                d = c;
                fd = fc;
                c = b - g * (b - a);
                fc = f(c.exp());
            } else {
                a = c;
                c = d;
                fc = fd;
                d = a + g * (b - a);
                fd = f(d.exp());
            }
        }
        (0.5 * (a + b)).exp()
    }

    /// A smooth, asymmetric profile in `x = ln σ` with its minimum at `x = 0.3`, counting
    /// its evaluations.
    fn counted_profile() -> (
        std::cell::Cell<usize>,
        impl Fn(f64, &std::cell::Cell<usize>) -> f64,
    ) {
        let f = |sigma: f64, calls: &std::cell::Cell<usize>| {
            calls.set(calls.get() + 1);
            let d = sigma.ln() - 0.3;
            1.0 + d * d + 0.4 * d * d * d + 0.2 * d.powi(4)
        };
        (std::cell::Cell::new(0), f)
    }

    #[test]
    fn brent_finds_the_golden_section_minimum_with_fewer_evaluations() {
        let (calls, f) = counted_profile();
        let golden = golden_section_ln(-1.0, 1.5, 1e-4, &|s| f(s, &calls));
        let golden_calls = calls.replace(0);
        let (brent, value) = brent_min_ln(-1.0, 1.5, 1e-4, &|s| f(s, &calls));
        let brent_calls = calls.get();
        assert!((golden.ln() - 0.3).abs() < 1e-4, "golden {}", golden.ln());
        assert!((brent.ln() - 0.3).abs() < 1e-4, "brent {}", brent.ln());
        assert!(
            (value - f(brent, &calls)).abs() < 1e-15,
            "the value is the point's"
        );
        assert!(
            2 * brent_calls <= golden_calls + 2,
            "Brent {brent_calls} evaluations, golden section {golden_calls}"
        );
    }

    #[test]
    fn the_interval_ends_match_bisection_with_fewer_evaluations() {
        // RSS(x) = 1 + (x − 0.3)² + …: the ends where it rises by delta = 0.5.
        let (calls, f) = counted_profile();
        let grid: Vec<f64> = (0..11).map(|i| (-2.0 + 0.5 * i as f64).exp()).collect();
        let rss: Vec<f64> = grid.iter().map(|&g| f(g, &calls)).collect();
        let hat = 0.3_f64.exp();
        calls.set(0);
        let ([lo, hi], open_lo, open_hi) =
            profile_interval_ln(&grid, &rss, (hat, 1.0), 0.5, 20, &|s| f(s, &calls));
        assert!(!open_lo && !open_hi);
        // The exact ends, by many bisections of the profile itself.
        let root = |mut inside: f64, mut outside: f64| {
            for _ in 0..100 {
                let mid = 0.5 * (inside + outside);
                let d = mid - 0.3;
                if d * d + 0.4 * d * d * d + 0.2 * d.powi(4) <= 0.5 {
                    inside = mid;
                } else {
                    outside = mid;
                }
            }
            inside
        };
        let (want_lo, want_hi) = (root(0.3, -2.0), root(0.3, 2.0));
        // 20 bisections of a bracket of at most 2.5 in ln σ: 2.4e-6.
        assert!((lo.ln() - want_lo).abs() < 3e-6, "{} vs {want_lo}", lo.ln());
        assert!((hi.ln() - want_hi).abs() < 3e-6, "{} vs {want_hi}", hi.ln());
        assert!(
            calls.get() <= 20,
            "{} evaluations for both ends, where bisection takes 40",
            calls.get()
        );
    }

    #[test]
    fn exact_polynomial_is_recovered() {
        // y = 1 − 2x + 0.5x², noise-free: coefficients exact, residuals ~0.
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.5).collect();
        let rows: Vec<f64> = xs.iter().flat_map(|&x| [1.0, x, x * x]).collect();
        let y: Vec<f64> = xs.iter().map(|&x| 1.0 - 2.0 * x + 0.5 * x * x).collect();
        let pb = LsqProblem::from_row_major(&rows, y, None, names(&["c0", "c1", "c2"])).unwrap();
        let fit = pb.fit(&LsqOptions::default()).unwrap();
        for (got, want) in fit.coefficients.iter().zip([1.0, -2.0, 0.5]) {
            assert!((got - want).abs() < 1e-10, "{got} vs {want}");
        }
        assert!(fit.rmse < 1e-10);
        assert_eq!(fit.rank, 3);
        assert_eq!(fit.dof, 17);
    }

    #[test]
    fn straight_line_covariance_matches_hand_computation() {
        // x = 0,1,2,3; y = 1, 3, 2, 5. Hand computation:
        // XᵀX = [[4, 6], [6, 14]], det 20, (XᵀX)⁻¹ = [[0.7, −0.3], [−0.3, 0.2]];
        // β = (1.1, 1.1); residuals (−0.1, 0.8, −1.3, 0.6), RSS = 2.7, s² = 1.35.
        let rows = [1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0];
        let y = vec![1.0, 3.0, 2.0, 5.0];
        let pb = LsqProblem::from_row_major(&rows, y, None, names(&["a", "b"])).unwrap();
        let fit = pb.fit(&LsqOptions::default()).unwrap();
        assert!((fit.coefficients[0] - 1.1).abs() < 1e-12);
        assert!((fit.coefficients[1] - 1.1).abs() < 1e-12);
        assert!((fit.rss - 2.7).abs() < 1e-12);
        assert!((fit.sigma2 - 1.35).abs() < 1e-12);
        let want = [[0.945, -0.405], [-0.405, 0.27]];
        for (got_row, want_row) in fit.covariance.iter().zip(want) {
            for (got, want) in got_row.iter().zip(want_row) {
                assert!((got - want).abs() < 1e-12);
            }
        }
        // t_{0.975, 2} = 4.302652729911275
        assert!((fit.t_quantile - 4.302_652_729_911_275).abs() < 1e-9);
        let se_b = 0.27f64.sqrt();
        assert!((fit.intervals[1][1] - (1.1 + 4.302_652_729_911_275 * se_b)).abs() < 1e-9);
        assert!((fit.correlation[0][1] - (-0.405 / (0.945f64 * 0.27).sqrt())).abs() < 1e-12);
        // Leverage of a straight line: 1/n + (x − x̄)²/Sxx, x̄ = 1.5, Sxx = 5.
        for (i, h) in fit.leverage.iter().enumerate() {
            let want = 0.25 + (i as f64 - 1.5).powi(2) / 5.0;
            assert!((h - want).abs() < 1e-12);
        }
        assert!((fit.leverage.iter().sum::<f64>() - 2.0).abs() < 1e-12);
    }

    #[test]
    fn weights_equal_repeated_rows() {
        // Weight 2 on a row is the same as that row appearing twice (for β).
        let rows = [1.0, 0.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0];
        let y = vec![1.0, 3.0, 2.0, 5.0];
        let w = vec![1.0, 2.0, 1.0, 1.0];
        let pb = LsqProblem::from_row_major(&rows, y, Some(w), names(&["a", "b"])).unwrap();
        let fit = pb.fit(&LsqOptions::default()).unwrap();
        let rows2 = [1.0, 0.0, 1.0, 1.0, 1.0, 1.0, 1.0, 2.0, 1.0, 3.0];
        let y2 = vec![1.0, 3.0, 3.0, 2.0, 5.0];
        let pb2 = LsqProblem::from_row_major(&rows2, y2, None, names(&["a", "b"])).unwrap();
        let fit2 = pb2.fit(&LsqOptions::default()).unwrap();
        for j in 0..2 {
            assert!((fit.coefficients[j] - fit2.coefficients[j]).abs() < 1e-12);
        }
    }

    #[test]
    fn badly_scaled_columns_are_fine() {
        // Columns differing by 12 orders of magnitude: scaling keeps this well posed.
        let xs: Vec<f64> = (0..30).map(|i| i as f64).collect();
        let rows: Vec<f64> = xs.iter().flat_map(|&x| [1e6, x * 1e-6]).collect();
        let y: Vec<f64> = xs.iter().map(|&x| 3.0 + 2.0 * x).collect();
        let pb = LsqProblem::from_row_major(&rows, y, None, names(&["a", "b"])).unwrap();
        let fit = pb.fit(&LsqOptions::default()).unwrap();
        assert!((fit.coefficients[0] - 3e-6).abs() < 1e-16);
        assert!((fit.coefficients[1] - 2e6).abs() < 1e-4);
        assert!(fit.condition_number < 10.0);
    }

    #[test]
    fn rank_deficiency_names_the_dependent_column() {
        // Column c = 2a − b: exactly collinear.
        let xs: Vec<f64> = (0..10).map(|i| i as f64).collect();
        let rows: Vec<f64> = xs.iter().flat_map(|&x| [1.0, x, 2.0 - x, x * x]).collect();
        let y: Vec<f64> = xs.iter().map(|&x| x * x + 1.0).collect();
        let pb = LsqProblem::from_row_major(&rows, y, None, names(&["a", "b", "c", "d"])).unwrap();
        match pb.fit(&LsqOptions::default()) {
            Err(LsqError::RankDeficient {
                rank,
                dependent,
                dependent_indices,
                condition_number,
                ..
            }) => {
                assert_eq!(rank, 3);
                assert_eq!(dependent.len(), 1);
                assert!(["a", "b", "c"].contains(&dependent[0].as_str()));
                assert!(condition_number > 1e10);
                // Dropping the named column leaves a solvable problem.
                let keep: Vec<usize> = (0..4).filter(|j| !dependent_indices.contains(j)).collect();
                let fit = pb.fit_columns(&keep, &LsqOptions::default()).unwrap();
                assert_eq!(fit.rank, 3);
                assert!(fit.rmse < 1e-9);
            }
            other => panic!("expected rank deficiency, got {other:?}"),
        }
    }

    #[test]
    fn projection_basis_matches_a_full_refit() {
        let xs: Vec<f64> = (0..40).map(|i| i as f64 * 0.25).collect();
        let rows: Vec<f64> = xs.iter().flat_map(|&x| [1.0, x]).collect();
        let y: Vec<f64> = xs
            .iter()
            .map(|&x| 1.0 + 0.3 * x + (0.7 * x).sin())
            .collect();
        let w: Vec<f64> = xs.iter().map(|&x| 1.0 / (1.0 + x)).collect();
        let fixed =
            LsqProblem::from_row_major(&rows, y.clone(), Some(w.clone()), names(&["a", "b"]))
                .unwrap();
        let basis = ProjectionBasis::new(fixed.design.as_ref(), &y, Some(&w)).unwrap();
        let extra: Vec<f64> = xs.iter().map(|&x| (0.7 * x).sin() + 0.1 * x * x).collect();
        let rows3: Vec<f64> = xs
            .iter()
            .zip(&extra)
            .flat_map(|(&x, &e)| [1.0, x, e])
            .collect();
        let full = LsqProblem::from_row_major(&rows3, y, Some(w), names(&["a", "b", "c"]))
            .unwrap()
            .fit(&LsqOptions::default())
            .unwrap();
        let (got, coef) = basis.fit_column(&extra).unwrap();
        assert!(
            (got - full.rss).abs() < 1e-9 * (1.0 + full.rss),
            "{got} vs {}",
            full.rss
        );
        assert!((coef - full.coefficients[2]).abs() < 1e-9 * (1.0 + coef.abs()));
        // A column in the span adds nothing.
        let inside: Vec<f64> = xs.iter().map(|&x| 2.0 - x).collect();
        assert!(basis.rss_with_column(&inside).is_none());
    }

    #[test]
    fn degenerate_inputs_are_errors_not_panics() {
        let opts = LsqOptions::default();
        let empty = LsqProblem::from_row_major(&[], vec![], None, names(&["a"])).unwrap();
        assert!(matches!(empty.fit(&opts), Err(LsqError::TooFewRows { .. })));
        let zero_col =
            LsqProblem::from_row_major(&[0.0, 0.0, 0.0], vec![1.0, 2.0, 3.0], None, names(&["a"]))
                .unwrap();
        let r = zero_col.fit(&opts);
        assert!(matches!(r, Err(LsqError::RankDeficient { .. })), "{r:?}");
        let nan = LsqProblem::from_row_major(
            &[1.0, f64::NAN, 1.0],
            vec![1.0, 2.0, 3.0],
            None,
            names(&["a"]),
        )
        .unwrap();
        assert!(matches!(nan.fit(&opts), Err(LsqError::NonFinite { .. })));
        assert!(matches!(
            LsqProblem::from_row_major(&[1.0, 2.0], vec![1.0], None, names(&["a"])),
            Err(LsqError::ShapeMismatch { .. })
        ));
        let bad_cols =
            LsqProblem::from_row_major(&[1.0, 1.0, 1.0], vec![1.0, 2.0, 3.0], None, names(&["a"]))
                .unwrap();
        assert!(matches!(
            bad_cols.fit_columns(&[3], &opts),
            Err(LsqError::ShapeMismatch { .. })
        ));
    }
}
