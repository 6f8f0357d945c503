//! Tyre histories and comparisons as XLSX workbooks (`rust_xlsxwriter`), beside CSV: numbers
//! as numbers, units in every header, the model version of every fit, and a sheet saying what
//! the workbook holds.
//!
//! Text cells are written as strings, never as formulas, so a tyre id or a source system that
//! starts with `=` stays text (the injection CSV needs a quote against).

use rust_xlsxwriter::{Format, Workbook, Worksheet, XlsxError};

use crate::db::history::{EntrySource, HistoryEntry};
use crate::estimate::units::Cr;
use crate::service::history::{Comparison, History, MethodSummary};

/// The XLSX media type.
pub const CONTENT_TYPE: &str = "application/vnd.openxmlformats-officedocument.spreadsheetml.sheet";

/// One column: its header (with unit) and width.
struct Column(&'static str, f64);

const HISTORY_COLUMNS: &[Column] = &[
    Column("source", 9.0),
    Column("fit_id", 8.0),
    Column("result_id", 9.0),
    Column("method", 18.0),
    Column("model_version", 26.0),
    Column("reanalysis_of", 12.0),
    Column("measured_at [UTC]", 26.0),
    Column("rig_id", 14.0),
    Column("load [N]", 10.0),
    Column("pressure [kPa]", 13.0),
    Column("ambient [°C]", 12.0),
    Column("speed [km/h]", 12.0),
    Column("steady_coefficient", 20.0),
    Column("cr_steady [1]", 14.0),
    Column("cr_steady_se [1]", 14.0),
    Column("cr_steady_ci95_lo [1]", 14.0),
    Column("cr_steady_ci95_hi [1]", 14.0),
    Column("cr_steady [N/kN]", 14.0),
    Column("cr_steady_se [N/kN]", 14.0),
    Column("cr_steady_uc [1]", 14.0),
    Column("cr_steady_uc [N/kN]", 14.0),
    Column("transient_term", 14.0),
    Column("transient [1]", 14.0),
    Column("transient_se [1]", 14.0),
    Column("warnings", 30.0),
    Column("source_system", 18.0),
    Column("trace_ids", 14.0),
    Column("duplicate_of_fit_id", 16.0),
];

const SUMMARY_COLUMNS: &[Column] = &[
    Column("tyre_id", 14.0),
    Column("method", 18.0),
    Column("external", 9.0),
    Column("coefficient", 20.0),
    Column("runs", 7.0),
    Column("weighted_mean [N/kN]", 16.0),
    Column("std_error [N/kN]", 14.0),
    Column("ci95_lo [N/kN]", 14.0),
    Column("ci95_hi [N/kN]", 14.0),
    Column("between_run_sd [N/kN]", 16.0),
    Column("repeatability_target [N/kN]", 18.0),
    Column("meets_target", 12.0),
    Column("rigs", 18.0),
    Column("duplicates_excluded", 16.0),
    Column("notes", 60.0),
];

fn headers(sheet: &mut Worksheet, columns: &[Column], bold: &Format) -> Result<(), XlsxError> {
    for (col, Column(name, width)) in columns.iter().enumerate() {
        let col = col as u16;
        sheet.write_string_with_format(0, col, *name, bold)?;
        sheet.set_column_width(col, *width)?;
    }
    sheet.set_freeze_panes(1, 0)?;
    Ok(())
}

/// Writes a number, or leaves the cell empty.
fn number(sheet: &mut Worksheet, row: u32, col: u16, value: Option<f64>) -> Result<(), XlsxError> {
    if let Some(v) = value.filter(|v| v.is_finite()) {
        sheet.write_number(row, col, v)?;
    }
    Ok(())
}

/// Writes a text, or leaves the cell empty.
fn text(sheet: &mut Worksheet, row: u32, col: u16, value: &str) -> Result<(), XlsxError> {
    if !value.is_empty() {
        sheet.write_string(row, col, value)?;
    }
    Ok(())
}

fn entry_row(sheet: &mut Worksheet, row: u32, e: &HistoryEntry) -> Result<(), XlsxError> {
    let steady = e.steady.as_ref();
    let transient = e.transient.as_ref();
    let int = |v: Option<i64>| v.map(|v| v as f64);
    let cells: Vec<Cell> = vec![
        Cell::Text(
            match e.source {
                EntrySource::Fit => "fit",
                EntrySource::External => "external",
            }
            .to_owned(),
        ),
        Cell::Number(int(e.fit_id)),
        Cell::Number(int(e.result_id)),
        Cell::Text(e.method.clone()),
        Cell::Text(e.model_version.clone().unwrap_or_default()),
        Cell::Number(int(e.reanalysis_of)),
        Cell::Text(e.measured_at.to_string()),
        Cell::Text(e.rig_id.clone().unwrap_or_default()),
        Cell::Number(e.load_n),
        Cell::Number(e.pressure_kpa),
        Cell::Number(e.ambient_c),
        Cell::Number(e.speed_kmh),
        Cell::Text(steady.map(|p| p.name.clone()).unwrap_or_default()),
        Cell::Number(steady.map(|p| p.value)),
        Cell::Number(steady.map(|p| p.std_error)),
        Cell::Number(steady.map(|p| p.ci95[0])),
        Cell::Number(steady.map(|p| p.ci95[1])),
        Cell::Number(steady.map(|p| Cr(p.value).n_per_kn())),
        Cell::Number(steady.map(|p| Cr(p.std_error).n_per_kn())),
        Cell::Number(e.steady_combined_uncertainty),
        Cell::Number(e.steady_combined_uncertainty.map(|u| Cr(u).n_per_kn())),
        Cell::Text(transient.map(|p| p.name.clone()).unwrap_or_default()),
        Cell::Number(transient.map(|p| p.value)),
        Cell::Number(transient.map(|p| p.std_error)),
        Cell::Text(
            e.warnings
                .iter()
                .map(|w| w.code.as_str())
                .collect::<Vec<_>>()
                .join(" "),
        ),
        Cell::Text(e.source_system.clone().unwrap_or_default()),
        Cell::Text(
            e.trace_ids
                .iter()
                .map(i64::to_string)
                .collect::<Vec<_>>()
                .join(" "),
        ),
        Cell::Number(int(e.duplicate_of_fit_id)),
    ];
    debug_assert_eq!(cells.len(), HISTORY_COLUMNS.len());
    write_cells(sheet, row, &cells)
}

/// A cell of a row.
enum Cell {
    Text(String),
    Number(Option<f64>),
}

fn write_cells(sheet: &mut Worksheet, row: u32, cells: &[Cell]) -> Result<(), XlsxError> {
    for (col, cell) in cells.iter().enumerate() {
        let col = col as u16;
        match cell {
            Cell::Text(value) => text(sheet, row, col, value)?,
            Cell::Number(value) => number(sheet, row, col, *value)?,
        }
    }
    Ok(())
}

fn summary_row(
    sheet: &mut Worksheet,
    row: u32,
    tyre_id: &str,
    m: &MethodSummary,
) -> Result<(), XlsxError> {
    let s = &m.summary;
    let cells = vec![
        Cell::Text(tyre_id.to_owned()),
        Cell::Text(m.method.clone()),
        Cell::Text(m.external.to_string()),
        Cell::Text(m.coefficient.clone()),
        Cell::Number(Some(s.n_runs as f64)),
        Cell::Number(Some(s.weighted_mean_n_per_kn)),
        Cell::Number(Some(s.std_error_n_per_kn)),
        Cell::Number(Some(s.ci95_n_per_kn[0])),
        Cell::Number(Some(s.ci95_n_per_kn[1])),
        Cell::Number(s.between_run_sd_n_per_kn),
        Cell::Number(s.repeatability_target_n_per_kn),
        Cell::Text(
            s.meets_repeatability_target
                .map(|b| b.to_string())
                .unwrap_or_default(),
        ),
        Cell::Text(m.rig_ids.join(" ")),
        Cell::Number(Some(m.duplicates_excluded as f64)),
        Cell::Text(m.notes.join(" | ")),
    ];
    debug_assert_eq!(cells.len(), SUMMARY_COLUMNS.len());
    write_cells(sheet, row, &cells)
}

/// The "About" sheet: what the workbook holds, the filters, the server and model versions.
fn about(
    workbook: &mut Workbook,
    what: &str,
    filters: &[(String, String)],
) -> Result<(), XlsxError> {
    let bold = Format::new().set_bold();
    let sheet = workbook.add_worksheet();
    sheet.set_name("About")?;
    sheet.set_column_width(0, 24)?;
    sheet.set_column_width(1, 70)?;
    let mut rows: Vec<(String, String)> = vec![
        ("contents".into(), what.to_owned()),
        (
            "written".into(),
            crate::timestamp::Timestamp::now().to_string(),
        ),
        (
            "server".into(),
            format!("rrlab {}", env!("CARGO_PKG_VERSION")),
        ),
        (
            "current model versions".into(),
            crate::service::reanalysis::CURRENT_VERSIONS.join(", "),
        ),
        (
            "units".into(),
            "Cr dimensionless [1] and in N/kN (1000 × Cr); load N; pressure kPa; ambient °C; \
             speed km/h; times UTC (RFC 3339)"
                .into(),
        ),
    ];
    rows.extend(filters.iter().cloned());
    for (row, (key, value)) in rows.iter().enumerate() {
        sheet.write_string_with_format(row as u32, 0, key, &bold)?;
        sheet.write_string(row as u32, 1, value)?;
    }
    Ok(())
}

/// A tyre's history as a workbook: its entries (every page), its summaries, and what it holds.
pub fn history_workbook(
    history: &History,
    filters: &[(String, String)],
) -> Result<Vec<u8>, XlsxError> {
    let mut workbook = Workbook::new();
    let bold = Format::new().set_bold();
    let sheet = workbook.add_worksheet();
    sheet.set_name("History")?;
    headers(sheet, HISTORY_COLUMNS, &bold)?;
    for (i, entry) in history.entries.iter().enumerate() {
        entry_row(sheet, i as u32 + 1, entry)?;
    }
    let sheet = workbook.add_worksheet();
    sheet.set_name("Summaries")?;
    headers(sheet, SUMMARY_COLUMNS, &bold)?;
    for (i, m) in history.summaries.iter().enumerate() {
        summary_row(sheet, i as u32 + 1, &history.tyre.tyre_id, m)?;
    }
    about(
        &mut workbook,
        &format!(
            "history of tyre {} ({} entries, newest first; each set of runs by its newest fit)",
            history.tyre.tyre_id,
            history.entries.len()
        ),
        filters,
    )?;
    workbook.save_to_buffer()
}

const PAIR_COLUMNS: &[Column] = &[
    Column("a", 14.0),
    Column("b", 14.0),
    Column("method", 18.0),
    Column("external", 9.0),
    Column("difference a − b [N/kN]", 18.0),
    Column("std_error [N/kN]", 14.0),
    Column("ci95_lo [N/kN]", 14.0),
    Column("ci95_hi [N/kN]", 14.0),
    Column("significant", 11.0),
    Column("verdict", 90.0),
];

/// A comparison as a workbook: each tyre's summaries, each pair's difference and verdict.
pub fn comparison_workbook(
    comparison: &Comparison,
    filters: &[(String, String)],
) -> Result<Vec<u8>, XlsxError> {
    let mut workbook = Workbook::new();
    let bold = Format::new().set_bold();
    let sheet = workbook.add_worksheet();
    sheet.set_name("Summaries")?;
    headers(sheet, SUMMARY_COLUMNS, &bold)?;
    let mut row = 1;
    for tyre in &comparison.tyres {
        for m in &tyre.summaries {
            summary_row(sheet, row, &tyre.tyre.tyre_id, m)?;
            row += 1;
        }
    }
    let sheet = workbook.add_worksheet();
    sheet.set_name("Differences")?;
    headers(sheet, PAIR_COLUMNS, &bold)?;
    for (i, pair) in comparison.pairs.iter().enumerate() {
        let d = pair.difference.as_ref();
        let cells = vec![
            Cell::Text(pair.a.clone()),
            Cell::Text(pair.b.clone()),
            Cell::Text(pair.method.clone()),
            Cell::Text(pair.external.to_string()),
            Cell::Number(d.map(|d| d.difference_n_per_kn)),
            Cell::Number(d.map(|d| d.std_error_n_per_kn)),
            Cell::Number(d.map(|d| d.ci95_n_per_kn[0])),
            Cell::Number(d.map(|d| d.ci95_n_per_kn[1])),
            Cell::Text(d.map(|d| d.significant.to_string()).unwrap_or_default()),
            Cell::Text(pair.verdict.clone()),
        ];
        write_cells(sheet, i as u32 + 1, &cells)?;
    }
    let ids: Vec<&str> = comparison
        .tyres
        .iter()
        .map(|t| t.tyre.tyre_id.as_str())
        .collect();
    about(
        &mut workbook,
        &format!("comparison of tyres {}", ids.join(", ")),
        filters,
    )?;
    workbook.save_to_buffer()
}
