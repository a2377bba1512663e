//! The iceoryx2 transport: a small typed API over the run's shared-memory
//! services. Each process opens one node, `tcl/<run-id>/<role>`; every
//! service name starts with `tcl/<run-id>/`. The services, one module per
//! channel:
//!
//! - `transitions` (pub-sub, `[f32]` frames with a `FrameHeader`): actors ->
//!   replay, up to `max_publishers` senders, one subscriber. No overflow and
//!   no history: a full buffer (or no replay attached yet) makes the sender
//!   retry until the stall timeout, then report [`TransportError::Stalled`]
//!   with the frame still its own; nothing is dropped or overwritten
//!   silently.
//! - `transitions.ready` (event): actors after a burst and the learner after
//!   each consumed batch -> replay, so the replay sleeps instead of polling.
//! - `transitions.acks` (pub-sub board, `[u64]` with the replay instance's
//!   id as its header): replay -> actors, history 1 with overwrite; only the
//!   newest `[sender, frames]` per actor id matters: the frames the replay
//!   holds durably ([`Mark`]). A sender keeps every frame until it is
//!   acknowledged there, sends only once it has seen a replay instance,
//!   addresses each frame to it, and after a new instance appears sends
//!   again, in order, what that one lacks; the replay drops duplicates and
//!   frames addressed to an earlier instance ([`receipts`]).
//! - `params` (pub-sub, `[f32]` snapshots with a `ParamsHeader`): learner ->
//!   actors, history 1 with overwrite, so a late actor gets the newest
//!   snapshot at once and only the newest matters.
//! - `params.ready` (event): learner -> actors after each snapshot.
//! - `batches` (pub-sub, `[f32]` batches with a `BatchHeader`): replay ->
//!   learner, no overflow and no history; at most `prefetch` batches are in
//!   flight (counted by credits), and a batch that finds the learner's
//!   buffer full is discarded and reported as not delivered, never
//!   overwrites one.
//! - `batches.ready` (event): replay -> learner after each batch.
//! - `batches.credits` (pub-sub board, `[u64]`): learner -> replay, history 1
//!   with overwrite; only the newest `[receiver, batches consumed]` matters.
//!
//! Ports are `!Send`: each process opens its own [`Transport`] on the thread
//! that uses it.

mod batches;
pub mod domain;
mod error;
pub mod outbox;
mod params;
pub mod receipts;
pub mod remote;
mod role_lock;
mod transitions;

pub use batches::{check_batch, BatchError, BatchReceiver, BatchSender};
pub use error::TransportError;
pub use params::{check_snapshot, ParamsError, ParamsPublisher, ParamsSubscriber};
pub use receipts::Mark;
pub use role_lock::RoleLock;
pub use transitions::{Frame, ReadyNotifier, TransitionReceiver, TransitionSender};
pub(crate) use transitions::unindexed as transitions_unindexed;

use crate::config::Config;
use crate::wire;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type PubSub<H> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], H>;
type AckService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u64], u64>;
type BoardPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [u64], u64>;
type BoardSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, [u64], u64>;

/// Service sizes, derived from the config so every process agrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sizing {
    pub max_publishers: usize,
    pub max_param_subscribers: usize,
    pub max_nodes: usize,
    pub transition_buffer: usize,
    pub stall_timeout: Duration,
    /// Bytes of sent frames each sender keeps until acknowledged.
    pub resend_bytes: usize,
    /// How long sent frames may stay untaken before they count as lost.
    pub resend_after: Duration,
    /// Actor ids from this one on run on other hosts (`remote.hosts`).
    pub first_remote: usize,
    /// Frames a remote actor may have sent and the replay not yet taken:
    /// the link tunnel's inbox holds 64 frames per service for all the
    /// actors of a host, and drops what comes beyond.
    pub link_window: u64,
}

