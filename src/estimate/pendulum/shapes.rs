//! The alternative transient shape of the pendulum, exponential relaxation
//! (`docs/pendulum.md`, "Alternative transient shape"), and its comparison with the
//! documented window shape (`docs/statistics.md#transient-shapes`).
//!
//! # The shape
//!
//! After each reversal the resistance relaxes from `Cr1 + Cr2` towards `Cr1` with the
//! distance rolled `s` since the reversal:
//!
//! ```text
//! c(s) = Cr1 + Cr2 e^(−s/σ_r)
//! E_k  = E_0 − Cr1 S1_k − Cr2 R_k(σ_r) + θ_off M g e sin θ_k  [− b V_k]
//! R_k(σ_r) = Σ_{j<k} ∫_j N e^(−s/σ_r) ds
//! ```
//!
//! # The column without θ̈
//!
//! As for `∫ N ds` (`design`), the θ̈ term of `N = M [g + e (θ̇² cos θ + θ̈ sin θ)]` is
//! integrated by parts; the weight `w(s) = e^(−s/σ_r)` adds one term because
//! `dw/dt = −w r |θ̇| / σ_r`. Over a whole half-swing (θ̇ = 0 at both ends)
//!
//! ```text
//! ∫ N w ds = M g σ_r (1 − e^(−d/σ_r))
//!          + M r e [ ½ ∫ |θ̇|³ cos θ w dt + (r / 2σ_r) ∫ θ̇³ sin θ w dt ]
//! ```
//!
//! with `d = r_e |Δθ|` from the refined turning-point angles. As `σ_r → ∞` it tends to
//! `∫ N ds`, the steady column.
//!
//! # The profile
//!
//! σ_r enters one column, so it is profiled: the weighted RSS of the linear fit (the
//! window design with the ℓ2 column replaced by `R(σ_r)`) on a log grid of
//! [`GRID_POINTS`] values between [`SIGMA_MIN_M`] and the longest half-swing, refined by
//! Brent's method in ln σ_r, with the 95 % profile interval
//! `RSS(σ_r) − RSS(σ̂_r) ≤ s² t²_{0.975, n−p}`. The final fit adds the Gauss–Newton column
//! `Ĉr2 ∂R/∂σ_r` at σ̂_r, so the standard error of Cr1 under this shape includes the
//! uncertainty of σ_r.
//!
//! # The decision
//!
//! `comparison::judge` with [`SHIFT_SE`] and [`AIC_MARGIN`]: the two shapes are not
//! nested (neither is the other with a parameter fixed), so there is no F test.

use super::design::{PassResult, SampleTrig};
use super::rig::PendulumRig;
use crate::estimate::comparison::{self, ShapeComparison};
use crate::estimate::constants::GRAVITY_M_S2;
use crate::estimate::lsq::{
    LsqError, LsqFit, LsqOptions, ProjectionBasis, brent_min_ln, profile_interval_ln, student_t_95,
    weighted_lsq,
};
use crate::estimate::report::{Parameter, Warning};
use crate::estimate::signal::TurningPointAnalysis;
use faer::Mat;

/// Smallest σ_r of the profile, m: well below any contact patch, and still resolved by the
/// samples near a reversal (where the rig moves slowly).
pub(super) const SIGMA_MIN_M: f64 = 0.005;
/// Points of the coarse log grid of σ_r; the minimum is then refined by Brent's method.
pub(super) const GRID_POINTS: usize = 11;
/// Shift of Cr1 between the shapes, in the window fit's standard errors, above which the
/// shape is a doubt (see `docs/statistics.md#transient-shapes` for the calibration).
pub const SHIFT_SE: f64 = 2.0;
/// The relaxation shape counts as a contender unless its AIC is worse than the window's
/// by more than this.
pub const AIC_MARGIN: f64 = 2.0;
/// Beyond this many σ_r the weight `e^(−s/σ_r)` is below 1e-15 of its start: the rest of
/// the half-swing adds nothing to the column.
const CUTOFF_SIGMAS: f64 = 36.0;

