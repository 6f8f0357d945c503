//! Uploaded traces: parsing (CSV and JSON column arrays), units, metadata and validation.
//!
//! Everything a client uploads passes through here before anything is stored. The output is a
//! [`Trace`]: time strictly increasing, every value finite, enough samples, in SI units. It can
//! only be built from input that passed every check, so nothing downstream checks again.

pub mod csv;
pub mod daq;
pub mod events;
pub mod json;
pub mod mdf4;
pub mod meta;
pub mod recording;
pub mod session;
pub mod tdms;
pub mod units;
pub mod vbo;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::domain::{RigCalibration, RigKind};
use crate::issue::Issue;
pub use units::{ColumnHeader, Quantity, Unit};

/// Fewest samples a trace may have: below this no model of docs/pendulum.md and docs/coastdown.md has data to fit.
pub const MIN_SAMPLES: usize = 20;

/// At most this many problems are listed for one upload; a file broken everywhere would
/// otherwise produce a million-line answer.
pub const MAX_ISSUES: usize = 20;

/// What a trace records.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum TraceKind {
    /// Rolling pendulum: time vs angle.
    Pendulum,
    /// Coast-down on a drum or with a vehicle: time vs speed.
    Coastdown,
}

impl TraceKind {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pendulum => "pendulum",
            Self::Coastdown => "coastdown",
        }
    }

    /// Parses the stored name.
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "pendulum" => Some(Self::Pendulum),
            "coastdown" => Some(Self::Coastdown),
            _ => None,
        }
    }

    /// Whether a rig of this kind can record a trace of this kind.
    pub fn runs_on(self, rig: RigKind) -> bool {
        matches!(
            (self, rig),
            (Self::Pendulum, RigKind::Pendulum)
                | (Self::Coastdown, RigKind::Drum | RigKind::Vehicle)
        )
    }

    /// The SI quantity of the signal column once stored.
    pub fn signal_quantity(self) -> Quantity {
        match self {
            Self::Pendulum => Quantity::Angle,
            Self::Coastdown => Quantity::Speed,
        }
    }

    /// The name of the stored signal column in SI.
    pub fn signal_name(self) -> &'static str {
        match self {
            Self::Pendulum => "angle_rad",
            Self::Coastdown => "speed_m_s",
        }
    }
}

/// Which uploaded columns are used, by position.
#[derive(Debug, Clone)]
pub struct ColumnChoice {
    /// Position of the time column.
    pub time: usize,
    /// Position of the signal column.
    pub signal: usize,
    /// Parsed headers, in file order.
    pub headers: Vec<ColumnHeader>,
}

impl ColumnChoice {
    /// Picks the time column and the one signal column a trace of `kind` needs from the headers.
    ///
    /// `locate(position)` turns a 0-based column position into the place an issue points at.
    pub fn choose(
        kind: TraceKind,
        headers: Vec<ColumnHeader>,
        locate: impl Fn(usize) -> Issue,
    ) -> Result<Self, Vec<Issue>> {
        let with_message = |position: usize, message: String| Issue {
            message,
            ..locate(position)
        };
        let of = |wanted: &[Quantity]| -> Vec<usize> {
            headers
                .iter()
                .enumerate()
                .filter(|(_, h)| wanted.contains(&h.unit.quantity))
                .map(|(i, _)| i)
                .collect()
        };
        let times = of(&[Quantity::Time]);
        let signal_quantities: &[Quantity] = match kind {
            TraceKind::Pendulum => &[Quantity::Angle],
            TraceKind::Coastdown => &[Quantity::Speed, Quantity::AngularSpeed],
        };
        let signals = of(signal_quantities);
        let what = match kind {
            TraceKind::Pendulum => "an angle column (rad or deg), e.g. angle_rad",
            TraceKind::Coastdown => {
                "a speed column (m/s, km/h, mph, or drum rad/s, rpm), e.g. speed_kmh"
            }
        };
        let mut issues = Vec::new();
        match times.as_slice() {
            [] => issues.push(Issue {
                message: "no time column: name one with a time unit, e.g. t_s or time [ms]".into(),
                ..locate(0)
            }),
            [_] => {}
            [_, second, ..] => issues.push(with_message(
                *second,
                format!(
                    "a second time column '{}': upload one time column",
                    headers[*second].header
                ),
            )),
        }
        match signals.as_slice() {
            [] => issues.push(Issue {
                message: format!("no signal column: a {} trace needs {what}", kind.as_str()),
                ..locate(0)
            }),
            [_] => {}
            [_, second, ..] => issues.push(with_message(
                *second,
                format!(
                    "a second signal column '{}': upload one {what} per trace",
                    headers[*second].header
                ),
            )),
        }
        let misfit = headers.iter().position(|h| {
            kind == TraceKind::Pendulum
                && matches!(h.unit.quantity, Quantity::Speed | Quantity::AngularSpeed)
                || kind == TraceKind::Coastdown && h.unit.quantity == Quantity::Angle
        });
        if let (Some(wrong), true) = (misfit, signals.is_empty()) {
            issues.push(with_message(
                wrong,
                format!(
                    "column '{}' does not fit a {} trace: check the kind parameter",
                    headers[wrong].header,
                    kind.as_str()
                ),
            ));
        }
        if !issues.is_empty() {
            return Err(issues);
        }
        Ok(Self {
            time: times[0],
            signal: signals[0],
            headers,
        })
    }

