//! The DAQ file readers on their own: against files written by the reference tools
//! (asammdf for MDF4, npTDMS for TDMS), and against hostile bytes (no panic, no hang, no
//! unbounded allocation).
//!
//! The reference files are written at test time by `tests/fixtures/*.py` with the Python named
//! in `RRLAB_FIXTURE_PYTHON` (a venv with asammdf, npTDMS and numpy; `.ci/run` makes one).
//! Without it those tests say so and pass, unless `RRLAB_REQUIRE_FIXTURES=1` (CI), where a
//! missing Python fails them. Nothing the reference tools ship is committed.

mod mdf4_reference;
mod mdf4_robust;
pub mod mdf4_writer;
mod tdms_reference;
mod tdms_robust;

/// The Python that writes reference files, or `None` (after saying so) when there is none and
/// none is required.
pub fn fixture_python(what: &str) -> Option<String> {
    match std::env::var("RRLAB_FIXTURE_PYTHON") {
        Ok(p) if !p.is_empty() => Some(p),
        _ => {
            assert!(
                std::env::var("RRLAB_REQUIRE_FIXTURES").as_deref() != Ok("1"),
                "RRLAB_REQUIRE_FIXTURES=1 but RRLAB_FIXTURE_PYTHON is not set"
            );
            eprintln!("skipping {what}: RRLAB_FIXTURE_PYTHON is not set (a Python with asammdf, npTDMS and numpy)");
            None
        }
    }
}
