//! Instants of a run on the supervisor's clock, as the core sees them.

use std::ops::Add;
use std::time::Duration;

/// An instant of a run: nanoseconds since its start. The driver maps its monotonic clock onto
/// it (real time) or advances it itself (simulated processes on virtual time).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub struct Time(u64);

impl Time {
    pub const ZERO: Time = Time(0);

    pub const fn from_nanos(ns: u64) -> Self {
        Time(ns)
    }

    pub fn from_millis(ms: u64) -> Self {
        Time(ms * 1_000_000)
    }

    pub const fn as_nanos(self) -> u64 {
        self.0
    }

    /// How long after `earlier` this is (zero if it is not after it).
    pub fn since(self, earlier: Time) -> Duration {
        Duration::from_nanos(self.0.saturating_sub(earlier.0))
    }

    /// [`Self::since`] in milliseconds.
    pub fn ms_since(self, earlier: Time) -> f64 {
        self.since(earlier).as_secs_f64() * 1000.0
    }
}

impl Add<Duration> for Time {
    type Output = Time;

    fn add(self, d: Duration) -> Time {
        Time(self.0.saturating_add(u64::try_from(d.as_nanos()).unwrap_or(u64::MAX)))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn differences_saturate_at_zero_and_sums_at_the_end_of_time() {
        let (a, b) = (Time::from_millis(5), Time::from_millis(12));
        assert_eq!(b.since(a), Duration::from_millis(7));
        assert_eq!(a.since(b), Duration::ZERO);
        assert_eq!(b.ms_since(a), 7.0);
        assert_eq!(a + Duration::from_millis(7), b);
        assert_eq!(Time::from_nanos(u64::MAX - 1) + Duration::from_secs(1), Time::from_nanos(u64::MAX));
    }
}
