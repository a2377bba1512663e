//! `learner.initial_state = "stored"`: a window that starts mid-episode
//! starts from the state the acting policy had there, so the learner's
//! memory is the memory acting had. Acting (the actors' `ActingNet`),
//! storage (the replay's store and sampler) and training (the learner)
//! are the real ones; observations are random, so the state matters.

use learner::{ActingNet, Batch, Learner, SnapshotSource};
use proto::config::InitialState;
use proto::spec::EnvSpec;
use proto::wire::{flags, BatchLayout, TransitionHeader};
use proto::Config;
use replay::store::{Dims, SequenceStore};
use tch::{Device, Kind, Tensor};

const OBS: usize = 3;
const ACT: usize = 2;
const EPISODE: u64 = 30;

fn config(algo: &str, initial: InitialState, deltas: bool) -> Config {
    let mut c = Config::default();
    c.learner.memory_deltas = deltas;
    c.replay.burn_in = 0;
    let l = &mut c.learner;
    l.algo = algo.parse().unwrap();
    (l.threads, l.precision) = (1, proto::config::Precision::F32);
    (l.batch_size, l.l1, l.l2) = (2, 4, 4);
    (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (16, 5, 7, 4, 6);
    l.initial_state = initial;
    c
}

/// One episode acted by `net` (deterministic) from random observations:
/// the store gets every step with the state the policy acted from, and the
/// actions taken come back.
fn act_episode(net: &ActingNet, store: &mut SequenceStore) -> Vec<Vec<f32>> {
    let mut state = net.initial_state(1);
    let mut prev = Tensor::zeros([1, ACT as i64], (Kind::Float, Device::Cpu));
    let mut actions = Vec::new();
    let mut first = true;
    for t in 0..=EPISODE {
        let obs = Tensor::randn([1, OBS as i64], (Kind::Float, Device::Cpu));
        let o = Vec::<f32>::try_from(obs.view([-1])).unwrap();
        let mut s = vec![0.0; net.recurrent_state_len()];
        net.recurrent_states(&state, &obs, &[first], &mut s);
        let mut f = if t == EPISODE { flags::FINAL_OBS } else if first { flags::FIRST } else { 0 };
        if t + 1 == EPISODE {
            f |= flags::TRUNCATED;
        }
        let h = TransitionHeader { episode: 0, step: t, flags: f, obs_dim: OBS as u32, act_dim: ACT as u32, state_dim: s.len() as u32, ..Default::default() };
        let (a, next) = net.act_step(&obs, &prev, &[first], &state).unwrap();
        let av = Vec::<f32>::try_from(a.view([-1])).unwrap();
        store.insert_with_state(&h, &o, &av, &s);
        actions.push(av);
        (state, prev, first) = (next, a, false);
    }
    actions
}

/// The policy's actions over the window that starts at `start`, as the
/// learner computes them from a sampled batch.
fn learner_actions(l: &Learner, store: &SequenceStore, start: usize) -> Tensor {
    let layout = BatchLayout { n: 1, t: l.window() as usize, obs_dim: OBS, act_dim: ACT, state_dim: l.state_dim() as usize };
    let mut out = vec![0.0; layout.len()];
    replay::sample::write_window(store, start, 0, &layout, &mut out);
    let b = Batch::from_view(&layout, layout.view(&out).unwrap()).unwrap();
    l.window_actions(&b, SnapshotSource::Online).unwrap().get(0)
}

/// With `learner.memory_deltas` the stored state also holds the last
/// observation (d_t of a window's first frame is the change acting saw).
#[test]
fn a_window_from_the_stored_state_sees_the_memory_acting_had() {
    for (algo, deltas) in [("td3-tcl", false), ("td3-lstm", false), ("sac-lstm", false), ("td3-tcl", true), ("td3-lstm", true)] {
        let tag = format!("{algo}{}", if deltas { " (memory_deltas)" } else { "" });
        let spec = EnvSpec::boxed("t", OBS, ACT);
        let stored = Learner::new(&config(algo, InitialState::Stored, deltas), &spec, Device::Cpu, 3).unwrap();
        // The same weights, windows from zero.
        let zero = Learner::new(&config(algo, InitialState::Zero, deltas), &spec, Device::Cpu, 3).unwrap();
        let mut net = ActingNet::new(&config(algo, InitialState::Stored, deltas).learner, &spec, Device::Cpu).unwrap();
        net.load_flat(&stored.acting_snapshot(SnapshotSource::Online)).unwrap();
        let state_len = 2 * 7 + if deltas { OBS } else { 0 };
        assert_eq!((net.recurrent_state_len(), stored.state_dim() as usize), (state_len, state_len), "{tag}: (h, c) and, with deltas, o_{{t-1}}");
        tch::manual_seed(9);
        let mut store = SequenceStore::with_state(100, Dims { obs: OBS, act: ACT }, state_len);
        let acted = act_episode(&net, &mut store);
        let window = stored.window() as usize;
        for start in [0usize, 11, 20] {
            let want = Tensor::from_slice(&acted[start..start + window].concat()).view([window as i64, ACT as i64]);
            let got = learner_actions(&stored, &store, start);
            let d = (&got - &want).abs().max().double_value(&[]);
            assert!(d < 1e-5, "{tag}, window at step {start}: the learner's actions differ from acting's by {d}");
            let stateless = store.clone().into_state_dim(0);
            let zero_actions = learner_actions(&zero, &stateless, start);
            let cold = (&zero_actions - &want).abs().max().double_value(&[]);
            // A state the replay could not use is stored as zeros: a fresh
            // state in every part, the first change included.
            let zeroed = store.clone().into_state_dim(0).into_state_dim(state_len);
            let fresh = (learner_actions(&stored, &zeroed, start) - &zero_actions).abs().max().double_value(&[]);
            assert!(fresh < 1e-6, "{tag}, window at step {start}: a zeroed stored state differs from a zero start by {fresh}");
            if start == 0 {
                assert!(cold < 1e-5, "{tag}: at an episode start both agree ({cold})");
            } else {
                assert!(cold > 1e-4, "{tag}, window at step {start}: a zero start should not reproduce acting ({cold})");
            }
        }
    }
}

#[test]
fn stored_state_is_refused_where_there_is_none_and_a_bad_state_is_rejected() {
    let mut c = config("td3", InitialState::Stored, false);
    let e = c.validate().unwrap_err().to_string();
    assert!(e.contains("learner.initial_state") && e.contains("frame stack"), "{e}");
    c.learner.algo = "ppo-lstm".parse().unwrap();
    assert!(c.validate().is_err());
    // A batch whose state is not finite is refused before anything changes.
    let spec = EnvSpec::boxed("t", OBS, ACT);
    let mut l = Learner::new(&config("td3-tcl", InitialState::Stored, false), &spec, Device::Cpu, 3).unwrap();
    let mut b = learner::bench::synthetic_batch(2, l.window(), OBS as i64, ACT as i64, 40, 1);
    b.state = Tensor::zeros([2, 14], (Kind::Float, Device::Cpu));
    let _ = b.state.get(1).get(3).fill_(f32::NAN as f64);
    let e = l.update(&b).unwrap_err().to_string();
    assert!(e.contains("state") && e.contains("not finite"), "{e}");
    b.state = Tensor::zeros([2, 5], (Kind::Float, Device::Cpu));
    let e = l.update(&b).unwrap_err().to_string();
    assert!(e.contains("state") && e.contains("[2, 14]"), "{e}");
    b.state = Tensor::zeros([2, 14], (Kind::Float, Device::Cpu));
    assert!(l.update(&b).unwrap().critic_loss.is_finite());
}
