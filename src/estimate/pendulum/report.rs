//! Assembling the report of a pendulum fit: parameters (θ_off with the corrections applied,
//! the derived `cr2 = ℓ2 / L_cp`), the covariance extended with cr2, the turning-point and
//! half-swing tables with the slip check, and the details.

use super::identify::OffsetFit;
use super::rig::{PendulumRig, angular_acceleration, horizontal_force_n, normal_load_n};
use super::shapes;
use super::{
    MODEL_NAME, MODEL_VERSION, PendulumDetails, PendulumFitError, PendulumOptions, SwingRow,
    TurningPointRow,
};
use crate::estimate::adequacy::{self, Adequacy, AdequacyInput, Thresholds};
use crate::estimate::constants::GRAVITY_M_S2;
use crate::estimate::lsq::LsqFit;
use crate::estimate::report::{
    Diagnostics, FitReport, ModelDetails, NamedMatrix, Parameter, Termination, Warning, WarningCode,
};
use crate::estimate::signal::{TurningPointAnalysis, TurningPointKind};

/// What the report needs besides the fit.
pub(super) struct Context<'a> {
    /// The rig.
    pub(super) rig: &'a PendulumRig,
    /// Contact-patch length used, m.
    pub(super) l_cp: f64,
    /// The fit options (slip threshold).
    pub(super) options: &'a PendulumOptions,
    /// The turning-point analysis.
    pub(super) tpa: &'a TurningPointAnalysis,
    /// Its per-sample `sin θ`, `cos θ`, `|θ̇|³`.
    pub(super) trig: &'a super::design::SampleTrig,
    /// Sample times, s (the alternative transient shape integrates over them).
    pub(super) t_s: &'a [f64],
}

/// Assembles the report; refuses when a reported value is not finite.
pub(super) fn assemble(
    ctx: &Context<'_>,
    fitted: OffsetFit,
    mut warnings: Vec<Warning>,
) -> Result<FitReport, PendulumFitError> {
    let OffsetFit {
        pass,
        passes,
        converged,
        offset,
    } = fitted;
    let fit = &pass.fit;
    let names = pass.layout.names();
    // The last pass estimates the residual offset on top of the corrections applied.
    let j_off = fit.index_of("theta_off_rad").unwrap_or(0);
    let last_offset_step = fit.coefficients[j_off];
    let offset_used = offset - if converged { 0.0 } else { last_offset_step };
    let total_offset = offset_used + last_offset_step;

    let parameters = parameters(fit, &names, ctx.l_cp, offset_used, total_offset);
    // Covariance and correlation extended with the derived cr2 = ℓ2 / L_cp.
    let (covariance, correlation) = extend_with_cr2(fit, &names, ctx.l_cp);
    let rows = turning_point_rows(ctx.tpa, &pass.energies, fit);
    let swings = swing_rows(ctx, &pass, offset_used);
    slip_warning(&swings, ctx.options, &mut warnings);

    let all_finite = parameters.iter().all(|p| {
        p.value.is_finite() && p.std_error.is_finite() && p.ci95.iter().all(|v| v.is_finite())
    });
    if !all_finite {
        return Err(PendulumFitError::one(
            WarningCode::NonFiniteResult,
            "the fit produced non-finite values: the trace does not constrain the model",
        ));
    }
    let adequacy = pendulum_adequacy(ctx, &pass);
    let steady = if pass.layout.separated {
        "cr1"
    } else {
        "cr_combined"
    };
    let row = adequacy.most_influential_row;
    let observation = ctx.tpa.turning_points.get(row).map_or_else(
        || format!("turning point {row}"),
        |tp| {
            format!(
                "turning point {row} (t = {:.2} s, {:?})",
                tp.time_s, tp.kind
            )
            .to_lowercase()
        },
    );
    warnings.extend(adequacy::warnings(&adequacy, steady, &observation));
    // The alternative transient shape, on the same rows at the offset of the final pass.
    let transient_shapes = if pass.layout.separated {
        let relax = shapes::RelaxationDesign::new(ctx.rig, ctx.tpa, ctx.trig, ctx.t_s, offset_used);
        shapes::compare(&relax, &pass, &parameters, &mut warnings)
    } else {
        None
    };
    let termination = if converged {
        Termination::OffsetIterationConverged
    } else {
        Termination::OffsetIterationLimit
    };
    Ok(FitReport {
        model: MODEL_NAME.into(),
        model_version: MODEL_VERSION.into(),
        parameters,
        covariance,
        correlation,
        diagnostics: Diagnostics {
            adequacy: Some(adequacy),
            transient_shapes,
            ..Diagnostics::from_fit(fit, "J", termination)
        },
        warnings,
        details: ModelDetails::Pendulum(details(ctx, pass.layout.separated, passes, rows, swings)),
    })
}

