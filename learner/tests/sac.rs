//! SAC's update: which parameters each loss changes, the temperature's
//! direction, the soft target, SAC+BC, and the statistics it reports.

mod common;

use common::{batch, changed, learner_with, tiny_config, ACT};

use learner::Losses;
use proto::Config;

fn config(algo: &str) -> Config {
    let mut c = tiny_config(algo, 6, 3, 3);
    c.learner.policy_delay = 1;
    c
}

const CRITIC: Losses = Losses { critic: true, actor: false, tcl: false };
const ACTOR: Losses = Losses { critic: false, actor: true, tcl: false };

fn assert_changes(algo: &str, losses: Losses, expect: &[&str]) {
    let mut l = learner_with(&config(algo), 1);
    let b = batch(&l, 2);
    let before = l.online_params();
    l.update_with(&b, losses).unwrap();
    let got = changed(&before, &l.online_params());
    // (The offline variants' observation statistics are never trained.)
    let mut want: Vec<String> =
        before.keys().filter(|k| expect.iter().any(|p| k.starts_with(p)) && !k.contains("obs_norm.")).cloned().collect();
    want.sort();
    assert_eq!(got, want, "{algo} {losses:?}");
}

#[test]
fn the_critic_loss_changes_only_the_critics_and_the_actor_loss_only_the_actor() {
    for algo in ["sac", "sac-lstm", "sac-bc", "sac-bc-lstm"] {
        // sac-lstm: the critics' LSTM is in the critic group, the actor's in the actor group.
        assert_changes(algo, CRITIC, &["critic/"]);
        assert_changes(algo, ACTOR, &["actor/"]);
    }
}

#[test]
fn the_policy_head_has_a_mean_and_a_log_std_per_action() {
    let l = learner_with(&config("sac"), 1);
    let layout = l.acting_layout();
    let last = layout.iter().rfind(|(n, _)| n.starts_with("pi.") && n.ends_with(".b")).unwrap();
    assert_eq!(last.1, vec![2 * ACT as i64], "{layout:?}");
}

/// alpha after `updates` updates with the target entropy per action `h`.
fn temperature_after(h: f64, updates: usize) -> (f32, f32) {
    let mut c = config("sac");
    c.learner.target_entropy_per_action = h;
    c.learner.init_temperature = 0.5;
    let mut l = learner_with(&c, 3);
    let first = l.update(&batch(&l, 4)).unwrap();
    assert!((first.temperature - 0.5).abs() < 1e-6, "the first update uses the initial alpha: {first:?}");
    let mut last = first;
    for i in 0..updates {
        last = l.update(&batch(&l, 5 + i as u64)).unwrap();
    }
    (last.temperature, last.entropy)
}

#[test]
fn the_temperature_rises_while_the_entropy_is_below_its_target_and_falls_above() {
    // A tanh-squashed policy's entropy in the unit box is at most log 2 per
    // dimension: a target of +5 is never met, -50 always exceeded.
    let (up, entropy) = temperature_after(5.0, 4);
    assert!(up > 0.5, "alpha {up} should rise (entropy {entropy} < target {})", 5.0 * ACT as f64);
    let (down, entropy) = temperature_after(-50.0, 4);
    assert!(down < 0.5, "alpha {down} should fall (entropy {entropy} > target {})", -50.0 * ACT as f64);
}

#[test]
fn the_soft_target_subtracts_the_entropy_term() {
    // Same weights and batch; only alpha differs: a larger alpha times the
    // next step's log-probability lowers (or raises) the target, never
    // leaves it unchanged.
    let run = |alpha: f64| {
        let mut c = config("sac");
        c.learner.init_temperature = alpha;
        let mut l = learner_with(&c, 8);
        let b = batch(&l, 9);
        l.update_with(&b, CRITIC).unwrap()
    };
    let (small, large) = (run(1e-6), run(10.0));
    assert!((small.q1_mean - large.q1_mean).abs() < 1e-7, "same critics before the step");
    assert!((small.target_mean - large.target_mean).abs() > 1e-3, "{small:?} vs {large:?}");
    assert!(small.temperature.is_finite() && small.entropy.is_nan(), "no actor step, no entropy: {small:?}");
}

#[test]
fn sac_bc_reports_its_lambda_and_td3_reports_no_temperature() {
    let mut l = learner_with(&config("sac-bc"), 2);
    let s = l.update(&batch(&l, 3)).unwrap();
    assert!(s.bc_lambda.is_finite() && s.bc_lambda > 0.0, "{s:?}");
    assert!(s.temperature.is_finite() && s.entropy.is_finite() && s.actor_loss.is_finite(), "{s:?}");
    let mut l = learner_with(&config("sac"), 2);
    let s = l.update(&batch(&l, 3)).unwrap();
    assert!(s.bc_lambda.is_nan() && s.entropy.is_finite(), "{s:?}");
    let mut t = learner_with(&tiny_config("td3", 6, 3, 3), 2);
    let s = t.update(&batch(&t, 3)).unwrap();
    assert!(s.temperature.is_nan() && s.entropy.is_nan(), "{s:?}");
}
