//! A short learning test on a tiny memory POMDP: the bit that decides the
//! reward is visible only at t = 0, and the reward comes at the last step.
//! TD3+TCL (an LSTM query) solves it; TD3 with a frame stack of 3 cannot see
//! t = 0 from the last step and stays at chance. The same holds for SAC:
//! sac-lstm solves it, sac (fc) cannot.
//!
//! Env: episodes of `LEN` steps. o_t = [b if t = 0 else 0, t / (LEN - 1)]
//! with b = ±1 drawn per episode; a_t in [-1, 1]; reward 0 except
//! r = b * a at the last step, which terminates. Best return 1, any policy
//! without memory of t = 0 gets 0 in expectation.
//!
//! The loop is the system's in miniature: an `ActingNet` with exploration
//! noise collects whole episodes from the learner's EMA snapshot, a simple
//! sequence buffer serves windows that start at an episode start (T = LEN
//! steps + the final-observation frame + padding), the learner updates.

use learner::rng::SplitMix64;
use learner::{ActingNet, Batch, Learner, SnapshotSource};
use proto::wire::{BatchLayout, BatchView};
use proto::spec::{EnvSpec, ObsField};
use proto::Config;
use tch::{Device, Tensor};

const LEN: usize = 6;
const WINDOW: usize = 8;

fn spec() -> EnvSpec {
    EnvSpec {
        name: "memory-bit".into(),
        obs: vec![ObsField::scalar("bit", -1.0, 1.0), ObsField::scalar("time", 0.0, 1.2)],
        action_dim: 1,
        action_low: vec![-1.0],
        action_high: vec![1.0],
        max_episode_steps: LEN as u32,
        control_period_s: 1.0,
        info: vec![],
        privileged: vec![],
        init_state: vec![],
    }
}

fn observe(bit: f32, t: usize) -> [f32; 2] {
    [if t == 0 { bit } else { 0.0 }, t as f32 / (LEN - 1) as f32]
}