/// Parameters in design order, θ_off with the corrections applied and `cr2` after `l2_m`.
fn parameters(
    fit: &LsqFit,
    names: &[String],
    l_cp: f64,
    offset_used: f64,
    total_offset: f64,
) -> Vec<Parameter> {
    let mut parameters = Vec::new();
    for (j, name) in names.iter().enumerate() {
        let unit = match name.as_str() {
            "e0_j" => "J",
            "l2_m" => "m",
            "theta_off_rad" => "rad",
            "viscous_n_s_per_m" => "N s/m",
            _ => "1",
        };
        let Some(mut p) = Parameter::from_fit(fit, j, name, unit) else {
            continue;
        };
        if name == "theta_off_rad" {
            p.value = total_offset;
            p.ci95 = [p.ci95[0] + offset_used, p.ci95[1] + offset_used];
        }
        parameters.push(p.clone());
        if name == "l2_m" {
            parameters.push(Parameter {
                name: "cr2".into(),
                value: p.value / l_cp,
                std_error: p.std_error / l_cp,
                ci95: [p.ci95[0] / l_cp, p.ci95[1] / l_cp],
                unit: "1".into(),
            });
        }
    }
    parameters
}

/// Per-turning-point table at the offset the final pass used.
fn turning_point_rows(
    tpa: &TurningPointAnalysis,
    energies: &[f64],
    fit: &LsqFit,
) -> Vec<TurningPointRow> {
    tpa.turning_points
        .iter()
        .enumerate()
        .map(|(k, tp)| TurningPointRow {
            index: tp.index,
            time_s: tp.time_s,
            angle_rad: tp.angle_rad,
            energy_j: energies[k],
            kind: tp.kind,
            residual_j: fit.residuals[k],
            leverage: fit.leverage[k],
        })
        .collect()
}

/// Per-half-swing table with the required friction from the fitted coefficients.
fn swing_rows(
    ctx: &Context<'_>,
    pass: &super::design::PassResult,
    offset_used: f64,
) -> Vec<SwingRow> {
    let (rig, tpa, l_cp) = (ctx.rig, ctx.tpa, ctx.l_cp);
    let fit = &pass.fit;
    let tps = &tpa.turning_points;
    let (cr1, cr2) = match (
        fit.index_of("cr1"),
        fit.index_of("l2_m"),
        fit.index_of("cr_combined"),
    ) {
        (Some(a), Some(b), _) => (fit.coefficients[a], fit.coefficients[b] / l_cp),
        (_, _, Some(c)) => (fit.coefficients[c], 0.0),
        _ => (0.0, 0.0),
    };
    let viscous = fit
        .index_of("viscous_n_s_per_m")
        .map_or(0.0, |j| fit.coefficients[j]);
    let mut swings = Vec::with_capacity(tps.len().saturating_sub(1));
    for (k, pair) in tps.windows(2).enumerate() {
        let ig = pass.integrals[k];
        let (a, b) = (
            pair[0].angle_rad - offset_used,
            pair[1].angle_rad - offset_used,
        );
        let d = rig.rolling_radius_m * (b - a).abs();
        let loss = pass.energies[k] - pass.energies[k + 1];
        let mu = max_mu_required(
            rig,
            tpa,
            pair[0].index,
            pair[1].index,
            a,
            l_cp,
            cr1,
            cr2,
            viscous,
            offset_used,
        );
        swings.push(SwingRow {
            index: k,
            start_angle_rad: a,
            end_angle_rad: b,
            length_m: d,
            energy_loss_j: loss,
            load_integral_n_m: ig.load,
            window_load_integral_n_m: ig.window_load,
            apparent_cr: if ig.load > 0.0 { loss / ig.load } else { 0.0 },
            max_mu_required: mu,
            slip_risk: mu > ctx.options.slip_mu_threshold,
            shorter_than_contact_patch: d < l_cp,
            stick: pair[1].kind == TurningPointKind::Stick,
        });
    }
    swings
}

