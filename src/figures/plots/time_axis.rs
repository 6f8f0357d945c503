//! The time axis of the history chart: calendar-aligned ticks in UTC and their labels. The
//! calendar itself (month lengths, leap years, years before 1970) is jiff's.

use jiff::civil::{Date, DateTime, Weekday};
use jiff::tz::TimeZone;
use jiff::{RoundMode, Timestamp, TimestampRound, ToSpan, Unit};

/// 0001-01-01T00:00:00Z: times before it cannot be labelled with a four-digit year.
pub(super) const MIN_UNIX_S: f64 = -62_135_596_800.0;
/// 9999-12-30T00:00:00Z: jiff's timestamps end on 9999-12-30 (so that every instant is a
/// valid civil time at every UTC offset); this is their last midnight.
pub(super) const MAX_UNIX_S: f64 = 253_402_128_000.0;

/// The step chosen is the finest that leaves at most this many steps in the range. Successive
/// candidate steps differ by at most 3.5 × (two days to a week), so the range always holds
/// more than 6 / 3.5 ≈ 1.7 of the chosen steps: a tick at least, and two to seven for the
/// spans the tests sweep, from a minute to millennia.
const MAX_STEPS: f64 = 6.0;

/// Nominal month length for choosing a step (a Gregorian year / 12 is 30.436875 days).
const MONTH_S: f64 = 30.44 * 86_400.0;

/// The spacing of the ticks of a time axis, each aligned to the calendar in UTC.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum TimeStep {
    /// Every `n` seconds on the minute's multiples of `n` (`n` divides 60).
    Seconds(i64),
    /// Every `n` minutes on the hour's multiples of `n` (`n` divides 60).
    Minutes(i64),
    /// Every `n` hours on the day's multiples of `n` (`n` divides 24).
    Hours(i64),
    /// Every midnight.
    Day,
    /// The odd days of each month but the month's last, so that ticks are two or three days
    /// apart and never one (their labels would collide).
    TwoDays,
    /// Mondays (ISO 8601 weeks).
    Week,
    /// The 1st and the 15th of each month.
    HalfMonth,
    /// The 1st of every `n`-th month from January (`n` divides 12).
    Months(i8),
    /// 1 January of the years divisible by `n`.
    Years(i16),
}

/// The candidate steps, finest first.
const STEPS: [TimeStep; 35] = [
    TimeStep::Seconds(1),
    TimeStep::Seconds(2),
    TimeStep::Seconds(5),
    TimeStep::Seconds(10),
    TimeStep::Seconds(15),
    TimeStep::Seconds(30),
    TimeStep::Minutes(1),
    TimeStep::Minutes(2),
    TimeStep::Minutes(5),
    TimeStep::Minutes(10),
    TimeStep::Minutes(15),
    TimeStep::Minutes(30),
    TimeStep::Hours(1),
    TimeStep::Hours(2),
    TimeStep::Hours(3),
    TimeStep::Hours(6),
    TimeStep::Hours(12),
    TimeStep::Day,
    TimeStep::TwoDays,
    TimeStep::Week,
    TimeStep::HalfMonth,
    TimeStep::Months(1),
    TimeStep::Months(2),
    TimeStep::Months(3),
    TimeStep::Months(6),
    TimeStep::Years(1),
    TimeStep::Years(2),
    TimeStep::Years(5),
    TimeStep::Years(10),
    TimeStep::Years(20),
    TimeStep::Years(50),
    TimeStep::Years(100),
    TimeStep::Years(200),
    TimeStep::Years(500),
    TimeStep::Years(1000),
];

impl TimeStep {
    /// The finest step with at most [`MAX_STEPS`] steps in `span_s` seconds.
    fn for_span(span_s: f64) -> TimeStep {
        STEPS
            .into_iter()
            .find(|s| span_s / s.nominal_s() <= MAX_STEPS)
            .unwrap_or(TimeStep::Years(1000))
    }

