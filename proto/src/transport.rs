//! The iceoryx2 transport: a small typed API over the run's shared-memory
//! services. Every service name starts with `tcl/<run-id>/`.
//!
//! - `transitions`: actors -> replay, many publishers to one subscriber,
//!   no overflow (a full buffer makes the sender wait, then report a stall:
//!   nothing is dropped or overwritten silently).
//! - `transitions.ready`: event; senders notify after a burst so the replay
//!   sleeps instead of polling.
//! - `params`: learner -> actors, history 1 so a late actor gets the newest
//!   snapshot at once; overwrite allowed (only the newest matters).
//!
//! Ports are `!Send`: each process opens its own [`Transport`] on the thread
//! that uses it.

use crate::config::Config;
use crate::wire::{self, BatchHeader, BatchLayout, FrameError, FrameHeader, FrameShape, ParamsHeader, TransitionHeader};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

type EventService = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;
type PubSub<H> = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [f32], H>;
type AckService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u64], u64>;
type BoardPublisher = iceoryx2::port::publisher::Publisher<ipc::Service, [u64], u64>;
type BoardSubscriber = iceoryx2::port::subscriber::Subscriber<ipc::Service, [u64], u64>;

/// What failed in the transport, with the service it concerns.
#[derive(Debug, thiserror::Error)]
pub enum TransportError {
    #[error("run id `{0}` is not 1-64 chars of [A-Za-z0-9_.-]")]
    RunId(String),
    #[error("cannot create iceoryx2 node `{name}`: {msg}")]
    Node { name: String, msg: String },
    #[error("cannot open service `{service}`: {msg} (do all processes of the run use the same config?)")]
    Service { service: String, msg: String },
    #[error("cannot create a port on `{service}`: {msg} (too many processes for the config's sizes?)")]
    Port { service: String, msg: String },
    #[error("send on `{service}` failed: {msg}")]
    Send { service: String, msg: String },
    #[error("replay stalled: `{service}` buffer full for {waited_ms} ms; the frame was not delivered")]
    Stalled { service: String, waited_ms: u64 },
    #[error("receive on `{service}` failed: {msg}")]
    Receive { service: String, msg: String },
    #[error("wait on `{service}` failed: {msg}")]
    Wait { service: String, msg: String },
    #[error("snapshot v{version} not published: param[{index}] is not finite ({value})")]
    NonFiniteParams { version: u64, index: usize, value: f32 },
    #[error("actor id {actor} out of range: the config allows ids below {max} (env.actors + transport.spare_publishers)")]
    ActorId { actor: u32, max: usize },
    #[error("replay acknowledged {acked} of {sent} frames of this actor within the timeout ({queued} transitions still queued, unsent)")]
    Unacknowledged { sent: u64, acked: u64, queued: usize },
    #[error("transition has obs {obs} + action {act} floats, sender was sized for {max}")]
    TooLarge { obs: usize, act: usize, max: usize },
    #[error("the frame being packed holds its maximum of {max} transitions; send it first")]
    PackFull { max: usize },
    #[error("a frame packs transitions of one shape: obs {obs} + action {act} does not match the queued obs {want_obs} + action {want_act}")]
    MixedDims { obs: usize, act: usize, want_obs: usize, want_act: usize },
}

/// Why a parameter snapshot was refused.
#[derive(Debug, thiserror::Error)]
pub enum ParamsError {
    #[error("snapshot v{version} is for another network (layout hash {got:#x}, this actor's network has {want:#x}); learner and actor configs differ")]
    LayoutMismatch { version: u64, got: u64, want: u64 },
    #[error("snapshot v{version} has {got} floats, the network has {want}")]
    Length { version: u64, got: usize, want: usize },
    #[error(transparent)]
    Transport(#[from] TransportError),
}

/// Service sizes, derived from the config so every process agrees.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sizing {
    pub max_publishers: usize,
    pub max_param_subscribers: usize,
    pub max_nodes: usize,
    pub transition_buffer: usize,
    pub stall_timeout: Duration,
}

