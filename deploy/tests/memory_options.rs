//! The learner issue's memory options on a task meant to tell them apart:
//! a bit b = ±1 is shown at t = 0 of a `LEN`-step episode and the reward
//! b * a comes at its last step, further back than any window reaches.
//! Acting carries the LSTM state through the episode; training windows
//! start anywhere in it (the replay's real store and sampler), all of
//! `FRAMES` frames (equal compute). From a zero state, with or without a
//! burn-in, no window that holds the reward sees the bit, so those
//! learners stay at chance; from the stored acting state the window starts
//! from a memory that holds it. The claim is that the stored-state learner
//! then solves the task; today it does not (see the test's doc).
//! `TASK=dense` rewards b * a_t at every step instead (a diagnostic).
//!
//! Acting is the actors' `ActingNet` from the learner's EMA snapshot with
//! Gaussian noise; the store, the sampler and the learner are the ones a
//! run uses.

use learner::rng::SplitMix64;
use learner::{ActingNet, Batch, Learner, SnapshotSource};
use proto::config::InitialState;
use proto::rng::Rng;
use proto::spec::EnvSpec;
use proto::wire::{flags, BatchLayout, TransitionHeader};
use proto::Config;
use replay::store::{Dims, SequenceStore};
use tch::{Device, Kind, Tensor};

/// Steps of an episode (the bit at t = 0, the reward at t = LEN - 1):
/// `LEN` in the environment, else 12.
fn len() -> usize {
    env_or("LEN", 12)
}
/// The environment variable `name` parsed, else `default`.
fn env_or<T: std::str::FromStr>(name: &str, default: T) -> T {
    std::env::var(name).ok().and_then(|v| v.parse().ok()).unwrap_or(default)
}

/// Frames of every learner's window (equal compute): L1 + L2 = 4 + 4, or
/// a burn-in of 4 and L1 + L2 = 2 + 2.
const FRAMES: usize = 8;
const BURN_IN: usize = 4;
const CAPACITY: usize = 200_000;

fn spec() -> EnvSpec {
    EnvSpec { max_episode_steps: len() as u32, ..EnvSpec::boxed("memory-bit-far", 2, 1) }
}

/// `TASK=dense`: a reward b * a_t / LEN at every step, scored over the
/// steps from `SCORE_FROM` (default `FRAMES`: those no window from t = 0
/// reaches) on; else the sparse task, b * a at the last step only.
fn dense() -> bool {
    std::env::var("TASK").is_ok_and(|t| t == "dense")
}

/// The reward of action `a` at step `t < LEN` for bit `bit`, and what it
/// adds to the score (best 1, chance 0).
fn reward(bit: f32, a: f32, t: usize) -> (f32, f64) {
    let n = len();
    match (dense(), t + 1 == n) {
        (true, _) => {
            let from = env_or("SCORE_FROM", FRAMES).min(n - 1);
            (bit * a / n as f32, if t >= from { (bit * a) as f64 / (n - from) as f64 } else { 0.0 })
        }
        (false, true) => (bit * a, (bit * a) as f64),
        (false, false) => (0.0, 0.0),
    }
}

fn observe(bit: f32, t: usize) -> [f32; 2] {
    [if t == 0 { bit } else { 0.0 }, t as f32 / (len() - 1) as f32]
}

