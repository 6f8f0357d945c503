//! Savitzky–Golay smoothing and differentiation, noise and quantisation estimates, and
//! turning-point detection for pendulum traces (`docs/pendulum.md`).
//!
//! **Savitzky–Golay** (cubic, window `2m + 1` samples, uniform step `dt`): at each sample
//! the cubic `p(z) = c₀ + c₁z + c₂z² + c₃z³`, `z = j/m`, is fitted by least squares to the
//! window and `θ̂ = p(u)`, `θ̇ = p′(u)/(m dt)`, `θ̈ = p″(u)/(m dt)²` are read at the
//! sample's own position `u` (`u = 0` in the interior). Because the normal matrix of a
//! symmetric window has zero odd moments it splits into two 2×2 systems, and the fit is a
//! fixed convolution: weights are computed once, so a pass costs `O(n · m)` with `m`
//! capped (`max_sg_half_width`). At the first and last `m` samples the polynomial of the
//! first / last full window is evaluated off-centre (`u ≠ 0`) instead of padding.
//!
//! **Turning points** (`docs/pendulum.md`): the release angle θ₀ is a robust mean of the static
//! samples before release; reversals are extremes of the smoothed angle confirmed by
//! hysteresis — the angle must come back from the running extreme by more than a motion
//! threshold (a multiple of the noise) and at least `min_spacing_fraction · T` after the
//! previous turning point (sign changes of θ̇ with real motion between them). Each is
//! refined by fitting the kinked parabola `θ = a + p₋τ₋² + p₊τ₊² + dτ⁴` to the *raw*
//! angle around it. The final rest angle (the rig sticks in a dead band) is measured from
//! the samples after the motion stops, never assumed to be zero. A last reversal whose
//! swing back is below the motion threshold is looked for one half-swing after the last
//! confirmed turning point and accepted, rejected or left undecided (the stick is then
//! dropped) by a z-test against the rest angle. A trace whose first sample already moves
//! (`|θ̇₀|` many standard errors from zero) starts mid-swing: it has no release, and its
//! turning points begin at the first reversal.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// Why a signal could not be processed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SignalError {
    /// Fewer samples than the method needs.
    #[error("{n} samples are too few (need at least {needed})")]
    TooShort {
        /// Samples supplied.
        n: usize,
        /// Samples needed.
        needed: usize,
    },
    /// Time and angle lengths differ.
    #[error("{n_time} time values for {n_angle} angle values")]
    LengthMismatch {
        /// Length of the time slice.
        n_time: usize,
        /// Length of the angle slice.
        n_angle: usize,
    },
    /// Time does not increase, or a setting is not a positive finite number.
    #[error("invalid input: {0}")]
    Invalid(String),
    /// The angle never moves further than the noise.
    #[error(
        "no motion: the angle never leaves the release position by more than {threshold_rad:.3e} rad"
    )]
    NoMotion {
        /// The motion threshold used.
        threshold_rad: f64,
    },
}

/// Smoothed signal and its first two derivatives (per second).
#[derive(Debug, Clone)]
pub struct SgOutput {
    /// Smoothed values.
    pub smooth: Vec<f64>,
    /// First derivative, units of x per second.
    pub d1: Vec<f64>,
    /// Second derivative, units of x per second².
    pub d2: Vec<f64>,
    /// Half-width `m` actually used (window `2m + 1`).
    pub half_width: usize,
    /// Weight of the centre sample in the smoother (`Σ w² = w₀` for a projection), used to
    /// de-bias the noise estimate from the residuals.
    pub centre_weight: f64,
}

/// Per-position weights `(value, d/dz, d²/dz²)` of a cubic fitted to `z_j = j/m`,
/// `j = −m..=m`, evaluated at `u` (in units of `m` samples).
fn cubic_weights(m: usize, u: f64) -> [Vec<f64>; 3] {
    let mf = m as f64;
    let zs: Vec<f64> = (-(m as i64)..=(m as i64)).map(|j| j as f64 / mf).collect();
    let (mut s0, mut s2, mut s4, mut s6) = (0.0, 0.0, 0.0, 0.0);
    for &z in &zs {
        let z2 = z * z;
        s0 += 1.0;
        s2 += z2;
        s4 += z2 * z2;
        s6 += z2 * z2 * z2;
    }
    // Even block [[s0, s2], [s2, s4]] for (c0, c2); odd block [[s2, s4], [s4, s6]] for (c1, c3).
    let de = s0 * s4 - s2 * s2;
    let dd = s2 * s6 - s4 * s4;
    let mut w = [
        vec![0.0; zs.len()],
        vec![0.0; zs.len()],
        vec![0.0; zs.len()],
    ];
    for (k, &z) in zs.iter().enumerate() {
        let (z2, z3) = (z * z, z * z * z);
        let c0 = (s4 - s2 * z2) / de;
        let c2 = (-s2 + s0 * z2) / de;
        let c1 = (s6 * z - s4 * z3) / dd;
        let c3 = (-s4 * z + s2 * z3) / dd;
        w[0][k] = c0 + c1 * u + c2 * u * u + c3 * u * u * u;
        w[1][k] = c1 + 2.0 * c2 * u + 3.0 * c3 * u * u;
        w[2][k] = 2.0 * c2 + 6.0 * c3 * u;
    }
    w
}

