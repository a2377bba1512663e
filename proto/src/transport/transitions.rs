//! `transitions` (actors -> replay), with its wake-up event
//! `transitions.ready` and the replay's receipts board `transitions.acks`.

use super::{err_string, interrupted_is_wakeup, listener, notifier, random_u64, AckService, BoardPublisher, BoardSubscriber, EventService, PubSub, Transport, TransportError};
use crate::wire::{self, FrameError, FrameHeader, FrameShape, TransitionHeader};
use iceoryx2::port::BackpressureAction;
use iceoryx2::prelude::*;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::Duration;

impl Transport {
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

    /// Also notified by the learner as it consumes batches (see
    /// [`Transport::batch_receiver`]).
    pub(super) fn transitions_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("transitions.ready", self.sizing.max_publishers + 2, 2)
    }

    fn acks_service(&self) -> Result<(String, AckService), TransportError> {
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
            pending: std::cell::RefCell::new(Pending { data: Vec::with_capacity(max_records * (wire::RECORD_META + max_floats)), count: 0, dims: (0, 0, 0) }),
            stall_timeout: timeout,
            stalls,
            _svc: svc,
            _ack_svc: ack_svc,
        })
    }

    /// The replay's receiver for transitions without acting state; frames
    /// not matching `(obs_dim, act_dim)` are rejected.
    pub fn transition_receiver(&self, shape_dims: (u32, u32)) -> Result<TransitionReceiver, TransportError> {
        self.transition_receiver_with_state((shape_dims.0, shape_dims.1, 0))
    }

    /// The replay's receiver; frames not matching `(obs_dim, act_dim,
    /// state_dim)` are rejected.
    pub fn transition_receiver_with_state(&self, shape_dims: (u32, u32, u32)) -> Result<TransitionReceiver, TransportError> {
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
    /// obs, action and state widths of the queued records.
    dims: (usize, usize, usize),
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

    /// Sends the queued transitions as one frame (nothing when none are
    /// queued). On [`TransportError::Stalled`] they stay queued.
    pub fn send_queued(&self) -> Result<(), TransportError> {
        let mut p = self.pending.borrow_mut();
        if p.count == 0 {
            return Ok(());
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
    /// The acting state before the step (empty without stored state).
    pub state: &'a [f32],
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
            let (od, ad) = (f.obs_dim as usize, f.act_dim as usize);
            for rec in p.chunks_exact(wire::record_len(od, ad, f.state_dim as usize)) {
                let h = wire::decode_record(f, rec);
                let (obs, rest) = rec[wire::RECORD_META..].split_at(od);
                let (action, state) = rest.split_at(ad);
                match wire::check_record(&h, obs, action, state) {
                    Ok(()) => accept(Frame { header: &h, obs, action, state }),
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
