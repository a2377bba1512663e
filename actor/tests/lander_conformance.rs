//! Conformance of `lunar-lander` / `lunar-lander-p` with Gymnasium's
//! continuous LunarLander-v3 (run from the project venv when it exists):
//! step-by-step trajectories under the same random draws, the heuristic
//! controller's return, and random-action return statistics.

mod common;

use actor::rng::Rng;
use actor::rollout::{rollout, ActionSource, RolloutRequest};
use actor::{make_env, EnvOptions};

/// Unit draws the Rust env makes for `seed`, for the scripted Gymnasium run.
fn unit_draws(seed: u64, n: usize) -> Vec<f64> {
    let mut r = Rng::seed_from(seed);
    (0..n).map(|_| r.unit()).collect()
}

struct Episode {
    reset: Vec<f32>,
    obs: Vec<Vec<f32>>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
}

fn rust_episode(seed: u64, actions: ActionSource) -> (Episode, Vec<Vec<f32>>) {
    let mut env = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let reset = env.reset(seed).unwrap().obs;
    let r = rollout(env.as_mut(), &RolloutRequest { seed, init_state: None, actions, max_steps: None }).unwrap();
    let actions = r.steps.iter().map(|s| s.action.clone()).collect();
    let ep = Episode {
        reset,
        obs: r.steps.iter().map(|s| s.next_obs.clone()).collect(),
        rewards: r.steps.iter().map(|s| s.reward).collect(),
        terminated: r.steps.iter().map(|s| s.terminated).collect(),
        truncated: r.steps.iter().map(|s| s.truncated).collect(),
    };
    (ep, actions)
}

fn parse_reference(out: &str) -> Vec<Episode> {
    let mut eps = Vec::new();
    let mut cur: Option<Episode> = None;
    for line in out.lines() {
        let (tag, rest) = line.split_once(' ').unwrap_or((line, ""));
        match tag {
            "reset" => {
                let v = common::numbers(rest);
                cur = Some(Episode {
                    reset: v.iter().map(|&x| x as f32).collect(),
                    obs: vec![],
                    rewards: vec![],
                    terminated: vec![],
                    truncated: vec![],
                })
            }
            "step" => {
                let v = common::numbers(rest);
                let e = cur.as_mut().unwrap();
                e.obs.push(v[..8].iter().map(|&x| x as f32).collect());
                e.rewards.push(v[8] as f32);
                e.terminated.push(v[9] != 0.0);
                e.truncated.push(v[10] != 0.0);
            }
            "end" => eps.push(cur.take().unwrap()),
            _ => {}
        }
    }
    eps
}