impl Sizing {
    pub fn from_config(cfg: &Config) -> Sizing {
        let t = &cfg.transport;
        let actors = cfg.env.actors + cfg.env.exec_actors.len();
        let max_publishers = (actors + t.spare_publishers).max(1);
        let max_param_subscribers = (actors + t.spare_subscribers).max(1);
        Sizing {
            max_publishers,
            max_param_subscribers,
            // actors, their spares, replay, learner, launcher, tools
            max_nodes: max_publishers + max_param_subscribers + 8,
            transition_buffer: t.transition_buffer,
            stall_timeout: Duration::from_millis(t.stall_timeout_ms),
        }
    }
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
        let name = format!("tcl/{run_id}/{role}");
        let node_name: NodeName = name
            .as_str()
            .try_into()
            .map_err(|e| TransportError::Node { name: name.clone(), msg: err_string(e) })?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| TransportError::Node { name: name.clone(), msg: err_string(e) })?;
        Ok(Transport { node, run_id: run_id.to_owned(), sizing })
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
        let _ = Node::<ipc::Service>::list(iceoryx2::config::Config::global_config(), |state| {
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

    fn transitions_service(&self) -> Result<(String, PubSub<FrameHeader>), TransportError> {
        let (s, n) = self.service_name("transitions")?;
        let svc = self
            .node
            .service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<FrameHeader>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(self.sizing.transition_buffer)
            .subscriber_max_borrowed_samples(4)
            .history_size(0)
            .max_publishers(self.sizing.max_publishers)
            .max_subscribers(2)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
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
    /// `[batches consumed]`) are boards.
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

    fn acks_service(&self) -> Result<(String, AckService), TransportError> {
        self.board_service("transitions.acks", self.sizing.max_publishers + 2)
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

    /// `batches`: replay -> learner, no overflow; at most `prefetch` batches
    /// are in flight (the learner hands back credits as it consumes them).
    fn batches_service(&self, prefetch: usize) -> Result<(String, PubSub<BatchHeader>), TransportError> {
        let (s, n) = self.service_name("batches")?;
        let svc = self
            .node
            .service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<BatchHeader>()
            .enable_safe_overflow(false)
            .subscriber_max_buffer_size(prefetch + 1)
            .subscriber_max_borrowed_samples(2)
            .history_size(0)
            .max_publishers(2)
            .max_subscribers(2)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
    }

    /// The replay's end of `batches`.
    pub fn batch_sender(&self, layout: BatchLayout, prefetch: usize) -> Result<BatchSender, TransportError> {
        let (service, svc) = self.batches_service(prefetch)?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(layout.len())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .backpressure_strategy(BackpressureStrategy::DiscardData)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.batches_ready()?;
        let notifier = notifier(&ev_name, &ev)?;
        let (cname, csvc) = self.board_service("batches.credits", 4)?;
        let credits = Self::board_subscriber(&cname, &csvc)?;
        Ok(BatchSender {
            publisher,
            notifier,
            credits,
            service,
            layout,
            prefetch: prefetch as u64,
            sent: 0,
            receiver: 0,
            consumed: 0,
            base: (0, 0),
            _svc: svc,
            _csvc: csvc,
        })
    }

    /// The learner's end of `batches`.
    pub fn batch_receiver(&self, layout: BatchLayout, prefetch: usize) -> Result<BatchReceiver, TransportError> {
        let (service, svc) = self.batches_service(prefetch)?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(prefetch + 1)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.batches_ready()?;
        let listener = listener(&ev_name, &ev)?;
        let (cname, csvc) = self.board_service("batches.credits", 4)?;
        let credits = Self::board_publisher(&cname, &csvc, 2)?;
        let (wname, wev) = self.transitions_ready()?;
        let wake_replay = notifier(&wname, &wev)?;
        let r = BatchReceiver { subscriber, listener, credits, wake_replay, service, layout, id: random_u64(), consumed: 0, _svc: svc, _csvc: csvc };
        // Announce this learner so the replay forgets batches sent to an old one.
        r.give_credit()?;
        Ok(r)
    }

    fn batches_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("batches.ready", 2, 2)
    }

    fn transitions_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("transitions.ready", self.sizing.max_publishers + 2, 2)
    }

    fn params_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("params.ready", 2, self.sizing.max_param_subscribers)
    }

    fn params_service(&self) -> Result<(String, PubSub<ParamsHeader>), TransportError> {
        let (s, n) = self.service_name("params")?;
        let svc = self
            .node
            .service_builder(&n)
            .publish_subscribe::<[f32]>()
            .user_header::<ParamsHeader>()
            .enable_safe_overflow(true)
            .history_size(1)
            .subscriber_max_buffer_size(1)
            .subscriber_max_borrowed_samples(1)
            .max_publishers(2)
            .max_subscribers(self.sizing.max_param_subscribers)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
    }

    /// A sender of transitions for `actor`, for transitions of up to
    /// `max_floats` (obs + action), one per frame.
    pub fn transition_sender(&self, actor: u32, max_floats: usize) -> Result<TransitionSender, TransportError> {
        self.transition_sender_packed(actor, max_floats, 1)
    }

    /// A sender whose frames pack up to `max_records` transitions
    /// ([`TransitionSender::queue`], [`TransitionSender::send_queued`]).
    pub fn transition_sender_packed(&self, actor: u32, max_floats: usize, max_records: usize) -> Result<TransitionSender, TransportError> {
        let max_records = max_records.max(1);
        if actor as usize >= self.sizing.max_publishers {
            return Err(TransportError::ActorId { actor, max: self.sizing.max_publishers });
        }
        let (service, svc) = self.transitions_service()?;
        let stalls = Arc::new(AtomicU64::new(0));
        let timeout = self.sizing.stall_timeout;
        let counter = stalls.clone();
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(max_records * (wire::RECORD_META + max_floats))
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(2)
            .backpressure_strategy(BackpressureStrategy::RetryUntilDelivered)
            .set_backpressure_handler(move |info: &iceoryx2::port::BackpressureInfo| {
                if info.retries == 0 {
                    counter.fetch_add(1, Ordering::Relaxed);
                }
                if info.elapsed_time < timeout {
                    BackpressureAction::Retry
                } else {
                    BackpressureAction::DiscardDataAndFail
                }
            })
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.transitions_ready()?;
        let notifier = notifier(&ev_name, &ev)?;
        let (ack_name, ack_svc) = self.acks_service()?;
        let acks = Self::board_subscriber(&ack_name, &ack_svc)?;
        Ok(TransitionSender {
            publisher,
            notifier,
            acks,
            service,
            run: wire::run_hash(&self.run_id),
            actor,
            sender: random_u64(),
            sent: std::cell::Cell::new(0),
            acked: std::cell::Cell::new(0),
            max_floats,
            max_records,
            pending: std::cell::RefCell::new(Pending { data: Vec::with_capacity(max_records * (wire::RECORD_META + max_floats)), count: 0, dims: (0, 0) }),
            stall_timeout: timeout,
            stalls,
            _svc: svc,
            _ack_svc: ack_svc,
        })
    }

    /// The replay's receiver; frames not matching `shape` are rejected.
    pub fn transition_receiver(&self, shape_dims: (u32, u32)) -> Result<TransitionReceiver, TransportError> {
        let (service, svc) = self.transitions_service()?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(self.sizing.transition_buffer)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.transitions_ready()?;
        let listener = listener(&ev_name, &ev)?;
        let (ack_name, ack_svc) = self.acks_service()?;
        let acks = Self::board_publisher(&ack_name, &ack_svc, 2 * self.sizing.max_publishers)?;
        Ok(TransitionReceiver {
            subscriber,
            listener,
            acks,
            receipts: std::cell::RefCell::new(Receipts {
                per_actor: vec![(0, 0); self.sizing.max_publishers],
                gaps: 0,
                dirty: false,
                published: std::time::Instant::now(),
            }),
            service,
            shape: FrameShape { run: wire::run_hash(&self.run_id), obs_dim: shape_dims.0, act_dim: shape_dims.1 },
            _svc: svc,
            _ack_svc: ack_svc,
        })
    }

    /// The learner's snapshot publisher for a network of `len` floats.
    pub fn params_publisher(&self, len: usize, layout_hash: u64) -> Result<ParamsPublisher, TransportError> {
        let (service, svc) = self.params_service()?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(len)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.params_ready()?;
        let notifier = notifier(&ev_name, &ev)?;
        Ok(ParamsPublisher { publisher, notifier, service, len, layout_hash, _svc: svc })
    }

    /// An actor's snapshot subscriber for a network of `len` floats.
    pub fn params_subscriber(&self, len: usize, layout_hash: u64) -> Result<ParamsSubscriber, TransportError> {
        let (service, svc) = self.params_service()?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(1)
            .history_request(1)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.params_ready()?;
        let listener = listener(&ev_name, &ev)?;
        Ok(ParamsSubscriber { subscriber, listener, service, len, layout_hash, version: 0, _svc: svc })
    }
}

