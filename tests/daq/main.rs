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
mod vbo_robust;

#[path = "../common/fixture.rs"]
mod fixture;
pub use fixture::fixture_python;
