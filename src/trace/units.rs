//! Column headers and their units: `t_s`, `time [s]`, `angle (deg)`, `speed_kmh`, `omega_rpm`.
//!
//! A header names a column and its unit. Everything is converted to SI at the edge (docs/quantities.md)
//! and the unit as written is kept, so a summary can say what the lab uploaded.

use std::f64::consts::PI;

/// The physical quantity a column measures.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Quantity {
    /// Time, SI unit s.
    Time,
    /// Rotation angle, SI unit rad.
    Angle,
    /// Linear speed, SI unit m/s.
    Speed,
    /// Angular speed, SI unit rad/s.
    AngularSpeed,
    /// A running count of marks (encoder or trigger pulses), unitless: a drum's speed once
    /// the marks per revolution are known.
    Count,
    /// A quantity rrlab accepts in a file but does not use (temperature, force, pressure, volts).
    Auxiliary,
}

impl Quantity {
    /// The SI unit symbol.
    pub fn si_symbol(self) -> &'static str {
        match self {
            Self::Time => "s",
            Self::Angle => "rad",
            Self::Speed => "m/s",
            Self::AngularSpeed => "rad/s",
            Self::Count | Self::Auxiliary => "",
        }
    }
}

/// A unit rrlab understands.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unit {
    /// Canonical symbol, e.g. `km/h`.
    pub symbol: &'static str,
    /// What it measures.
    pub quantity: Quantity,
    /// Multiply a value in this unit by this to get SI.
    pub to_si: f64,
    /// The cells are ISO 8601 times (`2026-12-01T10:30:00.125Z`), not numbers: read as seconds
    /// since the first sample's time.
    pub timestamp: bool,
}

const fn unit(symbol: &'static str, quantity: Quantity, to_si: f64) -> Unit {
    Unit {
        symbol,
        quantity,
        to_si,
        timestamp: false,
    }
}

/// A time column of ISO 8601 times.
const ISO_8601: Unit = Unit {
    symbol: "ISO 8601",
    quantity: Quantity::Time,
    to_si: 1.0,
    timestamp: true,
};

/// Every accepted spelling (lower case) and the unit it means. Suffix forms use `_` for `/`.
const SPELLINGS: &[(&str, Unit)] = &[
    ("s", unit("s", Quantity::Time, 1.0)),
    ("sec", unit("s", Quantity::Time, 1.0)),
    ("ms", unit("ms", Quantity::Time, 1e-3)),
    // DAQs log microseconds and nanoseconds (a counter since the recording started).
    ("us", unit("µs", Quantity::Time, 1e-6)),
    ("\u{b5}s", unit("µs", Quantity::Time, 1e-6)),
    ("\u{3bc}s", unit("µs", Quantity::Time, 1e-6)),
    ("ns", unit("ns", Quantity::Time, 1e-9)),
    ("iso8601", ISO_8601),
    ("iso 8601", ISO_8601),
    ("rad", unit("rad", Quantity::Angle, 1.0)),
    ("deg", unit("deg", Quantity::Angle, PI / 180.0)),
    ("°", unit("deg", Quantity::Angle, PI / 180.0)),
    ("m/s", unit("m/s", Quantity::Speed, 1.0)),
    ("m_s", unit("m/s", Quantity::Speed, 1.0)),
    ("mps", unit("m/s", Quantity::Speed, 1.0)),
    ("km/h", unit("km/h", Quantity::Speed, 1.0 / 3.6)),
    ("km_h", unit("km/h", Quantity::Speed, 1.0 / 3.6)),
    ("kmh", unit("km/h", Quantity::Speed, 1.0 / 3.6)),
    ("kph", unit("km/h", Quantity::Speed, 1.0 / 3.6)),
    ("mph", unit("mph", Quantity::Speed, 0.447_04)),
    ("rad/s", unit("rad/s", Quantity::AngularSpeed, 1.0)),
    ("rad_s", unit("rad/s", Quantity::AngularSpeed, 1.0)),
    ("rpm", unit("rpm", Quantity::AngularSpeed, 2.0 * PI / 60.0)),
    (
        "1/min",
        unit("rpm", Quantity::AngularSpeed, 2.0 * PI / 60.0),
    ),
    ("marks", unit("marks", Quantity::Count, 1.0)),
    ("count", unit("marks", Quantity::Count, 1.0)),
    ("counts", unit("marks", Quantity::Count, 1.0)),
    ("pulses", unit("marks", Quantity::Count, 1.0)),
    ("c", unit("°C", Quantity::Auxiliary, 1.0)),
    ("°c", unit("°C", Quantity::Auxiliary, 1.0)),
    ("degc", unit("°C", Quantity::Auxiliary, 1.0)),
    ("n", unit("N", Quantity::Auxiliary, 1.0)),
    ("kn", unit("kN", Quantity::Auxiliary, 1.0)),
    ("kpa", unit("kPa", Quantity::Auxiliary, 1.0)),
    ("v", unit("V", Quantity::Auxiliary, 1.0)),
];

