//! The learner's acting network behind the actor's `Policy` trait (the
//! bridge between the two crates, which do not import each other).

use actor::acting::Policy;
use anyhow::Result;
use learner::{ActState, ActingNet};
use proto::Config;
use tch::{Device, Tensor};

/// [`ActingNet`] on CPU with the recurrent state of E envs.
pub struct TorchPolicy {
    net: ActingNet,
    state: ActState,
    first: Vec<bool>,
    obs_dim: i64,
    act_dim: i64,
}

impl TorchPolicy {
    pub fn new(cfg: &Config, spec: &proto::spec::EnvSpec, envs: usize) -> Result<TorchPolicy> {
        let net = ActingNet::new(&cfg.learner, spec, Device::Cpu)?;
        let state = net.initial_state(envs as i64);
        Ok(TorchPolicy { net, state, first: vec![true; envs], obs_dim: spec.obs_dim() as i64, act_dim: spec.action_dim as i64 })
    }

    /// One step for every env: sampled (with log-probabilities into
    /// `log_prob`) when `std_normal` is given, deterministic otherwise.
    fn step(&mut self, obs: &[f32], prev_action: &[f32], std_normal: Option<&[f32]>, out: &mut [f32], log_prob: &mut [f32]) {
        let e = self.first.len() as i64;
        let o = Tensor::from_slice(obs).view([e, self.obs_dim]);
        let p = Tensor::from_slice(prev_action).view([e, self.act_dim]);
        let (a, s) = match std_normal {
            Some(n) => {
                let n = Tensor::from_slice(n).view([e, self.act_dim]);
                let (a, lp, s) = self.net.act_step_sampled(&o, &p, &self.first, &self.state, &n).expect("shapes fixed at construction");
                lp.contiguous().copy_data(log_prob, log_prob.len());
                (a, s)
            }
            None => self.net.act_step(&o, &p, &self.first, &self.state).expect("shapes fixed at construction"),
        };
        self.state = s;
        self.first.fill(false);
        a.contiguous().view([-1]).copy_data(out, out.len());
    }
}

impl Policy for TorchPolicy {
    fn param_len(&self) -> usize {
        self.net.num_floats()
    }
    fn layout_hash(&self) -> u64 {
        self.net.layout_hash()
    }
    fn load_flat(&mut self, params: &[f32]) {
        // The transport checked layout and length; the learner refuses
        // non-finite snapshots at publish time.
        self.net.load_flat(params).expect("snapshot checked by the transport");
    }
    fn reset(&mut self, e: usize) {
        self.first[e] = true;
    }
    fn act(&mut self, obs: &[f32], prev_action: &[f32], out: &mut [f32]) {
        self.step(obs, prev_action, None, out, &mut [])
    }
    fn samples(&self) -> bool {
        self.net.stochastic()
    }
    fn act_sampled(&mut self, obs: &[f32], prev_action: &[f32], std_normal: &[f32], out: &mut [f32], log_prob: &mut [f32]) {
        self.step(obs, prev_action, Some(std_normal), out, log_prob)
    }
    fn state_len(&self) -> usize {
        self.net.recurrent_state_len()
    }
    fn states(&self, obs: &[f32], out: &mut [f32]) {
        let obs = Tensor::from_slice(obs).view([self.first.len() as i64, -1]);
        self.net.recurrent_states(&self.state, &obs, &self.first, out);
    }
    fn memory(&self) -> Option<Vec<f32>> {
        let h = self.net.memory(&self.state)?.get(0).contiguous();
        Vec::<f32>::try_from(h).ok()
    }
}
