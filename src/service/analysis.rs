//! What to fit, and how a fit is reported against the standards: the glue between stored
//! traces and the pure maths of [`crate::estimate`].
//!
//! Everything here is synchronous and free of I/O: the fits service
//! ([`crate::service::fits`]) loads the traces, the rig and the tyre, calls [`run`] on a fit
//! worker, and stores what comes back.

use crate::db::traces::TraceSummary;
use crate::domain::fit::{
    BudgetTerm, FitOptions, FitOutcome, FitRefusal, StandardsSummary, UncertaintyBudget,
    UsedOptions,
};
use crate::domain::{Rig, RigCalibration, Tyre};
use crate::estimate::coastdown::{
    self, CoastdownRun, DrumOptions, DrumRig, DrumSettings, ParasiticCalibration, TyreInfo,
    VehicleOptions, VehicleRig,
};
use crate::estimate::constants::Z_975;
use crate::estimate::pendulum::{self, PendulumOptions, PendulumRig};
use crate::estimate::report::{FitReport, ModelDetails, Parameter};
use crate::estimate::standards;
use crate::estimate::units::Cr;
use crate::issue::Issue;
use crate::trace::{Trace, TraceKind};

/// A stored trace with its samples, as a fit needs it.
pub struct FitTrace {
    /// Summary and conditions.
    pub summary: TraceSummary,
    /// Samples in SI.
    pub trace: Trace,
}

/// Everything one fit works from.
pub struct FitInput<'a> {
    /// The traces, in the order given.
    pub traces: &'a [FitTrace],
    /// The rig they were recorded on.
    pub rig: &'a Rig,
    /// The tyre they tested.
    pub tyre: &'a Tyre,
    /// The model and the options the client chose for it.
    pub options: &'a FitOptions,
    /// The rig's current parasitic calibration, if it has one (drum rigs).
    pub parasitic: Option<&'a ParasiticCalibration>,
}

/// Runs one fit. Never panics: a fit that cannot be made is a [`FitRefusal`].
pub fn run(input: &FitInput<'_>) -> Result<FitOutcome, FitRefusal> {
    match input.options {
        FitOptions::Pendulum(options) => run_pendulum(input, options),
        FitOptions::DrumCoastdown(options) => run_drum(input, options),
        FitOptions::VehicleCoastdown(options) => run_vehicle(input, options),
    }
}

fn run_pendulum(input: &FitInput<'_>, options: &PendulumOptions) -> Result<FitOutcome, FitRefusal> {
    let [trace] = input.traces else {
        return Err(FitRefusal::Request(vec![Issue::field(
            "trace_ids",
            format!(
                "a pendulum fit uses exactly one trace ({} given): fit each run on its own and compare them in the tyre's history",
                input.traces.len()
            ),
        )]));
    };
    let RigCalibration::Pendulum {
        mass_kg,
        cg_offset_m,
        inertia_cm_kg_m2,
        rolling_radius_m,
        test_tyres,
        uncertainties,
    } = input.rig.calibration
    else {
        return Err(FitRefusal::Request(vec![Issue::field(
            "model",
            format!(
                "rig '{}' is not a pendulum: use a coast-down model",
                input.rig.rig_id
            ),
        )]));
    };
    if trace.trace.kind() != TraceKind::Pendulum {
        return Err(FitRefusal::Request(vec![Issue::field(
            "trace_ids",
            format!("trace {} is not a pendulum trace", trace.summary.trace_id),
        )]));
    }
    let Some(contact_patch_m) = options
        .contact_patch_m
        .or(trace.summary.meta.contact_patch_m)
    else {
        return Err(FitRefusal::Request(vec![Issue::field(
            "options.contact_patch_m",
            "the contact-patch length L_cp is needed to separate steady and transient resistance: give contact_patch_m with the upload or in the fit options",
        )]));
    };
    let rig = PendulumRig {
        mass_kg,
        cg_offset_m,
        inertia_cm_kg_m2,
        rolling_radius_m,
        test_tyres,
    };
    let report = pendulum::fit_pendulum(
        &rig,
        contact_patch_m,
        trace.trace.time_s(),
        trace.trace.signal(),
        options,
    )
    .map_err(|err| FitRefusal::Data(err.reasons))?;
    // Without separation the combined value is all there is; it is not the steady state.
    let steady = report.parameter("cr1").cloned();
    let transient = report.parameter("cr2").cloned();
    let standards = steady.as_ref().map(|steady| {
        let mut summary = summarise(
            steady,
            None,
            input.tyre,
            trace.summary.meta.ambient_c,
            trace.summary.meta.tyre_rolling_radius_m,
        );
        summary.uncertainty_budget = uncertainties.and_then(|u| {
            pendulum_budget(&rig, &u, steady, |rig| {
                pendulum::fit_pendulum(
                    rig,
                    contact_patch_m,
                    trace.trace.time_s(),
                    trace.trace.signal(),
                    options,
                )
                .ok()
                .and_then(|r| r.parameter("cr1").map(|p| p.value))
            })
        });
        withhold_label_if_doubtful(summary, &report.warnings)
    });
    Ok(FitOutcome {
        report,
        standards,
        options: UsedOptions::Pendulum(options.clone()),
        steady,
        transient,
    })
}