/// The units a header may use, for error messages.
pub const ACCEPTED_UNITS: &str = "time s, ms, µs (us) or ns, or ISO 8601 times (iso8601, in CSV); angle rad or deg; speed m/s, km/h or mph; \
     drum angular speed rad/s or rpm; mark counts marks (count, pulses) with marks_per_rev; ignored extras °C, N, kN, kPa, V";

/// A column header split into its name and unit.
#[derive(Debug, Clone, PartialEq)]
pub struct ColumnHeader {
    /// The header exactly as written (trimmed).
    pub header: String,
    /// The unit it names.
    pub unit: Unit,
}

/// The unit a bare symbol names (`km/h`, `us`, `deg`), as a DAQ file's channel unit is written.
pub fn parse_unit(symbol: &str) -> Option<Unit> {
    lookup(symbol)
}

fn lookup(spelling: &str) -> Option<Unit> {
    let spelling = spelling.trim().to_lowercase();
    SPELLINGS
        .iter()
        .find(|(s, _)| *s == spelling)
        .map(|(_, unit)| *unit)
}

/// Reads the unit out of a header: `name [unit]`, `name (unit)`, or `name_unit`.
///
/// Returns a sentence saying what to write instead when the header has no known unit.
pub fn parse_header(header: &str) -> Result<ColumnHeader, String> {
    let header = header.trim();
    let bracketed = header.rfind(['[', '(']).and_then(|open| {
        let close = if header[open..].starts_with('[') {
            ']'
        } else {
            ')'
        };
        header[open + 1..]
            .find(close)
            .map(|len| &header[open + 1..open + 1 + len])
    });
    let found = match bracketed {
        Some(inner) => lookup(inner).ok_or_else(|| {
            format!("unknown unit '{inner}' in header '{header}': accepted are {ACCEPTED_UNITS}")
        })?,
        None => {
            let lower = header.to_lowercase();
            // Longest suffix first, so `speed_km_h` is km/h and not a bare `h`.
            let mut best: Option<(usize, Unit)> = None;
            for (spelling, unit) in SPELLINGS {
                if spelling.contains('/') {
                    continue;
                }
                let suffix_len = spelling.len() + 1;
                let matches = lower.len() > suffix_len
                    && lower.ends_with(spelling)
                    && lower.as_bytes()[lower.len() - suffix_len] == b'_';
                if matches && best.is_none_or(|(len, _)| spelling.len() > len) {
                    best = Some((spelling.len(), *unit));
                }
            }
            match best {
                Some((_, unit)) => unit,
                None => {
                    return Err(format!(
                        "header '{header}' names no unit: write it as name_unit or name [unit], e.g. t_s, angle_rad, speed [km/h] (accepted: {ACCEPTED_UNITS})"
                    ));
                }
            }
        }
    };
    Ok(ColumnHeader {
        header: header.to_owned(),
        unit: found,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quantity(header: &str) -> Option<(Quantity, &'static str)> {
        parse_header(header)
            .ok()
            .map(|h| (h.unit.quantity, h.unit.symbol))
    }

    #[test]
    fn headers_in_every_written_form_name_their_unit() {
        assert_eq!(quantity("t_s"), Some((Quantity::Time, "s")));
        assert_eq!(quantity("time [s]"), Some((Quantity::Time, "s")));
        assert_eq!(quantity("Time (ms)"), Some((Quantity::Time, "ms")));
        assert_eq!(quantity("t_us"), Some((Quantity::Time, "µs")));
        assert_eq!(quantity("time [µs]"), Some((Quantity::Time, "µs")));
        assert_eq!(quantity("time [\u{3bc}s]"), Some((Quantity::Time, "µs")));
        assert_eq!(quantity("t_ns"), Some((Quantity::Time, "ns")));
        assert_eq!(
            quantity("time [ISO 8601]"),
            Some((Quantity::Time, "ISO 8601"))
        );
        assert_eq!(
            quantity("timestamp_iso8601"),
            Some((Quantity::Time, "ISO 8601"))
        );
        assert_eq!(quantity("angle [deg]"), Some((Quantity::Angle, "deg")));
        assert_eq!(quantity("angle_rad"), Some((Quantity::Angle, "rad")));
        assert_eq!(quantity("speed_kmh"), Some((Quantity::Speed, "km/h")));
        assert_eq!(quantity("speed_km_h"), Some((Quantity::Speed, "km/h")));
        assert_eq!(quantity("v_m_s"), Some((Quantity::Speed, "m/s")));
        assert_eq!(quantity("speed [km/h]"), Some((Quantity::Speed, "km/h")));
        assert_eq!(
            quantity("drum [rpm]"),
            Some((Quantity::AngularSpeed, "rpm"))
        );
        assert_eq!(
            quantity("omega_rad_s"),
            Some((Quantity::AngularSpeed, "rad/s"))
        );
    }

    #[test]
    fn headers_without_a_known_unit_say_what_to_write() {
        let err = parse_header("angle").err().unwrap_or_default();
        assert!(err.contains("names no unit"), "{err}");
        let err = parse_header("angle [furlong]").err().unwrap_or_default();
        assert!(err.contains("unknown unit 'furlong'"), "{err}");
    }
}
