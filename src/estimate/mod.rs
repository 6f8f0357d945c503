//! Pure, synchronous estimation maths (`docs/architecture.md`): no HTTP, no SQL.
//!
//! - [`adequacy`]: lack-of-fit, residual-structure and influence checks of a fit
//!   (`docs/statistics.md#adequacy`);
//! - [`lsq`]: weighted linear least squares on faer's column-pivoted QR
//!   (`docs/statistics.md`);
//! - [`signal`]: Savitzky–Golay smoothing/derivatives and turning points
//!   (`docs/pendulum.md`);
//! - [`pendulum`]: cumulative-energy fit of Cr1 and ℓ2 = Cr2 · L_cp (`docs/pendulum.md`);
//! - [`coastdown`]: cumulative-energy drum and vehicle coast-down fits
//!   (`docs/coastdown.md`);
//! - [`standards`]: N/kN, temperature, drum-curvature and label conversions
//!   (`docs/standards.md`);
//! - [`report`]: result types shared by every model, with the warning codes
//!   (`docs/statistics.md`, `docs/api.md`);
//! - [`constants`] and [`units`]: gravity, the 95 % quantiles, the N/kN factor and the
//!   [`units::Cr`] newtype, defined once.
//!
//! Run these under `spawn_blocking`: a fit is CPU-bound.

pub mod adequacy;
pub mod alignment;
pub mod coastdown;
mod codes;
pub mod comparison;
pub mod constants;
pub mod control;
pub mod curves;
pub mod lsq;
pub mod pendulum;
pub mod report;
pub mod signal;
pub mod standards;
pub mod summary;
pub mod units;
