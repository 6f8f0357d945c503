//! Mark (encoder or trigger) times to angular speed.
//!
//! A drum or wheel DAQ logs the time `t_i` at which each of `N` marks per revolution passed a
//! sensor. Each interval between consecutive marks spans the angle `θ = 2π / N`, so
//!
//! ```text
//! per interval:     ω_i = θ / (t_{i+1} − t_i)          at  (t_i + t_{i+1}) / 2
//! per revolution:   ω_i = 2π / (t_{i+N} − t_i)         at  (t_i + t_{i+N}) / 2
//! ```
//!
//! Both are mean speeds over their window. For a speed linear in time the mean over a window
//! equals the speed at the window's mid-time exactly, and the error for a smooth coast-down is
//! `ω'' Δ² / 24`, far below the timing jitter.
//!
//! # Why per revolution when N > 1
//!
//! A real encoder disc has pitch error: mark `m` sits at `2π m / N + ε_m` instead of `2π m / N`.
//! A single interval then spans `θ + ε_{m+1} − ε_m`, and `ω_i` carries a relative error of the
//! order of the pitch error (often 0.1–2 %), repeating once per revolution. Over a full
//! revolution (`i` to `i + N`) the same mark starts and ends the window, the `ε` cancel
//! exactly, and only the timing jitter remains. So [`SpeedMethod::PerRevolution`] (a sliding
//! window, one value per mark) is the default for `N > 1`. It smooths over one revolution,
//! which is harmless while the speed changes by well under 1 % per revolution.
//!
//! # Repairs
//!
//! Every interval is judged by its **ratio** `r_j = Δt_j · ω_ref(t_mid,j) / θ`: the number of
//! mark pitches it spans at the *local reference speed* `ω_ref`. The reference comes from the
//! neighbouring intervals (up to `h` on each side, the interval itself excluded) as a
//! resistant line: Tukey's two-group line through (median time, median speed) of the
//! intervals before and of those after (or, at a segment's edge, of the far and near halves of
//! the one side), evaluated at the interval's mid-time. Medians make it robust to the few bad
//! intervals it is meant to find; the line makes it follow a trend, so a coast-down (speed
//! falling by 0.1–1 %/s, or linearly to a stop) or a spin-up is never flagged: for a speed
//! linear in time the line is exact, where a plain median of neighbouring intervals would drift
//! by half the window's change and, near a stop where intervals grow quickly, would call the
//! last turns "missed marks". The reference is computed twice: first from every interval's
//! `θ/Δt`, then from `kθ/Δt` of the intervals that look like `k` whole pitches, so a missed
//! mark in the neighbourhood does not pull the reference.
//!
//! With the tolerance `τ` ([`MarkOptions::ratio_tolerance`], 0.2):
//!
//! | ratio | verdict |
//! |---|---|
//! | `|r − 1| ≤ τ` | normal |
//! | `|r − k| ≤ τ`, `2 ≤ k ≤ 1 + max_missed_per_gap` | `k − 1` missed marks: split into `k` equal sub-intervals |
//! | `r < 1 − τ`, and it with the next pieces (or with the previous normal interval) sums to `1 ± τ` | spurious marks: removed |
//! | otherwise (e.g. 1.5, or a gap of more than `1 + max_missed_per_gap` pitches) | refused |
//!
//! Why these numbers: `τ = 0.2` leaves a guard band of 0.6 pitch between "one pitch" (≤ 1.2)
//! and "two pitches" (≥ 1.8), where nothing is guessed; pitch error (a few %), timing jitter
//! (µs against ms) and the reference's error (< 1 % on a coast-down) all stay far inside 0.2.
//! A gap of up to 4 pitches is filled because the speed changes by much less than 1 % over it,
//! so equal sub-intervals put the inserted marks within a few % of a pitch of the truth; a
//! longer dropout is refused because, at `|r − k| ≤ 0.2`, a larger k is a 5 % judgement of a
//! reference that was never meant to be that precise. A spurious mark splitting one interval
//! is removed when the pieces add up to one pitch; when a short piece could close with either
//! neighbour (a contact bounce right after or before a real mark) the pairing closest to one
//! pitch is taken: the two choices differ by the bounce's length, so either is harmless.
//!
//! Each repair relies on clean neighbours, so two repairs with fewer than
//! `min_clean_between` (2) normal intervals between them are refused as a run of bad marks,
//! and so is a trace where more than `max_repair_fraction` (5 %) of the marks needed repair:
//! then the sensor or its threshold is at fault, not a stray pulse, and no repair is trusted.
//!
//! # Time resets and standstills
//!
//! Time that goes backwards (a counter wrap, a DAQ restart) is refused with the row, unless
//! [`MarkOptions::counter_wrap_s`] is given: then the wrap period is added to every later time
//! and a [`RepairKind::TimeReset`] is recorded (the interval across the wrap is then judged
//! like any other, so a DAQ restart mistaken for a wrap is still caught).
//!
//! A very long interval (more than `1 + max_missed_per_gap + τ` pitches) is a **standstill**,
//! not a dropout, when the trend of the marks before it reaches zero speed before the gap ends
//! and the trend after it starts from zero within the gap (a side without marks counts as
//! agreeing). The trace is then split there, no speed is reported across the stop, and each
//! stretch is cleaned on its own; stretches of fewer than 8 intervals are too short to judge and
//! give no speed. A long gap at speed is a dropout and is refused.

use std::f64::consts::TAU;
use std::fmt;

/// Fewest intervals in a stretch between standstills that is cleaned and reported.
const MIN_SEGMENT_INTERVALS: usize = 8;
/// Fewest marks in a whole trace.
const MIN_MARKS: usize = 3;

