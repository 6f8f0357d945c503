//! The τ profile: τ enters one column, so it is profiled on a log grid by the RSS of the
//! linear fit at each τ (the column projected on the fixed design), refined by golden
//! section in ln τ, with the 95 % profile interval `RSS(τ) − RSS(τ̂) ≤ s² t²_{0.975, n−p}`.
//! The reported covariance adds the Gauss–Newton column `D̂ ∂X_D/∂τ` at τ̂.

use super::design::{Design, Term};
use super::{CoastdownFitError, DrumOptions, TauProfile};
use crate::estimate::lsq::{LsqError, LsqFit, ProjectionBasis};
use crate::estimate::lsq::{brent_min_ln, profile_interval_ln, student_t_95};
use crate::estimate::report::{Warning, WarningCode};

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
    // Brent's method in ln τ on the bracket around the grid minimum.
    let (tau_hat, rss_hat) = brent_min_ln(
        grid[i_min.saturating_sub(1)].ln(),
        grid[(i_min + 1).min(m - 1)].ln(),
        1e-4,
        &rss_at,
    );
    let rss_min = rss_hat.min(rss[i_min]);
    let dof = design.n().saturating_sub(fixed.len() + 2).max(1);
    let t = student_t_95(dof);
    let delta = rss_min / dof as f64 * t * t;
    // Interval ends in ln τ between τ̂ and the first grid point beyond.
    let ([lo_end, hi_end], open_below, open_above) =
        profile_interval_ln(&grid, &rss, (tau_hat, rss_min), delta, 20, &rss_at);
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

/// The fitted transient: τ̂ and its profile.
pub(super) struct FittedTransient {
    /// τ̂, s.
    pub(super) tau_hat: f64,
    /// D̂ of the profile, scaling the Gauss–Newton τ column of the final design.
    pub(super) d_hat: f64,
    /// The profile, with whether the standard errors are conditional on τ̂.
    pub(super) profile: TauProfile,
}

/// Profiles τ and refits with D (and the Gauss–Newton τ column when possible), replacing
/// `terms` and `fit`. `None` with a warning when the residual does not depend on τ or D is
/// dropped by the rank check.
pub(super) fn fit_transient(
    design: &Design<'_>,
    options: &DrumOptions,
    terms: &mut Vec<Term>,
    fit: &mut LsqFit,
    warnings: &mut Vec<Warning>,
) -> Result<Option<FittedTransient>, CoastdownFitError> {
    let outcome = profile_tau(design, terms, options).map_err(|e| {
        CoastdownFitError::one(WarningCode::FitFailed, format!("the τ profile failed: {e}"))
    })?;
    let Some(out) = outcome else {
        warnings.push(Warning::new(
            WarningCode::TransientUnidentifiable,
            format!(
                "the residual does not depend on τ anywhere in {:.0}–{:.0} s: the transient \
                 cannot be separated with these runs; add a run at a different time since \
                 warm-up (or earlier after warm-up start)",
                options.tau_min_s, options.tau_max_s
            ),
        ));
        return Ok(None);
    };
    let mut with_d = terms.clone();
    with_d.push(Term::D);
    let mut augmented = with_d.clone();
    augmented.push(Term::TauStep);
    let mut profile = out.profile;
    // Gauss–Newton covariance at τ̂ directly; the conditional fit (with its own rank check
    // on D) only when that is not possible.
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
    let mut fitted = None;
    if let Some((t, f)) = chosen {
        *terms = t;
        *fit = f;
        if profile.open_below || profile.open_above {
            warnings.push(Warning::new(
                WarningCode::TauIntervalOpen,
                format!(
                    "the 95 % profile interval of τ reaches the end of the grid \
                     ({:.0}–{:.0} s): τ is only loosely determined; a warm-up series \
                     (runs at several times since warm-up start) pins it",
                    profile.interval_s[0], profile.interval_s[1]
                ),
            ));
        }
        fitted = Some(FittedTransient {
            tau_hat: out.tau_hat,
            d_hat: out.d_hat,
            profile,
        });
    }
    warnings.extend(w2);
    Ok(fitted)
}
