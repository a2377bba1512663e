//! PPO's update: which parameters each loss changes, the behaviour
//! probability (a policy's ratio to itself is 1), and what it reports.

mod common;

use common::{batch, changed, learner_with, tiny_config, ACT, OBS};

use learner::bench::synthetic_batch;
use learner::{ActingNet, Batch, Learner, Losses};
use proto::spec::EnvSpec;
use proto::Config;
use tch::{Device, Kind, Tensor};

fn config(algo: &str) -> Config {
    let mut c = tiny_config(algo, 6, 3, 3);
    c.learner.ppo_minibatches = 2;
    c.learner.ppo_epochs = 2;
    c
}

const VALUE: Losses = Losses { critic: true, actor: false, tcl: false };
const POLICY: Losses = Losses { critic: false, actor: true, tcl: false };

#[test]
fn the_value_loss_changes_only_the_value_net_and_the_policy_loss_only_the_actor() {
    for algo in ["ppo", "ppo-lstm"] {
        for (losses, prefix) in [(VALUE, "critic/"), (POLICY, "actor/")] {
            let mut l = learner_with(&config(algo), 1);
            let before = l.online_params();
            l.update_with(&batch(&l, 2), losses).unwrap();
            let got = changed(&before, &l.online_params());
            let mut want: Vec<String> = before.keys().filter(|k| k.starts_with(prefix)).cloned().collect();
            want.sort();
            assert_eq!(got, want, "{algo} {losses:?}");
        }
    }
}

#[test]
fn the_value_net_replaces_the_twin_critics() {
    let l = learner_with(&config("ppo-lstm"), 1);
    let names: Vec<String> = l.online_params().into_keys().filter(|k| k.starts_with("critic/")).collect();
    assert!(names.iter().any(|n| n.starts_with("critic/v.")) && names.iter().any(|n| n.starts_with("critic/c_rnn.")), "{names:?}");
    assert!(!names.iter().any(|n| n.starts_with("critic/q")), "{names:?}");
}

/// The behaviour log-probabilities an acting net records for its own
/// samples, in a batch of whole episodes.
fn on_policy_batch(l: &Learner, cfg: &Config, seed: u64) -> Batch {
    let spec = EnvSpec::boxed("t", OBS, ACT);
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    net.load_flat(&l.acting_snapshot(learner::SnapshotSource::Online)).unwrap();
    let mut b = synthetic_batch(6, l.window(), OBS as i64, ACT as i64, 100, seed);
    let _ = b.first.zero_();
    let _ = b.first.narrow(1, 0, 1).fill_(1.0);
    let _ = b.prev_action.narrow(1, 0, 1).zero_();
    let mut state = net.initial_state(6);
    for t in 0..b.t() {
        let first = vec![t == 0; 6];
        let noise = Tensor::randn([6, ACT as i64], (Kind::Float, Device::Cpu));
        let (a, lp, next) = net.act_step_sampled(&b.obs.select(1, t), &b.prev_action.select(1, t), &first, &state, &noise).unwrap();
        b.action.select(1, t).copy_(&a);
        b.log_prob.select(1, t).copy_(&lp);
        if t + 1 < b.t() {
            b.prev_action.select(1, t + 1).copy_(&a);
        }
        state = next;
    }
    b
}

#[test]
fn on_its_own_samples_the_first_ratio_is_one() {
    for algo in ["ppo", "ppo-lstm"] {
        let mut c = config(algo);
        // One pass, one minibatch: the statistics are those of the first
        // step, taken at the behaviour policy itself.
        (c.learner.ppo_epochs, c.learner.ppo_minibatches) = (1, 1);
        let mut l = learner_with(&c, 4);
        let b = on_policy_batch(&l, &c, 5);
        let s = l.update(&b).unwrap();
        assert!(s.approx_kl.abs() < 1e-5 && s.clip_fraction == 0.0, "{algo}: {s:?}");
        assert!(s.entropy.is_finite() && s.critic_loss.is_finite() && s.actor_loss.is_finite(), "{s:?}");
        // Later passes move away from it.
        let mut c2 = config(algo);
        c2.learner.actor_lr = 0.05;
        let mut l2 = learner_with(&c2, 4);
        let s2 = l2.update(&on_policy_batch(&l2, &c2, 5)).unwrap();
        assert!(s2.approx_kl > 1e-6, "{algo}: {s2:?}");
        assert!(s2.temperature.is_nan() && s2.q2_mean.is_nan(), "{s2:?}");
    }
}
