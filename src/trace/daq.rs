//! DAQ files as uploads: which format a body is, which of its channels a trace uses, and
//! mark (encoder event) logs turned into angular speed.
//!
//! A DAQ file holds many channels. The upload (or the rig's channel map, docs/formats.md)
//! names the time and signal channels; when neither does and the file has exactly one channel
//! whose unit fits the trace kind, that one is used, and when it has several the upload is
//! refused with the candidates listed. A chosen channel keeps its own group's time: nothing
//! is resampled.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use super::events::{self, MarkOptions};
use super::recording::{ChannelInfo, FormatError, Recording, TimeBase};
use super::units::{ColumnHeader, Quantity, Unit, parse_unit};
use super::{ParsedColumns, SampleLocator, TraceKind, mdf4, tdms, vbo};
use crate::issue::Issue;

/// The format of an uploaded file, detected from its content first and its media type second.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum FileFormat {
    /// Comma, semicolon or tab separated text with a header row.
    Csv,
    /// rrlab's JSON upload (metadata and column arrays).
    Json,
    /// ASAM MDF 4.x (`.mf4`).
    Mdf4,
    /// NI TDMS (`.tdms`).
    Tdms,
    /// Racelogic VBO (`.vbo`).
    Vbo,
}

impl FileFormat {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Csv => "csv",
            Self::Json => "json",
            Self::Mdf4 => "mdf4",
            Self::Tdms => "tdms",
            Self::Vbo => "vbo",
        }
    }

    /// Parses the stored name.
    pub fn parse(text: &str) -> Option<Self> {
        [Self::Csv, Self::Json, Self::Mdf4, Self::Tdms, Self::Vbo]
            .into_iter()
            .find(|f| f.as_str() == text)
    }

    /// The media type the raw bytes are stored and served under.
    pub fn content_type(self) -> &'static str {
        match self {
            Self::Csv => "text/csv",
            Self::Json => "application/json",
            Self::Mdf4 | Self::Tdms => "application/octet-stream",
            Self::Vbo => "text/plain",
        }
    }

    /// Whether the file is read through [`Recording`] (channels by name).
    pub fn has_channels(self) -> bool {
        matches!(self, Self::Mdf4 | Self::Tdms | Self::Vbo)
    }
}

/// The DAQ format `bytes` are in, from their content alone (a file's magic bytes, a VBO
/// file's sections), whatever media type the client sent.
pub fn sniff(bytes: &[u8]) -> Option<FileFormat> {
    if mdf4::looks_like_mdf4(bytes) {
        Some(FileFormat::Mdf4)
    } else if tdms::looks_like_tdms(bytes) {
        Some(FileFormat::Tdms)
    } else if vbo::looks_like_vbo(bytes) {
        Some(FileFormat::Vbo)
    } else {
        None
    }
}

/// Opens a DAQ file of `format` (one of the [`FileFormat::has_channels`] formats).
pub fn open(format: FileFormat, bytes: &[u8]) -> Result<Box<dyn Recording + '_>, FormatError> {
    match format {
        FileFormat::Mdf4 => Ok(Box::new(mdf4::open(bytes)?)),
        FileFormat::Tdms => Ok(Box::new(tdms::open(bytes)?)),
        FileFormat::Vbo => Ok(Box::new(vbo::open(bytes)?)),
        FileFormat::Csv | FileFormat::Json => Err(FormatError::at(
            "file",
            "not a DAQ file: CSV and JSON are read by their own parsers",
        )),
    }
}

/// One channel a trace uses: its name in the file, and how to read its values when the file's
/// own unit is missing or wrong.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ChannelSpec {
    /// The channel's name (`Speed`), or `group/name` when two groups have a channel of that
    /// name (`Drum/Speed`).
    pub channel: String,
    /// The unit its values are in, when the file gives none or a wrong one (`km/h`, `us`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub unit: Option<String>,
    /// Multiply the file's values by this first (a raw count to the unit), default 1.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Then add this, default 0.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub offset: Option<f64>,
}

