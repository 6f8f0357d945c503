//! Splitting a session recording into coast-down runs.
//!
//! A session (time, speed; minutes to hours at 1–1000 Hz) holds powered spin-ups, plateaus
//! where the drive holds the test speed, free coast-downs (the speed falls smoothly at
//! 0.05–1 m/s²), standstills and re-accelerations, in any order. [`split_coastdowns`] labels
//! every sample by its local slope and returns the coasting stretches that make good runs for
//! the energy fit (`docs/coastdown.md`), trimmed so that they hold no powered sample.
//!
//! # The local slope
//!
//! At every sample k, a straight line is fitted by least squares to the samples with
//! `|t_j − t_k| ≤ W/2`:
//!
//! ```text
//! b_k = Σ (t_j − t̄)(v_j − v̄) / Σ (t_j − t̄)²        (slope, m/s²)
//! s_k = v̄ + b_k (t_k − t̄)                           (smoothed speed, m/s)
//! ```
//!
//! A fit over a window averages the speed noise instead of differencing it: for white noise
//! σ_v at rate f_s the slope's noise is `σ_b = √12 σ_v / (√f_s W^{3/2})`. The sums are kept
//! while the window slides (O(n) whatever W) and recomputed from scratch about once per window
//! with the origin at the current sample, so that hours of time stamps do not cancel digits.
//!
//! The window is chosen from the data: σ_v from the second differences,
//! `σ_v = 1.4826 · MAD(v_{k+1} − 2 v_k + v_{k−1}) / √6` (robust to the steps at phase
//! changes), and
//!
//! ```text
//! W = (8 √12 σ_v / (a_min √f_s))^{2/3},   clamped to [max(1 s, 10 / f_s), max(that, min_run_s / 2)]
//! ```
//!
//! so the slope noise is at most `a_min / 8`, where `a_min` (0.05 m/s²) is the smallest
//! deceleration that counts as coasting. The lower bound keeps at least ten samples in a
//! window; the upper keeps the transitions sharp against the shortest run.
//!
//! # Labels and phases
//!
//! | label | rule |
//! |---|---|
//! | [`PhaseKind::Stopped`] | `s_k < stopped_speed` (0.2 m/s) and `b_k ≤ a_min/2` |
//! | [`PhaseKind::Coasting`] | `b_k < −a_min/2` |
//! | [`PhaseKind::Accelerating`] | `b_k > a_min/2` |
//! | [`PhaseKind::Powered`] | otherwise: the speed is held, `|b_k| ≤ a_min/2` |
//!
//! The thresholds sit halfway between a held speed (slope 0) and the slowest coast-down
//! (`a_min`), each at least 4 σ_b from both. Consecutive equal labels form phases; a phase
//! shorter than W (the slope passing through the held band while a coast-down turns into a
//! re-acceleration, or a bump) is merged into its longer neighbour.
//!
//! # Runs
//!
//! Each coasting phase becomes a run, trimmed so that it lies inside the true coast-down:
//!
//! - **start** `W/2 + trim_start_s` after the phase's first sample. A window that reaches
//!   W/2 into the coast-down may already be labelled coasting, so the label can start up to
//!   W/2 before the drive let go; `trim_start_s` (1 s) then skips the transient of the release
//!   (clutch or motor drag decaying, the drive's current falling).
//! - **end** `W/2` before the phase's last sample (for the same reason at the other end), and
//!   before the first sample whose smoothed speed is below `speed_floor` (0.5 m/s: near
//!   standstill, speed sensors get coarse and noisy, and the fit's weights fade there anyway).
//! - kept when it lasts at least `min_run_s` (10 s, the shortest section the energy fit keeps)
//!   and its smoothed speed falls by at least `min_drop` (1 m/s). The drop rules out a slowly
//!   sagging plateau that happens to slope below `−a_min/2`, and noise alone cannot hold a
//!   slope of `−a_min/2 ≈ −4 σ_b` for 10 s.
//!
//! [`split_releases`] does the same for a pendulum session (time, angle): see its docs.
//!
//! Data gaps longer than `max_gap_s` (default ten median sample intervals) split the recording:
//! no window, phase or run spans one. Non-finite samples and samples whose time does not
//! increase are skipped (indices in the output still refer to the input arrays).

use std::ops::Range;

/// Options of [`split_coastdowns`]. [`Default`] gives the documented values.
#[derive(Debug, Clone, PartialEq)]
pub struct SplitOptions {
    /// Shortest run kept, s (10).
    pub min_run_s: f64,
    /// Least speed drop over a run, m/s (1).
    pub min_drop_m_s: f64,
    /// a_min: smallest deceleration that counts as coasting, m/s² (0.05).
    pub min_decel_m_s2: f64,
    /// Slope window W, s; `None`: chosen from the noise and rate (module docs).
    pub window_s: Option<f64>,
    /// Skipped after the start of a coasting phase, on top of W/2, s (1).
    pub trim_start_s: f64,
    /// A run ends before the smoothed speed falls below this, m/s (0.5).
    pub speed_floor_m_s: f64,
    /// Below this smoothed speed (and not accelerating) the rig is stopped, m/s (0.2).
    pub stopped_speed_m_s: f64,
    /// A time step longer than this splits the recording, s; `None`: ten median steps.
    pub max_gap_s: Option<f64>,
}

