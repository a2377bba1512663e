//! `batches` (replay -> learner), its wake-up event `batches.ready` and the
//! learner's credits board `batches.credits`.

use super::{err_string, interrupted_is_wakeup, listener, notifier, random_u64, AckService, BoardPublisher, BoardSubscriber, EventService, PubSub, Transport, TransportError};
use crate::wire::{BatchHeader, BatchLayout};
use iceoryx2::prelude::*;
use std::time::Duration;

impl Transport {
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
            min_policy_version: 0,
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
        let credits = Self::board_publisher(&cname, &csvc, 3)?;
        let (wname, wev) = self.transitions_ready()?;
        let wake_replay = notifier(&wname, &wev)?;
        let r = BatchReceiver { subscriber, listener, credits, wake_replay, service, layout, id: random_u64(), consumed: 0, version: 0, _svc: svc, _csvc: csvc };
        // Announce this learner so the replay forgets batches sent to an old one.
        r.give_credit()?;
        Ok(r)
    }

    fn batches_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("batches.ready", 2, 2)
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
    /// The oldest snapshot version the learner still trains on (on-policy),
    /// as its last credit said.
    min_policy_version: u64,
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
            if let &[receiver, consumed, version] = s.payload() {
                if receiver != self.receiver {
                    // A new learner: what was in flight went with the old one.
                    self.receiver = receiver;
                    self.base = (self.sent, consumed);
                }
                self.consumed = consumed;
                self.min_policy_version = version;
            }
        }
        let sent = self.sent - self.base.0;
        let consumed = self.consumed.saturating_sub(self.base.1);
        Ok(sent.saturating_sub(consumed))
    }

    /// The oldest snapshot version whose episodes the learner still
    /// trains on (on-policy algorithms), as its credits report it (0 before
    /// the first credit; call after [`Self::in_flight`] or [`Self::has_room`]).
    pub fn min_policy_version(&self) -> u64 {
        self.min_policy_version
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
            state_dim: l.state_dim as u32,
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
    /// The oldest snapshot version still fresh enough, sent with every credit.
    version: u64,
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
        let result = check_batch(&h, p.len(), &self.layout).map(|()| use_batch(&h, p));
        drop(sample);
        self.consumed += 1;
        self.give_credit()?;
        result.map(Some)
    }

    fn give_credit(&self) -> Result<(), TransportError> {
        let err = |e: String| TransportError::Send { service: format!("{}.credits", self.service), msg: e };
        let s = self.credits.loan_slice_uninit(3).map_err(|e| err(err_string(e)))?;
        s.write_from_slice(&[self.id, self.consumed, self.version]).send().map_err(|e| err(err_string(e)))?;
        self.wake_replay.notify().map_err(|e| err(err_string(e)))?;
        Ok(())
    }

    /// Tells the replay (with the next credit) the oldest snapshot version
    /// whose episodes are still fresh (on-policy lag).
    pub fn set_min_policy_version(&mut self, version: u64) {
        self.version = version;
    }

    /// Batches consumed so far.
    pub fn consumed(&self) -> u64 {
        self.consumed
    }
}

/// A batch's header and payload length against the layout the learner
/// expects (the header's sizes are compared, never multiplied).
pub fn check_batch(h: &BatchHeader, payload_len: usize, want: &BatchLayout) -> Result<(), BatchError> {
    if BatchLayout::of_header(h) != *want || payload_len != want.len() {
        return Err(BatchError::Layout { seq: h.seq, n: h.n, t: h.t, obs: h.obs_dim, act: h.act_dim, len: payload_len, want: *want });
    }
    Ok(())
}