/// Which channels of a rig's DAQ files are time, signal and marks, stored on the rig so a
/// technician uploads the file as the DAQ wrote it (docs/formats.md).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct ChannelMap {
    /// The time channel, when the signal's own time base is not to be used (a TDMS file
    /// with a separate time channel).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub time: Option<ChannelSpec>,
    /// The angle (pendulum), speed (coast-down) or mark-time channel.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub signal: Option<ChannelSpec>,
    /// When the signal is a log of marks (the time at which each mark passed, or a running
    /// count of marks): marks per revolution of the drum.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub marks_per_rev: Option<u32>,
    /// Auxiliary channels to keep a note of (temperatures, load, pressure): listed in the
    /// trace summary with their range.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub aux: Vec<String>,
}

impl ChannelMap {
    /// Checks the map: positive marks, finite scale and offset, known units.
    pub fn check(&self, field: &str) -> Vec<Issue> {
        let mut issues = Vec::new();
        for (role, spec) in [("time", &self.time), ("signal", &self.signal)] {
            let Some(spec) = spec else { continue };
            if spec.channel.trim().is_empty() {
                issues.push(Issue::field(
                    format!("{field}.{role}.channel"),
                    "empty: name the channel as the file writes it",
                ));
            }
            if let Some(unit) = &spec.unit
                && parse_unit(unit).is_none()
            {
                issues.push(Issue::field(
                    format!("{field}.{role}.unit"),
                    format!(
                        "unknown unit '{unit}': accepted are {}",
                        super::units::ACCEPTED_UNITS
                    ),
                ));
            }
            for (what, value) in [("scale", spec.scale), ("offset", spec.offset)] {
                if value.is_some_and(|v| !v.is_finite() || (what == "scale" && v == 0.0)) {
                    issues.push(Issue::field(
                        format!("{field}.{role}.{what}"),
                        "must be a finite number (and a scale other than 0)",
                    ));
                }
            }
        }
        if self.marks_per_rev.is_some_and(|n| n == 0 || n > 100_000) {
            issues.push(Issue::field(
                format!("{field}.marks_per_rev"),
                "must be between 1 and 100000",
            ));
        }
        issues
    }

    /// This map with the upload's own choices laid over it (an upload's `signal_channel`
    /// wins over the rig's map).
    pub fn overlaid(&self, upload: &ChannelMap) -> ChannelMap {
        ChannelMap {
            time: upload.time.clone().or_else(|| self.time.clone()),
            signal: upload.signal.clone().or_else(|| self.signal.clone()),
            marks_per_rev: upload.marks_per_rev.or(self.marks_per_rev),
            aux: if upload.aux.is_empty() {
                self.aux.clone()
            } else {
                upload.aux.clone()
            },
        }
    }
}

/// A channel that could have been meant, listed when an upload must choose.
fn describe(info: &ChannelInfo) -> String {
    let unit = if info.unit.is_empty() {
        "no unit".to_owned()
    } else {
        info.unit.clone()
    };
    format!(
        "'{}/{}' ({unit}, {} samples)",
        info.group, info.name, info.len
    )
}

/// Finds a channel by `name` or `group/name`.
fn find(channels: &[ChannelInfo], wanted: &str, field: &str) -> Result<usize, Issue> {
    let hits: Vec<usize> = channels
        .iter()
        .enumerate()
        .filter(|(_, c)| c.name == wanted || format!("{}/{}", c.group, c.name) == wanted)
        .map(|(i, _)| i)
        .collect();
    match hits.as_slice() {
        [one] => Ok(*one),
        [] => Err(Issue::field(
            field,
            format!(
                "the file has no channel '{wanted}'; it has {}",
                list(channels.iter().enumerate().map(|(i, _)| i), channels)
            ),
        )),
        many => Err(Issue::field(
            field,
            format!(
                "'{wanted}' names {} channels: name one as group/name: {}",
                many.len(),
                list(many.iter().copied(), channels)
            ),
        )),
    }
}