/// How speed is formed from the cleaned marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SpeedMethod {
    /// `ω = θ / Δt` over every interval: best time resolution, carries the disc's pitch error.
    PerInterval,
    /// `ω = 2π / (t_{i+N} − t_i)` over every full revolution: pitch error cancels.
    PerRevolution,
}

/// Options of [`speed_from_marks`]. [`MarkOptions::new`] fills the defaults.
#[derive(Debug, Clone, PartialEq)]
pub struct MarkOptions {
    /// Marks per revolution, N ≥ 1.
    pub marks_per_rev: u32,
    /// `None`: [`SpeedMethod::PerRevolution`] when N > 1, else [`SpeedMethod::PerInterval`].
    pub method: Option<SpeedMethod>,
    /// τ: how far an interval's ratio may be from a whole number of pitches (0.2).
    pub ratio_tolerance: f64,
    /// Most marks missed in one gap that are filled in (3).
    pub max_missed_per_gap: u32,
    /// Most spurious marks inside one interval that are removed (2).
    pub max_spurious_per_interval: u32,
    /// Fewest normal intervals between two repairs (2).
    pub min_clean_between: u32,
    /// Largest share of marks (missed plus spurious) that may be repaired (0.05).
    pub max_repair_fraction: f64,
    /// Intervals on each side forming the reference; `None`: `clamp(2N, 8, 64)` (at least two
    /// revolutions, so the pitch pattern averages out, and bounded for fine encoders).
    pub reference_half_width: Option<usize>,
    /// Period of the time counter, s (e.g. 2³² µs = 4294.967296 s); `None`: a backwards step
    /// is refused.
    pub counter_wrap_s: Option<f64>,
}

impl MarkOptions {
    /// Defaults for `marks_per_rev` marks per revolution.
    #[must_use]
    pub fn new(marks_per_rev: u32) -> Self {
        Self {
            marks_per_rev,
            method: None,
            ratio_tolerance: 0.2,
            max_missed_per_gap: 3,
            max_spurious_per_interval: 2,
            min_clean_between: 2,
            max_repair_fraction: 0.05,
            reference_half_width: None,
            counter_wrap_s: None,
        }
    }

    /// The speed method in force.
    #[must_use]
    pub fn speed_method(&self) -> SpeedMethod {
        self.method.unwrap_or(if self.marks_per_rev > 1 {
            SpeedMethod::PerRevolution
        } else {
            SpeedMethod::PerInterval
        })
    }

    fn half_width(&self) -> usize {
        let n = usize::try_from(self.marks_per_rev).unwrap_or(usize::MAX);
        self.reference_half_width
            .unwrap_or_else(|| n.saturating_mul(2).clamp(8, 64))
            .max(2)
    }
}

impl Default for MarkOptions {
    fn default() -> Self {
        Self::new(1)
    }
}

/// What a repair did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RepairKind {
    /// `count` marks were missing before the row; as many were inserted, equally spaced.
    Missed {
        /// Marks inserted.
        count: u32,
    },
    /// The row was an extra mark and was removed.
    Spurious,
    /// Time went backwards at the row; the counter period was added from there on.
    TimeReset,
}

impl RepairKind {
    /// The name the trace summary lists it under.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Missed { .. } => "missed",
            Self::Spurious => "spurious",
            Self::TimeReset => "time_reset",
        }
    }
}

/// One repair, at the input row `index`.
#[derive(Debug, Clone, PartialEq)]
pub struct Repair {
    /// What was done.
    pub kind: RepairKind,
    /// Input row: the mark after the gap (missed), the removed mark (spurious) or the first
    /// mark after the reset.
    pub index: usize,
    /// Time of that row on the output's time axis (after any counter unwrap), s.
    pub time_s: f64,
    /// A sentence for the report.
    pub note: String,
}

/// Angular speed from the cleaned marks.
#[derive(Debug, Clone, PartialEq)]
pub struct Speed {
    /// Mid-times of the windows, s (after any counter unwrap), increasing.
    pub time_s: Vec<f64>,
    /// Mean angular speed over each window, rad/s.
    pub omega_rad_s: Vec<f64>,
    /// Every repair made, in row order.
    pub repairs: Vec<Repair>,
}

/// Why the marks were refused, at the input row `index`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct MarkProblem {
    /// Input row (0 for a problem of the whole log).
    pub index: usize,
    /// The problem is with the whole log (too few marks, too many repairs, an option), not
    /// with the row.
    pub whole: bool,
    /// What is wrong and what to do.
    pub message: String,
}

impl fmt::Display for MarkProblem {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "row {}: {}", self.index, self.message)
    }
}

fn problem(index: usize, message: impl Into<String>) -> MarkProblem {
    MarkProblem {
        index,
        whole: false,
        message: message.into(),
    }
}

/// A problem of the whole log.
fn whole(message: impl Into<String>) -> MarkProblem {
    MarkProblem {
        index: 0,
        whole: true,
        message: message.into(),
    }
}

/// A cleaned mark: its time and whether it was inserted into a gap.
#[derive(Debug, Clone, Copy)]
struct Mark {
    t: f64,
    inserted: bool,
}

