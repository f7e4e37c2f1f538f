//! When a stage that does not answer is hung: the rules, on the state the driver reads
//! ([`ProcState`], from the kernel's process table) and the supervisor's clock.
//!
//! - **Lockstep** ([`lockstep_stall`]): the stage the loop waits for is hung when it is stopped
//!   (a SIGSTOP), or when nothing has moved for `services.stall_timeout_ms` and it used no CPU
//!   time over a further [`STALL_CONFIRM`]. A healthy stage delayed by a stall of the machine
//!   runs as soon as the machine does, so no wall-clock timer alone ever declares it hung.
//! - **Realtime** ([`realtime_stuck`]): a stage whose output has lagged its newest input (the
//!   plant: whose rows have not come) for longer than `services.hang_detect_ms` is hung when it is
//!   stopped, when it used no CPU time over a further [`STALL_CONFIRM`], or when it has lagged
//!   ten times as long (a stage that spins without output). A stage merely slow on a loaded
//!   machine is not.

use crate::{Stage, Time};
use std::time::Duration;

/// How long a stage that may be hung is watched for CPU time before it is declared hung.
pub const STALL_CONFIRM: Duration = Duration::from_millis(100);

/// A process's scheduling state and CPU time.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct ProcState {
    /// Stopped by a signal (`T`) or a tracer (`t`).
    pub stopped: bool,
    /// User plus system time (clock ticks).
    pub cpu_ticks: u64,
}

/// A stage's CPU time and when it was read.
pub type Probe = Option<(u64, Time)>;

/// Whether `probe`'s stage used no CPU time since the probe was taken [`STALL_CONFIRM`] ago:
/// `Some(true)` hung, `Some(false)` it ran (the probe starts again), `None` not yet known (the
/// probe is taken, or still within its time).
fn confirm(probe: &mut Probe, proc: ProcState, now: Time) -> Option<bool> {
    match *probe {
        Some((cpu, at)) if now.since(at) >= STALL_CONFIRM => {
            if cpu == proc.cpu_ticks {
                return Some(true);
            }
            *probe = Some((proc.cpu_ticks, now));
            Some(false)
        }
        Some(_) => None,
        None => {
            *probe = Some((proc.cpu_ticks, now));
            None
        }
    }
}

/// Lockstep: whether `stage`, which the loop waits for, is hung, and by what (see the module
/// docs). `probe` is the loop's one stall probe (of the stage it was taken for); `still_since`:
/// since when nothing has moved.
pub fn lockstep_stall(
    probe: &mut Option<(Stage, u64, Time)>,
    stage: Stage,
    proc: ProcState,
    now: Time,
    still_since: Time,
    stall_ms: f64,
) -> Option<String> {
    if proc.stopped {
        return Some("missing output (lockstep: the stage is stopped)".into());
    }
    if now.ms_since(still_since) < stall_ms {
        *probe = None;
        return None;
    }
    let mut own: Probe = probe.filter(|(s, ..)| *s == stage).map(|(_, cpu, at)| (cpu, at));
    let verdict = confirm(&mut own, proc, now);
    *probe = own.map(|(cpu, at)| (stage, cpu, at));
    (verdict == Some(true))
        .then(|| format!("missing output (lockstep: nothing moved for {stall_ms} ms, no CPU time used)"))
}

/// Realtime: whether a stage that has lagged `lag_ms` is hung, and by what (`what` names the
/// lag: "output lag", "no trace row"). `proc` reads its process's state, only when the lag is
/// long enough to matter; `None` from it (no process) judges nothing.
pub fn realtime_stuck(
    probe: &mut Probe,
    proc: impl FnOnce() -> Option<ProcState>,
    lag_ms: f64,
    detect_ms: f64,
    now: Time,
    what: &str,
) -> Option<String> {
    if lag_ms <= detect_ms {
        *probe = None;
        return None;
    }
    let proc = proc()?;
    if proc.stopped {
        return Some(format!("{what} (the stage is stopped)"));
    }
    if lag_ms > 10.0 * detect_ms {
        return Some(format!("{what} for {lag_ms:.0} ms"));
    }
    (confirm(probe, proc, now) == Some(true)).then(|| format!("{what}, no CPU time used"))
}

#[cfg(test)]
mod tests {
    use super::*;

    const RUNNING: ProcState = ProcState { stopped: false, cpu_ticks: 7 };

