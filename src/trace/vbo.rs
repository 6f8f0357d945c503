//! Racelogic VBO files (VBOX GPS loggers on vehicles): a text file of `[section]` blocks.
//!
//! ```text
//! File created on 14/12/2026 at 09:55:20
//! [header]
//! satellites
//! time
//! velocity kmh
//! [channel units]
//! -
//! HHMMSS.SS
//! km/h
//! [column names]
//! sats time velocity
//! [data]
//! 009 095520.20 081.512
//! ```
//!
//! The `[column names]` line names the space-separated cells of every `[data]` line. `time` is
//! UTC of day as `HHMMSS.SS`; rrlab reads it as seconds since the first sample, adding a day
//! when it passes midnight. A column's unit comes from `[channel units]` (same order as
//! `[header]`) when the file has it, else from the header line (`velocity kmh`), else from
//! Racelogic's fixed meaning of the standard channels (`velocity` is km/h).

use super::recording::{ChannelInfo, FormatError, Recording, TimeBase};

/// Racelogic's `time` cell: `HHMMSS.SS` of UTC.
pub const HHMMSS: &str = "HHMMSS";

/// Whether `bytes` read as a VBO file: a `[column names]` and a `[data]` section within the
/// first 64 KiB (a header with hundreds of channels still fits).
pub fn looks_like_vbo(bytes: &[u8]) -> bool {
    let head = &bytes[..bytes.len().min(64 * 1024)];
    let text = String::from_utf8_lossy(head).to_ascii_lowercase();
    text.contains("[column names]") && text.contains("[data]")
}

/// A parsed VBO file: every column, with `time` read as seconds.
#[derive(Debug)]
pub struct Vbo {
    channels: Vec<ChannelInfo>,
    columns: Vec<Vec<f64>>,
}

fn line_place(line: usize) -> String {
    format!("line {line}")
}

/// Seconds of day from Racelogic's `HHMMSS.SS`.
fn seconds_of_day(cell: &str) -> Option<f64> {
    let value: f64 = cell.parse().ok()?;
    if !(0.0..240_000.0).contains(&value) {
        return None;
    }
    let hours = (value / 10_000.0).floor();
    let minutes = ((value - hours * 10_000.0) / 100.0).floor();
    let seconds = value - hours * 10_000.0 - minutes * 100.0;
    (minutes < 60.0 && seconds < 60.0 + 1e-9).then_some(hours * 3600.0 + minutes * 60.0 + seconds)
}

/// The unit Racelogic gives a standard channel when the file does not say.
fn standard_unit(name: &str) -> &'static str {
    match name.to_ascii_lowercase().as_str() {
        "time" => HHMMSS,
        "velocity" | "speed" => "km/h",
        "heading" => "deg",
        "height" => "m",
        _ => "",
    }
}

