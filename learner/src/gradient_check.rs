//! End-to-end check of an update's gradients — autograd for the MLPs, the
//! hand-written LSTM backward, f through the LSTM's input gradient, the
//! closed-form InfoNCE gradient — against central finite differences of
//! each loss, an oracle independent of both autograd and the hand-written
//! code. The learner runs with learning rates and EMA rates 0, so an update
//! only evaluates: its loss is the function, and the first Adam moment
//! after one step from zero is `(1 - beta1)` times its gradient.
//!
//! Each check takes a direction d over the parameters named by a prefix
//! (`group/entry`), d = the learner's own gradient there, normalised, and
//! compares `(L(p + eps d) - L(p - eps d)) / (2 eps)` with `|g|` (= g . d):
//! a wrong gradient direction or size shows as a mismatch.

use crate::learner::{Learner, Losses, UpdateStats};
use crate::bench::synthetic_batch;
use crate::Batch;
use proto::spec::EnvSpec;
use proto::Config;
use tch::{Device, Kind, Tensor};

const OBS: i64 = 3;
const ACT: i64 = 2;

fn learner(algo: &str, burn_in: usize, stored: bool) -> Learner {
    let mut c = Config::default();
    c.replay.burn_in = burn_in;
    if stored {
        c.learner.initial_state = proto::config::InitialState::Stored;
    }
    let l = &mut c.learner;
    l.algo = algo.parse().unwrap();
    l.threads = 1;
    // Exact f32 products: these compare against hand values.
    l.precision = proto::config::Precision::F32;
    l.batch_size = 6;
    (l.l1, l.l2) = (3, 3);
    (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (16, 5, 7, 4, 6);
    (l.critic_lr, l.actor_lr, l.encoder_lr) = (0.0, 0.0, 0.0);
    (l.tau, l.encoder_tau) = (0.0, 0.0);
    l.policy_delay = 1;
    // PPO: one optimiser step per update, unclipped.
    (l.ppo_epochs, l.ppo_minibatches, l.max_grad_norm) = (1, 1, 0.0);
    Learner::new(&c, &EnvSpec::boxed("t", OBS as usize, ACT as usize), Device::Cpu, 5).unwrap()
}

/// The value of the one loss `losses` selects, for the parameters as they are.
fn value(l: &mut Learner, b: &Batch, losses: Losses) -> f64 {
    // Update 0 every time: the same target and actor noise streams.
    l.updates = 0;
    let s: UpdateStats = l.update_with(b, losses).unwrap();
    l.updates = 0;
    let v = match (losses.critic, losses.tcl, losses.actor) {
        (true, false, false) => s.critic_loss,
        (false, true, false) => s.tcl_loss,
        (false, false, true) => s.actor_loss,
        _ => panic!("one loss at a time"),
    };
    v as f64
}

/// Per online group (encoder, critic, actor): the flat parameters and the
/// learner's gradient of `losses` (zeros where a group has none).
fn gradients(l: &mut Learner, b: &Batch, losses: Losses) -> Vec<(String, Tensor, Tensor)> {
    value(l, b, losses);
    let mut v = Vec::new();
    let opts = [l.opt.encoder.as_ref(), Some(&l.opt.critic), Some(&l.opt.actor)];
    let groups = [l.online_groups.encoder.as_ref(), Some(&l.online_groups.critic), Some(&l.online_groups.actor)];
    for (g, o) in groups.into_iter().zip(opts) {
        let (Some(g), Some(o)) = (g, o) else { continue };
        let grad = if o.step > 0 { &o.m / (1.0 - o.beta1) } else { g.flat().zeros_like() };
        v.push((g.name().to_string(), g.flat().shallow_clone(), grad));
    }
    v
}

/// The mask over a group's flat parameters of the entries `group/entry`
/// starting with `prefix`.
fn mask(l: &Learner, group: &str, prefix: &str) -> Tensor {
    let groups = [l.online_groups.encoder.as_ref(), Some(&l.online_groups.critic), Some(&l.online_groups.actor)];
    let g = groups.into_iter().flatten().find(|g| g.name() == group).unwrap();
    let m = Tensor::zeros([g.numel()], (Kind::Float, Device::Cpu));
    for e in g.entries() {
        if format!("{}/{}", g.name(), e.name).starts_with(prefix) {
            let _ = m.narrow(0, e.offset, e.numel).fill_(1.0);
        }
    }
    m
}

/// Checks the directional derivative of `losses` along the learner's own
/// gradient over the parameters under `prefix`.
fn check(algo: &str, burn_in: usize, losses: Losses, prefix: &str) {
    check_from(algo, burn_in, false, losses, prefix)
}

/// [`check`], with windows that start from a stored acting state when
/// `stored` (random h and c, as a mid-episode start has).
fn check_from(algo: &str, burn_in: usize, stored: bool, losses: Losses, prefix: &str) {
    let mut l = learner(algo, burn_in, stored);
    let mut b = synthetic_batch(6, l.window(), OBS, ACT, 4, 11);
    if stored {
        b.0.state = crate::rng::SplitMix64::new(12, 0x57a7e).normal(&[6, l.state_dim()], Device::Cpu) * 0.7;
    }
    let grads = gradients(&mut l, &b, losses);
    let dirs: Vec<(Tensor, Tensor)> = grads
        .iter()
        .map(|(name, flat, g)| (flat.shallow_clone(), g * mask(&l, name, prefix)))
        .collect();
    let norm = dirs.iter().map(|(_, d)| d.square().sum(Kind::Float).double_value(&[])).sum::<f64>().sqrt();
    assert!(norm > 1e-4, "{algo} {losses:?} {prefix}: no gradient to check ({norm})");
    // Large enough that f32 rounding of the losses (~1e-7 of their size)
    // stays well under 2% of the smallest directional derivative checked.
    let eps = 3e-3;
    let shift = |l: &mut Learner, s: f64| {
        tch::no_grad(|| {
            for (flat, d) in &dirs {
                let mut f = flat.shallow_clone();
                f += d * (s * eps / norm);
            }
        });
        let v = value(l, &b, losses);
        tch::no_grad(|| {
            for (flat, d) in &dirs {
                let mut f = flat.shallow_clone();
                f -= d * (s * eps / norm);
            }
        });
        v
    };
    let numeric = (shift(&mut l, 1.0) - shift(&mut l, -1.0)) / (2.0 * eps);
    let rel = (numeric - norm).abs() / norm;
    assert!(rel < 0.02, "{algo} burn-in {burn_in} {losses:?} along {prefix}: numeric {numeric:.6} vs hand/autograd {norm:.6} (rel {rel:.4})");
}

const CRITIC: Losses = Losses { critic: true, actor: false, tcl: false };
const ACTOR: Losses = Losses { critic: false, actor: true, tcl: false };
const TCL: Losses = Losses { critic: false, actor: false, tcl: true };

#[test]
fn tcl_gradients_match_finite_differences() {
    for prefix in ["critic/", "encoder/h.lstm.", "encoder/f.", "encoder/h.head."] {
        check("td3-tcl", 0, CRITIC, prefix);
    }
    for prefix in ["encoder/h.lstm.", "encoder/f.", "encoder/h.head.", "encoder/g.", "encoder/W"] {
        check("td3-tcl", 0, TCL, prefix);
    }
    check("td3-tcl", 0, ACTOR, "actor/");
    // With burn-in the gradient stops at its end by design (R2D2: the
    // burn-in only makes the start state), so a finite difference through
    // the burn-in differs from it; the parts after the LSTM still agree.
    check("td3-tcl", 2, CRITIC, "critic/");
    check("td3-tcl", 2, TCL, "encoder/g.");
    // From a stored state.
    for prefix in ["critic/", "encoder/h.lstm.", "encoder/f.", "encoder/h.head."] {
        check_from("td3-tcl", 0, true, CRITIC, prefix);
    }
    for prefix in ["encoder/h.lstm.", "encoder/f.", "encoder/h.head.", "encoder/g.", "encoder/W"] {
        check_from("td3-tcl", 0, true, TCL, prefix);
    }
    check_from("td3-tcl", 0, true, ACTOR, "actor/");
}

/// `learner.tcl_weight` scales L_TCL's gradient into the memory (h, f)
/// and leaves W's and g's whole.
#[test]
fn tcl_weight_scales_the_contrastive_gradient_into_the_memory_only() {
    let b = synthetic_batch(6, 6, OBS, ACT, 4, 11);
    let grads_at = |weight: f64| {
        let mut l = learner("td3-tcl", 0, false);
        l.cfg.tcl_weight = weight;
        let g = gradients(&mut l, &b, TCL);
        let (_, _, enc) = g.into_iter().find(|(n, _, _)| n == "encoder").unwrap();
        let part = |prefix: &str| &enc * mask(&l, "encoder", prefix);
        [part("encoder/h."), part("encoder/f."), part("encoder/W"), part("encoder/g.")]
    };
    let (full, quarter) = (grads_at(1.0), grads_at(0.25));
    let norm = |t: &Tensor| t.square().sum(Kind::Float).double_value(&[]).sqrt();
    for (i, (name, ratio)) in [("h", 0.25), ("f", 0.25), ("W", 1.0), ("g", 1.0)].into_iter().enumerate() {
        assert!(norm(&full[i]) > 1e-6, "{name}: no gradient");
        let off = norm(&(&quarter[i] - &full[i] * ratio)) / norm(&full[i]);
        assert!(off < 1e-4, "{name}: with tcl_weight 0.25 the gradient is not {ratio} x the full one (off by {off})");
    }
}

#[test]
fn lstm_and_fc_baseline_gradients_match_finite_differences() {
    for algo in ["td3-lstm", "sac-lstm"] {
        check(algo, 0, CRITIC, "critic/c_rnn.");
        check(algo, 0, CRITIC, "critic/c_f.");
        check(algo, 0, CRITIC, "critic/q");
        check(algo, 0, ACTOR, "actor/a_rnn.");
        check(algo, 0, ACTOR, "actor/a_f.");
        check(algo, 0, ACTOR, "actor/pi.");
    }
    check("td3-lstm", 2, CRITIC, "critic/q");
    check("td3-lstm", 2, ACTOR, "actor/pi.");
    // (The BC variants' lambda is a detached statistic of Q, as in TD3+BC:
    // their actor gradient is not the loss's total derivative.)
    for algo in ["td3", "sac"] {
        check(algo, 0, CRITIC, "critic/");
        check(algo, 0, ACTOR, "actor/");
    }
}

/// PPO's clipped surrogate through the actor (its value loss is not a
/// function of the value net alone: the returns come from it too).
#[test]
fn ppo_policy_gradients_match_finite_differences() {
    check("ppo", 0, ACTOR, "actor/");
    check("ppo", 0, ACTOR, "actor/pi.log_std");
    check("ppo-lstm", 0, ACTOR, "actor/a_rnn.");
    check("ppo-lstm", 0, ACTOR, "actor/a_f.");
    check("ppo-lstm", 0, ACTOR, "actor/pi.");
}
