//! CSV traces as labs write them (docs/api.md): a header row naming columns with units,
//! optional `#` comment lines, a UTF-8 BOM, CRLF or LF line ends, comma, semicolon or tab
//! separators, and decimal comma when the separator is a semicolon or tab.
//!
//! The `csv` crate does the record splitting (quoting, line ends, comments, BOM); this module
//! picks the separator, reads the units from the header, parses numbers (decimal comma
//! included) and names the line and column of every problem.

use ::csv::{ByteRecord, ReaderBuilder};

use super::units::parse_header;
use super::{ColumnChoice, MAX_ISSUES, ParsedColumns, SampleLocator, TraceKind};
use crate::issue::Issue;

/// The separator of the file, read from its header line: semicolon if it has one, else tab,
/// else comma. A semicolon file may use decimal commas; a comma file cannot.
fn sniff_delimiter(bytes: &[u8]) -> u8 {
    let header = bytes
        .split(|b| *b == b'\n')
        .map(|line| line.strip_prefix(b"\xEF\xBB\xBF").unwrap_or(line))
        .find(|line| {
            let trimmed = line.trim_ascii();
            !trimmed.is_empty() && !trimmed.starts_with(b"#")
        })
        .unwrap_or_default();
    if header.contains(&b';') {
        b';'
    } else if header.contains(&b'\t') {
        b'\t'
    } else {
        b','
    }
}

/// Parses one numeric cell (already trimmed); with `decimal_comma` a `,` is the decimal mark.
fn parse_number(cell: &[u8], decimal_comma: bool) -> Result<f64, String> {
    let shown = || String::from_utf8_lossy(cell).into_owned();
    if cell.is_empty() {
        return Err(
            "the cell is empty: every sample needs a value; remove the row or fill in the measurement".into(),
        );
    }
    let mut buffer = [0u8; 64];
    let text: &[u8] = if decimal_comma && cell.contains(&b',') && cell.len() <= buffer.len() {
        let replaced = &mut buffer[..cell.len()];
        replaced.copy_from_slice(cell);
        replaced
            .iter_mut()
            .filter(|b| **b == b',')
            .for_each(|b| *b = b'.');
        replaced
    } else {
        cell
    };
    // Float parsers accept "inf" and "NaN"; a lab value never is one.
    let starts_like_number = text
        .first()
        .is_some_and(|b| b.is_ascii_digit() || matches!(b, b'-' | b'+' | b'.'));
    match fast_float2::parse::<f64, _>(text) {
        Ok(value) if value.is_finite() && starts_like_number => Ok(value),
        Ok(_) => Err(format!(
            "'{}' is not a finite number: fix or remove the row; rrlab never fills gaps",
            shown()
        )),
        Err(_) if !decimal_comma && text.contains(&b',') => Err(format!(
            "'{}' is not a number: decimal commas need semicolon-separated columns",
            shown()
        )),
        Err(_) => Err(format!("'{}' is not a number", shown())),
    }
}

/// Parses one ISO 8601 time cell: `2026-12-01T10:30:00.125Z`, with an offset (`+01:00`) or
/// without one (read as UTC: only the differences between the samples are used), `T` or a
/// space between date and time, to the nanosecond.
fn parse_time(cell: &[u8]) -> Result<jiff::Timestamp, String> {
    let text = std::str::from_utf8(cell).map_err(|_| "the cell is not UTF-8 text".to_owned())?;
    if let Ok(at) = text.parse::<jiff::Timestamp>() {
        return Ok(at);
    }
    text.parse::<jiff::civil::DateTime>()
        .ok()
        .and_then(|civil| civil.to_zoned(jiff::tz::TimeZone::UTC).ok())
        .map(|zoned| zoned.timestamp())
        .ok_or_else(|| {
            format!(
                "'{text}' is not an ISO 8601 time: write e.g. 2026-12-01T10:30:00.125Z (the column's header says iso8601)"
            )
        })
}

fn line_of(record: &ByteRecord) -> u64 {
    record.position().map_or(0, |p| p.line())
}

/// Parses a CSV trace of `kind` into its used columns, or every problem found (at most
/// [`MAX_ISSUES`]), each naming its line and column.
pub fn parse(bytes: &[u8], kind: TraceKind) -> Result<(ParsedColumns, SampleLocator), Vec<Issue>> {
    parse_with(bytes, kind, false)
}

