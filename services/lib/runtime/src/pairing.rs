//! Pairing the NMPC stage's two inputs: the estimate of step `k` (from the estimator) and the
//! runway result of the same step (from the identifier, which derives it from that estimate).
//!
//! Both inputs are read "newest first" (a stage that fell behind catches up on fresh data), so
//! the runway result can run ahead of the estimate the stage holds: the stage took estimate `k`,
//! then found runway `j > k`. The runway result of step `j` must then be **kept** until the
//! estimate of step `j` is taken. Dropping it was a realtime stall found in testing: after one such
//! race the stage asked for runway `≥ j` again, but `j` had already been taken and dropped, so
//! it waited for `j + 1`, found it ran ahead of estimate `j`, and so on: one step behind for
//! ever, never publishing a torque (the brake unit's fallback law finished that stop). The test
//! below replays that interleaving.

/// Step index of a sample.
pub trait Stepped {
    fn step(&self) -> u64;
}

/// The state of the pairing between calls: the next estimate step wanted and a runway result
/// that ran ahead.
#[derive(Debug)]
pub struct Pairing<R> {
    next: u64,
    ahead: Option<R>,
}

impl<R: Stepped + Copy> Default for Pairing<R> {
    fn default() -> Self {
        Self { next: 0, ahead: None }
    }
}

impl<R: Stepped + Copy> Pairing<R> {
    /// The next pair of one step. `wait_estimate(s)` returns the newest estimate of a step `≥ s`
    /// (or `None` to end), `wait_runway(s)` likewise for the runway result.
    pub fn next<E: Stepped + Copy>(
        &mut self,
        mut wait_estimate: impl FnMut(u64) -> Option<E>,
        mut wait_runway: impl FnMut(u64) -> Option<R>,
    ) -> Option<(E, R)> {
        loop {
            let e = wait_estimate(self.next)?;
            let k = e.step();
            let r = match self.ahead.take() {
                Some(r) if r.step() >= k => r,
                _ => wait_runway(k)?,
            };
            if r.step() == k {
                self.next = k + 1;
                return Some((e, r));
            }
            // the runway result ran ahead: keep it, wait for the estimate of its step
            self.next = r.step();
            self.ahead = Some(r);
        }
    }
}
