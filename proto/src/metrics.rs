//! Every process's Prometheus metrics, in one place and one style: names,
//! types and help texts are a contract (dashboards, `prometheus.yml`), so
//! they live here. [`process_metrics!`] declares a struct of metric handles
//! with a help text each and a `register` that puts them under the
//! process's prefix; a metric is named after its field:
//!
//! - [`ReplayMetrics`] (`tcl_replay`), [`LearnerMetrics`] (`tcl_learner`),
//!   [`ActorMetrics`] (`tcl_actor`), [`LaunchMetrics`] (`tcl_run`, the
//!   launcher's view of the whole run).

pub use prometheus_client::encoding::EncodeLabelSet;
pub use prometheus_client::metrics::counter::Counter;
pub use prometheus_client::metrics::family::Family;
pub use prometheus_client::metrics::gauge::Gauge;
pub use prometheus_client::registry::Registry;

/// A gauge of floating-point values.
pub type GaugeF = Gauge<f64, std::sync::atomic::AtomicU64>;
/// A counter of floating-point values (seconds).
pub type CounterF = Counter<f64, std::sync::atomic::AtomicU64>;

/// A process's registry: every series it serves carries `run_id`, so one
/// Prometheus can hold several runs and a dashboard picks one.
pub fn run_registry(run_id: &str) -> Registry {
    Registry::with_labels(std::iter::once((std::borrow::Cow::Borrowed("run_id"), std::borrow::Cow::Owned(run_id.to_string()))))
}

/// Registers `metric` as `name`, declaring the unit its suffix names.
pub fn register_named(r: &mut Registry, name: &str, help: &str, metric: impl prometheus_client::registry::Metric) {
    use prometheus_client::registry::Unit;
    match [("_seconds", Unit::Seconds), ("_bytes", Unit::Bytes)].into_iter().find(|(s, _)| name.ends_with(s)) {
        Some((suffix, unit)) => r.register_with_unit(name.strip_suffix(suffix).expect("suffix checked"), help, unit, metric),
        None => r.register(name, help, metric),
    }
}

/// Declares a process's metrics: `struct Name ("prefix") { field: Type = "help", ... }`.
/// The struct is `Clone + Default` (handles shared with the registry) and
/// gets `fn register(&mut Registry) -> Self`.
#[macro_export]
macro_rules! process_metrics {
    (
        $(#[doc = $doc:literal])*
        $vis:vis struct $name:ident ($prefix:literal) {
            $( $field:ident : $ty:ty = $help:literal, )*
        }
    ) => {
        $(#[doc = $doc])*
        #[derive(Clone, Default)]
        $vis struct $name {
            $( #[doc = $help] pub $field: $ty, )*
        }

        impl $name {
            /// Registers every metric under the process's prefix (a
            /// `_seconds` or `_bytes` field with its unit declared).
            pub fn register(registry: &mut $crate::metrics::Registry) -> Self {
                let m = Self::default();
                let r = registry.sub_registry_with_prefix($prefix);
                $( $crate::metrics::register_named(r, stringify!($field), $help, m.$field.clone()); )*
                m
            }
        }
    };
}

/// Label of per-actor series.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ActorLabel {
    pub actor: u32,
}

/// Label of rejections by reason.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ReasonLabel {
    pub reason: &'static str,
}

/// Label of per-process series of the launcher.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct RoleLabel {
    pub role: String,
}

process_metrics! {
    /// The replay server's metrics.
    pub struct ReplayMetrics ("tcl_replay") {
        size: Gauge = "Transitions stored",
        capacity: Gauge = "Capacity in transitions",
        memory_bytes: Gauge = "Bytes held by the store's arrays",
        inserted: Counter = "Transitions inserted",
        inserted_by_actor: Family<ActorLabel, Counter> = "Transitions inserted per actor",
        rejected: Family<ReasonLabel, Counter> = "Frames (run, dims, length) or single transitions (flags, NaN/Inf) rejected by validation, by reason",
        sampled_batches: Counter = "Batches sent to the learner",
        sampled_transitions: Counter = "Window steps sent to the learner",
        stream_breaks: Gauge = "Steps that did not continue their stream",
        frames_lost: Gauge = "Frames that never arrived and that their senders no longer keep (a replay restored less than it had acknowledged)",
        frames_dropped: Family<ReasonLabel, Counter> = "Frames dropped on arrival, by reason (duplicate: a resend of a frame already taken; stale: addressed to an earlier replay instance, so its sender resends it; gap: frames before it never arrived, as over a lossy link, so its sender resends from the first missing one)",
        log_bytes: Gauge = "Bytes in the insert log's current generation (since the last checkpoint)",
        log_sync_seconds: GaugeF = "Duration of the last fsync of the insert log",
        log_errors: Counter = "Insert-log writes, fsyncs or new generations that failed (nothing after is acknowledged until a checkpoint starts a new log)",
        restored_from_log: Gauge = "Transitions the insert log added to the checkpoint at this start",
        lost_at_start: Gauge = "Transitions neither the checkpoint nor the insert log held at this start",
        insert_blocked_seconds: CounterF = "Time inserts waited on the rate limiter",
        sample_blocked_seconds: CounterF = "Time sampling waited on the rate limiter or min size",
        episodes_queued: Gauge = "On-policy: complete episodes waiting to be served",
        episodes_served: Counter = "On-policy: episodes served (each once)",
        episodes_dropped: Family<ReasonLabel, Counter> = "On-policy: episodes dropped unserved, by reason (stale: acted by a snapshot more than learner.max_policy_lag behind; evicted; unusable: longer than a window or not stored whole)",
        checkpoints: Counter = "Checkpoints written",
        checkpoint_errors: Counter = "Periodic checkpoints that failed (I/O; retried at the next period, the previous file kept)",
        checkpoint_seconds: GaugeF = "Duration of the last checkpoint",
    }
}

