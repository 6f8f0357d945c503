//! The Python that writes reference files with the lab tools (asammdf, npTDMS), shared by
//! the test binaries that need one.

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
            eprintln!(
                "skipping {what}: RRLAB_FIXTURE_PYTHON is not set (a Python with asammdf, npTDMS and numpy)"
            );
            None
        }
    }
}
