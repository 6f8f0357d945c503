//! Control-tyre monitoring of a machine: a control chart of its control tyre's runs over time,
//! with limits from its own history and a drift alarm that marks the machine's alignment as due
//! (docs/standards.md).
//!
//! The values `x_1 … x_n` (N/kN, in measurement order) are charted as individuals. The first
//! `baseline` of them fix the centre and the scale:
//!
//! ```text
//! μ = mean(x_1 … x_k),   σ = MR̄ / 1.128,   MR̄ = mean |x_i − x_{i−1}| over the baseline,
//! ```
//!
//! the moving-range estimate of σ, which a slow drift inside the baseline inflates less than the
//! standard deviation does. The limits are `μ ± 3σ` (and `μ ± 2σ`, `μ ± σ` for the zone rules).
//!
//! **Alarm** (the machine's alignment is due), on a point after the baseline:
//! - `ewma`: the exponentially weighted mean `z_i = λ x_i + (1 − λ) z_{i−1}`, `z_0 = μ`, leaves
//!   `μ ± L σ √(λ/(2 − λ) · (1 − (1 − λ)^{2i}))`, with λ = 0.1 and L = 3: the rule for a slow
//!   drift, which it signals after about 9 runs for a sustained shift of 1σ;
//! - `beyond_4_sigma`: one point outside `μ ± 4σ`, a gross change.
//!
//! The limits come from a baseline of 30 runs by default. Estimated limits raise the false-alarm
//! rate well above that of known ones: over 50 runs of a stable tyre after a 30-run baseline the
//! alarm fires in about a fifth of such stretches (a 1σ drift is caught within 25 runs in nine
//! of ten), which is why the Shewhart 3σ rule and the zone rules are not part of the alarm.
//!
//! **Signals** that are reported but do not raise the alarm on their own: `beyond_3_sigma`,
//! `two_of_three_beyond_2_sigma`, `four_of_five_beyond_1_sigma`, `eight_on_one_side` (Western
//! Electric rules 1–4, the last three on one side of the centre); rule 4 alone fires every 128
//! runs on average, too often for a weekly control tyre.

use serde::{Deserialize, Serialize};
use utoipa::ToSchema;

/// The EWMA weight λ.
pub const EWMA_LAMBDA: f64 = 0.1;
/// The EWMA limit width L, in σ of the EWMA.
pub const EWMA_L: f64 = 3.0;
/// d2 of a moving range of two: E|x_i − x_{i−1}| = 1.128 σ.
const D2: f64 = 1.128;
/// Fewest baseline points the limits may come from.
pub const MIN_BASELINE: usize = 8;
/// Baseline points when the caller does not say.
pub const DEFAULT_BASELINE: usize = 30;

/// One charted run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControlPoint {
    /// 0-based position in time order.
    pub index: usize,
    /// The value, N/kN.
    pub value: f64,
    /// The exponentially weighted mean after this point, N/kN.
    pub ewma: f64,
    /// The EWMA's limits at this point, N/kN.
    pub ewma_limits: [f64; 2],
    /// Whether the point belongs to the baseline the limits come from.
    pub baseline: bool,
    /// The rules this point breaks (codes in the module docs).
    pub rules: Vec<String>,
}

/// A control chart of a machine's control tyre.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, ToSchema)]
pub struct ControlChart {
    /// Baseline points used for the limits.
    pub baseline_points: usize,
    /// Centre line μ, N/kN.
    pub mean_n_per_kn: f64,
    /// σ from the baseline's moving range, N/kN.
    pub sigma_n_per_kn: f64,
    /// `μ − 3σ`, `μ + 3σ`, N/kN.
    pub limits_3_sigma: [f64; 2],
    /// `μ − 2σ`, `μ + 2σ`, N/kN.
    pub limits_2_sigma: [f64; 2],
    /// Every point, in time order.
    pub points: Vec<ControlPoint>,
    /// The first point after the baseline that raised the alarm, if any.
    pub first_alarm: Option<usize>,
    /// Whether an alarm was raised: the machine's alignment is due.
    pub alignment_due: bool,
}