    /// Picks the columns of a mark log: one time column, and either a mark-count column
    /// (the signal) or none (then each row's time is a mark's time, and the signal position
    /// is the time column's).
    pub fn choose_marks(
        headers: Vec<ColumnHeader>,
        locate: impl Fn(usize) -> Issue,
    ) -> Result<Self, Vec<Issue>> {
        let of = |q: Quantity| -> Vec<usize> {
            headers
                .iter()
                .enumerate()
                .filter(|(_, h)| h.unit.quantity == q)
                .map(|(i, _)| i)
                .collect()
        };
        let (times, counts) = (of(Quantity::Time), of(Quantity::Count));
        let mut issues = Vec::new();
        // A file that already holds the signal is not a mark log: reading its time column
        // as marks would store a constant, meaningless speed.
        if let Some(signal) = headers.iter().position(|h| {
            matches!(
                h.unit.quantity,
                Quantity::Speed | Quantity::AngularSpeed | Quantity::Angle
            )
        }) {
            issues.push(Issue {
                message: format!(
                    "column '{}' is already a signal: this file is not a mark log; leave out marks_per_rev",
                    headers[signal].header
                ),
                ..locate(signal)
            });
        }
        if times.len() != 1 {
            issues.push(Issue {
                message: format!(
                    "a mark log has one time column (the time of each mark, or the sample time of a mark count); this file has {}",
                    times.len()
                ),
                ..locate(times.get(1).copied().unwrap_or(0))
            });
        }
        if counts.len() > 1 {
            issues.push(Issue {
                message: "a mark log has at most one mark-count column".into(),
                ..locate(counts[1])
            });
        }
        if !issues.is_empty() {
            return Err(issues);
        }
        Ok(Self {
            time: times[0],
            signal: counts.first().copied().unwrap_or(times[0]),
            headers,
        })
    }

    /// The headers of columns that are kept in the raw file but not used.
    pub fn ignored(&self) -> Vec<String> {
        self.headers
            .iter()
            .enumerate()
            .filter(|(i, _)| *i != self.time && *i != self.signal)
            .map(|(_, h)| h.header.clone())
            .collect()
    }
}

/// Parsed columns, in SI of their own quantity, before the rig is known.
#[derive(Debug, Clone)]
pub struct ParsedColumns {
    /// Sample times, s.
    pub time_s: Vec<f64>,
    /// Signal in SI of its own quantity (rad, m/s or rad/s).
    pub signal: Vec<f64>,
    /// Header of the time column as written.
    pub time_header: ColumnHeader,
    /// Header of the signal column as written.
    pub signal_header: ColumnHeader,
    /// Columns present in the file but not used.
    pub ignored_columns: Vec<String>,
}

/// Where each sample of an upload sits, so a problem with sample `row` can name its place:
/// the file line and column for CSV, the array element for JSON.
#[derive(Debug, Clone)]
pub enum SampleLocator {
    /// CSV: the file line of each sample row, and the 1-based positions of the time and
    /// signal columns.
    Csv {
        /// File line of each row (u32: a 4-billion-line file is far past any upload limit,
        /// and a million-row trace then costs 4 MB here, not 8).
        lines: Vec<u32>,
        /// Column positions of time and signal.
        positions: [u64; 2],
    },
    /// JSON: the member names of the time and signal arrays (`columns.t_s`).
    Json {
        /// Field paths of time and signal.
        fields: [String; 2],
    },
    /// A DAQ file: the names of the time and signal channels (`Drum/Speed[17]`).
    Channels {
        /// Channel names of time and signal.
        names: [String; 2],
    },
}

impl SampleLocator {
    /// The place of sample `row`'s time (`signal == false`) or signal cell.
    pub fn locate(&self, row: usize, signal: bool) -> Issue {
        let role = usize::from(signal);
        match self {
            Self::Csv { lines, positions } => Issue::at(
                lines.get(row).map_or(0, |&line| u64::from(line)),
                Some(positions[role]),
                String::new(),
            ),
            Self::Json { fields: names } | Self::Channels { names } => {
                Issue::field(format!("{}[{row}]", names[role]), String::new())
            }
        }
    }
}

