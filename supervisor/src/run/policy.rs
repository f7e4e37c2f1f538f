//! The restart policy of a stage (`[services.STAGE]`): `restart = "on-failure"` restarts a dead
//! stage at most `max_restarts` times within `restart_window_s`, waiting `restart_delay_ms` before
//! the first restart in the window and `restart_backoff` times longer before each further one
//! (as Erlang/OTP supervisors and dora do); `restart = "never"` leaves it dead. Every attempt
//! counts, also one whose process dies before it is ready, so a stage that cannot start exhausts
//! its policy instead of being restarted for ever.

use antiskid_config::{RestartPolicy, StageConfig};
use std::time::{Duration, Instant};

/// What the policy decides after a death.
#[derive(Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Start a new process after this delay (ms).
    Restart { delay_ms: f64 },
    /// No more restarts, and why.
    Exhausted { reason: String },
}

/// The restart attempts of one stage within the policy's window.
#[derive(Clone, Debug, Default)]
pub struct RestartBook {
    attempts: Vec<Instant>,
}

impl RestartBook {
    /// The verdict on a death at `now`.
    pub fn after_death(&mut self, sc: &StageConfig, now: Instant) -> Verdict {
        let window = Duration::from_secs_f64(sc.restart_window_s);
        self.attempts.retain(|t| now.duration_since(*t) < window);
        if sc.restart == RestartPolicy::Never {
            return Verdict::Exhausted { reason: "not restarted (restart = never)".into() };
        }
        let n = self.attempts.len() as u32;
        if n >= sc.max_restarts {
            return Verdict::Exhausted {
                reason: format!(
                    "restart policy exhausted ({} restarts within {} s)",
                    sc.max_restarts, sc.restart_window_s
                ),
            };
        }
        Verdict::Restart { delay_ms: sc.restart_delay_for(n) }
    }

    /// The restart attempts within the window at the last verdict.
    pub fn attempts(&self) -> usize {
        self.attempts.len()
    }

    /// A restart attempt was made at `now`.
    pub fn attempted(&mut self, now: Instant) {
        self.attempts.push(now);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(max: u32) -> StageConfig {
        StageConfig {
            max_restarts: max,
            restart_window_s: 10.0,
            restart_delay_ms: 10.0,
            restart_backoff: 2.0,
            ..StageConfig::default()
        }
    }

    #[test]
    fn the_delay_doubles_until_the_policy_is_exhausted() {
        let sc = policy(3);
        let mut b = RestartBook::default();
        let t0 = Instant::now();
        let mut delays = Vec::new();
        for i in 0..3 {
            let now = t0 + Duration::from_millis(100 * i);
            match b.after_death(&sc, now) {
                Verdict::Restart { delay_ms } => delays.push(delay_ms),
                v => panic!("attempt {i}: {v:?}"),
            }
            b.attempted(now);
        }
        assert_eq!(delays, [10.0, 20.0, 40.0]);
        match b.after_death(&sc, t0 + Duration::from_millis(400)) {
            Verdict::Exhausted { reason } => assert!(reason.contains("3 restarts within 10 s"), "{reason}"),
            v => panic!("{v:?}"),
        }
    }

    #[test]
    fn attempts_older_than_the_window_no_longer_count() {
        let sc = policy(1);
        let mut b = RestartBook::default();
        let t0 = Instant::now();
        assert_eq!(b.after_death(&sc, t0), Verdict::Restart { delay_ms: 10.0 });
        b.attempted(t0);
        assert!(matches!(b.after_death(&sc, t0 + Duration::from_secs(5)), Verdict::Exhausted { .. }));
        // eleven seconds later the first attempt has left the window: the delay starts again
        assert_eq!(b.after_death(&sc, t0 + Duration::from_secs(11)), Verdict::Restart { delay_ms: 10.0 });
    }

    #[test]
    fn never_means_never() {
        let sc = StageConfig { restart: RestartPolicy::Never, ..policy(3) };
        let v = RestartBook::default().after_death(&sc, Instant::now());
        assert_eq!(v, Verdict::Exhausted { reason: "not restarted (restart = never)".into() });
    }
}
