//! The `Env` contract, checked on every registered task (the MuJoCo ones
//! need the project venv's assets): registry, specs,
//! typed errors for bad input, clipping, Gymnasium's terminated/truncated
//! rule, determinism per seed, and `Send`.

mod common;

use actor::env::EnvError;
use actor::{make_env, tasks, Env, EnvOptions};
use proto::spec::{SpecError, Slot};

/// Every registered task's env; a task whose assets are not installed is
/// left out (with a note) only when the project venv is absent.
fn all() -> Vec<Box<dyn Env>> {
    tasks().iter().filter_map(|t| available(t.name)).collect()
}

fn available(task: &str) -> Option<Box<dyn Env>> {
    common::or_skip(task, make_env(task, &EnvOptions::default()))
}

#[test]
fn registry_lists_every_task_with_a_valid_spec() {
    let names: Vec<_> = tasks().iter().map(|t| t.name).collect();
    assert_eq!(
        names,
        [
            "pendulum",
            "pendulum-p",
            "lunar-lander",
            "lunar-lander-p",
            "pen",
            "pen-touch",
            "quadruped-walk",
            "quadruped-walk-pixels",
            "pick-screwdriver-touch",
            "hook-pull-tab-touch"
        ]
    );
    let expected =
        [(3, 1, 200), (2, 1, 200), (8, 2, 1000), (5, 2, 1000), (45, 24, 100), (51, 24, 100), (78, 12, 500), (12288, 12, 500), (111, 30, 200), (12, 3, 100)];
    for (t, dims) in tasks().iter().zip(expected) {
        assert!(!t.description.is_empty() && !t.description.contains('\n'));
        let Some(env) = available(t.name) else { continue };
        let spec = env.spec();
        assert_eq!(spec.name, t.name);
        spec.validate().unwrap();
        assert_eq!(spec.action_low.len(), spec.action_dim);
        assert_eq!((spec.obs_dim(), spec.action_dim, spec.max_episode_steps), dims, "{}", t.name);
    }
}

#[test]
fn unknown_task_lists_the_known_ones() {
    let err = make_env("cartpole", &EnvOptions::default()).err().unwrap();
    match &err {
        EnvError::UnknownTask { task, known } => {
            assert_eq!(task, "cartpole");
            assert_eq!(known.len(), tasks().len());
        }
        other => panic!("{other:?}"),
    }
    let msg = err.to_string();
    for t in tasks() {
        assert!(msg.contains(t.name), "{msg}");
    }
}

#[test]
fn bad_actions_are_typed_errors_naming_task_length_and_index() {
    for mut env in all() {
        let spec = env.spec().clone();
        env.reset(0).unwrap();
        let mut long = vec![0.0; spec.action_dim + 1];
        match env.step(&long) {
            Err(EnvError::InvalidAction { task, source: SpecError::Length { what: Slot::Action, expected, got } }) => {
                assert_eq!((task.as_str(), expected, got), (spec.name.as_str(), spec.action_dim, spec.action_dim + 1));
            }
            other => panic!("{}: {other:?}", spec.name),
        }
        long.truncate(spec.action_dim);
        let bad = spec.action_dim - 1;
        long[bad] = f32::NAN;
        let err = env.step(&long).unwrap_err();
        match &err {
            EnvError::InvalidAction { source: SpecError::NotFinite { what: Slot::Action, index, .. }, .. } => assert_eq!(*index, bad),
            other => panic!("{}: {other:?}", spec.name),
        }
        let msg = err.to_string();
        assert!(msg.contains(&spec.name) && msg.contains(&format!("action[{bad}]")) && msg.contains("NaN"), "{msg}");
        // The env is still usable after rejected input.
        env.step(&vec![0.0; spec.action_dim]).unwrap();
    }
}

#[test]
fn out_of_bound_actions_are_clipped() {
    for (mut a, mut b) in all().into_iter().zip(all()) {
        let spec = a.spec().clone();
        a.reset(4).unwrap();
        b.reset(4).unwrap();
        for t in 0..30 {
            let big: Vec<f32> = (0..spec.action_dim).map(|i| if (t + i) % 2 == 0 { 1e3 } else { -1e3 }).collect();
            let clipped: Vec<f32> =
                big.iter().enumerate().map(|(i, v)| v.clamp(spec.action_low[i], spec.action_high[i])).collect();
            let (sa, sb) = (a.step(&big).unwrap(), b.step(&clipped).unwrap());
            assert_eq!(sa, sb, "{}: step {t}", spec.name);
            if sa.done() {
                break;
            }
        }
    }
}