    fn ms(t: u64) -> Time {
        Time::from_millis(t)
    }

    #[test]
    fn lockstep_a_stopped_stage_is_hung_at_once() {
        let mut probe = None;
        let stopped = ProcState { stopped: true, ..RUNNING };
        let by = lockstep_stall(&mut probe, Stage::Nmpc, stopped, ms(1), ms(0), 300.0).unwrap();
        assert!(by.contains("stopped"), "{by}");
    }

    #[test]
    fn lockstep_a_stage_is_hung_only_after_the_stall_time_and_a_confirmation_without_cpu_time() {
        let mut probe = None;
        let s = Stage::Identifier;
        // within the stall time nothing is judged, and the probe is dropped
        assert_eq!(lockstep_stall(&mut probe, s, RUNNING, ms(299), ms(0), 300.0), None);
        assert_eq!(probe, None);
        // past it: the probe is taken, then confirmed STALL_CONFIRM later
        assert_eq!(lockstep_stall(&mut probe, s, RUNNING, ms(300), ms(0), 300.0), None);
        assert_eq!(lockstep_stall(&mut probe, s, RUNNING, ms(399), ms(0), 300.0), None);
        let by = lockstep_stall(&mut probe, s, RUNNING, ms(400), ms(0), 300.0).unwrap();
        assert!(by.contains("no CPU time used"), "{by}");
    }

    #[test]
    fn lockstep_a_stage_that_used_cpu_time_is_not_hung_and_a_probe_of_another_stage_starts_again() {
        let mut probe = None;
        assert_eq!(lockstep_stall(&mut probe, Stage::Estimator, RUNNING, ms(300), ms(0), 300.0), None);
        let ran = ProcState { cpu_ticks: 8, ..RUNNING };
        assert_eq!(lockstep_stall(&mut probe, Stage::Estimator, ran, ms(400), ms(0), 300.0), None);
        assert_eq!(probe, Some((Stage::Estimator, 8, ms(400))), "the probe starts again");
        // the loop now waits for another stage: its own probe, from now
        assert_eq!(lockstep_stall(&mut probe, Stage::Nmpc, RUNNING, ms(450), ms(0), 300.0), None);
        assert_eq!(probe, Some((Stage::Nmpc, 7, ms(450))));
        assert_eq!(lockstep_stall(&mut probe, Stage::Nmpc, RUNNING, ms(549), ms(0), 300.0), None);
        assert!(lockstep_stall(&mut probe, Stage::Nmpc, RUNNING, ms(550), ms(0), 300.0).is_some());
    }

    #[test]
    fn realtime_a_short_lag_reads_no_proc_state_and_a_long_one_is_judged() {
        let mut probe = Some((3, ms(0)));
        let never = || -> Option<ProcState> { panic!("process state read for a lag below the detection time") };
        assert_eq!(realtime_stuck(&mut probe, never, 50.0, 50.0, ms(10), "output lag"), None);
        assert_eq!(probe, None, "a stage that caught up drops its probe");
        // a stopped stage at once; a stage spinning without output at ten times the time
        let stopped = || Some(ProcState { stopped: true, ..RUNNING });
        assert!(realtime_stuck(&mut probe, stopped, 51.0, 50.0, ms(10), "output lag").unwrap().contains("stopped"));
        let by = realtime_stuck(&mut probe, || Some(RUNNING), 501.0, 50.0, ms(10), "output lag").unwrap();
        assert_eq!(by, "output lag for 501 ms");
        // no process: nothing judged
        assert_eq!(realtime_stuck(&mut probe, || None, 501.0, 50.0, ms(10), "output lag"), None);
    }

    #[test]
    fn realtime_a_lagging_stage_without_cpu_time_is_hung_after_the_confirmation() {
        let mut probe = None;
        let lag = |p: &mut Probe, now, cpu| {
            realtime_stuck(p, || Some(ProcState { stopped: false, cpu_ticks: cpu }), 80.0, 50.0, ms(now), "output lag")
        };
        assert_eq!(lag(&mut probe, 0, 7), None);
        assert_eq!(lag(&mut probe, 99, 7), None);
        // it ran: not hung, the probe starts again
        assert_eq!(lag(&mut probe, 100, 9), None);
        assert_eq!(lag(&mut probe, 199, 9), None);
        assert_eq!(lag(&mut probe, 200, 9).as_deref(), Some("output lag, no CPU time used"));
    }
}