impl Default for SplitOptions {
    fn default() -> Self {
        Self {
            min_run_s: 10.0,
            min_drop_m_s: 1.0,
            min_decel_m_s2: 0.05,
            window_s: None,
            trim_start_s: 1.0,
            speed_floor_m_s: 0.5,
            stopped_speed_m_s: 0.2,
            max_gap_s: None,
        }
    }
}

/// One coast-down run.
#[derive(Debug, Clone, PartialEq)]
pub struct Run {
    /// First input row of the run.
    pub start_index: usize,
    /// One past the last input row of the run.
    pub end_index: usize,
    /// Time of the first row, s.
    pub t0_s: f64,
    /// Time of the last row, s.
    pub t1_s: f64,
    /// Smoothed speed at the first row, m/s.
    pub v_start: f64,
    /// Smoothed speed at the last row, m/s.
    pub v_end: f64,
}

/// What the rig was doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PhaseKind {
    /// Driven at a held speed.
    Powered,
    /// Rolling freely and slowing down.
    Coasting,
    /// Speeding up (driven).
    Accelerating,
    /// At rest.
    Stopped,
}

impl PhaseKind {
    /// The name a session preview lists it under.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Powered => "powered",
            Self::Coasting => "coasting",
            Self::Accelerating => "accelerating",
            Self::Stopped => "stopped",
        }
    }
}

/// One phase: consecutive samples with one label.
#[derive(Debug, Clone, PartialEq)]
pub struct Phase {
    /// The label.
    pub kind: PhaseKind,
    /// Time of the phase's first sample, s.
    pub t0_s: f64,
    /// Time of its last sample, s.
    pub t1_s: f64,
    /// First input row.
    pub start_index: usize,
    /// One past the last input row.
    pub end_index: usize,
}

/// Runs and phases of a session.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Split {
    /// Coast-down runs, in time order.
    pub runs: Vec<Run>,
    /// Every phase, in time order.
    pub phases: Vec<Phase>,
}

/// Splits a session into coast-down runs and phases; see the [module docs](self).
///
/// Invalid samples are skipped and invalid options fall back to their defaults, so any input
/// gives a (possibly empty) split.
#[must_use]
pub fn split_coastdowns(time_s: &[f64], speed: &[f64], opts: &SplitOptions) -> Split {
    let opts = sanitise(opts);
    // Rows used: finite, with time increasing.
    let mut rows = Vec::with_capacity(time_s.len().min(speed.len()));
    for (i, (&t, &v)) in time_s.iter().zip(speed).enumerate() {
        if t.is_finite() && v.is_finite() && rows.last().is_none_or(|&j: &usize| t > time_s[j]) {
            rows.push(i);
        }
    }
    let t: Vec<f64> = rows.iter().map(|&i| time_s[i]).collect();
    let v: Vec<f64> = rows.iter().map(|&i| speed[i]).collect();
    let mut split = Split::default();
    if t.len() < 3 {
        return split;
    }
    let mut steps: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();
    let dt = median(&mut steps);
    let max_gap = opts.max_gap_s.unwrap_or(10.0 * dt);
    let mut start = 0;
    for k in 1..=t.len() {
        if k == t.len() || t[k] - t[k - 1] > max_gap {
            split_block(&t, &v, start..k, dt, &opts, &rows, &mut split);
            start = k;
        }
    }
    split
}

/// Options with every invalid value replaced by its default.
fn sanitise(opts: &SplitOptions) -> SplitOptions {
    let d = SplitOptions::default();
    let pos = |x: f64, def: f64| if x.is_finite() && x > 0.0 { x } else { def };
    let non_neg = |x: f64, def: f64| if x.is_finite() && x >= 0.0 { x } else { def };
    SplitOptions {
        min_run_s: pos(opts.min_run_s, d.min_run_s),
        min_drop_m_s: non_neg(opts.min_drop_m_s, d.min_drop_m_s),
        min_decel_m_s2: pos(opts.min_decel_m_s2, d.min_decel_m_s2),
        window_s: opts.window_s.filter(|w| w.is_finite() && *w > 0.0),
        trim_start_s: non_neg(opts.trim_start_s, d.trim_start_s),
        speed_floor_m_s: non_neg(opts.speed_floor_m_s, d.speed_floor_m_s),
        stopped_speed_m_s: non_neg(opts.stopped_speed_m_s, d.stopped_speed_m_s),
        max_gap_s: opts.max_gap_s.filter(|g| g.is_finite() && *g > 0.0),
    }
}

fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    let (_, &mut mid, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    mid
}

/// Robust white-noise level of `v` from its second differences (module docs).
fn noise_level(v: &[f64]) -> f64 {
    let mut d2: Vec<f64> = v.windows(3).map(|w| w[2] - 2.0 * w[1] + w[0]).collect();
    if d2.is_empty() {
        return 0.0;
    }
    let centre = median(&mut d2);
    let mut dev: Vec<f64> = d2.iter().map(|x| (x - centre).abs()).collect();
    1.4826 * median(&mut dev) / 6.0_f64.sqrt()
}

