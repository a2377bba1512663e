//! `pick-screwdriver-touch`: the arm and hand it shares with gymnasium-
//! robotics' `AdroitHandRelocate-v1` move exactly as v1's under the same
//! actions (`actor/py/relocate_ref.py`); the reference grasp picks every
//! Table I object; the object's pose is never observed; the fingertip
//! sensors feel the grasp; the objects have their documented masses; bad
//! options and actions are typed errors; `reset_to` replays an episode.

mod common;

use actor::mujoco::screwdriver::{self, PickScrewdriver, ScrewdriverHeuristic};
use actor::policy::Policy;
use actor::rng::Rng;
use actor::{Env, EnvError, EnvOptions};

fn env(object: &str) -> Option<PickScrewdriver> {
    common::or_skip(screwdriver::TASK, PickScrewdriver::new(&EnvOptions { object: Some(object.into()), ..Default::default() }))
}

/// A state with the hand at `hand` (30 joints), at rest, and the object
/// lying on the table at (0.3, 0.3), out of the hand's reach.
fn far_state(hand: &[f64]) -> Vec<f64> {
    let mut s = vec![0.0; 37 + 36];
    s[..30].copy_from_slice(hand);
    s[30..37].copy_from_slice(&[0.3, 0.3, screwdriver::TABLE_TOP + 0.0151, 1.0, 0.0, 0.0, 0.0]);
    s
}

#[test]
fn arm_and_hand_follow_adroit_hand_relocate_v1() {
    let Some(mut e) = env("driver") else { return };
    let mut rng = Rng::seed_from(7);
    // The arm raised to the top of its lift and pitched up, so that the
    // fingers reach nothing in either scene; fingers and wrist move freely.
    let mut raised = vec![0.0; 30];
    raised[1] = 0.2;
    raised[3] = -0.5;
    let mut bent = raised.clone();
    for q in &mut bent[6..] {
        *q += rng.uniform(0.0, 0.3);
    }
    let hold = |a: &mut Vec<f32>| {
        a[1] = 1.0;
        a[3] = -0.5 / 0.75;
    };
    let random: Vec<Vec<f32>> = (0..100)
        .map(|_| {
            let mut a: Vec<f32> = (0..30).map(|i| if i < 6 { rng.uniform(-0.2, 0.2) as f32 } else { rng.uniform(-1.2, 1.2) as f32 }).collect();
            hold(&mut a);
            a
        })
        .collect();
    let smooth: Vec<Vec<f32>> = (0..100)
        .map(|t| {
            let mut a: Vec<f32> = (0..30).map(|i| (0.09 * t as f32 + 0.5 * i as f32).sin()).collect();
            hold(&mut a);
            a
        })
        .collect();
    let episodes = [(1u64, raised, random), (2, bent, smooth)];
    let join = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(" ");
    let mut input = String::new();
    for (seed, hand, actions) in &episodes {
        input.push_str(&format!("episode {seed}\nqpos {}\n", join(hand)));
        for a in actions {
            input.push_str(&format!("a {}\n", a.iter().map(|x| format!("{:?}", *x as f64)).collect::<Vec<_>>().join(" ")));
        }
    }
    let Some(out) = common::python_reference("relocate_ref.py", &input) else { return };
    let mut blocks = out.split("end\n").filter(|b| !b.trim().is_empty());
    let (mut qpos_err, mut touch_err) = (0.0f64, 0.0f64);
    for (seed, hand, actions) in &episodes {
        let block = blocks.next().expect("an output block per episode");
        e.reset_to(*seed, &far_state(hand)).unwrap();
        let object_start = e.qpos()[30..33].to_vec();
        for (a, line) in actions.iter().zip(block.lines()) {
            let v = common::numbers(&line["step".len()..]);
            let s = e.step(a).unwrap();
            for (x, y) in e.qpos()[..30].iter().zip(&v[..30]) {
                qpos_err = qpos_err.max((x - y).abs());
            }
            for (x, y) in s.obs[30..51].iter().zip(&v[30..51]) {
                touch_err = touch_err.max((*x as f64 - y).abs());
            }
            assert_eq!(v[51], 0.0, "v1's hand touched its table or ball: not a free-space comparison");
        }
        let object_end = &e.qpos()[30..33];
        assert!(object_start.iter().zip(object_end).all(|(a, b)| (a - b).abs() < 0.01), "the far object stayed where it was: {object_start:?} {object_end:?}");
    }
    assert!(qpos_err < 1e-6, "arm and hand joints differ from AdroitHandRelocate-v1 by {qpos_err:e}");
    assert!(touch_err < 1e-6, "touch sensors differ by {touch_err:e}");
}