/// One calibration value of an uncertainty budget: its name, value and standard uncertainty,
/// and `refit`, which fits the trace(s) again with that value set to its argument and gives
/// the steady coefficient (`None` when that fit fails).
struct BudgetInput<'a> {
    name: &'static str,
    value: f64,
    uncertainty: Option<f64>,
    refit: Box<dyn Fn(f64) -> Option<f64> + 'a>,
}

/// The GUM budget of a steady coefficient ([`UncertaintyBudget`]): each calibration value
/// with an uncertainty is moved by ±u, the trace refitted, and the sensitivity taken as the
/// central difference `c = (Cr(x + u) − Cr(x − u)) / 2u`. `None` when no value has an
/// uncertainty. A central difference over ±u is what a first-order budget needs: it is exact
/// for a coefficient linear in the value, and over ±u the fits here are very nearly linear.
fn budget(steady: &Parameter, inputs: Vec<BudgetInput<'_>>) -> Option<UncertaintyBudget> {
    let mut terms = Vec::new();
    for input in inputs {
        let Some(ui) = input.uncertainty.filter(|v| *v > 0.0) else {
            continue;
        };
        // A refit that fails at ±u leaves the term out rather than guess it.
        let (Some(up), Some(down)) = (
            (input.refit)(input.value + ui),
            (input.refit)(input.value - ui),
        ) else {
            continue;
        };
        let sensitivity = (up - down) / (2.0 * ui);
        terms.push(BudgetTerm {
            input: input.name.to_owned(),
            value: input.value,
            standard_uncertainty: ui,
            sensitivity,
            contribution: sensitivity * ui,
        });
    }
    if terms.is_empty() {
        return None;
    }
    let combined = (steady.std_error.powi(2)
        + terms.iter().map(|t| t.contribution.powi(2)).sum::<f64>())
    .sqrt();
    Some(UncertaintyBudget {
        parameter: steady.name.clone(),
        value: steady.value,
        type_a: steady.std_error,
        terms,
        combined,
        expanded_k2: 2.0 * combined,
        combined_n_per_kn: Cr(combined).n_per_kn(),
    })
}

/// The GUM budget of a pendulum's `cr1`: its mass, c.g. offset, inertia and rolling radius.
/// `refit` fits the trace on a changed rig and gives its `cr1`.
fn pendulum_budget(
    rig: &PendulumRig,
    u: &crate::domain::PendulumUncertainties,
    steady: &Parameter,
    refit: impl Fn(&PendulumRig) -> Option<f64>,
) -> Option<UncertaintyBudget> {
    type Set = fn(&mut PendulumRig, f64);
    let refit = &refit;
    let input = |name: &'static str, uncertainty: Option<f64>, value: f64, set: Set| BudgetInput {
        name,
        value,
        uncertainty,
        refit: Box::new(move |x| {
            let mut moved = *rig;
            set(&mut moved, x);
            refit(&moved)
        }),
    };
    budget(
        steady,
        vec![
            input("mass_kg", u.mass_kg, rig.mass_kg, |r, v| r.mass_kg = v),
            input("cg_offset_m", u.cg_offset_m, rig.cg_offset_m, |r, v| {
                r.cg_offset_m = v;
            }),
            input(
                "inertia_cm_kg_m2",
                u.inertia_cm_kg_m2,
                rig.inertia_cm_kg_m2,
                |r, v| r.inertia_cm_kg_m2 = v,
            ),
            input(
                "rolling_radius_m",
                u.rolling_radius_m,
                rig.rolling_radius_m,
                |r, v| r.rolling_radius_m = v,
            ),
        ],
    )
}