/// Angular speed from mark times; see the [module docs](self) for the rules.
///
/// # Errors
///
/// Every problem found, each with the input row and what to do: invalid options, non-finite
/// times, too few marks, time going backwards (without `counter_wrap_s`), intervals that are
/// not a whole number of pitches, dropouts too long to fill, runs of bad marks, or too many
/// repairs.
pub fn speed_from_marks(times_s: &[f64], opts: &MarkOptions) -> Result<Speed, Vec<MarkProblem>> {
    check_options(opts)?;
    let problems: Vec<MarkProblem> = times_s
        .iter()
        .enumerate()
        .filter(|(_, t)| !t.is_finite())
        .map(|(i, t)| problem(i, format!("time {t} is not a number: fix or drop the row")))
        .collect();
    if !problems.is_empty() {
        return Err(problems);
    }
    if times_s.len() < MIN_MARKS {
        return Err(vec![whole(format!(
            "{} marks: at least {MIN_MARKS} are needed for a speed",
            times_s.len()
        ))]);
    }
    let (t, mut repairs) = unwrap_resets(times_s, opts)?;
    let theta = TAU / f64::from(opts.marks_per_rev);
    let h = opts.half_width();
    let d: Vec<f64> = t.windows(2).map(|w| w[1] - w[0]).collect();

    let mut problems = Vec::new();
    let mut events = Vec::new();
    let mut segments = Vec::new();
    for range in stretches(&t, &d, theta, h, opts) {
        if range.len() < MIN_SEGMENT_INTERVALS {
            // Too short to form a reference: a few turns at the very start or end of a
            // spin-up or stop, below any speed a fit uses.
            continue;
        }
        let cleaned = clean_stretch(&t, &d, range, theta, h, opts);
        problems.extend(cleaned.problems);
        repairs.extend(cleaned.repairs);
        events.extend(cleaned.events);
        segments.push(cleaned.marks);
    }
    repairs.sort_by_key(|r| r.index);
    events.sort_unstable();

    // Runs of bad marks: each repair trusts its neighbours, so two events need clean
    // intervals between them.
    let gap = usize::try_from(opts.min_clean_between).unwrap_or(usize::MAX);
    for pair in events.windows(2) {
        let (prev, next) = (pair[0], pair[1]);
        if next.0 < prev.1.saturating_add(1).saturating_add(gap) {
            problems.push(problem(
                next.0 + 1,
                format!(
                    "bad marks from row {} to row {}: fewer than {gap} clean intervals between \
                     two repairs, so neither can be trusted; check the sensor there or cut the \
                     trace",
                    prev.0 + 1,
                    next.1 + 1
                ),
            ));
        }
    }
    let repaired: u64 = repairs
        .iter()
        .map(|r| match r.kind {
            RepairKind::Missed { count } => u64::from(count),
            RepairKind::Spurious => 1,
            RepairKind::TimeReset => 0,
        })
        .sum();
    let share = repaired as f64 / times_s.len() as f64;
    if share > opts.max_repair_fraction {
        problems.extend(
            repairs
                .iter()
                .filter(|r| r.kind != RepairKind::TimeReset)
                .map(|r| problem(r.index, format!("would need repair: {}", r.note))),
        );
        problems.push(whole(format!(
            "{repaired} of {} marks ({:.1} %) need repair, more than {:.1} %: the sensor's \
                 threshold, gap or wiring is at fault; fix it rather than trust the repairs",
            times_s.len(),
            100.0 * share,
            100.0 * opts.max_repair_fraction
        )));
    }
    if !problems.is_empty() {
        problems.sort_by_key(|p| p.index);
        return Err(problems);
    }

    let n_rev = usize::try_from(opts.marks_per_rev).unwrap_or(usize::MAX);
    let mut time = Vec::new();
    let mut omega = Vec::new();
    for marks in &segments {
        match opts.speed_method() {
            SpeedMethod::PerInterval => {
                for w in marks.windows(2) {
                    push_speed(&mut time, &mut omega, w[0].t, w[1].t, theta);
                }
            }
            SpeedMethod::PerRevolution => {
                for (a, b) in marks.iter().zip(marks.iter().skip(n_rev)) {
                    // An inserted mark sits where equal spacing puts it, off by the disc's
                    // pitch error: a window ending on one would bring back the error the
                    // revolution is meant to cancel. The other N − 1 windows cover that turn.
                    if !a.inserted && !b.inserted {
                        push_speed(&mut time, &mut omega, a.t, b.t, TAU);
                    }
                }
            }
        }
    }
    if time.is_empty() {
        return Err(vec![whole(format!(
            "no stretch of at least {MIN_SEGMENT_INTERVALS} intervals (and one revolution) \
                 between standstills: record longer"
        ))]);
    }
    Ok(Speed {
        time_s: time,
        omega_rad_s: omega,
        repairs,
    })
}

fn push_speed(time: &mut Vec<f64>, omega: &mut Vec<f64>, t0: f64, t1: f64, angle: f64) {
    let dt = t1 - t0;
    if dt > 0.0 {
        time.push(t0 + 0.5 * dt);
        omega.push(angle / dt);
    }
}

fn check_options(opts: &MarkOptions) -> Result<(), Vec<MarkProblem>> {
    let mut problems = Vec::new();
    if opts.marks_per_rev == 0 {
        problems.push(whole("marks_per_rev must be at least 1"));
    }
    if !(opts.ratio_tolerance > 0.0 && opts.ratio_tolerance < 0.5) {
        // At 0.5 or more "one pitch" and "two pitches" overlap.
        problems.push(whole("ratio_tolerance must be in (0, 0.5)"));
    }
    if !(0.0..=1.0).contains(&opts.max_repair_fraction) {
        problems.push(whole("max_repair_fraction must be in [0, 1]"));
    }
    if let Some(p) = opts.counter_wrap_s
        && !(p.is_finite() && p > 0.0)
    {
        problems.push(whole("counter_wrap_s must be a positive number of seconds"));
    }
    if problems.is_empty() {
        Ok(())
    } else {
        Err(problems)
    }
}

