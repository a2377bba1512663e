//! Conformance of `pen` / `pen-touch` with gymnasium-robotics'
//! `AdroitHandPen-v1` run in the project venv (`actor/py/pen_ref.py`): from
//! the same initial state (qpos, qvel, goal) under the same actions, qpos
//! after every step equals v1's to 1e-6, rewards to 1e-5, success exactly,
//! and `pen`'s observation is v1's (to f32 rounding); `pen-touch` carries
//! v1's touch sensor readings and goal. Skips (passes with a note) only
//! when the venv is absent.

mod common;

use actor::mujoco::pen::{Pen, Variant};
use actor::rng::Rng;
use actor::{Env, EnvOptions};

struct Episode {
    seed: u64,
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
}

fn pen(variant: Variant) -> Option<Pen> {
    common::or_skip(variant.task(), Pen::new(variant, &EnvOptions::default()))
}

/// Four 100-step episodes: the goal at the pen's start (successes); v1's own reset state under uniform random
/// actions; a perturbed hand with a moving pen under smooth actions with
/// out-of-range values (clipped); a raised, tilted pen dropped into a
/// closing hand (contacts: touch readings) with another goal.
fn episodes(env: &mut Pen) -> Vec<Episode> {
    let mut rng = Rng::seed_from(2024);
    env.reset(1).unwrap();
    let first = env.initial_state().unwrap();
    let random: Vec<Vec<f32>> = (0..100).map(|_| (0..24).map(|_| rng.uniform(-1.0, 1.0) as f32).collect()).collect();

    env.reset(2).unwrap();
    let mut second = env.initial_state().unwrap();
    for q in &mut second[..24] {
        *q += rng.uniform(-0.2, 0.2);
    }
    second[24..27].copy_from_slice(&[0.01, -0.01, 0.02]);
    second[30 + 24..30 + 30].copy_from_slice(&[0.1, -0.2, 0.05, 0.5, -1.0, 2.0]);
    let smooth: Vec<Vec<f32>> =
        (0..100).map(|t| (0..24).map(|i| 1.5 * ((t as f32) * 0.11 + i as f32 * 0.7).sin()).collect()).collect();

    env.reset(3).unwrap();
    let mut third = env.initial_state().unwrap();
    third[24..30].copy_from_slice(&[0.0, 0.02, 0.05, 0.3, -0.4, 0.2]);
    let goal = actor::mujoco::pen::euler2quat([-0.7, 0.4, 0.0]);
    third[60..64].copy_from_slice(&goal);
    let grasp: Vec<Vec<f32>> = (0..100)
        .map(|t| {
            let close = (t as f32 / 40.0).min(1.0);
            (0..24).map(|i| if i < 2 { 0.0 } else { -1.0 + 2.0 * close + rng.uniform(-0.2, 0.2) as f32 }).collect()
        })
        .collect();
    // The goal set to the pen's own starting orientation, where it starts at
    // the goal position: success until the pen rolls off.
    env.reset(4).unwrap();
    let mut fourth = env.initial_state().unwrap();
    let object = env.model().name_to_id(mujoco_rs::prelude::MjtObjBase::mjOBJ_BODY, "Object").unwrap();
    fourth[60..64].copy_from_slice(&env.model().body_quat()[object]);
    let still: Vec<Vec<f32>> = (0..100).map(|t| vec![if t < 50 { 0.0 } else { 0.5 }; 24]).collect();
    vec![
        Episode { seed: 4, state: fourth, actions: still },
        Episode { seed: 1, state: first, actions: random },
        Episode { seed: 2, state: second, actions: smooth },
        Episode { seed: 3, state: third, actions: grasp },
    ]
}

fn input(episodes: &[Episode]) -> String {
    let join = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(" ");
    let mut s = String::new();
    for e in episodes {
        s.push_str(&format!("episode {}\nqpos {}\nqvel {}\nquat {}\n", e.seed, join(&e.state[..30]), join(&e.state[30..60]), join(&e.state[60..])));
        for a in &e.actions {
            s.push_str(&format!("a {}\n", a.iter().map(|x| format!("{:?}", *x as f64)).collect::<Vec<_>>().join(" ")));
        }
    }
    s
}

