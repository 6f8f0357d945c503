//! The figures of a trace, a fit and a tyre's history: from stored results to the plot
//! inputs of [`plots`], and from there to SVG. No maths beyond unit conversion; model
//! curves come from [`crate::estimate::curves`].

pub mod plots;

pub use plots::PlotError;

use crate::db::history::HistoryEntry;
use crate::estimate::coastdown::CoastdownDetails;
use crate::estimate::pendulum::PendulumDetails;
use crate::estimate::report::{FitReport, ModelDetails};
use crate::estimate::units::Cr;
use crate::trace::{Trace, TraceKind};

use plots::{
    CrCurve, ForceCurve, HistoryPoint, HistorySeries, ResidualRun, SpeedRun, Surface, SwingPoint,
};

/// The figures a fit page shows, by URL name.
pub fn fit_figure_names(report: &FitReport) -> &'static [&'static str] {
    match report.details {
        ModelDetails::Pendulum(_) => &["trace", "apparent-cr", "residuals"],
        ModelDetails::Coastdown(_) => &["speed", "force", "residuals"],
    }
}

/// Whether figure `name` of the fit is drawn from the fit's traces (so it cannot be drawn
/// once one of them is deleted) rather than from the report alone.
pub fn figure_needs_traces(report: &FitReport, name: &str) -> bool {
    match report.details {
        ModelDetails::Pendulum(_) => name == "trace",
        ModelDetails::Coastdown(_) => matches!(name, "speed" | "residuals"),
    }
}

/// A plain angle/speed plot of a trace without a fit.
pub fn trace_figure(trace: &Trace) -> Result<String, PlotError> {
    match trace.kind() {
        TraceKind::Pendulum => plots::pendulum_trace(trace.time_s(), trace.signal(), &[]),
        TraceKind::Coastdown => plots::coastdown_speed(&[SpeedRun {
            label: "measured".into(),
            time_s: trace.time_s().to_vec(),
            measured_speed_m_s: trace.signal().to_vec(),
            fitted_speed_m_s: None,
        }]),
    }
}

/// One figure of a fit; `traces` are the fit's traces in order. `None` for an unknown name.
pub fn fit_figure(
    report: &FitReport,
    traces: &[Trace],
    name: &str,
) -> Option<Result<String, PlotError>> {
    match (&report.details, name) {
        (ModelDetails::Pendulum(details), "trace") => {
            let trace = traces.first()?;
            let marks: Vec<(f64, f64)> = details
                .turning_points
                .iter()
                .map(|p| (p.time_s, p.angle_rad))
                .collect();
            Some(plots::pendulum_trace(
                trace.time_s(),
                trace.signal(),
                &marks,
            ))
        }
        (ModelDetails::Pendulum(details), "apparent-cr") => Some(apparent_cr(report, details)),
        (ModelDetails::Pendulum(details), "residuals") => {
            let index: Vec<f64> = (0..details.turning_points.len())
                .map(|i| i as f64)
                .collect();
            let residual: Vec<f64> = details
                .turning_points
                .iter()
                .map(|p| p.residual_j)
                .collect();
            Some(plots::residuals(&index, &residual, "energy residual [J]"))
        }
        (ModelDetails::Coastdown(details), "speed") => Some(coastdown_speed(details, traces)),
        (ModelDetails::Coastdown(details), "force") => Some(coastdown_force(details)),
        (ModelDetails::Coastdown(details), "residuals") => {
            Some(coastdown_residuals(details, traces))
        }
        _ => None,
    }
}

fn apparent_cr(report: &FitReport, details: &PendulumDetails) -> Result<String, PlotError> {
    let swings: Vec<SwingPoint> = details
        .swings
        .iter()
        .map(|s| SwingPoint {
            length_m: s.length_m,
            apparent_cr: s.apparent_cr,
        })
        .collect();
    let covariance = |a: &str, b: &str| {
        let names = &report.covariance.names;
        let i = names.iter().position(|n| n == a)?;
        let j = names.iter().position(|n| n == b)?;
        report.covariance.matrix.get(i)?.get(j).copied()
    };
    let fit = match (report.parameter("cr1"), report.parameter("l2_m")) {
        (Some(cr1), Some(l2)) => Some(CrCurve {
            cr1: cr1.value,
            l2_m: l2.value,
            var_cr1: covariance("cr1", "cr1").unwrap_or(f64::NAN),
            var_l2_m2: covariance("l2_m", "l2_m").unwrap_or(f64::NAN),
            cov_cr1_l2_m: covariance("cr1", "l2_m").unwrap_or(f64::NAN),
            // The half-width of cr1's interval over its SE is the t quantile the fit used.
            t_95: (cr1.ci95[1] - cr1.value) / cr1.std_error,
        }),
        _ => None,
    };
    plots::pendulum_apparent_cr(&swings, fit, details.contact_patch_m)
}

fn coastdown_speed(details: &CoastdownDetails, traces: &[Trace]) -> Result<String, PlotError> {
    let runs: Vec<SpeedRun> = traces
        .iter()
        .zip(&details.runs)
        .map(|(trace, run)| SpeedRun {
            label: format!("run {} ({:.0} N)", run.index + 1, run.load_n),
            time_s: trace.time_s().to_vec(),
            measured_speed_m_s: trace.signal().to_vec(),
            fitted_speed_m_s: Some(crate::estimate::curves::coastdown_speed(
                &details.force_model,
                run,
                trace.time_s(),
            )),
        })
        .collect();
    plots::coastdown_speed(&runs)
}

