//! Inter-laboratory alignment of a test machine (ISO 28580 as applied by Regulation (EU)
//! 2020/740 Annex V and Regulation (EC) 1222/2009 Annex IVa; docs/standards.md).
//!
//! A *machine* is one spindle with one measurement method. Its alignment campaign measures a
//! set of at least five alignment tyres, each several times, that a reference laboratory has
//! measured too. The machine's values are mapped onto the reference laboratory's by the line
//!
//! ```text
//! RRC_ref,i = A2 · m_i + B2 + ε_i,     m_i = mean of the machine's repeats of tyre i,
//! ```
//!
//! fitted by least squares (faer's pivoted QR, [`crate::estimate::lsq`]), with the covariance
//! `s² (XᵀX)⁻¹` of `(A2, B2)`. The reference laboratory is itself aligned to the network by its
//! own `(A1, B1)`, so a value `RRC_m` measured on the machine is reported as
//!
//! ```text
//! RRC = A1 · (A2 · RRC_m + B2) + B1 = (A1 A2) · RRC_m + (A1 B2 + B1),
//! ```
//!
//! with standard uncertainty (A1, B1 taken as exact; the line's covariance and the
//! measurement's own uncertainty propagated to first order)
//!
//! ```text
//! u²(RRC) = A1² · (RRC_m² Var A2 + Var B2 + 2 RRC_m Cov(A2, B2) + A2² u²(RRC_m)).
//! ```
//!
//! The machine's repeatability is the pooled standard deviation of the repeats,
//! `σm = √(Σ_i Σ_j (x_ij − m_i)² / Σ_i (n_i − 1))`, which must not exceed 0.075 N/kN for C1 and
//! C2 tyres and 0.06 N/kN for C3; and the repetitions a measurement needs on the machine follow
//! from `n + 1 = 1 + (σm/γ)²`, `γ` = 0.043 N/kN (C1, C2) or 0.035 N/kN (C3), rounded up.
//!
//! All values are in N/kN. Pure maths: no I/O, no clock; the validity of a campaign (two years,
//! or until a recorded machine change) is decided by the caller.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

use crate::estimate::lsq::{LsqOptions, weighted_lsq};
use crate::estimate::standards::TyreClass;

/// Fewest alignment tyres a campaign may use.
pub const MIN_ALIGNMENT_TYRES: usize = 5;

/// Largest repeatability σm a machine may have, N/kN: 0.075 for C1 and C2, 0.06 for C3.
pub fn sigma_m_limit(class: TyreClass) -> Option<f64> {
    match class {
        TyreClass::C1 | TyreClass::C2 => Some(0.075),
        TyreClass::C3 => Some(0.06),
        TyreClass::Other => None,
    }
}

/// The regulation's γ, N/kN: 0.043 for C1 and C2, 0.035 for C3.
pub fn gamma(class: TyreClass) -> Option<f64> {
    match class {
        TyreClass::C1 | TyreClass::C2 => Some(0.043),
        TyreClass::C3 => Some(0.035),
        TyreClass::Other => None,
    }
}

/// Repetitions `n` from `n + 1 = 1 + (σm/γ)²`, rounded up (at least 1).
pub fn repetitions(sigma_m: f64, gamma: f64) -> u32 {
    let n = (sigma_m / gamma).powi(2);
    if n.is_finite() && n > 0.0 {
        // A count of measurements: a ratio a hair above a whole number (from the rounding of
        // σm) does not need one more.
        let rounded = (n - 1e-9).ceil().max(1.0);
        if rounded >= f64::from(u32::MAX) {
            u32::MAX
        } else {
            rounded as u32
        }
    } else {
        1
    }
}

/// One alignment tyre of a campaign.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
#[serde(deny_unknown_fields)]
pub struct AlignmentTyre {
    /// The tyre (a registered id, or the lab's own name for it).
    pub tyre_id: String,
    /// The machine's repeated values, N/kN.
    pub candidate_n_per_kn: Vec<f64>,
    /// The reference laboratory's value, N/kN.
    pub reference_n_per_kn: f64,
}

