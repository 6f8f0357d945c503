//! Simulators that make synthetic traces with known parameters (tests, benchmarks,
//! the demo), DESIGN.md §8.
//!
//! - [`pendulum`]: rolling pendulum with steady and transient resistance (§3.1–3.2).

pub mod pendulum;

/// Writes a simulated trace as CSV with a unit-carrying header, every value in the shortest
/// form that parses back to the same f64 (so an upload of it fits exactly what was simulated).
pub fn to_csv(time_header: &str, signal_header: &str, time_s: &[f64], signal: &[f64]) -> String {
    use std::fmt::Write;
    let mut out = String::with_capacity(time_s.len() * 28 + 32);
    let _ = writeln!(out, "{time_header},{signal_header}");
    for (t, x) in time_s.iter().zip(signal) {
        let _ = writeln!(out, "{t},{x}");
    }
    out
}
