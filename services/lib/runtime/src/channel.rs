//! A typed one-way channel: a publish-subscribe service plus an event service of the same name,
//! so that a receiver can sleep until the sender has published (iceoryx2 pub/sub alone wakes
//! nobody). The sender notifies after every send; the receiver drains, then sleeps on its
//! listener with a timeout, so that it can also notice a stop request.
//!
//! Every iceoryx2 call of a channel runs in a function of this crate that is not generic: the
//! service, port and sample code of each sample type is compiled once, here, through
//! [`Payload`]. Generic code is compiled again in every crate that uses it (rustc shares
//! generic instances between crates only below opt-level 2), and iceoryx2's service builders
//! were most of each service library's build: 30–42 s each of the four, measured with
//! `cargo build --timings` on the 2-core VM, of which about 85 % was iceoryx2's code (the
//! libraries' LLVM IR).

use crate::{Domain, IpcError, IpcNode, Pub, Sub, ipc_err};
use antiskid_shared_types::ipc::{
    AckMsg, Checked, EstimateMsg, Heartbeat, PlantSnapshot, RowMsg, RunwayMsg, SensorMsg, TorqueMsg,
};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// A sample type of the project's channels: the fixed-layout samples of
/// [`antiskid_shared_types::ipc`]. Implemented in this crate for each of them, so that their
/// iceoryx2 code is compiled once (see the module docs); the methods are the channel's
/// plumbing, called through [`Sender`] and [`Receiver`].
pub trait Payload: Debug + ZeroCopySend + Copy + 'static {
    #[doc(hidden)]
    fn open_sender(domain: &Domain, node: &IpcNode, name: &str) -> Result<Sender<Self>, IpcError>;
    #[doc(hidden)]
    fn open_receiver(domain: &Domain, node: &IpcNode, name: &str) -> Result<Receiver<Self>, IpcError>;
    #[doc(hidden)]
    fn publish(publisher: &Pub<Self>, msg: Self) -> Result<(), IpcError>;
    #[doc(hidden)]
    fn take(subscriber: &Sub<Self>) -> Result<Option<Self>, IpcError>;
    #[doc(hidden)]
    fn update_connections(publisher: &Pub<Self>);
}

macro_rules! payloads {
    ($($t:ty),* $(,)?) => {$(
        impl Payload for $t {
            fn open_sender(domain: &Domain, node: &IpcNode, name: &str) -> Result<Sender<Self>, IpcError> {
                open_sender(domain, node, name)
            }
            fn open_receiver(domain: &Domain, node: &IpcNode, name: &str) -> Result<Receiver<Self>, IpcError> {
                open_receiver(domain, node, name)
            }
            fn publish(publisher: &Pub<Self>, msg: Self) -> Result<(), IpcError> {
                publisher.send_copy(msg).map(|_| ()).map_err(ipc_err("send"))
            }
            fn take(subscriber: &Sub<Self>) -> Result<Option<Self>, IpcError> {
                Ok(subscriber.receive().map_err(ipc_err("receive"))?.map(|s| *s))
            }
            fn update_connections(publisher: &Pub<Self>) {
                use iceoryx2::port::update_connections::UpdateConnections;
                let _ = publisher.update_connections();
            }
        }
    )*};
}

payloads!(SensorMsg, EstimateMsg, RunwayMsg, TorqueMsg, RowMsg, AckMsg, PlantSnapshot, Heartbeat);

/// Sending half.
pub struct Sender<T: Payload> {
    publisher: Pub<T>,
    notifier: Notifier<ipc::Service>,
}

/// Receiving half.
pub struct Receiver<T: Payload> {
    subscriber: Sub<T>,
    listener: Listener<ipc::Service>,
    rejected: std::cell::Cell<u64>,
    last_used: std::cell::Cell<Option<u64>>,
}