/// The speed residuals of every run, measured − fitted. A coast-down report stores only a
/// summary per run (`rmse_speed_m_s`), not the residual of each sample, so they are computed
/// here from the fit's traces and the report's fitted force model: the fitted speed is the
/// one the speed figure draws ([`crate::estimate::curves::coastdown_speed`], the model
/// integrated from the fitted run energy). σ of the ±2σ lines is the report's
/// `speed_noise_m_s`, the speed noise the fit's own (energy-form) residuals show. The traces
/// must be the fit's, in order (the caller checks that none was deleted).
fn coastdown_residuals(details: &CoastdownDetails, traces: &[Trace]) -> Result<String, PlotError> {
    let runs: Vec<ResidualRun> = traces
        .iter()
        .zip(&details.runs)
        .map(|(trace, run)| {
            let fitted =
                crate::estimate::curves::coastdown_speed(&details.force_model, run, trace.time_s());
            let t0 = trace.time_s().first().copied().unwrap_or(0.0);
            // A run whose model gives no curve has no residuals (its fitted energy is not
            // positive); `zip` stops at the shorter column.
            let (time_s, residual_m_s) = trace
                .time_s()
                .iter()
                .zip(trace.signal())
                .zip(&fitted)
                .map(|((t, v), f)| (t - t0, v - f))
                .unzip();
            ResidualRun {
                label: format!("run {} ({:.0} N)", run.index + 1, run.load_n),
                time_s,
                residual_m_s,
            }
        })
        .collect();
    plots::coastdown_residuals(&runs, Some(details.speed_noise_m_s))
}

fn coastdown_force(details: &CoastdownDetails) -> Result<String, PlotError> {
    let curves: Vec<ForceCurve> = details
        .force_curves
        .iter()
        .map(|curve| ForceCurve {
            label: format!("run {} ({:.0} N)", curve.run + 1, curve.load_n),
            speed_m_s: curve.points.iter().map(|p| p.speed_m_s).collect(),
            force_n: curve.points.iter().map(|p| p.value).collect(),
            lo_n: curve.points.iter().map(|p| p.ci95[0]).collect(),
            hi_n: curve.points.iter().map(|p| p.ci95[1]).collect(),
        })
        .collect();
    plots::coastdown_force(&curves)
}

/// The history chart: the steady-state coefficient ± its interval over time, one series per
/// method (external results their own series).
pub fn history_figure(entries: &[HistoryEntry]) -> Result<String, PlotError> {
    let mut series: Vec<HistorySeries> = Vec::new();
    for entry in entries {
        let Some(steady) = &entry.steady else {
            continue;
        };
        let time = entry.measured_at.unix_seconds();
        let external = entry.source == crate::db::history::EntrySource::External;
        let label = if external {
            format!("{} (external)", entry.method)
        } else {
            entry.method.clone()
        };
        let point = HistoryPoint {
            time_unix_s: time,
            value_n_per_kn: Cr(steady.value).n_per_kn(),
            lo_n_per_kn: Cr(steady.ci95[0]).n_per_kn(),
            hi_n_per_kn: Cr(steady.ci95[1]).n_per_kn(),
        };
        match series.iter_mut().find(|s| s.label == label) {
            Some(s) => s.points.push(point),
            None => series.push(HistorySeries {
                label,
                surface: Surface::of_method(&entry.method),
                points: vec![point],
            }),
        }
    }
    plots::history(&series)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::db::history::EntrySource;

    fn entry(source: EntrySource, measured_at: &str, cr: f64) -> HistoryEntry {
        HistoryEntry {
            source,
            fit_id: None,
            result_id: None,
            method: "pendulum".into(),
            measured_at: crate::timestamp::Timestamp::parse(measured_at).expect("a time"),
            trace_ids: Vec::new(),
            load_n: None,
            pressure_kpa: None,
            ambient_c: None,
            speed_kmh: None,
            steady: Some(crate::estimate::report::Parameter {
                name: "cr1".into(),
                value: cr,
                std_error: 1e-4,
                ci95: [cr - 2e-4, cr + 2e-4],
                unit: "1".into(),
            }),
            transient: None,
            warnings: Vec::new(),
            source_system: None,
            rig_id: None,
            duplicate_of_fit_id: None,
            model_version: None,
            reanalysis_of: None,
            steady_combined_uncertainty: None,
        }
    }

    /// A tyre's first day: stored times read to the second, so the chart gets hour ticks.
    #[test]
    fn history_of_one_day_from_stored_times() {
        let svg = history_figure(&[
            entry(EntrySource::Fit, "2026-12-14T09:12:05.123Z", 0.0061),
            entry(EntrySource::Fit, "2026-12-14T13:40:00.000Z", 0.0062),
            entry(EntrySource::External, "2026-12-14T11:00:00.000Z", 0.0063),
        ])
        .expect("an svg");
        // plotters writes each text on a line of its own.
        let flat = svg.replace('\n', "");
        for text in [
            ">pendulum<",
            ">pendulum (external)<",
            ">12-14 10:00<",
            ">12-14 12:00<",
        ] {
            assert!(flat.contains(text), "{text}");
        }
        assert!(!svg.contains("1970"));
        // Two fits and one external result, each with its legend dot.
        assert_eq!(svg.matches("<circle").count(), 3 + 2);
    }
}