/// Adds the counter period after each backwards step (when known), else refuses it.
fn unwrap_resets(
    times: &[f64],
    opts: &MarkOptions,
) -> Result<(Vec<f64>, Vec<Repair>), Vec<MarkProblem>> {
    let mut out: Vec<f64> = Vec::with_capacity(times.len());
    let mut repairs = Vec::new();
    let mut problems = Vec::new();
    let mut offset = 0.0;
    for (i, &raw) in times.iter().enumerate() {
        let mut t = raw + offset;
        if let Some(&prev) = out.last()
            && t < prev
        {
            match opts.counter_wrap_s {
                Some(period) if t + period >= prev => {
                    offset += period;
                    t += period;
                    repairs.push(Repair {
                        kind: RepairKind::TimeReset,
                        index: i,
                        time_s: t,
                        note: format!(
                            "time went back by {:.6} s at row {i}: counter wrap, {period} s added \
                             from here on",
                            prev - (raw + offset - period)
                        ),
                    });
                }
                _ => problems.push(problem(
                    i,
                    format!(
                        "time goes backwards by {:.6} s (from {prev} to {t}): a counter wrap (give \
                         counter_wrap_s) or a DAQ restart (split the trace at this row)",
                        prev - t
                    ),
                )),
            }
        }
        out.push(t);
    }
    if problems.is_empty() {
        Ok((out, repairs))
    } else {
        Err(problems)
    }
}

fn median(values: &mut [f64]) -> f64 {
    let n = values.len();
    if n == 0 {
        return f64::NAN;
    }
    let (_, &mut hi, _) = values.select_nth_unstable_by(n / 2, f64::total_cmp);
    if n % 2 == 1 {
        hi
    } else {
        let lo = values[..n / 2]
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max);
        0.5 * (lo + hi)
    }
}

/// (median time, median speed) of a group of (t, ω) points.
fn anchor(points: &[(f64, f64)], buf: &mut Vec<f64>) -> (f64, f64) {
    buf.clear();
    buf.extend(points.iter().map(|p| p.0));
    let t = median(buf);
    buf.clear();
    buf.extend(points.iter().map(|p| p.1));
    (t, median(buf))
}

/// Tukey's two-group resistant line through the anchors of `a` and `b`, evaluated at `t`.
fn line_at(a: &[(f64, f64)], b: &[(f64, f64)], t: f64, buf: &mut Vec<f64>) -> f64 {
    let (ta, wa) = anchor(a, buf);
    let (tb, wb) = anchor(b, buf);
    if tb - ta > 0.0 {
        wa + (wb - wa) * (t - ta) / (tb - ta)
    } else {
        f64::NAN
    }
}

/// A one-sided line: the far and near halves of `side` (in time order), at `t`.
fn side_line_at(side: &[(f64, f64)], t: f64, buf: &mut Vec<f64>) -> f64 {
    let half = side.len() / 2;
    line_at(&side[..half], &side[half..], t, buf)
}

/// ω_ref for every interval from its neighbours' valid ω (NaN = not usable), the interval
/// itself excluded; see the module docs.
fn reference_speeds(mid: &[f64], omega: &[f64], h: usize) -> Vec<f64> {
    let n = mid.len();
    let mut left = Vec::with_capacity(h);
    let mut right = Vec::with_capacity(h);
    let mut buf = Vec::with_capacity(2 * h);
    let usable = |i: usize| omega[i].is_finite() && omega[i] > 0.0;
    (0..n)
        .map(|j| {
            left.clear();
            right.clear();
            left.extend(
                (j.saturating_sub(h)..j)
                    .filter(|&i| usable(i))
                    .map(|i| (mid[i], omega[i])),
            );
            right.extend(
                (j + 1..n.min(j.saturating_add(h).saturating_add(1)))
                    .filter(|&i| usable(i))
                    .map(|i| (mid[i], omega[i])),
            );
            let line = if left.len() >= 2 && right.len() >= 2 {
                line_at(&left, &right, mid[j], &mut buf)
            } else if left.len() >= 4 {
                side_line_at(&left, mid[j], &mut buf)
            } else if right.len() >= 4 {
                side_line_at(&right, mid[j], &mut buf)
            } else {
                f64::NAN
            };
            if line.is_finite() && line > 0.0 {
                line
            } else {
                // No trend to follow (too few neighbours, or a line through zero): the plain
                // median of the neighbours' speeds.
                buf.clear();
                buf.extend(left.iter().chain(right.iter()).map(|p| p.1));
                median(&mut buf)
            }
        })
        .collect()
}

/// Splits the intervals into stretches between standstills (ranges of interval indices).
fn stretches(
    t: &[f64],
    d: &[f64],
    theta: f64,
    h: usize,
    opts: &MarkOptions,
) -> Vec<std::ops::Range<usize>> {
    let n = d.len();
    let long = 1.0 + f64::from(opts.max_missed_per_gap) + opts.ratio_tolerance;
    let omega: Vec<f64> = d
        .iter()
        .map(|&x| if x > 0.0 { theta / x } else { f64::NAN })
        .collect();
    let mut buf = Vec::with_capacity(2 * h);
    let mut side = Vec::with_capacity(h);
    let mut out = Vec::new();
    let mut start = 0;
    for j in 0..n {
        buf.clear();
        let lo = j.saturating_sub(h);
        let hi = n.min(j.saturating_add(h).saturating_add(1));
        buf.extend((lo..hi).filter(|&i| i != j && d[i] > 0.0).map(|i| d[i]));
        let typical = median(&mut buf);
        // A NaN typical (no positive neighbours) is never a standstill.
        let is_long = d[j] > long * typical;
        if !is_long {
            continue;
        }
        // Before: does the trend reach zero speed before the gap ends?
        side.clear();
        side.extend(
            (lo.max(start)..j)
                .filter(|&i| omega[i].is_finite())
                .map(|i| (t[i] + 0.5 * d[i], omega[i])),
        );
        let stops = side.len() < 2 || side_line_at(&side, t[j + 1], &mut buf) <= 0.0;
        // After: does the trend start from zero within the gap?
        side.clear();
        side.extend(
            (j + 1..hi)
                .filter(|&i| omega[i].is_finite())
                .map(|i| (t[i] + 0.5 * d[i], omega[i])),
        );
        let starts = side.len() < 2 || side_line_at(&side, t[j], &mut buf) <= 0.0;
        if stops && starts {
            out.push(start..j);
            start = j + 1;
        }
    }
    out.push(start..n);
    out
}