fn config(initial: InitialState, burn_in: usize) -> Config {
    let mut c = Config::default();
    c.replay.burn_in = burn_in;
    let (l1, l2) = ((FRAMES - burn_in) / 2, (FRAMES - burn_in) / 2);
    let l = &mut c.learner;
    l.algo = "td3-tcl".parse().unwrap();
    l.initial_state = initial;
    (l.threads, l.precision) = (1, proto::config::Precision::F32);
    (l.batch_size, l.l1, l.l2) = (64, l1, l2);
    (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (64, 16, 32, env_or("DQ", 16), 16);
    (l.critic_lr, l.actor_lr, l.encoder_lr) = (1e-3, 1e-3, 1e-3);
    (l.tau, l.encoder_tau, l.gamma) = (0.02, 0.02, 0.9);
    l.tcl_weight = env_or("TCL_WEIGHT", 1.0);
    c
}

/// A standard normal sample (Box-Muller).
fn gauss(rng: &mut SplitMix64) -> f32 {
    let (u, v) = (rng.open01(), rng.open01());
    (-2.0 * u.ln()).sqrt() * (std::f32::consts::TAU * v).cos()
}

/// What [`act_as`] did: each env's bit, each step's actions, the mean return.
struct Acted {
    bits: Vec<f32>,
    actions: Vec<Vec<f32>>,
    ret: f64,
}

/// Acts `envs` episodes in lockstep (the net with noise `noise`, or uniform
/// random actions) into the store, each step with the acting state it was
/// acted from; returns their mean return.
fn act(net: Option<&ActingNet>, envs: usize, noise: f32, episode: u64, store: &mut SequenceStore, rng: &mut SplitMix64) -> f64 {
    act_as(net, envs, noise, episode, store, rng, None).ret
}

/// [`act`], or (`forced`) the same episodes again with their actions, the
/// states computed by `net`.
fn act_as(net: Option<&ActingNet>, envs: usize, noise: f32, episode: u64, store: &mut SequenceStore, rng: &mut SplitMix64, forced: Option<&Acted>) -> Acted {
    let bits: Vec<f32> = match forced {
        Some(f) => f.bits.clone(),
        None => (0..envs).map(|_| if rng.next_u64() & 1 == 1 { 1.0 } else { -1.0 }).collect(),
    };
    let mut taken = Vec::new();
    let state_len = store.state_dim();
    let mut state = net.map(|n| n.initial_state(envs as i64));
    let mut prev = Tensor::zeros([envs as i64, 1], (Kind::Float, Device::Cpu));
    let mut ret = 0.0;
    let n = len();
    for t in 0..=n {
        let obs: Vec<f32> = bits.iter().flat_map(|b| observe(*b, t)).collect();
        let o = Tensor::from_slice(&obs).view([envs as i64, 2]);
        let first = vec![t == 0; envs];
        let mut states = vec![0.0; envs * state_len];
        if let (Some(n), Some(st)) = (net, &state) {
            if state_len > 0 {
                n.recurrent_states(st, &o, &first, &mut states);
            }
        }
        let actions: Vec<f32> = match (net, &state) {
            _ if t == n => vec![0.0; envs],
            (Some(n), Some(st)) => {
                let (a, next) = n.act_step(&o, &prev, &first, st).unwrap();
                state = Some(next);
                Vec::<f32>::try_from(a.view([-1])).unwrap().iter().map(|a| (a + noise * gauss(rng)).clamp(-1.0, 1.0)).collect()
            }
            _ => (0..envs).map(|_| rng.open01() * 2.0 - 1.0).collect(),
        };
        let actions = match forced {
            Some(f) => f.actions[t].clone(),
            None => actions,
        };
        taken.push(actions.clone());
        for e in 0..envs {
            let last = t + 1 == n;
            let (reward, scored) = if t < n { reward(bits[e], actions[e], t) } else { (0.0, 0.0) };
            ret += scored;
            let f = match t {
                _ if t == n => flags::FINAL_OBS,
                0 => flags::FIRST,
                _ if last => flags::TERMINATED,
                _ => 0,
            };
            let h = TransitionHeader { episode, step: t as u64, env: e as u32, flags: f, obs_dim: 2, act_dim: 1, state_dim: state_len as u32, reward, ..Default::default() };
            store.insert_with_state(&h, &obs[2 * e..2 * e + 2], &actions[e..e + 1], &states[e * state_len..(e + 1) * state_len]);
        }
        prev = Tensor::from_slice(&actions).view([envs as i64, 1]);
    }
    Acted { bits, actions: taken, ret: ret / envs as f64 }
}

/// Trains TD3+TCL with `initial` windows and `burn_in` for `rounds` rounds
/// of (16 episodes acted, 16 updates); returns the deterministic policy's
/// mean return over 500 episodes (best 1, chance 0).
fn train(initial: InitialState, burn_in: usize, rounds: usize, seed: u64) -> f64 {
    let cfg = config(initial, burn_in);
    let spec = spec();
    let mut learner = Learner::new(&cfg, &spec, Device::Cpu, seed).unwrap();
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    let state_len = learner.state_dim() as usize;
    let mut store = SequenceStore::with_state(CAPACITY, Dims { obs: 2, act: 1 }, state_len);
    let mut rng = SplitMix64::new(seed, 77);
    let mut pick = Rng::seed_stream(seed, 78);
    let layout = BatchLayout { n: cfg.learner.batch_size, t: learner.window() as usize, obs_dim: 2, act_dim: 1, state_dim: state_len };
    let mut payload = vec![0.0; layout.len()];
    net.load_flat(&learner.acting_snapshot(SnapshotSource::Ema)).unwrap();
    let fresh = std::env::var("FRESH").is_ok();
    // A diagnostic: TRACE=k prints an update's losses every k rounds.
    let trace: usize = env_or("TRACE", 0);
    let mut acted = vec![act_as(Some(&net), 128, 1.0, 0, &mut store, &mut rng, None)];
    for round in 0..rounds {
        net.load_flat(&learner.acting_snapshot(SnapshotSource::Ema)).unwrap();
        acted.push(act_as(Some(&net), 16, 0.3, round as u64 + 1, &mut store, &mut rng, None));
        if fresh && state_len > 0 {
            // A diagnostic: every stored state recomputed by the online
            // networks of now, as if acting had used them.
            let mut now = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
            now.load_flat(&learner.acting_snapshot(SnapshotSource::Online)).unwrap();
            store = SequenceStore::with_state(CAPACITY, Dims { obs: 2, act: 1 }, state_len);
            for (k, a) in acted.iter().enumerate() {
                act_as(Some(&now), a.bits.len(), 0.0, k as u64, &mut store, &mut rng, Some(a));
            }
        }
        for _ in 0..16 {
            replay::sample::sample_batch(&store, &mut pick, &layout, &mut payload).unwrap();
            // A diagnostic: ZERO_STATES=all|h|c zeroes that part of every
            // window's stored state.
            if let (Ok(which), true) = (std::env::var("ZERO_STATES"), state_len > 0) {
                let v = layout.view_mut(&mut payload).unwrap();
                let hd = state_len / 2;
                for row in v.state.chunks_mut(state_len) {
                    match which.as_str() {
                        "h" => row[..hd].fill(0.0),
                        "c" => row[hd..].fill(0.0),
                        _ => row.fill(0.0),
                    }
                }
            }
            let b = Batch::from_view(&layout, layout.view(&payload).unwrap()).unwrap();
            let s = learner.update(&b).unwrap();
            assert!(s.critic_loss.is_finite(), "{initial:?} round {round}: {s:?}");
            if trace > 0 && round % trace == 0 && s.actor_updated {
                eprintln!("{initial:?} r{round} critic {:.4} nce {:.3} acc {:.3} reg {:.4} q {:.3} y {:.3} |g| enc {:.3} crit {:.3} act {:.3}", s.critic_loss, s.info_nce, s.info_nce_accuracy, s.regularizer, s.q1_mean, s.target_mean, s.grad_norm_encoder, s.grad_norm_critic, s.grad_norm_actor);
            }
        }
    }
    net.load_flat(&learner.acting_snapshot(SnapshotSource::Ema)).unwrap();
    let mut eval = SequenceStore::with_state(100_000, Dims { obs: 2, act: 1 }, state_len);
    act(Some(&net), 500, 0.0, 0, &mut eval, &mut rng)
}

/// The learner issue's acceptance test of `initial_state = "stored"`. It
/// fails today (BENCHMARKS.md, "The memory options on a task built to tell
/// them apart", has every number):
/// - `LEN=6` (a zero-state window from t = 0 holds bit and reward): the
///   zero-state learners solve it (1.000, seeds 1-3), the stored-state one
///   does not (-0.05 to 0.01), unless a burn-in of 4 comes before its
///   4 + 4 frames (`STORED_BURN_IN=4`: 1.000, seeds 1 and 2).
/// - What stops it is the balance of the gradients into the query q that
///   critic and actor read: L_TCL's swamps the critic's. With
///   `learner.tcl_weight` at 0.01 (`TCL_WEIGHT=0.01`) the stored-state
///   learner solves the 6-step task and the dense one (`TASK=dense`,
///   16 steps, scored from step 8 on) at 1.000 and 0.999.
/// - At the default 12 steps no learner leaves chance in 150 rounds, at
///   weight 1 or 0.01, with or without a burn-in: no window holds both the step
///   that writes the bit and the reward that needs it, so the write is
///   learnt only through a chain of bootstrapped values, which 2,400
///   updates do not build here.
///
/// Run with `[ROUNDS=150] [LEN=12] [TASK=dense] [SCORE_FROM=8] [SEED=1]
/// [ONLY=stored|burn-in|zero] [STORED_BURN_IN=0] [TCL_WEIGHT=1] [DQ=16]
/// [ZERO_STATES=all|h|c] [FRESH=1] [TRACE=k] cargo test --release -p deploy
/// --test memory_options -- --ignored --nocapture` (`LEN` < 8 and
/// `TASK=dense` are diagnostics and assert nothing; `TRACE=k` prints the
/// update's losses every k rounds).
#[test]
#[ignore = "fails today: the stored-state learner does not learn the memory task (see its doc)"]
fn only_the_stored_state_learner_remembers_past_its_window_and_burn_in() {
    let rounds: usize = env_or("ROUNDS", 150);
    let start = std::time::Instant::now();
    let seed: u64 = env_or("SEED", 1);
    let only = std::env::var("ONLY").unwrap_or_default();
    let run = |which: &str, initial, burn_in| if only.is_empty() || only == which { train(initial, burn_in, rounds, seed) } else { f64::NAN };
    let stored_burn_in = env_or("STORED_BURN_IN", 0);
    let stored = run("stored", InitialState::Stored, stored_burn_in);
    let burn_in = run("burn-in", InitialState::Zero, BURN_IN);
    let zero = run("zero", InitialState::Zero, 0);
    eprintln!("LEN {}, return after {rounds} rounds: stored {stored:.3}, zero + burn-in {BURN_IN} {burn_in:.3}, zero {zero:.3}; {:.1} s", len(), start.elapsed().as_secs_f64());
    // A window from a zero state relates the reward (at LEN - 1) to the bit
    // (at 0) only if both are in it and the reward's step has its next frame:
    // a shorter task is a diagnostic (every learner should solve it).
    if len() < FRAMES || dense() {
        eprintln!("LEN {}{}: a diagnostic run, nothing asserted", len(), if dense() { ", dense rewards" } else { " < FRAMES: zero-state windows reach t = 0" });
        return;
    }
    assert!(stored > 0.8, "stored state: return {stored}");
    assert!(burn_in.abs() < 0.25, "zero state + burn-in: return {burn_in}: no window with the reward sees the bit");
    assert!(zero.abs() < 0.25, "zero state: return {zero}");
}

