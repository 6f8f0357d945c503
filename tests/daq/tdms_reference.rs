//! The reader against npTDMS: `tests/fixtures/make_tdms.py` writes TDMS files with npTDMS (or by
//! hand, read back by npTDMS) and records what npTDMS reads; every value must agree exactly.
//!
//! Needs a Python with npTDMS and numpy in `RRLAB_FIXTURE_PYTHON`; without it the test says so
//! and passes, unless `RRLAB_REQUIRE_FIXTURES=1` (CI), where a missing Python fails it.

use std::path::Path;
use std::process::Command;

use rrlab::trace::recording::{Recording, TimeBase};
use rrlab::trace::tdms;
use serde_json::Value;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array()
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

fn check(dir: &Path, name: &str) -> usize {
    let bytes = std::fs::read(dir.join(format!("{name}.tdms"))).expect("fixture file");
    let json: Value = serde_json::from_slice(
        &std::fs::read(dir.join(format!("{name}.json"))).expect("fixture json"),
    )
    .expect("fixture json parses");
    assert!(tdms::looks_like_tdms(&bytes), "{name}: TDSm tag");

    if let Some(place) = json["error_place"].as_str() {
        let err = tdms::open(&bytes).expect_err(name);
        assert_eq!(err.place, place, "{name}: error place");
        assert!(
            err.message.contains("the DAQ was stopped") || err.message.contains("DAQ stopped"),
            "{name}: message {err}"
        );
        if name == "truncated" {
            assert!(
                err.message.starts_with("the file ends inside segment"),
                "{name}: {err}"
            );
        }
        return 0;
    }

    let file = tdms::open(&bytes).unwrap_or_else(|e| panic!("{name}: {e}"));
    let expected: Vec<&Value> = json["channels"]
        .as_array()
        .expect("channels")
        .iter()
        .filter(|c| c["values"].as_array().is_some_and(|v| !v.is_empty()))
        .collect();
    let channels = file.channels();
    assert_eq!(channels.len(), expected.len(), "{name}: channel count");
    let mut values_checked = 0;
    for (i, (info, want)) in channels.iter().zip(&expected).enumerate() {
        let what = format!("{name}: {}/{}", info.group, info.name);
        assert_eq!(
            info.group,
            want["group"].as_str().unwrap_or_default(),
            "{what}"
        );
        assert_eq!(
            info.name,
            want["name"].as_str().unwrap_or_default(),
            "{what}"
        );
        assert_eq!(
            info.unit,
            want["unit"].as_str().unwrap_or_default(),
            "{what}"
        );
        let want_values = floats(&want["values"]);
        assert_eq!(info.len, want_values.len(), "{what}: len");
        let got = file.read(i).unwrap_or_else(|e| panic!("{what}: {e}"));
        assert_eq!(got.len(), want_values.len(), "{what}: values read");
        for (k, (g, w)) in got.iter().zip(&want_values).enumerate() {
            assert!(
                g.to_bits() == w.to_bits(),
                "{what}[{k}]: {g} != {w} (npTDMS)"
            );
        }
        values_checked += got.len();

        match want["wf_increment"].as_f64() {
            Some(increment) => {
                let start = want["wf_start_offset"].as_f64().unwrap_or(0.0);
                assert_eq!(
                    info.time,
                    TimeBase::Uniform {
                        start_s: start,
                        increment_s: increment
                    },
                    "{what}: time base"
                );
                if want["time_track"].is_array() {
                    // npTDMS spaces with linspace, rrlab with start + i·increment: the two
                    // agree to rounding, not to the bit.
                    let track = floats(&want["time_track"]);
                    let times = file.times(i).expect("uniform times").expect("times");
                    assert_eq!(times.len(), track.len(), "{what}: time track length");
                    let scale = track.iter().fold(1.0f64, |m, t| m.max(t.abs()));
                    for (t, w) in times.iter().zip(&track) {
                        assert!((t - w).abs() <= 1e-12 * scale, "{what}: time {t} vs {w}");
                    }
                }
            }
            None => assert_eq!(info.time, TimeBase::None, "{what}: time base"),
        }
    }
    values_checked
}

#[test]
fn agrees_with_nptdms() {
    let Some(python) = crate::fixture_python("the npTDMS reference test") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/make_tdms.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("running {python}: {e}"));
    assert!(
        out.status.success(),
        "make_tdms.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut names: Vec<String> = std::fs::read_dir(dir.path())
        .expect("outdir")
        .filter_map(|e| {
            let name = e.ok()?.file_name().into_string().ok()?;
            Some(name.strip_suffix(".tdms")?.to_string())
        })
        .collect();
    names.sort();
    for required in [
        "contiguous",
        "multi_segment",
        "waveform",
        "scaled_int16",
        "interleaved",
        "truncated",
        "daqmx_int16",
    ] {
        assert!(
            names.iter().any(|n| n == required),
            "fixture {required} missing"
        );
    }
    for name in &names {
        let n = check(dir.path(), name);
        eprintln!("{name}: {n} values agree with npTDMS");
    }
}