/// Widest spread of `s` within one [`Block`], m: half of [`SIGMA_MIN_M`], so that every
/// σ_r of the profile has `|s − s₀| / σ_r ≤ ½` inside a block.
const BLOCK_WIDTH_M: f64 = 0.5 * SIGMA_MIN_M;
/// Highest power of the blocks' moments: the remainder of the series of `e^(−x)` after
/// `x^ORDER / ORDER!` is below `x^(ORDER+1) / (ORDER+1)! · e^|x|`, about 2e-11 at `|x| = ½`.
const ORDER: usize = 10;
/// `1/(k+1)` for k = 0..=ORDER: the series' terms multiply by these instead of dividing.
const RECIPROCALS: [f64; ORDER + 1] = {
    let mut out = [0.0; ORDER + 1];
    let mut k = 0;
    while k <= ORDER {
        out[k] = 1.0 / (k + 1) as f64;
        k += 1;
    }
    out
};
/// Remainder of the series accepted when fewer terms will do (a longer σ_r, a smaller `x`).
const SERIES_TOLERANCE: f64 = 1e-13;

/// The samples of a run of `s` no wider than [`BLOCK_WIDTH_M`], summed as moments about
/// its first sample's `s₀`:
///
/// ```text
/// Σ_i a_i e^(−s_i/σ) = e^(−s₀/σ) Σ_k A_k (−1/σ)^k,   A_k = Σ_i a_i (s_i − s₀)^k / k!
/// ```
///
/// so that the column at any σ_r costs one exponential and a short polynomial per block,
/// not one exponential per sample.
struct Block {
    s0: f64,
    a: [f64; ORDER + 1],
    b: [f64; ORDER + 1],
}

/// Per-sample terms of one half-swing, and the same summed by [`Block`]s.
struct SwingSamples {
    /// `d = r_e |Δθ|` between the refined turning-point angles, m.
    length_m: f64,
    /// Distance rolled since the reversal at each sample, m.
    s: Vec<f64>,
    /// Trapezoid weight × `|θ̇|³ cos θ`.
    a: Vec<f64>,
    /// Trapezoid weight × `θ̇³ sin θ`.
    b: Vec<f64>,
    /// The samples in blocks, in order.
    blocks: Vec<Block>,
}

impl SwingSamples {
    /// Groups the samples into [`Block`]s.
    fn block(&mut self) {
        let mut i = 0;
        while i < self.s.len() {
            let s0 = self.s[i];
            let mut block = Block {
                s0,
                a: [0.0; ORDER + 1],
                b: [0.0; ORDER + 1],
            };
            while i < self.s.len() && (self.s[i] - s0).abs() <= BLOCK_WIDTH_M {
                let dx = self.s[i] - s0;
                // (s − s₀)^k / k!, built up term by term.
                let (ai, bi) = (self.a[i], self.b[i]);
                let mut power = 1.0;
                for ((a, b), recip) in block.a.iter_mut().zip(&mut block.b).zip(RECIPROCALS) {
                    *a += ai * power;
                    *b += bi * power;
                    power *= dx * recip;
                }
                i += 1;
            }
            self.blocks.push(block);
        }
    }

    /// `(Σ a_i e^(−s_i/σ), Σ b_i e^(−s_i/σ))` over the samples within [`CUTOFF_SIGMAS`] σ of
    /// the reversal: by blocks when `terms` (the series' length for this σ) is given, else
    /// sample by sample.
    fn weighted_sums(&self, sigma_r: f64, terms: Option<usize>) -> (f64, f64) {
        let (mut a, mut b) = (0.0, 0.0);
        let cutoff = CUTOFF_SIGMAS * sigma_r;
        match terms {
            Some(terms) => {
                let u = -1.0 / sigma_r;
                for block in &self.blocks {
                    if block.s0 > cutoff {
                        break;
                    }
                    // Horner's rule in u = −1/σ.
                    let (mut pa, mut pb) = (0.0, 0.0);
                    for k in (0..terms).rev() {
                        pa = pa * u + block.a[k];
                        pb = pb * u + block.b[k];
                    }
                    let wt = (u * block.s0).exp();
                    a += pa * wt;
                    b += pb * wt;
                }
            }
            None => {
                for i in 0..self.s.len() {
                    if self.s[i] > cutoff {
                        break;
                    }
                    let wt = (-self.s[i] / sigma_r).exp();
                    a += self.a[i] * wt;
                    b += self.b[i] * wt;
                }
            }
        }
        (a, b)
    }
}

/// Terms of the series of `e^(−x)` needed for `|x| ≤ BLOCK_WIDTH_M / σ_r` within
/// [`SERIES_TOLERANCE`], or `None` when σ_r is too short for the blocks (below
/// `2 BLOCK_WIDTH_M`, outside the profile) and the sums go sample by sample.
fn series_terms(sigma_r: f64) -> Option<usize> {
    let x = BLOCK_WIDTH_M / sigma_r;
    // A little beyond ½, so that the central difference about σ̂_r = SIGMA_MIN_M stays on
    // one path; the bound below still holds there.
    if x.is_nan() || x > 0.51 {
        return None;
    }
    // Remainder after the terms up to x^k/k!: below x^(k+1)/(k+1)! · e^x.
    let mut remainder = x * x.exp();
    for k in 0..ORDER {
        if remainder <= SERIES_TOLERANCE {
            return Some(k + 1);
        }
        remainder *= x / (k + 2) as f64;
    }
    Some(ORDER + 1)
}