/// Cubic Savitzky–Golay smoothing and first/second derivatives of `x` sampled every `dt`
/// seconds, half-width `half_width` (shrunk to fit a short signal; at least 2).
pub fn savitzky_golay(x: &[f64], half_width: usize, dt: f64) -> Result<SgOutput, SignalError> {
    let n = x.len();
    if n < 5 {
        return Err(SignalError::TooShort { n, needed: 5 });
    }
    if !(dt.is_finite() && dt > 0.0) {
        return Err(SignalError::Invalid(format!("sample interval {dt} s")));
    }
    let m = half_width.clamp(2, (n - 1) / 2);
    let mf = m as f64;
    let (s1, s2) = (1.0 / (mf * dt), 1.0 / (mf * dt).powi(2));
    let mut smooth = vec![0.0; n];
    let mut d1 = vec![0.0; n];
    let mut d2 = vec![0.0; n];

    let [w0, w1, w2] = cubic_weights(m, 0.0);
    // Interior: even weights act on x[i+j] + x[i−j], odd weights on x[i+j] − x[i−j].
    // Blocks of samples with the weight loop outside keep the accumulators in cache
    // and let the inner loop vectorise.
    const BLOCK: usize = 512;
    let mut start = m;
    while start < n - m {
        let end = (start + BLOCK).min(n - m);
        let (a, b, c) = (
            &mut smooth[start..end],
            &mut d1[start..end],
            &mut d2[start..end],
        );
        for (k, i) in (start..end).enumerate() {
            a[k] = w0[m] * x[i];
            b[k] = 0.0;
            c[k] = w2[m] * x[i];
        }
        for j in 1..=m {
            let (ws, wd, w2j) = (w0[m + j], w1[m + j], w2[m + j]);
            let plus = &x[start + j..end + j];
            let minus = &x[start - j..end - j];
            for k in 0..end - start {
                let (p, q) = (plus[k], minus[k]);
                a[k] += ws * (p + q);
                b[k] += wd * (p - q);
                c[k] += w2j * (p + q);
            }
        }
        for k in 0..end - start {
            b[k] *= s1;
            c[k] *= s2;
        }
        start = end;
    }
    // Edges: evaluate the first / last full window's cubic off-centre.
    for k in 0..m {
        let u = (k as f64 - mf) / mf;
        let [a, b, c] = cubic_weights(m, u);
        let head = &x[..=2 * m];
        let tail = &x[n - 2 * m - 1..];
        let dot = |w: &[f64], v: &[f64]| w.iter().zip(v).map(|(p, q)| p * q).sum::<f64>();
        smooth[k] = dot(&a, head);
        d1[k] = dot(&b, head) * s1;
        d2[k] = dot(&c, head) * s2;
        let i = n - 1 - k;
        // Mirror position: u → −u on the last window (reverse the weights).
        let ra: Vec<f64> = a.iter().rev().copied().collect();
        let rb: Vec<f64> = b.iter().rev().map(|v| -v).collect();
        let rc: Vec<f64> = c.iter().rev().copied().collect();
        smooth[i] = dot(&ra, tail);
        d1[i] = dot(&rb, tail) * s1;
        d2[i] = dot(&rc, tail) * s2;
    }
    Ok(SgOutput {
        smooth,
        d1,
        d2,
        half_width: m,
        centre_weight: w0[m],
    })
}

/// Noise standard deviation of `x` from its residual about the SG smooth, de-biased by
/// `√(1 − w₀)` (the residual of a projection smoother has variance `σ²(1 − w₀)`).
pub fn noise_from_residual(x: &[f64], sg: &SgOutput) -> f64 {
    let m = sg.half_width;
    if x.len() <= 2 * m {
        return 0.0;
    }
    let interior = &x[m..x.len() - m];
    let ss: f64 = interior
        .iter()
        .zip(&sg.smooth[m..x.len() - m])
        .map(|(a, b)| (a - b).powi(2))
        .sum();
    let var = ss / interior.len() as f64 / (1.0 - sg.centre_weight).max(1e-6);
    var.sqrt()
}

/// The quantisation step of `x`, if at least 90 % of the non-zero sample-to-sample
/// steps are integer multiples of the smallest one; `None` for unquantised data.
pub fn quantisation_step(x: &[f64]) -> Option<f64> {
    let scale = x.iter().fold(0.0f64, |a, v| a.max(v.abs())).max(1e-300);
    let tiny = scale * 1e-12;
    let steps: Vec<f64> = x
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|&d| d > tiny)
        .collect();
    if steps.len() < 10 {
        return None;
    }
    let q = steps.iter().copied().fold(f64::INFINITY, f64::min);
    let on_grid = steps
        .iter()
        .filter(|&&d| {
            let k = d / q;
            (k - k.round()).abs() < 0.02
        })
        .count();
    if on_grid as f64 >= 0.9 * steps.len() as f64 && q > tiny {
        Some(q)
    } else {
        None
    }
}

/// Settings of turning-point detection.
#[derive(Debug, Clone, Copy, Serialize, Deserialize, ToSchema)]
#[serde(default, deny_unknown_fields)]
pub struct TurningPointOptions {
    /// SG window length as a fraction of the period (`docs/pendulum.md`: about T/20).
    pub sg_window_fraction: f64,
    /// Minimum spacing between turning points as a fraction of the period (T/4).
    pub min_spacing_fraction: f64,
    /// Half-width of the parabola refinement window as a fraction of the period.
    pub parabola_half_width_fraction: f64,
    /// Motion threshold in noise standard deviations: extremes closer than this to the
    /// following motion are noise, not reversals.
    pub motion_threshold_sigmas: f64,
    /// Cap on the SG half-width in samples (bounds the cost at high sample rates).
    pub max_sg_half_width: usize,
    /// Cap on the refinement half-window in samples (bounds the cost at high sample
    /// rates; 512 samples per side already average the noise far below one step).
    pub max_parabola_half_width: usize,
}

impl Default for TurningPointOptions {
    fn default() -> Self {
        Self {
            sg_window_fraction: 0.05,
            min_spacing_fraction: 0.25,
            parabola_half_width_fraction: 0.04,
            motion_threshold_sigmas: 8.0,
            max_sg_half_width: 96,
            max_parabola_half_width: 512,
        }
    }
}

