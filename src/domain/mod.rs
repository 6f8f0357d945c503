//! The register: tyres and rigs as the lab describes them (docs/quantities.md), parsed once at the
//! edge into values that are physically plausible.
//!
//! `New*` types are what a client sends; their `validate` turns them into the stored type or
//! into every [`Issue`] found. Nothing downstream re-checks them.

pub mod fit;

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::issue::{Issue, Issues};

pub use crate::estimate::standards::TyreClass;

/// A tyre as registered by the lab.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Tyre {
    /// The lab's identifier for the tyre (e.g. a serial number).
    pub tyre_id: String,
    /// Size designation, e.g. `315/80R22.5 156/150L`.
    pub designation: Option<String>,
    /// Tyre class.
    pub class: TyreClass,
    /// Load index (single fitment), used to pick standard constants for C3 tyres.
    pub load_index: Option<u16>,
    /// Maker.
    pub manufacturer: Option<String>,
    /// Model or pattern name.
    pub model: Option<String>,
    /// When it was registered (UTC, RFC 3339).
    pub created_at: crate::timestamp::Timestamp,
    /// The token name that created it (audit trail).
    pub created_by: Option<String>,
}

/// A tyre as a client registers it.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewTyre {
    /// The lab's identifier: 1–64 characters of letters, digits, `.`, `_`, `-`.
    pub tyre_id: String,
    /// Size designation, e.g. `315/80R22.5 156/150L`.
    #[serde(default)]
    pub designation: Option<String>,
    /// Tyre class: `C1`, `C2`, `C3`, or `other` (outside the regulation: no label class).
    pub class: String,
    /// Load index (1–279).
    #[serde(default)]
    pub load_index: Option<i64>,
    /// Maker.
    #[serde(default)]
    pub manufacturer: Option<String>,
    /// Model or pattern name.
    #[serde(default)]
    pub model: Option<String>,
}

/// A validated tyre, ready to store.
#[derive(Debug, Clone)]
pub struct ValidTyre {
    /// See [`Tyre::tyre_id`].
    pub tyre_id: String,
    /// See [`Tyre::designation`].
    pub designation: Option<String>,
    /// See [`Tyre::class`].
    pub class: TyreClass,
    /// See [`Tyre::load_index`].
    pub load_index: Option<u16>,
    /// See [`Tyre::manufacturer`].
    pub manufacturer: Option<String>,
    /// See [`Tyre::model`].
    pub model: Option<String>,
}

/// Checks an identifier chosen by the lab (tyre or rig): short, printable, safe in a URL path.
pub fn check_identifier(field: &str, value: &str, issues: &mut Issues) {
    let ok_chars = value
        .chars()
        .all(|c| c.is_ascii_alphanumeric() || matches!(c, '.' | '_' | '-'));
    if value.is_empty() || value.len() > 64 || !ok_chars {
        issues.push(Issue::field(
            field,
            format!(
                "'{value}' is not a usable identifier: use 1–64 characters of letters, digits, '.', '_' or '-'"
            ),
        ));
    }
}

/// Trims optional free text, turns empty into `None`, and bounds its length.
pub fn clean_text(
    field: &str,
    value: Option<String>,
    max: usize,
    issues: &mut Issues,
) -> Option<String> {
    let value = value?.trim().to_owned();
    if value.is_empty() {
        return None;
    }
    if value.chars().count() > max {
        issues.push(Issue::field(
            field,
            format!("is longer than {max} characters"),
        ));
    }
    Some(value)
}

impl NewTyre {
    /// Validates every field and returns the tyre to store, or every problem found.
    pub fn validate(self) -> Result<ValidTyre, Vec<Issue>> {
        let mut issues = Issues::new();
        check_identifier("tyre_id", &self.tyre_id, &mut issues);
        let class = TyreClass::parse(self.class.trim());
        if class.is_none() {
            issues.push(Issue::field(
                "class",
                format!("'{}' is not a tyre class: use C1, C2, C3, or other (bicycle, motorcycle, aircraft, …: no EU label class)", self.class),
            ));
        }
        let load_index = match self.load_index {
            None => None,
            Some(li @ 1..=279) => u16::try_from(li).ok(),
            Some(li) => {
                issues.push(Issue::field(
                    "load_index",
                    format!("{li} is not a load index: it lies between 1 and 279"),
                ));
                None
            }
        };
        let designation = clean_text("designation", self.designation, 64, &mut issues);
        let manufacturer = clean_text("manufacturer", self.manufacturer, 100, &mut issues);
        let model = clean_text("model", self.model, 100, &mut issues);
        match class {
            Some(class) => issues.finish(ValidTyre {
                tyre_id: self.tyre_id,
                designation,
                class,
                load_index,
                manufacturer,
                model,
            }),
            None => Err(issues.into_vec()),
        }
    }
}