/// [`parse`], or with `marks` a mark log: one time column and an optional mark-count column
/// ([`ColumnChoice::choose_marks`]); the caller turns the marks into speed.
pub fn parse_with(
    bytes: &[u8],
    kind: TraceKind,
    marks: bool,
) -> Result<(ParsedColumns, SampleLocator), Vec<Issue>> {
    let delimiter = sniff_delimiter(bytes);
    let decimal_comma = delimiter != b',';
    let mut reader = ReaderBuilder::new()
        .delimiter(delimiter)
        .comment(Some(b'#'))
        .has_headers(false)
        .flexible(true)
        .from_reader(bytes);
    let mut record = ByteRecord::new();

    let header_read = reader.read_byte_record(&mut record);
    match header_read {
        Ok(true) => {}
        Ok(false) => {
            return Err(vec![Issue::at(
                1,
                None,
                "the file is empty: send a header row naming the columns with units (e.g. t_s,angle_rad) and then one row per sample",
            )]);
        }
        Err(err) => return Err(vec![csv_error(&err)]),
    }
    let header_line = line_of(&record);
    let mut issues = Vec::new();
    let mut headers = Vec::with_capacity(record.len());
    for (i, cell) in record.iter().enumerate() {
        let text = String::from_utf8_lossy(cell);
        if parse_number(cell.trim_ascii(), decimal_comma).is_ok() {
            return Err(vec![Issue::at(
                header_line,
                Some(i as u64 + 1),
                format!(
                    "line {header_line} starts with numbers, not a header: put a header row first naming the columns with units, e.g. t_s,angle_rad"
                ),
            )]);
        }
        match parse_header(&text) {
            Ok(header) => headers.push(header),
            Err(message) => issues.push(Issue::at(header_line, Some(i as u64 + 1), message)),
        }
    }
    if !issues.is_empty() {
        return Err(issues);
    }
    let width = headers.len();
    let locate = |position: usize| Issue::at(header_line, Some(position as u64 + 1), String::new());
    let choice = if marks {
        ColumnChoice::choose_marks(headers, locate)?
    } else {
        ColumnChoice::choose(kind, headers, locate)?
    };

    // A size hint from the byte count keeps a million-row upload to one allocation per column.
    let estimate = bytes.len() / (8 * width.max(1)) + 1;
    let mut time_s = Vec::with_capacity(estimate);
    let mut signal = Vec::with_capacity(estimate);
    let mut lines = Vec::with_capacity(estimate);
    let time_factor = choice.headers[choice.time].unit.to_si;
    let signal_factor = choice.headers[choice.signal].unit.to_si;
    let timestamps = choice.headers[choice.time].unit.timestamp;
    // With ISO 8601 times: the first sample's, from which every time is counted.
    let mut first_time: Option<jiff::Timestamp> = None;
    loop {
        match reader.read_byte_record(&mut record) {
            Ok(true) => {}
            Ok(false) => break,
            Err(err) => {
                issues.push(csv_error(&err));
                break;
            }
        }
        let line = line_of(&record);
        if record.len() != width {
            // A lone empty field is a blank-looking line with spaces: skip it like a blank line.
            if record.len() == 1
                && record
                    .get(0)
                    .is_some_and(|cell| cell.trim_ascii().is_empty())
            {
                continue;
            }
            issues.push(Issue::at(
                line,
                Some(record.len().min(width) as u64 + 1),
                format!(
                    "line {line} has {} fields but the header has {width}: every row needs one value per column",
                    record.len()
                ),
            ));
        } else {
            for (position, factor, out) in [
                (choice.time, time_factor, &mut time_s),
                (choice.signal, signal_factor, &mut signal),
            ] {
                let cell = record[position].trim_ascii();
                let value = if timestamps && position == choice.time {
                    parse_time(cell).map(|at| {
                        let first = *first_time.get_or_insert(at);
                        at.duration_since(first).as_secs_f64()
                    })
                } else {
                    parse_number(cell, decimal_comma).map(|value| value * factor)
                };
                match value {
                    Ok(value) => out.push(value),
                    Err(message) => issues.push(Issue::at(
                        line,
                        Some(position as u64 + 1),
                        format!(
                            "line {line}, column {} ({}): {message}",
                            position + 1,
                            choice.headers[position].header
                        ),
                    )),
                }
            }
            lines.push(u32::try_from(line).unwrap_or(u32::MAX));
        }
        if issues.len() >= MAX_ISSUES {
            break;
        }
    }
    if !issues.is_empty() {
        return Err(issues);
    }
    if time_s.is_empty() {
        return Err(vec![Issue::at(
            header_line,
            None,
            "the file has a header but no samples: add one row per sample below the header",
        )]);
    }
    let ignored_columns = choice.ignored();
    Ok((
        ParsedColumns {
            time_s,
            signal,
            time_header: choice.headers[choice.time].clone(),
            signal_header: choice.headers[choice.signal].clone(),
            ignored_columns,
        },
        SampleLocator::Csv {
            lines,
            positions: [choice.time as u64 + 1, choice.signal as u64 + 1],
        },
    ))
}

