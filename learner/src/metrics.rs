//! The learner's side of its Prometheus metrics ([`LearnerMetrics`],
//! declared with the others in `proto::metrics`): the loss gauges from an
//! update's statistics.

use crate::learner::UpdateStats;
pub use proto::metrics::LearnerMetrics;

/// Sets the loss gauges from an update's statistics (undefined ones are left as they were).
pub fn record(m: &LearnerMetrics, s: &UpdateStats) {
    for (g, v) in [
        (&m.critic_loss, s.critic_loss),
        (&m.actor_loss, s.actor_loss),
        (&m.info_nce, s.info_nce),
        (&m.info_nce_accuracy, s.info_nce_accuracy),
        (&m.regularizer, s.regularizer),
        (&m.q_mean, s.q1_mean),
        (&m.temperature, s.temperature),
        (&m.entropy, s.entropy),
        (&m.approx_kl, s.approx_kl),
        (&m.clip_fraction, s.clip_fraction),
        (&m.grad_norm_encoder, s.grad_norm_encoder),
        (&m.grad_norm_critic, s.grad_norm_critic),
        (&m.grad_norm_actor, s.grad_norm_actor),
    ] {
        if v.is_finite() {
            g.set(v as f64);
        }
    }
}
