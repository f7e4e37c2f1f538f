//! The supervisor's watch: one iceoryx2 `WaitSet` that wakes on a new trace row and holds a
//! **deadline on every stage's heartbeat** (`WaitSet::attach_deadline`): a stage that sends no
//! heartbeat within `services.heartbeat_timeout_ms` is reported by iceoryx2 as a missed
//! deadline. The WaitSet's own signal handling is off (the supervisor handles Ctrl-C/SIGTERM
//! with the ctrlc crate).

use crate::channel::{Payload, Receiver};
use crate::{IpcError, ipc_err};
use antiskid_shared_types::ipc::{Heartbeat, RowMsg};
use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSet, WaitSetGuard};
use std::time::Duration;

/// The WaitSet a [`Watch`] or a [`Deadline`] attaches to (made first: the guards borrow it).
pub struct Waiter(WaitSet<ipc::Service>);

impl Waiter {
    pub fn new() -> Result<Self, IpcError> {
        WaitSetBuilder::new()
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map(Waiter)
            .map_err(ipc_err("create the supervisor's WaitSet"))
    }

    // The two below are not generic, so that their iceoryx2 code is compiled here once (see
    // `channel`), not in every crate that waits with a [`Deadline`].
    fn attach<'w, 'a>(
        &'w self,
        listener: &'a Listener<ipc::Service>,
    ) -> Result<WaitSetGuard<'w, 'a, ipc::Service>, IpcError> {
        self.0.attach_notification(listener).map_err(ipc_err("attach a listener"))
    }

    /// Wait up to `timeout` for a notification of `guard`'s `listener`, and consume it.
    fn wait_one(
        &self,
        guard: &WaitSetGuard<'_, '_, ipc::Service>,
        listener: &Listener<ipc::Service>,
        timeout: Duration,
    ) -> Result<(), IpcError> {
        self.0
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(guard) {
                        let _ = listener.try_wait(|_| {});
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map(|_| ())
            .map_err(ipc_err("wait with a deadline"))
    }
}

/// The row notification and the heartbeat deadlines.
pub struct Watch<'w, 'a> {
    waiter: &'w Waiter,
    row: &'a Receiver<RowMsg>,
    row_guard: WaitSetGuard<'w, 'a, ipc::Service>,
    hbs: &'a [Receiver<Heartbeat>],
    hb_guards: Vec<WaitSetGuard<'w, 'a, ipc::Service>>,
}

/// What one wait saw.
#[derive(Clone, Copy, Debug, Default)]
pub struct Woke {
    pub row: bool,
    /// Per heartbeat receiver: its deadline passed without a heartbeat.
    pub missed: [bool; 4],
}

impl<'w, 'a> Watch<'w, 'a> {
    pub fn new(
        waiter: &'w Waiter,
        row: &'a Receiver<RowMsg>,
        hbs: &'a [Receiver<Heartbeat>],
        heartbeat_deadline: Duration,
    ) -> Result<Self, IpcError> {
        let row_guard = waiter.0.attach_notification(row.listener()).map_err(ipc_err("attach the row listener"))?;
        let mut hb_guards = Vec::new();
        for h in hbs {
            hb_guards.push(
                waiter
                    .0
                    .attach_deadline(h.listener(), heartbeat_deadline)
                    .map_err(ipc_err("attach a heartbeat deadline"))?,
            );
        }
        Ok(Self { waiter, row, row_guard, hbs, hb_guards })
    }

    /// Sleep until a row is announced, a heartbeat deadline passes, or `timeout`. The listeners'
    /// notifications are consumed (the samples are not touched).
    pub fn wait(&self, timeout: Duration) -> Result<Woke, IpcError> {
        let mut woke = Woke::default();
        self.waiter
            .0
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&self.row_guard) {
                        let _ = self.row.listener().try_wait(|_| {});
                        woke.row = true;
                    }
                    for (i, g) in self.hb_guards.iter().enumerate() {
                        if id.has_event_from(g) {
                            let _ = self.hbs[i].listener().try_wait(|_| {});
                        } else if id.has_missed_deadline(g) && i < 4 {
                            woke.missed[i] = true;
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(ipc_err("wait on the supervisor's WaitSet"))?;
        Ok(woke)
    }
}

/// A receiver's wait with a precise deadline. A listener's own `timed_wait` times out through
/// the socket's receive timeout, which the kernel rounds up to whole jiffies: on this VM a 4 ms
/// wait for a torque that never came ended 1–3 ms late (measured: waits that ended 7.3, 10.3,
/// 4.4 ms after the tick instead of 4 ms), so the plant overran its period. Here the wait runs in
/// a WaitSet (epoll, rounded up to whole milliseconds) until about a millisecond before the
/// deadline, and the rest in sleeps of 50 µs on CLOCK_MONOTONIC, checking for the sample in
/// between. Nothing allocates per wait: the WaitSet and its guard are made once.
pub struct Deadline<'w, 'a, T: Payload> {
    waiter: &'w Waiter,
    rx: &'a Receiver<T>,
    guard: WaitSetGuard<'w, 'a, ipc::Service>,
}

impl<'w, 'a, T: Payload> Deadline<'w, 'a, T> {
    pub fn new(waiter: &'w Waiter, rx: &'a Receiver<T>) -> Result<Self, IpcError> {
        let guard = waiter.attach(rx.listener())?;
        Ok(Self { waiter, rx, guard })
    }

    /// The newest sample for which `accept` holds, waiting until CLOCK_MONOTONIC reaches
    /// `deadline_ns` at the latest (`None` then, or when `stop` is set).
    pub fn wait_until(
        &self,
        mut accept: impl FnMut(&T) -> bool,
        stop: &std::sync::atomic::AtomicBool,
        deadline_ns: u64,
    ) -> Result<Option<T>, IpcError> {
        const FINE_NS: u64 = 1_200_000;
        loop {
            if let Some(m) = self.rx.take_newest(&mut accept)? {
                return Ok(Some(m));
            }
            let now = crate::now_ns();
            if now >= deadline_ns || stop.load(std::sync::atomic::Ordering::Relaxed) {
                return Ok(None);
            }
            let left = deadline_ns - now;
            if left > FINE_NS {
                // coarse: epoll, woken by the producer's notification; ends before the deadline
                let wait = Duration::from_nanos(left - FINE_NS).min(Duration::from_millis(50));
                self.waiter.wait_one(&self.guard, self.rx.listener(), wait)?;
            } else {
                crate::sleep_until_ns(now + left.min(50_000));
            }
        }
    }
}