fn event_service(
    domain: &Domain,
    node: &Node<ipc::Service>,
    name: &str,
) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    // as many notifiers and listeners as the data service has publishers and subscribers
    let ports = domain.names.limits_of(name);
    node.service_builder(&ServiceName::new(name).map_err(ipc_err(format!("service name {name}")))?)
        .event()
        .max_notifiers(ports.publishers)
        .max_listeners(ports.subscribers)
        .max_nodes(ports.nodes())
        .open_or_create()
        .map_err(ipc_err(format!("open event service {name} in {}", domain.shm_prefix)))
}

fn open_sender<T: Payload>(domain: &Domain, node: &IpcNode, name: &str) -> Result<Sender<T>, IpcError> {
    let ps = domain.pubsub::<T>(node, name)?;
    let ev = event_service(domain, node, name)?;
    Ok(Sender {
        publisher: ps.publisher_builder().create().map_err(ipc_err(format!("publisher {name}")))?,
        notifier: ev.notifier_builder().create().map_err(ipc_err(format!("notifier {name}")))?,
    })
}

fn open_receiver<T: Payload>(domain: &Domain, node: &IpcNode, name: &str) -> Result<Receiver<T>, IpcError> {
    let ps = domain.pubsub::<T>(node, name)?;
    let ev = event_service(domain, node, name)?;
    Ok(Receiver {
        subscriber: ps.subscriber_builder().create().map_err(ipc_err(format!("subscriber {name}")))?,
        listener: ev.listener_builder().create().map_err(ipc_err(format!("listener {name}")))?,
        rejected: std::cell::Cell::new(0),
        last_used: std::cell::Cell::new(None),
    })
}

fn notify(notifier: &Notifier<ipc::Service>) -> Result<(), IpcError> {
    notifier.notify().map(|_| ()).map_err(ipc_err("notify"))
}

/// A listener's wait: the number of notifications taken, `Err` when the wait was interrupted
/// (a signal).
fn timed_wait(listener: &Listener<ipc::Service>, timeout: Duration) -> Result<usize, ()> {
    let mut n = 0;
    listener.timed_wait(|_| n += 1, timeout).map(|_| n).map_err(|_| ())
}

impl Domain {
    pub fn sender<T: Payload>(&self, node: &IpcNode, name: &str) -> Result<Sender<T>, IpcError> {
        T::open_sender(self, node, name)
    }

    pub fn receiver<T: Payload>(&self, node: &IpcNode, name: &str) -> Result<Receiver<T>, IpcError> {
        T::open_receiver(self, node, name)
    }
}

impl<T: Payload> Sender<T> {
    /// Publish a copy of `msg` and wake the receivers.
    pub fn send(&self, msg: T) -> Result<(), IpcError> {
        T::publish(&self.publisher, msg)?;
        notify(&self.notifier)
    }

    /// Connect receivers that joined since the last send, and hand them the history (the last
    /// sample): iceoryx2 does that only on a send or here. A restarted plant that redoes a step
    /// whose torque was already published gets it this way. No notification: the receiver's
    /// waits look at the samples at least every 50 ms.
    pub fn refresh(&self) {
        T::update_connections(&self.publisher)
    }
}

