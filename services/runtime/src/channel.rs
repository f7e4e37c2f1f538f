//! A typed one-way channel: a publish-subscribe service plus an event service of the same name,
//! so that a receiver can sleep until the sender has published (iceoryx2 pub/sub alone wakes
//! nobody). The sender notifies after every send; the receiver drains, then sleeps on its
//! listener with a timeout, so that it can also notice a stop request.

use crate::{Domain, IpcError, Pub, Sub, ipc_err};
use iceoryx2::node::Node;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::prelude::*;
use std::fmt::Debug;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;

/// Sending half.
pub struct Sender<T: Debug + ZeroCopySend + Copy + 'static> {
    publisher: Pub<T>,
    notifier: Notifier<ipc::Service>,
}

/// Receiving half.
pub struct Receiver<T: Debug + ZeroCopySend + Copy + 'static> {
    subscriber: Sub<T>,
    listener: Listener<ipc::Service>,
}

fn event_service(domain: &Domain, node: &Node<ipc::Service>, name: &str) -> Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>, IpcError> {
    node.service_builder(&ServiceName::new(name).map_err(ipc_err(format!("service name {name}")))?)
        .event()
        .max_notifiers(antiskid_shared_types::ipc::limits::MAX_PUBLISHERS)
        .max_listeners(antiskid_shared_types::ipc::limits::MAX_SUBSCRIBERS)
        .max_nodes(antiskid_shared_types::ipc::limits::MAX_NODES)
        .open_or_create()
        .map_err(ipc_err(format!("open event service {name} in {}", domain.names.domain())))
}

impl Domain {
    pub fn sender<T: Debug + ZeroCopySend + Copy + 'static>(&self, node: &Node<ipc::Service>, name: &str) -> Result<Sender<T>, IpcError> {
        let ps = self.pubsub::<T>(node, name)?;
        let ev = event_service(self, node, name)?;
        Ok(Sender {
            publisher: ps.publisher_builder().create().map_err(ipc_err(format!("publisher {name}")))?,
            notifier: ev.notifier_builder().create().map_err(ipc_err(format!("notifier {name}")))?,
        })
    }

    pub fn receiver<T: Debug + ZeroCopySend + Copy + 'static>(&self, node: &Node<ipc::Service>, name: &str) -> Result<Receiver<T>, IpcError> {
        let ps = self.pubsub::<T>(node, name)?;
        let ev = event_service(self, node, name)?;
        Ok(Receiver {
            subscriber: ps.subscriber_builder().create().map_err(ipc_err(format!("subscriber {name}")))?,
            listener: ev.listener_builder().create().map_err(ipc_err(format!("listener {name}")))?,
        })
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Sender<T> {
    /// Publish a copy of `msg` and wake the receivers.
    pub fn send(&self, msg: T) -> Result<(), IpcError> {
        self.publisher.send_copy(msg).map_err(ipc_err("send"))?;
        self.notifier.notify().map_err(ipc_err("notify"))?;
        Ok(())
    }
}

impl<T: Debug + ZeroCopySend + Copy + 'static> Receiver<T> {
    /// Take every waiting sample, oldest first, calling `f` on each.
    pub fn drain(&self, mut f: impl FnMut(T)) -> Result<(), IpcError> {
        while let Some(s) = self.subscriber.receive().map_err(ipc_err("receive"))? {
            f(*s);
        }
        Ok(())
    }

    /// Sleep until the sender notifies or `timeout` passes (samples are not touched).
    pub fn wait(&self, timeout: Duration) {
        if self.listener.timed_wait(|_| {}, timeout).is_err() {
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// Wait until a sample for which `accept` is true arrives and return the **newest** such
    /// sample (every waiting sample is taken; the older accepted ones and the rejected ones are
    /// dropped: a stage that fell behind catches up on fresh data instead of working through
    /// stale samples). Returns `None` when `stop` is set or `give_up` has passed without an
    /// accepted sample.
    pub fn wait_for(&self, mut accept: impl FnMut(&T) -> bool, stop: &AtomicBool, give_up: Duration) -> Result<Option<T>, IpcError> {
        let start = std::time::Instant::now();
        loop {
            let mut found = None;
            self.drain(|m| {
                if accept(&m) {
                    found = Some(m);
                }
            })?;
            if found.is_some() {
                return Ok(found);
            }
            if stop.load(Ordering::Relaxed) || start.elapsed() > give_up {
                return Ok(None);
            }
            let left = give_up.saturating_sub(start.elapsed()).min(Duration::from_millis(50));
            if self.listener.timed_wait(|_| {}, left).is_err() {
                // a signal interrupts the wait (the stop request, whose flag the handler thread
                // sets a moment later); the loop re-checks the samples and the flag
                std::thread::sleep(Duration::from_millis(1));
            }
        }
    }
}