/// The reference grasp's successes out of `n` seeds, and its mean return.
fn grasp(object: &str, n: u64) -> Option<(usize, f64)> {
    let mut e = env(object)?;
    let (mut wins, mut total) = (0, 0.0);
    for seed in 0..n {
        let mut h = ScrewdriverHeuristic::default();
        let r = e.reset(seed).unwrap();
        let (mut obs, mut info) = (r.obs, r.info);
        loop {
            let s = e.step(&h.act(&obs, &info)).unwrap();
            total += s.reward as f64;
            if s.done() {
                wins += (s.info.scalar(e.spec(), "success").unwrap() > 0.0) as usize;
                break;
            }
            (obs, info) = (s.obs, s.info);
        }
    }
    Some((wins, total / n as f64))
}

#[test]
fn the_reference_grasp_picks_every_table_i_object() {
    for object in screwdriver::OBJECTS {
        let Some((wins, mean)) = grasp(object, 10) else { return };
        eprintln!("{object}: {wins}/10 picked, mean return {mean:.1}");
        assert!(wins >= 9, "{object}: the reference grasp picked {wins} of 10");
        assert!(mean > 215.0 && mean < 300.0, "{object}: return {mean}");
    }
}

#[test]
fn a_still_hand_returns_about_200_and_fails() {
    let Some(mut e) = env("driver") else { return };
    let zero = screwdriver::zero_control_action(e.model());
    e.reset(4).unwrap();
    let mut total = 0.0;
    let mut last = None;
    for _ in 0..200 {
        let s = e.step(&zero).unwrap();
        total += s.reward as f64;
        last = Some(s);
    }
    let s = last.unwrap();
    assert!(s.truncated && !s.terminated);
    assert!((total - 200.0).abs() < 1.0, "{total}");
    assert_eq!(s.info.scalar(e.spec(), "success"), Some(0.0));
}

#[test]
fn the_object_pose_is_not_observed() {
    let Some(mut e) = env("driver") else { return };
    e.reset(0).unwrap();
    let mut state = e.initial_state().unwrap();
    let a = e.reset_to(0, &state).unwrap();
    state[30] += 0.02;
    state[31] -= 0.01;
    let b = e.reset_to(0, &state).unwrap();
    assert_eq!(a.obs, b.obs, "moving the untouched object changes nothing observed");
    assert_ne!(a.info.privileged, b.info.privileged, "the privileged state has it");
    assert_eq!(a.obs.len(), 111);
    assert!(a.obs[81..].iter().all(|&v| v == 0.0), "no last action at reset");
}

#[test]
fn fingertip_sensors_feel_the_grasp() {
    let Some(mut e) = env("driver") else { return };
    let mut h = ScrewdriverHeuristic::default();
    let r = e.reset(1).unwrap();
    assert!(r.obs[..30].iter().all(|&v| v == 0.0), "nothing touches the fingertips at reset");
    let (mut obs, mut info) = (r.obs, r.info);
    for _ in 0..150 {
        let s = e.step(&h.act(&obs, &info)).unwrap();
        (obs, info) = (s.obs, s.info);
    }
    let touching: Vec<usize> = (0..5).filter(|&f| obs[3 * f..3 * f + 3].iter().map(|v| v * v).sum::<f32>().sqrt() > 0.05).collect();
    assert!(touching.len() >= 2, "fingertips pressing on the held driver: {touching:?}, {:?}", &obs[..15]);
    for f in touching {
        let p = &obs[15 + 3 * f..18 + 3 * f];
        let r = p.iter().map(|v| v * v).sum::<f32>().sqrt();
        assert!(r > 0.0 && r < 0.05, "finger {f} contact point within the fingertip: {p:?}");
    }
    assert!(obs[30..51].iter().any(|&t| t > 0.0), "touch sensors fire");
    let _ = info;
}