    /// Typical length of the step in seconds (months and years vary; this only picks a step).
    fn nominal_s(self) -> f64 {
        match self {
            TimeStep::Seconds(n) => n as f64,
            TimeStep::Minutes(n) => n as f64 * 60.0,
            TimeStep::Hours(n) => n as f64 * 3_600.0,
            TimeStep::Day => 86_400.0,
            TimeStep::TwoDays => 2.0 * 86_400.0,
            TimeStep::Week => 7.0 * 86_400.0,
            // Counted as two weeks, as the step used to be.
            TimeStep::HalfMonth => 14.0 * 86_400.0,
            TimeStep::Months(n) => f64::from(n) * MONTH_S,
            TimeStep::Years(n) => f64::from(n) * 12.0 * MONTH_S,
        }
    }

    /// The label format (jiff's `strftime`): as fine as the step, no finer.
    fn label_format(self) -> &'static str {
        match self {
            TimeStep::Seconds(_) => "%H:%M:%S",
            TimeStep::Minutes(_) | TimeStep::Hours(_) => "%m-%d %H:%M",
            TimeStep::Years(_) => "%Y",
            _ => "%Y-%m-%d",
        }
    }

    /// Whether a tick goes at midnight of `date` (for the steps of one or more days).
    fn keeps(self, date: Date) -> bool {
        match self {
            TimeStep::TwoDays => date.day() % 2 == 1 && date.day() != date.days_in_month(),
            TimeStep::Week => date.weekday() == Weekday::Monday,
            TimeStep::HalfMonth => date.day() == 1 || date.day() == 15,
            _ => true,
        }
    }
}

/// The step and the ticks (unix seconds, ascending, at most [`MAX_STEPS`] + 1) of a time axis
/// over `[lo, hi]`. Times outside [`MIN_UNIX_S`], [`MAX_UNIX_S`] get no ticks.
pub(super) fn time_ticks(lo: f64, hi: f64) -> (TimeStep, Vec<f64>) {
    let step = TimeStep::for_span(hi - lo);
    let (lo, hi) = (lo.max(MIN_UNIX_S), hi.min(MAX_UNIX_S));
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return (step, Vec::new());
    }
    let ticks = candidates(step, lo)
        .map(|t| t.as_second() as f64)
        .skip_while(|&t| t < lo)
        .take_while(|&t| t <= hi)
        // Enough for any step in a range it was chosen for; a bound all the same.
        .take(MAX_STEPS as usize + 2)
        .collect();
    (step, ticks)
}

/// The fewest labelled ticks a time axis gets from [`widened_time_range`].
pub(super) const MIN_TICKS: usize = 3;

/// `[lo, hi]` widened about its middle (by half again at a time) until [`time_ticks`] gives it
/// at least [`MIN_TICKS`] ticks, with those ticks. The step is the finest with at most
/// [`MAX_STEPS`] steps, so a span just past a step's threshold can hold fewer than two of the
/// new, coarser steps; widening the span by ≤ 1.5 × at a time cannot jump past the spans that
/// hold three to six of them, so the loop ends after a few rounds (bounded all the same).
/// Times are kept within [`MIN_UNIX_S`], [`MAX_UNIX_S`].
pub(super) fn widened_time_range(lo: f64, hi: f64) -> (f64, f64, TimeStep, Vec<f64>) {
    let (mut lo, mut hi) = (lo, hi);
    for _ in 0..200 {
        let (step, ticks) = time_ticks(lo, hi);
        let at_limits = lo <= MIN_UNIX_S && hi >= MAX_UNIX_S;
        if ticks.len() >= MIN_TICKS || at_limits || !(hi - lo).is_finite() || hi <= lo {
            return (lo, hi, step, ticks);
        }
        let (mid, half) = (lo / 2.0 + hi / 2.0, (hi - lo) * 0.75);
        lo = (mid - half).max(MIN_UNIX_S);
        hi = (mid + half).min(MAX_UNIX_S);
    }
    let (step, ticks) = time_ticks(lo, hi);
    (lo, hi, step, ticks)
}

