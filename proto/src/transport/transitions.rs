//! `transitions` (actors -> replay), with its wake-up event
//! `transitions.ready` and the replay's receipts board `transitions.acks`.

use super::outbox::Outbox;
use super::receipts::{Admit, Mark, Receipts};
use super::{err_string, interrupted_is_wakeup, listener, notifier, random_u64, AckService, BoardPublisher, BoardSubscriber, EventService, PubSub, Transport, TransportError};
use crate::wire::{self, FrameError, FrameHeader, FrameShape, TransitionHeader};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

impl Transport {
    pub(super) fn transitions_service(&self) -> Result<(String, PubSub<FrameHeader>), TransportError> {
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

    /// Also notified by the learner as it consumes batches (see
    /// [`Transport::batch_receiver`]).
    pub(super) fn transitions_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("transitions.ready", self.sizing.max_publishers + 2, 2)
    }

    pub(super) fn acks_service(&self) -> Result<(String, AckService), TransportError> {
        self.board_service("transitions.acks", self.sizing.max_publishers + 2)
    }

    /// A sender of transitions for `actor`, for transitions of up to
    /// `max_floats` (obs + action + acting state), one per frame.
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
        let tx = TransitionSender {
            publisher,
            notifier,
            acks,
            service,
            run: wire::run_hash(&self.run_id),
            actor,
            sender: random_u64(),
            sent: std::cell::Cell::new(0),
            acked: std::cell::Cell::new(0),
            taken: std::cell::Cell::new(0),
            progress_at: std::cell::Cell::new(std::time::Instant::now()),
            resend_after: self.sizing.resend_after,
            window: if actor as usize >= self.sizing.first_remote { self.sizing.link_window } else { u64::MAX },
            lost: std::cell::Cell::new(0),
            replay: std::cell::Cell::new(0),
            outbox: std::cell::RefCell::new(Outbox::new(self.sizing.resend_bytes)),
            resent: std::cell::Cell::new(0),
            since_poll: std::cell::Cell::new(0),
            max_floats,
            max_records,
            pending: std::cell::RefCell::new(Pending { data: Vec::with_capacity(max_records * (wire::RECORD_META + max_floats)), count: 0, dims: (0, 0, 0) }),
            stall_timeout: timeout,
            stalls,
            _svc: svc,
            _ack_svc: ack_svc,
        };
        tx.poll_acks()?;
        Ok(tx)
    }

    /// A receiver for transitions without acting state that acknowledges
    /// each frame once taken; frames not matching `(obs_dim, act_dim)` are
    /// rejected.
    pub fn transition_receiver(&self, shape_dims: (u32, u32)) -> Result<TransitionReceiver, TransportError> {
        self.transition_receiver_with_state((shape_dims.0, shape_dims.1, 0))
    }

    /// A receiver that acknowledges each frame once taken; frames not
    /// matching `(obs_dim, act_dim, state_dim)` are rejected.
    pub fn transition_receiver_with_state(&self, shape_dims: (u32, u32, u32)) -> Result<TransitionReceiver, TransportError> {
        let instance = replay_instance();
        self.receiver(shape_dims, Receipts::taken_is_acked(instance, self.sizing.max_publishers))
    }

    /// The replay's receiver: it acknowledges only what
    /// [`TransitionReceiver::acknowledge`] says is stored (durably), and
    /// starts from the marks `restored` with the replay's state, so that
    /// senders resend exactly what it lost.
    pub fn transition_receiver_durable(&self, shape_dims: (u32, u32, u32), restored: &[Mark]) -> Result<TransitionReceiver, TransportError> {
        let instance = replay_instance();
        self.receiver(shape_dims, Receipts::durable(instance, self.sizing.max_publishers, restored))
    }

    fn receiver(&self, shape_dims: (u32, u32, u32), receipts: Receipts) -> Result<TransitionReceiver, TransportError> {
        let (service, svc) = self.transitions_service()?;
        // The board first: a sender sends only once it knows this instance.
        let (ack_name, ack_svc) = self.acks_service()?;
        let acks = Self::board_publisher(&ack_name, &ack_svc, BOARD_WORDS * self.sizing.max_publishers)?;
        let rx_acks = TransitionReceiver::publish_board(&acks, &receipts, &service)?;
        let subscriber = svc
            .subscriber_builder()
            .buffer_size(self.sizing.transition_buffer)
            .create()
            .map_err(|e| TransportError::Port { service: service.clone(), msg: err_string(e) })?;
        let (ev_name, ev) = self.transitions_ready()?;
        let listener = listener(&ev_name, &ev)?;
        Ok(TransitionReceiver {
            subscriber,
            listener,
            acks,
            receipts: std::cell::RefCell::new(receipts),
            published: std::cell::Cell::new(rx_acks),
            checks: std::cell::RefCell::new(Vec::new()),
            service,
            shape: FrameShape {
                run: wire::run_hash(&self.run_id),
                obs_dim: shape_dims.0,
                act_dim: shape_dims.1,
                state_dim: shape_dims.2,
                max_actors: self.sizing.max_publishers as u32,
            },
            _svc: svc,
            _ack_svc: ack_svc,
        })
    }
}