/// A drum fit's values as the budget moves them: the rig, the runs and the parasitic
/// calibration subtracted.
struct DrumCase<'a> {
    rig: DrumRig,
    runs: Vec<CoastdownRun<'a>>,
    options: DrumOptions,
}

/// The GUM budget of a drum's `cr_at_reference_speed`: the drum's radius and inertia, and the
/// machine's measurement of each run's tyre inertia, rolling radius and load, each moved in
/// every run alike (one instrument, one error). The parasitic calibration was derived with the
/// same drum values: its force is the drum's equivalent mass times a deceleration, so a
/// moved `I_D` or `R` scales it by `(I_D'/R'²) / (I_D/R²)`. That is exact for a tyre-lifted
/// calibration and, for a skim calibration, leaves out the small share of the skim tyre's
/// inertia. `refit` fits a moved case and gives its steady coefficient.
fn drum_budget<'a>(
    base: &DrumCase<'a>,
    u: &crate::domain::DrumUncertainties,
    steady: &Parameter,
    refit: impl Fn(&DrumCase<'a>) -> Option<f64> + 'a,
) -> Option<UncertaintyBudget> {
    type Move = fn(&mut DrumCase<'_>, f64, f64);
    let refit = &refit;
    let input =
        |name: &'static str, uncertainty: Option<f64>, value: f64, apply: Move| BudgetInput {
            name,
            value,
            uncertainty,
            refit: Box::new(move |x| {
                let mut moved = DrumCase {
                    rig: base.rig,
                    runs: base.runs.clone(),
                    options: base.options.clone(),
                };
                apply(&mut moved, value, x);
                refit(&moved)
            }),
        };
    let first_load = base.runs.first().map_or(0.0, |r| r.load_n);
    budget(
        steady,
        vec![
            input(
                "drum_radius_m",
                u.drum_radius_m,
                base.rig.drum_radius_m,
                |case, _, x| move_drum(case, |rig| rig.drum_radius_m = x),
            ),
            input(
                "drum_inertia_kg_m2",
                u.drum_inertia_kg_m2,
                base.rig.drum_inertia_kg_m2,
                |case, _, x| move_drum(case, |rig| rig.drum_inertia_kg_m2 = x),
            ),
            input(
                "tyre_inertia_kg_m2",
                u.tyre_inertia_kg_m2,
                base.rig.tyre_inertia_kg_m2,
                |case, value, x| {
                    let shift = x - value;
                    case.rig.tyre_inertia_kg_m2 += shift;
                    for run in &mut case.runs {
                        run.tyre_inertia_kg_m2 = run.tyre_inertia_kg_m2.map(|i| i + shift);
                    }
                },
            ),
            input(
                "tyre_rolling_radius_m",
                u.tyre_rolling_radius_m,
                base.rig.tyre_rolling_radius_m,
                |case, value, x| {
                    let shift = x - value;
                    case.rig.tyre_rolling_radius_m += shift;
                    for run in &mut case.runs {
                        run.tyre_rolling_radius_m = run.tyre_rolling_radius_m.map(|r| r + shift);
                    }
                },
            ),
            input("load_n", u.load_n, first_load, |case, value, x| {
                let shift = x - value;
                for run in &mut case.runs {
                    run.load_n += shift;
                }
            }),
        ],
    )
}

