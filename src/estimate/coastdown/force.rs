//! Evaluating the fitted force model: total force F(v) and steady-state Cr(v) with their
//! 95 % bands by the delta method `se = √(gᵀ Σ g)`, `g = ∂F/∂θ`.

use super::{BandPoint, ForceModel};

impl ForceModel {
    fn value(&self, name: &str) -> Option<(usize, f64)> {
        self.names
            .iter()
            .position(|n| n == name)
            .map(|i| (i, self.values[i]))
    }

    /// `value` with the delta-method band of gradient `g` (pairs of index and ∂/∂θ_i).
    fn band(&self, speed_m_s: f64, value: f64, gradient: &[(usize, f64)]) -> BandPoint {
        let var: f64 = gradient
            .iter()
            .map(|&(i, gi)| {
                gradient
                    .iter()
                    .map(|&(j, gj)| gi * gj * self.covariance[i][j])
                    .sum::<f64>()
            })
            .sum();
        let se = var.max(0.0).sqrt();
        let h = self.t_quantile * se;
        BandPoint {
            speed_m_s,
            value,
            std_error: se,
            ci95: [value - h, value + h],
        }
    }

    /// `Σ g_i θ_i` for the linear entries of a gradient.
    fn linear(&self, gradient: &[(usize, f64)]) -> f64 {
        gradient.iter().map(|&(i, g)| g * self.values[i]).sum()
    }

    /// Total resisting force at speed `v` for a run at `load_n` (drum) and, when the
    /// transient was fitted, at time since warm-up `t_since_warmup_s` (omitted: steady
    /// state), with its standard error and 95 % band (delta method).
    pub fn total_force(&self, v: f64, load_n: f64, t_since_warmup_s: Option<f64>) -> BandPoint {
        let mut g: Vec<(usize, f64)> = Vec::new();
        let mut poly = |names: [&str; 3], scale: f64| {
            for (name, x) in names.into_iter().zip([1.0, v, v * v]) {
                if let Some((i, _)) = self.value(name) {
                    g.push((i, scale * x));
                }
            }
        };
        if self.total_is_combined {
            poly(["f0", "f1", "f2"], 1.0);
        } else {
            poly(["a", "b", "c"], load_n);
            poly(["p0", "p1", "p2"], 1.0);
        }
        let mut value = self.linear(&g);
        if let (Some(t), Some((id, d)), Some((it, tau))) =
            (t_since_warmup_s, self.value("d"), self.value("tau_s"))
        {
            let e = (-t / tau).exp();
            value += load_n * d * e;
            g.push((id, load_n * e));
            // ∂(Z d e^(−t/τ))/∂τ = Z d t e^(−t/τ) / τ² (variance only: τ is nonlinear).
            g.push((it, load_n * d * t * e / (tau * tau)));
        }
        self.band(v, value, &g)
    }

    /// Steady-state Cr(v) = A + B v + C v² with its band; `None` when the tyre terms are
    /// not identified (one load without calibration: use [`ForceModel::total_force`] / Z).
    pub fn cr(&self, v: f64) -> Option<BandPoint> {
        let (ia, _) = self.value("a")?;
        let mut g = vec![(ia, 1.0)];
        if let Some((i, _)) = self.value("b") {
            g.push((i, v));
        }
        if let Some((i, _)) = self.value("c") {
            g.push((i, v * v));
        }
        Some(self.band(v, self.linear(&g), &g))
    }
}

/// Total resisting force ± 95 % band over `speeds_m_s`, for plotting (`docs/coastdown.md`).
pub fn force_band(
    model: &ForceModel,
    speeds_m_s: &[f64],
    load_n: f64,
    t_since_warmup_s: Option<f64>,
) -> Vec<BandPoint> {
    speeds_m_s
        .iter()
        .map(|&v| model.total_force(v, load_n, t_since_warmup_s))
        .collect()
}

/// Steady-state Cr(v) ± 95 % band over `speeds_m_s`; apparent `F_total / Z` (flag it)
/// when the tyre terms are not identified.
pub fn cr_band(model: &ForceModel, speeds_m_s: &[f64], load_n: f64) -> Vec<BandPoint> {
    speeds_m_s
        .iter()
        .map(|&v| {
            model.cr(v).unwrap_or_else(|| {
                let f = model.total_force(v, load_n, None);
                let z = if load_n > 0.0 { load_n } else { f64::NAN };
                BandPoint {
                    speed_m_s: v,
                    value: f.value / z,
                    std_error: f.std_error / z,
                    ci95: [f.ci95[0] / z, f.ci95[1] / z],
                }
            })
        })
        .collect()
}