/// What kind of point a turning point is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum TurningPointKind {
    /// The release from rest (angle from the static samples).
    Release,
    /// A reversal of the swing (angle from the parabola vertex).
    Reversal,
    /// The final rest angle where the rig stuck (angle from the samples at rest).
    Stick,
}

/// A turning point (θ̇ = 0) of the swing.
#[derive(Debug, Clone, Copy)]
pub struct TurningPoint {
    /// Sample index nearest to the turning point.
    pub index: usize,
    /// Time, s.
    pub time_s: f64,
    /// Refined angle, rad.
    pub angle_rad: f64,
    /// Estimated standard deviation of `angle_rad`, rad.
    pub precision_rad: f64,
    /// Release, reversal or stick.
    pub kind: TurningPointKind,
}

/// Result of the turning-point analysis of one trace.
#[derive(Debug, Clone)]
pub struct TurningPointAnalysis {
    /// Smoothed angle and derivatives.
    pub sg: SgOutput,
    /// Nominal sample interval, s.
    pub dt_s: f64,
    /// Encoder noise used, rad (given or estimated).
    pub noise_sigma_rad: f64,
    /// Whether `noise_sigma_rad` was estimated from the data.
    pub noise_estimated: bool,
    /// Quantisation step of the raw angle, if quantised.
    pub quantisation_step_rad: Option<f64>,
    /// Motion threshold used for hysteresis, rad.
    pub motion_threshold_rad: f64,
    /// Number of static samples before release used for θ₀.
    pub static_samples: usize,
    /// Turning points in time order: release, reversals, then the stick if the rig
    /// came to rest within the trace.
    pub turning_points: Vec<TurningPoint>,
    /// Whether the rig came to rest before the trace ended.
    pub ends_at_rest: bool,
    /// Period measured from the turning-point spacing (2 × median spacing), s.
    pub measured_period_s: Option<f64>,
    /// Whether a flat top at a global extreme suggests the angle was clipped.
    pub clipped: bool,
    /// Whether the trace starts while the rig is already swinging (no release): the
    /// turning points then begin at the first reversal.
    pub starts_mid_swing: bool,
    /// Whether the rig came to rest but the final turning points could not be resolved
    /// (a last swing back comparable to the noise), so the stick was left out.
    pub stick_dropped: bool,
}

/// Mean of the central half of the values (interquartile mean): as robust as the
/// median against spikes, but it averages across quantisation levels when noise
/// dithers the encoder, which the median cannot.
pub fn interquartile_mean(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    // Two selections instead of a sort: O(n) for the long rest segments of big traces.
    let mut v = values.to_vec();
    let lo = v.len() / 4;
    let hi = (v.len() - lo).max(lo + 1);
    v.select_nth_unstable_by(lo, f64::total_cmp);
    let upper = &mut v[lo..];
    if hi - lo < upper.len() {
        upper.select_nth_unstable_by(hi - lo, f64::total_cmp);
    }
    let part = &v[lo..hi];
    Some(part.iter().sum::<f64>() / part.len() as f64)
}

/// Solves the symmetric positive-definite `N × N` system `g x = b` by Cholesky;
/// `None` when `g` is not numerically positive definite. Also returns `(g⁻¹)₀₀`.
#[expect(
    clippy::needless_range_loop,
    reason = "index loops mirror the textbook Cholesky recurrences"
)]
fn solve_spd<const N: usize>(g: &[[f64; N]; N], b: &[f64; N]) -> Option<([f64; N], f64)> {
    let mut l = [[0.0; N]; N];
    for i in 0..N {
        for j in 0..=i {
            let mut sum = g[i][j];
            for k in 0..j {
                sum -= l[i][k] * l[j][k];
            }
            if i == j {
                if sum <= 1e-14 * g[i][i].abs().max(1e-300) {
                    return None;
                }
                l[i][i] = sum.sqrt();
            } else {
                l[i][j] = sum / l[j][j];
            }
        }
    }
    let forward = |rhs: &[f64; N]| {
        let mut y = [0.0; N];
        for i in 0..N {
            let mut sum = rhs[i];
            for k in 0..i {
                sum -= l[i][k] * y[k];
            }
            y[i] = sum / l[i][i];
        }
        y
    };
    let back = |y: &[f64; N]| {
        let mut x = [0.0; N];
        for i in (0..N).rev() {
            let mut sum = y[i];
            for k in i + 1..N {
                sum -= l[k][i] * x[k];
            }
            x[i] = sum / l[i][i];
        }
        x
    };
    let x = back(&forward(b));
    let mut e0 = [0.0; N];
    e0[0] = 1.0;
    let inv_col0 = back(&forward(&e0));
    Some((x, inv_col0[0]))
}

/// Least-squares fit, for a trial reversal time `tk` (relative to the window), of
/// `θ = a + p₋ τ₋² + p₊ τ₊² + d τ⁴`, `τ = t − tk`, `τ₋ = min(τ, 0)`, `τ₊ = max(τ, 0)`:
/// θ̇ = 0 at the reversal, but the curvature jumps there because the rolling
/// resistance changes sign with the motion (a symmetric parabola would put its vertex
/// off the true extreme when friction is comparable to gravity, i.e. at small swings).
/// Returns `(rss, a, (G⁻¹)₀₀)`.
fn kinked_fit(tau: &[f64], theta: &[f64], tk: f64, h: f64) -> Option<(f64, f64, f64)> {
    let mut g = [[0.0; 4]; 4];
    let mut b = [0.0; 4];
    let basis = |t: f64| {
        let z = (t - tk) / h;
        let (zm, zp) = (z.min(0.0), z.max(0.0));
        [1.0, zm * zm, zp * zp, z * z * z * z]
    };
    for (&t, &y) in tau.iter().zip(theta) {
        let f = basis(t);
        for i in 0..4 {
            b[i] += f[i] * y;
            // The upper triangle only: G is symmetric (and f_i f_j = f_j f_i exactly).
            for j in i..4 {
                g[i][j] += f[i] * f[j];
            }
        }
    }
    for (i, j) in [(1, 0), (2, 0), (2, 1), (3, 0), (3, 1), (3, 2)] {
        g[i][j] = g[j][i];
    }
    let (x, var_a) = solve_spd(&g, &b)?;
    let rss: f64 = tau
        .iter()
        .zip(theta)
        .map(|(&t, &y)| {
            let f = basis(t);
            let fit: f64 = (0..4).map(|k| f[k] * x[k]).sum();
            (y - fit).powi(2)
        })
        .sum();
    Some((rss, x[0], var_a))
}