/// The marks, repairs and problems of one stretch.
struct Cleaned {
    marks: Vec<Mark>,
    repairs: Vec<Repair>,
    /// (first, last) interval index of each repair, for the run-of-bad-marks check.
    events: Vec<(usize, usize)>,
    problems: Vec<MarkProblem>,
}

/// Ratios `r = Δt ω_ref / θ` of the intervals `range` (indexed from its start), in two
/// passes: the second reference uses only intervals that the first judged to be whole
/// pitches, at `kθ/Δt` (module docs).
fn ratios(
    t: &[f64],
    d: &[f64],
    range: std::ops::Range<usize>,
    theta: f64,
    h: usize,
    opts: &MarkOptions,
) -> Vec<f64> {
    let tol = opts.ratio_tolerance;
    let max_k = 1.0 + f64::from(opts.max_missed_per_gap);
    let dl = &d[range.clone()];
    let mid: Vec<f64> = range.map(|j| t[j] + 0.5 * d[j]).collect();
    let first: Vec<f64> = dl
        .iter()
        .map(|&x| if x > 0.0 { theta / x } else { f64::NAN })
        .collect();
    let ref1 = reference_speeds(&mid, &first, h);
    let second: Vec<f64> = dl
        .iter()
        .zip(&ref1)
        .map(|(&x, &w)| {
            let r = x * w / theta;
            let k = r.round();
            if x > 0.0 && r.is_finite() && (1.0..=max_k).contains(&k) && (r - k).abs() <= tol {
                k * theta / x
            } else {
                f64::NAN
            }
        })
        .collect();
    let ref2 = reference_speeds(&mid, &second, h);
    dl.iter().zip(&ref2).map(|(&x, &w)| x * w / theta).collect()
}

/// Cleans the intervals `range` (global interval indices; interval j runs from mark j to
/// j + 1): keeps normal ones, fills gaps, removes spurious marks, records what it cannot do.
fn clean_stretch(
    t: &[f64],
    d: &[f64],
    range: std::ops::Range<usize>,
    theta: f64,
    h: usize,
    opts: &MarkOptions,
) -> Cleaned {
    let r = ratios(t, d, range.clone(), theta, h, opts);
    let tol = opts.ratio_tolerance;
    let max_gap = opts.max_missed_per_gap;
    let max_extra = usize::try_from(opts.max_spurious_per_interval).unwrap_or(usize::MAX);
    let (s, n) = (range.start, range.len());
    let mut out = Cleaned {
        marks: vec![Mark {
            t: t[s],
            inserted: false,
        }],
        repairs: Vec::new(),
        events: Vec::new(),
        problems: Vec::new(),
    };
    let real = |t: f64| Mark { t, inserted: false };
    // Whether the last interval kept was a normal, untouched one (it may then absorb a short
    // piece that follows it).
    let mut prev_normal = false;
    let mut i = 0;
    while i < n {
        let j = s + i;
        let ri = r[i];
        if !ri.is_finite() {
            out.problems.push(problem(
                j + 1,
                "the interval ending at this row cannot be judged (no usable neighbours): cut the \
                 trace here",
            ));
        } else if (ri - 1.0).abs() <= tol {
            out.marks.push(real(t[j + 1]));
            prev_normal = true;
            i += 1;
            continue;
        } else if ri > 1.0 {
            let k = ri.round();
            if k >= 2.0 && k <= 1.0 + f64::from(max_gap) && (ri - k).abs() <= tol {
                // k ≤ 1 + max_gap, so the cast is exact.
                let k_u = k as u32;
                for m in 1..k_u {
                    out.marks.push(Mark {
                        t: t[j] + d[j] * f64::from(m) / k,
                        inserted: true,
                    });
                }
                out.marks.push(real(t[j + 1]));
                out.repairs.push(Repair {
                    kind: RepairKind::Missed { count: k_u - 1 },
                    index: j + 1,
                    time_s: t[j + 1],
                    note: format!(
                        "interval of {:.6} s before row {} is {ri:.2} pitches: {} missed mark(s) \
                         inserted at equal spacing",
                        d[j],
                        j + 1,
                        k_u - 1
                    ),
                });
                out.events.push((j, j));
                prev_normal = false;
                i += 1;
                continue;
            }
            let message = if ri > 1.0 + f64::from(max_gap) + tol {
                format!(
                    "dropout of {:.6} s ({ri:.1} pitches) while turning: more than {max_gap} \
                     missed marks are not filled in; cut the trace here or check the sensor",
                    d[j]
                )
            } else {
                format!(
                    "interval of {:.6} s before this row is {ri:.2} pitches, not a whole number \
                     (± {tol}): a skipping or misplaced mark; check the sensor or cut the trace \
                     here",
                    d[j]
                )
            };
            out.problems.push(problem(j + 1, message));
        } else {
            // A short piece: close it with the following pieces, or with the normal interval
            // before it, whichever comes nearer to one pitch.
            let mut sum = ri;
            let mut m = i;
            while sum < 1.0 - tol && m + 1 < n && m - i < max_extra {
                m += 1;
                sum += r[m];
            }
            let forward = (m > i && (sum - 1.0).abs() <= tol).then_some((sum - 1.0).abs());
            let backward = (prev_normal && i > 0)
                .then(|| (r[i - 1] + ri - 1.0).abs())
                .filter(|&dev| dev <= tol);
            match (backward, forward) {
                (Some(b), f) if f.is_none_or(|f| b < f) => {
                    // Mark j is the extra one: drop it and close the interval at j + 1.
                    out.marks.pop();
                    out.marks.push(real(t[j + 1]));
                    out.repairs.push(spurious(j, t[j], ri));
                    out.events.push((j - 1, j));
                    prev_normal = false;
                    i += 1;
                    continue;
                }
                (_, Some(_)) => {
                    out.repairs
                        .extend((j + 1..=s + m).map(|extra| spurious(extra, t[extra], ri)));
                    out.marks.push(real(t[s + m + 1]));
                    out.events.push((j, s + m));
                    prev_normal = false;
                    i = m + 1;
                    continue;
                }
                _ => out.problems.push(problem(
                    j + 1,
                    format!(
                        "short interval ({ri:.2} pitches) that its neighbours do not complete to \
                         one pitch: more than {max_extra} extra marks, or an extra mark next to \
                         a missed one; check the sensor or cut the trace here"
                    ),
                )),
            }
        }
        // Refused: keep the mark so that later intervals are still judged.
        out.marks.push(real(t[j + 1]));
        prev_normal = false;
        i += 1;
    }
    out
}

