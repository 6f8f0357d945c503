//! The figures of a trace, a fit and a tyre's history: from stored results to the plot
//! inputs of [`super::plots`], and from there to SVG. No maths beyond unit conversion; model
//! curves come from [`crate::estimate::curves`].

use crate::db::history::HistoryEntry;
use crate::estimate::coastdown::CoastdownDetails;
use crate::estimate::pendulum::PendulumDetails;
use crate::estimate::report::{FitReport, ModelDetails};
use crate::trace::{Trace, TraceKind};

use super::plots::{
    self, CrCurve, ForceCurve, HistoryPoint, HistorySeries, PlotError, SpeedRun, SwingPoint,
};

/// The figures a fit page shows, by URL name.
pub fn fit_figure_names(report: &FitReport) -> &'static [&'static str] {
    match report.details {
        ModelDetails::Pendulum(_) => &["trace", "apparent-cr", "residuals"],
        ModelDetails::Coastdown(_) => &["speed", "force"],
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

/// Seconds since 1970 of a stored UTC time: `YYYY-MM-DDTHH:MM:SS.fffZ` (what SQLite's
/// `strftime('%Y-%m-%dT%H:%M:%fZ')` and [`crate::domain::normalise_timestamp`] write), any
/// other RFC 3339 time with an offset, or a bare date `YYYY-MM-DD` or time without an offset,
/// both read as UTC. Milliseconds are kept; `None` for anything jiff cannot read as a real
/// instant (e.g. 31 February).
fn unix_seconds(stamp: &str) -> Option<f64> {
    let instant = match stamp.parse::<jiff::Timestamp>() {
        Ok(instant) => instant,
        Err(_) => {
            let civil: jiff::civil::DateTime = stamp.parse().ok()?;
            jiff::tz::TimeZone::UTC.to_timestamp(civil).ok()?
        }
    };
    Some(instant.as_millisecond() as f64 / 1000.0)
}

/// The history chart: the steady-state coefficient ± its interval over time, one series per
/// method (external results their own series).
pub fn history_figure(entries: &[HistoryEntry]) -> Result<String, PlotError> {
    let mut series: Vec<HistorySeries> = Vec::new();
    for entry in entries {
        let (Some(steady), Some(time)) =
            (&entry.steady, unix_seconds(&entry.measured_at.to_string()))
        else {
            continue;
        };
        let external = entry.source == crate::db::history::EntrySource::External;
        let label = if external {
            format!("{} (external)", entry.method)
        } else {
            entry.method.clone()
        };
        let point = HistoryPoint {
            time_unix_s: time,
            value_n_per_kn: 1000.0 * steady.value,
            lo_n_per_kn: 1000.0 * steady.ci95[0],
            hi_n_per_kn: 1000.0 * steady.ci95[1],
        };
        match series.iter_mut().find(|s| s.label == label) {
            Some(s) => s.points.push(point),
            None => series.push(HistorySeries {
                label,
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

    #[test]
    fn unix_seconds_of_stored_times() {
        assert_eq!(unix_seconds("1970-01-01T00:00:00.000Z"), Some(0.0));
        assert_eq!(
            unix_seconds("2000-03-01T00:00:01.500Z"),
            Some(951_868_801.5)
        );
        // What SQLite writes for now, across a leap day and a year boundary.
        assert_eq!(
            unix_seconds("2024-02-29T23:59:59.999Z"),
            Some(1_709_251_199.999)
        );
        assert_eq!(
            unix_seconds("2026-12-31T23:59:59.000Z"),
            Some(1_798_761_599.0)
        );
        // A bare date is midnight UTC; so is a time without an offset.
        assert_eq!(unix_seconds("2026-12-14"), Some(1_797_206_400.0));
        assert_eq!(unix_seconds("2026-12-14T22:58:05"), Some(1_797_289_085.0));
        // Before 1970.
        assert_eq!(unix_seconds("1969-12-31T23:59:59.500Z"), Some(-0.5));
        assert_eq!(unix_seconds("1900-01-01"), Some(-2_208_988_800.0));
        // An offset is honoured, not dropped.
        assert_eq!(unix_seconds("1970-01-01T01:00:00+01:00"), Some(0.0));
        for bad in [
            "nonsense",
            "",
            "2026-02-31",
            "2026-13-01T00:00:00Z",
            "2026-12",
        ] {
            assert_eq!(unix_seconds(bad), None, "{bad:?}");
        }
    }

    fn entry(source: EntrySource, measured_at: &str, cr: f64) -> HistoryEntry {
        HistoryEntry {
            source,
            fit_id: None,
            result_id: None,
            method: "pendulum".into(),
            measured_at: measured_at.into(),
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
        }
    }

    /// A tyre's first day: stored times read to the second, so the chart gets hour ticks.
    #[test]
    fn history_of_one_day_from_stored_times() {
        let svg = history_figure(&[
            entry(EntrySource::Fit, "2026-12-14T09:12:05.123Z", 0.0061),
            entry(EntrySource::Fit, "2026-12-14T13:40:00.000Z", 0.0062),
            entry(EntrySource::External, "2026-12-14T11:00:00.000Z", 0.0063),
            // Not a time: left out, not drawn at 1970.
            entry(EntrySource::Fit, "yesterday", 0.0064),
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