/// The slope window W, s.
fn window(v: &[f64], dt: f64, opts: &SplitOptions) -> f64 {
    if let Some(w) = opts.window_s {
        return w;
    }
    let fs = 1.0 / dt;
    let sigma = noise_level(v);
    let wanted =
        (8.0 * 12.0_f64.sqrt() * sigma / (opts.min_decel_m_s2 * fs.sqrt())).powf(2.0 / 3.0);
    let lo = 1.0_f64.max(10.0 * dt);
    let hi = lo.max(0.5 * opts.min_run_s);
    if wanted.is_finite() {
        wanted.clamp(lo, hi)
    } else {
        lo
    }
}

/// Window sums about an origin (t_o, v_o): count, Σu, Σu², Σw, Σuw with u = t − t_o, w = v − v_o.
#[derive(Default, Clone, Copy)]
struct Sums {
    n: f64,
    u: f64,
    uu: f64,
    w: f64,
    uw: f64,
}

impl Sums {
    fn add(&mut self, u: f64, w: f64, sign: f64) {
        self.n += sign;
        self.u += sign * u;
        self.uu += sign * u * u;
        self.w += sign * w;
        self.uw += sign * u * w;
    }
}

/// Slope `b_k` and smoothed speed `s_k` of every sample (module docs).
fn local_fits(t: &[f64], v: &[f64], half: f64) -> Vec<(f64, f64)> {
    let n = t.len();
    let mut out = Vec::with_capacity(n);
    let (mut lo, mut hi) = (0, 0);
    let mut sums = Sums::default();
    let mut origin = (t[0], v[0]);
    let mut since = usize::MAX;
    for k in 0..n {
        while hi < n && t[hi] <= t[k] + half {
            sums.add(t[hi] - origin.0, v[hi] - origin.1, 1.0);
            hi += 1;
        }
        while t[lo] < t[k] - half {
            sums.add(t[lo] - origin.0, v[lo] - origin.1, -1.0);
            lo += 1;
        }
        since = since.saturating_add(1);
        if since > hi - lo {
            // Fresh sums about the current sample: the running ones have drifted by one
            // window's worth of additions and their origin is a window away.
            origin = (t[k], v[k]);
            sums = Sums::default();
            for j in lo..hi {
                sums.add(t[j] - origin.0, v[j] - origin.1, 1.0);
            }
            since = 0;
        }
        let mean_u = sums.u / sums.n;
        let sxx = sums.uu - sums.u * mean_u;
        let sxy = sums.uw - sums.w * mean_u;
        let slope = if sxx > 0.0 { sxy / sxx } else { 0.0 };
        let smooth = origin.1 + sums.w / sums.n + slope * (t[k] - origin.0 - mean_u);
        out.push((slope, smooth));
    }
    out
}

/// Labels, phases and runs of one gap-free block `range` of the used rows.
fn split_block(
    t: &[f64],
    v: &[f64],
    range: Range<usize>,
    dt: f64,
    opts: &SplitOptions,
    rows: &[usize],
    split: &mut Split,
) {
    let (t, v) = (&t[range.clone()], &v[range.clone()]);
    let offset = range.start;
    if t.len() < 3 {
        return;
    }
    let w = window(v, dt, opts);
    let fits = local_fits(t, v, 0.5 * w);
    let band = 0.5 * opts.min_decel_m_s2;
    let labels: Vec<PhaseKind> = fits
        .iter()
        .map(|&(b, s)| {
            if s < opts.stopped_speed_m_s && b <= band {
                PhaseKind::Stopped
            } else if b < -band {
                PhaseKind::Coasting
            } else if b > band {
                PhaseKind::Accelerating
            } else {
                PhaseKind::Powered
            }
        })
        .collect();
    let phases = merge_short(segments(&labels), t, w);
    for (kind, r) in &phases {
        split.phases.push(Phase {
            kind: *kind,
            t0_s: t[r.start],
            t1_s: t[r.end - 1],
            start_index: rows[offset + r.start],
            end_index: rows[offset + r.end - 1] + 1,
        });
        if *kind != PhaseKind::Coasting {
            continue;
        }
        let t_start = t[r.start] + 0.5 * w + opts.trim_start_s;
        let t_stop = t[r.end - 1] - 0.5 * w;
        let Some(a) = (r.start..r.end).find(|&k| t[k] >= t_start) else {
            continue;
        };
        let mut b = a;
        // Every resisting force of a free coast-down grows with speed, so its deceleration
        // falls as it slows. A deceleration that grows to over twice its least so far is a
        // brake or a drive pulling back, not coasting: the run ends half a window before it
        // (the window that saw it straddles the change).
        let mut least = f64::INFINITY;
        let mut braked_at = None;
        while b < r.end && t[b] <= t_stop && fits[b].1 >= opts.speed_floor_m_s {
            let decel = -fits[b].0;
            least = least.min(decel);
            if decel > 2.0 * least + band {
                braked_at = Some(t[b]);
                break;
            }
            b += 1;
        }
        if let Some(at) = braked_at {
            while b > a && t[b - 1] > at - 0.5 * w {
                b -= 1;
            }
        }
        // Rows a..b; b is exclusive.
        if b <= a + 1 {
            continue;
        }
        let (v_start, v_end) = (fits[a].1, fits[b - 1].1);
        if t[b - 1] - t[a] >= opts.min_run_s && v_start - v_end >= opts.min_drop_m_s {
            split.runs.push(Run {
                start_index: rows[offset + a],
                end_index: rows[offset + b - 1] + 1,
                t0_s: t[a],
                t1_s: t[b - 1],
                v_start,
                v_end,
            });
        }
    }
}

