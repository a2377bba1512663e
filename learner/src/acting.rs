//! The acting network: the trunk (f and h for TD3+TCL, the actor's encoder
//! and LSTM for td3-lstm, the frame stack for td3) and the policy pi, for batched
//! inference over E environments with per-env recurrent state.
//!
//! Actors build it from the same config as the learner, load the learner's
//! flat snapshots into it ([`ActingNet::load_flat`]), and call
//! [`ActingNet::act_step`] once per env step. The state of env e is reset
//! (zeroed, as is a_{t-1}) on the step where `first[e]` is true, exactly as
//! the learner resets it inside a replay window.

use crate::error::{LearnerError, Result};
use crate::layers::{Policy, PolicyHead};
use crate::nets::{self, Algo, Arch, Dims, Trunk};
use crate::params::{layout_hash, GroupBuilder, ParamGroup};
use proto::config::Learner as LearnerConfig;
use proto::spec::EnvSpec;
use tch::{Device, Kind, Tensor};

/// Per-env recurrent state: LSTM (h, c) `[E, H]` each, or for the fc
/// baseline the two previous frames `[E, 2 frame]` (observations, or their
/// codes for images; in `h`; `c` is empty). With `learner.memory_deltas`
/// also the last observation `prev [E, obs]` (as the networks saw it), for
/// d_t; None in a fresh state, whose first step has d_t = 0 as a training
/// window's first frame does.
#[derive(Debug)]
pub struct ActState {
    pub h: Tensor,
    pub c: Tensor,
    pub prev: Option<Tensor>,
}

/// f, h and pi (or the baselines' equivalents) with their own flat buffer.
pub struct ActingNet {
    algo: Algo,
    dims: Dims,
    obs_norm: Option<nets::ObsNorm>,
    delta_norm: Option<nets::DeltaNorm>,
    trunk: Trunk,
    pi: Policy,
    group: ParamGroup,
    device: Device,
    hash: u64,
}

impl ActingNet {
    /// The acting network of `cfg.algo` for `spec` on `device` (weights
    /// initialised from a fixed seed; load a snapshot).
    pub fn new(cfg: &LearnerConfig, spec: &EnvSpec, device: Device) -> Result<ActingNet> {
        let algo = cfg.algo;
        let dims = Dims::new(cfg, spec)?;
        if device.is_cuda() && !tch::Cuda::is_available() {
            return Err(LearnerError::CudaUnavailable);
        }
        let (mid, half) = nets::action_box(spec, device);
        let mut b = GroupBuilder::new("acting", device, 0);
        let obs_norm = nets::obs_norm(&mut b, algo, &dims);
        let delta_norm = nets::delta_norm(&mut b, &dims);
        let trunk = Trunk::new(&mut b, algo.arch(), &dims);
        let head = PolicyHead::of(algo);
        let pi = Policy::new(&mut b, "pi", dims.actor_features(algo.arch()), dims.hidden, &mid, &half, head);
        let group = b.finish();
        for t in group.tensors() {
            let _ = t.set_requires_grad(false);
        }
        let hash = layout_hash(&group.layout());
        Ok(ActingNet { algo, dims, obs_norm, delta_norm, trunk, pi, group, device, hash })
    }