/// A standard normal sample (Box-Muller).
fn gauss(rng: &mut SplitMix64) -> f32 {
    let (u, v) = (rng.open01(), rng.open01());
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

/// One stored episode: LEN steps + the final observation.
struct Episode {
    obs: Vec<[f32; 2]>,
    actions: Vec<f32>,
    rewards: Vec<f32>,
    /// The behaviour log pi(a|o) of sampled actions (0 otherwise).
    log_probs: Vec<f32>,
}

/// Runs `envs` episodes in lockstep with the acting net (or uniform random
/// actions), Gaussian exploration noise of std `noise` (a SAC net samples
/// from its policy instead when `noise > 0`). Returns the episodes
/// and their mean return.
fn collect(net: Option<&ActingNet>, envs: usize, noise: f32, rng: &mut SplitMix64) -> (Vec<Episode>, f64) {
    let bits: Vec<f32> = (0..envs).map(|_| if rng.next_u64() & 1 == 1 { 1.0 } else { -1.0 }).collect();
    let mut eps: Vec<Episode> = (0..envs).map(|_| Episode { obs: vec![], actions: vec![], rewards: vec![], log_probs: vec![] }).collect();
    let mut state = net.map(|n| n.initial_state(envs as i64));
    let mut prev = vec![0f32; envs];
    for t in 0..LEN {
        let obs: Vec<[f32; 2]> = bits.iter().map(|b| observe(*b, t)).collect();
        let mut log_probs = vec![0f32; envs];
        let actions: Vec<f32> = match (net, &state) {
            (Some(n), Some(st)) => {
                let o = Tensor::from_slice(&obs.concat()).view([envs as i64, 2]);
                let p = Tensor::from_slice(&prev).view([envs as i64, 1]);
                let first = vec![t == 0; envs];
                if n.stochastic() && noise > 0.0 {
                    // SAC explores by sampling its own distribution.
                    let z: Vec<f32> = (0..envs).map(|_| gauss(rng)).collect();
                    let z = Tensor::from_slice(&z).view([envs as i64, 1]);
                    let (a, lp, next) = n.act_step_sampled(&o, &p, &first, st, &z).unwrap();
                    state = Some(next);
                    log_probs = Vec::<f32>::try_from(lp).unwrap();
                    Vec::<f32>::try_from(a.view([-1])).unwrap()
                } else {
                    let (a, next) = n.act_step(&o, &p, &first, st).unwrap();
                    state = Some(next);
                    let a = Vec::<f32>::try_from(a.view([-1])).unwrap();
                    a.iter().map(|a| (a + noise * gauss(rng)).clamp(-1.0, 1.0)).collect()
                }
            }
            _ => (0..envs).map(|_| rng.open01() * 2.0 - 1.0).collect(),
        };
        for e in 0..envs {
            let r = if t == LEN - 1 { bits[e] * actions[e] } else { 0.0 };
            eps[e].obs.push(obs[e]);
            eps[e].actions.push(actions[e]);
            eps[e].rewards.push(r);
            eps[e].log_probs.push(log_probs[e]);
        }
        prev = actions;
    }
    for (e, ep) in eps.iter_mut().enumerate() {
        ep.obs.push(observe(bits[e], LEN));
    }
    let ret = eps.iter().map(|e| e.rewards.iter().sum::<f32>() as f64).sum::<f64>() / envs as f64;
    (eps, ret)
}

/// Mean return of the deterministic policy over `episodes` episodes.
fn evaluate(net: &ActingNet, episodes: usize, rng: &mut SplitMix64) -> f64 {
    collect(Some(net), episodes, 0.0, rng).1
}

/// A batch of `n` windows, each a whole episode from its start: frames
/// 0..LEN are the steps, frame LEN the final observation (mask 0), the rest
/// padding (mask 0).
fn sample(buffer: &[Episode], n: usize, rng: &mut SplitMix64) -> Batch {
    let picks: Vec<&Episode> = (0..n).map(|_| &buffer[(rng.next_u64() % buffer.len() as u64) as usize]).collect();
    windows(&picks)
}

/// The windows of `episodes`, in order.
fn windows(episodes: &[&Episode]) -> Batch {
    let n = episodes.len();
    let (mut obs, mut act, mut prev, mut rew, mut logp) = (vec![], vec![], vec![], vec![], vec![]);
    let (mut term, mut trunc, mut mask, mut first) = (vec![], vec![], vec![], vec![]);
    for ep in episodes {
        for j in 0..WINDOW {
            let step = j < LEN;
            obs.extend_from_slice(&if j <= LEN { ep.obs[j] } else { [0.0, 0.0] });
            act.push(if step { ep.actions[j] } else { 0.0 });
            prev.push(if (1..=LEN).contains(&j) { ep.actions[j - 1] } else { 0.0 });
            rew.push(if step { ep.rewards[j] } else { 0.0 });
            logp.push(if step { ep.log_probs[j] } else { 0.0 });
            term.push(if j == LEN - 1 { 1.0 } else { 0.0 });
            trunc.push(0.0);
            mask.push(if step { 1.0 } else { 0.0 });
            first.push(if j == 0 { 1.0 } else { 0.0 });
        }
    }
    let s = BatchView {
        obs: &obs,
        action: &act,
        prev_action: &prev,
        reward: &rew,
        log_prob: &logp,
        terminated: &term,
        truncated: &trunc,
        mask: &mask,
        first: &first,
        state: &[],
    };
    Batch::from_view(&BatchLayout { n, t: WINDOW, obs_dim: 2, act_dim: 1, state_dim: 0 }, s).unwrap()
}

fn config(algo: &str) -> Config {
    let mut c = Config::default();
    c.replay.burn_in = 0;
    let l = &mut c.learner;
    l.algo = algo.parse().unwrap();
    l.threads = 1;
    l.precision = proto::config::Precision::F32;
    l.batch_size = 64;
    l.l1 = 4;
    l.l2 = 4;
    l.hidden = 64;
    l.z_dim = 16;
    l.lstm_hidden = 32;
    l.d_q = 16;
    l.d_k = 16;
    l.critic_lr = 1e-3;
    l.actor_lr = 1e-3;
    l.encoder_lr = 1e-3;
    l.tau = 0.02;
    l.encoder_tau = 0.02;
    l.gamma = 0.9;
    if l.algo.stochastic() {
        // SAC steps its actor (and temperature) with every critic step.
        l.policy_delay = 1;
    }
    if l.algo.on_policy() {
        // Episodes are short and the reward sparse: no discount cut, and
        // minibatches of 16 episodes.
        (l.gamma, l.gae_lambda, l.ppo_minibatches, l.ppo_epochs) = (1.0, 0.95, 4, 10);
        l.critic_lr = 3e-3;
    }
    c
}

/// Trains an on-policy `algo` for `rounds` rounds of (64 fresh episodes of
/// its newest policy, one update on exactly those) and returns the final
/// evaluation return.
fn train_on_policy(algo: &str, rounds: usize, seed: u64) -> f64 {
    let cfg = config(algo);
    let spec = spec();
    let mut learner = Learner::new(&cfg, &spec, Device::Cpu, seed).unwrap();
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    let mut rng = SplitMix64::new(seed, 77);
    for round in 0..rounds {
        net.load_flat(&learner.acting_snapshot(SnapshotSource::Online)).unwrap();
        let fresh = collect(Some(&net), cfg.learner.batch_size, 1.0, &mut rng).0;
        let s = learner.update(&windows(&fresh.iter().collect::<Vec<_>>())).unwrap();
        assert!(s.critic_loss.is_finite() && s.actor_loss.is_finite(), "{algo} round {round}: {s:?}");
    }
    net.load_flat(&learner.acting_snapshot(SnapshotSource::Online)).unwrap();
    evaluate(&net, 1000, &mut rng)
}

/// Trains `algo` online for `rounds` rounds of (16 episodes, 16 updates) and
/// returns the final evaluation return.
fn train(algo: &str, rounds: usize, seed: u64) -> f64 {
    let cfg = config(algo);
    let spec = spec();
    let mut learner = Learner::new(&cfg, &spec, Device::Cpu, seed).unwrap();
    assert_eq!(learner.window(), WINDOW as i64);
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    let mut rng = SplitMix64::new(seed, 77);
    let mut buffer = collect(None, 128, 0.0, &mut rng).0;
    for round in 0..rounds {
        net.load_flat(&learner.acting_snapshot(SnapshotSource::Ema)).unwrap();
        buffer.extend(collect(Some(&net), 16, 0.3, &mut rng).0);
        for _ in 0..16 {
            let b = sample(&buffer, cfg.learner.batch_size, &mut rng);
            let s = learner.update(&b).unwrap();
            assert!(s.critic_loss.is_finite(), "{algo} round {round}: {s:?}");
        }
    }
    net.load_flat(&learner.acting_snapshot(SnapshotSource::Ema)).unwrap();
    evaluate(&net, 1000, &mut rng)
}

#[test]
fn td3_tcl_solves_the_memory_task_and_td3_with_a_frame_stack_cannot() {
    let start = std::time::Instant::now();
    let tcl = train("td3-tcl", 100, 1);
    let fc = train("td3", 100, 1);
    // The recurrent baseline has memory too (a check of its implementation).
    // Its actor learns only through the critics' dQ/da, which says nothing
    // of the bit until the critics' own encoder and LSTM remember it; with
    // TCL's encoder shape in front of each LSTM that is seed-sensitive
    // here (seeds 2 and 3 reach 1.0; 1 and 4 stay at chance after 200
    // rounds), so the claim is 2 of 3 seeds.
    let lstm: Vec<f64> = (1..=3).map(|seed| train("td3-lstm", 100, seed)).collect();
    eprintln!("return: td3-tcl {tcl:.3}, td3-lstm {lstm:.3?}, td3 (fc) {fc:.3}; {:.1} s", start.elapsed().as_secs_f64());
    assert!(tcl > 0.8, "td3-tcl return {tcl}");
    assert!(lstm.iter().filter(|r| **r > 0.8).count() >= 2, "td3-lstm returns {lstm:?}");
    assert!(fc.abs() < 0.25, "td3 (fc) return {fc}: it cannot see the bit");
}

#[test]
fn sac_lstm_solves_the_memory_task_and_sac_with_a_frame_stack_cannot() {
    let start = std::time::Instant::now();
    let lstm = train("sac-lstm", 100, 1);
    let fc = train("sac", 100, 1);
    eprintln!("return: sac-lstm {lstm:.3}, sac (fc) {fc:.3}; {:.1} s", start.elapsed().as_secs_f64());
    // SAC's optimum is soft: the entropy term keeps tanh(mean) off the
    // boundary (the mode reaches ~0.86 of the best return 1 on seeds 1-4).
    assert!(lstm > 0.8, "sac-lstm return {lstm}");
    assert!(fc.abs() < 0.25, "sac (fc) return {fc}: it cannot see the bit");
}

#[test]
fn ppo_lstm_solves_the_memory_task_and_ppo_with_a_frame_stack_cannot() {
    let start = std::time::Instant::now();
    let lstm = train_on_policy("ppo-lstm", 150, 1);
    let fc = train_on_policy("ppo", 150, 1);
    eprintln!("return: ppo-lstm {lstm:.3}, ppo (fc) {fc:.3}; {:.1} s", start.elapsed().as_secs_f64());
    assert!(lstm > 0.8, "ppo-lstm return {lstm}");
    assert!(fc.abs() < 0.25, "ppo (fc) return {fc}: it cannot see the bit");
}

