//! JSON uploads, as pipelines send them: the metadata members of [`RawMeta`] beside
//! `columns`, an object whose member names are column headers with units (as in CSV) and whose
//! values are arrays of numbers.
//!
//! ```json
//! {"kind": "pendulum", "tyre_id": "T1", "rig_id": "P1",
//!  "columns": {"t_s": [0, 0.002], "angle_rad": [0.6, 0.5999]}}
//! ```

use std::collections::BTreeMap;

use serde::Deserialize;
use utoipa::ToSchema;

use super::meta::RawMeta;
use super::units::parse_header;
use super::{ColumnChoice, ParsedColumns, SampleLocator, TraceKind};
use crate::issue::Issue;

/// A JSON trace upload: metadata members and the columns.
#[derive(Debug, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct JsonUpload {
    /// See the CSV upload's query parameters.
    pub kind: Option<String>,
    /// The tyre tested.
    pub tyre_id: Option<String>,
    /// The rig used.
    pub rig_id: Option<String>,
    /// Load on the tyre, N.
    pub load_n: Option<f64>,
    /// Inflation pressure, kPa.
    pub pressure_kpa: Option<f64>,
    /// Ambient temperature, °C.
    pub ambient_c: Option<f64>,
    /// Contact-patch length, m.
    pub contact_patch_m: Option<f64>,
    /// Tyre, wheel and spindle inertia, kg m².
    pub tyre_inertia_kg_m2: Option<f64>,
    /// Tyre rolling radius, m.
    pub tyre_rolling_radius_m: Option<f64>,
    /// Time since warm-up start, s.
    pub t_since_warmup_s: Option<f64>,
    /// Direction of travel.
    pub direction: Option<String>,
    /// Who ran the test.
    pub operator: Option<String>,
    /// Free notes.
    pub notes: Option<String>,
    /// Column arrays keyed by header with unit, e.g. `{"t_s": [...], "angle_rad": [...]}`.
    pub columns: BTreeMap<String, Vec<f64>>,
}

/// Reads a JSON upload; the error carries the line and column of the JSON text.
pub fn parse(bytes: &[u8]) -> Result<(RawMeta, BTreeMap<String, Vec<f64>>), serde_json::Error> {
    let upload: JsonUpload = serde_json::from_slice(bytes)?;
    let meta = RawMeta {
        kind: upload.kind,
        tyre_id: upload.tyre_id,
        rig_id: upload.rig_id,
        load_n: upload.load_n,
        pressure_kpa: upload.pressure_kpa,
        ambient_c: upload.ambient_c,
        contact_patch_m: upload.contact_patch_m,
        tyre_inertia_kg_m2: upload.tyre_inertia_kg_m2,
        tyre_rolling_radius_m: upload.tyre_rolling_radius_m,
        t_since_warmup_s: upload.t_since_warmup_s,
        direction: upload.direction,
        operator: upload.operator,
        notes: upload.notes,
        ..RawMeta::default()
    };
    Ok((meta, upload.columns))
}

/// Picks and converts the columns a trace of `kind` needs from JSON column arrays.
pub fn columns(
    kind: TraceKind,
    mut arrays: BTreeMap<String, Vec<f64>>,
) -> Result<(ParsedColumns, SampleLocator), Vec<Issue>> {
    let names: Vec<String> = arrays.keys().cloned().collect();
    let mut issues = Vec::new();
    let mut headers = Vec::with_capacity(names.len());
    for name in &names {
        match parse_header(name) {
            Ok(header) => headers.push(header),
            Err(message) => issues.push(Issue::field(format!("columns.{name}"), message)),
        }
    }
    if !issues.is_empty() {
        return Err(issues);
    }
    let choice = ColumnChoice::choose(kind, headers, |position| {
        Issue::field(
            names
                .get(position)
                .map_or_else(|| "columns".to_owned(), |n| format!("columns.{n}")),
            String::new(),
        )
    })?;
    let time_name = &names[choice.time];
    let signal_name = &names[choice.signal];
    let mut time_s = arrays.remove(time_name).unwrap_or_default();
    let mut signal = arrays.remove(signal_name).unwrap_or_default();
    if time_s.len() != signal.len() {
        return Err(vec![Issue::field(
            format!("columns.{signal_name}"),
            format!(
                "has {} values but columns.{time_name} has {}: every column needs one value per sample",
                signal.len(),
                time_s.len()
            ),
        )]);
    }
    if choice.headers[choice.time].unit.timestamp {
        return Err(vec![Issue::field(
            format!("columns.{time_name}"),
            "ISO 8601 times are read from CSV files; in JSON give the time as numbers with a unit, e.g. t_s",
        )]);
    }
    let time_factor = choice.headers[choice.time].unit.to_si;
    let signal_factor = choice.headers[choice.signal].unit.to_si;
    time_s.iter_mut().for_each(|t| *t *= time_factor);
    signal.iter_mut().for_each(|x| *x *= signal_factor);
    let fields = [
        format!("columns.{time_name}"),
        format!("columns.{signal_name}"),
    ];
    let ignored_columns = choice.ignored();
    Ok((
        ParsedColumns {
            time_s,
            signal,
            time_header: choice.headers[choice.time].clone(),
            signal_header: choice.headers[choice.signal].clone(),
            ignored_columns,
        },
        SampleLocator::Json { fields },
    ))
}