/// Moves a drum value of a case with `set`, and scales its parasitic calibration by the
/// drum's equivalent mass `I_D/R²` after against before (see [`drum_budget`]).
fn move_drum(case: &mut DrumCase<'_>, set: impl FnOnce(&mut DrumRig)) {
    let drum_mass = |rig: &DrumRig| rig.drum_inertia_kg_m2 / rig.drum_radius_m.powi(2);
    let before = drum_mass(&case.rig);
    set(&mut case.rig);
    let ratio = drum_mass(&case.rig) / before;
    if let Some(cal) = case.options.parasitic_calibration.as_mut() {
        cal.p0_n *= ratio;
        cal.p1_n_s_per_m *= ratio;
        cal.p2_n_s2_per_m2 *= ratio;
    }
}

/// Puts a coefficient measured on a flat floor (`drum_radius_m = None`) or a drum against
/// the standards: N/kN, 2 m drum, 25 °C, indicative label class.
pub fn summarise(
    steady: &Parameter,
    drum_radius_m: Option<f64>,
    tyre: &Tyre,
    ambient_c: Option<f64>,
    tyre_radius_m: Option<f64>,
) -> StandardsSummary {
    let mut notes = Vec::new();
    let measured = standards::cr_to_n_per_kn(steady.value);
    let drum_2m = match (tyre_radius_m, drum_radius_m) {
        (Some(r_t), None) => standards::flat_to_drum(measured, r_t, 1.0).ok(),
        (Some(r_t), Some(r_drum)) => standards::drum_to_drum(measured, r_drum, 1.0, r_t).ok(),
        (None, _) => {
            notes.push(
                "no tyre_rolling_radius_m with the trace: not converted to a 2.0 m drum".to_owned(),
            );
            None
        }
    };
    let load_index = u32::from(tyre.load_index.unwrap_or(0));
    if tyre.class == standards::TyreClass::C3 && tyre.load_index.is_none() {
        notes.push(
            "C3 tyre without a load index: constants for load index ≤ 121 assumed".to_owned(),
        );
    }
    let base = drum_2m.unwrap_or(measured);
    let corrected = match ambient_c {
        Some(t) => match standards::correct_to_25c(base, tyre.class, load_index, t) {
            Ok(value) => Some(value),
            Err(err) => {
                notes.push(err.to_string());
                None
            }
        },
        None => {
            notes.push("no ambient_c with the trace: not corrected to 25 °C".to_owned());
            None
        }
    };
    let reported = corrected.unwrap_or(base);
    StandardsSummary {
        parameter: steady.name.clone(),
        cr_n_per_kn: measured,
        cr_n_per_kn_std_error: Cr(steady.std_error).n_per_kn(),
        surface: match drum_radius_m {
            None => "flat".to_owned(),
            Some(r) => format!("drum, radius {r} m"),
        },
        drum_2m_n_per_kn: drum_2m,
        corrected_25c_n_per_kn: corrected,
        reported_n_per_kn: crate::estimate::standards::round_rule_b(reported, 0.1),
        label_class_indicative: standards::label_class(tyre.class, reported),
        notes,
        aligned: None,
        uncertainty_budget: None,
        r117_stage_2: None,
    }
}

/// Largest plausible rolling resistance of a C1–C3 tyre, N/kN: the worst labelled tyres
/// are near 12 N/kN, so a value beyond this is a rig value or unit mistake, not a tyre.
pub const MAX_PLAUSIBLE_ROAD_TYRE_N_PER_KN: f64 = 30.0;

