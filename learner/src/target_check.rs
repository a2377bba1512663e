//! Which networks the critic target (2) reads: the target actor, the
//! target critics' minimum and the target encoders (TD3); SAC samples the
//! next action from the online actor. Each test changes one set of weights
//! and watches the mean target of one update on a fixed batch.

use crate::bench::synthetic_batch;
use crate::learner::{Learner, Losses};
use crate::params::ParamGroup;
use proto::spec::EnvSpec;
use proto::Config;
use tch::Device;

const CRITIC: Losses = Losses { critic: true, actor: false, tcl: false };

fn learner(algo: &str) -> Learner {
    let mut c = Config::default();
    let l = &mut c.learner;
    l.algo = algo.parse().unwrap();
    l.threads = 1;
    // Exact f32 products: these compare against hand values.
    l.precision = proto::config::Precision::F32;
    (l.l1, l.l2) = (3, 3);
    (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (16, 5, 7, 4, 6);
    l.gamma = 0.9;
    Learner::new(&c, &EnvSpec::boxed("t", 3, 2), Device::Cpu, 5).unwrap()
}

/// Mean target of one critic update after `change` edits the learner.
fn target_mean(algo: &str, change: impl Fn(&Learner)) -> f64 {
    let mut l = learner(algo);
    change(&l);
    let b = synthetic_batch(6, l.window(), 3, 2, 40, 3);
    l.update_with(&b, CRITIC).unwrap().target_mean as f64
}

fn add(g: &ParamGroup, prefix: &str, v: f64) {
    tch::no_grad(|| {
        for (e, t) in g.entries().iter().zip(g.tensors()) {
            if e.name.starts_with(prefix) {
                let _ = t.shallow_clone().g_add_scalar_(v);
            }
        }
    });
}

#[test]
fn the_td3_target_reads_the_target_networks_only() {
    for algo in ["td3-tcl", "td3-lstm", "td3"] {
        let base = target_mean(algo, |_| {});
        // Online weights: no effect on the target.
        let online = target_mean(algo, |l| {
            add(&l.online_groups.actor, "", 0.3);
            add(&l.online_groups.critic, "", 0.3);
            if let Some(e) = &l.online_groups.encoder {
                add(e, "", 0.3);
            }
        });
        assert_eq!(base, online, "{algo}: the online networks changed the target");
        // Target actor, critics (and encoders): each moves it.
        for (what, moved) in [
            ("target actor", target_mean(algo, |l| add(&l.target_groups.actor, "pi.", 0.3))),
            ("target critics", target_mean(algo, |l| add(&l.target_groups.critic, "", 0.3))),
        ] {
            assert!((moved - base).abs() > 1e-3, "{algo}: the {what} did not change the target ({base} vs {moved})");
        }
        if algo == "td3-tcl" {
            for prefix in ["f.", "h."] {
                let moved = target_mean(algo, |l| add(l.target_groups.encoder.as_ref().unwrap(), prefix, 0.3));
                assert!((moved - base).abs() > 1e-3, "target encoder {prefix} did not change the target");
            }
        }
    }
}

#[test]
fn the_target_takes_the_minimum_of_the_twin_target_critics() {
    // Synthetic batches truncate, never terminate: every step bootstraps.
    let base = target_mean("td3", |_| {});
    let shifted = |twin: &str, by: f64| target_mean("td3", |l| add(&l.target_groups.critic, twin, by));
    // One twin 100 higher: the other alone makes the target, r + gamma Q'_other.
    let (only_q2, only_q1) = (shifted("q1.l2.b", 100.0), shifted("q2.l2.b", 100.0));
    // One twin 100 lower: it alone makes the target, r + gamma (Q'_i - 100).
    let (low_q1, low_q2) = (shifted("q1.l2.b", -100.0), shifted("q2.l2.b", -100.0));
    assert!((low_q1 + 90.0 - only_q1).abs() < 1e-3 && (low_q2 + 90.0 - only_q2).abs() < 1e-3, "{low_q1} {only_q1} {low_q2} {only_q2}");
    // The minimum is below either twin's own target (strictly, somewhere).
    assert!(base < only_q1 && base < only_q2, "min target {base} vs single-twin targets {only_q1} {only_q2}");
    // Both 100 higher: the minimum rises by gamma * 100.
    let both = target_mean("td3", |l| {
        add(&l.target_groups.critic, "q1.l2.b", 100.0);
        add(&l.target_groups.critic, "q2.l2.b", 100.0);
    });
    assert!((both - base - 90.0).abs() < 1e-3, "{base} -> {both}");
}

#[test]
fn the_sac_target_samples_the_next_action_from_the_online_actor() {
    for algo in ["sac", "sac-lstm"] {
        let base = target_mean(algo, |_| {});
        let online_actor = target_mean(algo, |l| add(&l.online_groups.actor, "pi.", 0.3));
        assert!((online_actor - base).abs() > 1e-3, "{algo}: {base} vs {online_actor}");
        let target_actor = target_mean(algo, |l| add(&l.target_groups.actor, "pi.", 0.3));
        assert_eq!(base, target_actor, "{algo}: the target actor is not used");
        let online_critic = target_mean(algo, |l| add(&l.online_groups.critic, "q", 0.3));
        assert_eq!(base, online_critic, "{algo}: the online critics changed the target");
    }
}
