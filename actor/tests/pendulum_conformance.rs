//! Conformance of `pendulum` / `pendulum-p` with Gymnasium's Pendulum-v1:
//! trajectories from given states under given actions equal the real
//! Gymnasium env's (run from the project venv when it exists) to 1e-5,
//! and the reset distribution is Gymnasium's.

mod common;

use actor::rng::Rng;
use actor::{make_env, EnvOptions};

/// (θ0, θ̇0, actions): upright, hanging, fast, wrapped angles; torques in
/// and out of bounds (clipped), and one episode running into the 200-step
/// limit.
fn cases() -> Vec<(f64, f64, Vec<f32>)> {
    let mut rng = Rng::seed_from(99);
    let mut random = |n: usize, scale: f64| (0..n).map(|_| rng.uniform(-scale, scale) as f32).collect::<Vec<_>>();
    vec![
        (0.0, 0.0, vec![0.0; 20]),
        (std::f64::consts::PI, 0.0, random(60, 2.0)),
        (1.0, -7.5, random(60, 3.5)),
        (7.0, 3.0, vec![2.0; 40]),
        (-20.0, 8.0, vec![-5.0, 5.0, -1e6, 1e6, 0.5, -0.5]),
        (0.3, 0.2, random(210, 2.0)),
    ]
}

#[test]
fn trajectories_equal_gymnasium_from_given_states() {
    let mut rust = Vec::new();
    let mut input = String::new();
    for (theta, theta_dot, actions) in cases() {
        let mut env = make_env("pendulum", &EnvOptions::default()).unwrap();
        env.reset_to(0, &[theta, theta_dot]).unwrap();
        input.push_str(&format!("episode {theta:?} {theta_dot:?}\n"));
        let mut steps = Vec::new();
        for a in &actions {
            input.push_str(&format!("a {a:?}\n"));
            let s = env.step(&[*a]).unwrap();
            let done = s.done();
            steps.push(s);
            if done {
                break;
            }
        }
        rust.push(steps);
    }
    let Some(out) = common::python_reference("pendulum_ref.py", &input) else { return };
    let mut episodes = out.split("end").map(|e| e.lines().filter(|l| l.starts_with("step")).collect::<Vec<_>>());
    let mut worst = 0.0f64;
    for (i, steps) in rust.iter().enumerate() {
        let py = episodes.next().unwrap();
        assert_eq!(steps.len(), py.len(), "episode {i}: lengths differ (truncation at 200)");
        for (t, (s, line)) in steps.iter().zip(&py).enumerate() {
            let v = common::numbers(&line["step".len()..]);
            for (o, r) in s.obs.iter().zip(&v) {
                worst = worst.max((*o as f64 - r).abs());
            }
            worst = worst.max((s.reward as f64 - v[3]).abs());
            assert!((s.obs[0] as f64 - v[0]).abs() <= 1e-5, "episode {i} step {t}: cos {} vs {}", s.obs[0], v[0]);
            assert!((s.obs[1] as f64 - v[1]).abs() <= 1e-5, "episode {i} step {t}: sin {} vs {}", s.obs[1], v[1]);
            assert!((s.obs[2] as f64 - v[2]).abs() <= 1e-5, "episode {i} step {t}: θ̇ {} vs {}", s.obs[2], v[2]);
            assert!((s.reward as f64 - v[3]).abs() <= 1e-5 * v[3].abs().max(1.0), "episode {i} step {t}: reward {} vs {}", s.reward, v[3]);
            assert_eq!((s.terminated, s.truncated), (v[4] != 0.0, v[5] != 0.0), "episode {i} step {t}");
        }
    }
    eprintln!("max deviation from Gymnasium: {worst:e}");
}

#[test]
fn partial_variant_is_the_full_observation_without_velocity() {
    let mut full = make_env("pendulum", &EnvOptions::default()).unwrap();
    let mut part = make_env("pendulum-p", &EnvOptions::default()).unwrap();
    assert_eq!(part.spec().obs_dim(), 2);
    let (f, p) = (full.reset(5).unwrap(), part.reset(5).unwrap());
    assert_eq!(&f.obs[..2], &p.obs[..]);
    assert_eq!(f.info, p.info, "privileged state (θ, θ̇) is the same");
    for k in 0..50 {
        let a = [(k as f32 * 0.37).sin() * 2.0];
        let (f, p) = (full.step(&a).unwrap(), part.step(&a).unwrap());
        assert_eq!(&f.obs[..2], &p.obs[..]);
        assert_eq!(f.reward, p.reward);
        assert_eq!(f.info.privileged[1], f.obs[2], "θ̇ is hidden from -p but in its info");
    }
}