/// Refines a reversal near sample `centre` on the raw angle: the reversal time is
/// found by a golden-section search of the residual of [`kinked_fit`] over the middle
/// half of a `±half`-sample window. Returns `(time, angle, var factor of the angle)`.
fn refine_reversal(
    t: &[f64],
    theta: &[f64],
    centre: usize,
    half: usize,
    dt: f64,
) -> Option<(f64, f64, f64)> {
    let n = t.len();
    let lo = centre.checked_sub(half)?;
    let hi = centre + half;
    if hi >= n {
        return None;
    }
    let tc = t[centre];
    let tau: Vec<f64> = t[lo..=hi].iter().map(|v| v - tc).collect();
    let win = &theta[lo..=hi];
    let h = (tau[tau.len() - 1] - tau[0]).abs().max(1e-300) / 2.0;
    let rss = |tk: f64| kinked_fit(&tau, win, tk, h).map_or(f64::INFINITY, |r| r.0);
    let (mut a, mut b) = (-0.5 * h, 0.5 * h);
    let golden = 0.618_033_988_749_895;
    let mut x1 = b - golden * (b - a);
    let mut x2 = a + golden * (b - a);
    let (mut f1, mut f2) = (rss(x1), rss(x2));
    // Stop once the bracket is a thousandth of a sample: far below what the noise resolves.
    for _ in 0..60 {
        if b - a < 1e-3 * dt {
            break;
        }
        if f1 <= f2 {
            b = x2;
            x2 = x1;
            f2 = f1;
            x1 = b - golden * (b - a);
            f1 = rss(x1);
        } else {
            a = x1;
            x1 = x2;
            f1 = f2;
            x2 = a + golden * (b - a);
            f2 = rss(x2);
        }
    }
    let tk = 0.5 * (a + b);
    let (_, angle, var_a) = kinked_fit(&tau, win, tk, h)?;
    Some((tc + tk, angle, var_a))
}

/// Rejects mismatched lengths, too few samples, a non-increasing time and invalid options;
/// the time span otherwise.
fn check_inputs(
    t: &[f64],
    theta: &[f64],
    period_s: f64,
    options: &TurningPointOptions,
) -> Result<f64, SignalError> {
    let n = theta.len();
    if t.len() != n {
        return Err(SignalError::LengthMismatch {
            n_time: t.len(),
            n_angle: n,
        });
    }
    const MIN_SAMPLES: usize = 16;
    if n < MIN_SAMPLES {
        return Err(SignalError::TooShort {
            n,
            needed: MIN_SAMPLES,
        });
    }
    let span = t[n - 1] - t[0];
    if !(span.is_finite() && span > 0.0) {
        return Err(SignalError::Invalid("time does not increase".into()));
    }
    if !(period_s.is_finite() && period_s > 0.0) {
        return Err(SignalError::Invalid(format!("period {period_s} s")));
    }
    for (name, v) in [
        ("sg_window_fraction", options.sg_window_fraction),
        ("min_spacing_fraction", options.min_spacing_fraction),
        (
            "parabola_half_width_fraction",
            options.parabola_half_width_fraction,
        ),
        ("motion_threshold_sigmas", options.motion_threshold_sigmas),
    ] {
        if !(v.is_finite() && v > 0.0) {
            return Err(SignalError::Invalid(format!("{name} = {v}")));
        }
    }
    Ok(span)
}

/// Reversals by hysteresis on the smoothed angle `s`: an extreme is confirmed once the
/// angle has come back by more than `threshold`, at least `min_spacing` after the last.
fn reversal_candidates(
    s: &[f64],
    t: &[f64],
    release: usize,
    first_dir: f64,
    threshold: f64,
    min_spacing: f64,
    mid_swing: bool,
) -> Vec<usize> {
    let mut dir = first_dir;
    let mut ext = s[release];
    let mut ext_idx = release;
    // A trace that starts mid-swing has no release to keep the first reversal away from.
    let mut last_time = if mid_swing {
        f64::NEG_INFINITY
    } else {
        t[release]
    };
    let mut candidates = Vec::new();
    for (i, &v) in s.iter().enumerate().skip(release + 1) {
        if dir * (v - ext) > 0.0 {
            ext = v;
            ext_idx = i;
        } else if dir * (ext - v) > threshold && t[ext_idx] - last_time >= min_spacing {
            candidates.push(ext_idx);
            last_time = t[ext_idx];
            dir = -dir;
            ext = v;
            ext_idx = i;
        }
    }
    candidates
}

/// Whether the raw angle stays at its extreme near reversal `idx` for longer than `half`
/// samples (clipping: a quantised peak lingers far shorter).
fn lingers_at_extreme(theta: &[f64], s: &[f64], idx: usize, half: usize) -> bool {
    let n = theta.len();
    // Clipping: a run of identical raw samples at the extreme lasting longer than
    // half the parabola window (a quantised peak lingers far shorter).
    let lo = idx.saturating_sub(half);
    let hi = (idx + half).min(n - 1);
    let window = &theta[lo..=hi];
    let peak = if s[idx] > s[lo] {
        window.iter().copied().fold(f64::NEG_INFINITY, f64::max)
    } else {
        window.iter().copied().fold(f64::INFINITY, f64::min)
    };
    let tol = 1e-12 * peak.abs().max(1.0);
    let mut run = 0usize;
    let mut best = 0usize;
    for v in window {
        if (v - peak).abs() <= tol {
            run += 1;
            best = best.max(run);
        } else {
            run = 0;
        }
    }
    best > half
}

