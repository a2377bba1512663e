//! The learner issue's memory options on a task meant to tell them apart:
//! a bit b = ±1 is shown at t = 0 of a `LEN`-step episode and the reward
//! b * a comes at its last step, further back than any window reaches.
//! Acting carries the LSTM state through the episode; training windows
//! start anywhere in it (the replay's real store and sampler), all of
//! `FRAMES` frames (equal compute). From a zero state, with or without a
//! burn-in, no window that holds the reward sees the bit, so those
//! learners stay at chance; from the stored acting state the window starts
//! from a memory that holds it. The claim is that the stored-state learner
//! then solves the task; it does on 2 of 3 seeds (see the test's doc).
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
/// `learner.tcl_weight` and `learner.lstm_forget_bias` of every learner
/// here (the test's doc says why).
const TCL_WEIGHT: f64 = 0.01;
const FORGET_BIAS: f64 = 3.0;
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
    l.tcl_weight = env_or("TCL_WEIGHT", TCL_WEIGHT);
    l.lstm_forget_bias = env_or("FORGET_BIAS", FORGET_BIAS);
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

/// A diagnostic (`PROBE=1`): how well an MLP probe reads the bit from the
/// acting state stored at steps 1, 3, 5, 8 and 11 of `net`'s episodes
/// (held-out R², 1 = exactly, 0 = not at all).
fn probe_bit(net: &ActingNet, state_len: usize, rng: &mut SplitMix64) -> Vec<(usize, f64)> {
    let envs = 2000;
    let mut store = SequenceStore::with_state(CAPACITY, Dims { obs: 2, act: 1 }, state_len);
    let acted = act_as(Some(net), envs, 0.3, 0, &mut store, rng, None);
    let mut out = Vec::new();
    for t in [1usize, 3, 5, 8, 11].into_iter().filter(|t| *t < len()) {
        // The states act_as stored: a fresh store fills slot t * envs + e.
        let slots = (t * envs..(t + 1) * envs).inspect(|&s| assert_eq!(store.obs_at(s), observe(acted.bits[s - t * envs], t)));
        let states: Vec<f32> = slots.flat_map(|s| store.state_at(s).to_vec()).collect();
        let (mut train, mut test) = (learner::latent_probe::ProbeData::new(state_len, 1), learner::latent_probe::ProbeData::new(state_len, 1));
        for e in 0..envs {
            let d = if e % 4 == 0 { &mut test } else { &mut train };
            d.push(&states[e * state_len..(e + 1) * state_len], &[acted.bits[e]]).unwrap();
        }
        let score = learner::latent_probe::fit_probe(&train, &test, &Default::default()).unwrap();
        // The bit's raw size in the state: the largest gap between the
        // mean state of b = 1 and b = -1, against the states' mean std.
        let x = Tensor::from_slice(&states).view([envs as i64, state_len as i64]);
        let b = Tensor::from_slice(&acted.bits).view([envs as i64, 1]);
        let mean_where = |m: Tensor| (&x * &m).sum_dim_intlist(0, false, Kind::Float) / m.sum(Kind::Float);
        let gap = (mean_where(b.gt(0.0)) - mean_where(b.lt(0.0))).abs().max().double_value(&[]);
        let sd = x.std_dim(0, false, false).mean(Kind::Float).double_value(&[]);
        eprintln!("  step {t}: R² {:.3}, largest mean gap {gap:.2e}, mean std {sd:.2e}", score.mean_r2());
        out.push((t, score.mean_r2()));
    }
    out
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
    let starts = replay::sample::Starts::of(&proto::plan::Plan::new(cfg.clone(), spec.clone()).unwrap());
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
            replay::sample::sample_batch(&store, &mut pick, &layout, &mut payload, starts).unwrap();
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
    if std::env::var("PROBE").is_ok() && state_len > 0 {
        // Its own stream: probing leaves the evaluation below as it is.
        let mut probe_rng = SplitMix64::new(seed, 79);
        eprintln!("{initial:?}: the bit read from the stored state after {rounds} rounds (step, R²): {:.3?}", probe_bit(&net, state_len, &mut probe_rng));
    }
    let mut eval = SequenceStore::with_state(100_000, Dims { obs: 2, act: 1 }, state_len);
    act(Some(&net), 500, 0.0, 0, &mut eval, &mut rng)
}