/// Same seeds' draws and the same actions on both sides: Gymnasium must
/// produce the same episode (Box2D 2.3 in both; differences only from
/// float rounding, which must stay tiny).
#[test]
fn trajectories_match_gymnasium_under_the_same_draws() {
    let mut cases = Vec::new();
    for seed in 0..8u64 {
        let source = match seed % 3 {
            0 => ActionSource::Heuristic,
            1 => ActionSource::Random,
            // Both engines at once, throttles in and out of bounds (clipped).
            _ => ActionSource::Actions((0..400).map(|t| vec![(t as f32 * 0.05).sin() * 1.5, (t as f32 * 0.11).cos() * 1.2]).collect()),
        };
        cases.push((seed, rust_episode(seed, source)));
    }
    let mut input = String::new();
    for (seed, (_, actions)) in &cases {
        input.push_str("episode\n");
        let units = unit_draws(*seed, 14 + 2 * (actions.len() + 1));
        for chunk in units.chunks(16) {
            input.push_str(&format!("u {}\n", chunk.iter().map(|u| format!("{u:?}")).collect::<Vec<_>>().join(" ")));
        }
        for a in actions {
            input.push_str(&format!("a {:?} {:?}\n", a[0], a[1]));
        }
    }
    let Some(out) = common::python_reference("lander_ref.py", &input) else { return };
    let reference = parse_reference(&out);
    assert_eq!(reference.len(), cases.len());
    let mut worst_obs = 0.0f32;
    let mut worst_reward = 0.0f32;
    for ((seed, (rust, _)), py) in cases.iter().zip(&reference) {
        let d = rust.reset.iter().zip(&py.reset).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
        worst_obs = worst_obs.max(d);
        for t in 0..rust.obs.len().min(py.obs.len()) {
            let d = rust.obs[t].iter().zip(&py.obs[t]).map(|(a, b)| (a - b).abs()).fold(0.0, f32::max);
            assert!(d <= 1e-5, "seed {seed} step {t}: observations differ by {d}: {:?} vs {:?}", rust.obs[t], py.obs[t]);
            worst_obs = worst_obs.max(d);
            worst_reward = worst_reward.max((rust.rewards[t] - py.rewards[t]).abs());
            assert_eq!((rust.terminated[t], rust.truncated[t]), (py.terminated[t], py.truncated[t]), "seed {seed} step {t}");
        }
        assert_eq!(rust.obs.len(), py.obs.len(), "seed {seed}: episode lengths differ");
        let ret: f32 = rust.rewards.iter().sum();
        eprintln!("seed {seed}: {} steps, return {ret:.3}", rust.obs.len());
    }
    eprintln!("max |obs diff| {worst_obs:e}, max |reward diff| {worst_reward:e}");
    assert!(worst_obs <= 1e-5, "observations differ by {worst_obs}");
    assert!(worst_reward <= 1e-3, "rewards differ by {worst_reward}");
}

/// Gymnasium's heuristic, ported (actor::policy::lander_heuristic), lands:
/// its mean return over 100 seeded episodes is at least 200.
#[test]
fn heuristic_controller_averages_at_least_200() {
    let mut env = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let mut returns = Vec::new();
    let mut landed = 0;
    for seed in 0..100 {
        let r = rollout(env.as_mut(), &RolloutRequest { seed, init_state: None, actions: ActionSource::Heuristic, max_steps: None }).unwrap();
        returns.push(r.episode_return());
        let last = r.steps.last().unwrap();
        landed += (last.info.scalar(&r.spec, "success") == Some(1.0)) as usize;
    }
    let (mean, std, _) = common::stats(&returns);
    eprintln!("heuristic on lunar-lander: mean return {mean:.2} (std {std:.2}) over 100 episodes; {landed} came to rest");
    assert!(mean >= 200.0, "mean heuristic return {mean}");
    assert!(landed >= 90, "{landed} of 100 landed");
}

/// Random-action returns and episode lengths have the same distribution
/// as Gymnasium's (action_space.sample(), numpy seeding): means agree
/// within 4 standard errors of their difference, and a two-sample
/// Kolmogorov–Smirnov test does not reject at the 0.001 level. (Spreads are
/// not compared directly: about 0.2% of random episodes hover until the
/// 1000-step limit on both sides, which makes the length's standard
/// deviation too noisy to compare at these sample sizes.)
#[test]
fn random_action_statistics_match_gymnasium() {
    let (rust_n, py_n) = (2000u64, 500);
    let mut env = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let (mut rust_ret, mut rust_len) = (Vec::new(), Vec::new());
    for seed in 0..rust_n {
        let r = rollout(env.as_mut(), &RolloutRequest { seed, init_state: None, actions: ActionSource::Random, max_steps: None }).unwrap();
        rust_ret.push(r.episode_return());
        rust_len.push(r.steps.len() as f64);
    }
    let Some(out) = common::python_run("returns.py", &["--task", "lunar-lander", "--policy", "random", "--episodes", &py_n.to_string(), "--seed", "0"])
    else {
        return;
    };
    let py: Vec<Vec<f64>> = out.lines().map(common::numbers).collect();
    assert_eq!(py.len(), py_n);
    let py_ret: Vec<f64> = py.iter().map(|v| v[0]).collect();
    let py_len: Vec<f64> = py.iter().map(|v| v[1]).collect();
    for (what, r, p) in [("return", &rust_ret, &py_ret), ("length", &rust_len, &py_len)] {
        let (rm, rs, rse) = common::stats(r);
        let (pm, ps, pse) = common::stats(p);
        let z = (rm - pm) / (rse * rse + pse * pse).sqrt();
        let (d, d_crit) = (common::ks_statistic(r, p), common::ks_critical_001(r.len(), p.len()));
        eprintln!(
            "random {what}: rust {rm:.2} ± {rse:.2} (std {rs:.2}, n {rust_n}) vs gymnasium {pm:.2} ± {pse:.2} (std {ps:.2}, n {py_n}); \
             z = {z:.2}, KS D = {d:.3} (critical {d_crit:.3})"
        );
        assert!(z.abs() < 4.0, "random-action {what} means differ by {z:.2} standard errors");
        assert!(d < d_crit, "random-action {what} distributions differ: KS D = {d}");
    }
}

