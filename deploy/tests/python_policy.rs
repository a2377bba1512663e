//! A policy written as `acting.safetensors` acts in PyTorch exactly as in
//! Rust: for every network kind (TD3+TCL with the MLP and with the CNN
//! encoder, the LSTM baseline, the fc frame-stack baseline), a recorded
//! rollout of two envs (one restarting its episode mid-way) is replayed by
//! `actor/py/load_policy.py`, whose actions must match to 1e-5.

use learner::acting_file::{acting_metadata, save_safetensors};
use learner::ActingNet;
use proto::config::{Algo, Config};
use proto::spec::{EnvSpec, ObsField};
use tch::{Device, Kind, Tensor};

const STEPS: usize = 12;
const ENVS: usize = 2;

fn spec(image: bool) -> EnvSpec {
    let mut s = EnvSpec::boxed("t", 5, 2);
    s.action_low = vec![-2.0, -1.0];
    s.action_high = vec![1.0, 3.0];
    if image {
        s.obs = vec![ObsField::new("pixels", 3 * 64 * 64, 0.0, 1.0)];
    }
    s
}

fn config(algo: Algo) -> Config {
    let mut c = Config::default();
    let l = &mut c.learner;
    l.algo = algo;
    (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (24, 8, 12, 6, 6);
    c
}

/// Runs `net` over a random rollout; returns the episode as the script reads it.
fn rollout(net: &ActingNet, spec: &EnvSpec) -> serde_json::Value {
    let (od, ad) = (spec.obs_dim() as i64, spec.action_dim as i64);
    let mut state = net.initial_state(ENVS as i64);
    let mut prev = Tensor::zeros([ENVS as i64, ad], (Kind::Float, Device::Cpu));
    let (mut obs_all, mut first_all, mut act_all) = (vec![], vec![], vec![]);
    for t in 0..STEPS {
        let obs = Tensor::rand([ENVS as i64, od], (Kind::Float, Device::Cpu)) * 2.0 - 0.5;
        let first = vec![t == 0, t == 0 || t == STEPS / 2];
        let (a, s) = net.act_step(&obs, &prev, &first, &state).unwrap();
        state = s;
        let rows = |x: &Tensor| -> Vec<Vec<f32>> { (0..ENVS as i64).map(|e| Vec::<f32>::try_from(x.get(e)).unwrap()).collect() };
        obs_all.push(rows(&obs));
        act_all.push(rows(&a));
        first_all.push(first);
        prev = a;
    }
    serde_json::json!({ "obs": obs_all, "first": first_all, "actions": act_all })
}

fn check(algo: Algo, image: bool) {
    check_with(algo, image, false)
}

fn check_with(algo: Algo, image: bool, deltas: bool) {
    if actor::python::venv_python().is_none() {
        eprintln!("SKIPPED: no venv at {}", actor::python::venv_dir().display());
        return;
    }
    tch::manual_seed(7);
    let mut cfg = config(algo);
    cfg.learner.memory_deltas = deltas;
    let spec = spec(image);
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    // Every weight away from its initial value (LayerNorm gains included).
    let p = Tensor::from_slice(&net.flat_params());
    let p = &p * (Tensor::rand_like(&p) + 0.5) + Tensor::randn_like(&p) * 0.05;
    net.load_flat(&Vec::<f32>::try_from(p).unwrap()).unwrap();
    let episode = rollout(&net, &spec);
    let dir = std::env::temp_dir().join(format!("tcl-pypolicy-{}-{algo}-{image}-{deltas}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (st, ep) = (dir.join("acting.safetensors"), dir.join("episode.json"));
    let meta = acting_metadata(&cfg.learner, &spec, 3, 300, net.layout_hash());
    save_safetensors(&st, &net.layout(), &net.flat_params(), &meta).unwrap();
    std::fs::write(&ep, serde_json::to_string(&episode).unwrap()).unwrap();
    let out = actor::python::run_script("load_policy.py", &["--check", st.to_str().unwrap(), ep.to_str().unwrap()]).unwrap();
    let diff: f64 = out.split("max_abs_diff=").nth(1).and_then(|s| s.trim().parse().ok()).unwrap_or_else(|| panic!("{out}"));
    assert!(diff <= 1e-5, "{algo} (image {image}): Python differs from Rust by {diff}: {out}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn tcl_with_the_mlp_encoder_acts_alike_in_python() {
    check(Algo::Td3Tcl, false);
}

#[test]
fn tcl_with_the_cnn_encoder_acts_alike_in_python() {
    check(Algo::Td3Tcl, true);
}

#[test]
fn the_lstm_baseline_acts_alike_in_python() {
    check(Algo::Td3Lstm, false);
}

#[test]
fn the_frame_stack_baseline_acts_alike_in_python() {
    check(Algo::Td3, false);
}

#[test]
fn sac_policies_act_with_their_mode_alike_in_python() {
    check(Algo::Sac, false);
    check(Algo::SacLstm, false);
    check(Algo::Ppo, false);
    check(Algo::PpoLstm, false);
}

#[test]
fn offline_policies_normalise_observations_alike_in_python() {
    check(Algo::Td3Bc, false);
    check(Algo::SacBcLstm, false);
    check(Algo::Td3BcTcl, false);
}

#[test]
fn baselines_with_the_cnn_encoder_act_alike_in_python() {
    check(Algo::Td3, true);
    check(Algo::SacLstm, true);
}

#[test]
fn memories_that_read_observation_changes_act_alike_in_python() {
    check_with(Algo::Td3Tcl, false, true);
    check_with(Algo::Td3Lstm, false, true);
}