/// An actor's end of `transitions`.
pub struct TransitionSender {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [f32], FrameHeader>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    acks: BoardSubscriber,
    service: String,
    run: u64,
    actor: u32,
    sender: u64,
    sent: std::cell::Cell<u64>,
    acked: std::cell::Cell<u64>,
    max_floats: usize,
    max_records: usize,
    pending: std::cell::RefCell<Pending>,
    stall_timeout: Duration,
    stalls: Arc<AtomicU64>,
    _svc: PubSub<FrameHeader>,
    _ack_svc: AckService,
}

/// Records queued for the next frame.
struct Pending {
    data: Vec<f32>,
    count: usize,
    dims: (usize, usize),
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

impl TransitionSender {
    /// Sends one transition in a frame (with whatever was queued before
    /// it). `header`'s run, actor, dims, sender, seq and stamp are the
    /// frame's. Waits while the replay's buffer is full or the replay is not
    /// (yet) attached; after the stall timeout returns
    /// [`TransportError::Stalled`], nothing was delivered and the caller
    /// still owns this transition (send it again).
    pub fn send(&self, header: TransitionHeader, obs: &[f32], action: &[f32]) -> Result<(), TransportError> {
        let before = {
            let p = self.pending.borrow();
            (p.data.len(), p.count)
        };
        self.queue(header, obs, action)?;
        let r = self.send_queued();
        if r.is_err() {
            let mut p = self.pending.borrow_mut();
            p.data.truncate(before.0);
            p.count = before.1;
        }
        r
    }