/// The tick times of `step` from the last one at or before `lo` on, in order.
fn candidates(step: TimeStep, lo: f64) -> Box<dyn Iterator<Item = Timestamp>> {
    let Ok(lo) = Timestamp::from_second(lo.floor() as i64) else {
        return Box::new(std::iter::empty());
    };
    let day = TimeZone::UTC.to_datetime(lo).date();
    match step {
        TimeStep::Seconds(n) => every(lo, Unit::Second, n),
        TimeStep::Minutes(n) => every(lo, Unit::Minute, n),
        TimeStep::Hours(n) => every(lo, Unit::Hour, n),
        TimeStep::Day | TimeStep::TwoDays | TimeStep::Week | TimeStep::HalfMonth => {
            let dates = std::iter::successors(Some(day), |d| d.tomorrow().ok());
            Box::new(dates.filter(move |&d| step.keeps(d)).filter_map(midnight))
        }
        TimeStep::Months(n) => {
            let month = 1 + (day.month() - 1) / n * n;
            let first = Date::new(day.year(), month, 1).ok();
            let dates = std::iter::successors(first, move |d| d.checked_add(n.months()).ok());
            Box::new(dates.filter_map(midnight))
        }
        TimeStep::Years(n) => {
            let first = Date::new(day.year() - day.year().rem_euclid(n), 1, 1).ok();
            let dates = std::iter::successors(first, move |d| d.checked_add(n.years()).ok());
            Box::new(dates.filter_map(midnight))
        }
    }
}

/// Every `n` `unit`s from the last multiple at or before `lo`. Multiples of seconds since the
/// Unix epoch are the calendar's: the epoch is a midnight and UTC has no leap seconds in it.
fn every(lo: Timestamp, unit: Unit, n: i64) -> Box<dyn Iterator<Item = Timestamp>> {
    let round = TimestampRound::new()
        .smallest(unit)
        .increment(n)
        .mode(RoundMode::Floor);
    let Ok(first) = lo.round(round) else {
        return Box::new(std::iter::empty());
    };
    let span = match unit {
        Unit::Second => n.seconds(),
        Unit::Minute => n.minutes(),
        _ => n.hours(),
    };
    Box::new(std::iter::successors(Some(first), move |t| {
        t.checked_add(span).ok()
    }))
}

/// Midnight UTC at the start of `date`.
fn midnight(date: Date) -> Option<Timestamp> {
    TimeZone::UTC
        .to_timestamp(date.to_datetime(jiff::civil::Time::midnight()))
        .ok()
}

