//! Unit-carrying newtypes for values the estimators exchange.
//!
//! A rolling-resistance coefficient is dimensionless (force over load) but is reported in
//! N/kN by labs, ISO 28580 and the EU label: [`Cr`] keeps the two from being confused.

use serde::{Deserialize, Serialize};

use crate::estimate::constants::N_PER_KN_PER_CR;

/// A dimensionless rolling-resistance coefficient `Cr = F_r / Z` (force over load).
///
/// Stored as the plain ratio; [`Cr::n_per_kn`] gives the lab unit N/kN (`1000 · Cr`).
/// Serialises as the bare number.
///
/// ```
/// use rrlab::estimate::units::Cr;
/// let cr = Cr::from_n_per_kn(6.5);
/// assert!((cr.0 - 0.0065).abs() < 1e-15);
/// assert!((cr.n_per_kn() - 6.5).abs() < 1e-12);
/// ```
#[derive(Debug, Clone, Copy, PartialEq, PartialOrd, Default, Serialize, Deserialize)]
#[serde(transparent)]
pub struct Cr(pub f64);

impl Cr {
    /// The coefficient in N/kN, `1000 · Cr`.
    pub fn n_per_kn(self) -> f64 {
        N_PER_KN_PER_CR * self.0
    }

    /// A coefficient given in N/kN.
    pub fn from_n_per_kn(n_per_kn: f64) -> Self {
        Self(n_per_kn / N_PER_KN_PER_CR)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[expect(
        clippy::float_cmp,
        reason = "0.005 × 1000 is exactly 5 in binary floating point"
    )]
    fn n_per_kn_round_trips_and_scales_by_a_thousand() {
        assert_eq!(Cr(0.005).n_per_kn(), 5.0);
        assert_eq!(Cr::from_n_per_kn(5.0), Cr(0.005));
        for x in [0.0, 1e-4, 0.0123, 0.5] {
            let back = Cr::from_n_per_kn(Cr(x).n_per_kn()).0;
            assert!((back - x).abs() <= 1e-15 * x.max(1.0), "{x} → {back}");
        }
        assert_eq!(
            serde_json::to_string(&Cr(0.25)).expect("serialises"),
            "0.25"
        );
    }
}
