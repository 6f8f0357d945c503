//! The cumulative-energy design: one row per turning point with the running load integrals
//! `S1_k`, `S2_k` (and `V_k`), solved once per angle offset.

use super::rig::PendulumRig;
use crate::estimate::constants::GRAVITY_M_S2;
use crate::estimate::lsq::{LsqError, LsqFit, LsqOptions, LsqProblem};
use crate::estimate::signal::{TurningPointAnalysis, TurningPointKind};

/// Integrals of one half-swing.
#[derive(Debug, Clone, Copy)]
pub(super) struct SwingIntegrals {
    /// `∫ N ds` over the half-swing, N m.
    pub(super) load: f64,
    /// `∫ N ds` over its first L_cp, N m.
    pub(super) window_load: f64,
    /// `r² ∫ θ̇² dt` (the viscous column's increment).
    pub(super) viscous: f64,
}

/// The per-sample terms of the smoothed angle that the load integrals use: `sin θ`, `cos θ`
/// and `|θ̇|³`, made once per fit (the swing sums and the relaxation column both need them).
pub(super) struct SampleTrig {
    /// `sin θ` of the smoothed angle, uncorrected.
    pub(super) sin: Vec<f64>,
    /// `cos θ`.
    pub(super) cos: Vec<f64>,
    /// `|θ̇|³` of the smoothed rate.
    pub(super) w3: Vec<f64>,
}

impl SampleTrig {
    /// The terms of every sample of the analysis.
    pub(super) fn new(tpa: &TurningPointAnalysis) -> Self {
        let n = tpa.sg.smooth.len();
        let (mut sin, mut cos) = (Vec::with_capacity(n), Vec::with_capacity(n));
        for theta in &tpa.sg.smooth {
            let (s, c) = theta.sin_cos();
            sin.push(s);
            cos.push(c);
        }
        let w3 = tpa.sg.d1.iter().map(|w| w.abs().powi(3)).collect();
        Self { sin, cos, w3 }
    }
}

/// The sums of one half-swing that do not depend on the angle offset, so that each pass of
/// the offset iteration combines them instead of taking a cosine per sample again.
///
/// With `c_i = |θ̇_i|³ cos θ_i` and `q_i = |θ̇_i|³ sin θ_i` (θ uncorrected), the integrand of
/// the by-parts form at offset `o` is `|θ̇|³ cos(θ − o) = c cos o + q sin o`, and the
/// trapezoid sums (also the one cut at L_cp, interpolated linearly) are linear in it:
///
/// ```text
/// ∫ |θ̇|³ cos(θ − o) dt = C cos o + Q sin o
/// ```
#[derive(Debug, Clone, Copy)]
struct SwingSums {
    theta_a: f64,
    theta_b: f64,
    /// `C`, `Q` over the whole half-swing.
    total: [f64; 2],
    /// `C`, `Q` over its first L_cp.
    window: [f64; 2],
    /// θ̇ where the half-swing crosses L_cp, when it is longer than L_cp.
    w_end: Option<f64>,
    /// `∫ θ̇² dt`.
    visc: f64,
}