/// The release found by [`release_point`].
struct Release {
    /// First sample clearly away from the starting angle.
    clear: usize,
    /// Last sample still within the noise of the starting angle.
    release: usize,
    /// Release angle θ₀ from the static samples (or the first smoothed sample), rad.
    theta0: f64,
    /// Static samples averaged for θ₀.
    static_samples: usize,
    /// Precision of θ₀, rad.
    precision_rad: f64,
}

/// Release: first clear departure from the starting angle, then back to where the smoothed
/// angle was still within the noise of it; θ₀ is the robust mean of the static samples
/// before it. `NoMotion` when the angle never departs.
fn release_point(
    tr: &Smoothed<'_>,
    threshold: f64,
    noise: &AngleNoise,
) -> Result<Release, SignalError> {
    let Smoothed { theta, s, m, .. } = *tr;
    let AngleNoise { sigma, q, q_floor } = *noise;
    let start = s[0];
    let Some(clear) = s.iter().position(|v| (v - start).abs() > 3.0 * threshold) else {
        return Err(SignalError::NoMotion {
            threshold_rad: threshold,
        });
    };
    let release = (0..=clear)
        .rev()
        .find(|&i| (s[i] - start).abs() <= 0.5 * threshold)
        .unwrap_or(0);
    // Keep clear of the SG window so the smoother's reach does not matter.
    let static_end = release.saturating_sub(m);
    let (theta0, static_samples, theta0_precision) = if static_end >= 5 {
        let vals = &theta[..static_end];
        let mean = interquartile_mean(vals).unwrap_or(start);
        // A noise-free quantised signal cannot be averaged below q/√12.
        let dither = sigma.max(q_floor);
        let prec = (dither / (static_end as f64).sqrt()).max(if sigma < 0.5 * q.unwrap_or(0.0) {
            q_floor
        } else {
            0.0
        });
        (mean, static_end, prec)
    } else {
        (start, 0, sigma)
    };
    Ok(Release {
        clear,
        release,
        theta0,
        static_samples,
        precision_rad: theta0_precision,
    })
}

/// The trace with its smoothed angle, for the helpers of [`find_turning_points`].
struct Smoothed<'a> {
    /// Times, s.
    t: &'a [f64],
    /// Raw angle, rad.
    theta: &'a [f64],
    /// SG-smoothed angle, rad.
    s: &'a [f64],
    /// SG half-width, samples.
    m: usize,
}

/// The angle noise σ, the quantisation step q and its floor q/√12.
struct AngleNoise {
    sigma: f64,
    q: Option<f64>,
    q_floor: f64,
}

/// Rest at the end: the final `rest_len` samples of smoothed angle stay within the
/// threshold. Whether the trace ends at rest, and the stick turning point when the rig
/// moved after the last confirmed reversal.
fn final_rest(
    tr: &Smoothed<'_>,
    rest_len: usize,
    last_confirmed: usize,
    threshold: f64,
    noise: &AngleNoise,
) -> (bool, Option<TurningPoint>) {
    let Smoothed { t, theta, s, m } = *tr;
    let AngleNoise { sigma, q, q_floor } = *noise;
    let n = theta.len();
    let mut ends_at_rest = false;
    let mut stick: Option<TurningPoint> = None;
    if n > rest_len && n - rest_len > last_confirmed {
        let tail = &s[n - rest_len..];
        let (lo, hi) = tail
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), &v| {
                (a.min(v), b.max(v))
            });
        if hi - lo <= threshold {
            let rest_ref = interquartile_mean(&theta[n - rest_len..]).unwrap_or(tail[0]);
            let moving_until = (last_confirmed..n)
                .rev()
                .find(|&i| (s[i] - rest_ref).abs() > 0.5 * threshold)
                .unwrap_or(last_confirmed);
            let rest_start = (moving_until + 1).min(n - 1);
            // Real motion between the last reversal and the rest position.
            let moved = (s[last_confirmed] - rest_ref).abs() > threshold;
            if moved {
                ends_at_rest = true;
                let from = (rest_start + m).min(n - 1);
                let vals = &theta[from..];
                let angle = interquartile_mean(vals).unwrap_or(rest_ref);
                let dither = sigma.max(q_floor);
                stick = Some(TurningPoint {
                    index: rest_start,
                    time_s: t[rest_start],
                    angle_rad: angle,
                    precision_rad: (dither / (vals.len().max(1) as f64).sqrt()).max(
                        if sigma < 0.5 * q.unwrap_or(0.0) {
                            q_floor
                        } else {
                            0.0
                        },
                    ),
                    kind: TurningPointKind::Stick,
                });
            } else {
                // The last confirmed extreme was itself where the rig stopped.
                ends_at_rest = true;
            }
        }
    }
    (ends_at_rest, stick)
}

/// Twice the median spacing of consecutive turning points ending in a reversal.
fn measured_period(turning_points: &[TurningPoint]) -> Option<f64> {
    let mut gaps: Vec<f64> = turning_points
        .windows(2)
        .filter(|w| w[1].kind == TurningPointKind::Reversal)
        .map(|w| w[1].time_s - w[0].time_s)
        .collect();
    gaps.sort_by(f64::total_cmp);
    if gaps.is_empty() {
        None
    } else {
        Some(2.0 * gaps[gaps.len() / 2])
    }
}