/// No label class for a value the fit itself doubts (a warning for which
/// [`WarningCode::doubts_value`] holds) or that no road tyre could have; the notes say why.
pub fn withhold_label_if_doubtful(
    mut summary: StandardsSummary,
    warnings: &[crate::estimate::report::Warning],
) -> StandardsSummary {
    if !(summary.cr_n_per_kn.is_finite() && summary.cr_n_per_kn > 0.0) {
        summary.notes.push(format!(
            "no label class: {:.3} N/kN is not a rolling resistance (it must be positive); the \
             model or the inputs are wrong: look for a powered section, a wrong rig value or a \
             unit mistake",
            summary.cr_n_per_kn
        ));
        summary.label_class_indicative = standards::LabelClass::NotApplicable;
        return summary;
    }
    if summary.label_class_indicative == standards::LabelClass::NotApplicable {
        return summary;
    }
    let doubts: Vec<&str> = warnings
        .iter()
        .filter(|w| w.code.doubts_value())
        .map(|w| w.code.as_str())
        .collect();
    if !doubts.is_empty() {
        summary.notes.push(format!(
            "no label class: the fit warns that the value may be wrong ({}); resolve the \
             warnings before classifying the tyre",
            doubts.join(", ")
        ));
        summary.label_class_indicative = standards::LabelClass::NotApplicable;
    } else if summary.reported_n_per_kn > MAX_PLAUSIBLE_ROAD_TYRE_N_PER_KN {
        summary.notes.push(format!(
            "no label class: {:.1} N/kN is beyond any road tyre (above {MAX_PLAUSIBLE_ROAD_TYRE_N_PER_KN} N/kN); \
             check the rig values, the load and the units",
            summary.reported_n_per_kn
        ));
        summary.label_class_indicative = standards::LabelClass::NotApplicable;
    }
    summary
}

/// The coast-down runs of a fit, with the checks a coast-down needs of each trace.
fn coastdown_runs<'a>(
    traces: &'a [FitTrace],
    need_load: bool,
) -> Result<Vec<CoastdownRun<'a>>, FitRefusal> {
    let mut issues = Vec::new();
    let mut runs = Vec::with_capacity(traces.len());
    for (i, trace) in traces.iter().enumerate() {
        if trace.trace.kind() != TraceKind::Coastdown {
            issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!("trace {} is not a coast-down", trace.summary.trace_id),
            ));
            continue;
        }
        let meta = &trace.summary.meta;
        let load_n = match (meta.load_n, need_load) {
            (Some(load), _) => load,
            (None, false) => 0.0,
            (None, true) => {
                issues.push(Issue::field(
                    format!("trace_ids[{i}]"),
                    format!(
                        "trace {} has no load_n: a drum coast-down needs the load on the tyre (upload it with load_n)",
                        trace.summary.trace_id
                    ),
                ));
                continue;
            }
        };
        runs.push(CoastdownRun {
            t_since_warmup_s: meta.t_since_warmup_s,
            direction: meta.direction.clone(),
            tyre_inertia_kg_m2: meta.tyre_inertia_kg_m2,
            tyre_rolling_radius_m: meta.tyre_rolling_radius_m,
            ..CoastdownRun::new(trace.trace.time_s(), trace.trace.signal(), load_n)
        });
    }
    if issues.is_empty() {
        Ok(runs)
    } else {
        Err(FitRefusal::Request(issues))
    }
}

/// The drum rig of a fit: the drum's values and the first run's tyre values (each run may
/// carry its own).
fn drum_rig(rig: &Rig, traces: &[FitTrace]) -> Result<DrumRig, FitRefusal> {
    let RigCalibration::Drum {
        drum_radius_m,
        drum_inertia_kg_m2,
        ..
    } = rig.calibration
    else {
        return Err(FitRefusal::Request(vec![Issue::field(
            "model",
            format!(
                "rig '{}' is not a drum: use the {} model",
                rig.rig_id,
                rig.calibration.kind().as_str()
            ),
        )]));
    };
    let mut issues = Vec::new();
    let first = traces.first().map(|t| &t.summary.meta);
    let mut inertia = first.and_then(|m| m.tyre_inertia_kg_m2);
    let mut radius = first.and_then(|m| m.tyre_rolling_radius_m);
    if !traces.is_empty() && traces.iter().all(|t| t.summary.meta.load_n == Some(0.0)) {
        // A lifted tyre does not turn with the drum: it adds no inertia, so its radius does
        // not enter the equivalent mass I_D/R² + I_T/R_r² and any positive value will do.
        inertia = inertia.or(Some(0.0));
        radius = radius.or(Some(drum_radius_m));
    }
    if inertia.is_none() {
        issues.push(Issue::field(
            "tyre_inertia_kg_m2",
            "a drum coast-down needs the tyre, wheel and spindle inertia I_T of the run: upload it with tyre_inertia_kg_m2",
        ));
    }
    if radius.is_none() {
        issues.push(Issue::field(
            "tyre_rolling_radius_m",
            "a drum coast-down needs the tyre rolling radius R_r of the run: upload it with tyre_rolling_radius_m",
        ));
    }
    match (inertia, radius) {
        (Some(tyre_inertia_kg_m2), Some(tyre_rolling_radius_m)) => Ok(DrumRig {
            drum_radius_m,
            drum_inertia_kg_m2,
            tyre_inertia_kg_m2,
            tyre_rolling_radius_m,
        }),
        _ => Err(FitRefusal::Request(issues)),
    }
}

