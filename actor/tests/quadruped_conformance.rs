//! Conformance of `quadruped-walk` with dm_control's quadruped walk run in
//! the project venv (`actor/py/quadruped_ref.py`): from the same initial
//! state under the same actions, qpos after every env step equals
//! dm_control's to 1e-6, rewards (summed over the action repeat) to 1e-5,
//! and the 78-value observation is dm_control's flattened walk observation
//! (to f32 rounding). One episode runs to dm_control's 1000-control-step
//! limit. Skips (passes with a note) only when the venv is absent.

mod common;

use actor::mujoco::quadruped::{Quadruped, Variant};
use actor::rng::Rng;
use actor::{Env, EnvOptions};

fn quadruped(variant: Variant, repeat: u32) -> Option<Quadruped> {
    common::or_skip(variant.task(), Quadruped::new(variant, &EnvOptions { action_repeat: Some(repeat), ..Default::default() }))
}

struct Episode {
    repeat: u32,
    seed: u64,
    state: Vec<f64>,
    actions: Vec<Vec<f32>>,
}

/// Random actions a little beyond the bounds (clipped by both sides).
fn actions(env: &Quadruped, n: usize, rng: &mut Rng) -> Vec<Vec<f32>> {
    let (lo, hi) = (&env.spec().action_low, &env.spec().action_high);
    (0..n).map(|_| (0..12).map(|i| rng.uniform(lo[i] as f64 - 0.2, hi[i] as f64 + 0.2) as f32).collect()).collect()
}

#[test]
fn trajectories_equal_dm_control_walk() {
    let (Some(mut r2), Some(mut r1)) = (quadruped(Variant::State, 2), quadruped(Variant::State, 1)) else { return };
    let mut rng = Rng::seed_from(77);
    let mut eps = Vec::new();
    // A whole episode (500 env steps of 2 control steps), then shorter ones
    // from other seeds, one at dm_control's own control step.
    for (seed, repeat, n) in [(0u64, 2u32, 500usize), (1, 2, 150), (2, 1, 200)] {
        let env = if repeat == 2 { &mut r2 } else { &mut r1 };
        env.reset(seed).unwrap();
        let state = env.initial_state().unwrap();
        let acts = actions(env, n, &mut rng);
        eps.push(Episode { repeat, seed, state, actions: acts });
    }
    let join = |v: &[f64]| v.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(" ");
    let mut input = String::new();
    for e in &eps {
        input.push_str(&format!("episode {}\nqpos {}\nqvel {}\nact {}\n", e.repeat, join(&e.state[..23]), join(&e.state[23..45]), join(&e.state[45..])));
        for a in &e.actions {
            input.push_str(&format!("a {}\n", a.iter().map(|x| format!("{:?}", *x as f64)).collect::<Vec<_>>().join(" ")));
        }
    }
    let Some(out) = common::python_reference("quadruped_ref.py", &input) else { return };
    let mut blocks = out.split("end\n").filter(|b| !b.trim().is_empty());
    let (mut qpos_err, mut reward_err, mut obs_err) = (0.0f64, 0.0f64, 0.0f64);
    let mut total_reward = 0.0;
    for (k, e) in eps.iter().enumerate() {
        let env = if e.repeat == 2 { &mut r2 } else { &mut r1 };
        let block = blocks.next().expect("an output block per episode");
        let mut lines = block.lines();
        let reset = common::numbers(&lines.next().unwrap()["reset".len()..]);
        let r = env.reset_to(e.seed, &e.state).unwrap();
        for (o, p) in r.obs.iter().zip(&reset) {
            obs_err = obs_err.max((*o as f64 - p).abs() / p.abs().max(1.0));
        }
        for (t, a) in e.actions.iter().enumerate() {
            let v = common::numbers(&lines.next().unwrap()["step".len()..]);
            let (py_qpos, py_reward, py_obs) = (&v[..23], v[23], &v[24..]);
            assert_eq!(py_obs.len(), 78);
            let s = env.step(a).unwrap();
            for (q, p) in env.qpos().iter().zip(py_qpos) {
                qpos_err = qpos_err.max((q - p).abs());
            }
            reward_err = reward_err.max((s.reward as f64 - py_reward).abs());
            for (o, p) in s.obs.iter().zip(py_obs) {
                obs_err = obs_err.max((*o as f64 - p).abs() / p.abs().max(1.0));
            }
            total_reward += s.reward as f64;
            assert!(qpos_err <= 1e-6, "episode {k} step {t}: qpos differs from dm_control by {qpos_err:e}");
            assert!(reward_err <= 1e-5, "episode {k} step {t}: reward {} vs {py_reward}", s.reward);
            assert!(!s.terminated);
            assert_eq!(s.truncated, k == 0 && t == 499, "episode {k} step {t}: 1000 control steps = 500 env steps");
        }
    }
    eprintln!(
        "quadruped-walk vs dm_control over 850 env steps (1500 control steps): max |qpos| error {qpos_err:e}, \
         max reward error {reward_err:e}, max obs error {obs_err:e}; total reward {total_reward:.2}"
    );
    assert!(obs_err <= 1e-5, "observation differs from dm_control's by {obs_err:e}");
    assert!(total_reward > 1.0, "rewards are not all zero, so the reward check means something");
}

#[test]
fn reset_finds_a_non_contacting_height_for_a_random_orientation() {
    let Some(mut env) = quadruped(Variant::State, 2) else { return };
    let mut zs = Vec::new();
    let mut w = Vec::new();
    for seed in 0..40 {
        env.reset(seed).unwrap();
        let s = env.initial_state().unwrap();
        let q = &s[3..7];
        assert!((q.iter().map(|x| x * x).sum::<f64>() - 1.0).abs() < 1e-12, "unit quaternion");
        assert!(s[..2].iter().all(|x| *x == 0.0) && s[2] >= 0.0, "at (0, 0, z >= 0)");
        assert!(s[7..].iter().all(|x| *x == 0.0), "joints at 0, at rest");
        // z is a whole number of 1 cm steps.
        assert!(((s[2] / 0.01) - (s[2] / 0.01).round()).abs() < 1e-6, "z = {}", s[2]);
        zs.push(s[2]);
        w.push(q[0]);
    }
    assert!(zs.iter().any(|z| *z > 0.0), "the search raises the body");
    assert!(w.iter().any(|x| *x > 0.0) && w.iter().any(|x| *x < 0.0), "orientations vary in sign");
}
