//! The restart policy of a stage (`[services.STAGE]`): `restart = "on-failure"` restarts a dead
//! stage at most `max_restarts` times within `restart_window_s`, waiting `restart_delay_ms` before
//! the first restart in the window and `restart_backoff` times longer before each further one
//! (as Erlang/OTP supervisors and dora do); `restart = "never"` leaves it dead. Every attempt
//! counts, also one whose process dies before it is ready, so a stage that cannot start exhausts
//! its policy instead of being restarted for ever.

use crate::Time;
use std::time::Duration;

/// A stage's restart policy (the driver fills it from `[services.STAGE]`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestartRule {
    /// `false`: `restart = "never"`.
    pub restart: bool,
    pub max_restarts: u32,
    pub window_s: f64,
    pub delay_ms: f64,
    pub backoff: f64,
}

impl RestartRule {
    /// The delay before restart number `n` (0 = the first) within the window (ms).
    pub fn delay_for(&self, n: u32) -> f64 {
        self.delay_ms * self.backoff.powi(n as i32)
    }
}

/// What the policy decides after a death.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Start a new process after this delay (ms).
    Restart { delay_ms: f64 },
    /// No more restarts, and why.
    Exhausted { reason: String },
}

/// The restart attempts of one stage within the policy's window.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct RestartBook {
    attempts: Vec<Time>,
}

impl RestartBook {
    /// The verdict on a death at `now`.
    pub fn after_death(&mut self, rule: &RestartRule, now: Time) -> Verdict {
        let window = Duration::from_secs_f64(rule.window_s.max(0.0));
        self.attempts.retain(|t| now.since(*t) < window);
        if !rule.restart {
            return Verdict::Exhausted { reason: "not restarted (restart = never)".into() };
        }
        let n = self.attempts.len() as u32;
        if n >= rule.max_restarts {
            return Verdict::Exhausted {
                reason: format!("restart policy exhausted ({} restarts within {} s)", rule.max_restarts, rule.window_s),
            };
        }
        Verdict::Restart { delay_ms: rule.delay_for(n) }
    }

    /// The restart attempts within the window at the last verdict.
    pub fn attempts(&self) -> usize {
        self.attempts.len()
    }

    /// A restart attempt was made at `now`.
    pub fn attempted(&mut self, now: Time) {
        self.attempts.push(now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rule(max: u32) -> RestartRule {
        RestartRule { restart: true, max_restarts: max, window_s: 10.0, delay_ms: 10.0, backoff: 2.0 }
    }

    #[test]
    fn the_delay_doubles_until_the_policy_is_exhausted() {
        let r = rule(3);
        let mut b = RestartBook::default();
        let mut delays = Vec::new();
        for i in 0..3 {
            let now = Time::from_millis(100 * i);
            match b.after_death(&r, now) {
                Verdict::Restart { delay_ms } => delays.push(delay_ms),
                v => panic!("attempt {i}: {v:?}"),
            }
            b.attempted(now);
        }
        assert_eq!(delays, [10.0, 20.0, 40.0]);
        match b.after_death(&r, Time::from_millis(400)) {
            Verdict::Exhausted { reason } => assert!(reason.contains("3 restarts within 10 s"), "{reason}"),
            v => panic!("{v:?}"),
        }
    }

    #[test]
    fn attempts_older_than_the_window_no_longer_count() {
        let r = rule(1);
        let mut b = RestartBook::default();
        assert_eq!(b.after_death(&r, Time::ZERO), Verdict::Restart { delay_ms: 10.0 });
        b.attempted(Time::ZERO);
        assert!(matches!(b.after_death(&r, Time::from_millis(5_000)), Verdict::Exhausted { .. }));
        // eleven seconds later the first attempt has left the window: the delay starts again
        assert_eq!(b.after_death(&r, Time::from_millis(11_000)), Verdict::Restart { delay_ms: 10.0 });
    }

    #[test]
    fn never_means_never() {
        let r = RestartRule { restart: false, ..rule(3) };
        let v = RestartBook::default().after_death(&r, Time::ZERO);
        assert_eq!(v, Verdict::Exhausted { reason: "not restarted (restart = never)".into() });
    }
}
