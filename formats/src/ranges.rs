//! The documented ranges of the numbers that come from files and flags, and
//! the checks that hold them: every duration is checked here before it
//! becomes a [`Duration`] (which panics on a negative, NaN or huge value),
//! and every command-line number goes through one of the clap value parsers
//! below, so a bad value is refused with its flag named before any work.

use std::ops::RangeInclusive;
use std::time::Duration;

/// `camera.width` and `camera.height` of a board profile, pixels.
pub const FRAME_SIDE: RangeInclusive<u32> = 16..=4096;
/// `camera.fps`, frames per second.
pub const FPS: RangeInclusive<u32> = 1..=300;
/// `camera.settle_time_s`, seconds.
pub const SETTLE_TIME_S: RangeInclusive<f64> = 0.0..=60.0;
/// `camera.frame_timeout_s`, seconds (0 would never wait for a frame).
pub const FRAME_TIMEOUT_S: RangeInclusive<f64> = 0.001..=600.0;
/// `viewpoints[].move_time_s`, seconds (and `--move-times`).
pub const MOVE_TIME_S: RangeInclusive<f64> = 0.0..=pepper_core::policy::move_times::MAX_MOVE_TIME_S;
/// `[moves] prior_weight`: pseudo-moves the board's time is worth.
pub const MOVES_PRIOR_WEIGHT: RangeInclusive<f64> = 0.0..=1000.0;
/// `[moves] window`: moves an estimate remembers.
pub const MOVES_WINDOW: RangeInclusive<u32> = 1..=100_000;
/// `[moves] outlier_ratio`: a move counts as at most this many times the
/// estimate (and at least its inverse).
pub const MOVES_OUTLIER_RATIO: RangeInclusive<f64> = 1.0..=100.0;
/// `[moves] dead_band`: the fraction of the board's time within which the
/// board's time is priced.
pub const MOVES_DEAD_BAND: RangeInclusive<f64> = 0.0..=1.0;
/// `[moves] min_ratio`: the least estimate, as a fraction of the board's time.
pub const MOVES_MIN_RATIO: RangeInclusive<f64> = 0.0..=1.0;
/// `[moves] max_ratio`: the largest estimate, as a multiple of the board's time.
pub const MOVES_MAX_RATIO: RangeInclusive<f64> = 1.0..=100.0;
/// `--arrival-timeout-s`, seconds.
pub const ARRIVAL_TIMEOUT_S: RangeInclusive<f64> = 0.001..=3600.0;
/// `--time-scale` of the emulated arm and the demo (move times are
/// multiplied by it), and `--arm-time-scale` of `pepper-agent run` (0: the
/// arm's moves are instant and say nothing of its move times).
pub const TIME_SCALE: RangeInclusive<f64> = 0.0..=100.0;

/// `link.baud` of a serial board profile (POSIX's slowest rate, B50, to
/// Linux's fastest, B4000000).
pub const BAUD: RangeInclusive<u32> = 50..=4_000_000;
/// `link.base_id` of a CAN board profile: an 11-bit identifier.
pub const CAN_BASE_ID: RangeInclusive<u16> = 0..=0x7ff;

/// Checks that the integer `value` lies in `range`; the error says the
/// value and the range (the caller names the file and key).
pub fn integer<T>(value: i64, range: &RangeInclusive<T>) -> Result<T, String>
where
    T: TryFrom<i64> + PartialOrd + Copy + std::fmt::Display,
{
    match T::try_from(value) {
        Ok(v) if range.contains(&v) => Ok(v),
        _ => Err(format!(
            "{value} is not in {}..={}",
            range.start(),
            range.end()
        )),
    }
}

/// Checks that `value` (seconds) lies in `range` and converts it; the error
/// says the value and the range (the caller names the file and key).
pub fn seconds(value: f64, range: &RangeInclusive<f64>) -> Result<Duration, String> {
    if !range.contains(&value) {
        return Err(format!(
            "{value} s: a duration must lie in {}..={} s",
            range.start(),
            range.end()
        ));
    }
    Duration::try_from_secs_f64(value).map_err(|e| format!("{value} s: {e}"))
}

/// [`seconds`], with the error naming `what` (a file and key, or a flag).
pub fn duration_s(value: f64, range: &RangeInclusive<f64>, what: &str) -> Result<Duration, String> {
    seconds(value, range).map_err(|e| format!("{what}: {e}"))
}

/// Checks that `value` lies in `range`; the error names `what`.
pub fn within(value: f64, range: &RangeInclusive<f64>, what: &str) -> Result<f64, String> {
    if range.contains(&value) {
        Ok(value)
    } else {
        Err(format!(
            "{what} = {value}: must be finite and in {}..={}",
            range.start(),
            range.end()
        ))
    }
}

fn parse_f64(s: &str) -> Result<f64, String> {
    s.trim()
        .parse::<f64>()
        .map_err(|_| format!("`{s}` is not a number"))
}

/// Value parser: a finite number > 0 (costs, EUR; rates).
pub fn positive(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if v.is_finite() && v > 0.0 {
        Ok(v)
    } else {
        Err(format!("{v}: must be finite and > 0"))
    }
}

/// Value parser: a finite number >= 0.
pub fn non_negative(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("{v}: must be finite and >= 0"))
    }
}

/// Value parser: `--time-scale`, in [`TIME_SCALE`].
pub fn time_scale(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    within(v, &TIME_SCALE, "time scale")
}

/// Value parser: `--arrival-timeout-s`, in [`ARRIVAL_TIMEOUT_S`].
pub fn arrival_timeout_s(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    duration_s(v, &ARRIVAL_TIMEOUT_S, "arrival timeout")?;
    Ok(v)
}

/// Value parser: one move time, seconds, in [`MOVE_TIME_S`].
pub fn move_time_s(s: &str) -> Result<f64, String> {
    let v = parse_f64(s)?;
    seconds(v, &MOVE_TIME_S)?;
    Ok(v)
}

/// Value parser: a count of at least 1.
pub fn at_least_one(s: &str) -> Result<usize, String> {
    let v: usize = s
        .trim()
        .parse()
        .map_err(|_| format!("`{s}` is not a whole number"))?;
    if v == 0 {
        return Err("must be at least 1".into());
    }
    Ok(v)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn durations_outside_their_range_are_errors_not_panics() {
        for v in [f64::NAN, f64::INFINITY, -1.0, 1e300, 601.0] {
            let e = duration_s(v, &MOVE_TIME_S, "b.toml: viewpoints[1].move_time_s").unwrap_err();
            assert!(e.contains("b.toml: viewpoints[1].move_time_s"), "{e}");
        }
        assert_eq!(
            duration_s(1.5, &MOVE_TIME_S, "x").unwrap(),
            Duration::from_millis(1500)
        );
    }

    #[test]
    fn value_parsers_refuse_nan_inf_and_out_of_range() {
        for s in ["nan", "inf", "-1", "0", "x"] {
            assert!(positive(s).is_err(), "{s}");
        }
        assert_eq!(positive("0.5"), Ok(0.5));
        assert!(non_negative("-0.1").is_err() && non_negative("0") == Ok(0.0));
        assert!(time_scale("1e300").is_err() && time_scale("0.02").is_ok());
        assert!(arrival_timeout_s("1e300").is_err() && arrival_timeout_s("2").is_ok());
        assert!(at_least_one("0").is_err() && at_least_one("3") == Ok(3));
    }
}
