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

/// `∫ N ds`, `∫_{s<L} N ds` and `∫ v² dt` between turning points `a` and `b` (see the
/// module docs for the by-parts form), with angles corrected by `offset`.
#[expect(
    clippy::too_many_arguments,
    reason = "the two turning points (index and angle each) are the natural arguments"
)]
fn swing_integrals(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    t: &[f64],
    ia: usize,
    ib: usize,
    theta_a: f64,
    theta_b: f64,
    l_cp: f64,
    offset: f64,
) -> SwingIntegrals {
    let (m, e, r) = (rig.mass_kg, rig.cg_offset_m, rig.rolling_radius_m);
    let s = &tpa.sg.smooth;
    let w = &tpa.sg.d1;
    let sigma = if theta_b >= theta_a { 1.0 } else { -1.0 };
    let f = |i: usize| w[i].abs().powi(3) * (s[i] - offset).cos();
    let mut dyn_total = 0.0;
    let mut visc = 0.0;
    let mut dyn_window = 0.0;
    let mut window_done = false;
    let mut window_boundary = 0.0;
    let d = r * (theta_b - theta_a).abs();
    for i in ia..ib {
        let h = t[i + 1] - t[i];
        let (fa, fb) = (f(i), f(i + 1));
        dyn_total += 0.5 * (fa + fb) * h;
        visc += 0.5 * (w[i] * w[i] + w[i + 1] * w[i + 1]) * h;
        if !window_done && d > l_cp {
            let sa = r * (s[i] - theta_a).abs();
            let sb = r * (s[i + 1] - theta_a).abs();
            if sb < l_cp {
                dyn_window += 0.5 * (fa + fb) * h;
            } else {
                let phi = if sb > sa {
                    ((l_cp - sa) / (sb - sa)).clamp(0.0, 1.0)
                } else {
                    0.0
                };
                let f_end = fa + phi * (fb - fa);
                dyn_window += 0.5 * (fa + f_end) * h * phi;
                let w_end = w[i] + phi * (w[i + 1] - w[i]);
                let theta_end = theta_a + sigma * l_cp / r - offset;
                window_boundary = sigma * 0.5 * w_end * w_end * theta_end.sin();
                window_done = true;
            }
        }
    }
    let load = m * r * (GRAVITY_M_S2 * (theta_b - theta_a).abs() + 0.5 * e * dyn_total);
    let window_load = if d > l_cp {
        m * r * (GRAVITY_M_S2 * l_cp / r + e * (0.5 * dyn_window + window_boundary))
    } else {
        load
    };
    SwingIntegrals {
        load,
        window_load,
        viscous: r * r * visc,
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
    t: &[f64],
    l_cp: f64,
    offset: f64,
    layout: Layout,
    floor_sin2: f64,
) -> Result<PassResult, LsqError> {
    let tps = &tpa.turning_points;
    let mge = rig.mass_kg * GRAVITY_M_S2 * rig.cg_offset_m;
    let integrals: Vec<SwingIntegrals> = tps
        .windows(2)
        .map(|p| {
            swing_integrals(
                rig,
                tpa,
                t,
                p[0].index,
                p[1].index,
                p[0].angle_rad,
                p[1].angle_rad,
                l_cp,
                offset,
            )
        })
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
