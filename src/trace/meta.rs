//! Trace metadata: who, what, on which rig and under which test conditions (docs/quantities.md, docs/api.md).
//!
//! The same fields arrive as query parameters (curl), form fields (web form) or JSON members
//! (pipelines). [`RawMeta`] is what any of them can say; [`RawMeta::validate`] is the one place
//! that decides what is acceptable.

use serde::{Deserialize, Serialize};
use utoipa::{IntoParams, ToSchema};

use super::TraceKind;
use super::daq::{ChannelMap, ChannelSpec};
use crate::domain::{check_identifier, clean_text};
use crate::issue::{Issue, Issues};

/// Metadata of an upload as sent, before validation. Also the query parameters of a CSV upload
/// and the fields of a multipart one.
#[derive(Debug, Clone, Default, Deserialize, IntoParams, ToSchema)]
#[into_params(parameter_in = Query)]
pub struct RawMeta {
    /// `pendulum` (time vs angle) or `coastdown` (time vs speed).
    pub kind: Option<String>,
    /// The tyre tested (must be registered).
    pub tyre_id: Option<String>,
    /// The rig used (must be registered, and of a kind that records this trace kind).
    pub rig_id: Option<String>,
    /// Load on the tyre, N (coast-down); a pendulum's load follows from its rig.
    pub load_n: Option<f64>,
    /// Inflation pressure, kPa.
    pub pressure_kpa: Option<f64>,
    /// Ambient temperature, °C.
    pub ambient_c: Option<f64>,
    /// Contact-patch length L_cp, m (pendulum: needed to report Cr2).
    pub contact_patch_m: Option<f64>,
    /// Tyre, wheel and spindle inertia I_T, kg m² (drum coast-down).
    pub tyre_inertia_kg_m2: Option<f64>,
    /// Tyre rolling radius R_r, m (drum coast-down; drum-curvature correction).
    pub tyre_rolling_radius_m: Option<f64>,
    /// Time since the warm-up started when this run began, s (coast-down transient).
    pub t_since_warmup_s: Option<f64>,
    /// Direction of travel (vehicle coast-downs run both ways), free text up to 32 characters.
    pub direction: Option<String>,
    /// Who ran the test.
    pub operator: Option<String>,
    /// Anything else worth keeping with the run.
    pub notes: Option<String>,
    /// DAQ files: the signal channel (angle, speed, or mark times or counts), by name or
    /// `group/name`; overrides the rig's channel map.
    pub signal_channel: Option<String>,
    /// DAQ files: the signal channel's unit when the file gives none or a wrong one.
    pub signal_unit: Option<String>,
    /// DAQ files: the time channel, when the signal's own time base is not the one to use.
    pub time_channel: Option<String>,
    /// DAQ files: the time channel's unit (s, ms, us, ns) when the file gives none.
    pub time_unit: Option<String>,
    /// A mark log (a drum's encoder or trigger marks): marks per revolution. The trace is
    /// then the drum's speed from the intervals between marks (docs/formats.md).
    pub marks_per_rev: Option<u32>,
    /// `coastdowns`: the file is a session recording holding several coast-downs with
    /// powered phases between; each coast-down is stored as a trace of its own, linked to
    /// the whole recording's trace (docs/formats.md). `releases`: a pendulum session, cut into
    /// its releases.
    pub split: Option<String>,
    /// With `split`: answer the proposed runs and store nothing.
    pub dry_run: Option<bool>,
}

/// How a session recording is cut into runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SplitKind {
    /// Coast-downs between powered phases (a coast-down trace).
    Coastdowns,
    /// Pendulum releases between rests (a pendulum trace).
    Releases,
}

impl SplitKind {
    /// The trace kind it cuts.
    pub fn kind(self) -> TraceKind {
        match self {
            Self::Coastdowns => TraceKind::Coastdown,
            Self::Releases => TraceKind::Pendulum,
        }
    }
}

/// Validated metadata of a trace.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct TraceMeta {
    /// Trace kind.
    pub kind: TraceKind,
    /// The tyre tested.
    pub tyre_id: String,
    /// The rig used.
    pub rig_id: String,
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
}

/// The metadata field names, in the order the documentation lists them.
pub const FIELDS: &[&str] = &[
    "kind",
    "tyre_id",
    "rig_id",
    "load_n",
    "pressure_kpa",
    "ambient_c",
    "contact_patch_m",
    "tyre_inertia_kg_m2",
    "tyre_rolling_radius_m",
    "t_since_warmup_s",
    "direction",
    "operator",
    "notes",
    "signal_channel",
    "signal_unit",
    "time_channel",
    "time_unit",
    "marks_per_rev",
    "split",
    "dry_run",
];