/// Refined `(time, angle, precision)` of the reversal near `idx`: the kinked fit on the
/// raw angle, re-centred once when it lies well off the smoothed extreme; the smoothed
/// sample when the window does not fit in the trace.
fn refined_reversal(
    tr: &Smoothed<'_>,
    idx: usize,
    half: usize,
    dt: f64,
    sigma: f64,
) -> (f64, f64, f64) {
    let Smoothed { t, theta, s, .. } = *tr;
    let n = t.len();
    let mut refined = refine_reversal(t, theta, idx, half, dt);
    if let Some((tk, _, _)) = refined {
        let off = ((tk - t[idx]) / dt).round() as i64;
        if off.unsigned_abs() as usize > half / 4 {
            let c = (idx as i64 + off).clamp(0, n as i64 - 1) as usize;
            refined = refine_reversal(t, theta, c, half, dt).or(refined);
        }
    }
    match refined {
        Some((tk, av, var_a)) => (tk, av, sigma * var_a.sqrt()),
        None => (t[idx], s[idx], sigma),
    }
}

/// Whether the trace starts while the rig is already swinging. At a release (or at any
/// turning point) θ̇ = 0, so a first-sample speed `|θ̇₀|` many standard errors above zero
/// means the recording began mid-swing:
///
/// ```text
/// |θ̇₀| > 5 σ_θ ‖w₁(−1)‖ / (m Δt)    and    |θ̇₀| > 0.05 · (2π / T₀) · A
/// ```
///
/// `w₁(−1)` are the weights of the derivative of the first window's cubic at its first
/// sample, and `A` is half the largest excursion from the first sample (the second
/// condition keeps a release a few samples into the trace, whose kink the first window
/// straddles, from counting).
fn starts_mid_swing(sg: &SgOutput, sigma: f64, dt: f64, excursion: f64, period_s: f64) -> bool {
    let m = sg.half_width;
    let [_, w1, _] = cubic_weights(m, -1.0);
    let norm = w1.iter().map(|w| w * w).sum::<f64>().sqrt();
    let se = sigma * norm / (m as f64 * dt);
    let v0 = sg.d1[0].abs();
    let typical = 2.0 * std::f64::consts::PI / period_s * 0.5 * excursion;
    v0 > 5.0 * se && v0 > 0.05 * typical
}

/// What lies between the last confirmed reversal and the rest position.
enum FinalSwing {
    /// The rig went straight to rest: the stick is the next turning point.
    Direct,
    /// A last reversal whose swing back is below the motion threshold, resolved from the
    /// noise, and the stick re-measured after the swing back.
    Hidden(TurningPoint, TurningPoint),
    /// A last reversal that can be neither confirmed nor excluded.
    Ambiguous,
}

/// Standard scores above which a hidden last reversal is accepted, and below which the
/// rig is taken to have gone straight to rest (between them the stick row is dropped).
/// The null spread of `z` is about 1.3 (the precision of the kinked fit ignores the
/// search for the reversal time), hence 3.5 rather than 2 for "straight to rest".
const HIDDEN_REVERSAL_Z: f64 = 4.0;
/// See [`HIDDEN_REVERSAL_Z`].
const NO_HIDDEN_REVERSAL_Z: f64 = 3.5;

/// Looks for a last reversal the hysteresis could not confirm because the swing back to
/// the stick is smaller than the motion threshold. A rocking half-swing near rest lasts
/// about as long as the previous one (`half_swing_s`), so the reversal, if any, lies
/// `0.5 … 1.5 · half_swing_s` after the last confirmed turning point, beyond the rest
/// angle on the side the rig was moving to. The extreme of the smoothed angle there is
/// refined on the raw angle (angle `a`, precision `σ_a`) and compared with the rest
/// angle `θ_r` (precision `σ_r`), `d = ±1` the direction of motion:
///
/// ```text
/// z = d (a − θ_r) / √(σ_a² + σ_r²)
/// z > 4: a reversal;   z < 3.5: straight to rest;   otherwise ambiguous
/// ```
fn final_swing(
    tr: &Smoothed<'_>,
    noise: &AngleNoise,
    last_confirmed: usize,
    stick: &TurningPoint,
    half_swing_s: f64,
    half: usize,
    dt: f64,
) -> FinalSwing {
    let Smoothed { t, theta, s, m } = *tr;
    let n = t.len();
    let rest = stick.angle_rad;
    let d = if rest >= s[last_confirmed] { 1.0 } else { -1.0 };
    // Centred where the reversal is expected, not on the largest excursion: an extreme
    // picked from the noise of a flat rest would be biased away from the rest angle.
    let t_expected = t[last_confirmed] + half_swing_s;
    let idx = t.partition_point(|&v| v < t_expected);
    if idx >= n {
        return FinalSwing::Direct;
    }
    if idx < half || idx + half >= n {
        return FinalSwing::Ambiguous;
    }
    // The angle comes from the usual window. The test also uses a window three times as
    // wide: the last swings are slow and small, so it gains about √3 in precision, but its
    // kinked fit is not exact over that span, so it only decides, it never measures.
    let (tk, a, pa) = refined_reversal(tr, idx, half, dt, noise.sigma);
    let wide = 3 * half;
    let (a_test, pa_test) = if idx >= wide && idx + wide < n {
        let (_, aw, pw) = refined_reversal(tr, idx, wide, dt, noise.sigma);
        (aw, pw)
    } else {
        (a, pa)
    };
    let z = d * (a_test - rest)
        / (pa_test.powi(2) + stick.precision_rad.powi(2))
            .sqrt()
            .max(1e-300);
    // A swing back smaller than the raw noise changes the path by less than one angle
    // error of a row: not worth a row (and on clean data the wide fit's model error would
    // otherwise pass for one).
    if z < NO_HIDDEN_REVERSAL_Z || d * (a - rest) < noise.sigma {
        return FinalSwing::Direct;
    }
    if z < HIDDEN_REVERSAL_Z {
        return FinalSwing::Ambiguous;
    }
    // The swing back takes about another half-swing; the rest is measured after it.
    let from = t.partition_point(|&v| v < tk + 1.25 * half_swing_s) + m;
    if from + 5 > n {
        return FinalSwing::Ambiguous;
    }
    let vals = &theta[from..];
    let Some(angle) = interquartile_mean(vals) else {
        return FinalSwing::Ambiguous;
    };
    let dither = noise.sigma.max(noise.q_floor);
    let coarse = noise.sigma < 0.5 * noise.q.unwrap_or(0.0);
    // The rig arrives at rest about one half-swing after the hidden reversal.
    let arrival = t.partition_point(|&v| v < tk + half_swing_s);
    let stick_index = arrival.max(idx + 1).min(n - 1);
    let new_stick = TurningPoint {
        index: stick_index,
        time_s: t[stick_index],
        angle_rad: angle,
        precision_rad: (dither / (vals.len() as f64).sqrt()).max(if coarse {
            noise.q_floor
        } else {
            0.0
        }),
        kind: TurningPointKind::Stick,
    };
    let rev = TurningPoint {
        index: idx,
        time_s: tk,
        angle_rad: a,
        precision_rad: pa,
        kind: TurningPointKind::Reversal,
    };
    FinalSwing::Hidden(rev, new_stick)
}

