//! The reader against asammdf: `tests/fixtures/make_mdf4.py` writes MDF 4 files with asammdf (and an
//! unsorted one by hand) plus JSON of what asammdf reads back; every channel must match value
//! for value, times included.
//!
//! Needs `RRLAB_FIXTURE_PYTHON` (a python with asammdf and numpy). Without it the test only
//! says so, unless `RRLAB_REQUIRE_FIXTURES=1`, when it fails.

use std::path::{Path, PathBuf};
use std::process::Command;

use rrlab::trace::mdf4;
use rrlab::trace::recording::{Recording, TimeBase};
use serde_json::Value;

/// The JSON number as f64 (integers exactly as `u64/i64 as f64`, like the reader's widening).
fn num(v: &Value) -> f64 {
    if let Some(u) = v.as_u64() {
        u as f64
    } else if let Some(i) = v.as_i64() {
        i as f64
    } else {
        v.as_f64().expect("number")
    }
}

fn same(a: f64, b: f64) -> bool {
    a.to_bits() == b.to_bits() || (a == 0.0 && b == 0.0)
}

fn check_file(mf4: &Path) -> usize {
    let bytes = std::fs::read(mf4).expect("read mf4");
    let json: Value =
        serde_json::from_slice(&std::fs::read(mf4.with_extension("json")).expect("read json"))
            .expect("json");
    let rec = mdf4::open(&bytes).unwrap_or_else(|e| panic!("{}: {e}", mf4.display()));
    let want = json["channels"].as_array().expect("channels");
    let got = rec.channels();
    assert_eq!(got.len(), want.len(), "{}: channel count", mf4.display());
    for (i, (info, w)) in got.iter().zip(want).enumerate() {
        let ctx = format!("{} channel {i} '{}'", mf4.display(), info.name);
        assert_eq!(info.name, w["name"].as_str().expect("name"), "{ctx}");
        let group = match w["group_name"].as_str() {
            Some(g) => g.to_string(),
            None => format!("CG{}", w["group"].as_u64().expect("group")),
        };
        assert_eq!(info.group, group, "{ctx}: group");
        assert_eq!(info.unit, w["unit"].as_str().unwrap_or(""), "{ctx}: unit");
        let samples: Vec<f64> = w["samples"]
            .as_array()
            .expect("samples")
            .iter()
            .map(num)
            .collect();
        let times: Vec<f64> = w["timestamps"]
            .as_array()
            .expect("timestamps")
            .iter()
            .map(num)
            .collect();
        assert_eq!(info.len, samples.len(), "{ctx}: len");
        let values = rec.read(i).unwrap_or_else(|e| panic!("{ctx}: {e}"));
        for (k, (a, b)) in values.iter().zip(&samples).enumerate() {
            assert!(
                same(*a, *b),
                "{ctx}: sample {k}: reader {a:e}, asammdf {b:e}"
            );
        }
        assert!(
            matches!(info.time, TimeBase::Master(_) | TimeBase::IsMaster),
            "{ctx}: {:?}",
            info.time
        );
        let t = rec.times(i).expect("has time").expect("times read");
        for (k, (a, b)) in t.iter().zip(&times).enumerate() {
            assert!(same(*a, *b), "{ctx}: time {k}: reader {a:e}, asammdf {b:e}");
        }
        assert_eq!(t.len(), times.len(), "{ctx}: time len");
    }
    got.len()
}

#[test]
fn matches_asammdf() {
    let Some(python) = crate::fixture_python("the asammdf reference test") else {
        return;
    };
    let dir = tempfile::tempdir().expect("tempdir");
    let script = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/make_mdf4.py");
    let out = Command::new(&python)
        .arg(&script)
        .arg(dir.path())
        .output()
        .unwrap_or_else(|e| panic!("running {python}: {e}"));
    assert!(
        out.status.success(),
        "make_mdf4.py failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir.path())
        .expect("list")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mf4"))
        .collect();
    files.sort();
    assert!(files.len() >= 9, "expected the fixture set, got {files:?}");
    for f in &files {
        let n = check_file(f);
        eprintln!("{}: {n} channels match asammdf", f.display());
    }
}
