//! The probe's second control (Fig. 6): the memory of a network of the same
//! shape at its initialisation, reading the trajectory the trained policy
//! acts. It tells how much of the hidden state an LSTM holds merely by
//! integrating its inputs, before any training.

use crate::policy::TorchPolicy;
use actor::acting::Policy;
use anyhow::Result;
use proto::spec::EnvSpec;
use proto::Config;

/// The trained policy acting; beside it, `untrained` (the learner's own
/// initial networks for `seed`) stepped on the same observations and
/// previous actions. [`Policy::memory`] is the trained memory followed by
/// the untrained one.
pub struct Shadowed<'a> {
    trained: &'a mut TorchPolicy,
    untrained: TorchPolicy,
    scratch: Vec<f32>,
}

impl<'a> Shadowed<'a> {
    pub fn new(trained: &'a mut TorchPolicy, cfg: &Config, spec: &EnvSpec, seed: u64) -> Result<Shadowed<'a>> {
        let init = learner::Learner::new(cfg, spec, tch::Device::Cpu, seed)?.acting_snapshot(learner::SnapshotSource::Online);
        let mut untrained = TorchPolicy::new(cfg, spec, 1)?;
        untrained.load_flat(&init);
        Ok(Shadowed { trained, untrained, scratch: vec![0.0; spec.action_dim] })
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
        let mut shadowed = Shadowed::new(&mut trained, &cfg, &spec, 0).unwrap();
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
}