impl<T: Payload> Receiver<T> {
    /// Take every waiting sample, oldest first, calling `f` on each.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<(), IpcError> {
        while let Some(s) = T::take(&self.subscriber)? {
            f(s);
        }
        Ok(())
    }

    /// Take every waiting sample and return the newest for which `accept` is true (the others
    /// are dropped).
    pub fn take_newest(&self, mut accept: impl FnMut(&T) -> bool) -> Result<Option<T>, IpcError> {
        let mut found = None;
        self.drain(|m| {
            if accept(&m) {
                found = Some(m);
            }
        })?;
        Ok(found)
    }

    /// Sleep until the sender notifies or `timeout` passes (samples are not touched).
    pub fn wait(&self, timeout: Duration) {
        if timed_wait(&self.listener, timeout).is_err() {
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Wait until a sample for which `accept` is true arrives and return the **newest** such
    /// sample (every waiting sample is taken; the older accepted ones and the rejected ones are
    /// dropped: a stage that fell behind catches up on fresh data instead of working through
    /// stale samples). Returns `None` when `stop` is set or `give_up` has passed without an
    /// accepted sample.
    pub fn wait_for(
        &self,
        accept: impl FnMut(&T) -> bool,
        stop: &AtomicBool,
        give_up: Duration,
    ) -> Result<Option<T>, IpcError> {
        self.wait_for_idle(accept, stop, give_up, &|| {})
    }

    /// [`Receiver::wait_for`], calling `idle` whenever a wait ends without a sample (at least
    /// every 50 ms).
    pub fn wait_for_idle(
        &self,
        mut accept: impl FnMut(&T) -> bool,
        stop: &AtomicBool,
        give_up: Duration,
        idle: &dyn Fn(),
    ) -> Result<Option<T>, IpcError> {
        let start = std::time::Instant::now();
        loop {
            if let Some(m) = self.take_newest(&mut accept)? {
                return Ok(Some(m));
            }
            if stop.load(Ordering::Relaxed) || start.elapsed() > give_up {
                return Ok(None);
            }
            let left = give_up.saturating_sub(start.elapsed()).min(Duration::from_millis(50));
            match timed_wait(&self.listener, left) {
                Ok(0) => idle(),
                Ok(_) => {}
                // a signal interrupts the wait (the stop request, whose flag the handler thread
                // sets a moment later); the loop re-checks the samples and the flag
                Err(_) => std::thread::sleep(Duration::from_millis(1)),
            }
        }
    }

    /// The event listener (for a WaitSet).
    pub fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }

    /// Samples rejected so far by [`Receiver::wait_input`].
    pub fn rejected(&self) -> u64 {
        self.rejected.get()
    }
}

impl<T: Payload + Checked> Receiver<T> {
    /// Wait for the newest sample of a step `>= min_step` and check it: [`Input::Fresh`] if it
    /// may be used, [`Input::Rejected`] (with its header, for the step) if its validity flag is
    /// not set or a field is not finite. A stale or out-of-order sample (a step at or before the
    /// last one this receiver returned) is dropped. Rejected and stale samples are counted
    /// ([`Receiver::rejected`]); on a rejected one the stage goes on with the last valid input
    /// it has. A sample that is merely older than `min_step` or than a newer one waiting is
    /// skipped, not counted: the stage catches up on fresh data.
    pub fn wait_input(
        &self,
        min_step: u64,
        stop: &AtomicBool,
        give_up: Duration,
    ) -> Result<Option<Input<T>>, IpcError> {
        self.wait_input_idle(min_step, stop, give_up, &|| {})
    }

    /// [`Receiver::wait_input`] with an `idle` call as in [`Receiver::wait_for_idle`].
    pub fn wait_input_idle(
        &self,
        min_step: u64,
        stop: &AtomicBool,
        give_up: Duration,
        idle: &dyn Fn(),
    ) -> Result<Option<Input<T>>, IpcError> {
        let got = self.wait_for_idle(
            |m| {
                let step = m.header().step;
                let stale = self.last_used.get().is_some_and(|l| step <= l);
                if stale || !m.usable() {
                    self.rejected.set(self.rejected.get() + 1);
                }
                !stale && step >= min_step
            },
            stop,
            give_up,
            idle,
        )?;
        Ok(got.map(|m| {
            self.last_used.set(Some(m.header().step));
            if m.usable() { Input::Fresh(m) } else { Input::Rejected(*m.header()) }
        }))
    }
}

/// A checked input sample.
#[derive(Clone, Copy, Debug)]
pub enum Input<T> {
    /// Valid and finite: use it.
    Fresh(T),
    /// The sample of this header's step failed the check: go on with the last valid input.
    Rejected(antiskid_shared_types::ipc::Header),
}

impl<T: Checked> Input<T> {
    pub fn header(&self) -> &antiskid_shared_types::ipc::Header {
        match self {
            Input::Fresh(m) => m.header(),
            Input::Rejected(h) => h,
        }
    }
}

impl<T: Checked> crate::pairing::Stepped for Input<T> {
    fn step(&self) -> u64 {
        self.header().step
    }
}
