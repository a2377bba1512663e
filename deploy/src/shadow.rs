//! The probe's second control (Fig. 6): the memory of a network of the same
//! shape at its initialisation, reading the trajectory the trained policy
//! acts. It tells how much of the hidden state an LSTM holds merely by
//! integrating its inputs, before any training.

use crate::policy::TorchPolicy;
use actor::acting::Policy;
use anyhow::{ensure, Result};
use proto::spec::EnvSpec;
use proto::Config;

/// Entries of an acting snapshot that are statistics fitted from data, not
/// trained weights: the offline algorithms' observation normalisation and
/// the scale of the memory's observation changes (`learner.memory_deltas`).
fn is_statistic(name: &str) -> bool {
    name.contains("obs_norm.") || name.contains("delta_norm.")
}

/// The learner's initial acting networks for `seed`, with the statistics of
/// `trained` (the trained policy's snapshot), so that both memories read
/// the same inputs.
pub fn untrained(cfg: &Config, spec: &EnvSpec, seed: u64, trained: &[f32]) -> Result<TorchPolicy> {
    let l = learner::Learner::new(cfg, spec, tch::Device::Cpu, seed)?;
    let mut init = l.acting_snapshot(learner::SnapshotSource::Online);
    ensure!(trained.len() == init.len(), "the trained snapshot holds {} floats, the run's networks {}", trained.len(), init.len());
    let mut at = 0;
    for (name, shape) in l.acting_layout() {
        let n = shape.iter().product::<i64>() as usize;
        if is_statistic(&name) {
            init[at..at + n].copy_from_slice(&trained[at..at + n]);
        }
        at += n;
    }
    let mut p = TorchPolicy::new(cfg, spec, 1)?;
    p.load_flat(&init);
    Ok(p)
}

/// The trained policy acting; beside it, `untrained` ([`untrained`])
/// stepped on the same observations and previous actions.
/// [`Policy::memory`] is the trained memory followed by the untrained one.
pub struct Shadowed<'a> {
    trained: &'a mut TorchPolicy,
    untrained: &'a mut TorchPolicy,
    scratch: Vec<f32>,
}

impl<'a> Shadowed<'a> {
    pub fn new(trained: &'a mut TorchPolicy, untrained: &'a mut TorchPolicy, spec: &EnvSpec) -> Shadowed<'a> {
        Shadowed { trained, untrained, scratch: vec![0.0; spec.action_dim] }
    }
}

