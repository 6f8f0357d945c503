//! Physical and statistical constants used throughout the estimators, defined once so that
//! every model uses the same value (see `docs/quantities.md` and `docs/statistics.md`).

/// Standard gravity g₀, m/s² (the conventional value of the CGPM, exact by definition).
pub const GRAVITY_M_S2: f64 = 9.80665;

/// Two-sided confidence level of every reported interval (95 %).
pub const CONFIDENCE_95: f64 = 0.95;

/// Two-sided 95 % point of the standard normal distribution, `z_{0.975}`: the Student-t
/// quantile's large-sample limit, used where no degrees of freedom apply (summaries of
/// runs) and as the fallback of [`crate::estimate::lsq::student_t_quantile`].
pub const Z_975: f64 = 1.959_963_984_540_054;

/// Newtons of rolling resistance per kilonewton of load for a dimensionless Cr of 1: labs
/// and ISO 28580 report Cr in N/kN, `Cr_N/kN = 1000 · Cr`.
pub const N_PER_KN_PER_CR: f64 = 1000.0;