/// The relaxation column's ingredients for every half-swing.
pub(super) struct RelaxationDesign {
    swings: Vec<SwingSamples>,
    mass_kg: f64,
    cg_offset_m: f64,
    radius_m: f64,
}

impl RelaxationDesign {
    /// Collects the per-sample terms between consecutive turning points, with angles
    /// corrected by `offset` (the offset of the pass whose design is reused).
    pub(super) fn new(
        rig: &PendulumRig,
        tpa: &TurningPointAnalysis,
        trig: &SampleTrig,
        t: &[f64],
        offset: f64,
    ) -> Self {
        let r = rig.rolling_radius_m;
        let (sm, w) = (&tpa.sg.smooth, &tpa.sg.d1);
        // cos(θ − o) and sin(θ − o) from the fit's sin θ and cos θ.
        let (sin_o, cos_o) = offset.sin_cos();
        let swings = tpa
            .turning_points
            .windows(2)
            .map(|p| {
                let (ia, ib) = (p[0].index, p[1].index.min(t.len().saturating_sub(1)));
                let theta_a = p[0].angle_rad;
                let mut out = SwingSamples {
                    length_m: r * (p[1].angle_rad - p[0].angle_rad).abs(),
                    s: Vec::with_capacity(ib.saturating_sub(ia) + 1),
                    a: Vec::with_capacity(ib.saturating_sub(ia) + 1),
                    b: Vec::with_capacity(ib.saturating_sub(ia) + 1),
                    blocks: Vec::new(),
                };
                for i in ia..=ib {
                    // Trapezoid rule: half of each neighbouring interval.
                    let left = if i > ia { t[i] - t[i - 1] } else { 0.0 };
                    let right = if i < ib { t[i + 1] - t[i] } else { 0.0 };
                    let h = 0.5 * (left + right);
                    let cos_th = trig.cos[i] * cos_o + trig.sin[i] * sin_o;
                    let sin_th = trig.sin[i] * cos_o - trig.cos[i] * sin_o;
                    // θ̇³ = sign(θ̇) |θ̇|³.
                    let w3 = trig.w3[i];
                    out.s.push(r * (sm[i] - theta_a).abs());
                    out.a.push(h * w3 * cos_th);
                    out.b.push(h * w3.copysign(w[i]) * sin_th);
                }
                out.block();
                out
            })
            .collect();
        Self {
            swings,
            mass_kg: rig.mass_kg,
            cg_offset_m: rig.cg_offset_m,
            radius_m: r,
        }
    }

    /// Longest half-swing, m.
    pub(super) fn longest_swing_m(&self) -> f64 {
        self.swings.iter().map(|s| s.length_m).fold(0.0, f64::max)
    }

    /// `∫_j N e^(−s/σ_r) ds` of every half-swing (see the module docs), N m.
    pub(super) fn swing_integrals(&self, sigma_r: f64) -> Vec<f64> {
        self.integrals_with(sigma_r, series_terms(sigma_r))
    }

    /// [`Self::swing_integrals`] sample by sample, each with its own exponential: the
    /// reference the blocks' series is tested against.
    #[cfg(test)]
    pub(super) fn swing_integrals_by_sample(&self, sigma_r: f64) -> Vec<f64> {
        self.integrals_with(sigma_r, None)
    }

    /// The integrals with the weighted sums by blocks (`terms` of the series) or, with
    /// `None`, sample by sample.
    fn integrals_with(&self, sigma_r: f64, terms: Option<usize>) -> Vec<f64> {
        let (m, e, r) = (self.mass_kg, self.cg_offset_m, self.radius_m);
        self.swings
            .iter()
            .map(|sw| {
                let (a, b) = sw.weighted_sums(sigma_r, terms);
                let stat = GRAVITY_M_S2 * sigma_r * (-(-sw.length_m / sigma_r).exp_m1());
                m * (stat + r * e * (0.5 * a + r / (2.0 * sigma_r) * b))
            })
            .collect()
    }