#[test]
fn reset_draws_theta_and_velocity_uniformly() {
    let mut env = make_env("pendulum-p", &EnvOptions::default()).unwrap();
    let n = 4000;
    let mut thetas = Vec::new();
    let mut vels = Vec::new();
    for seed in 0..n {
        env.reset(seed).unwrap();
        let s = env.initial_state().unwrap();
        thetas.push(s[0]);
        vels.push(s[1]);
    }
    let pi = std::f64::consts::PI;
    assert!(thetas.iter().all(|t| (-pi..pi).contains(t)));
    assert!(vels.iter().all(|v| (-1.0..1.0).contains(v)));
    // U(-a, a): mean 0 (se a/sqrt(3n)), E|x| = a/2.
    let (mt, _, se_t) = common::stats(&thetas);
    let (mv, _, se_v) = common::stats(&vels);
    assert!(mt.abs() < 4.0 * se_t && mv.abs() < 4.0 * se_v, "means {mt} {mv}");
    let abs_t = thetas.iter().map(|t| t.abs()).sum::<f64>() / n as f64;
    assert!((abs_t - pi / 2.0).abs() < 0.05, "E|θ| = {abs_t}");
    let wide = thetas.iter().filter(|t| t.abs() > 3.0).count();
    assert!(wide > 0, "θ reaches the ends of (-π, π)");
}

#[test]
fn heuristic_swings_up() {
    let mut env = make_env("pendulum-p", &EnvOptions::default()).unwrap();
    let mut returns = Vec::new();
    for seed in 0..50 {
        let r = actor::rollout::rollout(
            env.as_mut(),
            &actor::rollout::RolloutRequest { seed, init_state: None, actions: actor::rollout::ActionSource::Heuristic, max_steps: None },
        )
        .unwrap();
        assert_eq!(r.steps.len(), 200);
        assert!(r.steps[199].truncated && !r.steps[199].terminated);
        returns.push(r.episode_return());
        let last = &r.steps[199].info.privileged;
        assert!(last[0].abs() < 0.1 && last[1].abs() < 0.5, "seed {seed}: ends at θ={} θ̇={}", last[0], last[1]);
    }
    let (mean, _, _) = common::stats(&returns);
    eprintln!("pendulum heuristic mean return over 50 episodes: {mean:.1}");
    assert!(mean > -400.0, "{mean}");
}

/// Random-action returns have Gymnasium's distribution (its reset
/// distribution and action_space.sample(), numpy seeding): means within 4
/// standard errors of their difference, two-sample KS not rejecting at 0.001.
#[test]
fn random_action_returns_match_gymnasium() {
    let (rust_n, py_n) = (2000u64, 300usize);
    let mut env = make_env("pendulum", &EnvOptions::default()).unwrap();
    let rust: Vec<f64> = (0..rust_n)
        .map(|seed| {
            let req = actor::rollout::RolloutRequest { seed, init_state: None, actions: actor::rollout::ActionSource::Random, max_steps: None };
            actor::rollout::rollout(env.as_mut(), &req).unwrap().episode_return()
        })
        .collect();
    let Some(out) = common::python_run("returns.py", &["--task", "pendulum", "--policy", "random", "--episodes", &py_n.to_string(), "--seed", "0"])
    else {
        return;
    };
    let py: Vec<f64> = out.lines().map(|l| common::numbers(l)[0]).collect();
    assert_eq!(py.len(), py_n);
    let ((rm, rs, rse), (pm, ps, pse)) = (common::stats(&rust), common::stats(&py));
    let z = (rm - pm) / (rse * rse + pse * pse).sqrt();
    let (d, d_crit) = (common::ks_statistic(&rust, &py), common::ks_critical_001(rust.len(), py.len()));
    eprintln!(
        "pendulum random return: rust {rm:.2} ± {rse:.2} (std {rs:.2}, n {rust_n}) vs gymnasium {pm:.2} ± {pse:.2} (std {ps:.2}, n {py_n}); z = {z:.2}, KS D = {d:.3} (critical {d_crit:.3})"
    );
    assert!(z.abs() < 4.0, "means differ by {z:.2} standard errors");
    assert!(d < d_crit, "distributions differ: KS D = {d}");
}