impl Sizing {
    pub fn from_config(cfg: &Config) -> Sizing {
        let t = &cfg.transport;
        let actors = cfg.all_actors();
        let max_publishers = (actors + t.spare_publishers).max(1);
        // + 1: a link tunnel's port on each service it mirrors.
        let max_param_subscribers = (actors + t.spare_subscribers).max(1) + 1;
        Sizing {
            max_publishers,
            max_param_subscribers,
            // actors, their spares, replay, learner, launcher, tools
            max_nodes: max_publishers + max_param_subscribers + 8,
            transition_buffer: t.transition_buffer,
            stall_timeout: Duration::from_millis(t.stall_timeout_ms),
            resend_bytes: t.resend_buffer_mb << 20,
            resend_after: Duration::from_millis(t.resend_after_ms),
            first_remote: cfg.env.actors + cfg.env.exec_actors.len(),
            link_window: link_window(cfg.remote.host_list().iter().map(|h| h.actors).max().unwrap_or(1)),
        }
    }
}

/// Frames in flight per remote actor when a host runs `actors` of them:
/// together at most 48 of the tunnel inbox's 64 (the rest for resends and
/// boards), and at least 2 each.
pub fn link_window(actors: usize) -> u64 {
    (48 / actors.max(1)).max(2) as u64
}

/// `tcl/<run-id>/<what>`.
pub fn service_name(run_id: &str, what: &str) -> String {
    format!("tcl/{run_id}/{what}")
}

/// One iceoryx2 node per process, bound to a run.
pub struct Transport {
    node: Node<ipc::Service>,
    run_id: String,
    sizing: Sizing,
    _role: RoleLock,
}

fn notifier(name: &str, ev: &EventService) -> Result<iceoryx2::port::notifier::Notifier<ipc::Service>, TransportError> {
    ev.notifier_builder().create().map_err(|e| TransportError::Port { service: name.to_owned(), msg: err_string(e) })
}

fn listener(name: &str, ev: &EventService) -> Result<iceoryx2::port::listener::Listener<ipc::Service>, TransportError> {
    ev.listener_builder().create().map_err(|e| TransportError::Port { service: name.to_owned(), msg: err_string(e) })
}

/// A signal (e.g. the SIGTERM that stops a process) ends a wait early; the
/// caller then sees its stop flag. Not an error.
fn interrupted_is_wakeup(e: iceoryx2::port::listener::ListenerWaitError) -> Result<u64, iceoryx2::port::listener::ListenerWaitError> {
    match e {
        iceoryx2::port::listener::ListenerWaitError::InterruptSignal => Ok(0),
        e => Err(e),
    }
}

fn err_string<E: std::fmt::Debug>(e: E) -> String {
    format!("{e:?}")
}