fn run_drum(input: &FitInput<'_>, sent: &DrumSettings) -> Result<FitOutcome, FitRefusal> {
    if input
        .traces
        .iter()
        .all(|t| t.summary.meta.load_n == Some(0.0))
    {
        return Err(FitRefusal::Request(vec![Issue::field(
            "trace_ids",
            format!(
                "every run has load_n 0 (tyre lifted): there is no tyre to measure; these runs calibrate the rig's parasitic losses: POST /api/v1/rigs/{}/parasitic-calibration",
                input.rig.rig_id
            ),
        )]));
    }
    let rig = drum_rig(input.rig, input.traces)?;
    if let Some(j2452) = sent.j2452 {
        return run_j2452(input, sent, j2452, &rig);
    }
    let options = DrumOptions {
        settings: sent.clone(),
        parasitic_calibration: input.parasitic.cloned(),
        tyre: Some(TyreInfo {
            class: input.tyre.class,
            load_index: u32::from(input.tyre.load_index.unwrap_or(0)),
        }),
        ambient_c: input.traces.first().and_then(|t| t.summary.meta.ambient_c),
    };
    let runs = coastdown_runs(input.traces, true)?;
    let mut report =
        coastdown::fit_drum(&runs, &rig, &options).map_err(|err| FitRefusal::Data(err.reasons))?;
    let iso = match &report.details {
        ModelDetails::Coastdown(details) => details.iso.clone(),
        _ => None,
    };
    // Only a value with the parasitic loss taken out is the tyre's steady-state coefficient.
    let steady = iso
        .as_ref()
        .filter(|iso| iso.parasitic_subtracted)
        .map(|iso| {
            // The value at one speed is a linear combination of the fit: a normal 95 % interval
            // (the fit has thousands of degrees of freedom).
            let half = Z_975 * iso.cr_measured_std_error;
            Parameter {
                name: "cr_at_reference_speed".into(),
                value: iso.cr_measured,
                std_error: iso.cr_measured_std_error,
                ci95: [iso.cr_measured - half, iso.cr_measured + half],
                unit: "1".into(),
            }
        });
    let transient = report.parameter("d").cloned();
    let uncertainties = match input.rig.calibration {
        RigCalibration::Drum { uncertainties, .. } => uncertainties,
        _ => None,
    };
    let standards = steady.as_ref().map(|steady| {
        let mut summary = summarise(
            steady,
            Some(rig.drum_radius_m),
            input.tyre,
            options.ambient_c,
            Some(rig.tyre_rolling_radius_m),
        );
        summary.uncertainty_budget = uncertainties.and_then(|u| {
            let base = DrumCase {
                rig,
                runs: runs.clone(),
                options: options.clone(),
            };
            drum_budget(&base, &u, steady, |case| {
                let report = coastdown::fit_drum(&case.runs, &case.rig, &case.options).ok()?;
                match report.details {
                    ModelDetails::Coastdown(details) => details
                        .iso
                        .filter(|iso| iso.parasitic_subtracted)
                        .map(|iso| iso.cr_measured),
                    _ => None,
                }
            })
        });
        withhold_label_if_doubtful(summary, &report.warnings)
    });
    // The report's own ISO block follows the same rule, so no page shows a class the
    // summary withheld.
    if let (Some(summary), ModelDetails::Coastdown(details)) = (&standards, &mut report.details)
        && summary.label_class_indicative == standards::LabelClass::NotApplicable
        && let Some(iso) = details.iso.as_mut()
    {
        iso.label_class = standards::LabelClass::NotApplicable;
    }
    Ok(FitOutcome {
        report,
        standards,
        options: UsedOptions::DrumCoastdown(options),
        steady,
        transient,
    })
}