/// A validated trace in SI: time strictly increasing, values finite, at least [`MIN_SAMPLES`].
#[derive(Debug, Clone)]
pub struct Trace {
    kind: TraceKind,
    time_s: Vec<f64>,
    signal: Vec<f64>,
    source: SourceColumns,
}

/// How the stored columns came from the uploaded ones.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct SourceColumns {
    /// Header of the time column as uploaded.
    pub time_header: String,
    /// Unit of the time column as uploaded.
    pub time_unit: String,
    /// Header of the signal column as uploaded.
    pub signal_header: String,
    /// Unit of the signal column as uploaded.
    pub signal_unit: String,
    /// Columns in the upload that rrlab keeps in the raw bytes but does not use.
    pub ignored_columns: Vec<String>,
    /// When the upload gave drum angular speed: the drum radius (m) that turned it into
    /// surface speed.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub surface_speed_from_drum_radius_m: Option<f64>,
    /// A mark log: each missed or spurious mark repaired, where and how.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub mark_repairs: Vec<daq::MarkRepair>,
    /// A DAQ file read with its rig's channel map: the map's version.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub channel_map_version: Option<i64>,
    /// The auxiliary channels the rig's map names, with their range over the file.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub aux_channels: Vec<daq::AuxChannel>,
}

impl Trace {
    /// Builds a trace from parsed columns for a rig, converting drum angular speed to surface
    /// speed with the drum radius; `locator` names the place of a bad sample.
    pub fn build(
        kind: TraceKind,
        columns: ParsedColumns,
        rig: &RigCalibration,
        locator: &SampleLocator,
    ) -> Result<Self, Vec<Issue>> {
        let ParsedColumns {
            time_s,
            mut signal,
            time_header,
            signal_header,
            ignored_columns,
        } = columns;
        let mut from_radius = None;
        if signal_header.unit.quantity == Quantity::AngularSpeed {
            match rig {
                RigCalibration::Drum { drum_radius_m, .. } => {
                    signal.iter_mut().for_each(|w| *w *= drum_radius_m);
                    from_radius = Some(*drum_radius_m);
                }
                _ => {
                    return Err(vec![Issue::general(format!(
                        "column '{}' is an angular speed, which rrlab turns into surface speed with a drum's radius; this rig is not a drum: upload speed in m/s, km/h or mph",
                        signal_header.header
                    ))]);
                }
            }
        }
        check_samples(&time_s, &signal, locator)?;
        Ok(Self {
            kind,
            time_s,
            signal,
            source: SourceColumns {
                time_header: time_header.header,
                time_unit: time_header.unit.symbol.into(),
                signal_header: signal_header.header,
                signal_unit: signal_header.unit.symbol.into(),
                ignored_columns,
                surface_speed_from_drum_radius_m: from_radius,
                mark_repairs: Vec::new(),
                channel_map_version: None,
                aux_channels: Vec::new(),
            },
        })
    }

    /// This trace with the repairs made to its mark log and the channel-map version it was
    /// read with, recorded in its [`SourceColumns`].
    pub fn with_provenance(
        mut self,
        mark_repairs: Vec<daq::MarkRepair>,
        channel_map_version: Option<i64>,
        aux_channels: Vec<daq::AuxChannel>,
    ) -> Self {
        self.source.mark_repairs = mark_repairs;
        self.source.channel_map_version = channel_map_version;
        self.source.aux_channels = aux_channels;
        self
    }

    /// Rebuilds a stored trace (already validated when it was uploaded).
    pub fn from_stored(
        kind: TraceKind,
        time_s: Vec<f64>,
        signal: Vec<f64>,
        source: SourceColumns,
    ) -> Self {
        Self {
            kind,
            time_s,
            signal,
            source,
        }
    }

    /// The samples with `t0 ≤ t ≤ t1` (the trace's own seconds), as a trace of their own;
    /// `None` when fewer than [`MIN_SAMPLES`] remain.
    pub fn window(&self, t0: f64, t1: f64) -> Option<Self> {
        let start = self.time_s.partition_point(|&t| t < t0);
        let end = self.time_s.partition_point(|&t| t <= t1);
        // A window keeps the repairs made to its own stretch of a mark log, not the whole
        // log's.
        let mut source = self.source.clone();
        source
            .mark_repairs
            .retain(|r| (t0..=t1).contains(&r.time_s));
        (end.saturating_sub(start) >= MIN_SAMPLES).then(|| Self {
            kind: self.kind,
            time_s: self.time_s[start..end].to_vec(),
            signal: self.signal[start..end].to_vec(),
            source,
        })
    }