/// A random id from the clock, the pid and a counter (no RNG dependency).
fn random_u64() -> u64 {
    static COUNTER: AtomicU64 = AtomicU64::new(0);
    let mut x = wire::monotonic_ns() ^ ((std::process::id() as u64) << 32) ^ COUNTER.fetch_add(1, Ordering::Relaxed).wrapping_mul(0x9e37_79b9_7f4a_7c15);
    // splitmix64 finaliser
    x = (x ^ (x >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
    x = (x ^ (x >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
    (x ^ (x >> 31)) | 1
}

impl Transport {
    /// Creates this process's node (`role` names it, e.g. `actor-3`).
    /// Dead nodes are not cleaned here: the replay must first drain what a
    /// crashed actor delivered, then call [`Self::cleanup_dead_nodes`]; the
    /// launcher cleans once before a run starts.
    pub fn open(run_id: &str, role: &str, sizing: Sizing) -> Result<Transport, TransportError> {
        if !crate::config::is_name(run_id) {
            return Err(TransportError::RunId(run_id.to_owned()));
        }
        iceoryx2::prelude::set_log_level(LogLevel::Error);
        // Before the node: a second process of this role never attaches.
        let role_lock = RoleLock::acquire(run_id, role)?;
        let name = format!("tcl/{run_id}/{role}");
        let node_name: NodeName = name
            .as_str()
            .try_into()
            .map_err(|e| TransportError::Node { name: name.clone(), msg: err_string(e) })?;
        let node = NodeBuilder::new()
            .config(domain::iceoryx_config())
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::Node { name: name.clone(), msg: err_string(e) })?;
        Ok(Transport { node, run_id: run_id.to_owned(), sizing, _role: role_lock })
    }

    pub fn run_id(&self) -> &str {
        &self.run_id
    }

    pub fn sizing(&self) -> &Sizing {
        &self.sizing
    }

    /// Removes what dead processes left in shared memory; returns how many
    /// dead nodes were cleaned.
    pub fn cleanup_dead_nodes(&self) -> u64 {
        self.node.try_cleanup_dead_nodes().cleanups
    }

    /// Nodes of `run_id` on this machine (alive or dead): none may remain
    /// after a run stopped cleanly.
    pub fn run_nodes(run_id: &str) -> usize {
        use iceoryx2::node::NodeView;
        iceoryx2::prelude::set_log_level(LogLevel::Error);
        let prefix = format!("tcl/{run_id}/");
        let mut n = 0;
        let _ = Node::<ipc::Service>::list(domain::iceoryx_config(), |state| {
            let name = match &state {
                NodeState::Alive(v) => v.details().as_ref().map(|d| d.name().as_str().to_string()),
                NodeState::Dead(v) => v.details().as_ref().map(|d| d.name().as_str().to_string()),
                _ => None,
            };
            if name.is_some_and(|s| s.starts_with(&prefix)) {
                n += 1;
            }
            CallbackProgression::Continue
        });
        n
    }

    /// Nodes of this run whose process died without cleaning up.
    pub fn dead_nodes(&self) -> usize {
        use iceoryx2::node::NodeView;
        let prefix = format!("tcl/{}/", self.run_id);
        let mut n = 0;
        let _ = Node::<ipc::Service>::list(self.node.config(), |state| {
            if let NodeState::Dead(v) = &state {
                if v.details().as_ref().is_some_and(|d| d.name().as_str().starts_with(&prefix)) {
                    n += 1;
                }
            }
            CallbackProgression::Continue
        });
        n
    }

    fn service_name(&self, what: &str) -> Result<(String, ServiceName), TransportError> {
        let s = service_name(&self.run_id, what);
        let n: ServiceName = s
            .as_str()
            .try_into()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, n))
    }

    fn event(&self, what: &str, notifiers: usize, listeners: usize) -> Result<(String, EventService), TransportError> {
        let (s, n) = self.service_name(what)?;
        let svc = self
            .node
            .service_builder(&n)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(listeners)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
    }

    /// A latest-value board: `[u64]` slices, history 1, overwrite.
    /// `transitions.acks` (replay -> actors: `[sender, frames]` per actor id
    /// below `max_publishers`) and `batches.credits` (learner -> replay:
    /// `[receiver, batches consumed]`) are boards.
    fn board_service(&self, what: &str, subscribers: usize) -> Result<(String, AckService), TransportError> {
        let (s, n) = self.service_name(what)?;
        let svc = self
            .node
            .service_builder(&n)
            .publish_subscribe::<[u64]>()
            .user_header::<u64>()
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .max_publishers(2)
            .max_subscribers(subscribers)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
    }

    fn board_publisher(name: &str, svc: &AckService, len: usize) -> Result<BoardPublisher, TransportError> {
        svc.publisher_builder()
            .initial_max_slice_len(len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| TransportError::Port { service: name.to_owned(), msg: err_string(e) })
    }

    fn board_subscriber(name: &str, svc: &AckService) -> Result<BoardSubscriber, TransportError> {
        svc.subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| TransportError::Port { service: name.to_owned(), msg: err_string(e) })
    }
}