/// An SAE J2452 campaign (`docs/j2452.md`): the drum runs at several pressures and loads fitted
/// together as `Fr = (P/P_ref)^α (Z/Z_ref)^β Z_ref (A + B v + C v²)`. The stored report is the
/// inner drum fit at the optimum with the exponents among its parameters and the campaign's
/// values in `details.coastdown.j2452`; the steady coefficient is Cr at the reference
/// condition. No ISO 28580 standards block: the reference condition is J2452's, not ISO's.
fn run_j2452(
    input: &FitInput<'_>,
    sent: &DrumSettings,
    settings: coastdown::j2452::J2452Settings,
    rig: &DrumRig,
) -> Result<FitOutcome, FitRefusal> {
    use coastdown::j2452::{J2452Options, J2452Run, fit_j2452};
    let mut issues = Vec::new();
    for (field, value) in [
        (
            "options.j2452.reference_pressure_kpa",
            settings.reference_pressure_kpa,
        ),
        ("options.j2452.reference_load_n", settings.reference_load_n),
    ] {
        if !(value.is_finite() && value > 0.0) {
            issues.push(Issue::field(field, "must be a positive number"));
        }
    }
    let runs = coastdown_runs(input.traces, true)?;
    let mut campaign = Vec::with_capacity(runs.len());
    for (i, (run, trace)) in runs.into_iter().zip(input.traces).enumerate() {
        match trace.summary.meta.pressure_kpa {
            Some(pressure_kpa) => campaign.push(J2452Run { run, pressure_kpa }),
            None => issues.push(Issue::field(
                format!("trace_ids[{i}]"),
                format!(
                    "trace {} has no pressure_kpa: a J2452 campaign needs each run's inflation pressure (upload it with pressure_kpa)",
                    trace.summary.trace_id
                ),
            )),
        }
    }
    if !issues.is_empty() {
        return Err(FitRefusal::Request(issues));
    }
    let settings_used = DrumSettings {
        j2452: Some(settings),
        ..sent.clone()
    };
    let options = J2452Options {
        drum: DrumOptions {
            settings: DrumSettings {
                j2452: None,
                ..sent.clone()
            },
            parasitic_calibration: input.parasitic.cloned(),
            tyre: None,
            ambient_c: input.traces.first().and_then(|t| t.summary.meta.ambient_c),
        },
        ..J2452Options::new(settings.reference())
    };
    let report =
        fit_j2452(&campaign, rig, &options).map_err(|err| FitRefusal::Data(err.reasons))?;
    let (mut report, summary, warnings) = report.into_parts();
    report.model = coastdown::j2452::J2452_MODEL_NAME.to_owned();
    report.model_version = coastdown::j2452::J2452_MODEL_VERSION.to_owned();
    report.warnings = warnings;
    for (name, exponent) in [("alpha", &summary.alpha), ("beta", &summary.beta)] {
        if let (Some(std_error), Some(ci95)) = (exponent.std_error, exponent.ci95) {
            report.parameters.push(Parameter {
                name: name.into(),
                value: exponent.value,
                std_error,
                ci95,
                unit: "1".into(),
            });
        }
    }
    let cr = summary.at_reference.cr;
    let steady = Some(Parameter {
        name: "cr_at_reference_condition".into(),
        value: cr.value,
        std_error: cr.std_error,
        ci95: cr.ci95,
        unit: "1".into(),
    });
    let transient = report.parameter("d").cloned();
    if let ModelDetails::Coastdown(details) = &mut report.details {
        details.j2452 = Some(Box::new(summary));
    }
    Ok(FitOutcome {
        report,
        standards: None,
        options: UsedOptions::DrumCoastdown(DrumOptions {
            settings: settings_used,
            ..options.drum
        }),
        steady,
        transient,
    })
}