fn spurious(index: usize, time_s: f64, piece: f64) -> Repair {
    Repair {
        kind: RepairKind::Spurious,
        index,
        time_s,
        note: format!(
            "extra mark at row {index} splits one pitch (a piece of {piece:.2} pitches): removed"
        ),
    }
}

#[cfg(test)]
mod tests {
    //! An independent simulator: a drum with a known ω(t), its angle integrated in closed form,
    //! each mark time found by bisection on the angle, plus timing jitter and pitch error. None
    //! of the module's maths is reused.

    use super::*;
    use proptest::prelude::*;
    use rand::SeedableRng;
    use rand::rngs::StdRng;
    use rand_distr::{Distribution, Normal};

    /// A coast-down `ω(t) = ω0 − a t − b t²`, valid while ω > 0.
    #[derive(Clone, Copy)]
    struct Coast {
        w0: f64,
        a: f64,
        b: f64,
    }

    impl Coast {
        fn omega(&self, t: f64) -> f64 {
            self.w0 - self.a * t - self.b * t * t
        }
        fn angle(&self, t: f64) -> f64 {
            self.w0 * t - 0.5 * self.a * t * t - self.b * t * t * t / 3.0
        }
    }

    /// Times at which the angle `angle(t)` (non-decreasing on [0, t_end]) passes the marks
    /// `2π m / N + pitch[m mod N] + φ0`, by bisection to 1e-13 s, then jitter of `sigma_s`.
    fn mark_times(
        angle: impl Fn(f64) -> f64,
        n: u32,
        pitch: &[f64],
        t_end: f64,
        sigma_s: f64,
        seed: u64,
    ) -> Vec<f64> {
        let phi0 = 0.3;
        let total = angle(t_end);
        let mut out = Vec::new();
        let mut lo = 0.0;
        for m in 0.. {
            let target = TAU * f64::from(m) / f64::from(n) + pitch[(m % n) as usize] + phi0;
            if target >= total {
                break;
            }
            let (mut a, mut b) = (lo, t_end);
            while b - a > 1e-13 {
                let c = 0.5 * (a + b);
                if angle(c) < target { a = c } else { b = c }
            }
            out.push(0.5 * (a + b));
            lo = 0.5 * (a + b);
        }
        let mut rng = StdRng::seed_from_u64(seed);
        let noise = Normal::new(0.0, sigma_s).unwrap();
        for t in &mut out {
            *t += noise.sample(&mut rng);
        }
        out
    }

    const PITCH4: [f64; 4] = [0.0, 0.010, -0.008, 0.005];
    const DRUM: Coast = Coast {
        w0: 25.0,
        a: 0.1,
        b: 0.0003,
    };

    fn drum_marks(n: u32, pitch: &[f64], seed: u64) -> Vec<f64> {
        mark_times(|t| DRUM.angle(t), n, pitch, 120.0, 1e-6, seed)
    }

    /// Every ω within `rel` of the truth at its mid-time.
    fn assert_speed(speed: &Speed, truth: impl Fn(f64) -> f64, rel: f64) {
        assert!(!speed.time_s.is_empty());
        for (&t, &w) in speed.time_s.iter().zip(&speed.omega_rad_s) {
            let w_true = truth(t);
            assert!(
                (w - w_true).abs() <= rel * w_true,
                "at {t} s: ω {w} against {w_true} (rel {:.2e})",
                (w - w_true) / w_true
            );
        }
    }

    fn kinds(speed: &Speed) -> Vec<(RepairKind, usize)> {
        speed.repairs.iter().map(|r| (r.kind, r.index)).collect()
    }

    /// Removes `count` marks after row `row` and returns the row (in the new list) of the mark
    /// that ends the gap.
    fn delete(marks: &mut Vec<f64>, row: usize, count: usize) -> usize {
        marks.drain(row + 1..row + 1 + count);
        row + 1
    }

    /// Inserts an extra mark at `frac` of the interval after `row`; returns its row.
    fn insert(marks: &mut Vec<f64>, row: usize, frac: f64) -> usize {
        let t = marks[row] + frac * (marks[row + 1] - marks[row]);
        marks.insert(row + 1, t);
        row + 1
    }

    #[test]
    fn clean_single_mark_drum_needs_no_repair() {
        for seed in 0..5 {
            let marks = drum_marks(1, &[0.0], seed);
            let speed = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap();
            assert!(speed.repairs.is_empty(), "{:?}", speed.repairs);
            assert_eq!(speed.time_s.len(), marks.len() - 1);
            // Jitter 1 µs on intervals ≥ 0.25 s: ~6e-6; 1e-4 is > 10 σ.
            assert_speed(&speed, |t| DRUM.omega(t), 1e-4);
        }
    }