impl SwingSums {
    /// The sums between turning points `a` and `b` (indices `ia`, `ib`, refined angles
    /// `theta_a`, `theta_b`).
    #[expect(
        clippy::too_many_arguments,
        reason = "the two turning points (index and angle each) are the natural arguments"
    )]
    fn new(
        rig: &PendulumRig,
        tpa: &TurningPointAnalysis,
        trig: &SampleTrig,
        t: &[f64],
        ia: usize,
        ib: usize,
        theta_a: f64,
        theta_b: f64,
        l_cp: f64,
    ) -> Self {
        let r = rig.rolling_radius_m;
        let s = &tpa.sg.smooth;
        let w = &tpa.sg.d1;
        let f = |i: usize| [trig.w3[i] * trig.cos[i], trig.w3[i] * trig.sin[i]];
        let mut out = Self {
            theta_a,
            theta_b,
            total: [0.0; 2],
            window: [0.0; 2],
            w_end: None,
            visc: 0.0,
        };
        let d = r * (theta_b - theta_a).abs();
        let mut window_done = d <= l_cp;
        let mut fb = if ia < ib { f(ia) } else { [0.0; 2] };
        for i in ia..ib {
            let h = t[i + 1] - t[i];
            let fa = fb;
            fb = f(i + 1);
            for c in 0..2 {
                out.total[c] += 0.5 * (fa[c] + fb[c]) * h;
            }
            out.visc += 0.5 * (w[i] * w[i] + w[i + 1] * w[i + 1]) * h;
            if !window_done {
                let sa = r * (s[i] - theta_a).abs();
                let sb = r * (s[i + 1] - theta_a).abs();
                if sb < l_cp {
                    for c in 0..2 {
                        out.window[c] += 0.5 * (fa[c] + fb[c]) * h;
                    }
                } else {
                    let phi = if sb > sa {
                        ((l_cp - sa) / (sb - sa)).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    for c in 0..2 {
                        let f_end = fa[c] + phi * (fb[c] - fa[c]);
                        out.window[c] += 0.5 * (fa[c] + f_end) * h * phi;
                    }
                    out.w_end = Some(w[i] + phi * (w[i + 1] - w[i]));
                    window_done = true;
                }
            }
        }
        out
    }

    /// `∫ N ds`, `∫_{s<L} N ds` and `∫ v² dt` of the half-swing (see the module docs for the
    /// by-parts form), with angles corrected by `offset`.
    fn integrals(&self, rig: &PendulumRig, l_cp: f64, offset: f64) -> SwingIntegrals {
        let (m, e, r) = (rig.mass_kg, rig.cg_offset_m, rig.rolling_radius_m);
        let (sin_o, cos_o) = offset.sin_cos();
        let at = |sums: [f64; 2]| sums[0] * cos_o + sums[1] * sin_o;
        let sigma = if self.theta_b >= self.theta_a {
            1.0
        } else {
            -1.0
        };
        let d = r * (self.theta_b - self.theta_a).abs();
        let load =
            m * r * (GRAVITY_M_S2 * (self.theta_b - self.theta_a).abs() + 0.5 * e * at(self.total));
        let window_load = if d > l_cp {
            let boundary = self.w_end.map_or(0.0, |w_end| {
                let theta_end = self.theta_a + sigma * l_cp / r - offset;
                sigma * 0.5 * w_end * w_end * theta_end.sin()
            });
            m * r * (GRAVITY_M_S2 * l_cp / r + e * (0.5 * at(self.window) + boundary))
        } else {
            load
        };
        SwingIntegrals {
            load,
            window_load,
            viscous: r * r * self.visc,
        }
    }
}

/// The offset-free sums of every half-swing, made once per fit (see [`SwingSums`]).
pub(super) struct SwingBasis {
    swings: Vec<SwingSums>,
    l_cp: f64,
}

impl SwingBasis {
    /// The sums between consecutive turning points, for a window of length `l_cp`.
    pub(super) fn new(
        rig: &PendulumRig,
        tpa: &TurningPointAnalysis,
        trig: &SampleTrig,
        t: &[f64],
        l_cp: f64,
    ) -> Self {
        let swings = tpa
            .turning_points
            .windows(2)
            .map(|p| {
                SwingSums::new(
                    rig,
                    tpa,
                    trig,
                    t,
                    p[0].index,
                    p[1].index,
                    p[0].angle_rad,
                    p[1].angle_rad,
                    l_cp,
                )
            })
            .collect();
        Self { swings, l_cp }
    }
}

/// Column layout of one fit variant.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) struct Layout {
    /// Cr1 and ℓ2 as two columns (otherwise one `cr_combined`).
    pub(super) separated: bool,
    /// The viscous column is fitted.
    pub(super) viscous: bool,
}

impl Layout {
    /// Column names, in design order.
    pub(super) fn names(&self) -> Vec<String> {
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

/// One solve of the cumulative-energy problem at a given angle offset.
pub(super) struct PassResult {
    /// The fit.
    pub(super) fit: LsqFit,
    /// The columns it had.
    pub(super) layout: Layout,
    /// Integrals of each half-swing.
    pub(super) integrals: Vec<SwingIntegrals>,
    /// Potential energy at each (offset-corrected) turning point, J.
    pub(super) energies: Vec<f64>,
    /// The weighted problem that was solved (design and weights, for the adequacy checks).
    pub(super) problem: LsqProblem,
}

/// Builds and solves the cumulative-energy problem once for a given angle offset.
pub(super) fn solve_pass(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    basis: &SwingBasis,
    offset: f64,
    layout: Layout,
    floor_sin2: f64,
) -> Result<PassResult, LsqError> {
    let tps = &tpa.turning_points;
    let l_cp = basis.l_cp;
    let mge = rig.mass_kg * GRAVITY_M_S2 * rig.cg_offset_m;
    let integrals: Vec<SwingIntegrals> = basis
        .swings
        .iter()
        .map(|sw| sw.integrals(rig, l_cp, offset))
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
        problem,
    })
}