    /// Adds one transition to the frame being packed (sent by
    /// [`Self::send_queued`]); all transitions of a frame share their dims.
    pub fn queue(&self, header: TransitionHeader, obs: &[f32], action: &[f32]) -> Result<(), TransportError> {
        let (o, a) = (obs.len(), action.len());
        if o + a > self.max_floats {
            return Err(TransportError::TooLarge { obs: o, act: a, max: self.max_floats });
        }
        let mut p = self.pending.borrow_mut();
        if p.count == self.max_records {
            return Err(TransportError::PackFull { max: self.max_records });
        }
        if p.count > 0 && p.dims != (o, a) {
            return Err(TransportError::MixedDims { obs: o, act: a, want_obs: p.dims.0, want_act: p.dims.1 });
        }
        p.data.extend_from_slice(&wire::record_meta(&header));
        p.data.extend_from_slice(obs);
        p.data.extend_from_slice(action);
        p.dims = (o, a);
        p.count += 1;
        Ok(())
    }

    /// Transitions queued and not yet sent.
    pub fn queued(&self) -> usize {
        self.pending.borrow().count
    }

    /// The most transitions a frame of this sender packs.
    pub fn max_records(&self) -> usize {
        self.max_records
    }

    /// Sends the queued transitions as one frame (nothing when none are
    /// queued). On [`TransportError::Stalled`] they stay queued.
    pub fn send_queued(&self) -> Result<(), TransportError> {
        let mut p = self.pending.borrow_mut();
        if p.count == 0 {
            return Ok(());
        }
        let header = FrameHeader { run: self.run, actor: self.actor, count: p.count as u32, obs_dim: p.dims.0 as u32, act_dim: p.dims.1 as u32, ..Default::default() };
        let data = &p.data;
        self.deliver(header, data.len(), |buf| {
            for (d, s) in buf.iter_mut().zip(data.iter()) {
                d.write(*s);
            }
        })?;
        p.data.clear();
        p.count = 0;
        Ok(())
    }

    /// Loans a sample of `n` floats, lets `write` fill all of them, and sends
    /// it until one receiver took it. iceoryx2 reports a frame that found a
    /// full queue of a not-yet-attached receiver as delivered to nobody
    /// (Ok(0)); such a frame is written and sent again, never lost.
    fn deliver(&self, mut header: FrameHeader, n: usize, write: impl Fn(&mut [std::mem::MaybeUninit<f32>])) -> Result<(), TransportError> {
        let start = std::time::Instant::now();
        let send_err = |e: String| TransportError::Send { service: self.service.clone(), msg: e };
        loop {
            let mut sample = self.publisher.loan_slice_uninit(n).map_err(|e| send_err(err_string(e)))?;
            header.sender = self.sender;
            header.seq = self.sent.get();
            header.stamp_ns = wire::monotonic_ns();
            *sample.user_header_mut() = header;
            write(sample.payload_mut());
            // SAFETY: `write` initialised all n floats.
            let sample = unsafe { sample.assume_init() };
            let stalled = match sample.send() {
                Ok(0) => start.elapsed() >= self.stall_timeout,
                Ok(_) => {
                    self.sent.set(self.sent.get() + 1);
                    return Ok(());
                }
                Err(iceoryx2::port::SendError::UnableToDeliver) => true,
                Err(e) => return Err(send_err(err_string(e))),
            };
            if stalled {
                return Err(TransportError::Stalled {
                    service: self.service.clone(),
                    waited_ms: start.elapsed().as_millis() as u64,
                });
            }
            std::thread::yield_now();
        }
    }