/// The line that maps a machine onto its reference laboratory, and the campaign's checks.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct AlignmentFit {
    /// Slope of `RRC_ref = A2 · RRC_cand + B2`.
    pub a2: f64,
    /// Intercept, N/kN.
    pub b2: f64,
    /// Standard error of A2.
    pub a2_std_error: f64,
    /// Standard error of B2, N/kN.
    pub b2_std_error: f64,
    /// Covariance of A2 and B2.
    pub a2_b2_covariance: f64,
    /// 95 % interval of A2.
    pub a2_ci95: [f64; 2],
    /// 95 % interval of B2, N/kN.
    pub b2_ci95: [f64; 2],
    /// Residual standard deviation of the line, N/kN.
    pub residual_sd_n_per_kn: f64,
    /// Degrees of freedom of the line (tyres − 2).
    pub dof: usize,
    /// The reference laboratory's network slope A1.
    pub a1: f64,
    /// Its network intercept B1, N/kN.
    pub b1: f64,
    /// The combined slope A1 · A2 of the aligned value.
    pub combined_slope: f64,
    /// The combined intercept A1 · B2 + B1, N/kN.
    pub combined_intercept_n_per_kn: f64,
    /// The machine's repeatability σm, N/kN (pooled over the tyres' repeats).
    pub sigma_m_n_per_kn: f64,
    /// Degrees of freedom of σm.
    pub sigma_m_dof: usize,
    /// The largest σm allowed for the class, N/kN.
    pub sigma_m_limit_n_per_kn: Option<f64>,
    /// Whether σm is within it.
    pub sigma_m_ok: Option<bool>,
    /// The class's γ, N/kN.
    pub gamma_n_per_kn: Option<f64>,
    /// Repetitions a measurement needs on this machine: `n` of `n + 1 = 1 + (σm/γ)²`.
    pub repetitions: Option<u32>,
    /// The line's adequacy: its residual SD over what the machine's own repeatability puts
    /// on a tyre's mean, `A2 · σm / √n̄`. Reference-lab noise adds to it, so a ratio of 1–2
    /// is normal; above [`MISFIT_RATIO`] the line does not describe the tyres.
    pub residual_ratio: f64,
    /// Whether the residual ratio exceeds [`MISFIT_RATIO`]: a tyre off the line, or a
    /// relation that is not a straight line; the campaign should be checked before use.
    pub line_misfit: bool,
}

/// Residual ratio above which a campaign's line is flagged as not describing its tyres.
pub const MISFIT_RATIO: f64 = 4.0;

/// Why a campaign cannot be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum AlignmentError {
    /// Fewer tyres than [`MIN_ALIGNMENT_TYRES`].
    #[error("{0} alignment tyres: a campaign needs at least {MIN_ALIGNMENT_TYRES}")]
    TooFewTyres(usize),
    /// A tyre without any value, or a value that is not a finite positive number.
    #[error("tyre {tyre}: {what}")]
    BadValue {
        /// The tyre.
        tyre: String,
        /// What is wrong.
        what: String,
    },
    /// No tyre was measured twice: σm cannot be estimated.
    #[error("no alignment tyre was measured more than once: σm needs repeats")]
    NoRepeats,
    /// The tyres' values do not spread: the line is not identified.
    #[error("the alignment tyres' values do not spread enough to fit a line: {0}")]
    Degenerate(String),
    /// The network coefficients are not finite, or A1 is not positive.
    #[error("the network coefficients A1 = {a1}, B1 = {b1} are not usable (A1 > 0, both finite)")]
    BadNetwork {
        /// A1 as given.
        a1: f64,
        /// B1 as given.
        b1: f64,
    },
}