    #[test]
    fn per_revolution_cancels_pitch_error() {
        let marks = drum_marks(4, &PITCH4, 7);
        let speed = speed_from_marks(&marks, &MarkOptions::new(4)).unwrap();
        assert!(speed.repairs.is_empty(), "{:?}", speed.repairs);
        assert_eq!(speed.time_s.len(), marks.len() - 4);
        assert_speed(&speed, |t| DRUM.omega(t), 1e-4);
        // The same marks per interval carry the ~1 % pitch error.
        let opts = MarkOptions {
            method: Some(SpeedMethod::PerInterval),
            ..MarkOptions::new(4)
        };
        let per_interval = speed_from_marks(&marks, &opts).unwrap();
        let worst = per_interval
            .time_s
            .iter()
            .zip(&per_interval.omega_rad_s)
            .map(|(&t, &w)| ((w - DRUM.omega(t)) / DRUM.omega(t)).abs())
            .fold(0.0, f64::max);
        assert!(
            worst > 5e-3,
            "pitch error should show per interval: {worst}"
        );
    }

    #[test]
    fn no_false_repairs_over_many_clean_coastdowns() {
        let mut rng = StdRng::seed_from_u64(42);
        for seed in 0..24 {
            let w0 = rand::Rng::random_range(&mut rng, 8.0..60.0);
            // Deceleration 0.1–1 %/s of the start speed, plus a quadratic part.
            let a = w0 * rand::Rng::random_range(&mut rng, 0.001..0.01);
            let b = a * rand::Rng::random_range(&mut rng, 0.0..0.01);
            let coast = Coast { w0, a, b };
            let n = [1, 4, 60][seed % 3];
            let pitch: Vec<f64> = (0..n)
                .map(|_| rand::Rng::random_range(&mut rng, -0.02..0.02) * TAU / f64::from(n))
                .collect();
            let t_end = if n == 60 { 20.0 } else { 60.0 };
            let marks = mark_times(|t| coast.angle(t), n, &pitch, t_end, 1e-6, seed as u64);
            let speed = speed_from_marks(&marks, &MarkOptions::new(n)).unwrap();
            assert!(speed.repairs.is_empty(), "seed {seed}: {:?}", speed.repairs);
            assert_speed(&speed, |t| coast.omega(t), 1e-3);
        }
    }

    #[test]
    fn missed_and_spurious_marks_are_repaired_at_their_rows() {
        let mut marks = drum_marks(1, &[0.0], 3);
        // Work from the end so the earlier rows stay where they are; then the rows of the
        // repairs are known in the corrupted list.
        let mut expected = Vec::new();
        let r = insert(&mut marks, 280, 0.35);
        expected.push((RepairKind::Spurious, r));
        let r = delete(&mut marks, 230, 2); // double miss
        expected.push((RepairKind::Missed { count: 2 }, r));
        let r = insert(&mut marks, 150, 0.7);
        expected.push((RepairKind::Spurious, r));
        let r = delete(&mut marks, 90, 1);
        expected.push((RepairKind::Missed { count: 1 }, r));
        let r = insert(&mut marks, 40, 0.5);
        expected.push((RepairKind::Spurious, r));
        let r = delete(&mut marks, 3, 1); // near the start: a one-sided reference
        expected.push((RepairKind::Missed { count: 1 }, r));
        // Rows after a later edit moved; fix the expected rows by recomputing from the front.
        expected.reverse();
        let mut shift: isize = 0;
        let mut fixed = Vec::new();
        for (kind, row) in expected {
            fixed.push((kind, (row as isize + shift) as usize));
            shift += match kind {
                RepairKind::Missed { count } => -(count as isize),
                _ => 1,
            };
        }
        let speed = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap();
        assert_eq!(kinds(&speed), fixed);
        // Inside a filled gap every sub-interval gets the gap's mean speed, off from the truth
        // by at most a · (gap / 2) ≈ 0.04 rad/s: 0.5 % covers it; elsewhere 1e-4 would.
        assert_speed(&speed, |t| DRUM.omega(t), 5e-3);
        let exact = speed
            .time_s
            .iter()
            .zip(&speed.omega_rad_s)
            .filter(|&(&t, &w)| (w - DRUM.omega(t)).abs() <= 1e-4 * DRUM.omega(t))
            .count();
        assert!(
            exact + 6 >= speed.time_s.len(),
            "{exact} of {}",
            speed.time_s.len()
        );
    }

    #[test]
    fn repairs_with_pitch_error_keep_the_per_revolution_speed_exact() {
        let mut marks = drum_marks(4, &PITCH4, 11);
        assert!(marks.len() > 1000);
        let mut edits = vec![
            (900, 'm', 1),
            (700, 's', 0),
            (500, 'm', 2),
            (300, 's', 0),
            (100, 'm', 1),
        ];
        let mut expected = Vec::new();
        // Edits from the back; rows before an edit do not move.
        for &(row, what, count) in &edits {
            match what {
                'm' => expected.push((
                    RepairKind::Missed {
                        count: count as u32,
                    },
                    delete(&mut marks, row, count),
                )),
                _ => expected.push((RepairKind::Spurious, insert(&mut marks, row, 0.4))),
            }
        }
        edits.reverse();
        expected.reverse();
        let mut shift: isize = 0;
        for e in &mut expected {
            e.1 = (e.1 as isize + shift) as usize;
            shift += match e.0 {
                RepairKind::Missed { count } => -(count as isize),
                _ => 1,
            };
        }
        let speed = speed_from_marks(&marks, &MarkOptions::new(4)).unwrap();
        assert_eq!(kinds(&speed), expected);
        // Windows ending on an inserted mark are dropped, so every value is a true revolution.
        assert_speed(&speed, |t| DRUM.omega(t), 1e-4);
    }

    #[test]
    fn a_contact_bounce_is_removed() {
        let mut marks = drum_marks(1, &[0.0], 5);
        let bounce = marks[120] + 20e-6;
        marks.insert(121, bounce);
        let speed = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap();
        assert_eq!(speed.repairs.len(), 1, "{:?}", speed.repairs);
        assert_eq!(speed.repairs[0].kind, RepairKind::Spurious);
        assert!([120, 121].contains(&speed.repairs[0].index));
        assert_speed(&speed, |t| DRUM.omega(t), 1e-3);
    }