/// Runs of equal labels.
fn segments(labels: &[PhaseKind]) -> Vec<(PhaseKind, Range<usize>)> {
    let mut out: Vec<(PhaseKind, Range<usize>)> = Vec::new();
    for (k, &label) in labels.iter().enumerate() {
        match out.last_mut() {
            Some((kind, r)) if *kind == label => r.end = k + 1,
            _ => out.push((label, k..k + 1)),
        }
    }
    out
}

/// Merges every phase shorter than `min_s` into its longer neighbour, until none is left (or,
/// for pathological flicker, after a bounded number of passes). A short phase that is not
/// coasting is never given to a coasting neighbour: that would stretch a run over samples that
/// were not seen to slow down (a short plateau between a ramp and a coast-down). With no other
/// neighbour it stays a phase of its own, which at worst splits a coast-down.
fn merge_short(
    mut segs: Vec<(PhaseKind, Range<usize>)>,
    t: &[f64],
    min_s: f64,
) -> Vec<(PhaseKind, Range<usize>)> {
    let span = |r: &Range<usize>| t[r.end - 1] - t[r.start];
    for _ in 0..64 {
        let mut changed = false;
        let mut out: Vec<(PhaseKind, Range<usize>)> = Vec::with_capacity(segs.len());
        let mut k = 0;
        while k < segs.len() {
            let (kind, r) = segs[k].clone();
            let takes = |neighbour: PhaseKind| {
                kind == PhaseKind::Coasting || neighbour != PhaseKind::Coasting
            };
            let left = out
                .last()
                .filter(|(lk, _)| takes(*lk))
                .map(|(_, l)| span(l));
            let right = segs
                .get(k + 1)
                .filter(|(rk, _)| takes(*rk))
                .map(|(_, r)| span(r));
            let short = span(&r) < min_s;
            match (left, right) {
                (l, Some(rr)) if short && l.is_none_or(|l| rr > l) => {
                    let (rk, next) = segs[k + 1].clone();
                    push_joined(&mut out, rk, r.start..next.end);
                    changed = true;
                    k += 2;
                }
                (Some(_), _) if short => {
                    if let Some((_, last)) = out.last_mut() {
                        last.end = r.end;
                    }
                    changed = true;
                    k += 1;
                }
                _ => {
                    push_joined(&mut out, kind, r);
                    k += 1;
                }
            }
        }
        segs = out;
        if !changed {
            break;
        }
    }
    segs
}

/// Appends a phase, joining it to the last one when they have the same kind.
fn push_joined(out: &mut Vec<(PhaseKind, Range<usize>)>, kind: PhaseKind, r: Range<usize>) {
    match out.last_mut() {
        Some((last_kind, last)) if *last_kind == kind => last.end = r.end,
        _ => out.push((kind, r)),
    }
}

/// Options of [`split_releases`]. [`Default`] gives the documented values.
#[derive(Debug, Clone, PartialEq)]
pub struct ReleaseOptions {
    /// Half the peak-to-peak angle below which a window is at rest (or held), rad (0.005,
    /// about 0.3°: above the noise of an inclinometer or encoder, below the last swings that
    /// a fit uses).
    pub rest_angle_rad: f64,
    /// Window of the peak-to-peak test, s (2; should be at least half a swing period).
    pub window_s: f64,
    /// Shortest release kept, s (5).
    pub min_release_s: f64,
    /// Fewest sign changes of the angle (with a hysteresis of `rest_angle_rad`) in a release
    /// (3: a release, a reversal and a return).
    pub min_crossings: usize,
}

impl Default for ReleaseOptions {
    fn default() -> Self {
        Self {
            rest_angle_rad: 0.005,
            window_s: 2.0,
            min_release_s: 5.0,
            min_crossings: 3,
        }
    }
}

/// One release of a pendulum: a stretch of decaying oscillation.
#[derive(Debug, Clone, PartialEq)]
pub struct Release {
    /// First input row.
    pub start_index: usize,
    /// One past the last input row.
    pub end_index: usize,
    /// Time of the first row, s.
    pub t0_s: f64,
    /// Time of the last row, s.
    pub t1_s: f64,
    /// Largest |angle| in the release, rad.
    pub amplitude_rad: f64,
    /// Sign changes of the angle (with hysteresis) in the release.
    pub crossings: usize,
}