/// `reset_to(seed, initial_state())` replays `reset(seed)` exactly, and a
/// different initial state changes the episode.
#[test]
fn initial_state_replays_the_episode() {
    let mut env = make_env("lunar-lander-p", &EnvOptions::default()).unwrap();
    let req = |init_state| RolloutRequest { seed: 17, init_state, actions: ActionSource::Heuristic, max_steps: None };
    let first = rollout(env.as_mut(), &req(None)).unwrap();
    let state = first.initial_state.clone().unwrap();
    assert_eq!(state.len(), env.spec().init_state_dim());
    assert_eq!(&state[12..18], &[10.0, 400.0 / 30.0, 0.0, 0.0, 0.0, 0.0], "Gymnasium's start pose");
    let again = rollout(env.as_mut(), &req(Some(state.clone()))).unwrap();
    assert_eq!(first.steps, again.steps, "same state and seed, same episode");

    let mut moved = state.clone();
    moved[12] = 6.0; // start left of the pad
    moved[14] = 0.2; // tilted
    moved[16] = -2.0; // falling
    let other = rollout(env.as_mut(), &req(Some(moved))).unwrap();
    let x0 = other.steps[0].obs[0];
    assert!((x0 - (6.0 - 10.0) / 10.0).abs() < 0.02, "x starts where it was put: {x0}");
    assert!((other.steps[0].obs[2] - 0.2).abs() < 0.02, "angle starts where it was put");
    assert_ne!(first.steps.len(), 0);

}

/// The -p variant observes exactly x, y, angle and the leg contacts of the
/// full one; the velocities are only in the privileged info.
#[test]
fn partial_variant_drops_velocities_only() {
    let mut full = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let mut part = make_env("lunar-lander-p", &EnvOptions::default()).unwrap();
    assert_eq!(part.spec().obs_dim(), 5);
    let names: Vec<_> = part.spec().obs.iter().map(|f| f.name.as_str()).collect();
    assert_eq!(names, ["x", "y", "angle", "leg1_contact", "leg2_contact"]);
    let (f, p) = (full.reset(3).unwrap(), part.reset(3).unwrap());
    let keep = |o: &[f32]| vec![o[0], o[1], o[4], o[6], o[7]];
    assert_eq!(keep(&f.obs), p.obs);
    assert_eq!(f.obs, p.info.privileged);
    for t in 0..300 {
        let a = [(t as f32 * 0.1).sin(), (t as f32 * 0.07).cos()];
        let (f, p) = (full.step(&a).unwrap(), part.step(&a).unwrap());
        assert_eq!(keep(&f.obs), p.obs);
        assert_eq!(f.obs, p.info.privileged);
        assert_eq!((f.reward, f.terminated, f.truncated), (p.reward, p.terminated, p.truncated));
        if f.done() {
            break;
        }
    }
}