/// Calibration values of a test machine (docs/quantities.md), tagged by `kind`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(tag = "kind", rename_all = "lowercase")]
pub enum RigCalibration {
    /// A rolling pendulum.
    Pendulum {
        /// Total rolling mass M, kg.
        mass_kg: f64,
        /// Distance e of the centre of gravity below the axle, m (less than the rolling radius).
        cg_offset_m: f64,
        /// Moment of inertia about the centre of gravity J_cm, kg m².
        inertia_cm_kg_m2: f64,
        /// Effective rolling radius r_e, m: the axle travels r_e per radian.
        rolling_radius_m: f64,
        /// Number of test tyres carrying the load.
        test_tyres: u32,
        /// Standard uncertainties of the calibration values (type B), for the fits'
        /// uncertainty budgets (docs/statistics.md).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        uncertainties: Option<PendulumUncertainties>,
    },
    /// A drum machine for ISO 28580 coast-downs.
    Drum {
        /// Drum radius R, m.
        drum_radius_m: f64,
        /// Drum moment of inertia I_D, kg m².
        drum_inertia_kg_m2: f64,
        /// Standard uncertainties of the drum's values and of how this machine measures a
        /// run's tyre inertia, rolling radius and load (type B), for the fits' uncertainty
        /// budgets (docs/statistics.md).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        uncertainties: Option<DrumUncertainties>,
    },
    /// A whole vehicle coasting down on a road or track.
    Vehicle {
        /// Test mass M, kg.
        mass_kg: f64,
        /// Equivalent mass of the rotating parts m_r, kg; omitted means 3 % of the test mass.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        rotating_mass_kg: Option<f64>,
    },
}

/// Standard uncertainties (one standard deviation, type B) of a pendulum's calibration
/// values, in their units; an absent one is taken as exact.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct PendulumUncertainties {
    /// u(M), kg.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub mass_kg: Option<f64>,
    /// u(e), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cg_offset_m: Option<f64>,
    /// u(J_cm), kg m².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inertia_cm_kg_m2: Option<f64>,
    /// u(r_e), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rolling_radius_m: Option<f64>,
}

/// Checks `(field, uncertainty, value)` rows: an uncertainty is non-negative and below half
/// the value (or the bound) it belongs to; a larger one is a unit or a typing mistake.
fn check_uncertainties(rows: &[(&str, Option<f64>, f64)], issues: &mut Issues) {
    for &(field, value, of) in rows {
        if let Some(v) = value
            && !(v.is_finite() && v >= 0.0 && v < 0.5 * of.abs())
        {
            issues.push(Issue::field(
                field,
                format!(
                    "{v} is not a standard uncertainty of {of}: give a non-negative value below half the value itself"
                ),
            ));
        }
    }
}

/// Standard uncertainties (one standard deviation, type B) of a drum machine, in their units;
/// an absent one is taken as exact. The tyre's inertia, rolling radius and load are measured
/// per run, by this machine's own means (a swing test, a tape, the load cell), so their
/// uncertainties are the machine's and one error is shared by every run (fully correlated).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct DrumUncertainties {
    /// u(R), m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drum_radius_m: Option<f64>,
    /// u(I_D), kg m².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub drum_inertia_kg_m2: Option<f64>,
    /// u(I_T) of a run's tyre, wheel and spindle inertia, kg m².
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tyre_inertia_kg_m2: Option<f64>,
    /// u(R_r) of a run's tyre rolling radius, m.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub tyre_rolling_radius_m: Option<f64>,
    /// u(Z) of the load cell, N.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub load_n: Option<f64>,
}

/// The kind of a rig, as stored.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum RigKind {
    /// Rolling pendulum.
    Pendulum,
    /// Drum machine.
    Drum,
    /// Whole vehicle.
    Vehicle,
}

impl RigKind {
    /// The stored name.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pendulum => "pendulum",
            Self::Drum => "drum",
            Self::Vehicle => "vehicle",
        }
    }

    /// Parses the stored name.
    pub fn parse(text: &str) -> Option<Self> {
        match text {
            "pendulum" => Some(Self::Pendulum),
            "drum" => Some(Self::Drum),
            "vehicle" => Some(Self::Vehicle),
            _ => None,
        }
    }
}