/// Warns when a half-swing needs more friction than the slip threshold.
fn slip_warning(swings: &[SwingRow], options: &PendulumOptions, warnings: &mut Vec<Warning>) {
    let slip: Vec<usize> = swings
        .iter()
        .filter(|s| s.slip_risk)
        .map(|s| s.index)
        .collect();
    if slip.is_empty() {
        return;
    }
    let worst = swings.iter().map(|s| s.max_mu_required).fold(0.0, f64::max);
    warnings.push(Warning::new(
        WarningCode::SlipRisk,
        format!(
            "half-swings {slip:?} need a friction coefficient up to {worst:.2} (threshold \
             {:.2}): the tyre may have slipped; release from a smaller angle",
            options.slip_mu_threshold
        ),
    ));
}

/// The pendulum details of the report.
fn details(
    ctx: &Context<'_>,
    separated: bool,
    passes: usize,
    turning_points: Vec<TurningPointRow>,
    swings: Vec<SwingRow>,
) -> PendulumDetails {
    let (rig, tpa) = (ctx.rig, ctx.tpa);
    let tps = &tpa.turning_points;
    PendulumDetails {
        release_angle_rad: tps[0].angle_rad,
        rest_angle_rad: tps
            .last()
            .filter(|p| p.kind == TurningPointKind::Stick)
            .map(|p| p.angle_rad),
        ends_at_rest: tpa.ends_at_rest,
        static_samples: tpa.static_samples,
        period_rig_s: rig.small_swing_period_s(),
        period_measured_s: tpa.measured_period_s,
        sample_interval_s: tpa.dt_s,
        sg_half_width_samples: tpa.sg.half_width,
        noise_sigma_rad: tpa.noise_sigma_rad,
        noise_estimated: tpa.noise_estimated,
        quantisation_step_rad: tpa.quantisation_step_rad,
        motion_threshold_rad: tpa.motion_threshold_rad,
        contact_patch_m: ctx.l_cp,
        test_tyres: rig.test_tyres,
        static_load_per_tyre_n: rig.mass_kg * GRAVITY_M_S2 / f64::from(rig.test_tyres.max(1)),
        separated,
        offset_passes: passes,
        turning_points,
        swings,
    }
}

/// Covariance and correlation of the fitted coefficients, with a derived `cr2` row and
/// column (`cov(cr2, x) = cov(ℓ2, x) / L_cp`) inserted after `l2_m` when present.
fn extend_with_cr2(fit: &LsqFit, names: &[String], l_cp: f64) -> (NamedMatrix, NamedMatrix) {
    let Some(jl) = names.iter().position(|n| n == "l2_m") else {
        return (
            NamedMatrix::covariance_of(fit, names),
            NamedMatrix::correlation_of(fit, names),
        );
    };
    // Map from extended index to (source index, scale).
    let mut map: Vec<(usize, f64, String)> = Vec::new();
    for (j, n) in names.iter().enumerate() {
        map.push((j, 1.0, n.clone()));
        if j == jl {
            map.push((j, 1.0 / l_cp, "cr2".into()));
        }
    }
    let cov: Vec<Vec<f64>> = map
        .iter()
        .map(|(a, sa, _)| {
            map.iter()
                .map(|(b, sb, _)| fit.covariance[*a][*b] * sa * sb)
                .collect()
        })
        .collect();
    let cor: Vec<Vec<f64>> = map
        .iter()
        .map(|(a, _, _)| {
            map.iter()
                .map(|(b, _, _)| fit.correlation[*a][*b])
                .collect()
        })
        .collect();
    let ext_names: Vec<String> = map.into_iter().map(|(_, _, n)| n).collect();
    (
        NamedMatrix {
            names: ext_names.clone(),
            matrix: cov,
        },
        NamedMatrix {
            names: ext_names,
            matrix: cor,
        },
    )
}

