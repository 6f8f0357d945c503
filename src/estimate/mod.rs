//! Pure, synchronous estimation maths (DESIGN.md §3, §5, §6, §8): no HTTP, no SQL.
//!
//! - [`lsq`]: weighted linear least squares on faer's column-pivoted QR (§6);
//! - [`signal`]: Savitzky–Golay smoothing/derivatives and turning points (§3.3);
//! - [`pendulum`]: cumulative-energy fit of Cr1 and ℓ2 = Cr2 · L_cp (§3);
//! - [`coastdown`]: cumulative-energy drum and vehicle coast-down fits (§4);
//! - [`standards`]: N/kN, temperature, drum-curvature and label conversions (§5);
//! - [`report`]: result types shared by every model (§6, §7).
//!
//! Run these under `spawn_blocking`: a fit is CPU-bound.

pub mod coastdown;
pub mod curves;
pub mod lsq;
pub mod pendulum;
pub mod report;
pub mod signal;
pub mod standards;
pub mod summary;