/// A wake-up of the replay alone: a link tunnel notifies it after it
/// published frames it received from another host (the senders' own
/// notifications cross the link apart from their frames, often first).
pub struct ReadyNotifier {
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    name: String,
    _svc: EventService,
}

impl ReadyNotifier {
    pub fn notify(&self) -> Result<(), TransportError> {
        self.notifier.notify().map(|_| ()).map_err(|e| TransportError::Send { service: self.name.clone(), msg: err_string(e) })
    }
}

impl Transport {
    /// A [`ReadyNotifier`] on `transitions.ready`.
    pub fn transitions_ready_notifier(&self) -> Result<ReadyNotifier, TransportError> {
        let (name, svc) = self.transitions_ready()?;
        Ok(ReadyNotifier { notifier: notifier(&name, &svc)?, name, _svc: svc })
    }
}

/// A random non-zero id of one replay instance (0 means "none seen").
fn replay_instance() -> u32 {
    loop {
        let x = random_u64();
        let id = (x ^ (x >> 32)) as u32;
        if id != 0 {
            return id;
        }
    }
}

/// An actor's end of `transitions`. Every frame it sends is kept (in its
/// outbox, bounded by `transport.resend_buffer_mb`) until the replay
/// acknowledges it; when the acks board shows a new replay instance, the
/// frames that replay does not have are sent again first, in order.
pub struct TransitionSender {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [f32], FrameHeader>,
    notifier: iceoryx2::port::notifier::Notifier<ipc::Service>,
    acks: BoardSubscriber,
    service: String,
    run: u64,
    actor: u32,
    sender: u64,
    sent: std::cell::Cell<u64>,
    /// The current replay's mark for this sender.
    acked: std::cell::Cell<u64>,
    /// How far the current replay has taken this sender's frames.
    taken: std::cell::Cell<u64>,
    /// When the board last showed the replay taking or acknowledging more.
    progress_at: std::cell::Cell<std::time::Instant>,
    /// Frames sent and not taken for this long are taken as lost on the
    /// way (a link tunnel over a network) and sent again.
    resend_after: Duration,
    /// Times frames were sent again because they were lost on the way.
    lost: std::cell::Cell<u64>,
    /// Frames sent and not yet taken at most (a remote actor's link window;
    /// unbounded for a local one, which the replay's buffer bounds).
    window: u64,
    /// The replay instance frames are addressed to (0: none seen yet).
    replay: std::cell::Cell<u32>,
    outbox: std::cell::RefCell<Outbox>,
    resent: std::cell::Cell<u64>,
    /// Frames sent since the acks board was last read.
    since_poll: std::cell::Cell<u32>,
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
    /// obs, action and state widths of the queued records.
    dims: (usize, usize, usize),
}

