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

    /// Checks the map against the kind of rig it is stored on: a pendulum's signal is an
    /// angle, a drum's a speed (or marks, with `marks_per_rev`), a vehicle's a speed; a time
    /// channel's unit is a time.
    pub fn check_for(&self, rig: crate::domain::RigKind) -> Vec<Issue> {
        use crate::domain::RigKind;
        let mut issues = Vec::new();
        if let Some(unit) = self.time.as_ref().and_then(|t| t.unit.as_deref())
            && parse_unit(unit).is_some_and(|u| u.quantity != Quantity::Time || u.timestamp)
        {
            issues.push(Issue::field(
                "map.time.unit",
                format!("'{unit}' is not a time unit: use s, ms, us or ns"),
            ));
        }
        if self.marks_per_rev.is_some() && rig != RigKind::Drum {
            issues.push(Issue::field(
                "map.marks_per_rev",
                format!(
                    "a mark log gives a drum's speed; this is a {} rig",
                    rig.as_str()
                ),
            ));
        }
        if let Some(unit) = self.signal.as_ref().and_then(|s| s.unit.as_deref())
            && let Some(parsed) = parse_unit(unit)
        {
            let fits = match (rig, self.marks_per_rev.is_some()) {
                (RigKind::Pendulum, _) => parsed.quantity == Quantity::Angle,
                (RigKind::Drum, true) => {
                    matches!(parsed.quantity, Quantity::Time | Quantity::Count)
                }
                (RigKind::Drum, false) => {
                    matches!(parsed.quantity, Quantity::Speed | Quantity::AngularSpeed)
                }
                (RigKind::Vehicle, _) => parsed.quantity == Quantity::Speed,
            };
            if !fits {
                issues.push(Issue::field(
                    "map.signal.unit",
                    format!(
                        "'{unit}' is not a signal of a {} rig (a pendulum's is an angle, a drum's a speed or, with marks_per_rev, mark times or counts, a vehicle's a speed)",
                        rig.as_str()
                    ),
                ));
            }
        }
        issues
    }

    /// This (the rig's) map with the upload's own choices laid over it, and whether anything
    /// of the rig's map is still used. An upload that names the map's own signal channel
    /// overrides it field by field (its unit, scale, offset; the map's time and marks stay).
    /// An upload that names another signal channel takes nothing of the map's about the
    /// signal: not its time channel, scale, offset or marks, which belong to the map's signal;
    /// the map's auxiliary channels are still noted.
    pub fn overlaid(&self, upload: &ChannelMap) -> (ChannelMap, bool) {
        let same_signal = match (&self.signal, &upload.signal) {
            (Some(mine), Some(theirs)) => mine.channel == theirs.channel,
            _ => false,
        };
        let aux = if upload.aux.is_empty() {
            self.aux.clone()
        } else {
            upload.aux.clone()
        };
        let aux_used = upload.aux.is_empty() && !self.aux.is_empty();
        match (&upload.signal, same_signal) {
            (None, _) => (
                ChannelMap {
                    time: upload.time.clone().or_else(|| self.time.clone()),
                    signal: self.signal.clone(),
                    marks_per_rev: upload.marks_per_rev.or(self.marks_per_rev),
                    aux,
                },
                self.signal.is_some()
                    || self.time.is_some()
                    || self.marks_per_rev.is_some()
                    || aux_used,
            ),
            (Some(theirs), true) => {
                let mine = self.signal.clone().unwrap_or_default();
                (
                    ChannelMap {
                        time: upload.time.clone().or_else(|| self.time.clone()),
                        signal: Some(ChannelSpec {
                            channel: theirs.channel.clone(),
                            unit: theirs.unit.clone().or(mine.unit),
                            scale: theirs.scale.or(mine.scale),
                            offset: theirs.offset.or(mine.offset),
                        }),
                        marks_per_rev: upload.marks_per_rev.or(self.marks_per_rev),
                        aux,
                    },
                    true,
                )
            }
            (Some(_), false) => (
                ChannelMap {
                    time: upload.time.clone(),
                    signal: upload.signal.clone(),
                    marks_per_rev: upload.marks_per_rev,
                    aux,
                },
                aux_used,
            ),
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

/// A unit of rrlab's own table, by its symbol (one the table always has).
fn known(symbol: &str) -> Result<Unit, Vec<Issue>> {
    parse_unit(symbol).ok_or_else(|| {
        vec![Issue::general(format!(
            "no unit '{symbol}' in rrlab's table"
        ))]
    })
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
    /// The 0-based position of the mark among the log's marks.
    pub mark: usize,
    /// The 0-based upload row it came from (the same as `mark` for a log of mark times; for
    /// a mark count, the sample whose interval held it).
    pub row: usize,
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
            row: repair.index,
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
    /// The auxiliary channels the map names.
    pub aux: Vec<AuxChannel>,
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
    // A mark-time log is its own time: a time channel of the map is not looked for.
    let marks_are_times = marks.is_some() && signal_unit.quantity == Quantity::Time;
    let (time_index, time_s, time_unit) = match &map.time {
        Some(spec) if !marks_are_times => {
            let t = find(channels, &spec.channel, "time_channel").map_err(|i| vec![i])?;
            let t_info = &channels[t];
            if t_info.len != info.len {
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
            // A VBO file's `time` is read as seconds of day already; a channel without a unit
            // is taken as seconds.
            let seconds_already = t_info.unit.is_empty() || t_info.unit == vbo::HHMMSS;
            let unit = match spec.unit.as_deref() {
                Some(unit) => parse_unit(unit),
                None if seconds_already => Some(known("s")?),
                None => parse_unit(&t_info.unit),
            }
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
        _ if marks_are_times => (None, Vec::new(), signal_unit),
        _ => {
            let seconds = known("s")?;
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

    let aux = aux_channels(recording, map)?;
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
            aux,
        });
    };
    let channel = signal_name.clone();
    let locate = move |row: usize| Issue::field(format!("{channel}[{row}]"), String::new());
    let marks = if signal_unit.quantity == Quantity::Time {
        Marks::of_times(values)
    } else {
        Marks::from_count(&time_s, &values).map_err(|(row, message)| {
            vec![Issue {
                message,
                ..locate(row)
            }]
        })?
    };
    let mut selected = from_marks(marks, marks_per_rev, &signal_name, &locate, ignored_columns)?;
    selected.aux = aux;
    Ok(selected)
}

/// An auxiliary channel a rig's map names (a temperature, the load, the pressure), as the
/// trace summary notes it: its range and mean over the file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AuxChannel {
    /// `group/name`.
    pub channel: String,
    /// Its unit as the file writes it.
    pub unit: String,
    /// Samples.
    pub samples: usize,
    /// Smallest value (after the file's conversion); absent when the file has no such
    /// channel or no finite value in it.
    pub min: Option<f64>,
    /// Largest value.
    pub max: Option<f64>,
    /// Mean value.
    pub mean: Option<f64>,
}

/// The auxiliary channels `map.aux` names, read and summarised; a name the file does not
/// have is listed with no samples rather than refusing the trace (it is a note, not a signal).
fn aux_channels(
    recording: &dyn Recording,
    map: &ChannelMap,
) -> Result<Vec<AuxChannel>, Vec<Issue>> {
    let channels = recording.channels();
    let mut out = Vec::with_capacity(map.aux.len());
    for name in &map.aux {
        let Ok(index) = find(channels, name, "aux") else {
            out.push(AuxChannel {
                channel: name.clone(),
                unit: String::new(),
                samples: 0,
                min: None,
                max: None,
                mean: None,
            });
            continue;
        };
        let info = &channels[index];
        let values = recording.read(index).map_err(|err| {
            vec![Issue::field(
                "aux",
                format!("reading channel {}: {err}", describe(info)),
            )]
        })?;
        let finite: Vec<f64> = values.into_iter().filter(|v| v.is_finite()).collect();
        let n = finite.len();
        out.push(AuxChannel {
            channel: format!("{}/{}", info.group, info.name),
            unit: info.unit.clone(),
            samples: n,
            min: finite.iter().copied().reduce(f64::min),
            max: finite.iter().copied().reduce(f64::max),
            mean: (n > 0).then(|| finite.iter().sum::<f64>() / n as f64),
        });
    }
    Ok(out)
}

/// Most marks one log may give: ten million (an hour of a 2,800-mark encoder at one
/// revolution a second). A count that claims more (a counter that jumps by millions between
/// samples) is refused, never expanded.
pub const MAX_MARKS: usize = 10_000_000;

/// The marks of a log, each with the upload row it came from.
#[derive(Debug, Clone, Default)]
pub struct Marks {
    /// Mark times, s.
    pub times: Vec<f64>,
    /// The 0-based upload row of each mark: the row itself for a log of mark times, the
    /// sample whose interval held it for a mark count.
    pub rows: Vec<usize>,
}

impl Marks {
    /// A log of mark times: one mark per row.
    pub fn of_times(times: Vec<f64>) -> Self {
        let rows = (0..times.len()).collect();
        Self { times, rows }
    }

    /// Mark times from a running count of marks sampled at `time_s`: each increment is a
    /// mark passing during the sample interval that ends at its sample, placed at that
    /// sample's time (an increase of k in one interval spreads k marks evenly across it). The
    /// time resolution is the sample interval; a logger that stamps each mark's time is more
    /// precise, and rrlab takes both. A count that is not a whole number, goes back (a wrapped
    /// or reset counter), or would give more than [`MAX_MARKS`] is refused at its row.
    pub fn from_count(time_s: &[f64], count: &[f64]) -> Result<Self, (usize, String)> {
        let mut marks = Self::default();
        let n = time_s.len().min(count.len());
        for i in 0..n {
            let c = count[i];
            if !c.is_finite() || (c - c.round()).abs() > 1e-6 {
                return Err((i, format!("mark count {c} is not a whole number")));
            }
            if i == 0 {
                continue;
            }
            let step = c.round() - count[i - 1].round();
            if step < 0.0 {
                return Err((
                    i,
                    format!(
                        "the mark count goes back from {} to {c}: a wrapped or reset counter; cut the log there or unwrap it",
                        count[i - 1]
                    ),
                ));
            }
            if marks.times.len() as f64 + step > MAX_MARKS as f64 {
                return Err((
                    i,
                    format!(
                        "the count reaches more than {MAX_MARKS} marks: check the channel (is it a mark count?) and its scale"
                    ),
                ));
            }
            let k = step as usize;
            let (t0, t1) = (time_s[i - 1], time_s[i]);
            marks
                .times
                .extend((1..=k).map(|j| t0 + (t1 - t0) * j as f64 / k as f64));
            marks.rows.extend(std::iter::repeat_n(i, k));
        }
        Ok(marks)
    }
}

/// Angular speed at the mid-time of each interval of a mark log, with missed and spurious
/// marks repaired (docs/formats.md). `locate(row)` names the place of an upload row.
pub fn from_marks(
    marks: Marks,
    marks_per_rev: u32,
    source: &str,
    locate: &dyn Fn(usize) -> Issue,
    ignored_columns: Vec<String>,
) -> Result<Selected, Vec<Issue>> {
    if marks.times.len() > MAX_MARKS {
        return Err(vec![Issue::general(format!(
            "{} marks: a log may hold at most {MAX_MARKS}",
            marks.times.len()
        ))]);
    }
    let options = MarkOptions::new(marks_per_rev);
    let row_of = |index: usize| marks.rows.get(index).copied().unwrap_or(index);
    let speed = events::speed_from_marks(&marks.times, &options).map_err(|problems| {
        problems
            .into_iter()
            .take(super::MAX_ISSUES)
            .map(|p| {
                if p.whole {
                    return Issue::general(format!("the mark log of {source}: {}", p.message));
                }
                let row = row_of(p.index);
                let at = marks.times.get(p.index).copied().unwrap_or(f64::NAN);
                Issue {
                    message: format!("mark {} at {at} s (row {row}): {}", p.index, p.message),
                    ..locate(row)
                }
            })
            .collect::<Vec<_>>()
    })?;
    let (rad_s, seconds) = (known("rad/s")?, known("s")?);
    let signal_name =
        format!("angular speed from the marks of {source} ({marks_per_rev} per revolution)");
    let repairs = speed
        .repairs
        .into_iter()
        .map(|repair| MarkRepair {
            row: row_of(repair.index),
            ..MarkRepair::from(repair)
        })
        .collect();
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
        repairs,
        aux: Vec::new(),
    })
}

