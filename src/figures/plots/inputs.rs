//! The plain input structs of the plots: what [`crate::figures`] fills in
//! from stored results, in SI units unless a field's name says otherwise.

/// One half-swing of a pendulum run, for [`pendulum_apparent_cr`](super::pendulum_apparent_cr).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SwingPoint {
    /// Half-swing length d: distance rolled between two turning points, in metres.
    pub length_m: f64,
    /// Apparent rolling-resistance coefficient of that half-swing (dimensionless, e.g. 0.0065).
    pub apparent_cr: f64,
}

/// The fitted pendulum model `Cr(d) = Cr1 + ℓ2 / d`, with the 2 × 2 block of the parameter
/// covariance so that the plot can draw a pointwise 95 % confidence band:
/// `Cr(d) ± t_95 · sqrt(var_cr1 + var_l2_m2 / d² + 2 · cov_cr1_l2_m / d)`.
/// Set the variances to `NaN` to draw the curve without a band.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CrCurve {
    /// Steady-state coefficient Cr1 (dimensionless).
    pub cr1: f64,
    /// Transient length ℓ2 = Cr2 · L_cp, in metres.
    pub l2_m: f64,
    /// Variance of Cr1 (dimensionless²).
    pub var_cr1: f64,
    /// Variance of ℓ2, in m².
    pub var_l2_m2: f64,
    /// Covariance of Cr1 and ℓ2, in m (typically strongly negative).
    pub cov_cr1_l2_m: f64,
    /// Two-sided 95 % Student-t quantile for the fit's degrees of freedom (1.96 for many).
    pub t_95: f64,
}

/// One coast-down run for [`coastdown_speed`](super::coastdown_speed); all columns have the
/// length of `time_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct SpeedRun {
    /// Legend text, e.g. `"run 2 (warm, 6 kN)"`.
    pub label: String,
    /// Sample times since the start of the run, in seconds.
    pub time_s: Vec<f64>,
    /// Measured speed at each sample, in m/s (shown in km/h).
    pub measured_speed_m_s: Vec<f64>,
    /// Speed given by the fitted model at each sample, in m/s, if a fit exists.
    pub fitted_speed_m_s: Option<Vec<f64>>,
}

/// The speed residuals of one coast-down run for
/// [`coastdown_residuals`](super::coastdown_residuals); `residual_m_s` has the length of
/// `time_s`.
#[derive(Debug, Clone, PartialEq)]
pub struct ResidualRun {
    /// Legend text, e.g. `"run 1 (4000 N)"`.
    pub label: String,
    /// Sample times since the start of the run, in seconds.
    pub time_s: Vec<f64>,
    /// Measured minus fitted speed at each sample, in m/s (shown in km/h).
    pub residual_m_s: Vec<f64>,
}

/// A fitted force-vs-speed curve of one coast-down run for
/// [`coastdown_force`](super::coastdown_force). `force_n` has the length of `speed_m_s`; `lo_n`
/// and `hi_n` (the pointwise 95 % confidence band) have that length too, or are both empty for
/// a curve without a band.
#[derive(Debug, Clone, PartialEq)]
pub struct ForceCurve {
    /// Legend text, e.g. `"run 1"` or `"road load"`.
    pub label: String,
    /// Speeds at which the curve is evaluated, in m/s (shown in km/h); any order.
    pub speed_m_s: Vec<f64>,
    /// Fitted resistance force at each speed, in newtons.
    pub force_n: Vec<f64>,
    /// Lower end of the 95 % confidence band at each speed, in newtons.
    pub lo_n: Vec<f64>,
    /// Upper end of the 95 % confidence band at each speed, in newtons.
    pub hi_n: Vec<f64>,
}

/// One result in a tyre's history, for [`history`](super::history).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HistoryPoint {
    /// When the run was measured, in seconds since 1970-01-01T00:00:00Z (axis labels in UTC).
    pub time_unix_s: f64,
    /// Steady-state rolling-resistance coefficient, in N/kN (= 1000 · Cr).
    pub value_n_per_kn: f64,
    /// Lower end of its 95 % interval, in N/kN (`NaN` to draw no bar).
    pub lo_n_per_kn: f64,
    /// Upper end of its 95 % interval, in N/kN (`NaN` to draw no bar).
    pub hi_n_per_kn: f64,
}

/// What a history series' values were measured on. Rolling resistance on a flat surface, on
/// a drum's curvature and on a road differ for the same tyre, so [`history`](super::history)
/// draws each surface with its own marker and says so when a chart mixes them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// A flat surface (the rolling pendulum): circles.
    Flat,
    /// A test drum: squares.
    Drum,
    /// A road (vehicle coast-down): triangles.
    Road,
    /// Not known (an external result of another method): diamonds.
    Other,
}

impl Surface {
    /// The surface of a stored method name (`pendulum`, `drum_coastdown`, `vehicle_coastdown`;
    /// anything else is [`Surface::Other`]).
    pub fn of_method(method: &str) -> Surface {
        match method {
            "pendulum" => Surface::Flat,
            "drum_coastdown" => Surface::Drum,
            "vehicle_coastdown" => Surface::Road,
            _ => Surface::Other,
        }
    }
}

/// The history of one method (pendulum, drum, vehicle, external, …) for
/// [`history`](super::history).
#[derive(Debug, Clone, PartialEq)]
pub struct HistorySeries {
    /// Legend text: the method, e.g. `"pendulum"`.
    pub label: String,
    /// What the values were measured on (sets the marker).
    pub surface: Surface,
    /// Results, in any order.
    pub points: Vec<HistoryPoint>,
}
