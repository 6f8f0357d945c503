//! Simulators that make synthetic traces with known parameters (tests, benchmarks,
//! the demo), DESIGN.md §8.
//!
//! - [`pendulum`]: rolling pendulum with steady and transient resistance (§3.1–3.2).

pub mod pendulum;
