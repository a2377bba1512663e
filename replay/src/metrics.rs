//! Prometheus metrics of the replay server.

use prometheus_client::encoding::EncodeLabelSet;
use prometheus_client::metrics::counter::Counter;
use prometheus_client::metrics::family::Family;
use prometheus_client::metrics::gauge::Gauge;
use prometheus_client::registry::Registry;
use std::sync::atomic::AtomicU64;

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ActorLabel {
    pub actor: u32,
}

#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ReasonLabel {
    pub reason: &'static str,
}

/// Handles to every replay metric (cheap to clone, shared with the registry).
#[derive(Clone, Default)]
pub struct ReplayMetrics {
    pub size: Gauge,
    pub capacity: Gauge,
    pub memory_bytes: Gauge,
    pub inserted: Counter,
    pub inserted_by_actor: Family<ActorLabel, Counter>,
    pub rejected: Family<ReasonLabel, Counter>,
    pub sampled_batches: Counter,
    pub sampled_transitions: Counter,
    pub stream_breaks: Gauge,
    pub transport_gaps: Gauge,
    pub insert_blocked_seconds: Counter<f64, AtomicU64>,
    pub sample_blocked_seconds: Counter<f64, AtomicU64>,
    pub checkpoints: Counter,
    pub checkpoint_seconds: Gauge<f64, AtomicU64>,
}

impl ReplayMetrics {
    /// Registers every metric under the `tcl_replay` prefix.
    pub fn register(registry: &mut Registry) -> ReplayMetrics {
        let m = ReplayMetrics::default();
        let r = registry.sub_registry_with_prefix("tcl_replay");
        r.register("size", "Transitions stored", m.size.clone());
        r.register("capacity", "Capacity in transitions", m.capacity.clone());
        r.register("memory_bytes", "Bytes held by the store's arrays", m.memory_bytes.clone());
        r.register("inserted", "Transitions inserted", m.inserted.clone());
        r.register("inserted_by_actor", "Transitions inserted per actor", m.inserted_by_actor.clone());
        r.register("rejected", "Frames (run, dims, length) or single transitions (flags, NaN/Inf) rejected by validation, by reason", m.rejected.clone());
        r.register("sampled_batches", "Batches sent to the learner", m.sampled_batches.clone());
        r.register("sampled_transitions", "Window steps sent to the learner", m.sampled_transitions.clone());
        r.register("stream_breaks", "Steps that did not continue their stream", m.stream_breaks.clone());
        r.register("transport_gaps", "Frames missing between consecutive frames of a sender", m.transport_gaps.clone());
        r.register("insert_blocked_seconds", "Time inserts waited on the rate limiter", m.insert_blocked_seconds.clone());
        r.register("sample_blocked_seconds", "Time sampling waited on the rate limiter or min size", m.sample_blocked_seconds.clone());
        r.register("checkpoints", "Checkpoints written", m.checkpoints.clone());
        r.register("checkpoint_seconds", "Duration of the last checkpoint", m.checkpoint_seconds.clone());
        m
    }
}