#[test]
fn trajectories_equal_adroit_hand_pen_v1() {
    let (Some(mut full), Some(mut touch)) = (pen(Variant::Full), pen(Variant::Touch)) else { return };
    let eps = episodes(&mut full);
    let Some(out) = common::python_reference("pen_ref.py", &input(&eps)) else { return };
    let mut blocks = out.split("end\n").filter(|b| !b.trim().is_empty());
    let (mut qpos_err, mut reward_err, mut obs_err, mut touch_err) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
    let mut touched = 0usize;
    let mut successes = 0usize;
    for (k, e) in eps.iter().enumerate() {
        let block = blocks.next().expect("an output block per episode");
        let mut lines = block.lines();
        let reset = common::numbers(&lines.next().unwrap()["reset".len()..]);
        let r_full = full.reset_to(e.seed, &e.state).unwrap();
        let r_touch = touch.reset_to(e.seed, &e.state).unwrap();
        for (a, b) in r_full.obs.iter().zip(&reset) {
            obs_err = obs_err.max((*a as f64 - b).abs());
        }
        assert_eq!(r_touch.obs[..24], r_full.obs[..24]);
        for (t, a) in e.actions.iter().enumerate() {
            let v = common::numbers(&lines.next().unwrap()["step".len()..]);
            let (py_qpos, py_reward, py_success, py_obs, py_touch) = (&v[..30], v[30], v[31], &v[32..77], &v[77..98]);
            let s = full.step(a).unwrap();
            let st = touch.step(a).unwrap();
            for (q, p) in full.qpos().iter().zip(py_qpos) {
                qpos_err = qpos_err.max((q - p).abs());
            }
            reward_err = reward_err.max((s.reward as f64 - py_reward).abs() / py_reward.abs().max(1.0));
            for (o, p) in s.obs.iter().zip(py_obs) {
                obs_err = obs_err.max((*o as f64 - p).abs() / p.abs().max(1.0));
            }
            let success = s.info.scalar(full.spec(), "success").unwrap();
            assert_eq!(success, py_success, "episode {k} step {t}: success");
            successes += success as usize;
            // pen-touch: the same physics, observing joints, touch, goal.
            assert_eq!(touch.qpos(), full.qpos(), "episode {k} step {t}: both variants step the same physics");
            assert_eq!(st.reward, s.reward);
            assert_eq!(st.obs[..24], s.obs[..24]);
            for (o, p) in st.obs[24..45].iter().zip(py_touch) {
                touch_err = touch_err.max((*o as f64 - p).abs() / p.abs().max(1.0));
            }
            touched += py_touch.iter().filter(|x| **x > 0.0).count();
            for i in 0..3 {
                // goal position = object position - (object - goal); goal axis = v1's desired_orien.
                let goal_pos = py_obs[24 + i] - py_obs[39 + i];
                assert!((st.obs[45 + i] as f64 - goal_pos).abs() < 1e-6, "episode {k} step {t}: goal position");
                assert!((st.obs[48 + i] as f64 - py_obs[36 + i]).abs() < 1e-6, "episode {k} step {t}: goal axis");
            }
            assert!(!s.terminated && !st.terminated, "v1 never terminates");
            assert_eq!(s.truncated, t == 99, "100-step episodes");
            assert!(qpos_err <= 1e-6, "episode {k} step {t}: qpos differs from v1 by {qpos_err:e}");
            assert!(reward_err <= 1e-5, "episode {k} step {t}: reward {} vs {py_reward}", s.reward);
        }
    }
    eprintln!(
        "pen vs AdroitHandPen-v1 over 4 x 100 steps: max |qpos| error {qpos_err:e}, max reward error {reward_err:e}, \
         max obs error {obs_err:e}, max touch error {touch_err:e}; {touched} non-zero touch readings, {successes} successes"
    );
    assert!(obs_err <= 1e-5, "observation differs from v1's by {obs_err:e}");
    assert!(touch_err <= 1e-5, "touch differs from v1's sensordata by {touch_err:e}");
    assert!(touched > 100, "the episodes make contact ({touched} touch readings), so the touch check means something");
    assert!(successes > 0, "some steps succeed, so the success check means something");
}

#[test]
fn reset_draws_a_roll_pitch_goal_and_starts_at_rest() {
    let Some(mut env) = pen(Variant::Touch) else { return };
    let mut rolls = Vec::new();
    for seed in 0..300 {
        let r = env.reset(seed).unwrap();
        let s = env.initial_state().unwrap();
        assert!(s[..60].iter().all(|&x| x == 0.0), "qpos0 and zero velocity");
        // v1's draw: roll, then pitch, from U(-1, 1); yaw 0.
        let mut rng = Rng::seed_from(seed);
        let (roll, pitch) = (rng.uniform(-1.0, 1.0), rng.uniform(-1.0, 1.0));
        assert_eq!(s[60..64], actor::mujoco::pen::euler2quat([roll, pitch, 0.0]), "seed {seed}: the goal quaternion");
        rolls.push(roll);
        let axis = &r.obs[48..51];
        assert!((axis.iter().map(|a| a * a).sum::<f32>() - 1.0).abs() < 1e-5, "goal axis is a unit vector");
    }
    let (mean, _, se) = common::stats(&rolls);
    assert!(mean.abs() < 4.0 * se, "roll ~ U(-1, 1): mean {mean}");
    assert!(rolls.iter().any(|r| *r > 0.9) && rolls.iter().any(|r| *r < -0.9));
}