impl RigCalibration {
    /// The kind of rig these values describe.
    pub fn kind(&self) -> RigKind {
        match self {
            Self::Pendulum { .. } => RigKind::Pendulum,
            Self::Drum { .. } => RigKind::Drum,
            Self::Vehicle { .. } => RigKind::Vehicle,
        }
    }

    fn check(&self, issues: &mut Issues) {
        // Plausibility ranges, not only signs: a value outside them is a unit mistake (grams
        // for kilograms, millimetres for metres, a diameter for a radius) far more often
        // than a real rig, and a wrong rig value biases every fit made on it.
        let mut positive = |field: &str, value: f64, what: &str, range: (f64, f64)| {
            let (lo, hi) = range;
            if !(value.is_finite() && value > 0.0) {
                issues.push(Issue::field(
                    field,
                    format!("{what} must be a positive, finite number (got {value})"),
                ));
            } else if !(lo..=hi).contains(&value) {
                issues.push(Issue::field(
                    field,
                    format!(
                        "{value} is not a plausible value for {what}: expected {lo} to {hi}; check the unit"
                    ),
                ));
            }
        };
        match *self {
            Self::Pendulum {
                mass_kg,
                cg_offset_m,
                inertia_cm_kg_m2,
                rolling_radius_m,
                test_tyres,
                uncertainties,
            } => {
                positive("mass_kg", mass_kg, "the rolling mass in kg", (1.0, 1.0e5));
                positive(
                    "cg_offset_m",
                    cg_offset_m,
                    "the c.g. offset below the axle in m",
                    (1.0e-3, 3.0),
                );
                positive(
                    "inertia_cm_kg_m2",
                    inertia_cm_kg_m2,
                    "the inertia about the c.g. in kg m²",
                    (1.0e-4, 1.0e6),
                );
                positive(
                    "rolling_radius_m",
                    rolling_radius_m,
                    "the rolling radius in m",
                    (0.05, 3.0),
                );
                if let Some(u) = uncertainties {
                    let rows = [
                        ("uncertainties.mass_kg", u.mass_kg, mass_kg),
                        ("uncertainties.cg_offset_m", u.cg_offset_m, cg_offset_m),
                        (
                            "uncertainties.inertia_cm_kg_m2",
                            u.inertia_cm_kg_m2,
                            inertia_cm_kg_m2,
                        ),
                        (
                            "uncertainties.rolling_radius_m",
                            u.rolling_radius_m,
                            rolling_radius_m,
                        ),
                    ];
                    check_uncertainties(&rows, issues);
                }
                if cg_offset_m.is_finite()
                    && rolling_radius_m.is_finite()
                    && cg_offset_m >= rolling_radius_m
                {
                    issues.push(Issue::field(
                        "cg_offset_m",
                        format!(
                            "the c.g. offset ({cg_offset_m} m) must be below the rolling radius ({rolling_radius_m} m): with the c.g. at or beyond the floor the pendulum cannot rock"
                        ),
                    ));
                }
                if !(1..=8).contains(&test_tyres) {
                    issues.push(Issue::field(
                        "test_tyres",
                        format!(
                            "{test_tyres} test tyres: a pendulum carries its load on 1 to 8 tyres"
                        ),
                    ));
                }
            }
            Self::Drum {
                drum_radius_m,
                drum_inertia_kg_m2,
                uncertainties,
            } => {
                positive(
                    "drum_radius_m",
                    drum_radius_m,
                    "the drum radius in m",
                    (0.1, 5.0),
                );
                positive(
                    "drum_inertia_kg_m2",
                    drum_inertia_kg_m2,
                    "the drum inertia in kg m²",
                    (1.0e-3, 1.0e6),
                );
                if let Some(u) = uncertainties {
                    check_uncertainties(
                        &[
                            (
                                "uncertainties.drum_radius_m",
                                u.drum_radius_m,
                                drum_radius_m,
                            ),
                            (
                                "uncertainties.drum_inertia_kg_m2",
                                u.drum_inertia_kg_m2,
                                drum_inertia_kg_m2,
                            ),
                        ],
                        issues,
                    );
                    // The run's own values are not on the rig: bounded by what a tyre can be.
                    check_uncertainties(
                        &[
                            (
                                "uncertainties.tyre_inertia_kg_m2",
                                u.tyre_inertia_kg_m2,
                                1.0e3,
                            ),
                            (
                                "uncertainties.tyre_rolling_radius_m",
                                u.tyre_rolling_radius_m,
                                1.0,
                            ),
                            ("uncertainties.load_n", u.load_n, 1.0e5),
                        ],
                        issues,
                    );
                }
            }
            Self::Vehicle {
                mass_kg,
                rotating_mass_kg,
            } => {
                positive("mass_kg", mass_kg, "the test mass in kg", (1.0, 1.0e5));
                if let Some(m_r) = rotating_mass_kg {
                    positive(
                        "rotating_mass_kg",
                        m_r,
                        "the equivalent rotating mass in kg",
                        (1.0e-3, 1.0e5),
                    );
                    if m_r.is_finite() && mass_kg.is_finite() && m_r >= mass_kg {
                        issues.push(Issue::field(
                            "rotating_mass_kg",
                            "the equivalent rotating mass must be smaller than the test mass",
                        ));
                    }
                }
            }
        }
    }