/// The columns of a CSV mark log turned into drum speed: the marks are the time column's
/// values, or come from a mark-count column. Problems name their file line and column.
pub fn csv_marks(
    raw: &[u8],
    kind: TraceKind,
    marks_per_rev: u32,
) -> Result<(ParsedColumns, SampleLocator, Vec<MarkRepair>), Vec<Issue>> {
    if kind != TraceKind::Coastdown {
        return Err(vec![Issue::field(
            "marks_per_rev",
            "a mark log gives a drum's speed: it belongs to a coast-down trace",
        )]);
    }
    let (columns, locator) = super::csv::parse_with(raw, kind, true)?;
    let locate = |row: usize| locator.locate(row, true);
    let counted = columns.signal_header.unit.quantity == Quantity::Count;
    let (marks, source) = if counted {
        let marks =
            Marks::from_count(&columns.time_s, &columns.signal).map_err(|(row, message)| {
                vec![Issue {
                    message,
                    ..locate(row)
                }]
            })?;
        (marks, columns.signal_header.header.clone())
    } else {
        (
            Marks::of_times(columns.time_s),
            columns.time_header.header.clone(),
        )
    };
    let selected = from_marks(
        marks,
        marks_per_rev,
        &source,
        &locate,
        columns.ignored_columns,
    )?;
    Ok((selected.columns, selected.locator, selected.repairs))
}