    #[test]
    fn an_interval_of_one_and_a_half_pitches_is_refused() {
        let mut marks = drum_marks(1, &[0.0], 2);
        // Rows 101 and 102 replaced by one mark at 1.5 pitches after row 100.
        let t = marks[100] + 1.5 * (marks[101] - marks[100]);
        marks.splice(101..103, [t]);
        let problems = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap_err();
        assert!(problems.iter().any(|p| p.index == 101), "{problems:?}");
        assert!(
            problems.iter().all(|p| (100..=103).contains(&p.index)),
            "{problems:?}"
        );
        assert!(
            problems[0].message.contains("not a whole number"),
            "{problems:?}"
        );
    }

    #[test]
    fn a_long_dropout_at_speed_is_refused() {
        let mut marks = drum_marks(1, &[0.0], 4);
        let row = delete(&mut marks, 60, 10);
        let problems = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap_err();
        assert_eq!(problems.len(), 1, "{problems:?}");
        assert_eq!(problems[0].index, row);
        assert!(problems[0].message.contains("dropout"), "{problems:?}");
    }

    #[test]
    fn a_run_of_bad_marks_is_refused() {
        let mut marks = drum_marks(1, &[0.0], 6);
        delete(&mut marks, 82, 1);
        insert(&mut marks, 80, 0.5);
        let problems = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap_err();
        assert!(
            problems
                .iter()
                .any(|p| p.message.contains("clean intervals")),
            "{problems:?}"
        );
    }

    #[test]
    fn too_many_repairs_are_refused() {
        let mut marks = drum_marks(1, &[0.0], 8);
        for row in (10..300).rev().step_by(12) {
            delete(&mut marks, row, 1);
        }
        let problems = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap_err();
        assert!(
            problems.iter().any(|p| p.message.contains("need repair")),
            "{problems:?}"
        );
    }

    #[test]
    fn a_counter_wrap_is_refused_or_unwrapped() {
        let clean = drum_marks(1, &[0.0], 9);
        let period = 4294.967296;
        let mut marks = clean.clone();
        for t in &mut marks[150..] {
            *t -= period;
        }
        let problems = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap_err();
        assert_eq!(problems.len(), 1);
        assert_eq!(problems[0].index, 150);
        assert!(problems[0].message.contains("backwards"));

        let opts = MarkOptions {
            counter_wrap_s: Some(period),
            ..MarkOptions::new(1)
        };
        let speed = speed_from_marks(&marks, &opts).unwrap();
        assert_eq!(kinds(&speed), vec![(RepairKind::TimeReset, 150)]);
        // Adding the period back costs a few ulps of 4000 s: 1e-12 s.
        assert_speed(&speed, |t| DRUM.omega(t), 1e-4);
    }

    #[test]
    fn a_stop_and_restart_is_a_standstill_not_a_dropout() {
        // Coast linearly to a stop at 20 s, stand until 50 s, spin up at 0.5 rad/s² to 70 s.
        let omega = |t: f64| {
            if t < 20.0 {
                10.0 - 0.5 * t
            } else if t < 50.0 {
                0.0
            } else {
                0.5 * (t - 50.0)
            }
        };
        let angle = |t: f64| {
            let stop = 10.0 * 20.0 - 0.25 * 400.0;
            if t < 20.0 {
                10.0 * t - 0.25 * t * t
            } else if t < 50.0 {
                stop
            } else {
                stop + 0.25 * (t - 50.0) * (t - 50.0)
            }
        };
        let marks = mark_times(angle, 1, &[0.0], 70.0, 1e-6, 1);
        let speed = speed_from_marks(&marks, &MarkOptions::new(1)).unwrap();
        assert!(speed.repairs.is_empty(), "{:?}", speed.repairs);
        assert!(speed.time_s.iter().all(|&t| !(20.0..50.0).contains(&t)));
        assert_speed(&speed, omega, 1e-3);
    }

    #[test]
    fn bad_inputs_are_refused_with_their_rows() {
        assert!(speed_from_marks(&[0.0, 1.0], &MarkOptions::new(1)).is_err());
        assert!(speed_from_marks(&[0.0, 1.0, 2.0, 3.0], &MarkOptions::new(0)).is_err());
        let problems = speed_from_marks(&[0.0, f64::NAN, 2.0, f64::INFINITY], &MarkOptions::new(1))
            .unwrap_err();
        assert_eq!(
            problems.iter().map(|p| p.index).collect::<Vec<_>>(),
            vec![1, 3]
        );
    }

    proptest! {
        #[test]
        fn arbitrary_input_never_panics(
            times in proptest::collection::vec(proptest::num::f64::ANY, 0..200),
            n in 0u32..12,
            wrap in proptest::option::of(proptest::num::f64::ANY),
        ) {
            let opts = MarkOptions { counter_wrap_s: wrap, ..MarkOptions::new(n) };
            let _ = speed_from_marks(&times, &opts);
        }

        #[test]
        fn sorted_noisy_input_never_panics(
            steps in proptest::collection::vec(0.0f64..2.0, 0..300),
            n in 1u32..8,
        ) {
            let times: Vec<f64> = steps.iter().scan(0.0, |acc, s| { *acc += s; Some(*acc) }).collect();
            if let Ok(speed) = speed_from_marks(&times, &MarkOptions::new(n)) {
                prop_assert!(speed.omega_rad_s.iter().all(|w| w.is_finite() && *w > 0.0));
                prop_assert!(speed.time_s.windows(2).all(|w| w[1] >= w[0]));
            }
        }
    }
}