/// Splits a pendulum session (time, angle from the hanging position) into releases.
///
/// A sample is **moving** when the angle's peak-to-peak range over the window
/// `|t_j − t_k| ≤ W/2` exceeds `2 · rest_angle_rad`; at rest, or held at the release angle
/// before being let go, the range is only the noise. A maximal moving stretch is a release when,
/// after trimming W/2 at both ends (the window reaches that far into the rest on either side),
/// it lasts at least `min_release_s` and the angle changes sign at least `min_crossings` times
/// (counted with a hysteresis of `rest_angle_rad`, so noise about zero does not count): a
/// knock or a slow drift of the rest angle moves but does not oscillate. The sliding maximum
/// and minimum are kept with monotone queues, O(n). Non-finite samples and samples whose time
/// does not increase are skipped.
#[must_use]
pub fn split_releases(time_s: &[f64], angle_rad: &[f64], opts: &ReleaseOptions) -> Vec<Release> {
    let d = ReleaseOptions::default();
    let pos = |x: f64, def: f64| if x.is_finite() && x > 0.0 { x } else { def };
    let rest = pos(opts.rest_angle_rad, d.rest_angle_rad);
    let half = 0.5 * pos(opts.window_s, d.window_s);
    let min_len = pos(opts.min_release_s, d.min_release_s);
    let mut rows: Vec<usize> = Vec::with_capacity(time_s.len().min(angle_rad.len()));
    for (i, (&t, &a)) in time_s.iter().zip(angle_rad).enumerate() {
        if t.is_finite() && a.is_finite() && rows.last().is_none_or(|&j| t > time_s[j]) {
            rows.push(i);
        }
    }
    let t: Vec<f64> = rows.iter().map(|&i| time_s[i]).collect();
    let a: Vec<f64> = rows.iter().map(|&i| angle_rad[i]).collect();
    let moving = sliding_range(&t, &a, half)
        .into_iter()
        .map(|range| range > 2.0 * rest)
        .collect::<Vec<_>>();
    let mut out = Vec::new();
    let mut k = 0;
    while k < t.len() {
        if !moving[k] {
            k += 1;
            continue;
        }
        let start = k;
        while k < t.len() && moving[k] {
            k += 1;
        }
        let (t_a, t_b) = (t[start] + half, t[k - 1] - half);
        let Some(first) = (start..k).find(|&j| t[j] >= t_a) else {
            continue;
        };
        let last = (first..k)
            .take_while(|&j| t[j] <= t_b)
            .last()
            .unwrap_or(first);
        if t[last] - t[first] < min_len {
            continue;
        }
        let mut crossings = 0;
        // Side of the last sample beyond the hysteresis band: None before the first.
        let mut side: Option<bool> = None;
        let mut amplitude = 0.0_f64;
        for &x in &a[first..=last] {
            amplitude = amplitude.max(x.abs());
            if x.abs() > rest {
                let positive = x > 0.0;
                if side.is_some_and(|s| s != positive) {
                    crossings += 1;
                }
                side = Some(positive);
            }
        }
        if crossings >= opts.min_crossings {
            out.push(Release {
                start_index: rows[first],
                end_index: rows[last] + 1,
                t0_s: t[first],
                t1_s: t[last],
                amplitude_rad: amplitude,
                crossings,
            });
        }
    }
    out
}

/// `max − min` of `x` over `|t_j − t_k| ≤ half` for every k, with monotone queues.
fn sliding_range(t: &[f64], x: &[f64], half: f64) -> Vec<f64> {
    use std::collections::VecDeque;
    let n = t.len();
    let (mut maxq, mut minq) = (VecDeque::<usize>::new(), VecDeque::<usize>::new());
    let mut hi = 0;
    let mut out = Vec::with_capacity(n);
    for k in 0..n {
        while hi < n && t[hi] <= t[k] + half {
            while maxq.back().is_some_and(|&j| x[j] <= x[hi]) {
                maxq.pop_back();
            }
            maxq.push_back(hi);
            while minq.back().is_some_and(|&j| x[j] >= x[hi]) {
                minq.pop_back();
            }
            minq.push_back(hi);
            hi += 1;
        }
        while maxq.front().is_some_and(|&j| t[j] < t[k] - half) {
            maxq.pop_front();
        }
        while minq.front().is_some_and(|&j| t[j] < t[k] - half) {
            minq.pop_front();
        }
        let range = match (maxq.front(), minq.front()) {
            (Some(&i), Some(&j)) => x[i] - x[j],
            _ => 0.0,
        };
        out.push(range);
    }
    out
}