/// Reads a VBO file. Every problem names its line.
pub fn open(bytes: &[u8]) -> Result<Vbo, FormatError> {
    let text = std::str::from_utf8(bytes).map_err(|err| {
        let line = bytes[..err.valid_up_to()]
            .iter()
            .filter(|&&b| b == b'\n')
            .count()
            + 1;
        FormatError::at(
            line_place(line),
            "the file is not UTF-8 text: a VBO file is text; export it from VBOX Tools unchanged",
        )
    })?;
    let mut section = String::new();
    let mut header_lines: Vec<String> = Vec::new();
    let mut units: Vec<String> = Vec::new();
    let mut names: Option<(usize, Vec<String>)> = None;
    let mut columns: Vec<Vec<f64>> = Vec::new();
    let mut time_col = None;
    let mut day_offset = 0.0;
    let mut last_time = f64::NEG_INFINITY;
    for (i, raw_line) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw_line.trim();
        if line.starts_with('[') && line.ends_with(']') {
            section = line[1..line.len() - 1].trim().to_ascii_lowercase();
            if section == "data" {
                let Some((_, names)) = &names else {
                    return Err(FormatError::at(
                        line_place(line_no),
                        "[data] comes before [column names]: the file is not a VBO export",
                    ));
                };
                columns = vec![Vec::new(); names.len()];
                time_col = names.iter().position(|n| n.eq_ignore_ascii_case("time"));
            }
            continue;
        }
        if line.is_empty() {
            continue;
        }
        match section.as_str() {
            "header" => header_lines.push(line.to_owned()),
            "channel units" => units.push(line.to_owned()),
            "column names" if names.is_none() => {
                names = Some((
                    line_no,
                    line.split_whitespace().map(str::to_owned).collect(),
                ));
            }
            "data" => {
                let width = columns.len();
                let mut cells = 0;
                for (c, cell) in line.split_whitespace().enumerate() {
                    cells += 1;
                    if c >= width {
                        continue;
                    }
                    let value = if Some(c) == time_col {
                        seconds_of_day(cell).map(|mut t| {
                            // A run that passes midnight UTC: the clock restarts at 0.
                            t += day_offset;
                            if t < last_time - 43_200.0 {
                                day_offset += 86_400.0;
                                t += 86_400.0;
                            }
                            last_time = t;
                            t
                        })
                    } else {
                        cell.parse::<f64>().ok().filter(|v| v.is_finite())
                    };
                    let Some(value) = value else {
                        let what = if Some(c) == time_col {
                            "a time of day as HHMMSS.SS"
                        } else {
                            "a number"
                        };
                        return Err(FormatError::at(
                            format!("line {line_no}, column {}", c + 1),
                            format!("'{cell}' is not {what}"),
                        ));
                    };
                    columns[c].push(value);
                }
                if cells != width {
                    return Err(FormatError::at(
                        line_place(line_no),
                        format!(
                            "{cells} cells where [column names] names {width}: every [data] line has one cell per column"
                        ),
                    ));
                }
            }
            _ => {}
        }
    }
    let Some((_, names)) = names else {
        return Err(FormatError::at(
            "line 1",
            "no [column names] section: a VBO file names its columns before [data]",
        ));
    };
    if columns.is_empty() && !names.is_empty() {
        return Err(FormatError::at(
            "end of file",
            "no [data] section: the file has column names but no samples",
        ));
    }
    let first_time = time_col.and_then(|c| columns[c].first().copied());
    if let (Some(c), Some(t0)) = (time_col, first_time) {
        columns[c].iter_mut().for_each(|t| *t -= t0);
    }
    // `[channel units]` lists one unit per `[header]` channel, and the header lists the
    // channels in column order; a header line may carry its unit after the name.
    let unit_of = |c: usize, name: &str| -> String {
        if let Some(unit) = units.get(c).filter(|_| units.len() == names.len()) {
            let unit = unit.trim();
            if !unit.is_empty() && unit != "-" {
                return if name.eq_ignore_ascii_case("time") {
                    HHMMSS.to_owned()
                } else {
                    unit.to_owned()
                };
            }
        }
        if let Some(header) = header_lines
            .get(c)
            .filter(|_| header_lines.len() == names.len())
            && let Some((_, unit)) = header.rsplit_once(' ')
            && !name.eq_ignore_ascii_case("time")
        {
            return unit.to_owned();
        }
        standard_unit(name).to_owned()
    };
    let channels = names
        .iter()
        .enumerate()
        .map(|(c, name)| ChannelInfo {
            name: name.clone(),
            group: "data".to_owned(),
            unit: unit_of(c, name),
            len: columns.get(c).map_or(0, Vec::len),
            time: match time_col {
                Some(t) if t == c => TimeBase::IsMaster,
                Some(t) => TimeBase::Master(t),
                None => TimeBase::None,
            },
        })
        .collect();
    Ok(Vbo { channels, columns })
}

impl Recording for Vbo {
    fn channels(&self) -> &[ChannelInfo] {
        &self.channels
    }

    fn read(&self, index: usize) -> Result<Vec<f64>, FormatError> {
        self.columns
            .get(index)
            .cloned()
            .ok_or_else(|| FormatError::at("channel index", "no such channel"))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const FILE: &str = "File created on 14/12/2026 at 23:59:59\r\n\r\n[header]\r\nsatellites\r\ntime\r\nvelocity kmh\r\n\r\n[column names]\r\nsats time velocity\r\n\r\n[data]\r\n009 235959.90 081.500\r\n009 235959.95 081.450\r\n009 000000.00 081.400\r\n";

    #[test]
    fn a_vbo_file_gives_seconds_from_the_first_sample_across_midnight_and_its_speed_in_kmh() {
        assert!(looks_like_vbo(FILE.as_bytes()));
        let vbo = open(FILE.as_bytes()).map_err(|e| e.to_string());
        let vbo = vbo.as_ref().map_err(String::as_str);
        let Ok(vbo) = vbo else {
            panic!("{vbo:?}");
        };
        let names: Vec<_> = vbo.channels().iter().map(|c| c.name.as_str()).collect();
        assert_eq!(names, ["sats", "time", "velocity"]);
        assert_eq!(vbo.channels()[2].unit, "kmh");
        assert_eq!(vbo.channels()[2].time, TimeBase::Master(1));
        let t = vbo.times(2).and_then(Result::ok).unwrap_or_default();
        assert_eq!(t.len(), 3);
        assert!(
            (t[1] - 0.05).abs() < 1e-6 && (t[2] - 0.10).abs() < 1e-6,
            "{t:?}"
        );
        assert_eq!(vbo.read(2).ok(), Some(vec![81.5, 81.45, 81.4]));
    }

    #[test]
    fn a_bad_cell_names_its_line_and_column() {
        let bad = FILE.replace("081.450", "08x.450");
        let err = open(bad.as_bytes()).err();
        assert_eq!(err.map(|e| e.place), Some("line 13, column 3".to_owned()));
        let short = FILE.replace("009 235959.95 081.450", "009 235959.95");
        let err = open(short.as_bytes()).err();
        assert_eq!(err.map(|e| e.place), Some("line 13".to_owned()));
    }
}