/// Largest `|F_x| / N` over a half-swing. θ̈ comes from the equation of motion with the
/// fitted coefficients (and the smoothed θ, θ̇), not from the SG second derivative,
/// whose noise would otherwise dominate the maximum.
#[expect(
    clippy::too_many_arguments,
    reason = "the half-swing's bounds and the fitted coefficients are all needed"
)]
fn max_mu_required(
    rig: &PendulumRig,
    tpa: &TurningPointAnalysis,
    ia: usize,
    ib: usize,
    theta_start: f64,
    l_cp: f64,
    cr1: f64,
    cr2: f64,
    viscous: f64,
    offset: f64,
) -> f64 {
    let s = &tpa.sg.smooth;
    let w = &tpa.sg.d1;
    let direction = if s[ib] >= s[ia] { 1.0 } else { -1.0 };
    let mut best: f64 = 0.0;
    for i in ia..=ib {
        let th = s[i] - offset;
        let in_window = rig.rolling_radius_m * (th - theta_start).abs() < l_cp;
        let c = cr1 + if in_window { cr2 } else { 0.0 };
        let alpha = angular_acceleration(rig, th, w[i], direction, c, viscous);
        let n = normal_load_n(rig, th, w[i], alpha);
        if n > 0.0 {
            best = best.max(horizontal_force_n(rig, th, w[i], alpha).abs() / n);
        }
    }
    best
}

/// Adequacy thresholds of the pendulum fit (`docs/statistics.md#adequacy`), calibrated on
/// the simulator `crate::sim::pendulum` (tests `adequacy_false_alarm_rate_*`: 2 false alarms
/// in 200 traces at each of σ_θ 2e-5, 1e-4 and 1e-3 rad). Reasoning:
///
/// - κ = 1: the weights use the encoder noise measured from the Savitzky–Golay residual, so
///   χ²/dof = s²; matching traces gave 0.35–1.42 (dof ≈ 10), centred on 1: the cumulative
///   load integrals' own noise is negligible against the turning-point angles'.
/// - `misfit_p` 1e-3 with `misfit_ratio` 2: at dof ≈ 10 the p-value alone already needs
///   χ²/dof ≈ 3; the ratio guards longer traces (more swings) against flagging a harmless
///   excess. Mis-modelled traces give χ²/dof of 10² to 10⁵.
/// - `dw_min` 0.8: with n ≈ 14 turning points DW has a null spread of about ±2/√n = ±0.5
///   around 2 (smallest matching value 1.21); an exponential relaxation gives ≈ 0.35.
/// - `influence_se` 1 SE, as specified, with `influence_residual` 2.5: the release and the
///   first reversals anchor E₀ and move Cr1 by 0.6–1.06 SE on matching traces through their
///   position alone; only a row that also lies far from the fit is a faulty observation.
pub(super) const ADEQUACY: Thresholds = Thresholds {
    null_scale: 1.0,
    misfit_p: 1e-3,
    misfit_ratio: 2.0,
    dw_min: 0.8,
    influence_se: 1.0,
    influence_residual: 2.5,
};

/// The adequacy checks of the final pass: the weights already use the noise measured from
/// the trace, so the noise ratio is 1; the turning points are one time-ordered segment; the
/// steady coefficient is Cr1 (or Cr1 + Cr2 when they are not separated).
fn pendulum_adequacy(_ctx: &Context<'_>, pass: &super::design::PassResult) -> Adequacy {
    let fit = &pass.fit;
    let steady = fit
        .index_of("cr1")
        .or_else(|| fit.index_of("cr_combined"))
        .unwrap_or(0);
    let n = fit.residuals.len();
    let weights = pass.problem.weights.clone().unwrap_or_else(|| vec![1.0; n]);
    adequacy::assess(
        &AdequacyInput {
            design: pass.problem.design.as_ref(),
            weights: &weights,
            fit,
            noise_variance_ratio: 1.0,
            segments: std::slice::from_ref(&(0..n)),
            steady,
        },
        &ADEQUACY,
    )
}