fn list(indices: impl Iterator<Item = usize>, channels: &[ChannelInfo]) -> String {
    let all: Vec<String> = indices.map(|i| describe(&channels[i])).collect();
    if all.len() > 40 {
        format!("{} and {} more", all[..40].join(", "), all.len() - 40)
    } else {
        all.join(", ")
    }
}

/// The unit of a channel: the spec's, else the file's, as a unit rrlab knows.
fn unit_of(info: &ChannelInfo, spec: Option<&ChannelSpec>) -> Option<Unit> {
    match spec.and_then(|s| s.unit.as_deref()) {
        Some(unit) => parse_unit(unit),
        None => parse_unit(&info.unit),
    }
}

/// One repair made to a mark log, as the trace summary lists it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct MarkRepair {
    /// `missed` (marks inserted into a long interval), `spurious` (a mark removed) or
    /// `time_reset` (the logger's clock restarted).
    pub kind: String,
    /// The 0-based position of the mark in the uploaded log.
    pub mark: usize,
    /// Its time, s.
    pub time_s: f64,
    /// What was done, in words.
    pub note: String,
}

impl From<events::Repair> for MarkRepair {
    fn from(repair: events::Repair) -> Self {
        Self {
            kind: repair.kind.as_str().to_owned(),
            mark: repair.index,
            time_s: repair.time_s,
            note: repair.note,
        }
    }
}

/// What the chosen channels of a DAQ file became: the columns of a trace, and the repairs
/// made to a mark log.
#[derive(Debug)]
pub struct Selected {
    /// Time and signal in SI of their own quantity.
    pub columns: ParsedColumns,
    /// Where each sample came from, for problems found later.
    pub locator: SampleLocator,
    /// Repairs made to a mark log (missed and spurious marks).
    pub repairs: Vec<MarkRepair>,
}