    pub fn algo(&self) -> Algo {
        self.algo
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// (name, shape) of every tensor, in snapshot order.
    pub fn layout(&self) -> Vec<(String, Vec<i64>)> {
        self.group.layout()
    }

    /// [`proto::wire::layout_hash`] of [`ActingNet::layout`].
    pub fn layout_hash(&self) -> u64 {
        self.hash
    }

    /// Floats in a snapshot.
    pub fn num_floats(&self) -> usize {
        self.group.numel() as usize
    }

    /// All weights as one flat f32 vector.
    pub fn flat_params(&self) -> Vec<f32> {
        Vec::<f32>::try_from(self.group.flat().to_device(Device::Cpu)).expect("f32 buffer")
    }

    /// Loads a flat snapshot (from [`crate::Learner::acting_snapshot`]).
    /// Rejects wrong lengths and non-finite values without changing the net.
    pub fn load_flat(&mut self, flat: &[f32]) -> Result<()> {
        if flat.len() != self.num_floats() {
            return Err(LearnerError::SnapshotLength {
                expected: self.num_floats(),
                got: flat.len(),
                layout_hash: self.hash,
            });
        }
        if let Some(index) = flat.iter().position(|v| !v.is_finite()) {
            return Err(LearnerError::SnapshotNotFinite { index, value: flat[index] });
        }
        let src = Tensor::f_from_slice(flat)?.to_device(self.device);
        tch::no_grad(|| self.group.flat().shallow_clone().copy_(&src));
        Ok(())
    }

    /// Widths of the state tensors (h, c).
    fn state_widths(&self) -> (i64, i64) {
        match self.algo.arch() {
            Arch::Tcl | Arch::Lstm => (self.dims.lstm, self.dims.lstm),
            Arch::Fc => ((nets::FRAME_STACK - 1) * self.dims.frame(), 0),
        }
    }

    /// The memory representation in `state`: the LSTM output h_t of h
    /// (td3-tcl) or of the actor's LSTM (td3-lstm), `[E, lstm_hidden]`; the
    /// same width for both, so a probe compares like with like. None for
    /// the fc baseline, which has no learned memory.
    pub fn memory<'a>(&self, state: &'a ActState) -> Option<&'a Tensor> {
        match self.algo.arch() {
            Arch::Tcl | Arch::Lstm => Some(&state.h),
            Arch::Fc => None,
        }
    }

    /// Floats of one env's memory state as actors send it with
    /// `learner.initial_state = "stored"`: the LSTM's h then c, then, with
    /// `learner.memory_deltas`, the change o_t - o_{t-1} its step reads
    /// (unscaled); 0 for the fc baseline.
    pub fn recurrent_state_len(&self) -> usize {
        let deltas = if self.delta_norm.is_some() { self.dims.obs as usize } else { 0 };
        match self.algo.arch() {
            Arch::Tcl | Arch::Lstm => 2 * self.dims.lstm as usize + deltas,
            Arch::Fc => 0,
        }
    }

    /// The memory state every env enters its next step with, `[E,
    /// recurrent_state_len]` into `out`, for the step on `obs [E, obs]`: h,
    /// c and, with `learner.memory_deltas`, o_t - o_{t-1} as the step takes
    /// it (zero from a fresh state); zero for an env whose `first` is set
    /// (its state is reset on that step). A zero row is thus a fresh state
    /// in every part, as the replay fills states it cannot use.
    pub fn recurrent_states(&self, state: &ActState, obs: &Tensor, first: &[bool], out: &mut [f32]) {
        let len = self.recurrent_state_len();
        if len == 0 {
            return;
        }
        let mut parts = vec![state.h.shallow_clone(), state.c.shallow_clone()];
        if self.delta_norm.is_some() {
            let now = self.normalise(obs);
            let change = match &state.prev {
                Some(last) => &now - last,
                None => now.zeros_like(),
            };
            parts.push(change.to_device(state.h.device()));
        }
        let hc = Tensor::cat(&parts, 1).to_device(Device::Cpu).contiguous();
        assert_eq!(out.len(), hc.numel(), "a state buffer holds [E, recurrent_state_len]");
        hc.copy_data(out, out.len());
        for (e, f) in first.iter().enumerate() {
            if *f {
                out[e * len..(e + 1) * len].fill(0.0);
            }
        }
    }

    /// `obs` as the networks read it (on the device, normalised offline).
    fn normalise(&self, obs: &Tensor) -> Tensor {
        let obs = obs.to_device(self.device).to_kind(Kind::Float);
        match &self.obs_norm {
            Some(n) => tch::no_grad(|| n.apply(&obs)),
            None => obs,
        }
    }

    /// A zero state for `envs` environments.
    pub fn initial_state(&self, envs: i64) -> ActState {
        let opts = (Kind::Float, self.device);
        let (hw, cw) = self.state_widths();
        ActState { h: Tensor::zeros([envs, hw], opts), c: Tensor::zeros([envs, cw], opts), prev: None }
    }

    /// One deterministic policy step for E envs: `obs [E, obs_dim]`,
    /// `prev_action [E, act_dim]` (a_{t-1}), `first[e]` = env e starts an
    /// episode on this step. Returns `a_t [E, act_dim]` in env units (within
    /// the action bounds; exploration noise is the actor's business) and the
    /// next state.
    pub fn act_step(
        &self,
        obs: &Tensor,
        prev_action: &Tensor,
        first: &[bool],
        state: &ActState,
    ) -> Result<(Tensor, ActState)> {
        let (a, _, st) = self.step(obs, prev_action, first, state, None)?;
        Ok((a, st))
    }

    /// Whether the policy is a distribution to sample from (SAC) rather
    /// than a deterministic action plus the actor's noise (TD3).
    pub fn stochastic(&self) -> bool {
        self.algo.stochastic()
    }

    /// One step of a stochastic policy: as [`ActingNet::act_step`], but the
    /// action is sampled, `mid + half tanh(mean + std * noise)` with
    /// `std_normal [E, act_dim]` drawn by the caller. Also returns the
    /// behaviour log-probability of each sampled action `[E]`
    /// ([`crate::layers::Policy::sample_recorded`]).
    pub fn act_step_sampled(
        &self,
        obs: &Tensor,
        prev_action: &Tensor,
        first: &[bool],
        state: &ActState,
        std_normal: &Tensor,
    ) -> Result<(Tensor, Tensor, ActState)> {
        if !self.stochastic() {
            return Err(LearnerError::Acting { what: "policy", reason: format!("{} has no distribution to sample", self.algo) });
        }
        let (a, lp, st) = self.step(obs, prev_action, first, state, Some(std_normal))?;
        Ok((a, lp.expect("a sampled step has a log-probability"), st))
    }

    fn step(
        &self,
        obs: &Tensor,
        prev_action: &Tensor,
        first: &[bool],
        state: &ActState,
        std_normal: Option<&Tensor>,
    ) -> Result<(Tensor, Option<Tensor>, ActState)> {
        let e = first.len() as i64;
        let check = |what: &'static str, x: &Tensor, want: [i64; 2]| -> Result<()> {
            if x.size() != want {
                return Err(LearnerError::Acting {
                    what,
                    reason: format!("has shape {:?}, expected {want:?}", x.size()),
                });
            }
            Ok(())
        };
        check("obs", obs, [e, self.dims.obs])?;
        check("prev_action", prev_action, [e, self.dims.act])?;
        let (h_width, c_width) = self.state_widths();
        check("state.h", &state.h, [e, h_width])?;
        check("state.c", &state.c, [e, c_width])?;
        match (&self.delta_norm, &state.prev) {
            (Some(_), Some(p)) => check("state.prev", p, [e, self.dims.obs])?,
            (None, Some(_)) => {
                return Err(LearnerError::Acting { what: "state.prev", reason: "is set for a net without learner.memory_deltas".into() })
            }
            (_, None) => {}
        }
        if let Some(n) = std_normal {
            check("std_normal", n, [e, self.dims.act])?;
        }
        let head = |feat: &Tensor| match std_normal {
            Some(n) => {
                let (a, lp) = self.pi.sample_recorded(feat, &n.to_device(self.device).to_kind(Kind::Float));
                (a, Some(lp))
            }
            None => (self.pi.forward(feat), None),
        };
        tch::no_grad(|| {
            let obs = self.normalise(obs);
            let keep: Vec<f32> = first.iter().map(|f| if *f { 0.0 } else { 1.0 }).collect();
            let keep = Tensor::f_from_slice(&keep)?.to_device(self.device).unsqueeze(1);
            let mut prev_a = prev_action.to_device(self.device).to_kind(Kind::Float) * &keep;
            if let Some(d) = &self.delta_norm {
                // A fresh state has no o_{t-1}: d_t = 0, as o_t minus itself.
                let last = state.prev.as_ref().unwrap_or(&obs);
                prev_a = Tensor::cat(&[prev_a, d.step(&obs, last, &keep)], 1);
            }
            let prev = self.delta_norm.is_some().then(|| obs.shallow_clone());
            let (h0, c0) = (&state.h * &keep, &state.c * &keep);
            Ok(match &self.trunk {
                Trunk::Tcl { f, h } => {
                    let z = f.forward(&obs);
                    let (hn, cn) = h.lstm.step(&Tensor::cat(&[z.shallow_clone(), prev_a], 1), &h0, &c0);
                    let q = h.head.forward(&hn);
                    let (a, lp) = head(&Tensor::cat(&[z, q], 1));
                    (a, lp, ActState { h: hn, c: cn, prev })
                }
                Trunk::Lstm(m) => {
                    let (hn, cn) = m.step(&obs, &prev_a, &h0, &c0);
                    let (a, lp) = head(&hn);
                    (a, lp, ActState { h: hn.shallow_clone(), c: cn, prev })
                }
                Trunk::Fc { .. } => {
                    let w = self.dims.frame();
                    let feat = Tensor::cat(&[h0, self.trunk.frames(&obs)], 1);
                    let hist = feat.narrow(1, w, (nets::FRAME_STACK - 1) * w).contiguous();
                    let (a, lp) = head(&feat);
                    (a, lp, ActState { h: hist, c: c0, prev })
                }
            })
        })
    }
}