process_metrics! {
    /// The learner's metrics (losses are the last reported update's).
    pub struct LearnerMetrics ("tcl_learner") {
        updates: Counter = "Updates done",
        snapshot_version: Gauge = "Version of the last published snapshot",
        updates_per_second: GaugeF = "Updates per second (last second)",
        batch_wait_seconds: CounterF = "Time spent waiting for replay batches",
        critic_loss: GaugeF = "Critic loss (1), both critics",
        actor_loss: GaugeF = "Actor loss (3)",
        info_nce: GaugeF = "InfoNCE loss (5)",
        info_nce_accuracy: GaugeF = "InfoNCE top-1 accuracy",
        regularizer: GaugeF = "Regulariser (6)",
        q_mean: GaugeF = "Mean Q1 on batch actions",
        temperature: GaugeF = "SAC's temperature alpha",
        entropy: GaugeF = "The policy's entropy estimate (SAC, PPO)",
        approx_kl: GaugeF = "PPO: approximate KL of the updated policy from the behaviour policy",
        clip_fraction: GaugeF = "PPO: fraction of probability ratios clipped",
        grad_norm_encoder: GaugeF = "Gradient norm of the encoders",
        grad_norm_critic: GaugeF = "Gradient norm of the critics",
        grad_norm_actor: GaugeF = "Gradient norm of the actor",
        checkpoint_errors: Counter = "Periodic checkpoints that failed (I/O; retried at the next one, the previous generation kept)",
    }
}

process_metrics! {
    /// An actor process's metrics.
    pub struct ActorMetrics ("tcl_actor") {
        env_steps: Counter = "Env steps of this actor (at episode ends)",
        episodes: Counter = "Episodes finished",
        policy_version: Gauge = "Version of the adopted snapshot",
        last_return: GaugeF = "Return of the last episode",
    }
}

impl ActorMetrics {
    /// Takes what an actor reports into its metrics.
    pub fn record(&self, r: &crate::report::Report) {
        use crate::report::Report;
        match r {
            Report::Episode { ret, steps, .. } => {
                self.episodes.inc();
                self.env_steps.inner().store(*steps, std::sync::atomic::Ordering::Relaxed);
                self.last_return.set(*ret);
            }
            Report::Adopted { version, .. } => {
                self.policy_version.set(*version as i64);
            }
            _ => {}
        }
    }
}

/// Label of per-service series.
#[derive(Clone, Debug, Hash, PartialEq, Eq, EncodeLabelSet)]
pub struct ServiceLabel {
    pub service: String,
}

process_metrics! {
    /// The link tunnel to other hosts (`tcl tunnel`).
    pub struct TunnelMetrics ("tcl_tunnel") {
        frames_out: Family<ServiceLabel, Counter> = "Frames (samples and notifications) sent to the other hosts, by service",
        frames_in: Family<ServiceLabel, Counter> = "Frames received from the other hosts, by service",
        sent_bytes: Family<ServiceLabel, Counter> = "Bytes sent to the other hosts, by service",
        received_bytes: Family<ServiceLabel, Counter> = "Bytes received from the other hosts, by service",
        link_up: Gauge = "1 while a Zenoh session to another host is connected",
        peers: Gauge = "Zenoh sessions of other hosts connected",
        link_downs: Counter = "Times every other host's session was lost",
        propagation_errors: Counter = "Propagation rounds in which a bridge failed",
    }
}

process_metrics! {
    /// The launcher's view of the run, from the children's reports.
    pub struct LaunchMetrics ("tcl_run") {
        env_steps: Counter = "Env steps of all actors",
        episodes: Counter = "Episodes finished",
        mean_return: GaugeF = "Mean return of the last 20 episodes",
        eval_return: GaugeF = "Mean return of the last evaluation",
        eval_success: GaugeF = "Success rate of the last evaluation",
        updates: Counter = "Learner updates",
        policy_lag: Gauge = "Newest snapshot version minus the oldest adopted one",
        restarts: Family<RoleLabel, Counter> = "Child restarts by role",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    process_metrics! {
        /// A test set.
        struct TestMetrics ("tcl_test") {
            steps: Counter = "Steps done",
            level: GaugeF = "A level",
            wait_seconds: CounterF = "Time waited",
        }
    }

    #[test]
    fn metrics_are_named_after_their_fields_under_the_prefix() {
        let mut r = run_registry("run-7");
        let m = TestMetrics::register(&mut r);
        m.steps.inc_by(3);
        m.level.set(0.5);
        let mut text = String::new();
        prometheus_client::encoding::text::encode(&mut text, &r).unwrap();
        assert!(text.contains("# HELP tcl_test_steps Steps done"), "{text}");
        assert!(text.contains("tcl_test_steps_total{run_id=\"run-7\"} 3"), "{text}");
        assert!(text.contains("tcl_test_level{run_id=\"run-7\"} 0.5"), "{text}");
        assert!(text.contains("# TYPE tcl_test_steps counter"), "{text}");
        assert!(text.contains("# UNIT tcl_test_wait_seconds seconds") && text.contains("tcl_test_wait_seconds_total{run_id=\"run-7\"} 0"), "{text}");
    }
}