    /// Equivalent rotating mass of a vehicle: the given value, or the conventional 3 % of M.
    pub fn vehicle_rotating_mass_kg(mass_kg: f64, rotating_mass_kg: Option<f64>) -> f64 {
        rotating_mass_kg.unwrap_or(0.03 * mass_kg)
    }
}

/// A rig as registered.
#[derive(Debug, Clone, Serialize, ToSchema)]
pub struct Rig {
    /// The lab's identifier for the machine.
    pub rig_id: String,
    /// A human name, e.g. "Pendulum hall B".
    pub name: Option<String>,
    /// The calibration values, with `kind`.
    #[serde(flatten)]
    pub calibration: RigCalibration,
    /// When it was registered (UTC, RFC 3339).
    pub created_at: crate::timestamp::Timestamp,
    /// The token name that created it (audit trail).
    pub created_by: Option<String>,
}

/// A rig as a client registers it: `rig_id`, optional `name`, `kind` and that kind's values.
#[derive(Debug, Clone, Deserialize, ToSchema)]
pub struct NewRig {
    /// The lab's identifier: 1–64 characters of letters, digits, `.`, `_`, `-`.
    pub rig_id: String,
    /// A human name.
    #[serde(default)]
    pub name: Option<String>,
    /// The calibration values, with `kind`.
    #[serde(flatten)]
    pub calibration: RigCalibration,
}

/// A validated rig, ready to store.
#[derive(Debug, Clone)]
pub struct ValidRig {
    /// See [`Rig::rig_id`].
    pub rig_id: String,
    /// See [`Rig::name`].
    pub name: Option<String>,
    /// See [`Rig::calibration`].
    pub calibration: RigCalibration,
}

impl NewRig {
    /// Validates every value physically and returns the rig to store, or every problem found.
    pub fn validate(self) -> Result<ValidRig, Vec<Issue>> {
        let mut issues = Issues::new();
        check_identifier("rig_id", &self.rig_id, &mut issues);
        let name = clean_text("name", self.name, 100, &mut issues);
        self.calibration.check(&mut issues);
        issues.finish(ValidRig {
            rig_id: self.rig_id,
            name,
            calibration: self.calibration,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pendulum(cg_offset_m: f64) -> NewRig {
        NewRig {
            rig_id: "pend-1".into(),
            name: None,
            calibration: RigCalibration::Pendulum {
                mass_kg: 8000.0,
                cg_offset_m,
                inertia_cm_kg_m2: 800.0,
                rolling_radius_m: 0.52,
                test_tyres: 2,
                uncertainties: None,
            },
        }
    }

    #[test]
    fn pendulum_cg_must_lie_inside_the_rolling_radius() {
        assert!(pendulum(0.25).validate().is_ok());
        let issues = pendulum(0.6).validate().err().unwrap_or_default();
        assert_eq!(issues.len(), 1);
        assert_eq!(issues[0].field.as_deref(), Some("cg_offset_m"));
    }

    #[test]
    fn tyre_class_and_identifier_are_checked_together() {
        let tyre = NewTyre {
            tyre_id: "bad id/with slash".into(),
            designation: None,
            class: "C9".into(),
            load_index: Some(400),
            manufacturer: None,
            model: None,
        };
        let issues = tyre.validate().err().unwrap_or_default();
        let fields: Vec<_> = issues.iter().filter_map(|i| i.field.as_deref()).collect();
        assert_eq!(fields, ["tyre_id", "class", "load_index"]);
    }
}

/// The method a result was measured with.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum ResultMethod {
    /// Rolling pendulum.
    Pendulum,
    /// Drum coast-down (ISO 28580).
    DrumCoastdown,
    /// Vehicle coast-down.
    VehicleCoastdown,
    /// Anything else (say which in `notes`).
    Other,
}

impl ResultMethod {
    /// The stored name (the same names as the fit models).
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Pendulum => "pendulum",
            Self::DrumCoastdown => "drum_coastdown",
            Self::VehicleCoastdown => "vehicle_coastdown",
            Self::Other => "other",
        }
    }
}