    /// Sends a one-record frame with `header`'s run, dims and fields and
    /// `payload` as its obs ++ action exactly as given: for tools and tests
    /// that must produce any frame, valid or not. The receiver validates
    /// every frame.
    pub fn send_raw(&self, header: TransitionHeader, payload: &[f32]) -> Result<(), TransportError> {
        let frame = FrameHeader { run: header.run, actor: self.actor, count: 1, obs_dim: header.obs_dim, act_dim: header.act_dim, ..Default::default() };
        let mut rec = vec![0.0; wire::RECORD_META + payload.len()];
        wire::encode_record(&header, &[], &[], &mut rec[..wire::RECORD_META]);
        rec[wire::RECORD_META..].copy_from_slice(payload);
        self.deliver(frame, rec.len(), |buf| {
            for (d, s) in buf.iter_mut().zip(&rec) {
                d.write(*s);
            }
        })
    }

    /// Frames the replay has acknowledged from this sender instance.
    pub fn acknowledged(&self) -> Result<u64, TransportError> {
        let mut acked = self.acked.get();
        while let Some(s) = self
            .acks
            .receive()
            .map_err(|e| TransportError::Receive { service: format!("{}.acks", self.service), msg: err_string(e) })?
        {
            let p = s.payload();
            let i = 2 * self.actor as usize;
            if p.len() > i + 1 && p[i] == self.sender {
                acked = acked.max(p[i + 1]);
            }
        }
        self.acked.set(acked);
        Ok(acked)
    }

    /// Frames sent by this sender instance.
    pub fn sent(&self) -> u64 {
        self.sent.get()
    }

    /// Waits until the replay has taken every frame this sender sent, so
    /// that closing the port loses nothing (a publisher's undelivered frames
    /// vanish with it). Call before a clean exit.
    pub fn close(self, timeout: Duration) -> Result<(), TransportError> {
        self.flush(timeout)
    }

    /// Sends what is queued, then waits up to `timeout` until the replay has
    /// taken every frame sent so far.
    pub fn flush(&self, timeout: Duration) -> Result<(), TransportError> {
        let end = std::time::Instant::now() + timeout;
        loop {
            match self.send_queued() {
                Err(TransportError::Stalled { .. }) if std::time::Instant::now() < end => {}
                Err(TransportError::Stalled { .. }) => break,
                r => r?,
            }
            if self.queued() == 0 {
                break;
            }
        }
        loop {
            let acked = self.acknowledged()?;
            let queued = self.queued();
            if acked >= self.sent.get() && queued == 0 {
                return Ok(());
            }
            if std::time::Instant::now() >= end {
                return Err(TransportError::Unacknowledged { sent: self.sent.get(), acked, queued });
            }
            self.notify()?;
            std::thread::sleep(Duration::from_millis(2));
        }
    }

    /// Wakes the replay; call once after a burst of sends.
    pub fn notify(&self) -> Result<(), TransportError> {
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| TransportError::Send { service: format!("{}.ready", self.service), msg: err_string(e) })
    }

    /// How many sends found the replay's buffer full and had to wait.
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }
}

/// A frame that passed the checks.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub header: &'a TransitionHeader,
    pub obs: &'a [f32],
    pub action: &'a [f32],
}

/// The replay's end of `transitions`.
pub struct TransitionReceiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], FrameHeader>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    acks: BoardPublisher,
    receipts: std::cell::RefCell<Receipts>,
    service: String,
    shape: FrameShape,
    _svc: PubSub<FrameHeader>,
    _ack_svc: AckService,
}

/// Per actor id: (sender instance, frames taken from it).
struct Receipts {
    per_actor: Vec<(u64, u64)>,
    gaps: u64,
    dirty: bool,
    published: std::time::Instant,
}

impl Receipts {
    /// Records a frame; counts a gap when frames of one sender went missing.
    fn record(&mut self, h: &FrameHeader) {
        if let Some(r) = self.per_actor.get_mut(h.actor as usize) {
            if r.0 == h.sender && h.seq > r.1 {
                self.gaps += h.seq - r.1;
            }
            *r = (h.sender, h.seq + 1);
            self.dirty = true;
        }
    }
}