fn number(field: &str, text: &str, issues: &mut Issues) -> Option<f64> {
    let text = text.trim();
    if text.is_empty() {
        return None;
    }
    match text.parse::<f64>() {
        Ok(value) if value.is_finite() => Some(value),
        _ => {
            issues.push(Issue::field(field, format!("'{text}' is not a number")));
            None
        }
    }
}

impl RawMeta {
    /// Reads metadata from name/value pairs (query parameters or form fields). Unknown names are
    /// refused, so a typo such as `load=` never silently drops a test condition.
    pub fn from_pairs<'a>(
        pairs: impl IntoIterator<Item = (&'a str, &'a str)>,
        issues: &mut Issues,
    ) -> Self {
        let mut meta = Self::default();
        let mut seen = std::collections::HashSet::new();
        for (name, value) in pairs {
            // A field given twice (`load_n=1&load_n=2`, two form fields) has no single
            // meaning: keeping either would silently drop the other.
            if FIELDS.contains(&name) && !seen.insert(name) {
                issues.push(Issue::field(
                    name,
                    format!("'{name}' is given more than once: give each metadata field once"),
                ));
                continue;
            }
            let text = || {
                let value = value.trim();
                (!value.is_empty()).then(|| value.to_owned())
            };
            match name {
                "kind" => meta.kind = text(),
                "tyre_id" => meta.tyre_id = text(),
                "rig_id" => meta.rig_id = text(),
                "direction" => meta.direction = text(),
                "operator" => meta.operator = text(),
                "notes" => meta.notes = text(),
                "signal_channel" => meta.signal_channel = text(),
                "signal_unit" => meta.signal_unit = text(),
                "time_channel" => meta.time_channel = text(),
                "time_unit" => meta.time_unit = text(),
                "split" => meta.split = text(),
                "dry_run" => {
                    meta.dry_run = text().and_then(|t| match t.as_str() {
                        "true" | "1" | "yes" | "on" => Some(true),
                        "false" | "0" | "no" | "off" => Some(false),
                        _ => {
                            issues.push(Issue::field(name, format!("'{t}' is not true or false")));
                            None
                        }
                    });
                }
                "marks_per_rev" => {
                    meta.marks_per_rev = text().and_then(|t| match t.parse::<u32>() {
                        Ok(n) if (1..=100_000).contains(&n) => Some(n),
                        _ => {
                            issues.push(Issue::field(
                                name,
                                format!("'{t}' is not a count of marks per revolution: give a whole number from 1 to 100000"),
                            ));
                            None
                        }
                    });
                }
                "load_n" => meta.load_n = number(name, value, issues),
                "pressure_kpa" => meta.pressure_kpa = number(name, value, issues),
                "ambient_c" => meta.ambient_c = number(name, value, issues),
                "contact_patch_m" => meta.contact_patch_m = number(name, value, issues),
                "tyre_inertia_kg_m2" => meta.tyre_inertia_kg_m2 = number(name, value, issues),
                "tyre_rolling_radius_m" => meta.tyre_rolling_radius_m = number(name, value, issues),
                "t_since_warmup_s" => meta.t_since_warmup_s = number(name, value, issues),
                other => issues.push(Issue::field(
                    other,
                    format!(
                        "unknown parameter '{other}': the trace metadata fields are {}",
                        FIELDS.join(", ")
                    ),
                )),
            }
        }
        meta
    }

    /// The channels the upload names (laid over the rig's channel map), checked.
    pub fn channel_choice(&self, issues: &mut Issues) -> ChannelMap {
        let spec = |channel: &Option<String>, unit: &Option<String>| {
            channel.as_ref().map(|channel| ChannelSpec {
                channel: channel.clone(),
                unit: unit.clone(),
                scale: None,
                offset: None,
            })
        };
        let map = ChannelMap {
            time: spec(&self.time_channel, &self.time_unit),
            signal: spec(&self.signal_channel, &self.signal_unit),
            marks_per_rev: self.marks_per_rev,
            aux: Vec::new(),
        };
        for (unit, channel, field, needs) in [
            (
                &self.signal_unit,
                &self.signal_channel,
                "signal_unit",
                "signal_channel",
            ),
            (
                &self.time_unit,
                &self.time_channel,
                "time_unit",
                "time_channel",
            ),
        ] {
            if unit.is_some() && channel.is_none() {
                issues.push(Issue::field(
                    field,
                    format!("{field} says the unit of {needs}: name the channel with {needs} too"),
                ));
            }
        }
        for issue in map.check("") {
            let field = issue
                .field
                .as_deref()
                .map(|f| match f {
                    ".signal.unit" => "signal_unit",
                    ".time.unit" => "time_unit",
                    ".marks_per_rev" => "marks_per_rev",
                    other => other.trim_start_matches('.'),
                })
                .map(str::to_owned);
            issues.push(Issue { field, ..issue });
        }
        map
    }

    /// The session split the upload asks for (`split=coastdowns` or `split=releases`), checked.
    pub fn split_choice(&self, issues: &mut Issues) -> Option<SplitKind> {
        match self.split.as_deref() {
            None => {
                if self.dry_run == Some(true) {
                    issues.push(Issue::field(
                        "dry_run",
                        "dry_run=true previews the split of a session recording: give split=coastdowns (or split=releases) with it",
                    ));
                }
                None
            }
            Some("coastdowns") => Some(SplitKind::Coastdowns),
            Some("releases") => Some(SplitKind::Releases),
            Some(other) => {
                issues.push(Issue::field(
                    "split",
                    format!("'{other}' is not a split: split=coastdowns cuts a coast-down session into its runs, split=releases a pendulum session into its releases"),
                ));
                None
            }
        }
    }

    /// Checks every field and returns the metadata, recording every problem in `issues`.
    pub fn validate(self, issues: &mut Issues) -> Option<TraceMeta> {
        let kind = match self.kind.as_deref() {
            None => {
                issues.push(Issue::field(
                    "kind",
                    "missing: say kind=pendulum or kind=coastdown",
                ));
                None
            }
            Some(text) => {
                let kind = TraceKind::parse(text);
                if kind.is_none() {
                    issues.push(Issue::field(
                        "kind",
                        format!("'{text}' is not a trace kind: use pendulum or coastdown"),
                    ));
                }
                kind
            }
        };
        let mut required_id = |field: &str, value: Option<String>| match value {
            None => {
                issues.push(Issue::field(
                    field,
                    format!("missing: name the registered {}", &field[..field.len() - 3]),
                ));
                None
            }
            Some(id) => {
                check_identifier(field, &id, issues);
                Some(id)
            }
        };
        let tyre_id = required_id("tyre_id", self.tyre_id);
        let rig_id = required_id("rig_id", self.rig_id);
        let mut within = |field: &str,
                          value: Option<f64>,
                          lo: f64,
                          hi: f64,
                          open_lo: bool,
                          what: &str| {
            if let Some(v) = value {
                let low_ok = if open_lo { v > lo } else { v >= lo };
                if !(v.is_finite() && low_ok && v <= hi) {
                    let bracket = if open_lo { "(" } else { "[" };
                    issues.push(Issue::field(
                        field,
                        format!("{v} is not a plausible {what}: expected a value in {bracket}{lo}, {hi}]"),
                    ));
                }
            }
            value
        };
        // 0 N is a truthful load: a run with the tyre lifted off the drum (its parasitic
        // losses alone).
        let load_n = within(
            "load_n",
            self.load_n,
            0.0,
            1.0e6,
            false,
            "load in N (0 for a lifted tyre)",
        );
        // No tyre runs below 20 kPa (0.2 bar); 8.5 is a pressure in bar, not kPa.
        let pressure_kpa = within(
            "pressure_kpa",
            self.pressure_kpa,
            20.0,
            2000.0,
            false,
            "pressure in kPa (1 bar = 100 kPa)",
        );
        let ambient_c = within(
            "ambient_c",
            self.ambient_c,
            -50.0,
            80.0,
            false,
            "ambient temperature in °C",
        );
        let contact_patch_m = within(
            "contact_patch_m",
            self.contact_patch_m,
            0.0,
            2.0,
            true,
            "contact-patch length in m",
        );
        let tyre_inertia_kg_m2 = within(
            "tyre_inertia_kg_m2",
            self.tyre_inertia_kg_m2,
            0.0,
            1.0e4,
            false,
            "tyre inertia in kg m² (0 or absent for a lifted tyre)",
        );
        let tyre_rolling_radius_m = within(
            "tyre_rolling_radius_m",
            self.tyre_rolling_radius_m,
            0.0,
            3.0,
            true,
            "tyre rolling radius in m",
        );
        let t_since_warmup_s = within(
            "t_since_warmup_s",
            self.t_since_warmup_s,
            0.0,
            1.0e7,
            false,
            "time since warm-up in s",
        );
        let direction = clean_text("direction", self.direction, 32, issues);
        let operator = clean_text("operator", self.operator, 100, issues);
        let notes = clean_text("notes", self.notes, 4000, issues);
        Some(TraceMeta {
            kind: kind?,
            tyre_id: tyre_id?,
            rig_id: rig_id?,
            load_n,
            pressure_kpa,
            ambient_c,
            contact_patch_m,
            tyre_inertia_kg_m2,
            tyre_rolling_radius_m,
            t_since_warmup_s,
            direction,
            operator,
            notes,
        })
    }
}
