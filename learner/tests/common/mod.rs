//! Helpers shared by the learner's integration tests.
#![allow(dead_code)]

use learner::bench::synthetic_batch;
use learner::{Batch, Learner};
use proto::spec::EnvSpec;
use proto::Config;
use std::collections::HashMap;
use tch::{Device, Tensor};

/// Observation and action sizes of the tests' box env.
pub const OBS: usize = 3;
pub const ACT: usize = 2;

/// A learner for `c` on the tests' box env.
pub fn learner_with(c: &Config, seed: u64) -> Learner {
    Learner::new(c, &EnvSpec::boxed("t", OBS, ACT), Device::Cpu, seed).unwrap()
}

/// 6 synthetic windows of `l`'s length, episodes of 4 steps (so episode
/// starts fall inside windows).
pub fn batch(l: &Learner, seed: u64) -> Batch {
    synthetic_batch(6, l.window(), OBS as i64, ACT as i64, 4, seed)
}

/// Names of the tensors that differ between two parameter maps, sorted.
pub fn changed(before: &HashMap<String, Tensor>, after: &HashMap<String, Tensor>) -> Vec<String> {
    let mut v: Vec<String> = before.iter().filter(|(k, t)| !t.equal(&after[*k])).map(|(k, _)| k.clone()).collect();
    v.sort();
    v
}

/// A deep copy of every state tensor (online, targets, optimiser).
pub fn state(l: &Learner) -> Vec<(String, Tensor)> {
    l.state_tensors().into_iter().map(|(n, t)| (n, t.copy())).collect()
}

/// Same names, bit-identical tensors.
pub fn assert_bit_equal(a: &[(String, Tensor)], b: &[(String, Tensor)]) {
    assert_eq!(a.len(), b.len());
    for ((na, ta), (nb, tb)) in a.iter().zip(b) {
        assert_eq!(na, nb);
        assert!(ta.equal(tb), "{na} differs");
    }
}

/// A config with tiny networks and large learning rates, so one update
/// visibly changes every parameter it touches.
pub fn tiny_config(algo: &str, batch: usize, l1: usize, l2: usize) -> Config {
    let mut c = Config::default();
    let l = &mut c.learner;
    l.algo = algo.parse().unwrap();
    l.threads = 1;
    // Tiny products gain nothing from bf16 (tests of bf16 set it).
    l.precision = proto::config::Precision::F32;
    l.batch_size = batch;
    l.l1 = l1;
    l.l2 = l2;
    l.hidden = 16;
    l.z_dim = 5;
    l.lstm_hidden = 7;
    l.d_q = 4;
    l.d_k = 6;
    l.tau = 0.1;
    l.encoder_tau = 0.3;
    l.critic_lr = 1e-2;
    l.actor_lr = 2e-2;
    l.encoder_lr = 5e-3;
    c
}