impl TransitionReceiver {
    /// Receives up to `max` frames: each valid transition goes to `accept`,
    /// each invalid frame or transition to `reject` (it never reaches
    /// `accept`). Returns how many frames were taken from shared memory.
    pub fn drain(
        &self,
        max: usize,
        mut accept: impl FnMut(Frame<'_>),
        mut reject: impl FnMut(FrameError),
    ) -> Result<usize, TransportError> {
        let mut n = 0;
        while n < max {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| TransportError::Receive { service: self.service.clone(), msg: err_string(e) })?;
            let Some(sample) = sample else { break };
            n += 1;
            let f = sample.user_header();
            self.receipts.borrow_mut().record(f);
            let p = sample.payload();
            if let Err(e) = wire::check_frame(f, p, &self.shape) {
                reject(e);
                continue;
            }
            let od = f.obs_dim as usize;
            for rec in p.chunks_exact(wire::record_len(od, f.act_dim as usize)) {
                let h = wire::decode_record(f, rec);
                let (obs, action) = rec[wire::RECORD_META..].split_at(od);
                match wire::check_record(&h, obs, action) {
                    Ok(()) => accept(Frame { header: &h, obs, action }),
                    Err(e) => reject(e),
                }
            }
        }
        if n < max || self.receipts.borrow().published.elapsed() > Duration::from_millis(5) {
            self.publish_acks()?;
        }
        Ok(n)
    }

    /// Publishes the receipts if they changed (drain does this when the
    /// queue runs dry and at least every 5 ms).
    pub fn publish_acks(&self) -> Result<(), TransportError> {
        let mut r = self.receipts.borrow_mut();
        if !r.dirty {
            return Ok(());
        }
        let send_err = |msg: String| TransportError::Send { service: format!("{}.acks", self.service), msg };
        let sample = self
            .acks
            .loan_slice_uninit(2 * r.per_actor.len())
            .map_err(|e| send_err(err_string(e)))?;
        let sample = sample.write_from_fn(|i| if i % 2 == 0 { r.per_actor[i / 2].0 } else { r.per_actor[i / 2].1 });
        sample.send().map_err(|e| send_err(err_string(e)))?;
        r.dirty = false;
        r.published = std::time::Instant::now();
        Ok(())
    }

    /// Frames that never arrived from senders still attached (sequence gaps).
    pub fn gaps(&self) -> u64 {
        self.receipts.borrow().gaps
    }

    /// Sleeps until a sender notifies or `timeout` passes. Returns the
    /// number of notifications seen.
    pub fn wait(&self, timeout: Duration) -> Result<u64, TransportError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .or_else(interrupted_is_wakeup)
            .map_err(|e| TransportError::Wait { service: format!("{}.ready", self.service), msg: err_string(e) })
    }

    /// Publishers now attached to `transitions` (dead ones count until
    /// [`Transport::cleanup_dead_nodes`] removed them).
    pub fn publishers(&self) -> usize {
        self._svc.dynamic_config().number_of_publishers()
    }

    /// The shape every accepted frame has.
    pub fn shape(&self) -> FrameShape {
        self.shape
    }
}

/// The learner's end of `params`.
pub struct ParamsPublisher {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [f32], ParamsHeader>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    service: String,
    len: usize,
    layout_hash: u64,
    _svc: PubSub<ParamsHeader>,
}

impl ParamsPublisher {
    /// Publishes a snapshot; `fill` writes the `len` floats in place. A
    /// snapshot holding NaN/Inf is refused here, so actors never see one
    /// (they check layout and length only, keeping adoption cheap).
    pub fn publish_with(&self, version: u64, updates: u64, fill: impl FnOnce(&mut [f32])) -> Result<(), TransportError> {
        let mut sample = self
            .publisher
            .loan_slice(self.len)
            .map_err(|e| TransportError::Send { service: self.service.clone(), msg: err_string(e) })?;
        *sample.user_header_mut() = ParamsHeader {
            version,
            layout_hash: self.layout_hash,
            len: self.len as u64,
            updates,
            stamp_ns: wire::monotonic_ns(),
        };
        fill(sample.payload_mut());
        if let Some((index, value)) = wire::first_non_finite(sample.payload()) {
            return Err(TransportError::NonFiniteParams { version, index, value });
        }
        sample
            .send()
            .map_err(|e| TransportError::Send { service: self.service.clone(), msg: err_string(e) })?;
        self.notifier
            .notify()
            .map(|_| ())
            .map_err(|e| TransportError::Send { service: format!("{}.ready", self.service), msg: err_string(e) })
    }