impl Policy for Shadowed<'_> {
    fn param_len(&self) -> usize {
        self.trained.param_len()
    }
    fn layout_hash(&self) -> u64 {
        self.trained.layout_hash()
    }
    fn load_flat(&mut self, params: &[f32]) {
        self.trained.load_flat(params)
    }
    fn reset(&mut self, e: usize) {
        self.trained.reset(e);
        self.untrained.reset(e);
    }
    fn act(&mut self, obs: &[f32], prev_action: &[f32], out: &mut [f32]) {
        self.trained.act(obs, prev_action, out);
        self.untrained.act(obs, prev_action, &mut self.scratch);
    }
    fn samples(&self) -> bool {
        self.trained.samples()
    }
    fn act_sampled(&mut self, obs: &[f32], prev_action: &[f32], std_normal: &[f32], out: &mut [f32], log_prob: &mut [f32]) {
        self.trained.act_sampled(obs, prev_action, std_normal, out, log_prob);
        self.untrained.act(obs, prev_action, &mut self.scratch);
    }
    fn memory(&self) -> Option<Vec<f32>> {
        let mut m = self.trained.memory()?;
        m.extend(self.untrained.memory()?);
        Some(m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn memory_task() -> (Config, EnvSpec) {
        let mut cfg = Config::default();
        (cfg.learner.hidden, cfg.learner.z_dim, cfg.learner.lstm_hidden, cfg.learner.d_q, cfg.learner.d_k) = (16, 8, 8, 8, 8);
        (cfg, EnvSpec::boxed("shadow", 3, 2))
    }

    /// A policy loaded with `seed`'s initial networks.
    fn initial(cfg: &Config, spec: &EnvSpec, seed: u64) -> TorchPolicy {
        let mut p = TorchPolicy::new(cfg, spec, 1).unwrap();
        p.load_flat(&learner::Learner::new(cfg, spec, tch::Device::Cpu, seed).unwrap().acting_snapshot(learner::SnapshotSource::Online));
        p
    }

    #[test]
    fn the_shadow_acts_as_the_trained_policy_and_remembers_as_the_initial_one() {
        let (cfg, spec) = memory_task();
        // "Trained": another seed's networks, so the two memories differ.
        let mut trained = initial(&cfg, &spec, 7);
        let mut alone = initial(&cfg, &spec, 7);
        let mut untrained = initial(&cfg, &spec, 0);
        let mut shadow = self::untrained(&cfg, &spec, 0, &learner::Learner::new(&cfg, &spec, tch::Device::Cpu, 7).unwrap().acting_snapshot(learner::SnapshotSource::Online)).unwrap();
        let mut shadowed = Shadowed::new(&mut trained, &mut shadow, &spec);
        let (mut prev, mut a, mut b, mut c) = (vec![0.0; 2], vec![0.0; 2], vec![0.0; 2], vec![0.0; 2]);
        for t in 0..6 {
            if t == 3 {
                // An episode boundary resets both memories.
                shadowed.reset(0);
                alone.reset(0);
                untrained.reset(0);
            }
            let obs = [t as f32 * 0.3, 1.0 - t as f32 * 0.2, 0.5];
            shadowed.act(&obs, &prev, &mut a);
            alone.act(&obs, &prev, &mut b);
            untrained.act(&obs, &prev, &mut c);
            assert_eq!(a, b, "step {t}: the shadow changed the actions");
            let m = shadowed.memory().unwrap();
            let (want_trained, want_untrained) = (alone.memory().unwrap(), untrained.memory().unwrap());
            assert_eq!(m.len(), 2 * cfg.learner.lstm_hidden);
            assert_eq!(&m[..cfg.learner.lstm_hidden], &want_trained[..], "step {t}");
            assert_eq!(&m[cfg.learner.lstm_hidden..], &want_untrained[..], "step {t}");
            assert_ne!(want_trained, want_untrained, "step {t}: the two networks should differ");
            // The untrained memory reads the trained policy's actions.
            prev.copy_from_slice(&a);
        }
    }

    #[test]
    fn the_untrained_control_keeps_the_trained_statistics_and_nothing_else() {
        let (mut cfg, spec) = memory_task();
        cfg.learner.memory_deltas = true;
        let l = learner::Learner::new(&cfg, &spec, tch::Device::Cpu, 0).unwrap();
        let init = l.acting_snapshot(learner::SnapshotSource::Online);
        // "Trained": every entry moved, the statistics among them.
        let trained: Vec<f32> = init.iter().map(|v| v + 0.5).collect();
        // What the control must hold: init, with the statistics of trained.
        let (mut want, mut at, mut statistics) = (init.clone(), 0, Vec::new());
        for (name, shape) in l.acting_layout() {
            let n = shape.iter().product::<i64>() as usize;
            if is_statistic(&name) {
                want[at..at + n].copy_from_slice(&trained[at..at + n]);
                statistics.push(name);
            }
            at += n;
        }
        assert!(statistics.iter().any(|n| n.contains("delta_norm.scale")), "memory_deltas has a scale: {statistics:?}");
        let mut got = untrained(&cfg, &spec, 0, &trained).unwrap();
        let mut expected = TorchPolicy::new(&cfg, &spec, 1).unwrap();
        expected.load_flat(&want);
        let (mut a, mut b) = (vec![0.0; 2], vec![0.0; 2]);
        for t in 0..3 {
            let obs = [0.3 * t as f32, -0.2, 0.9];
            got.act(&obs, &[0.1, -0.4], &mut a);
            expected.act(&obs, &[0.1, -0.4], &mut b);
            assert_eq!(a, b, "step {t}");
            assert_eq!(got.memory(), expected.memory(), "step {t}");
        }
        assert!(untrained(&cfg, &spec, 0, &trained[1..]).is_err(), "a snapshot of another length is refused");
    }
}