/// The label of the tick at `t` unix seconds on an axis with ticks `step` apart, in UTC; empty
/// outside [`MIN_UNIX_S`], [`MAX_UNIX_S`].
pub(super) fn time_label(t: f64, step: TimeStep) -> String {
    if !(MIN_UNIX_S..=MAX_UNIX_S).contains(&t) {
        return String::new();
    }
    let Ok(ts) = Timestamp::from_second(t.floor() as i64) else {
        return String::new();
    };
    let dt: DateTime = TimeZone::UTC.to_datetime(ts);
    jiff::fmt::strtime::format(step.label_format(), dt).unwrap_or_default()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Unix seconds of a UTC time written `YYYY-MM-DDTHH:MM:SSZ`.
    fn at(stamp: &str) -> f64 {
        let ts: Timestamp = stamp.parse().expect("a valid test time");
        ts.as_second() as f64
    }

    /// The labels of the ticks of an axis over `[from, to]`.
    fn labels(from: &str, to: &str) -> Vec<String> {
        let (step, ticks) = time_ticks(at(from), at(to));
        ticks.iter().map(|&t| time_label(t, step)).collect()
    }

    #[test]
    fn month_ticks_across_a_year_boundary() {
        assert_eq!(
            labels("2023-10-20T00:00:00Z", "2024-03-10T00:00:00Z"),
            [
                "2023-11-01",
                "2023-12-01",
                "2024-01-01",
                "2024-02-01",
                "2024-03-01"
            ]
        );
        // Quarters start in January, April, July and October.
        assert_eq!(
            labels("2023-05-01T00:00:00Z", "2024-09-30T00:00:00Z"),
            [
                "2023-07-01",
                "2023-10-01",
                "2024-01-01",
                "2024-04-01",
                "2024-07-01"
            ]
        );
    }

    #[test]
    fn day_ticks_across_a_leap_day() {
        assert_eq!(
            labels("2024-02-27T10:00:00Z", "2024-03-02T15:00:00Z"),
            ["2024-02-28", "2024-02-29", "2024-03-01", "2024-03-02"]
        );
        // Two-day steps skip the 29th of a leap February: never a one-day gap.
        assert_eq!(
            labels("2024-02-23T00:00:00Z", "2024-03-05T00:00:00Z"),
            [
                "2024-02-23",
                "2024-02-25",
                "2024-02-27",
                "2024-03-01",
                "2024-03-03",
                "2024-03-05"
            ]
        );
        assert_eq!(
            labels("2023-02-23T00:00:00Z", "2023-03-05T00:00:00Z"),
            [
                "2023-02-23",
                "2023-02-25",
                "2023-02-27",
                "2023-03-01",
                "2023-03-03",
                "2023-03-05"
            ]
        );
    }

    #[test]
    fn week_ticks_are_mondays_and_half_months_the_1st_and_15th() {
        assert_eq!(
            labels("2024-12-20T00:00:00Z", "2025-01-20T00:00:00Z"),
            [
                "2024-12-23",
                "2024-12-30",
                "2025-01-06",
                "2025-01-13",
                "2025-01-20"
            ]
        );
        assert_eq!(
            labels("2024-01-10T00:00:00Z", "2024-03-20T00:00:00Z"),
            [
                "2024-01-15",
                "2024-02-01",
                "2024-02-15",
                "2024-03-01",
                "2024-03-15"
            ]
        );
    }

    /// All of a history's runs on one day still give several ticks, with the time of day.
    #[test]
    fn one_day_of_data_gets_hour_and_minute_ticks() {
        assert_eq!(
            labels("2024-03-10T08:40:00Z", "2024-03-10T15:20:00Z"),
            ["03-10 10:00", "03-10 12:00", "03-10 14:00"]
        );
        assert_eq!(
            labels("2024-03-10T23:00:00Z", "2024-03-11T03:00:00Z"),
            [
                "03-10 23:00",
                "03-11 00:00",
                "03-11 01:00",
                "03-11 02:00",
                "03-11 03:00"
            ]
        );
        // Runs minutes and seconds apart.
        assert_eq!(
            labels("2024-03-10T09:03:00Z", "2024-03-10T09:21:00Z"),
            ["03-10 09:05", "03-10 09:10", "03-10 09:15", "03-10 09:20"]
        );
        assert_eq!(
            labels("2024-03-10T09:00:03Z", "2024-03-10T09:00:09Z"),
            [
                "09:00:03", "09:00:04", "09:00:05", "09:00:06", "09:00:07", "09:00:08", "09:00:09"
            ]
        );
    }

    #[test]
    fn ticks_before_1970() {
        assert_eq!(
            labels("1969-11-10T00:00:00Z", "1970-02-20T00:00:00Z"),
            ["1969-12-01", "1970-01-01", "1970-02-01"]
        );
        assert_eq!(
            labels("1969-12-31T19:00:00Z", "1970-01-01T03:00:00Z"),
            ["12-31 20:00", "12-31 22:00", "01-01 00:00", "01-01 02:00"]
        );
        assert_eq!(
            labels("1950-06-01T00:00:00Z", "2024-01-01T00:00:00Z"),
            ["1960", "1980", "2000", "2020"]
        );
        assert_eq!(time_label(-1.0, TimeStep::Day), "1969-12-31");
    }

    /// At any span, from a second to five millennia, the widened axis has at least three
    /// labelled ticks, no more than eight, inside it; spans within a day read as times of day.
    #[test]
    fn widened_axes_have_three_ticks_at_every_span() {
        let lo = at("2026-12-14T09:12:05Z");
        let mut span = 0.25;
        while span < 5_000.0 * 365.0 * 86_400.0 {
            let (a, b, step, ticks) = widened_time_range(lo, lo + span);
            assert!(a <= lo && b >= lo + span, "{span} s: [{a}, {b}]");
            assert!(
                (MIN_TICKS..=8).contains(&ticks.len()),
                "{span} s: {step:?} {ticks:?}"
            );
            assert!(ticks.iter().all(|t| (a..=b).contains(t)));
            let labels: Vec<String> = ticks.iter().map(|&t| time_label(t, step)).collect();
            assert!(labels.iter().all(|l| !l.is_empty()), "{labels:?}");
            if b - a <= 86_400.0 {
                assert!(
                    labels.iter().all(|l| l.contains(':')),
                    "{span} s: {labels:?}"
                );
            }
            // Distinct labels: no two ticks read the same.
            let mut unique = labels.clone();
            unique.dedup();
            assert_eq!(unique, labels, "{span} s");
            span *= 1.37;
        }
        // Ten minutes (the history chart's shortest axis): minute ticks with the date.
        let (_, _, step, ticks) = widened_time_range(lo - 300.0, lo + 300.0);
        let labels: Vec<String> = ticks.iter().map(|&t| time_label(t, step)).collect();
        assert_eq!(
            labels,
            [
                "12-14 09:08",
                "12-14 09:10",
                "12-14 09:12",
                "12-14 09:14",
                "12-14 09:16"
            ]
        );
        // One day: hours. Years: years.
        let (_, _, step, ticks) =
            widened_time_range(at("2026-12-14T00:00:00Z"), at("2026-12-15T00:00:00Z"));
        assert_eq!(step, TimeStep::Hours(6));
        assert_eq!(ticks.len(), 5);
        let (_, _, step, _) =
            widened_time_range(at("2010-01-01T00:00:00Z"), at("2026-01-01T00:00:00Z"));
        assert!(matches!(step, TimeStep::Years(_)));
        // Near the end of the calendar the range stays within it.
        let (a, b, _, ticks) = widened_time_range(MAX_UNIX_S - 0.5, MAX_UNIX_S);
        assert!(b <= MAX_UNIX_S && a >= MIN_UNIX_S);
        assert!(ticks.len() >= MIN_TICKS, "{ticks:?}");
    }

    #[test]
    fn step_count_and_range_limits() {
        // From a minute to five millennia: 2 to 7 ticks, in range and ascending.
        let lo = at("2000-01-01T00:00:00Z");
        let mut span = 60.0;
        while span < 5_000.0 * 365.0 * 86_400.0 {
            let (step, ticks) = time_ticks(lo, lo + span);
            assert!(
                (2..=7).contains(&ticks.len()),
                "{span} s: {step:?} {ticks:?}"
            );
            assert!(ticks.windows(2).all(|w| w[0] < w[1]));
            assert!(ticks.iter().all(|t| (lo..=lo + span).contains(t)));
            span *= 1.7;
        }
        assert_eq!(time_label(MIN_UNIX_S, TimeStep::Years(1)), "0001");
        assert_eq!(time_label(MAX_UNIX_S, TimeStep::Day), "9999-12-30");
        assert_eq!(time_label(MAX_UNIX_S + 1.0, TimeStep::Day), "");
        assert_eq!(time_label(f64::NAN, TimeStep::Day), "");
        assert!(time_ticks(MAX_UNIX_S + 1.0, MAX_UNIX_S + 1e6).1.is_empty());
        let (_, ticks) = time_ticks(MIN_UNIX_S - 1e12, MAX_UNIX_S + 1e12);
        assert!(!ticks.is_empty());
    }
}