/// Detects the release, the reversals and the final stick of a pendulum trace.
///
/// `t` (s) and `theta` (rad) are sorted, finite and of equal length; `period_s` is the
/// expected period (from the rig), which sets the SG window, the minimum spacing and
/// the parabola window; `noise_sigma_rad` overrides the noise estimate.
pub fn find_turning_points(
    t: &[f64],
    theta: &[f64],
    period_s: f64,
    noise_sigma_rad: Option<f64>,
    options: &TurningPointOptions,
) -> Result<TurningPointAnalysis, SignalError> {
    let n = theta.len();
    let span = check_inputs(t, theta, period_s, options)?;
    let dt = span / (n - 1) as f64;
    let samples_per_period = period_s / dt;
    let m = ((options.sg_window_fraction * samples_per_period / 2.0).round() as usize)
        .clamp(2, options.max_sg_half_width.max(2));
    let sg = savitzky_golay(theta, m, dt)?;
    let m = sg.half_width;
    let q = quantisation_step(theta);
    let q_floor = q.map_or(0.0, |q| q / 12f64.sqrt());
    let (sigma, noise_estimated) = match noise_sigma_rad {
        Some(s) if s.is_finite() && s > 0.0 => (s, false),
        _ => (noise_from_residual(theta, &sg).max(q_floor), true),
    };
    // Motion must exceed the noise by a wide margin, and a few quantisation steps.
    let threshold = (options.motion_threshold_sigmas * sigma)
        .max(4.0 * q.unwrap_or(0.0))
        .max(1e-12);
    let s = &sg.smooth;
    let tr = Smoothed { t, theta, s, m };
    let noise = AngleNoise { sigma, q, q_floor };

    // Release: first clear departure from the starting angle, then back to where the
    // smoothed angle was still within the noise of it.
    let start = s[0];
    let rel = release_point(&tr, threshold, &noise)?;
    let min_spacing = options.min_spacing_fraction * period_s;
    let excursion = s.iter().fold(0.0f64, |a, v| a.max((v - start).abs()));
    let mid_swing = starts_mid_swing(&sg, sigma, dt, excursion, period_s);
    let half = ((options.parabola_half_width_fraction * samples_per_period).round() as usize)
        .clamp(3, options.max_parabola_half_width.max(3));

    let (release, first_dir, static_samples, mut turning_points) = if mid_swing {
        // No release in the trace: the first turning point is the first reversal.
        (0, sg.d1[0].signum(), 0, Vec::new())
    } else {
        // Direction of the first swing from a large excursion: the smoother can overshoot
        // the wrong way right at the release kink, so `clear` itself is not trusted for it.
        let big = s
            .iter()
            .position(|v| (v - start).abs() > (0.2 * excursion).max(3.0 * threshold))
            .unwrap_or(rel.clear);
        let first_dir = if s[big] > rel.theta0 { 1.0 } else { -1.0 };
        let release_tp = TurningPoint {
            index: rel.release,
            time_s: t[rel.release],
            angle_rad: rel.theta0,
            precision_rad: rel.precision_rad,
            kind: TurningPointKind::Release,
        };
        (rel.release, first_dir, rel.static_samples, vec![release_tp])
    };
    // Hysteresis on the smoothed angle.
    let mut candidates =
        reversal_candidates(s, t, release, first_dir, threshold, min_spacing, mid_swing);
    if mid_swing {
        // A reversal closer to the start than the refinement window cannot be refined
        // on both sides; the fit starts at the next one.
        candidates.retain(|&i| i >= half);
    }

    // Rest at the end: the final stretch of smoothed angle stays within the threshold.
    let last_confirmed = candidates.last().copied().unwrap_or(release);
    let rest_len = ((min_spacing / dt).round() as usize).max(2 * m + 1);
    let (ends_at_rest, mut stick) = final_rest(&tr, rest_len, last_confirmed, threshold, &noise);

    // Kinked-parabola refinement of each reversal on the raw angle.
    let mut clipped = false;
    for &idx in &candidates {
        let (time_s, angle_rad, precision_rad) = refined_reversal(&tr, idx, half, dt, sigma);
        if lingers_at_extreme(theta, s, idx, half) {
            clipped = true;
        }
        turning_points.push(TurningPoint {
            index: idx,
            time_s,
            angle_rad,
            precision_rad,
            kind: TurningPointKind::Reversal,
        });
    }

    // A last swing back smaller than the motion threshold hides the last reversal inside
    // the approach to the stick: merging it would count one half-swing where the rig
    // rolled two, on the row with the most leverage.
    let mut stick_dropped = false;
    if let Some(st) = stick {
        let half_swing_s = match turning_points.as_slice() {
            [.., a, b] => b.time_s - a.time_s,
            _ => 0.5 * period_s,
        };
        match final_swing(&tr, &noise, last_confirmed, &st, half_swing_s, half, dt) {
            FinalSwing::Direct => {}
            FinalSwing::Hidden(rev, new_stick) => {
                turning_points.push(rev);
                stick = Some(new_stick);
            }
            FinalSwing::Ambiguous => {
                stick = None;
                stick_dropped = true;
            }
        }
    }
    if let Some(st) = stick {
        turning_points.push(st);
    }

    let measured_period_s = measured_period(&turning_points);

    Ok(TurningPointAnalysis {
        sg,
        dt_s: dt,
        noise_sigma_rad: sigma,
        noise_estimated,
        quantisation_step_rad: q,
        motion_threshold_rad: threshold,
        static_samples,
        turning_points,
        ends_at_rest,
        measured_period_s,
        clipped,
        starts_mid_swing: mid_swing,
        stick_dropped,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sg_is_exact_on_a_cubic_including_edges() {
        let dt = 0.01;
        let t: Vec<f64> = (0..200).map(|i| i as f64 * dt).collect();
        let f = |x: f64| 0.3 - 1.2 * x + 0.7 * x * x - 0.4 * x * x * x;
        let x: Vec<f64> = t.iter().map(|&v| f(v)).collect();
        let sg = savitzky_golay(&x, 10, dt).unwrap();
        for (i, &v) in t.iter().enumerate() {
            assert!((sg.smooth[i] - f(v)).abs() < 1e-10, "smooth at {i}");
            let d1 = -1.2 + 1.4 * v - 1.2 * v * v;
            let d2 = 1.4 - 2.4 * v;
            assert!(
                (sg.d1[i] - d1).abs() < 1e-8,
                "d1 at {i}: {} vs {d1}",
                sg.d1[i]
            );
            assert!(
                (sg.d2[i] - d2).abs() < 1e-6,
                "d2 at {i}: {} vs {d2}",
                sg.d2[i]
            );
        }
    }

    #[test]
    fn sg_derivative_of_a_sine_is_accurate() {
        // Window T/20 as in `docs/pendulum.md`: the cubic's truncation error is O((ωh)⁴).
        let (dt, w) = (0.002, 2.0 * std::f64::consts::PI / 1.6);
        let x: Vec<f64> = (0..2000).map(|i| (w * i as f64 * dt).sin()).collect();
        let m = 20; // 41 samples ≈ T/20 at 500 Hz.
        let sg = savitzky_golay(&x, m, dt).unwrap();
        for i in m..2000 - m {
            let tt = i as f64 * dt;
            assert!((sg.smooth[i] - (w * tt).sin()).abs() < 1e-4);
            assert!((sg.d1[i] - w * (w * tt).cos()).abs() < 2e-3 * w);
            assert!((sg.d2[i] + w * w * (w * tt).sin()).abs() < 2e-2 * w * w);
        }
    }

    #[test]
    fn sg_rejects_too_short_input() {
        assert!(matches!(
            savitzky_golay(&[1.0, 2.0], 3, 0.1),
            Err(SignalError::TooShort { .. })
        ));
    }

    #[test]
    fn quantisation_step_is_found() {
        let q = 2.0 * std::f64::consts::PI / 131072.0;
        let x: Vec<f64> = (0..500)
            .map(|i| ((i as f64 * 0.01).sin() / q).round() * q)
            .collect();
        let got = quantisation_step(&x).unwrap();
        assert!((got - q).abs() < 1e-3 * q);
        let smooth: Vec<f64> = (0..500).map(|i| (i as f64 * 0.01).sin()).collect();
        assert!(quantisation_step(&smooth).is_none());
    }

    #[test]
    fn flat_trace_is_no_motion() {
        let t: Vec<f64> = (0..100).map(|i| i as f64 * 0.01).collect();
        let x = vec![0.3; 100];
        let r = find_turning_points(&t, &x, 1.5, Some(1e-5), &TurningPointOptions::default());
        assert!(matches!(r, Err(SignalError::NoMotion { .. })));
    }

    #[test]
    fn interquartile_mean_ignores_outliers() {
        let v = [1.0, 1.0, 1.0, 1.0, 100.0, -100.0, 1.0, 1.0];
        assert!((interquartile_mean(&v).unwrap() - 1.0).abs() < 1e-12);
        assert!(interquartile_mean(&[]).is_none());
    }
}
#[cfg(test)]
mod sim_tests {
    use super::*;
    use crate::sim::pendulum::{PendulumSimConfig, simulate};

    #[test]
    fn turning_points_match_the_simulated_truth() {
        let mut cfg = PendulumSimConfig::reference(6);
        cfg.noise_sigma_rad = 0.0;
        cfg.encoder_bits = None;
        let tr = simulate(&cfg).unwrap();
        let period = cfg.rig.small_swing_period_s();
        let a = find_turning_points(
            &tr.t_s,
            &tr.angle_rad,
            period,
            Some(1e-6),
            &TurningPointOptions::default(),
        )
        .unwrap();
        assert!(a.ends_at_rest);
        assert_eq!(a.turning_points.len(), tr.truth.turning_angles_rad.len());
        for (tp, &truth) in a.turning_points.iter().zip(&tr.truth.turning_angles_rad) {
            // Noise-free: the kinked-parabola vertex is exact to well below encoder noise.
            assert!((tp.angle_rad - truth).abs() < 1e-6, "{tp:?} vs {truth}");
        }
        let measured = a.measured_period_s.unwrap();
        assert!(
            (measured - period).abs() < 0.05 * period,
            "{measured} vs {period}"
        );
    }
}
