//! `hook-pull-tab-touch`: the reference hook succeeds on a known share of
//! episodes and success pays 300 and ends the episode; pressing the nail
//! into the lid costs the force penalty; random touching never hooks; the
//! can's position is drawn within 1 cm and never observed; `reset_to`
//! replays an episode; bad actions are typed errors.

use actor::mujoco::pull_tab::{self, PullTab, PullTabHeuristic};
use actor::policy::{Policy, RandomPolicy};
use actor::{Env, EnvError, EnvOptions};

fn env() -> PullTab {
    PullTab::new(&EnvOptions::default()).expect("the pull-tab model is this project's own and always loads")
}

/// Runs one episode of `policy` from `seed`: (return, steps, success at the end).
fn episode(e: &mut PullTab, policy: &mut dyn Policy, seed: u64) -> (f64, usize, bool) {
    let r = e.reset(seed).unwrap();
    let (mut obs, mut info) = (r.obs, r.info);
    let (mut total, mut steps) = (0.0, 0);
    loop {
        let s = e.step(&policy.act(&obs, &info)).unwrap();
        total += s.reward as f64;
        steps += 1;
        if s.done() {
            let success = s.info.scalar(e.spec(), "success").unwrap() > 0.0;
            assert_eq!(s.terminated, success, "the episode ends on success, and only then before its limit");
            return (total, steps, success);
        }
        (obs, info) = (s.obs, s.info);
    }
}

#[test]
fn the_reference_hook_succeeds_on_most_cans() {
    let mut e = env();
    let mut wins = 0;
    for seed in 0..30 {
        let (ret, steps, success) = episode(&mut e, &mut PullTabHeuristic::default(), seed);
        if success {
            wins += 1;
            assert!(ret > 280.0 && ret <= 300.0, "seed {seed}: a hook pays 300 less the action cost: {ret}");
            assert!(steps < 60, "seed {seed}: hooked within the plan");
        } else {
            assert!(ret < 0.0, "seed {seed}: without a hook the return is negative: {ret}");
        }
    }
    eprintln!("reference hook: {wins}/30");
    assert!(wins >= 24, "the reference hook succeeded on {wins} of 30 cans");
}

#[test]
fn random_touching_never_hooks_and_returns_less_than_zero() {
    let mut e = env();
    let spec = e.spec().clone();
    for seed in 0..5 {
        let (ret, steps, success) = episode(&mut e, &mut RandomPolicy::new(&spec, seed), seed);
        assert!(!success && steps == 100 && ret < 0.0, "seed {seed}: {ret} in {steps}");
    }
}

#[test]
fn pressing_into_the_lid_costs_the_force_penalty() {
    let mut e = env();
    e.reset(0).unwrap();
    let mut over = 0;
    for _ in 0..40 {
        let s = e.step(&[0.0, 0.0, -1.0]).unwrap();
        let norm = s.info.scalar(e.spec(), "force_norm").unwrap();
        let expected = -0.1 - if norm > pull_tab::FORCE_LIMIT { 1.0 } else { 0.0 };
        assert!((s.reward as f64 - expected).abs() < 1e-5, "reward {} at force {norm}", s.reward);
        over += (norm > pull_tab::FORCE_LIMIT) as usize;
        let f = &s.obs[..3];
        if norm > 0.0 {
            assert!(f.iter().map(|v| v * v).sum::<f32>().sqrt() > 0.0, "the sensor reports the force");
        }
    }
    assert!(over > 10, "the position servo drives the nail into the lid above 8 N: {over} steps");
}

#[test]
fn the_can_moves_within_a_centimetre_and_is_not_observed() {
    let mut e = env();
    let home = [0.0, 0.0, 0.06];
    let mut first = None;
    let (mut lo, mut hi) = ([f64::MAX; 3], [f64::MIN; 3]);
    for seed in 0..40 {
        let r = e.reset(seed).unwrap();
        let can: Vec<f64> = r.info.privileged[..3].iter().map(|&v| v as f64).collect();
        for k in 0..3 {
            let d = can[k] - home[k];
            assert!(d.abs() <= pull_tab::CAN_SHIFT + 1e-6, "seed {seed}: {can:?}");
            lo[k] = lo[k].min(d);
            hi[k] = hi[k].max(d);
        }
        let obs = first.get_or_insert_with(|| r.obs.clone());
        assert_eq!(*obs, r.obs, "seed {seed}: the first observation says nothing of the can");
    }
    for k in 0..3 {
        assert!(lo[k] < -0.007 && hi[k] > 0.007, "axis {k}: drawn over the whole range: {lo:?} {hi:?}");
    }
}

#[test]
fn reset_to_replays_an_episode_and_bad_input_is_refused() {
    let mut e = env();
    let mut h = PullTabHeuristic::default();
    let r = e.reset(5).unwrap();
    let state = e.initial_state().unwrap();
    let (mut obs, mut info) = (r.obs, r.info);
    let mut actions = Vec::new();
    let mut first = Vec::new();
    for _ in 0..30 {
        let a = h.act(&obs, &info);
        let s = e.step(&a).unwrap();
        actions.push(a);
        first.push(s.obs.clone());
        if s.done() {
            break;
        }
        (obs, info) = (s.obs, s.info);
    }
    e.reset(77).unwrap();
    e.reset_to(5, &state).unwrap();
    let again: Vec<Vec<f32>> = actions.iter().map(|a| e.step(a).unwrap().obs).collect();
    assert_eq!(first, again);
    e.reset(0).unwrap();
    assert!(matches!(e.step(&[0.0, 0.0]), Err(EnvError::InvalidAction { .. })));
    assert!(matches!(e.step(&[0.0, f32::INFINITY, 0.0]), Err(EnvError::InvalidAction { .. })));
    let refused = actor::make_env(pull_tab::TASK, &EnvOptions { object: Some("driver".into()), ..Default::default() }).err().expect("refused");
    assert!(matches!(refused, EnvError::BadOption { .. }), "{refused}");
    assert!(e.reset_to(0, &[0.0; 4]).is_err());
}

#[test]
fn the_reference_hook_holds_after_its_plan_instead_of_starting_over() {
    // A can 5 cm aside, beyond the finger's 4 cm of travel: the hook misses,
    // and after its 60 planned steps the heuristic holds still.
    let mut e = PullTab::new(&EnvOptions { max_episode_steps: Some(100), ..Default::default() }).unwrap();
    let r = e.reset(0).unwrap();
    let mut state = e.initial_state().unwrap();
    state[8] = 0.05;
    let _ = r;
    let r = e.reset_to(0, &state).unwrap();
    let mut h = PullTabHeuristic::default();
    let (mut obs, mut info) = (r.obs, r.info);
    let mut late = Vec::new();
    for t in 0..100 {
        let a = h.act(&obs, &info);
        if t >= 62 {
            late.push(a.clone());
        }
        let s = e.step(&a).unwrap();
        if s.done() {
            break;
        }
        (obs, info) = (s.obs, s.info);
    }
    assert!(!late.is_empty() && late.iter().all(|a| a.iter().all(|&v| v == 0.0)), "holds: {:?}", late.first());
}