#[test]
fn steps_outside_an_episode_are_refused() {
    for mut env in all() {
        let zero = vec![0.0; env.spec().action_dim];
        assert!(matches!(env.step(&zero), Err(EnvError::NeedsReset { .. })), "before reset");
    }
    // After truncation (a short limit) and after termination (lander crash).
    let mut env = make_env("pendulum", &EnvOptions { max_episode_steps: Some(3), ..Default::default() }).unwrap();
    env.reset(0).unwrap();
    let flags: Vec<_> = (0..3).map(|_| env.step(&[0.0]).unwrap()).map(|s| (s.terminated, s.truncated)).collect();
    assert_eq!(flags, [(false, false), (false, false), (false, true)]);
    assert!(matches!(env.step(&[0.0]), Err(EnvError::NeedsReset { .. })));
    env.reset(1).unwrap();
    env.step(&[0.0]).unwrap();

    let mut lander = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    lander.reset(0).unwrap();
    let mut last = None;
    for _ in 0..1000 {
        let s = lander.step(&[-1.0, 0.0]).unwrap(); // engines off: it falls and crashes
        if s.done() {
            last = Some(s);
            break;
        }
    }
    let last = last.expect("free fall ends the episode");
    assert!(last.terminated && !last.truncated && last.reward == -100.0, "{last:?}");
    assert_eq!(last.info.scalar(lander.spec(), "crash"), Some(1.0));
    assert!(matches!(lander.step(&[0.0, 0.0]), Err(EnvError::NeedsReset { .. })));
}

#[test]
fn lander_truncates_at_its_limit() {
    // Hovering on the heuristic past a short limit: truncated, not terminated.
    let mut env = make_env("lunar-lander", &EnvOptions { max_episode_steps: Some(20), ..Default::default() }).unwrap();
    let r = actor::rollout::rollout(
        env.as_mut(),
        &actor::rollout::RolloutRequest { seed: 2, init_state: None, actions: actor::rollout::ActionSource::Heuristic, max_steps: None },
    )
    .unwrap();
    assert_eq!(r.steps.len(), 20);
    assert!(r.steps[19].truncated && !r.steps[19].terminated);
    assert!(r.steps[..19].iter().all(|s| !s.done()));
}

#[test]
fn same_seed_same_episode_different_seed_different_episode() {
    for (mut a, mut b) in all().into_iter().zip(all()) {
        let name = a.spec().name.clone();
        let dim = a.spec().action_dim;
        assert_eq!(a.reset(7).unwrap(), b.reset(7).unwrap(), "{name}");
        for t in 0..100 {
            let act: Vec<f32> = (0..dim).map(|i| ((t * 7 + i * 3) as f32).sin()).collect();
            let (sa, sb) = (a.step(&act).unwrap(), b.step(&act).unwrap());
            assert_eq!(sa, sb, "{name} step {t}");
            if sa.done() {
                break;
            }
        }
        let (ra, rb) = (a.reset(8).unwrap(), b.reset(9).unwrap());
        if ["pick-screwdriver-touch", "hook-pull-tab-touch"].contains(&name.as_str()) {
            // They hide what the seed draws (the object's pose, the can's
            // place) from the first observation; the privileged state shows it.
            assert_eq!(ra.obs, rb.obs, "{name}");
            assert_ne!(ra.info.privileged, rb.info.privileged, "{name}: seeds matter");
        } else {
            assert_ne!(ra.obs, rb.obs, "{name}: seeds matter");
        }
    }
}

#[test]
fn observations_fit_their_spec() {
    for mut env in all() {
        let spec = env.spec().clone();
        let r = env.reset(11).unwrap();
        spec.check_obs(&r.obs).unwrap();
        assert_eq!(r.info.privileged.len(), spec.privileged_dim());
        assert_eq!(r.info.scalars.len(), spec.info.len());
        for t in 0..200 {
            let act: Vec<f32> = (0..spec.action_dim).map(|i| ((t + i) as f32 * 0.3).cos()).collect();
            let s = env.step(&act).unwrap();
            spec.check_obs(&s.obs).unwrap();
            assert!(s.reward.is_finite());
            assert_eq!(s.info.privileged.len(), spec.privileged_dim());
            let mut k = 0;
            for f in &spec.obs {
                for _ in 0..f.size {
                    assert!(s.obs[k] >= f.low && s.obs[k] <= f.high, "{}: {} = {} outside its range", spec.name, f.name, s.obs[k]);
                    k += 1;
                }
            }
            if s.done() {
                break;
            }
        }
    }
}