fn run_vehicle(input: &FitInput<'_>, options: &VehicleOptions) -> Result<FitOutcome, FitRefusal> {
    let RigCalibration::Vehicle {
        mass_kg,
        rotating_mass_kg,
    } = input.rig.calibration
    else {
        return Err(FitRefusal::Request(vec![Issue::field(
            "model",
            format!(
                "rig '{}' is not a vehicle: use the {} model",
                input.rig.rig_id,
                input.rig.calibration.kind().as_str()
            ),
        )]));
    };
    let runs = coastdown_runs(input.traces, false)?;
    let report = coastdown::fit_vehicle(
        &runs,
        &VehicleRig {
            mass_kg,
            rotating_mass_kg,
        },
        options,
    )
    .map_err(|err| FitRefusal::Data(err.reasons))?;
    // f0 / (M g) bounds the tyres' Cr from above; it is what a vehicle coast-down can say.
    let bound = match &report.details {
        ModelDetails::Coastdown(details) => details.cr_upper_bound.clone().map(|p| Parameter {
            name: "cr_upper_bound".into(),
            ..p
        }),
        _ => None,
    };
    Ok(FitOutcome {
        report,
        standards: None,
        options: UsedOptions::VehicleCoastdown(options.clone()),
        steady: bound,
        transient: None,
    })
}

/// A drum rig's parasitic calibration from skim (or tyre-lifted) runs.
pub fn calibrate(
    rig: &Rig,
    tyre: &Tyre,
    traces: &[FitTrace],
    speed_noise_m_s: Option<f64>,
) -> Result<(ParasiticCalibration, FitReport), FitRefusal> {
    let drum = drum_rig(rig, traces)?;
    let runs = coastdown_runs(traces, true)?;
    coastdown::calibrate_parasitic(&runs, &drum, speed_noise_m_s, Some(tyre.class))
        .map_err(|err| FitRefusal::Data(err.reasons))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::estimate::report::{Warning, WarningCode};

    fn tyre(class: standards::TyreClass) -> Tyre {
        Tyre {
            tyre_id: "T".into(),
            designation: None,
            class,
            load_index: Some(156),
            manufacturer: None,
            model: None,
            created_at: crate::timestamp::Timestamp::parse("2026-12-01T00:00:00Z").expect("a time"),
            created_by: None,
        }
    }

    fn cr(value: f64) -> Parameter {
        Parameter {
            name: "cr1".into(),
            value,
            std_error: 1e-5,
            ci95: [value - 2e-5, value + 2e-5],
            unit: "1".into(),
        }
    }

    #[test]
    fn a_doubtful_or_impossible_value_gets_no_label_class() {
        let c3 = tyre(standards::TyreClass::C3);
        let clean = summarise(&cr(0.0045), None, &c3, Some(25.0), None);
        let labelled = withhold_label_if_doubtful(clean.clone(), &[]);
        assert_ne!(
            labelled.label_class_indicative,
            standards::LabelClass::NotApplicable
        );
        // A warning about the data's quality alone keeps the class …
        let harmless = [Warning::new(WarningCode::NoStaticSamples, "…")];
        let kept = withhold_label_if_doubtful(clean.clone(), &harmless);
        assert_eq!(kept.label_class_indicative, labelled.label_class_indicative);
        // … one that doubts the value withholds it, and says why.
        for code in [
            WarningCode::StructuredResiduals,
            WarningCode::TransientShapeUncertain,
            WarningCode::RunTooSoonAfterWarmUp,
        ] {
            let flagged = withhold_label_if_doubtful(clean.clone(), &[Warning::new(code, "…")]);
            assert_eq!(
                flagged.label_class_indicative,
                standards::LabelClass::NotApplicable
            );
            assert!(
                flagged.notes.iter().any(|n| n.contains(code.as_str())),
                "{:?}",
                flagged.notes
            );
        }
        let absurd = summarise(&cr(0.12), None, &c3, Some(25.0), None);
        let absurd = withhold_label_if_doubtful(absurd, &[]);
        assert_eq!(
            absurd.label_class_indicative,
            standards::LabelClass::NotApplicable
        );
        assert!(
            absurd
                .notes
                .iter()
                .any(|n| n.contains("beyond any road tyre"))
        );
    }
}
