//! Hostile input for the trace parsers (property tests): arbitrary bytes and near-valid files
//! never panic and always come back as located problems; valid traces parse back exactly.

use proptest::prelude::*;
use rrlab::trace::TraceKind;

fn kinds() -> impl Strategy<Value = TraceKind> {
    prop_oneof![Just(TraceKind::Pendulum), Just(TraceKind::Coastdown)]
}

/// A valid trace: strictly increasing times, finite values.
fn trace() -> impl Strategy<Value = (Vec<f64>, Vec<f64>)> {
    (1usize..300).prop_flat_map(|n| {
        (
            prop::collection::vec(1e-6f64..10.0, n),
            prop::collection::vec(-1.0e6f64..1.0e6, n),
            -1.0e3f64..1.0e3,
        )
            .prop_map(|(steps, values, start)| {
                let mut t = start;
                let times = steps
                    .iter()
                    .map(|dt| {
                        t += dt;
                        t
                    })
                    .collect();
                (times, values)
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, ..ProptestConfig::default() })]

    #[test]
    fn arbitrary_bytes_never_panic_and_problems_have_messages(bytes in prop::collection::vec(any::<u8>(), 0..2000), kind in kinds()) {
        if let Err(issues) = rrlab::trace::csv::parse(&bytes, kind) {
            prop_assert!(!issues.is_empty());
            prop_assert!(issues.iter().all(|i| !i.message.is_empty()));
        }
        let _ = rrlab::trace::json::parse(&bytes);
    }

    #[test]
    fn valid_traces_parse_back_exactly((times, values) in trace(), semicolon in any::<bool>(), crlf in any::<bool>()) {
        let (sep, end) = (if semicolon { ";" } else { "," }, if crlf { "\r\n" } else { "\n" });
        let mut text = format!("# generated{end}t_s{sep}angle_rad{end}");
        for (t, x) in times.iter().zip(&values) {
            let (t, x) = (t.to_string(), x.to_string());
            // Semicolon files may use decimal commas.
            let (t, x) = if semicolon { (t.replace('.', ","), x.replace('.', ",")) } else { (t, x) };
            text.push_str(&format!("{t}{sep}{x}{end}"));
        }
        let parsed = rrlab::trace::csv::parse(text.as_bytes(), TraceKind::Pendulum);
        prop_assert!(parsed.is_ok(), "{:?}", parsed.err());
        if let Ok((columns, _)) = parsed {
            prop_assert_eq!(columns.time_s, times);
            prop_assert_eq!(columns.signal, values);
        }
    }

    #[test]
    fn near_valid_files_fail_at_a_real_line((times, values) in trace(), at in any::<prop::sample::Index>(), byte in any::<u8>()) {
        let mut text = String::from("t_s,speed_kmh\n");
        for (t, x) in times.iter().zip(&values) {
            text.push_str(&format!("{t},{x}\n"));
        }
        let mut bytes = text.into_bytes();
        let position = at.index(bytes.len());
        bytes.insert(position, byte);
        let lines = bytes.iter().filter(|b| **b == b'\n').count() as u64 + 1;
        if let Err(issues) = rrlab::trace::csv::parse(&bytes, TraceKind::Coastdown) {
            for issue in &issues {
                prop_assert!(issue.line.is_none_or(|line| line >= 1 && line <= lines), "{issue:?} beyond {lines} lines");
            }
        }
    }
}