    /// The design column `−R_k(σ_r)`, one entry per turning point.
    pub(super) fn column(&self, sigma_r: f64) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.swings.len() + 1);
        let mut acc = 0.0;
        out.push(0.0);
        for v in self.swing_integrals(sigma_r) {
            acc += v;
            out.push(-acc);
        }
        out
    }
}

/// The σ_r profile.
#[derive(Debug, Clone)]
pub(super) struct SigmaProfile {
    /// σ̂_r, m.
    pub(super) sigma_hat_m: f64,
    /// 95 % profile interval, m (grid ends where the profile stays inside).
    pub(super) interval_m: [f64; 2],
    /// Weighted RSS at σ̂_r.
    pub(super) rss_min: f64,
    /// Whether no σ_r above σ̂_r up to the longest half-swing is rejected: the data do not
    /// tell the relaxation from a change of the steady resistance along the swing.
    pub(super) open_above: bool,
}

/// Profiles σ_r over the log grid and refines the minimum (module docs). `None` when the
/// fixed design cannot be factored or no grid point gives an identifiable column.
pub(super) fn profile_sigma(
    relax: &RelaxationDesign,
    fixed: &Mat<f64>,
    y: &[f64],
    w: &[f64],
) -> Option<SigmaProfile> {
    let basis = ProjectionBasis::new(fixed.as_ref(), y, Some(w)).ok()?;
    let rss_at = |sigma: f64| {
        basis
            .rss_with_column(&relax.column(sigma))
            .unwrap_or(f64::INFINITY)
    };
    let hi_m = relax.longest_swing_m().max(2.0 * SIGMA_MIN_M);
    let (lo, hi) = (SIGMA_MIN_M.ln(), hi_m.ln());
    let m = GRID_POINTS;
    let grid: Vec<f64> = (0..m)
        .map(|i| (lo + (hi - lo) * i as f64 / (m - 1) as f64).exp())
        .collect();
    let rss: Vec<f64> = grid.iter().map(|&s| rss_at(s)).collect();
    let (i_min, r_min) = rss
        .iter()
        .copied()
        .enumerate()
        .fold(
            (0, f64::INFINITY),
            |acc, (i, r)| if r < acc.1 { (i, r) } else { acc },
        );
    if !r_min.is_finite() {
        return None;
    }
    // A bracket of 2e-3 in ln σ_r (0.2 %) is far inside any profile interval.
    let (sigma_hat, rss_hat) = brent_min_ln(
        grid[i_min.saturating_sub(1)].ln(),
        grid[(i_min + 1).min(m - 1)].ln(),
        2e-3,
        &rss_at,
    );
    let (sigma_hat, rss_min) = if rss_hat <= r_min {
        (sigma_hat, rss_hat)
    } else {
        (grid[i_min], r_min)
    };
    let n = y.len();
    let dof = n.saturating_sub(fixed.ncols() + 2).max(1);
    let t = student_t_95(dof);
    let delta = rss_min / dof as f64 * t * t;
    let ([lo_end, hi_end], _, open_above) =
        profile_interval_ln(&grid, &rss, (sigma_hat, rss_min), delta, 10, &rss_at);
    Some(SigmaProfile {
        sigma_hat_m: sigma_hat,
        interval_m: [lo_end, hi_end],
        rss_min,
        open_above,
    })
}

/// The relaxation fit at σ̂_r.
pub(super) struct RelaxationFit {
    /// The linear fit (fixed columns, `cr2`, and the Gauss–Newton `sigma_r_step_m` column
    /// when it could be added).
    pub(super) fit: LsqFit,
    /// The σ_r profile.
    pub(super) profile: SigmaProfile,
}