/// Picks the time and signal channels of `recording` for a trace of `kind` and reads them in SI.
///
/// `map` is the rig's channel map with the upload's choices laid over it. Every problem is a
/// field issue naming `signal_channel` or `time_channel` with the candidates.
pub fn select(
    kind: TraceKind,
    recording: &dyn Recording,
    map: &ChannelMap,
) -> Result<Selected, Vec<Issue>> {
    let channels = recording.channels();
    let marks = map.marks_per_rev;
    if marks.is_some() && kind != TraceKind::Coastdown {
        return Err(vec![Issue::field(
            "marks_per_rev",
            "a mark log gives a drum's speed: it belongs to a coast-down trace",
        )]);
    }
    let wanted: &[Quantity] = match (kind, marks) {
        (_, Some(_)) => &[Quantity::Time, Quantity::Count],
        (TraceKind::Pendulum, None) => &[Quantity::Angle],
        (TraceKind::Coastdown, None) => &[Quantity::Speed, Quantity::AngularSpeed],
    };
    let signal = match &map.signal {
        Some(spec) => find(channels, &spec.channel, "signal_channel").map_err(|i| vec![i])?,
        None => {
            let candidates: Vec<usize> = channels
                .iter()
                .enumerate()
                .filter(|(_, c)| {
                    c.time != TimeBase::IsMaster
                        && unit_of(c, None).is_some_and(|u| wanted.contains(&u.quantity))
                })
                .map(|(i, _)| i)
                .collect();
            let what = match (kind, marks) {
                (_, Some(_)) => "mark-time or mark-count",
                (TraceKind::Pendulum, None) => "angle",
                (TraceKind::Coastdown, None) => "speed",
            };
            match candidates.as_slice() {
                [one] => *one,
                [] => {
                    return Err(vec![Issue::coded(
                        "no_signal_channel",
                        format!(
                            "no channel of the file has a {what} unit: name it with signal_channel (and signal_unit if the file gives none), or store a channel map on the rig; the file has {}",
                            list(0..channels.len(), channels)
                        ),
                    )]);
                }
                many => {
                    return Err(vec![Issue {
                        field: Some("signal_channel".into()),
                        ..Issue::coded(
                            "several_signal_channels",
                            format!(
                                "{} channels could be the {what} signal: name one with signal_channel (or in the rig's channel map): {}",
                                many.len(),
                                list(many.iter().copied(), channels)
                            ),
                        )
                    }]);
                }
            }
        }
    };
    let info = &channels[signal];
    let signal_unit = unit_of(info, map.signal.as_ref()).ok_or_else(|| {
        vec![Issue::field(
            "signal_unit",
            format!(
                "channel {} has {}: say which with signal_unit (accepted: {})",
                describe(info),
                if info.unit.is_empty() {
                    "no unit".to_owned()
                } else {
                    format!("unit '{}', which rrlab does not know", info.unit)
                },
                super::units::ACCEPTED_UNITS
            ),
        )]
    })?;
    if !wanted.contains(&signal_unit.quantity) {
        return Err(vec![Issue::field(
            "signal_channel",
            format!(
                "channel {} is in {}, which is not a {} signal{}",
                describe(info),
                signal_unit.symbol,
                kind.as_str(),
                if marks.is_some() {
                    " from marks (mark times in s, ms, us or ns, or a mark count)"
                } else {
                    ""
                }
            ),
        )]);
    }
    let read = |index: usize, field: &str| {
        recording.read(index).map_err(|err| {
            vec![Issue::field(
                field,
                format!("reading channel {}: {err}", describe(&channels[index])),
            )]
        })
    };
    let affine = |values: &mut [f64], spec: Option<&ChannelSpec>, to_si: f64| {
        let scale = spec.and_then(|s| s.scale).unwrap_or(1.0);
        let offset = spec.and_then(|s| s.offset).unwrap_or(0.0);
        values
            .iter_mut()
            .for_each(|v| *v = (*v * scale + offset) * to_si);
    };
    let mut values = read(signal, "signal_channel")?;
    affine(&mut values, map.signal.as_ref(), signal_unit.to_si);

    // The signal's own time, or the named time channel (which must match it sample for sample).
    let (time_index, mut time_s, time_unit) = match &map.time {
        Some(spec) => {
            let t = find(channels, &spec.channel, "time_channel").map_err(|i| vec![i])?;
            let t_info = &channels[t];
            if t_info.len != info.len && signal_unit.quantity != Quantity::Time {
                return Err(vec![Issue::field(
                    "time_channel",
                    format!(
                        "time channel {} has {} samples and signal channel {} has {}: they must come from one group",
                        describe(t_info),
                        t_info.len,
                        describe(info),
                        info.len
                    ),
                )]);
            }
            let unit = unit_of(t_info, Some(spec))
                .or_else(|| t_info.unit.is_empty().then(|| parse_unit("s")).flatten())
                .filter(|u| u.quantity == Quantity::Time && !u.timestamp)
                .ok_or_else(|| {
                    vec![Issue::field(
                        "time_unit",
                        format!(
                            "time channel {} is not in s, ms, us or ns: say which with time_unit",
                            describe(t_info)
                        ),
                    )]
                })?;
            let mut t_values = read(t, "time_channel")?;
            affine(&mut t_values, Some(spec), unit.to_si);
            (Some(t), t_values, unit)
        }
        None if signal_unit.quantity == Quantity::Time => {
            (None, Vec::new(), signal_unit) // a mark-time log is its own time
        }
        None => {
            let seconds = parse_unit("s").ok_or_else(|| vec![Issue::general("no unit s")])?;
            match recording.times(signal) {
                Some(Ok(t)) => {
                    let master = match info.time {
                        TimeBase::Master(m) => Some(m),
                        _ => None,
                    };
                    (master, t, seconds)
                }
                Some(Err(err)) => {
                    return Err(vec![Issue::field(
                        "time_channel",
                        format!("reading the time of channel {}: {err}", describe(info)),
                    )]);
                }
                None => {
                    return Err(vec![Issue::field(
                        "time_channel",
                        format!(
                            "channel {} has no time base in the file: name its time channel with time_channel; the file has {}",
                            describe(info),
                            list(0..channels.len(), channels)
                        ),
                    )]);
                }
            }
        }
    };
    let time_name = time_index.map_or_else(
        || "time".to_owned(),
        |t| format!("{}/{}", channels[t].group, channels[t].name),
    );
    let signal_name = format!("{}/{}", info.group, info.name);
    let ignored_columns: Vec<String> = channels
        .iter()
        .enumerate()
        .filter(|(i, c)| *i != signal && Some(*i) != time_index && c.time != TimeBase::IsMaster)
        .map(|(_, c)| format!("{}/{}", c.group, c.name))
        .collect();

    let Some(marks_per_rev) = marks else {
        return Ok(Selected {
            columns: ParsedColumns {
                time_s,
                signal: values,
                time_header: ColumnHeader {
                    header: time_name.clone(),
                    unit: time_unit,
                },
                signal_header: ColumnHeader {
                    header: signal_name.clone(),
                    unit: signal_unit,
                },
                ignored_columns,
            },
            locator: SampleLocator::Channels {
                names: [time_name, signal_name],
            },
            repairs: Vec::new(),
        });
    };
    let mark_times = if signal_unit.quantity == Quantity::Time {
        values
    } else {
        marks_from_count(&time_s, &values)
    };
    time_s.clear();
    from_marks(mark_times, marks_per_rev, &signal_name, ignored_columns)
}