/// Fits a machine's alignment line from its campaign (module docs).
pub fn fit_alignment(
    tyres: &[AlignmentTyre],
    a1: f64,
    b1: f64,
    class: TyreClass,
) -> Result<AlignmentFit, AlignmentError> {
    if tyres.len() < MIN_ALIGNMENT_TYRES {
        return Err(AlignmentError::TooFewTyres(tyres.len()));
    }
    if !(a1.is_finite() && b1.is_finite() && a1 > 0.0) {
        return Err(AlignmentError::BadNetwork { a1, b1 });
    }
    let plausible = |v: f64| v.is_finite() && v > 0.0 && v < 100.0;
    let mut means = Vec::with_capacity(tyres.len());
    let (mut ss_within, mut dof_within) = (0.0, 0usize);
    for tyre in tyres {
        let bad = |what: String| AlignmentError::BadValue {
            tyre: tyre.tyre_id.clone(),
            what,
        };
        if tyre.candidate_n_per_kn.is_empty() {
            return Err(bad("no value from the machine".into()));
        }
        if let Some(v) = tyre.candidate_n_per_kn.iter().find(|v| !plausible(**v)) {
            return Err(bad(format!(
                "machine value {v} N/kN is not a plausible RRC"
            )));
        }
        if !plausible(tyre.reference_n_per_kn) {
            return Err(bad(format!(
                "reference value {} N/kN is not a plausible RRC",
                tyre.reference_n_per_kn
            )));
        }
        let n = tyre.candidate_n_per_kn.len();
        let mean = tyre.candidate_n_per_kn.iter().sum::<f64>() / n as f64;
        ss_within += tyre
            .candidate_n_per_kn
            .iter()
            .map(|v| (v - mean).powi(2))
            .sum::<f64>();
        dof_within += n - 1;
        means.push(mean);
    }
    if dof_within == 0 {
        return Err(AlignmentError::NoRepeats);
    }
    let sigma_m = (ss_within / dof_within as f64).sqrt();

    let rows = tyres.len();
    let design = faer::Mat::from_fn(rows, 2, |i, j| if j == 0 { means[i] } else { 1.0 });
    let y: Vec<f64> = tyres.iter().map(|t| t.reference_n_per_kn).collect();
    let names = ["a2".to_owned(), "b2".to_owned()];
    let fit = weighted_lsq(design.as_ref(), &y, None, &names, &LsqOptions::default())
        .map_err(|err| AlignmentError::Degenerate(err.to_string()))?;
    let (a2, b2) = (fit.coefficients[0], fit.coefficients[1]);
    let limit = sigma_m_limit(class);
    let g = gamma(class);
    let mean_repeats = tyres
        .iter()
        .map(|t| t.candidate_n_per_kn.len())
        .sum::<usize>() as f64
        / tyres.len() as f64;
    let expected = (a2.abs() * sigma_m / mean_repeats.sqrt()).max(f64::MIN_POSITIVE);
    let residual_ratio = fit.sigma2.sqrt() / expected;
    Ok(AlignmentFit {
        a2,
        b2,
        a2_std_error: fit.std_errors[0],
        b2_std_error: fit.std_errors[1],
        a2_b2_covariance: fit.covariance[0][1],
        a2_ci95: fit.intervals[0],
        b2_ci95: fit.intervals[1],
        residual_sd_n_per_kn: fit.sigma2.sqrt(),
        dof: fit.n_observations - 2,
        a1,
        b1,
        combined_slope: a1 * a2,
        combined_intercept_n_per_kn: a1 * b2 + b1,
        sigma_m_n_per_kn: sigma_m,
        sigma_m_dof: dof_within,
        sigma_m_limit_n_per_kn: limit,
        sigma_m_ok: limit.map(|l| sigma_m <= l),
        gamma_n_per_kn: g,
        repetitions: g.map(|g| repetitions(sigma_m, g)),
        residual_ratio,
        line_misfit: residual_ratio > MISFIT_RATIO,
    })
}