/// The learner issue's acceptance test of `initial_state = "stored"`, on
/// seeds 1-3 (BENCHMARKS.md, "The memory options on a task built to tell
/// them apart", has every number). It asserts that the stored-state
/// learner solves the 12-step task (return > 0.8) on at least 2 of the 3
/// seeds, and that the zero-state learners, with and without a burn-in,
/// stay at chance on all of them (no window that holds the reward sees
/// the bit). What it took:
/// - `learner.tcl_weight` 0.01: at the paper's 1, L_TCL's gradient into
///   the query q that critic and actor read swamps the critic's and the
///   stored-state learner does not learn the bit, not even on 6-step
///   episodes (which the zero-state learners solve).
/// - `learner.lstm_forget_bias` 3: from PyTorch's initialisation the
///   stored state still holds the bit at step 5 (a probe reads it with
///   R² 0.998) but only ~0.015 in size, ~0.57x a step, and the
///   stored-state learner (weight 0.01) did not pick it up in 32,000
///   updates. With the forget gate open from the start the first window
///   that holds the reward (from step 5) starts from a state in which the
///   bit is large enough to learn to read.
/// - It is seed-dependent: at 600 rounds, 2 of 3 seeds solve it at forget
///   bias 2 and at 3; a seed that fails has let the memory fade before the
///   read was learnt, and more rounds did not bring it back. The assert
///   sits at what was measured: other numerics (BLAS, CPU) may move a seed.
///
/// Run with `[ROUNDS=600] [SEEDS=1,2,3 or SEED=s] [LEN=12] [TASK=dense]
/// [SCORE_FROM=8] [ONLY=stored|burn-in|zero] [STORED_BURN_IN=0]
/// [TCL_WEIGHT=0.01] [FORGET_BIAS=3] [DQ=16] [ZERO_STATES=all|h|c]
/// [FRESH=1] [TRACE=k] [PROBE=1] cargo test --release -p deploy --test
/// memory_options -- --ignored --nocapture` (`LEN` < 8 and `TASK=dense` are
/// diagnostics and assert nothing; `TRACE=k` prints the update's losses
/// every k rounds, `PROBE=1` how well the stored state holds the bit:
/// its R² are not reproducible run to run, as the probe seeds torch's
/// global generator while the seeds train at once, one thread each).
#[test]
#[ignore = "long: 9 trainings of 9,600 updates, three at once (646 s on 2 cores beside other runs)"]
fn only_the_stored_state_learner_remembers_past_its_window_and_burn_in() {
    let rounds: usize = env_or("ROUNDS", 600);
    let start = std::time::Instant::now();
    let seeds: Vec<u64> = std::env::var("SEEDS").or_else(|_| std::env::var("SEED")).unwrap_or_else(|_| "1,2,3".into()).split(',').map(|s| s.trim().parse().expect("SEEDS: comma-separated integers")).collect();
    let only = std::env::var("ONLY").unwrap_or_default();
    let stored_burn_in = env_or("STORED_BURN_IN", 0);
    let per_seed = |seed: u64| {
        let run = |which: &str, initial, burn_in| if only.is_empty() || only == which { train(initial, burn_in, rounds, seed) } else { f64::NAN };
        let r = [run("stored", InitialState::Stored, stored_burn_in), run("burn-in", InitialState::Zero, BURN_IN), run("zero", InitialState::Zero, 0)];
        eprintln!("LEN {}, seed {seed}, return after {rounds} rounds: stored {:.3}, zero + burn-in {BURN_IN} {:.3}, zero {:.3}; {:.1} s", len(), r[0], r[1], r[2], start.elapsed().as_secs_f64());
        r
    };
    let results: Vec<[f64; 3]> = std::thread::scope(|s| {
        let handles: Vec<_> = seeds.iter().map(|&seed| s.spawn(move || per_seed(seed))).collect();
        handles.into_iter().map(|h| h.join().expect("a seed's training panicked")).collect()
    });
    // A window from a zero state relates the reward (at LEN - 1) to the bit
    // (at 0) only if both are in it and the reward's step has its next frame:
    // a shorter task is a diagnostic (every learner should solve it).
    if len() < FRAMES || dense() {
        eprintln!("LEN {}{}: a diagnostic run, nothing asserted", len(), if dense() { ", dense rewards" } else { " < FRAMES: zero-state windows reach t = 0" });
        return;
    }
    let solved = results.iter().filter(|r| r[0] > 0.8).count();
    let stored_ran = results.iter().any(|r| !r[0].is_nan());
    assert!(!stored_ran || 3 * solved >= 2 * seeds.len(), "stored state: solved on {solved} of {} seeds ({results:?})", seeds.len());
    for (seed, r) in seeds.iter().zip(&results) {
        assert!(r[1].is_nan() || r[1].abs() < 0.25, "seed {seed}, zero state + burn-in: return {}: no window with the reward sees the bit", r[1]);
        assert!(r[2].is_nan() || r[2].abs() < 0.25, "seed {seed}, zero state: return {}", r[2]);
    }
}