fn csv_error(err: &::csv::Error) -> Issue {
    let line = err.position().map_or(0, |p| p.line());
    match err.kind() {
        ::csv::ErrorKind::Utf8 { .. } => Issue::at(
            line,
            None,
            "the line is not valid UTF-8 text: save the file as UTF-8 CSV",
        ),
        _ => Issue::at(
            line,
            None,
            format!("the file cannot be read as CSV here: {err}"),
        ),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse_ok(text: &str, kind: TraceKind) -> ParsedColumns {
        match parse(text.as_bytes(), kind) {
            Ok((columns, _)) => columns,
            Err(issues) => panic!("expected a parse, got {issues:?}"),
        }
    }

    fn parse_err(text: &str, kind: TraceKind) -> Vec<Issue> {
        parse(text.as_bytes(), kind).err().unwrap_or_default()
    }

    #[test]
    fn semicolons_with_decimal_commas_bom_crlf_and_comments_parse_to_si() {
        let text = "\u{feff}# rig B, run 4\r\ntime [ms];angle [deg]\r\n# released\r\n0;1,5\r\n10;-2,25\r\n";
        let columns = parse_ok(text, TraceKind::Pendulum);
        assert_eq!(columns.time_s.len(), 2);
        assert!((columns.time_s[1] - 0.010).abs() < 1e-15);
        assert!((columns.signal[0] - 1.5_f64.to_radians()).abs() < 1e-15);
        assert!((columns.signal[1] + 2.25_f64.to_radians()).abs() < 1e-15);
        assert_eq!(columns.signal_header.unit.symbol, "deg");
    }

    #[test]
    fn line_numbers_count_comment_lines() {
        let text = "# one\n# two\nt_s,angle_rad\n0,0.1\n0.1,abc\n";
        let issues = parse_err(text, TraceKind::Pendulum);
        assert_eq!(issues.len(), 1);
        assert_eq!(issues[0].line, Some(5));
        assert_eq!(issues[0].column, Some(2));
        assert!(
            issues[0].message.contains("'abc' is not a number"),
            "{}",
            issues[0].message
        );
    }

    #[test]
    fn nan_and_infinity_strings_are_refused() {
        for bad in ["NaN", "inf", "-infinity", "1e999"] {
            let issues = parse_err(
                &format!("t_s,speed_kmh\n0,80\n0.1,{bad}\n"),
                TraceKind::Coastdown,
            );
            assert_eq!(issues.len(), 1, "{bad}");
            assert!(
                issues[0].message.contains("not a finite number"),
                "{bad}: {}",
                issues[0].message
            );
        }
    }

    #[test]
    fn ragged_rows_and_missing_columns_are_named() {
        let issues = parse_err("t_s,angle_rad\n0,0.1\n0.1\n", TraceKind::Pendulum);
        assert_eq!(issues[0].line, Some(3));
        assert!(
            issues[0]
                .message
                .contains("has 1 fields but the header has 2")
        );
        let issues = parse_err("t_s,temp_c\n0,20\n", TraceKind::Pendulum);
        assert!(
            issues[0].message.contains("no signal column"),
            "{:?}",
            issues
        );
    }

    #[test]
    fn extra_columns_with_known_units_are_kept_aside() {
        let columns = parse_ok(
            "t_s,speed [km/h],drum_temp_c\n0,80,25\n0.1,79.9,25\n",
            TraceKind::Coastdown,
        );
        assert_eq!(columns.ignored_columns, ["drum_temp_c"]);
        assert!((columns.signal[0] - 80.0 / 3.6).abs() < 1e-12);
    }

    #[test]
    fn microseconds_nanoseconds_and_iso_times_parse_to_seconds() {
        let us = parse_ok("t_us,angle_rad\n0,0.1\n1500,0.2\n", TraceKind::Pendulum);
        assert!((us.time_s[1] - 1.5e-3).abs() < 1e-15);
        assert_eq!(us.time_header.unit.symbol, "µs");
        let ns = parse_ok(
            "time [ns];angle [rad]\n0;0,1\n2500000;0,2\n",
            TraceKind::Pendulum,
        );
        assert!((ns.time_s[1] - 2.5e-3).abs() < 1e-15);
        let iso = parse_ok(
            "time [ISO 8601],angle_rad\n2026-12-01T10:30:00.000125Z,0.1\n2026-12-01T11:30:00.000625+01:00,0.2\n2026-12-01 10:30:01.5,0.3\n",
            TraceKind::Pendulum,
        );
        // Counted from the first sample, to the microsecond (an offset converted; none is UTC).
        assert!(iso.time_s[0].abs() < f64::MIN_POSITIVE, "{:?}", iso.time_s);
        assert!((iso.time_s[1] - 5e-4).abs() < 1e-12, "{:?}", iso.time_s);
        assert!(
            (iso.time_s[2] - 1.499_875).abs() < 1e-12,
            "{:?}",
            iso.time_s
        );
    }

    #[test]
    fn a_time_that_is_not_iso_8601_names_its_cell() {
        let issues = parse_err(
            "t_iso8601,angle_rad\n2026-12-01T10:30:00Z,0.1\n10:30:01,0.2\n",
            TraceKind::Pendulum,
        );
        assert_eq!(issues.len(), 1, "{issues:?}");
        assert_eq!(issues[0].line, Some(3));
        assert_eq!(issues[0].column, Some(1));
        assert!(
            issues[0].message.contains("not an ISO 8601 time"),
            "{issues:?}"
        );
    }
}