impl TransitionSender {
    /// Sends one transition in a frame (with whatever was queued before
    /// it). `header`'s run, actor, dims, sender, seq and stamp are the
    /// frame's. Waits while the replay's buffer or this sender's outbox is
    /// full or no replay is attached (yet); after the stall timeout returns
    /// [`TransportError::Stalled`] and the caller still owns this
    /// transition (send it again: should a signal have cut a send short
    /// after delivery, the replay drops the copy by its sequence number).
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
        self.queue_with_state(header, obs, action, &[])
    }

    /// [`Self::queue`] with the acting state the policy had before the step.
    pub fn queue_with_state(&self, header: TransitionHeader, obs: &[f32], action: &[f32], state: &[f32]) -> Result<(), TransportError> {
        let (o, a, st) = (obs.len(), action.len(), state.len());
        if o + a + st > self.max_floats {
            return Err(TransportError::TooLarge { obs: o, act: a, state: st, max: self.max_floats });
        }
        let mut p = self.pending.borrow_mut();
        if p.count == self.max_records {
            return Err(TransportError::PackFull { max: self.max_records });
        }
        if p.count > 0 && p.dims != (o, a, st) {
            return Err(TransportError::MixedDims { got: (o, a, st), want: p.dims });
        }
        p.data.extend_from_slice(&wire::record_meta(&header));
        p.data.extend_from_slice(obs);
        p.data.extend_from_slice(action);
        p.data.extend_from_slice(state);
        p.dims = (o, a, st);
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

    /// Sends the queued transitions as one frame (after any resend a
    /// replay restart asks for; with nothing queued, only those). On
    /// [`TransportError::Stalled`] they stay queued.
    pub fn send_queued(&self) -> Result<(), TransportError> {
        let mut p = self.pending.borrow_mut();
        if p.count == 0 {
            return self.deliver(None).map_err(|(e, _)| e);
        }
        let header = FrameHeader {
            run: self.run,
            actor: self.actor,
            count: p.count as u32,
            obs_dim: p.dims.0 as u32,
            act_dim: p.dims.1 as u32,
            state_dim: p.dims.2 as u32,
            ..Default::default()
        };
        let data = std::mem::take(&mut p.data);
        match self.deliver(Some((header, data))) {
            Ok(()) => {
                p.count = 0;
                p.data = self.outbox.borrow_mut().buffer(self.max_records * (wire::RECORD_META + self.max_floats));
                Ok(())
            }
            Err((e, data)) => {
                p.data = data.expect("a new frame's data comes back with its error");
                Err(e)
            }
        }
    }

    /// Sends what the outbox has to resend, then `new` (if given) as the
    /// next frame, until delivered or the stall timeout. On an error a new
    /// frame's data comes back to the caller.
    fn deliver(&self, mut new: Option<(FrameHeader, Vec<f32>)>) -> Result<(), DeliverError> {
        let start = std::time::Instant::now();
        let mut waited = false;
        let mut last_notify = None;
        loop {
            // The board is read every few frames, and whenever waiting: a
            // replay restart noticed a few frames late only means those
            // are dropped as stale there and sent again.
            let room = new.as_ref().is_none_or(|(_, d)| self.outbox.borrow().has_room(d.len())) && self.in_window(self.sent.get());
            if waited || new.is_none() || !room || self.replay.get() == 0 || self.since_poll.get() >= POLL_EVERY {
                self.poll_acks().map_err(|e| (e, take_data(&mut new)))?;
                self.since_poll.set(0);
            }
            let resent = {
                let o = self.outbox.borrow();
                o.next_resend().filter(|k| self.in_window(k.header.seq)).map(|k| self.try_publish(k.header, &k.data))
            };
            if let Some(r) = resent {
                if r.map_err(|e| (e, take_data(&mut new)))? {
                    self.outbox.borrow_mut().resent();
                    self.resent.set(self.resent.get() + 1);
                    continue;
                }
            } else if self.outbox.borrow().next_resend().is_some() {
                // Resends wait for the window.
            } else if let Some((header, data)) = new.as_mut() {
                let ready = self.replay.get() != 0 && self.outbox.borrow().has_room(data.len()) && self.in_window(self.sent.get());
                header.seq = self.sent.get();
                if ready {
                    match self.try_publish(*header, data) {
                        Ok(true) => {
                            let (header, data) = new.take().expect("checked");
                            self.sent.set(self.sent.get() + 1);
                            self.since_poll.set(self.since_poll.get() + 1);
                            self.outbox.borrow_mut().push(header, data);
                            if !self.in_window(self.sent.get()) {
                                // The window is full: the replay must take some
                                // before more can go, so wake it now.
                                let _ = self.notifier.notify();
                            }
                            return Ok(());
                        }
                        Ok(false) => {}
                        Err(e) => return Err((e, take_data(&mut new))),
                    }
                }
            } else {
                return Ok(());
            }
            if !waited {
                waited = true;
                self.stalls.fetch_add(1, Ordering::Relaxed);
            }
            if start.elapsed() >= self.stall_timeout {
                let e = TransportError::Stalled { service: self.service.clone(), waited_ms: start.elapsed().as_millis() as u64 };
                return Err((e, take_data(&mut new)));
            }
            // The replay may be waiting for a wake-up to drain (not at
            // every retry: over a link tunnel each wake-up is a message).
            if last_notify.is_none_or(|t: std::time::Instant| t.elapsed() >= NOTIFY_EVERY) {
                let _ = self.notifier.notify();
                last_notify = Some(std::time::Instant::now());
            }
            std::thread::sleep(Duration::from_micros(200));
        }
    }

    /// Whether frame `seq` may go: fewer than `window` frames before it
    /// are sent and not yet taken.
    fn in_window(&self, seq: u64) -> bool {
        seq < self.taken.get().saturating_add(self.window)
    }

    /// One attempt to hand a frame to the replay: false when no replay took
    /// it for sure (none attached, its buffer stayed full, or a signal). iceoryx2 reports a
    /// frame that found a full queue of a not-yet-attached receiver as
    /// delivered to nobody (Ok(0)); such a frame is sent again, never lost.
    fn try_publish(&self, mut header: FrameHeader, data: &[f32]) -> Result<bool, TransportError> {
        let send_err = |e: String| TransportError::Send { service: self.service.clone(), msg: e };
        let mut sample = self.publisher.loan_slice_uninit(data.len()).map_err(|e| send_err(err_string(e)))?;
        header.sender = self.sender;
        header.replay = self.replay.get();
        header.kept_from = self.outbox.borrow().oldest().unwrap_or(header.seq);
        header.stamp_ns = wire::monotonic_ns();
        *sample.user_header_mut() = header;
        let sample = sample.write_from_slice(data);
        match sample.send() {
            Ok(0) => Ok(false),
            Ok(_) => Ok(true),
            Err(iceoryx2::port::SendError::UnableToDeliver) => Ok(false),
            // A signal (EINTR) cut a blocking send short, delivered or not:
            // sent again with the same sequence number, a copy is dropped.
            Err(iceoryx2::port::SendError::InternalError) => Ok(false),
            Err(e) => Err(send_err(err_string(e))),
        }
    }

    /// Reads the acks board: forgets what the replay has acknowledged, and
    /// rewinds the outbox when the board is a new replay instance's.
    fn poll_acks(&self) -> Result<(), TransportError> {
        while let Some(s) = self
            .acks
            .receive()
            .map_err(|e| TransportError::Receive { service: format!("{}.acks", self.service), msg: err_string(e) })?
        {
            let instance = *s.user_header() as u32;
            let mut outbox = self.outbox.borrow_mut();
            if instance != 0 && instance != self.replay.get() {
                if self.replay.get() != 0 {
                    outbox.rewind();
                }
                self.replay.set(instance);
            }
            let (mark, taken) = board_marks(s.payload(), self.actor as usize, self.sender);
            if mark > self.acked.get() || taken > self.taken.get() {
                self.progress_at.set(std::time::Instant::now());
            }
            self.acked.set(mark);
            self.taken.set(taken);
            outbox.release(mark);
        }
        // Sent, not taken, and the replay took nothing more for a while:
        // lost on the way (the replay drops what follows a gap), so send
        // again from the first frame it lacks.
        let mut outbox = self.outbox.borrow_mut();
        if self.replay.get() != 0 && outbox.next_resend().is_none() && self.sent.get() > self.taken.get() && self.progress_at.get().elapsed() >= self.resend_after {
            outbox.rewind_to(self.taken.get());
            self.lost.set(self.lost.get() + 1);
            self.progress_at.set(std::time::Instant::now());
        }
        Ok(())
    }

    /// Sends a one-record frame with `header`'s run, dims and fields and
    /// `payload` as its obs ++ action ++ state exactly as given: for tools
    /// and tests that must produce any frame, valid or not. The receiver
    /// validates every frame.
    pub fn send_raw(&self, header: TransitionHeader, payload: &[f32]) -> Result<(), TransportError> {
        let frame = FrameHeader {
            run: header.run,
            actor: self.actor,
            count: 1,
            obs_dim: header.obs_dim,
            act_dim: header.act_dim,
            state_dim: header.state_dim,
            ..Default::default()
        };
        let mut rec = vec![0.0; wire::RECORD_META + payload.len()];
        wire::encode_record(&header, &[], &[], &[], &mut rec[..wire::RECORD_META]);
        rec[wire::RECORD_META..].copy_from_slice(payload);
        self.deliver(Some((frame, rec))).map_err(|(e, _)| e)
    }

    /// The replay instance frames are addressed to (0: none seen yet).
    pub fn replay_instance(&self) -> u32 {
        self.replay.get()
    }

    /// Frames of this sender instance the current replay acknowledges.
    pub fn acknowledged(&self) -> Result<u64, TransportError> {
        self.poll_acks()?;
        Ok(self.acked.get())
    }

    /// [`Self::acknowledged`] as of the last look at the board (every few
    /// frames, and while waiting), without reading it now.
    pub fn acked(&self) -> u64 {
        self.acked.get()
    }

    /// Frames sent by this sender instance.
    pub fn sent(&self) -> u64 {
        self.sent.get()
    }

    /// Frames sent again (to a restarted replay, or after a loss).
    pub fn resent(&self) -> u64 {
        self.resent.get()
    }

    /// Times frames were found lost on the way and sent again.
    pub fn losses(&self) -> u64 {
        self.lost.get()
    }

    /// Frames kept for a resend, and their bytes.
    pub fn unacknowledged(&self) -> (usize, usize) {
        let o = self.outbox.borrow();
        (o.len(), o.bytes())
    }

    /// Waits until the replay has acknowledged every frame this sender
    /// sent, so that closing the port loses nothing. Call before a clean
    /// exit.
    pub fn close(self, timeout: Duration) -> Result<(), TransportError> {
        self.flush(timeout)
    }

    /// Sends what is queued, then waits up to `timeout` until the replay
    /// has acknowledged every frame sent so far (resending to a restarted
    /// replay as needed).
    pub fn flush(&self, timeout: Duration) -> Result<(), TransportError> {
        let end = std::time::Instant::now() + timeout;
        loop {
            match self.send_queued() {
                Err(TransportError::Stalled { .. }) if std::time::Instant::now() < end => {}
                Err(TransportError::Stalled { .. }) => {}
                r => r?,
            }
            let acked = self.acknowledged()?;
            let queued = self.queued();
            if self.outbox.borrow().is_empty() && queued == 0 {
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

    /// How many sends found the replay's buffer or this outbox full, or no
    /// replay, and had to wait.
    pub fn stalls(&self) -> u64 {
        self.stalls.load(Ordering::Relaxed)
    }
}

/// The least time between two wake-ups of the replay while a send waits.
const NOTIFY_EVERY: Duration = Duration::from_millis(5);

/// The board is published again this often unchanged: a subscriber behind a
/// link tunnel gets only what is sent after it attached.
const REPUBLISH_EVERY: Duration = Duration::from_millis(100);

/// Frames a sender sends between two reads of the acks board.
const POLL_EVERY: u32 = 16;

/// Words per actor id on the acks board: the acknowledged mark's sender and
/// next frame, then the taken mark's.
const BOARD_WORDS: usize = 4;

/// This sender's `(acknowledged, taken)` marks on the board `p`: frames
/// below the first are durable, below the second taken.
fn board_marks(p: &[u64], actor: usize, sender: u64) -> (u64, u64) {
    let w = &p[(BOARD_WORDS * actor).min(p.len())..];
    if w.len() < BOARD_WORDS {
        return (0, 0);
    }
    let acked = if w[0] == sender { w[1] } else { 0 };
    let taken = if w[2] == sender { w[3].max(acked) } else { acked };
    (acked, taken)
}

/// A failed delivery, with the new frame's data handed back.
type DeliverError = (TransportError, Option<Vec<f32>>);

fn take_data(new: &mut Option<(FrameHeader, Vec<f32>)>) -> Option<Vec<f32>> {
    new.take().map(|(_, d)| d)
}

/// Whether a frame's check leaves it outside the receipts: one naming no
/// actor id below `max` says nothing of a sender.
pub(crate) fn unindexed<T>(checked: &Result<T, FrameError>, actor: u32, max: u32) -> bool {
    match checked {
        Err(FrameError::Actor { .. }) => true,
        Err(FrameError::WrongRun { .. }) => actor >= max,
        _ => false,
    }
}

/// A frame that passed the checks.
#[derive(Debug, Clone, Copy)]
pub struct Frame<'a> {
    pub header: &'a TransitionHeader,
    pub obs: &'a [f32],
    pub action: &'a [f32],
    /// The acting state before the step (empty without stored state).
    pub state: &'a [f32],
    /// Where its sender's acknowledgement may move once this transition
    /// is stored: frames below `mark.next` are then complete.
    pub mark: Mark,
    /// The last transition of its frame: a store takes a frame whole, so
    /// that no checkpoint holds part of one (its resend would double it).
    pub frame_end: bool,
}

/// The replay's end of `transitions`.
pub struct TransitionReceiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [f32], FrameHeader>,
    listener: iceoryx2::port::listener::Listener<ipc::Service>,
    acks: BoardPublisher,
    receipts: std::cell::RefCell<Receipts>,
    /// When the board was last published.
    published: std::cell::Cell<std::time::Instant>,
    /// Per record of the frame being drained: its check's error, if any.
    checks: std::cell::RefCell<Vec<Option<FrameError>>>,
    service: String,
    shape: FrameShape,
    _svc: PubSub<FrameHeader>,
    _ack_svc: AckService,
}

impl TransitionReceiver {
    /// Receives up to `max` frames: each valid transition of a frame taken
    /// goes to `accept` (with the mark its sender reaches once it is
    /// stored), each invalid frame or transition to `reject` (it never
    /// reaches `accept`). Duplicates and frames addressed to an earlier
    /// replay are dropped and counted. Returns how many frames were taken
    /// from shared memory.
    pub fn drain(
        &self,
        max: usize,
        mut accept: impl FnMut(Frame<'_>),
        mut reject: impl FnMut(FrameError),
    ) -> Result<usize, TransportError> {
        let mut n = 0;
        let mut checks = self.checks.borrow_mut();
        while n < max {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| TransportError::Receive { service: self.service.clone(), msg: err_string(e) })?;
            let Some(sample) = sample else { break };
            n += 1;
            let f = sample.user_header();
            let p = sample.payload();
            let checked = wire::check_frame(f, p, &self.shape);
            // Receipts are per actor id: a frame naming none says nothing of
            // a sender. One of another run is refused, and settled like
            // any invalid frame (its sender would send it again forever).
            if unindexed(&checked, f.actor, self.shape.max_actors) {
                reject(checked.expect_err("checked"));
                continue;
            }
            if self.receipts.borrow_mut().admit(f) != Admit::Take {
                continue;
            }
            if let Err(e) = checked {
                self.receipts.borrow_mut().settle(f.actor, f.sender, f.seq);
                reject(e);
                continue;
            }
            let records = || p.chunks_exact(wire::record_len(f.obs_dim as usize, f.act_dim as usize, f.state_dim as usize));
            checks.clear();
            checks.extend(records().map(|rec| {
                let (h, obs, action, state) = wire::split_record(f, rec);
                wire::check_record(&h, obs, action, state).err()
            }));
            let Some(last) = checks.iter().rposition(Option::is_none) else {
                self.receipts.borrow_mut().settle(f.actor, f.sender, f.seq);
                checks.drain(..).flatten().for_each(&mut reject);
                continue;
            };
            for (i, rec) in records().enumerate() {
                match checks[i].take() {
                    Some(e) => reject(e),
                    None => {
                        let (h, obs, action, state) = wire::split_record(f, rec);
                        let mark = Mark { sender: f.sender, next: if i == last { f.seq.saturating_add(1) } else { f.seq } };
                        accept(Frame { header: &h, obs, action, state, mark, frame_end: i == last });
                    }
                }
            }
        }
        if n < max || self.published.get().elapsed() > Duration::from_millis(5) {
            self.publish_acks()?;
        }
        Ok(n)
    }

    /// For a durable receiver: the marks (per actor id) of what is stored
    /// durably now; published with the next [`Self::publish_acks`].
    pub fn acknowledge(&self, marks: &[Mark]) {
        self.receipts.borrow_mut().acknowledge(marks);
    }

    /// Publishes the receipts if they changed or were last published 100 ms
    /// ago, else hands the board to senders that attached since (drain does
    /// this when the queue runs dry and at least every 5 ms).
    pub fn publish_acks(&self) -> Result<(), TransportError> {
        if !self.receipts.borrow().dirty && self.published.get().elapsed() < REPUBLISH_EVERY {
            return self
                .acks
                .update_connections()
                .map_err(|e| TransportError::Send { service: format!("{}.acks", self.service), msg: err_string(e) });
        }
        let at = Self::publish_board(&self.acks, &self.receipts.borrow(), &self.service)?;
        self.receipts.borrow_mut().dirty = false;
        self.published.set(at);
        Ok(())
    }

    fn publish_board(acks: &BoardPublisher, r: &Receipts, service: &str) -> Result<std::time::Instant, TransportError> {
        let send_err = |msg: String| TransportError::Send { service: format!("{service}.acks"), msg };
        let (board, taken) = (r.board(), r.taken());
        let mut sample = acks.loan_slice_uninit(BOARD_WORDS * board.len()).map_err(|e| send_err(err_string(e)))?;
        *sample.user_header_mut() = r.instance() as u64;
        let sample = sample.write_from_fn(|i| {
            let m = if i % BOARD_WORDS < 2 { board[i / BOARD_WORDS] } else { taken[i / BOARD_WORDS] };
            if i % 2 == 0 { m.sender } else { m.next }
        });
        sample.send().map_err(|e| send_err(err_string(e)))?;
        Ok(std::time::Instant::now())
    }

    /// Frames dropped because frames of their sender before them never
    /// arrived (the sender resends from the first missing one).
    pub fn gaps(&self) -> u64 {
        self.receipts.borrow().gaps
    }

    /// Frames that never arrived and that their senders no longer keep (a
    /// replay restored less than it had acknowledged).
    pub fn lost(&self) -> u64 {
        self.receipts.borrow().lost
    }

    /// Frames dropped as resends of frames already taken.
    pub fn duplicates(&self) -> u64 {
        self.receipts.borrow().duplicates
    }

    /// Frames dropped because they were addressed to an earlier replay
    /// instance (their senders resend them).
    pub fn stale(&self) -> u64 {
        self.receipts.borrow().stale
    }

    /// This replay instance's id (on the acks board; frames carry it).
    pub fn instance(&self) -> u32 {
        self.receipts.borrow().instance()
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