#[test]
fn bad_initial_states_are_typed_errors() {
    let mut env = make_env("pendulum", &EnvOptions::default()).unwrap();
    assert!(matches!(
        env.reset_to(0, &[1.0]),
        Err(EnvError::InvalidState { source: SpecError::Length { what: Slot::InitState, expected: 2, got: 1 }, .. })
    ));
    assert!(matches!(env.reset_to(0, &[0.0, f64::NAN]), Err(EnvError::InvalidState { source: SpecError::NotFinite { index: 1, .. }, .. })));
    let err = env.reset_to(0, &[0.0, 9.0]).unwrap_err();
    assert!(matches!(&err, EnvError::InvalidState { source: SpecError::OutOfBounds { index: 1, .. }, .. }));
    assert!(err.to_string().contains("theta_dot"), "{err}");
    let mut lander = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let mut state = vec![1.0; 20];
    state[12] = 50.0; // x beyond the world
    assert!(matches!(lander.reset_to(0, &state), Err(EnvError::InvalidState { source: SpecError::OutOfBounds { index: 12, .. }, .. })));
}

#[test]
fn a_zero_episode_limit_is_rejected() {
    let err = make_env("pendulum", &EnvOptions { max_episode_steps: Some(0), ..Default::default() }).err().unwrap();
    assert!(matches!(err, EnvError::BadOption { option: "max_episode_steps", .. }));
}

#[test]
fn envs_are_send_and_run_on_other_threads() {
    fn assert_send<T: Send>(_: &T) {}
    let envs = all();
    assert_send(&envs);
    let handles: Vec<_> = envs
        .into_iter()
        .map(|mut env| {
            std::thread::spawn(move || {
                env.reset(1).unwrap();
                let zero = vec![0.0; env.spec().action_dim];
                env.step(&zero).unwrap().obs
            })
        })
        .collect();
    for h in handles {
        assert!(!h.join().unwrap().is_empty());
    }
}

#[test]
fn the_config_knows_exactly_the_registered_tasks() {
    let registered: Vec<&str> = tasks().iter().map(|t| t.name).collect();
    assert_eq!(registered, proto::choices::Task::NAMES, "proto::choices::Task and the actor registry must list the same tasks, in order");
}

#[test]
fn task_spec_is_the_spec_of_the_built_env_under_every_option() {
    let cases = [
        EnvOptions::default(),
        EnvOptions { max_episode_steps: Some(37), ..Default::default() },
        EnvOptions { object: Some("hammer".into()), ..Default::default() },
        EnvOptions { action_repeat: Some(4), ..Default::default() },
    ];
    for t in tasks() {
        for o in &cases {
            match actor::task_spec(t.name, o) {
                Err(e) => assert_eq!(make_env(t.name, o).err(), Some(e), "{}: {o:?}: both refuse alike", t.name),
                Ok(spec) => {
                    let Some(env) = common::or_skip(t.name, make_env(t.name, o)) else { continue };
                    assert_eq!(&spec, env.spec(), "{}: {o:?}", t.name);
                }
            }
        }
    }
}

#[test]
fn an_option_a_task_does_not_take_names_the_tasks_that_do() {
    let o = EnvOptions { object: Some("hammer".into()), ..Default::default() };
    for made in [actor::task_spec("pendulum-p", &o).map(|_| ()), make_env("pendulum-p", &o).map(|_| ()), make_env("quadruped-walk", &o).map(|_| ())] {
        match made {
            Err(EnvError::BadOption { option: "object", reason, .. }) => assert!(reason.contains("pen, pen-touch"), "{reason}"),
            other => panic!("expected a refused object, got {other:?}"),
        }
    }
    let o = EnvOptions { action_repeat: Some(2), ..Default::default() };
    match actor::task_spec("pen-touch", &o) {
        Err(EnvError::BadOption { option: "action_repeat", reason, .. }) => assert!(reason.contains("quadruped-walk, quadruped-walk-pixels"), "{reason}"),
        other => panic!("expected a refused action repeat, got {other:?}"),
    }
}