    /// The kind of trace.
    pub fn kind(&self) -> TraceKind {
        self.kind
    }

    /// Sample times, s.
    pub fn time_s(&self) -> &[f64] {
        &self.time_s
    }

    /// Angle in rad (pendulum) or surface speed in m/s (coast-down).
    pub fn signal(&self) -> &[f64] {
        &self.signal
    }

    /// Where the columns came from.
    pub fn source(&self) -> &SourceColumns {
        &self.source
    }

    /// Number of samples.
    pub fn len(&self) -> usize {
        self.time_s.len()
    }

    /// Never true for a built trace; present for API completeness.
    pub fn is_empty(&self) -> bool {
        self.time_s.is_empty()
    }

    /// Time from the first to the last sample, s.
    pub fn duration_s(&self) -> f64 {
        self.time_s[self.time_s.len() - 1] - self.time_s[0]
    }

    /// Mean sample rate, Hz.
    pub fn sample_rate_hz(&self) -> f64 {
        (self.len() - 1) as f64 / self.duration_s()
    }

    /// The samples in the compact stored form — little-endian f64, all times then all
    /// signal — as chunks of at most `values_per_chunk` values, so a large trace is written
    /// without a second full-size buffer.
    pub fn encoded_sample_chunks(
        &self,
        values_per_chunk: usize,
    ) -> impl Iterator<Item = Vec<u8>> + '_ {
        let per_chunk = values_per_chunk.max(1);
        self.time_s
            .chunks(per_chunk)
            .chain(self.signal.chunks(per_chunk))
            .map(|values| values.iter().flat_map(|v| v.to_le_bytes()).collect())
    }
}

/// Decodes the stored sample form written by [`Trace::encode_samples`].
pub fn decode_samples(bytes: &[u8]) -> Option<(Vec<f64>, Vec<f64>)> {
    if !bytes.len().is_multiple_of(16) {
        return None;
    }
    let n = bytes.len() / 16;
    let values: Vec<f64> = bytes
        .chunks_exact(8)
        .map(|chunk| {
            let mut word = [0u8; 8];
            word.copy_from_slice(chunk);
            f64::from_le_bytes(word)
        })
        .collect();
    let (time, signal) = values.split_at(n);
    Some((time.to_vec(), signal.to_vec()))
}

/// Largest |time| accepted, s (about 30 years): keeps durations and rates finite.
pub const MAX_TIME_S: f64 = 1.0e9;

/// The checks every trace passes: enough samples, finite values, time strictly increasing.
#[expect(
    clippy::float_cmp,
    reason = "a repeated time is the same number twice: exact equality is the question"
)]
fn check_samples(
    time_s: &[f64],
    signal: &[f64],
    locator: &SampleLocator,
) -> Result<(), Vec<Issue>> {
    let mut issues = Vec::new();
    let with = |row: usize, signal: bool, message: String| Issue {
        message,
        ..locator.locate(row, signal)
    };
    for (row, (t, x)) in time_s.iter().zip(signal).enumerate() {
        if issues.len() >= MAX_ISSUES {
            break;
        }
        if !t.is_finite() {
            issues.push(with(row, false, format!("time {t} is not a finite number")));
        } else if t.abs() > MAX_TIME_S {
            // Beyond ~30 years in seconds a time is a unit or export mistake, and the
            // duration and sample rate computed from it would overflow to infinity.
            issues.push(with(
                row,
                false,
                format!(
                    "time {t} s is beyond ±{MAX_TIME_S:e} s: give the time in seconds since the start of the recording"
                ),
            ));
        }
        if !x.is_finite() {
            issues.push(with(row, true, format!("value {x} is not a finite number: fix or remove the row; rrlab never fills gaps")));
        }
        if row > 0 && t.is_finite() && time_s[row - 1].is_finite() && *t <= time_s[row - 1] {
            let how = if *t == time_s[row - 1] {
                "repeats"
            } else {
                "goes back from"
            };
            issues.push(with(
                row,
                false,
                format!(
                    "time {t} s {how} the previous sample's {} s: time must increase strictly; remove duplicated or out-of-order rows",
                    time_s[row - 1]
                ),
            ));
        }
    }
    if issues.is_empty() && time_s.len() < MIN_SAMPLES {
        issues.push(Issue::general(format!(
            "the trace has {} samples; at least {MIN_SAMPLES} are needed to fit anything",
            time_s.len()
        )));
    }
    if issues.is_empty() {
        Ok(())
    } else {
        Err(issues)
    }
}