    /// Publishes a snapshot copied from `params`.
    pub fn publish(&self, version: u64, updates: u64, params: &[f32]) -> Result<(), TransportError> {
        assert_eq!(params.len(), self.len, "snapshot length must match the publisher's network");
        self.publish_with(version, updates, |dst| dst.copy_from_slice(params))
    }

    /// Delivers the newest snapshot to subscribers that joined since the
    /// last send; call it while idle so late actors are served at once.
    pub fn maintain(&self) -> Result<(), TransportError> {
        self.publisher
            .update_connections()
            .map_err(|e| TransportError::Send { service: self.service.clone(), msg: err_string(e) })
    }
}

/// An actor's end of `params`.
pub struct ParamsSubscriber {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], ParamsHeader>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    service: String,
    len: usize,
    layout_hash: u64,
    version: u64,
    _svc: PubSub<ParamsHeader>,
}

impl ParamsSubscriber {
    /// Hands the newest snapshot newer than the last adopted one to `adopt`
    /// in place (zero copy), returning its header and `adopt`'s result;
    /// `None` when there is none. A snapshot for another network or of the
    /// wrong length is refused and `adopt` is not called (non-finite ones
    /// never get published: see [`ParamsPublisher::publish_with`]).
    pub fn poll_with<R>(
        &mut self,
        mut adopt: impl FnMut(&ParamsHeader, &[f32]) -> R,
    ) -> Result<Option<(ParamsHeader, R)>, ParamsError> {
        let mut adopted = None;
        loop {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| TransportError::Receive { service: self.service.clone(), msg: err_string(e) })?;
            let Some(sample) = sample else { break };
            let h = *sample.user_header();
            if h.version <= self.version {
                continue;
            }
            if h.layout_hash != self.layout_hash {
                return Err(ParamsError::LayoutMismatch { version: h.version, got: h.layout_hash, want: self.layout_hash });
            }
            let p = sample.payload();
            if p.len() != self.len || h.len as usize != self.len {
                return Err(ParamsError::Length { version: h.version, got: p.len(), want: self.len });
            }
            let r = adopt(&h, p);
            self.version = h.version;
            adopted = Some((h, r));
        }
        Ok(adopted)
    }

    /// Copies the newest new snapshot into `dst` (see [`Self::poll_with`]);
    /// on refusal `dst` is left as it was.
    pub fn poll(&mut self, dst: &mut [f32]) -> Result<Option<ParamsHeader>, ParamsError> {
        if dst.len() != self.len {
            return Err(ParamsError::Length { version: 0, got: dst.len(), want: self.len });
        }
        Ok(self.poll_with(|_, p| dst.copy_from_slice(p))?.map(|(h, ())| h))
    }

    /// Sleeps until the learner announces a snapshot or `timeout` passes
    /// (for actors that must not act before they hold a policy).
    pub fn wait(&self, timeout: Duration) -> Result<u64, TransportError> {
        self.listener
            .timed_wait(|_| {}, timeout)
            .or_else(interrupted_is_wakeup)
            .map_err(|e| TransportError::Wait { service: format!("{}.ready", self.service), msg: err_string(e) })
    }

    /// Version of the last adopted snapshot (0 = none yet).
    pub fn version(&self) -> u64 {
        self.version
    }
}

/// The replay's end of `batches`.
pub struct BatchSender {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [f32], BatchHeader>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    credits: BoardSubscriber,
    service: String,
    layout: BatchLayout,
    prefetch: u64,
    sent: u64,
    /// Id of the learner's receiver whose credits we count.
    receiver: u64,
    consumed: u64,
    /// (sent, consumed) when that receiver was first seen.
    base: (u64, u64),
    _svc: PubSub<BatchHeader>,
    _csvc: AckService,
}

impl BatchSender {
    /// Batches sent and not yet consumed by the learner.
    pub fn in_flight(&mut self) -> Result<u64, TransportError> {
        while let Some(s) = self
            .credits
            .receive()
            .map_err(|e| TransportError::Receive { service: format!("{}.credits", self.service), msg: err_string(e) })?
        {
            if let &[receiver, consumed] = s.payload() {
                if receiver != self.receiver {
                    // A new learner: what was in flight went with the old one.
                    self.receiver = receiver;
                    self.base = (self.sent, consumed);
                }
                self.consumed = consumed;
            }
        }
        let sent = self.sent - self.base.0;
        let consumed = self.consumed.saturating_sub(self.base.1);
        Ok(sent.saturating_sub(consumed))
    }

