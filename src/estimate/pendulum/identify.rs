//! Identifiability: whether Cr1 and ℓ2 can be separated (a half-swing longer than the
//! contact patch), the refusal when there are too few half-swings, and the angle-offset
//! iteration that drops a column the rank check finds dependent.

use super::design::{Layout, PassResult, SampleTrig, SwingBasis, solve_pass};
use super::rig::PendulumRig;
use super::{PendulumFitError, PendulumOptions};
use crate::estimate::lsq::LsqError;
use crate::estimate::report::{Warning, WarningCode};
use crate::estimate::signal::TurningPointAnalysis;

/// Largest number of offset-correction passes.
const MAX_OFFSET_PASSES: usize = 6;
/// Offset correction below which the iteration has converged, rad.
const OFFSET_CONVERGED_RAD: f64 = 1e-10;

/// The columns to fit: Cr1 and ℓ2 separately when some half-swing is longer than L_cp
/// (otherwise `S2 = S1 / L_cp` exactly and only their sum is identified). Refuses with too
/// few turning points for the columns; warns with fewer half-swings than recommended.
pub(super) fn initial_layout(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    l_cp: f64,
    options: &PendulumOptions,
    warnings: &mut Vec<Warning>,
) -> Result<Layout, PendulumFitError> {
    let tps = &tpa.turning_points;
    let n_half = tps.len().saturating_sub(1);
    let separated = tps
        .windows(2)
        .any(|p| rig.rolling_radius_m * (p[1].angle_rad - p[0].angle_rad).abs() > l_cp);
    let layout = Layout {
        separated,
        viscous: options.viscous,
    };
    let needed_rows = layout.names().len() + 1;
    if tps.len() < needed_rows {
        return Err(PendulumFitError::one(
            WarningCode::TooFewSwings,
            format!(
                "only {n_half} half-swings were found; at least {} are needed for this fit. \
                 Release from a larger angle, or record until the rig stops",
                needed_rows - 1
            ),
        ));
    }
    if n_half < options.min_half_swings {
        warnings.push(Warning::new(
            WarningCode::TooFewSwings,
            format!(
                "only {n_half} half-swings were found (at least {} recommended): the \
                 uncertainties are large",
                options.min_half_swings
            ),
        ));
    }
    if !separated {
        warnings.push(Warning::new(
            WarningCode::CannotSeparateTransient,
            format!(
                "no half-swing is longer than the contact patch ({l_cp:.3} m), so steady-state \
                 and transient resistance cannot be told apart: only their sum is reported as \
                 cr_combined. Release from a larger angle (0.5–0.7 rad for a truck tyre) to \
                 separate them"
            ),
        ));
    }
    Ok(layout)
}

/// The last pass of the offset iteration.
pub(super) struct OffsetFit {
    /// The last solve.
    pub(super) pass: PassResult,
    /// Passes made (dropped-column retries included).
    pub(super) passes: usize,
    /// Whether the last correction was negligible.
    pub(super) converged: bool,
    /// The running offset, rad: the offset the last pass used, plus that pass's own step
    /// when the iteration did not converge (kept as summed, for the report's arithmetic).
    pub(super) offset: f64,
}

/// θ_off is a first-order term: the fit is repeated with the angles corrected by the
/// estimated offset until the correction is negligible. A dependent viscous column, or a
/// dependent ℓ2, is dropped with a warning and the pass repeated.
#[expect(
    clippy::too_many_arguments,
    reason = "the trace's analysis, the fit's settings and the warnings it adds to"
)]
pub(super) fn iterate_offset(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    trig: &SampleTrig,
    t_s: &[f64],
    l_cp: f64,
    mut layout: Layout,
    options: &PendulumOptions,
    warnings: &mut Vec<Warning>,
) -> Result<OffsetFit, PendulumFitError> {
    let floor_sin2 = options.weight_floor_rad.sin().powi(2);
    let mut offset = 0.0;
    let mut passes = 0;
    let mut converged = false;
    let mut result: Option<PassResult> = None;
    let basis = SwingBasis::new(rig, tpa, trig, t_s, l_cp);
    for _ in 0..MAX_OFFSET_PASSES {
        passes += 1;
        let pass = match solve_pass(rig, tpa, &basis, offset, layout, floor_sin2) {
            Ok(p) => p,
            Err(LsqError::RankDeficient { dependent, .. })
                if layout.viscous && dependent.iter().any(|d| d == "viscous_n_s_per_m") =>
            {
                warnings.push(Warning::new(
                    WarningCode::ViscousUnidentifiable,
                    "the viscous loss term cannot be separated from the others in this trace \
                     and was dropped",
                ));
                layout.viscous = false;
                continue;
            }
            Err(LsqError::RankDeficient { dependent, .. }) if layout.separated => {
                warnings.push(Warning::new(
                    WarningCode::CannotSeparateTransient,
                    format!(
                        "the fit cannot separate {}: only cr_combined is reported",
                        dependent.join(", ")
                    ),
                ));
                layout.separated = false;
                continue;
            }
            Err(e) => {
                return Err(PendulumFitError::one(
                    WarningCode::FitFailed,
                    format!("the least-squares fit could not be made: {e}"),
                ));
            }
        };
        let j_off = pass.fit.index_of("theta_off_rad").unwrap_or(0);
        let step = pass.fit.coefficients[j_off];
        result = Some(pass);
        if step.abs() < OFFSET_CONVERGED_RAD {
            converged = true;
            break;
        }
        offset += step;
    }
    let Some(pass) = result else {
        return Err(PendulumFitError::one(
            WarningCode::FitFailed,
            "no fit pass completed",
        ));
    };
    Ok(OffsetFit {
        pass,
        passes,
        converged,
        offset,
    })
}