/// Mark times from a running count of marks sampled at `time_s`: each increment is a mark
/// passing during the sample interval that ends at its sample, placed at that sample's time
/// (a count of k in one interval spreads k marks evenly across it). The time resolution is
/// the sample interval; a logger that timestamps each mark is better, and rrlab takes both.
pub fn marks_from_count(time_s: &[f64], count: &[f64]) -> Vec<f64> {
    let mut marks = Vec::new();
    for i in 1..time_s.len().min(count.len()) {
        let step = (count[i] - count[i - 1]).round();
        if (1.0..=1.0e6).contains(&step) {
            let k = step as usize;
            let (t0, t1) = (time_s[i - 1], time_s[i]);
            marks.extend((1..=k).map(|j| t0 + (t1 - t0) * j as f64 / k as f64));
        }
    }
    marks
}

/// Angular speed at the mid-time of each interval of a mark log, with missed and spurious
/// marks repaired (docs/formats.md).
pub fn from_marks(
    mark_times_s: Vec<f64>,
    marks_per_rev: u32,
    source: &str,
    ignored_columns: Vec<String>,
) -> Result<Selected, Vec<Issue>> {
    let options = MarkOptions::new(marks_per_rev);
    let speed = events::speed_from_marks(&mark_times_s, &options).map_err(|problems| {
        problems
            .into_iter()
            .take(super::MAX_ISSUES)
            .map(|p| {
                Issue::field(
                    format!("{source}[{}]", p.index),
                    format!(
                        "mark {} at {} s: {}",
                        p.index,
                        mark_times_s.get(p.index).copied().unwrap_or(f64::NAN),
                        p.message
                    ),
                )
            })
            .collect::<Vec<_>>()
    })?;
    let rad_s = parse_unit("rad/s").ok_or_else(|| vec![Issue::general("no unit rad/s")])?;
    let seconds = parse_unit("s").ok_or_else(|| vec![Issue::general("no unit s")])?;
    let signal_name =
        format!("angular speed from the marks of {source} ({marks_per_rev} per revolution)");
    Ok(Selected {
        columns: ParsedColumns {
            time_s: speed.time_s,
            signal: speed.omega_rad_s,
            time_header: ColumnHeader {
                header: format!("mid-times of {source}'s mark intervals"),
                unit: seconds,
            },
            signal_header: ColumnHeader {
                header: signal_name.clone(),
                unit: rad_s,
            },
            ignored_columns,
        },
        locator: SampleLocator::Channels {
            names: [format!("{source} (interval)"), signal_name],
        },
        repairs: speed.repairs.into_iter().map(MarkRepair::from).collect(),
    })
}