    /// True when the learner has room for another batch.
    pub fn has_room(&mut self) -> Result<bool, TransportError> {
        Ok(self.in_flight()? < self.prefetch)
    }

    /// Loans a batch, lets `fill` write it in place (returning false to
    /// abandon it), and sends it. Returns whether a batch was delivered.
    pub fn send_with(&mut self, inserted: u64, burn_in: u32, fill: impl FnOnce(&mut [f32]) -> bool) -> Result<bool, TransportError> {
        let send_err = |msg: String| TransportError::Send { service: self.service.clone(), msg };
        let l = self.layout;
        let mut sample = self.publisher.loan_slice(l.len()).map_err(|e| send_err(err_string(e)))?;
        *sample.user_header_mut() = BatchHeader {
            seq: self.sent,
            inserted,
            n: l.n as u32,
            t: l.t as u32,
            obs_dim: l.obs_dim as u32,
            act_dim: l.act_dim as u32,
            burn_in,
            _pad: 0,
        };
        if !fill(sample.payload_mut()) {
            return Ok(false);
        }
        let delivered = sample.send().map_err(|e| send_err(err_string(e)))?;
        if delivered == 0 {
            return Ok(false);
        }
        self.sent += 1;
        self.notifier.notify().map_err(|e| send_err(err_string(e)))?;
        Ok(true)
    }

    /// Batches delivered so far.
    pub fn sent(&self) -> u64 {
        self.sent
    }
}

/// The learner's end of `batches`.
pub struct BatchReceiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], BatchHeader>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    credits: BoardPublisher,
    wake_replay: iceoryx2::port::notifier::Notifier<ipc::Service>,
    service: String,
    layout: BatchLayout,
    id: u64,
    consumed: u64,
    _svc: PubSub<BatchHeader>,
    _csvc: AckService,
}

/// Why a received batch was refused.
#[derive(Debug, thiserror::Error)]
pub enum BatchError {
    #[error("batch {seq} has layout n={n} t={t} obs={obs} act={act} and {len} floats; the learner expects {want:?}")]
    Layout { seq: u64, n: u32, t: u32, obs: u32, act: u32, len: usize, want: BatchLayout },
    #[error(transparent)]
    Transport(#[from] TransportError),
}

impl BatchReceiver {
    /// Waits up to `timeout` for a batch and hands it to `use_batch` in
    /// place; the credit goes back to the replay afterwards. `None` on
    /// timeout.
    pub fn recv_with<R>(&mut self, timeout: Duration, use_batch: impl FnOnce(&BatchHeader, &[f32]) -> R) -> Result<Option<R>, BatchError> {
        let recv_err = |e| TransportError::Receive { service: self.service.clone(), msg: err_string(e) };
        let mut sample = self.subscriber.receive().map_err(recv_err)?;
        if sample.is_none() {
            self.listener
                .timed_wait(|_| {}, timeout)
                .or_else(interrupted_is_wakeup)
                .map_err(|e| TransportError::Wait { service: format!("{}.ready", self.service), msg: err_string(e) })?;
            sample = self.subscriber.receive().map_err(recv_err)?;
        }
        let Some(sample) = sample else { return Ok(None) };
        let h = *sample.user_header();
        let p = sample.payload();
        let result = if BatchLayout::of_header(&h) != self.layout || p.len() != self.layout.len() {
            Err(BatchError::Layout { seq: h.seq, n: h.n, t: h.t, obs: h.obs_dim, act: h.act_dim, len: p.len(), want: self.layout })
        } else {
            Ok(use_batch(&h, p))
        };
        drop(sample);
        self.consumed += 1;
        self.give_credit()?;
        result.map(Some)
    }

    fn give_credit(&self) -> Result<(), TransportError> {
        let err = |e: String| TransportError::Send { service: format!("{}.credits", self.service), msg: e };
        let s = self.credits.loan_slice_uninit(2).map_err(|e| err(err_string(e)))?;
        s.write_from_slice(&[self.id, self.consumed]).send().map_err(|e| err(err_string(e)))?;
        self.wake_replay.notify().map_err(|e| err(err_string(e)))?;
        Ok(())
    }

    /// Batches consumed so far.
    pub fn consumed(&self) -> u64 {
        self.consumed
    }
}
