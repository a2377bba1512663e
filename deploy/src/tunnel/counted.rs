//! A carrier that counts what crosses it: the link crates keep their
//! per-bridge counts private, so the tunnel wraps the Zenoh carrier and
//! counts frames and bytes per service in its channels.

use iceoryx2_bb_elementary::generation::Generation;
use iceoryx2_link_backend::service_description::ServiceDescriptor;
use iceoryx2_link_backend::{Reactive, WakeHandle};
use iceoryx2_link_carrier::{Announcement, Carrier, Channel, Frame, Offer};
use prometheus_client::metrics::counter::Counter;
use proto::metrics::{ServiceLabel, TunnelMetrics};
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;

/// Frames out, bytes out, frames in, bytes in: over every service.
#[derive(Default)]
pub struct Totals([AtomicU64; 4]);

impl Totals {
    fn add(&self, i: usize, v: u64) {
        self.0[i].fetch_add(v, Ordering::Relaxed);
    }

    pub fn get(&self) -> [u64; 4] {
        [0, 1, 2, 3].map(|i| self.0[i].load(Ordering::Relaxed))
    }
}

/// `C` with every channel counted into `metrics`.
pub struct Counted<C> {
    inner: C,
    metrics: TunnelMetrics,
    /// Names are shown without the run's `tcl/<run-id>/` prefix.
    prefix: String,
    totals: Arc<Totals>,
}

impl<C> Counted<C> {
    pub fn new(inner: C, metrics: TunnelMetrics, prefix: String) -> Self {
        Counted { inner, metrics, prefix, totals: Arc::default() }
    }

    /// What crossed every channel so far.
    pub fn totals(&self) -> Arc<Totals> {
        self.totals.clone()
    }
}

/// A channel and its four counters.
pub struct CountedChannel<Ch> {
    inner: Ch,
    frames_out: Counter,
    frames_in: Counter,
    bytes_out: Counter,
    bytes_in: Counter,
    totals: Arc<Totals>,
}

impl<C: Carrier> Carrier for Counted<C> {
    type AnnouncementError = C::AnnouncementError;
    type ListError = C::ListError;
    type ChannelError = C::ChannelError;
    type Channel = CountedChannel<C::Channel>;

    fn announce(&mut self, announcement: Announcement) -> Result<(), Self::AnnouncementError> {
        self.inner.announce(announcement)
    }

    fn generation(&self) -> Generation {
        self.inner.generation()
    }

    fn offers(&self, callback: &mut dyn FnMut(Offer)) -> Result<(), Self::ListError> {
        self.inner.offers(callback)
    }

    fn open_channel(&mut self, descriptor: &ServiceDescriptor) -> Result<Self::Channel, Self::ChannelError> {
        let name = descriptor.name.as_str();
        let label = ServiceLabel { service: name.strip_prefix(self.prefix.as_str()).unwrap_or(name).to_string() };
        let m = &self.metrics;
        Ok(CountedChannel {
            inner: self.inner.open_channel(descriptor)?,
            frames_out: m.frames_out.get_or_create(&label).clone(),
            frames_in: m.frames_in.get_or_create(&label).clone(),
            bytes_out: m.sent_bytes.get_or_create(&label).clone(),
            bytes_in: m.received_bytes.get_or_create(&label).clone(),
            totals: self.totals.clone(),
        })
    }
}

impl<C: Reactive> Reactive for Counted<C> {
    fn attach(&mut self, wake: WakeHandle) {
        self.inner.attach(wake)
    }
}

impl<Ch: Channel> Channel for CountedChannel<Ch> {
    type Error = Ch::Error;

    fn send(&mut self, frame: Frame<'_>) -> Result<(), Self::Error> {
        let bytes = (frame.header.len() + frame.payload.len()) as u64;
        self.inner.send(frame)?;
        self.frames_out.inc();
        self.bytes_out.inc_by(bytes);
        self.totals.add(0, 1);
        self.totals.add(1, bytes);
        Ok(())
    }

    fn receive<R>(&mut self, on_frame: impl FnOnce(&[u8]) -> R) -> Result<Option<R>, Self::Error> {
        let (frames, bytes, totals) = (&self.frames_in, &self.bytes_in, &self.totals);
        self.inner.receive(|b| {
            frames.inc();
            bytes.inc_by(b.len() as u64);
            totals.add(2, 1);
            totals.add(3, b.len() as u64);
            on_frame(b)
        })
    }
}
