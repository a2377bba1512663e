//! `params` (learner -> actors: the newest policy snapshot) and its
//! wake-up event `params.ready`.

use super::{err_string, interrupted_is_wakeup, listener, notifier, EventService, PubSub, Transport, TransportError};
use crate::wire::{self, ParamsHeader};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use std::time::Duration;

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

impl Transport {
    pub(super) fn params_ready(&self) -> Result<(String, EventService), TransportError> {
        self.event("params.ready", 2, self.sizing.max_param_subscribers)
    }

    pub(super) fn params_service(&self) -> Result<(String, PubSub<ParamsHeader>), TransportError> {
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
            let p = sample.payload();
            check_snapshot(&h, p.len(), self.layout_hash, self.len)?;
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

/// A snapshot's header and payload length against the network a subscriber
/// holds (the layout hash, then both lengths).
pub fn check_snapshot(h: &ParamsHeader, payload_len: usize, layout_hash: u64, len: usize) -> Result<(), ParamsError> {
    if h.layout_hash != layout_hash {
        return Err(ParamsError::LayoutMismatch { version: h.version, got: h.layout_hash, want: layout_hash });
    }
    if payload_len != len || h.len != len as u64 {
        return Err(ParamsError::Length { version: h.version, got: payload_len, want: len });
    }
    Ok(())
}