/// A result measured elsewhere, as a pipeline posts it.
#[derive(Debug, Clone, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct NewResult {
    /// The tyre (must be registered).
    pub tyre_id: String,
    /// How it was measured.
    pub method: ResultMethod,
    /// The steady-state rolling-resistance coefficient (dimensionless, e.g. 0.0053).
    pub cr: f64,
    /// Its standard uncertainty (dimensionless, > 0).
    pub cr_std_error: f64,
    /// Load, N.
    #[serde(default)]
    pub load_n: Option<f64>,
    /// Inflation pressure, kPa.
    #[serde(default)]
    pub pressure_kpa: Option<f64>,
    /// Ambient temperature, °C.
    #[serde(default)]
    pub ambient_c: Option<f64>,
    /// Test speed, km/h.
    #[serde(default)]
    pub speed_kmh: Option<f64>,
    /// The system that measured it (e.g. "drum machine 2, ISO 28580 software 4.1").
    pub source_system: String,
    /// A stored trace of the same run, if there is one (same tyre).
    #[serde(default)]
    pub trace_id: Option<i64>,
    /// When it was measured (RFC 3339, e.g. `2026-12-01T10:30:00Z`); now if absent.
    #[serde(default)]
    pub measured_at: Option<String>,
    /// Free notes.
    #[serde(default)]
    pub notes: Option<String>,
}

/// A validated external result, ready to store.
#[derive(Debug, Clone)]
pub struct ValidResult {
    /// The posted result with every field checked; text trimmed.
    pub result: NewResult,
}

impl NewResult {
    /// Validates every field and returns the result to store, or every problem found.
    pub fn validate(mut self) -> Result<ValidResult, Vec<Issue>> {
        let mut issues = Issues::new();
        check_identifier("tyre_id", &self.tyre_id, &mut issues);
        if !(self.cr.is_finite() && self.cr > 0.0 && self.cr < 0.1) {
            issues.push(Issue::field(
                "cr",
                format!("{} is not a plausible rolling-resistance coefficient: give it dimensionless (0.0053, not 5.3 N/kN)", self.cr),
            ));
        }
        if !(self.cr_std_error.is_finite() && self.cr_std_error > 0.0 && self.cr_std_error < 0.1) {
            issues.push(Issue::field(
                "cr_std_error",
                "give the standard uncertainty of cr, dimensionless and positive: results without an uncertainty cannot be weighed against others",
            ));
        }
        for (field, value, lo, hi) in [
            ("load_n", self.load_n, 0.0, 1.0e6),
            // No tyre runs below 20 kPa (0.2 bar): a smaller number is a pressure in bar.
            ("pressure_kpa", self.pressure_kpa, 20.0, 2000.0),
            ("speed_kmh", self.speed_kmh, 0.0, 400.0),
        ] {
            if value.is_some_and(|v| !(v.is_finite() && v > lo && v <= hi)) {
                issues.push(Issue::field(
                    field,
                    format!("is not a plausible value: expected a value in ({lo}, {hi}]"),
                ));
            }
        }
        if self
            .ambient_c
            .is_some_and(|t| !(t.is_finite() && (-50.0..=80.0).contains(&t)))
        {
            issues.push(Issue::field(
                "ambient_c",
                "is not a plausible ambient temperature: expected −50 to 80 °C",
            ));
        }
        match clean_text(
            "source_system",
            Some(self.source_system.clone()),
            200,
            &mut issues,
        ) {
            Some(source) => self.source_system = source,
            None => issues.push(Issue::field(
                "source_system",
                "name the system that measured this result",
            )),
        }
        if let Some(at) = self.measured_at.take() {
            match crate::timestamp::Timestamp::parse(&at) {
                Some(time) => self.measured_at = Some(time.to_string()),
                None => issues.push(Issue::field(
                    "measured_at",
                    format!(
                        "'{at}' is not a time: write e.g. 2026-12-01T10:30:00Z or 2026-12-01 (UTC unless an offset is given)"
                    ),
                )),
            }
        }
        self.notes = clean_text("notes", self.notes, 4000, &mut issues);
        issues.finish(ValidResult { result: self })
    }
}
