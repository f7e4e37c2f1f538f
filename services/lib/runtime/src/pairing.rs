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

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::RefCell;
    use std::collections::VecDeque;

    #[derive(Clone, Copy, Debug, PartialEq)]
    struct S(u64);
    impl Stepped for S {
        fn step(&self) -> u64 {
            self.0
        }
    }

    /// A subscriber queue: `wait(s)` takes every waiting sample and returns the newest `≥ s`,
    /// like `Receiver::wait_for`; `None` when nothing acceptable is waiting (the end here).
    fn take_newest(q: &RefCell<VecDeque<S>>, s: u64) -> Option<S> {
        let mut found = None;
        while let Some(x) = q.borrow_mut().pop_front() {
            if x.0 >= s {
                found = Some(x);
            }
        }
        found
    }

    #[test]
    fn a_runway_result_that_ran_ahead_is_kept_until_its_estimate() {
        // estimate 1 is waiting; while the stage holds it, estimate 2 and runway 2 arrive
        // (the identifier skipped runway 1 after a stall of its own)
        let est = RefCell::new(VecDeque::from([S(1)]));
        let rw = RefCell::new(VecDeque::new());
        let mut p = Pairing::default();
        let mut est_calls = 0;
        let got = p.next(
            |s| {
                est_calls += 1;
                let e = take_newest(&est, s);
                if est_calls == 1 {
                    est.borrow_mut().push_back(S(2));
                    rw.borrow_mut().push_back(S(2));
                }
                e
            },
            |s| take_newest(&rw, s),
        );
        assert_eq!(got, Some((S(2), S(2))), "the pair of step 2 must be found with the runway result it already took");
        // and the stage then goes on normally
        est.borrow_mut().push_back(S(3));
        rw.borrow_mut().push_back(S(3));
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(3), S(3))));
    }

    #[test]
    fn stale_estimates_are_skipped_and_the_newest_pair_is_used() {
        let est = RefCell::new(VecDeque::from([S(4), S(5), S(6)]));
        let rw = RefCell::new(VecDeque::from([S(4), S(5), S(6)]));
        let mut p = Pairing::default();
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(6), S(6))));
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), None);
    }

    #[test]
    fn an_older_runway_result_is_replaced_by_a_wait_for_the_estimates_step() {
        let est = RefCell::new(VecDeque::from([S(8)]));
        let rw = RefCell::new(VecDeque::from([S(7), S(8)]));
        let mut p = Pairing::default();
        assert_eq!(p.next(|s| take_newest(&est, s), |s| take_newest(&rw, s)), Some((S(8), S(8))));
    }
}