/// Fits the relaxation shape on the final window pass's rows: its design with the ℓ2
/// column replaced by `R(σ̂_r)` (same rows, weights and angle offset). `None` when the
/// pass has no ℓ2 column or the fit cannot be made.
pub(super) fn fit_relaxation(relax: &RelaxationDesign, pass: &PassResult) -> Option<RelaxationFit> {
    let problem = &pass.problem;
    let j_l2 = problem.names.iter().position(|n| n == "l2_m")?;
    let n = problem.y.len();
    let keep: Vec<usize> = (0..problem.names.len()).filter(|&j| j != j_l2).collect();
    let fixed = Mat::from_fn(n, keep.len(), |i, j| problem.design[(i, keep[j])]);
    let w = problem.weights.clone().unwrap_or_else(|| vec![1.0; n]);
    let profile = profile_sigma(relax, &fixed, &problem.y, &w)?;
    let sigma = profile.sigma_hat_m;
    let col = relax.column(sigma);
    let mut names: Vec<String> = keep.iter().map(|&j| problem.names[j].clone()).collect();
    names.push("cr2".into());
    let with_cr2 = |extra: Option<&[f64]>, names: &[String]| -> Result<LsqFit, LsqError> {
        let p = keep.len() + 1 + usize::from(extra.is_some());
        let x = Mat::from_fn(n, p, |i, j| match j {
            j if j < keep.len() => fixed[(i, j)],
            j if j == keep.len() => col[i],
            _ => extra.map_or(0.0, |e| e[i]),
        });
        weighted_lsq(
            x.as_ref(),
            &problem.y,
            Some(&w),
            names,
            &LsqOptions::default(),
        )
    };
    let conditional = with_cr2(None, &names).ok()?;
    let cr2 = conditional.coefficients[keep.len()];
    // Gauss–Newton column Ĉr2 ∂col/∂σ_r by a central difference in ln σ_r: its
    // coefficient is a σ_r step (≈ 0 at the profile minimum) whose standard error is
    // se(σ_r), and including it makes se(Cr1) account for σ_r being estimated.
    let eps = 1e-3;
    let (up, down) = (
        relax.column(sigma * (1.0 + eps)),
        relax.column(sigma * (1.0 - eps)),
    );
    let gn: Vec<f64> = up
        .iter()
        .zip(&down)
        .map(|(u, d)| cr2 * (u - d) / (2.0 * eps * sigma))
        .collect();
    let mut gn_names = names.clone();
    gn_names.push("sigma_r_step_m".into());
    let fit = match with_cr2(Some(&gn), &gn_names) {
        Ok(f) if f.std_errors.iter().all(|s| s.is_finite()) => f,
        _ => conditional,
    };
    Some(RelaxationFit { fit, profile })
}

/// Fits the relaxation shape and compares it with the window fit (`cr1`, `cr2`, `l2_m`
/// of the report). Pushes `transient_shape_uncertain` through [`comparison::judge`].
/// `None` when the alternative cannot be fitted (no comparison is reported then).
pub(super) fn compare(
    relax: &RelaxationDesign,
    pass: &PassResult,
    window_params: &[Parameter],
    warnings: &mut Vec<Warning>,
) -> Option<ShapeComparison> {
    let find = |name: &str| window_params.iter().find(|p| p.name == name).cloned();
    let (cr1_w, cr2_w, l2_w) = (find("cr1")?, find("cr2")?, find("l2_m")?);
    let n = pass.fit.n_observations;
    let k_window = pass.fit.coefficients.len();
    let window = comparison::shape_fit(
        "window",
        true,
        cr1_w,
        vec![cr2_w, l2_w],
        pass.fit.rss,
        n,
        k_window,
    );
    let alt = fit_relaxation(relax, pass)?;
    let fit = &alt.fit;
    let cr1 = Parameter::from_fit(fit, fit.index_of("cr1")?, "cr1", "1")?;
    let cr2 = Parameter::from_fit(fit, fit.index_of("cr2")?, "cr2", "1")?;
    // Without the Gauss–Newton column, the profile interval's half-width over 1.96.
    let sigma_se = fit.index_of("sigma_r_step_m").map_or_else(
        || (alt.profile.interval_m[1] - alt.profile.interval_m[0]) / (2.0 * 1.96),
        |j| fit.std_errors[j],
    );
    let sigma = Parameter {
        name: "sigma_r_m".into(),
        value: alt.profile.sigma_hat_m,
        std_error: sigma_se,
        ci95: alt.profile.interval_m,
        unit: "m".into(),
    };
    if ![cr1.value, cr1.std_error, cr2.value, cr2.std_error]
        .iter()
        .all(|v| v.is_finite())
    {
        return None;
    }
    // k counts the profiled σ_r (its Gauss–Newton step column is not an extra quantity).
    let k_alt = k_window + 1;
    let relaxation = comparison::shape_fit(
        "exponential_relaxation",
        false,
        cr1,
        vec![cr2, sigma],
        alt.profile.rss_min,
        n,
        k_alt,
    );
    // A relaxation whose length the data cannot bound above, or that needs a negative
    // steady resistance, is a reshaping of the steady term rather than a transient: it is
    // reported but cannot cast doubt on the answer.
    let credible = !alt.profile.open_above && relaxation.steady.value > 0.0;
    let shift_se = if credible { SHIFT_SE } else { f64::INFINITY };
    comparison::judge(
        vec![window, relaxation],
        n,
        None,
        shift_se,
        AIC_MARGIN,
        warnings,
    )
}