/// A value measured on the machine, aligned: `(RRC, u(RRC))` in N/kN (module docs), from the
/// measured `rrc_m` and its standard uncertainty `u_rrc_m`.
pub fn aligned(fit: &AlignmentFit, rrc_m: f64, u_rrc_m: f64) -> (f64, f64) {
    let value = fit.combined_slope * rrc_m + fit.combined_intercept_n_per_kn;
    let var_line = rrc_m * rrc_m * fit.a2_std_error.powi(2)
        + fit.b2_std_error.powi(2)
        + 2.0 * rrc_m * fit.a2_b2_covariance;
    let var = fit.a1 * fit.a1 * (var_line.max(0.0) + fit.a2 * fit.a2 * u_rrc_m * u_rrc_m);
    (value, var.sqrt())
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    fn campaign(
        seed: u64,
        a: f64,
        b: f64,
        sigma_m: f64,
        sigma_ref: f64,
        repeats: usize,
    ) -> Vec<AlignmentTyre> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let machine = Normal::new(0.0, sigma_m).expect("normal");
        let reference = Normal::new(0.0, sigma_ref).expect("normal");
        // Six tyres spread over the label range, as a campaign chooses them.
        [5.2, 6.4, 7.1, 8.3, 9.6, 11.0]
            .iter()
            .enumerate()
            .map(|(i, &truth)| AlignmentTyre {
                tyre_id: format!("AT-{i}"),
                candidate_n_per_kn: (0..repeats)
                    .map(|_| truth + machine.sample(&mut rng))
                    .collect(),
                reference_n_per_kn: a * truth + b + reference.sample(&mut rng),
            })
            .collect()
    }

    #[test]
    fn a_simulated_network_recovers_its_line_within_the_intervals_at_their_rate() {
        let (a, b) = (1.035, -0.21);
        let trials = 400;
        let (mut a_in, mut b_in, mut sigma_sum) = (0, 0, 0.0);
        for seed in 0..trials {
            let tyres = campaign(seed, a, b, 0.05, 0.03, 4);
            let fit = fit_alignment(&tyres, 1.0, 0.0, TyreClass::C1).expect("fits");
            a_in += usize::from(fit.a2_ci95[0] <= a && a <= fit.a2_ci95[1]);
            b_in += usize::from(fit.b2_ci95[0] <= b && b <= fit.b2_ci95[1]);
            sigma_sum += fit.sigma_m_n_per_kn;
            assert_eq!((fit.dof, fit.sigma_m_dof), (4, 18));
        }
        // A pooled SD of 18 degrees of freedom is on average c4 = 0.986 of σ; over 400
        // campaigns its mean is within ±1 % of that (its SD is σ/√36 per campaign).
        let mean_sigma = sigma_sum / trials as f64;
        assert!(
            (mean_sigma / (0.986 * 0.05) - 1.0).abs() < 0.01,
            "mean σm {mean_sigma} against 0.05"
        );
        // 95 % intervals over 400 campaigns: a binomial count within ±3 SD of 380.
        for (name, inside) in [("A2", a_in), ("B2", b_in)] {
            let rate = inside as f64 / trials as f64;
            assert!(
                (0.915..=0.985).contains(&rate),
                "{name}: 95 % intervals covered the truth in {rate:.3} of campaigns"
            );
        }
    }

    #[test]
    fn a_campaign_off_a_straight_line_is_flagged() {
        // The simulated network is a line: not flagged.
        let fit = fit_alignment(
            &campaign(5, 1.03, -0.2, 0.05, 0.03, 4),
            1.0,
            0.0,
            TyreClass::C1,
        )
        .expect("fits");
        assert!(!fit.line_misfit, "{fit:?}");
        // A reference lab whose values bend away (a quadratic relation) is not.
        let bent: Vec<AlignmentTyre> = campaign(5, 1.0, 0.0, 0.05, 0.0, 4)
            .into_iter()
            .map(|t| {
                let m = t.candidate_n_per_kn.iter().sum::<f64>() / 4.0;
                AlignmentTyre {
                    reference_n_per_kn: m + 0.08 * (m - 8.0).powi(2),
                    ..t
                }
            })
            .collect();
        let fit = fit_alignment(&bent, 1.0, 0.0, TyreClass::C1).expect("fits");
        assert!(fit.line_misfit, "ratio {}", fit.residual_ratio);
    }

    #[test]
    fn the_aligned_value_is_the_hand_computed_one() {
        // An exact line RRC_ref = 1.02 · m − 0.1, network A1 = 0.98, B1 = 0.05: a value of
        // 7.0 N/kN is 0.98 · (1.02 · 7.0 − 0.1) + 0.05 = 6.9492 N/kN.
        let tyres: Vec<AlignmentTyre> = [5.0, 6.0, 7.5, 9.0, 10.5]
            .iter()
            .enumerate()
            .map(|(i, &m)| AlignmentTyre {
                tyre_id: format!("AT-{i}"),
                candidate_n_per_kn: vec![m - 0.01, m + 0.01],
                reference_n_per_kn: 1.02 * m - 0.1,
            })
            .collect();
        let fit = fit_alignment(&tyres, 0.98, 0.05, TyreClass::C3).expect("fits");
        assert!(
            (fit.a2 - 1.02).abs() < 1e-12 && (fit.b2 + 0.1).abs() < 1e-12,
            "{fit:?}"
        );
        assert!((fit.combined_slope - 0.9996).abs() < 1e-12);
        assert!((fit.combined_intercept_n_per_kn - (0.98 * -0.1 + 0.05)).abs() < 1e-12);
        let (value, u) = aligned(&fit, 7.0, 0.05);
        assert!((value - 6.9492).abs() < 1e-12, "{value}");
        // The line is exact, so only the measurement's own 0.05 N/kN remains, scaled by
        // A1 · A2 = 0.9996.
        assert!((u - 0.9996 * 0.05).abs() < 1e-9, "{u}");
        // σm of pairs ±0.01: √(5 · 2 · 0.01² / 5) = 0.01414.
        assert!((fit.sigma_m_n_per_kn - 0.02_f64.sqrt() / 10.0).abs() < 1e-12);
        assert_eq!(fit.sigma_m_ok, Some(true));
    }

    #[test]
    fn the_repetition_count_and_sigma_m_limits_follow_the_worked_numbers() {
        // (0.075 / 0.043)² = 3.042 → 4; (0.05 / 0.043)² = 1.352 → 2; (0.06 / 0.035)² = 2.939 → 3;
        // σm = γ exactly → 1; a tiny σm still needs one measurement.
        assert_eq!(repetitions(0.075, 0.043), 4);
        assert_eq!(repetitions(0.05, 0.043), 2);
        assert_eq!(repetitions(0.06, 0.035), 3);
        assert_eq!(repetitions(0.043, 0.043), 1);
        assert_eq!(repetitions(1e-6, 0.043), 1);
        assert_eq!(sigma_m_limit(TyreClass::C2), Some(0.075));
        assert_eq!(sigma_m_limit(TyreClass::C3), Some(0.06));
        assert_eq!(gamma(TyreClass::C3), Some(0.035));
        assert_eq!(sigma_m_limit(TyreClass::Other), None);
        // A machine of σm 0.09 N/kN fails the C1 check and needs (0.09/0.043)² = 4.38 → 5.
        let fit = fit_alignment(
            &campaign(7, 1.0, 0.0, 0.09, 0.0, 6),
            1.0,
            0.0,
            TyreClass::C1,
        )
        .expect("fits");
        assert_eq!(fit.sigma_m_ok, Some(fit.sigma_m_n_per_kn <= 0.075));
        assert_eq!(
            fit.repetitions,
            Some(repetitions(fit.sigma_m_n_per_kn, 0.043))
        );
    }

    #[test]
    fn campaigns_that_cannot_be_fitted_say_why() {
        let six = campaign(3, 1.0, 0.0, 0.05, 0.02, 3);
        assert_eq!(
            fit_alignment(&six[..4], 1.0, 0.0, TyreClass::C1),
            Err(AlignmentError::TooFewTyres(4))
        );
        let single: Vec<AlignmentTyre> = six
            .iter()
            .map(|t| AlignmentTyre {
                candidate_n_per_kn: t.candidate_n_per_kn[..1].to_vec(),
                ..t.clone()
            })
            .collect();
        assert_eq!(
            fit_alignment(&single, 1.0, 0.0, TyreClass::C1),
            Err(AlignmentError::NoRepeats)
        );
        let mut nan = six.clone();
        nan[2].candidate_n_per_kn[1] = f64::NAN;
        assert!(matches!(
            fit_alignment(&nan, 1.0, 0.0, TyreClass::C1),
            Err(AlignmentError::BadValue { .. })
        ));
        assert!(matches!(
            fit_alignment(&six, 0.0, 0.0, TyreClass::C1),
            Err(AlignmentError::BadNetwork { .. })
        ));
        let flat: Vec<AlignmentTyre> = six
            .iter()
            .map(|t| AlignmentTyre {
                candidate_n_per_kn: vec![7.0, 7.0],
                ..t.clone()
            })
            .collect();
        assert!(matches!(
            fit_alignment(&flat, 1.0, 0.0, TyreClass::C1),
            Err(AlignmentError::Degenerate(_))
        ));
    }
}