/// Why a chart cannot be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ControlError {
    /// Too few runs for the baseline.
    #[error("{have} control-tyre runs: the chart needs at least {need} for its baseline")]
    TooFewRuns {
        /// Runs given.
        have: usize,
        /// Runs the baseline needs.
        need: usize,
    },
    /// A value that is not a finite number.
    #[error("run {0} has no finite value")]
    NotFinite(usize),
    /// The baseline does not vary: no σ.
    #[error("the baseline runs do not vary (σ = 0): the chart has no scale")]
    NoSpread,
}

/// Draws the chart of `values` (time order) with the first `baseline` as its baseline
/// ([`DEFAULT_BASELINE`] when `None`, at least [`MIN_BASELINE`]).
pub fn control_chart(
    values: &[f64],
    baseline: Option<usize>,
) -> Result<ControlChart, ControlError> {
    let k = baseline.unwrap_or(DEFAULT_BASELINE).max(MIN_BASELINE);
    if values.len() < k {
        return Err(ControlError::TooFewRuns {
            have: values.len(),
            need: k,
        });
    }
    if let Some(i) = values.iter().position(|v| !v.is_finite()) {
        return Err(ControlError::NotFinite(i));
    }
    let base = &values[..k];
    let mean = base.iter().sum::<f64>() / k as f64;
    let mr = base.windows(2).map(|w| (w[1] - w[0]).abs()).sum::<f64>() / (k - 1) as f64;
    let sigma = mr / D2;
    if sigma.is_nan() || sigma <= 0.0 {
        return Err(ControlError::NoSpread);
    }
    let zone = |v: f64| (v - mean) / sigma;
    let mut points = Vec::with_capacity(values.len());
    let mut z = mean;
    let mut first_alarm = None;
    for (i, &x) in values.iter().enumerate() {
        z = EWMA_LAMBDA * x + (1.0 - EWMA_LAMBDA) * z;
        let steps = i32::try_from(i + 1).unwrap_or(i32::MAX);
        let width = EWMA_L
            * sigma
            * (EWMA_LAMBDA / (2.0 - EWMA_LAMBDA) * (1.0 - (1.0 - EWMA_LAMBDA).powi(2 * steps)))
                .sqrt();
        let mut rules = Vec::new();
        if zone(x).abs() > 3.0 {
            rules.push("beyond_3_sigma".to_owned());
        }
        if zone(x).abs() > 4.0 {
            rules.push("beyond_4_sigma".to_owned());
        }
        if (z - mean).abs() > width {
            rules.push("ewma".to_owned());
        }
        let same_side_beyond = |n: usize, of: usize, limit: f64| {
            i + 1 >= of && {
                let window = &values[i + 1 - of..=i];
                let above = window.iter().filter(|&&v| zone(v) > limit).count();
                let below = window.iter().filter(|&&v| zone(v) < -limit).count();
                (above >= n && zone(x) > limit) || (below >= n && zone(x) < -limit)
            }
        };
        if same_side_beyond(2, 3, 2.0) {
            rules.push("two_of_three_beyond_2_sigma".to_owned());
        }
        if same_side_beyond(4, 5, 1.0) {
            rules.push("four_of_five_beyond_1_sigma".to_owned());
        }
        if same_side_beyond(8, 8, 0.0) {
            rules.push("eight_on_one_side".to_owned());
        }
        let alarm = rules.iter().any(|r| r == "beyond_4_sigma" || r == "ewma");
        if alarm && i >= k && first_alarm.is_none() {
            first_alarm = Some(i);
        }
        points.push(ControlPoint {
            index: i,
            value: x,
            ewma: z,
            ewma_limits: [mean - width, mean + width],
            baseline: i < k,
            rules,
        });
    }
    Ok(ControlChart {
        baseline_points: k,
        mean_n_per_kn: mean,
        sigma_n_per_kn: sigma,
        limits_3_sigma: [mean - 3.0 * sigma, mean + 3.0 * sigma],
        limits_2_sigma: [mean - 2.0 * sigma, mean + 2.0 * sigma],
        points,
        first_alarm,
        alignment_due: first_alarm.is_some(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_distr::{Distribution, Normal};

    /// A control tyre at 6.5 N/kN with σ 0.05 N/kN, shifted by `shift` σ from run `at` on.
    fn series(seed: u64, n: usize, shift: f64, at: usize) -> Vec<f64> {
        let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, 0.05).expect("normal");
        (0..n)
            .map(|i| 6.5 + noise.sample(&mut rng) + if i >= at { shift * 0.05 } else { 0.0 })
            .collect()
    }

    #[test]
    fn a_drift_of_one_sigma_is_alarmed_within_the_rules_run_length() {
        // From run 40 on (baseline 30), the tyre reads 1σ high. The EWMA (λ 0.1, L 3) signals
        // a 1σ shift after about 9 runs; a chart that raised a false alarm before the drift
        // counts as a miss here.
        let mut delays = Vec::new();
        for seed in 0..300 {
            let chart = control_chart(&series(seed, 100, 1.0, 40), None).expect("chart");
            if let Some(at) = chart.first_alarm.filter(|&a| a >= 40) {
                delays.push(at - 40);
            }
        }
        delays.sort_unstable();
        let alarmed_in_25 = delays.iter().filter(|&&d| d < 25).count();
        assert!(
            alarmed_in_25 >= 240,
            "only {alarmed_in_25} of 300 drifts alarmed within 25 runs"
        );
        let median = delays[delays.len() / 2];
        assert!((5..=14).contains(&median), "median delay {median} runs");
    }

    #[test]
    fn a_stable_tyre_rarely_raises_the_alarm() {
        // 50 runs after a 30-run baseline: with estimated limits the alarm fires in about a
        // fifth of such stretches; under 30 % is asserted.
        let trials = 400;
        let alarmed = (0..trials)
            .filter(|&seed| {
                control_chart(&series(10_000 + seed, 80, 0.0, 80), None)
                    .expect("chart")
                    .alignment_due
            })
            .count();
        assert!(
            alarmed * 100 < 30 * trials as usize,
            "{alarmed} of {trials} stable stretches alarmed"
        );
    }

    #[test]
    fn the_zone_rules_are_the_western_electric_ones() {
        // A flat baseline of alternating ±0.05 (σ = MR̄/1.128 = 0.1/1.128), then patterns.
        let mut v: Vec<f64> = (0..20)
            .map(|i| if i % 2 == 0 { 6.45 } else { 6.55 })
            .collect();
        let sigma = 0.1 / 1.128;
        v.extend([6.5 + 2.5 * sigma, 6.5, 6.5 + 2.5 * sigma]); // 2 of 3 beyond 2σ
        v.extend([6.5 + 3.5 * sigma]); // beyond 3σ: a signal, not yet the alarm
        v.extend([6.5, 6.5 + 4.5 * sigma]); // beyond 4σ: the alarm
        let chart = control_chart(&v, Some(20)).expect("chart");
        assert!((chart.sigma_n_per_kn - sigma).abs() < 1e-12);
        assert!(
            chart.points[22]
                .rules
                .contains(&"two_of_three_beyond_2_sigma".to_owned())
        );
        assert!(
            chart.points[23]
                .rules
                .contains(&"beyond_3_sigma".to_owned())
        );
        assert!(
            !chart.points[23]
                .rules
                .contains(&"beyond_4_sigma".to_owned())
        );
        assert!(
            chart.points[25]
                .rules
                .contains(&"beyond_4_sigma".to_owned())
        );
        assert!(chart.alignment_due);
        assert_eq!(
            control_chart(&v[..5], None),
            Err(ControlError::TooFewRuns { have: 5, need: 30 })
        );
        assert_eq!(control_chart(&[6.5; 30], None), Err(ControlError::NoSpread));
    }
}