#[test]
fn objects_have_the_documented_masses() {
    let pi = std::f64::consts::PI;
    let cyl = |r: f64, len: f64, rho: f64| pi * r * r * len * rho;
    let expected = [
        ("driver", cyl(0.015, 0.12, 900.0) + cyl(0.004, 0.10, 7800.0)),
        ("driver-small", cyl(0.011, 0.11, 900.0) + cyl(0.003, 0.08, 7800.0)),
        ("core-of-wrap", cyl(0.012, 0.30, 400.0)),
        ("rack-post", cyl(0.020, 0.40, 600.0)),
        ("hammer", cyl(0.013, 0.26, 700.0) + 0.024 * 0.08 * 0.024 * 7800.0),
    ];
    for (object, mass) in expected {
        let Some(e) = env(object) else { return };
        let m = e.model();
        let body = m.name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, "Object").unwrap();
        let got = m.body_mass()[body];
        assert!((got - mass).abs() < 1e-6 * mass.max(1.0), "{object}: mass {got} vs {mass}");
        assert_eq!(e.spec().obs_dim(), 111, "{object}: the same layout");
    }
}

#[test]
fn bad_options_and_actions_are_typed_errors() {
    let bad = PickScrewdriver::new(&EnvOptions { object: Some("pen".into()), ..Default::default() }).expect_err("refused");
    let text = bad.to_string();
    assert!(matches!(bad, EnvError::BadOption { option: "object", .. }) && text.contains("core-of-wrap") && text.contains("'pen'"), "{text}");
    let e = actor::make_env(screwdriver::TASK, &EnvOptions { action_repeat: Some(2), ..Default::default() }).err().expect("refused");
    assert!(matches!(e, EnvError::BadOption { .. }), "{e}");
    let Some(mut e) = env("driver") else { return };
    assert!(matches!(e.step(&[0.0; 30]), Err(EnvError::NeedsReset { .. })));
    e.reset(0).unwrap();
    assert!(matches!(e.step(&[0.0; 29]), Err(EnvError::InvalidAction { .. })));
    let mut nan = vec![0.0f32; 30];
    nan[7] = f32::NAN;
    assert!(matches!(e.step(&nan), Err(EnvError::InvalidAction { .. })));
    assert!(e.reset_to(0, &[0.0; 10]).is_err(), "a short initial state is refused");
}

#[test]
fn reset_to_replays_an_episode() {
    let Some(mut e) = env("hammer") else { return };
    let mut rng = Rng::seed_from(11);
    let actions: Vec<Vec<f32>> = (0..60).map(|_| (0..30).map(|_| rng.uniform(-1.0, 1.0) as f32).collect()).collect();
    e.reset(9).unwrap();
    let state = e.initial_state().unwrap();
    let first: Vec<Vec<f32>> = actions.iter().map(|a| e.step(a).unwrap().obs).collect();
    e.reset(123).unwrap();
    e.reset_to(9, &state).unwrap();
    let again: Vec<Vec<f32>> = actions.iter().map(|a| e.step(a).unwrap().obs).collect();
    assert_eq!(first, again);
}


#[test]
fn every_object_starts_at_rest_on_the_rack() {
    for object in screwdriver::OBJECTS {
        let Some(mut e) = env(object) else { return };
        let zero = screwdriver::zero_control_action(e.model());
        for seed in 0..3 {
            let r = e.reset(seed).unwrap();
            let p0: Vec<f32> = r.info.privileged[..3].to_vec();
            assert!(r.info.privileged[7..13].iter().all(|&v| v == 0.0), "{object}: at rest");
            let mut s = e.step(&zero).unwrap();
            for _ in 0..4 {
                s = e.step(&zero).unwrap();
            }
            let moved: f32 = p0.iter().zip(&s.info.privileged[..3]).map(|(a, b)| (a - b) * (a - b)).sum::<f32>().sqrt();
            assert!(moved < 1e-3, "{object} seed {seed}: settled, yet moved {moved} m in 5 steps");
            assert!(p0[2] as f64 > screwdriver::RACK_TOP, "{object}: on the rack, not fallen off: {p0:?}");
        }
    }
}
