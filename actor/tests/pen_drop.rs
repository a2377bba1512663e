//! `EnvOptions::end_on_drop`: the pen tasks with Adroit Pen v0's rule (the
//! episode ends when the pen falls), against v1's (it never ends before
//! the time limit).

mod common;

use actor::rng::Rng;
use actor::{make_env, Env, EnvError, EnvOptions, Step};

/// The drop flag of a pen step (`info.scalars`: success, distance,
/// similarity, dropped).
fn dropped(s: &Step) -> bool {
    s.info.scalars[3] == 1.0
}

/// Steps `env` from `seed`'s reset with seeded uniform actions until it
/// ends; the steps taken.
fn episode(env: &mut dyn Env, seed: u64) -> Vec<Step> {
    env.reset(seed).unwrap();
    let mut rng = Rng::seed_from(seed + 1000);
    let mut steps = Vec::new();
    loop {
        let a: Vec<f32> = (0..24).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
        let s = env.step(&a).unwrap();
        let end = s.terminated || s.truncated;
        steps.push(s);
        if end {
            return steps;
        }
    }
}

#[test]
fn with_end_on_drop_an_episode_ends_terminated_at_the_first_drop_and_is_v1_until_then() {
    for task in ["pen-touch", "pen"] {
        let Some(mut v1) = common::or_skip(task, make_env(task, &EnvOptions::default())) else { return };
        let mut v0 = make_env(task, &EnvOptions { end_on_drop: true, ..Default::default() }).unwrap();
        // Random actions drop the pen in about half the episodes.
        let (seed, long) = (0..40u64)
            .map(|seed| (seed, episode(v1.as_mut(), seed)))
            .find(|(_, e)| e.iter().any(dropped))
            .expect("random actions drop the pen within 40 episodes");
        assert!(long.iter().all(|s| !s.terminated), "{task}: v1 never terminates, not even after a drop");
        assert_eq!(long.len(), 100, "{task}: v1 runs to its time limit");
        let first = long.iter().position(dropped).unwrap();
        let short = episode(v0.as_mut(), seed);
        assert_eq!(short.len(), first + 1, "{task}: ends at the first dropped step");
        let last = short.last().unwrap();
        assert!(last.terminated && dropped(last), "{task}: a drop ends it as terminated");
        assert_eq!(last.truncated, short.len() == 100, "{task}: truncated only by the time limit");
        for (a, b) in short.iter().zip(&long) {
            assert_eq!((a.reward, &a.obs), (b.reward, &b.obs), "{task}: the same steps as v1 until the drop, its -5 included");
        }
        assert!(short[..first].iter().all(|s| !s.terminated && !dropped(s)));
    }
}

#[test]
fn end_on_drop_is_refused_by_a_task_without_a_pen() {
    let o = EnvOptions { end_on_drop: true, ..Default::default() };
    for task in ["pendulum-p", "quadruped-walk", "pick-screwdriver-touch"] {
        match actor::task_spec(task, &o) {
            Err(EnvError::BadOption { option: "end_on_drop", reason, .. }) => assert!(reason.contains("pen, pen-touch"), "{task}: {reason}"),
            other => panic!("{task}: expected a refused end_on_drop, got {other:?}"),
        }
    }
}