#[cfg(test)]
mod tests {
    //! An independent session simulator: a scripted sequence of standstills, powered ramps and
    //! plateaus, and free coast-downs under `dv/dt = −(a + b v + c v²)` plus a release transient,
    //! integrated with RK4, sampled and noised. It knows the true coasting windows.

    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal};

    const KMH: f64 = 1.0 / 3.6;
    const FLOOR: f64 = 0.5;

    #[derive(Clone, Copy)]
    enum Step {
        /// Hold the current speed for a duration (a standstill when at rest).
        Hold(f64),
        /// Drive at a constant acceleration (signed) to a target speed.
        Ramp(f64, f64),
        /// Coast under (a, b, c) down to a speed (0: to a stop).
        Coast([f64; 3], f64),
    }

    struct Session {
        t: Vec<f64>,
        v: Vec<f64>,
        /// True coasting windows: (release, end of coasting, floor crossing or end).
        coasts: Vec<(f64, f64, f64)>,
        kinds: Vec<PhaseKind>,
    }

    fn rk4(f: impl Fn(f64, f64) -> f64, t: f64, v: f64, h: f64) -> f64 {
        let k1 = f(t, v);
        let k2 = f(t + 0.5 * h, v + 0.5 * h * k1);
        let k3 = f(t + 0.5 * h, v + 0.5 * h * k2);
        let k4 = f(t + h, v + h * k3);
        v + h / 6.0 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
    }

    fn simulate(script: &[Step], fs: f64, sigma: f64, seed: u64) -> Session {
        let h = (1.0 / fs).min(0.01);
        let every = ((1.0 / fs) / h).round().max(1.0) as usize;
        let mut tt = Vec::new();
        let mut vv = Vec::new();
        let mut coasts = Vec::new();
        let mut kinds: Vec<PhaseKind> = Vec::new();
        let (mut t, mut v, mut step) = (0.0_f64, 0.0_f64, 0usize);
        let mut record = |t: f64, v: f64, step: &mut usize| {
            if step.is_multiple_of(every) {
                tt.push(t);
                vv.push(v);
            }
            *step += 1;
        };
        for &s in script {
            match s {
                Step::Hold(d) => {
                    kinds.push(if v > 0.0 {
                        PhaseKind::Powered
                    } else {
                        PhaseKind::Stopped
                    });
                    let end = t + d;
                    while t < end {
                        record(t, v, &mut step);
                        t += h;
                    }
                }
                Step::Ramp(acc, target) => {
                    kinds.push(PhaseKind::Accelerating);
                    while (acc > 0.0 && v < target) || (acc < 0.0 && v > target) {
                        record(t, v, &mut step);
                        v += acc * h;
                        if (acc > 0.0 && v > target) || (acc < 0.0 && v < target) {
                            v = target;
                        }
                        t += h;
                    }
                }
                Step::Coast([a, b, c], v_end) => {
                    kinds.push(PhaseKind::Coasting);
                    let release = t;
                    // The drive lets go: a drag transient of 0.3 m/s² decaying in 0.3 s.
                    let law = |tl: f64, v: f64| -(a + b * v + c * v * v) - 0.3 * (-tl / 0.3).exp();
                    let mut floor_at = None;
                    while v > v_end && v > 0.0 {
                        record(t, v, &mut step);
                        v = rk4(law, t - release, v, h).max(0.0);
                        t += h;
                        if floor_at.is_none() && v < FLOOR {
                            floor_at = Some(t);
                        }
                    }
                    coasts.push((release, t, floor_at.unwrap_or(t)));
                    if v <= 0.0 {
                        v = 0.0;
                        kinds.push(PhaseKind::Stopped);
                    }
                }
            }
        }
        kinds.dedup();
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma).unwrap();
        for x in &mut vv {
            *x += noise.sample(&mut rng);
        }
        Session {
            t: tt,
            v: vv,
            coasts,
            kinds,
        }
    }

    /// 80, 60 and 100 km/h plateaus, each coast-down with its own law; the first re-engages
    /// at 8 m/s (before standstill), the second stops, the third re-engages at 3 m/s.
    fn three_coastdowns() -> Vec<Step> {
        vec![
            Step::Hold(5.0),
            Step::Ramp(1.5, 80.0 * KMH),
            Step::Hold(10.0),
            Step::Coast([0.15, 0.004, 0.0004], 8.0),
            Step::Ramp(1.0, 60.0 * KMH),
            Step::Hold(15.0),
            Step::Coast([0.25, 0.002, 0.0002], 0.0),
            Step::Hold(10.0),
            Step::Ramp(2.0, 100.0 * KMH),
            Step::Hold(20.0),
            Step::Coast([0.10, 0.006, 0.0003], 3.0),
            Step::Ramp(1.0, 10.0),
            Step::Hold(5.0),
        ]
    }

    fn assert_runs(session: &Session, split: &Split, coverage: f64) {
        assert_eq!(split.runs.len(), session.coasts.len(), "{:#?}", split.runs);
        for (run, &(t0, end, floor)) in split.runs.iter().zip(&session.coasts) {
            // Inside the true coasting window; covering `coverage` of its part above the
            // speed floor (the run stops there by design).
            assert!(
                run.t0_s >= t0 && run.t1_s <= end,
                "run {run:?} outside [{t0}, {end}]"
            );
            let covered = (run.t1_s - run.t0_s) / (floor - t0);
            assert!(
                covered >= coverage,
                "run {run:?} covers {covered:.3} of [{t0}, {floor}]"
            );
            assert!(run.v_end >= FLOOR - 0.05, "{run:?}");
            assert!(run.start_index < run.end_index && run.end_index <= session.t.len());
            assert!(run.v_start > run.v_end + 1.0);
        }
    }

    #[test]
    fn three_coastdowns_at_100_hz() {
        for seed in 0..4 {
            let s = simulate(&three_coastdowns(), 100.0, 0.01, seed);
            let split = split_coastdowns(&s.t, &s.v, &SplitOptions::default());
            assert_runs(&s, &split, 0.90);
            let kinds: Vec<PhaseKind> = split.phases.iter().map(|p| p.kind).collect();
            assert_eq!(kinds, s.kinds, "{:#?}", split.phases);
            // Phases tile the recording.
            assert!(
                split
                    .phases
                    .windows(2)
                    .all(|p| p[0].end_index == p[1].start_index)
            );
        }
    }

    #[test]
    fn three_coastdowns_at_1000_hz_and_10_hz() {
        for fs in [1000.0, 10.0] {
            let s = simulate(&three_coastdowns(), fs, 0.01, 5);
            let split = split_coastdowns(&s.t, &s.v, &SplitOptions::default());
            assert_runs(&s, &split, 0.90);
            let kinds: Vec<PhaseKind> = split.phases.iter().map(|p| p.kind).collect();
            assert_eq!(kinds, s.kinds, "at {fs} Hz: {:#?}", split.phases);
        }
    }

    #[test]
    fn three_coastdowns_at_1_hz() {
        // Ten samples per window make W = 10 s: the runs lose W/2 + 1 s at the start and W/2
        // at the end, so 70 % coverage is what 1 Hz can give.
        let s = simulate(&three_coastdowns(), 1.0, 0.01, 6);
        let split = split_coastdowns(&s.t, &s.v, &SplitOptions::default());
        assert_runs(&s, &split, 0.70);
    }

    #[test]
    fn noisier_speed_still_gives_three_runs() {
        let s = simulate(&three_coastdowns(), 100.0, 0.05, 7);
        let split = split_coastdowns(&s.t, &s.v, &SplitOptions::default());
        assert_runs(&s, &split, 0.85);
    }

    #[test]
    fn powered_phases_alone_give_no_run() {
        let script = [
            Step::Hold(5.0),
            Step::Ramp(1.0, 80.0 * KMH),
            Step::Hold(60.0),
            Step::Ramp(0.5, 100.0 * KMH),
            Step::Hold(60.0),
            Step::Ramp(2.0, 120.0 * KMH),
            Step::Hold(30.0),
        ];
        let mut s = simulate(&script, 100.0, 0.01, 8);
        // A speed controller's slow ripple and sag on the plateaus.
        for (t, v) in s.t.iter().zip(&mut s.v) {
            *v += 0.02 * (0.3 * t).sin() - 0.002 * t;
        }
        let split = split_coastdowns(&s.t, &s.v, &SplitOptions::default());
        assert!(split.runs.is_empty(), "{:#?}", split.runs);
        assert!(
            split.phases.iter().all(|p| p.kind != PhaseKind::Coasting),
            "{:#?}",
            split.phases
        );
    }

    #[test]
    fn noise_alone_never_makes_a_run() {
        let mut rng = StdRng::seed_from_u64(9);
        for (fs, minutes, level, sigma) in [
            (100.0, 60.0, 20.0, 0.01),
            (100.0, 20.0, 20.0, 0.1),
            (1000.0, 5.0, 25.0, 0.05),
            (1.0, 120.0, 15.0, 0.02),
            (100.0, 10.0, 0.0, 0.01),
        ] {
            let n = (minutes * 60.0 * fs) as usize;
            let noise = Normal::new(0.0, sigma).unwrap();
            let t: Vec<f64> = (0..n).map(|k| k as f64 / fs).collect();
            let v: Vec<f64> = (0..n).map(|_| level + noise.sample(&mut rng)).collect();
            let split = split_coastdowns(&t, &v, &SplitOptions::default());
            assert!(
                split.runs.is_empty(),
                "{fs} Hz σ {sigma}: {:#?}",
                split.runs
            );
        }
    }

    #[test]
    fn a_gap_in_the_data_splits_a_run() {
        let s = simulate(&three_coastdowns(), 100.0, 0.01, 10);
        let (t0, t1, _) = s.coasts[0];
        let cut = 0.5 * (t0 + t1);
        let (t, v): (Vec<f64>, Vec<f64>) =
            s.t.iter()
                .zip(&s.v)
                .filter(|&(&t, _)| !(cut..cut + 3.0).contains(&t))
                .map(|(&t, &v)| (t, v))
                .unzip();
        let split = split_coastdowns(&t, &v, &SplitOptions::default());
        assert!(
            split.runs.iter().all(|r| r.t1_s < cut || r.t0_s > cut),
            "{:#?}",
            split.runs
        );
    }

    #[test]
    fn bad_samples_are_skipped_and_indices_refer_to_the_input() {
        let s = simulate(&three_coastdowns(), 100.0, 0.01, 11);
        let (mut t, mut v) = (s.t.clone(), s.v.clone());
        for k in (100..t.len()).step_by(997) {
            v[k] = f64::NAN;
        }
        t[5000] = t[4999]; // a repeated time stamp
        let split = split_coastdowns(&t, &v, &SplitOptions::default());
        assert_eq!(split.runs.len(), 3);
        for run in &split.runs {
            assert!((t[run.start_index] - run.t0_s).abs() < 1e-12);
            assert!((t[run.end_index - 1] - run.t1_s).abs() < 1e-12);
        }
    }

    /// A pendulum session: rest, held at θ0 for 3 s, released into `θ0 e^(−t/τ) cos(2π t / T)`
    /// until the envelope falls under 2 mrad, where it sticks at 0; three releases.
    /// Returns (t, angle, true (release, stick) windows).
    fn pendulum_session(seed: u64) -> (Vec<f64>, Vec<f64>, Vec<(f64, f64)>) {
        let fs = 200.0;
        let noise = Normal::new(0.0, 0.0005).unwrap();
        let mut rng = StdRng::seed_from_u64(seed);
        let (mut t, mut a, mut truth) = (Vec::new(), Vec::new(), Vec::new());
        let mut now = 0.0;
        let mut push = |now: &mut f64, x: f64, t: &mut Vec<f64>, a: &mut Vec<f64>| {
            t.push(*now);
            a.push(x + noise.sample(&mut rng));
            *now += 1.0 / fs;
        };
        for (theta0, tau, period) in [(0.10, 8.0, 2.0), (0.06, 12.0, 2.1), (0.15, 6.0, 1.9)] {
            let rest_end = now + 10.0;
            while now < rest_end {
                push(&mut now, 0.0, &mut t, &mut a);
            }
            let held_end = now + 3.0;
            while now < held_end {
                push(&mut now, theta0, &mut t, &mut a);
            }
            let release = now;
            loop {
                let s = now - release;
                let env: f64 = theta0 * (-s / tau).exp();
                if env < 0.002 {
                    break;
                }
                push(
                    &mut now,
                    env * (std::f64::consts::TAU * s / period).cos(),
                    &mut t,
                    &mut a,
                );
            }
            truth.push((release, now));
        }
        let end = now + 10.0;
        while now < end {
            push(&mut now, 0.0, &mut t, &mut a);
        }
        (t, a, truth)
    }

    #[test]
    fn three_releases_are_found() {
        let (t, a, truth) = pendulum_session(12);
        let releases = split_releases(&t, &a, &ReleaseOptions::default());
        assert_eq!(releases.len(), 3, "{releases:#?}");
        for (r, &(t0, t1)) in releases.iter().zip(&truth) {
            // Starts within a window of the release, ends before the stick.
            assert!(
                r.t0_s >= t0 && r.t0_s <= t0 + 2.0,
                "{r:?} against [{t0}, {t1}]"
            );
            assert!(r.t1_s <= t1, "{r:?} against [{t0}, {t1}]");
            assert!(
                (r.t1_s - r.t0_s) >= 0.7 * (t1 - t0),
                "{r:?} against [{t0}, {t1}]"
            );
            assert!(r.crossings >= 10);
        }
    }

    #[test]
    fn rest_noise_and_a_knock_are_not_releases() {
        let mut rng = StdRng::seed_from_u64(13);
        let noise = Normal::new(0.0, 0.001).unwrap();
        let t: Vec<f64> = (0..200_000).map(|k| k as f64 / 200.0).collect();
        let mut a: Vec<f64> = t.iter().map(|_| noise.sample(&mut rng)).collect();
        // A knock: one 0.05 rad spike decaying in 0.2 s, and a slow drift of the rest angle.
        for (x, &tt) in a.iter_mut().zip(&t) {
            if (100.0..101.0).contains(&tt) {
                *x += 0.05 * (-(tt - 100.0) / 0.2).exp();
            }
            *x += 0.02 * (tt / 300.0).sin();
        }
        assert!(split_releases(&t, &a, &ReleaseOptions::default()).is_empty());
    }

    proptest! {
        #[test]
        fn releases_never_panic(
            t in proptest::collection::vec(proptest::num::f64::ANY, 0..300),
            a in proptest::collection::vec(proptest::num::f64::ANY, 0..300),
            window in proptest::num::f64::ANY,
        ) {
            let opts = ReleaseOptions { window_s: window, ..ReleaseOptions::default() };
            let _ = split_releases(&t, &a, &opts);
        }

        #[test]
        fn arbitrary_input_never_panics(
            t in proptest::collection::vec(proptest::num::f64::ANY, 0..300),
            v in proptest::collection::vec(proptest::num::f64::ANY, 0..300),
            window in proptest::option::of(proptest::num::f64::ANY),
            min_run in proptest::num::f64::ANY,
        ) {
            let opts = SplitOptions { window_s: window, min_run_s: min_run, ..SplitOptions::default() };
            let _ = split_coastdowns(&t, &v, &opts);
        }

        #[test]
        fn runs_are_well_formed(
            steps in proptest::collection::vec(0.001f64..0.5, 3..600),
            v in proptest::collection::vec(-5.0f64..40.0, 3..600),
        ) {
            let t: Vec<f64> = steps.iter().scan(0.0, |acc, s| { *acc += s; Some(*acc) }).collect();
            let split = split_coastdowns(&t, &v, &SplitOptions { min_run_s: 0.5, ..SplitOptions::default() });
            let n = t.len().min(v.len());
            for run in &split.runs {
                prop_assert!(run.start_index < run.end_index && run.end_index <= n);
                prop_assert!(run.t0_s <= run.t1_s);
            }
        }
    }
}
