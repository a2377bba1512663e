//! The networks of each algorithm and how they are grouped.
//!
//! * `td3-tcl` (ours): z = f(o) (2-layer MLP), k = g(o, r) (2-layer MLP, own
//!   parameters), q = h(z_0:t, a_0:t-1) (1-layer LSTM over [z_t, a_{t-1}] and
//!   a 2-layer MLP head), bilinear W `[d_q, d_k]`; actor pi(z, q) and twin
//!   critics Q(z, q, a).
//! * `td3-lstm` (the paper's recurrent baseline): the actor has its own
//!   encoder of f's shape and an LSTM over [f(o_t), a_{t-1}] (`a_f`,
//!   `a_rnn`), the critics an independent pair (`c_f`, `c_rnn`), each
//!   followed by the MLP layers of the actor resp. critics; no TCL. The
//!   paper keeps "the encoder, LSTM unit size and subsequent MLP
//!   identical", so the latent probe compares like with like.
//! * `td3` (fc): actor and critics on a stack of the last 3 observations
//!   (zeros before an episode's start). On vector observations the frames
//!   are the raw observations; on images each frame is first encoded by a
//!   CNN of f's shape (the actor's `a_f`, the critics' `c_f`), and the
//!   stack is of the 3 codes.
//!
//! With an image observation ([`crate::conv::is_image_spec`]: one field
//! `pixels`/`rgb`/`image` of 3x64x64) every encoder (f, g's observation
//! part, `a_f`, `c_f`) is the CNN of [`crate::conv`].
//!
//! The `td3-bc*` variants use the same networks with the TD3+BC actor loss.
//! `sac` and `sac-lstm` (and their `-bc` variants) use the fc and LSTM
//! networks with a Gaussian policy head ([`crate::layers::Policy`]).
//! `ppo` and `ppo-lstm` have the same actors, and instead of the twin
//! critics a state-value net V on the frame stack (resp. on the critic
//! LSTM `c_rnn` over [o_t, a_{t-1}]).
//!
//! The acting part — the trunk (f and h for TCL, the actor's encoder and
//! LSTM for td3-lstm, the frame stack for fc) and the policy pi — is
//! declared by the same
//! code in the learner and in [`crate::ActingNet`], so their layouts agree by
//! construction.

use crate::conv::{self, KeyNet, ObsEncoder};
use crate::error::{LearnerError, Result};
use crate::layers::{Mlp, Policy, PolicyHead, TwinCritic};
use crate::lstm::{Lstm, LstmTrace};
use crate::params::{GroupBuilder, Init, ParamGroup};
use proto::config::Learner as LearnerConfig;
use proto::spec::EnvSpec;
use tch::{Device, Kind, Tensor};

/// Frames in the fc baseline's observation stack.
pub const FRAME_STACK: i64 = 3;

pub use proto::choices::{Algo, Arch};

/// Network sizes, from the config and the env spec.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Dims {
    pub obs: i64,
    pub act: i64,
    pub hidden: i64,
    pub z: i64,
    pub lstm: i64,
    pub d_q: i64,
    pub d_k: i64,
    /// The observation is one 3x64x64 image ([`conv::is_image_spec`]):
    /// f and g use the CNN.
    pub image: bool,
    /// `learner.memory_deltas`: the memory LSTMs also read d_t
    /// ([`DeltaNorm`]).
    pub deltas: bool,
    /// `learner.lstm_forget_bias`: added to every LSTM's initial forget-gate bias.
    pub forget_bias: f64,
}

impl Dims {
    pub fn new(cfg: &LearnerConfig, spec: &EnvSpec) -> Result<Dims> {
        spec.validate()?;
        if spec.obs_dim() == 0 || spec.action_dim == 0 {
            return Err(LearnerError::Config {
                key: "env spec".into(),
                value: format!("obs_dim {} action_dim {}", spec.obs_dim(), spec.action_dim),
                reason: "the networks need at least one observation and one action component".into(),
            });
        }
        let image = conv::is_image_spec(spec);
        if image && cfg.memory_deltas {
            return Err(LearnerError::Config {
                key: "learner.memory_deltas".into(),
                value: "true".into(),
                reason: format!("{} observes an image; the observation changes are for vector observations", spec.name),
            });
        }
        Ok(Dims {
            obs: spec.obs_dim() as i64,
            act: spec.action_dim as i64,
            hidden: cfg.hidden as i64,
            z: cfg.z_dim as i64,
            lstm: cfg.lstm_hidden as i64,
            d_q: cfg.d_q as i64,
            d_k: cfg.d_k as i64,
            image,
            deltas: cfg.memory_deltas,
            forget_bias: cfg.lstm_forget_bias,
        })
    }

    /// Width of a memory LSTM's input: [z_t, a_{t-1}], and d_t with
    /// `learner.memory_deltas`.
    pub fn memory_input(&self) -> i64 {
        self.z + self.act + if self.deltas { self.obs } else { 0 }
    }

    /// Width of the features the policy sees.
    pub fn actor_features(&self, arch: Arch) -> i64 {
        match arch {
            Arch::Tcl => self.z + self.d_q,
            Arch::Lstm => self.lstm,
            Arch::Fc => FRAME_STACK * self.frame(),
        }
    }

    /// Width of one frame of the fc baseline's stack: the observation, or
    /// its code z for an image.
    pub fn frame(&self) -> i64 {
        if self.image {
            self.z
        } else {
            self.obs
        }
    }

    /// Width of the features the critics see (besides the action).
    pub fn critic_features(&self, arch: Arch) -> i64 {
        self.actor_features(arch)
    }
}

/// The action box as `(mid, half)` tensors on a device.
pub fn action_box(spec: &EnvSpec, device: Device) -> (Tensor, Tensor) {
    let lo = Tensor::from_slice(&spec.action_low);
    let hi = Tensor::from_slice(&spec.action_high);
    let mid = ((&hi + &lo) * 0.5).to_device(device);
    let half = ((&hi - &lo) * 0.5).to_device(device);
    (mid, half)
}

/// Offline algorithms' observation normalisation (TD3+BC, Fujimoto & Gu
/// 2021): `(o - mean) / std` with the dataset's statistics, set once
/// before training ([`crate::Learner::set_obs_normalisation`]). Two
/// entries at the head of the acting layout (`obs_norm.mean`,
/// `obs_norm.std`, `[obs]`), so snapshots, checkpoints and the acting files
/// carry them; never trained (used detached, no gradient reaches them).
#[derive(Debug)]
pub struct ObsNorm {
    pub mean: Tensor,
    pub std: Tensor,
}

impl ObsNorm {
    /// Declares the entries (mean 0, std 1: the identity until set).
    pub fn new(b: &mut GroupBuilder, obs: i64) -> ObsNorm {
        ObsNorm { mean: b.param("obs_norm.mean", &[obs], Init::Zeros), std: b.param("obs_norm.std", &[obs], Init::Ones) }
    }

    /// The normalised observations `[.., obs]`.
    pub fn apply(&self, obs: &Tensor) -> Tensor {
        (obs - self.mean.detach()) / self.std.detach()
    }
}

/// The normalisation of an algorithm's acting networks, declared first in
/// `b` (the group that starts the acting layout) for offline algorithms.
pub fn obs_norm(b: &mut GroupBuilder, algo: Algo, d: &Dims) -> Option<ObsNorm> {
    algo.behaviour_cloning().then(|| ObsNorm::new(b, d.obs))
}

/// Clip of the normalised observation change d_t.
pub const DELTA_CLIP: f64 = 10.0;
/// Least scale s of an observation dimension's change (one that did not
/// move in the first batch).
pub const DELTA_MIN_SCALE: f64 = 1e-4;

/// `learner.memory_deltas`: the observation's change since the last step,
/// d_t = clip((o_t - o_{t-1}) / s, +-DELTA_CLIP), zero at an episode's
/// first step, fed to every memory LSTM beside [z_t, a_{t-1}]. It holds
/// nothing the history does not (o_{t-1} is in it); it is a
/// preconditioning: where a hidden rate moves the observation by a small
/// fraction of its range per step (lunar-lander-p: a unit of velocity moves
/// x by 1% a step), an LSTM fed o_t alone must learn gains of ~100 on
/// differences of its inputs before the rate shows in its state. The scale
/// s (`delta_norm.scale`, `[obs]`) is the RMS of each dimension's change in
/// the learner's first batch ([`DeltaNorm::scale_of`]), set once and
/// carried, like [`ObsNorm`], in the acting layout, snapshots and
/// checkpoints; never trained.
#[derive(Debug)]
pub struct DeltaNorm {
    pub scale: Tensor,
}

impl DeltaNorm {
    /// Declares the entry (scale 1 until set).
    pub fn new(b: &mut GroupBuilder, obs: i64) -> DeltaNorm {
        DeltaNorm { scale: b.param("delta_norm.scale", &[obs], Init::Ones) }
    }

    /// What a memory reads beside z_t over a window: `[a_{t-1}, d_t]` from
    /// `prev_a [N, T, act]` (zeroed at episode starts) and `obs [N, T, obs]`;
    /// d_t is zero where `keep [N, T]` is 0 (an episode's first step). The
    /// first frame's o_t - o_{t-1} is `first_change [N, obs]` (a window
    /// from a stored acting state); without it, that frame's d_t is zero,
    /// as on acting's first step from a fresh state.
    pub fn side_input(&self, prev_a: &Tensor, obs: &Tensor, keep: &Tensor, first_change: Option<&Tensor>) -> Tensor {
        let t = obs.size()[1];
        let head = first_change.map_or_else(|| obs.narrow(1, 0, 1).zeros_like(), |c| c.unsqueeze(1));
        let change = Tensor::cat(&[head, obs.narrow(1, 1, t - 1) - obs.narrow(1, 0, t - 1)], 1);
        Tensor::cat(&[prev_a.shallow_clone(), self.scaled(&change, &keep.unsqueeze(-1))], 2)
    }

    /// d_t of `obs [.., obs]` after `prev` (same shape), zero where `keep`
    /// (broadcast over the last dim) is 0: one acting step.
    pub fn step(&self, obs: &Tensor, prev: &Tensor, keep: &Tensor) -> Tensor {
        self.scaled(&(obs - prev), keep)
    }

    /// d_t of the change o_t - o_{t-1}: scaled, clipped, zero where `keep` is 0.
    fn scaled(&self, change: &Tensor, keep: &Tensor) -> Tensor {
        (change * keep / self.scale.detach()).clamp(-DELTA_CLIP, DELTA_CLIP)
    }

    /// The scale of each dimension: the RMS of o_t - o_{t-1} over the steps
    /// of `obs [N, T, obs]` that follow a step of their own episode in the
    /// window (`keep` 1, `mask` 1, t >= 1), at least [`DELTA_MIN_SCALE`];
    /// None when no step qualifies.
    pub fn scale_of(obs: &Tensor, keep: &Tensor, mask: &Tensor) -> Option<Tensor> {
        let t = obs.size()[1];
        if t < 2 {
            return None;
        }
        let change = obs.narrow(1, 1, t - 1) - obs.narrow(1, 0, t - 1);
        let w = (keep.narrow(1, 1, t - 1) * mask.narrow(1, 1, t - 1)).unsqueeze(-1);
        let count = w.sum(Kind::Float).double_value(&[]);
        if count < 1.0 {
            return None;
        }
        let ms = (change.square() * &w).sum_dim_intlist(&[0i64, 1][..], false, Kind::Float) / count;
        Some(ms.sqrt().clamp_min(DELTA_MIN_SCALE))
    }
}

/// The observation-change scale of an algorithm with a memory, declared in
/// `b` after [`obs_norm`] when `learner.memory_deltas` is on.
pub fn delta_norm(b: &mut GroupBuilder, d: &Dims) -> Option<DeltaNorm> {
    d.deltas.then(|| DeltaNorm::new(b, d.obs))
}

/// The recurrent part of the query: LSTM over [z_t, a_{t-1}], then an MLP.
#[derive(Debug)]
pub struct QueryNet {
    pub lstm: Lstm,
    pub head: Mlp,
}

/// A baseline's memory: an encoder of f's shape, then an LSTM over
/// [enc(o_t), a_{t-1}] (`{side}_f`, `{side}_rnn`).
#[derive(Debug)]
pub struct EncodedLstm {
    pub f: ObsEncoder,
    pub rnn: Lstm,
    /// `a` (the actor's) or `c` (the critics').
    pub side: &'static str,
}

/// One forward of an [`EncodedLstm`] over a window.
pub struct MemoryForward {
    /// The LSTM outputs `[N, T, lstm]` (no graph).
    pub hs: Tensor,
    /// The codes `[N, T, z]`, in the graph of the encoder's weights.
    pub z: Tensor,
    pub trace: LstmTrace,
}

impl EncodedLstm {
    pub fn new(b: &mut GroupBuilder, side: &'static str, d: &Dims) -> EncodedLstm {
        EncodedLstm {
            f: ObsEncoder::new(b, &format!("{side}_f"), d.image, d.obs, d.hidden, d.z),
            rnn: Lstm::new(b, &format!("{side}_rnn"), d.memory_input(), d.lstm, d.forget_bias),
            side,
        }
    }

    /// The window `obs [N, T, obs]` with `prev_a [N, T, act]` (already
    /// zeroed at episode starts), resetting where `keep` is 0, from the
    /// initial state `init [N, 2 lstm]` (zero when `None`).
    pub fn forward(&self, obs: &Tensor, prev_a: &Tensor, keep: &Tensor, resets: &[bool], init: Option<&Tensor>) -> MemoryForward {
        let z = self.f.forward(obs);
        let (hs, trace) = self.rnn.forward_from(&Tensor::cat(&[z.detach(), prev_a.shallow_clone()], 2), keep, resets, init);
        MemoryForward { hs, z, trace }
    }

    /// One acting step `obs [E, obs]`, `prev_a [E, act]` from `(h0, c0)`.
    pub fn step(&self, obs: &Tensor, prev_a: &Tensor, h0: &Tensor, c0: &Tensor) -> (Tensor, Tensor) {
        self.rnn.step(&Tensor::cat(&[self.f.forward(obs), prev_a.shallow_clone()], 1), h0, c0)
    }

    /// Named gradients of every entry (`{side}_rnn.*` by hand, then
    /// `{side}_f.*` through `z`) from `d_hs`, the loss gradient of the
    /// outputs of steps `burn_in..T`.
    pub fn gradients(
        &self,
        group: &ParamGroup,
        fwd: &MemoryForward,
        d_hs: &Tensor,
        burn_in: i64,
    ) -> Result<Vec<(String, Tensor)>> {
        let lg = self.rnn.backward(&fwd.trace, d_hs, burn_in, true);
        let rnn = format!("{}_rnn", self.side);
        let mut out = vec![(format!("{rnn}.w_ih"), lg.w_ih), (format!("{rnn}.w_hh"), lg.w_hh), (format!("{rnn}.b"), lg.b)];
        let z_dim = fwd.z.size()[2];
        let dz = lg.x.expect("dx was asked for").narrow(2, 0, z_dim);
        out.extend(encoder_gradients(group, &format!("{}_f.", self.side), &self.f, &fwd.z, &dz)?);
        Ok(out)
    }
}

/// Named gradients of an encoder's entries (those of `group` whose name
/// starts with `prefix`, declared in the order of `f.params()`) from the
/// loss gradient `dz` of its output `z` (in the graph of its weights).
pub fn encoder_gradients(
    group: &ParamGroup,
    prefix: &str,
    f: &ObsEncoder,
    z: &Tensor,
    dz: &Tensor,
) -> Result<Vec<(String, Tensor)>> {
    let params = f.params();
    let names: Vec<String> =
        group.entries().iter().filter(|e| e.name.starts_with(prefix)).map(|e| e.name.clone()).collect();
    assert_eq!(names.len(), params.len(), "{prefix}* entries and the encoder's parameters agree");
    let surrogate = (z * dz).sum(Kind::Float);
    let grads = Tensor::f_run_backward(&[surrogate], &params, false, false)?;
    Ok(names.into_iter().zip(grads).collect())
}

/// The acting trunk: what turns observations into the policy's features
/// (and, for the baselines, the critics' own copy of it).
#[derive(Debug)]
pub enum Trunk {
    /// f and h of TD3+TCL.
    Tcl { f: ObsEncoder, h: QueryNet },
    /// The side's encoder and LSTM.
    Lstm(EncodedLstm),
    /// A stack of the last 3 frames: raw observations, or codes `{side}_f`
    /// of images.
    Fc { f: Option<ObsEncoder> },
}

impl Trunk {
    /// Declares the actor's trunk (`f.*`, `h.*`; `a_f.*`, `a_rnn.*`; or
    /// `a_f.*` for images).
    pub fn new(b: &mut GroupBuilder, arch: Arch, d: &Dims) -> Trunk {
        match arch {
            Arch::Tcl => Trunk::Tcl {
                f: ObsEncoder::new(b, "f", d.image, d.obs, d.hidden, d.z),
                h: QueryNet {
                    lstm: Lstm::new(b, "h.lstm", d.memory_input(), d.lstm, d.forget_bias),
                    head: Mlp::new(b, "h.head", &[d.lstm, d.lstm, d.d_q]),
                },
            },
            Arch::Lstm | Arch::Fc => Trunk::baseline(b, arch, "a", d),
        }
    }

    /// A baseline's trunk for `side` (`a` or `c`).
    fn baseline(b: &mut GroupBuilder, arch: Arch, side: &'static str, d: &Dims) -> Trunk {
        match arch {
            Arch::Lstm => Trunk::Lstm(EncodedLstm::new(b, side, d)),
            Arch::Fc => Trunk::Fc { f: d.image.then(|| ObsEncoder::new(b, &format!("{side}_f"), true, d.obs, d.hidden, d.z)) },
            Arch::Tcl => unreachable!("TCL's critics read the encoder's features"),
        }
    }

    /// The fc baseline's frames of `obs [.., obs]`: the observations, or
    /// their codes (panics on another trunk).
    pub fn frames(&self, obs: &Tensor) -> Tensor {
        match self {
            Trunk::Fc { f: Some(f) } => f.forward(obs),
            Trunk::Fc { f: None } => obs.shallow_clone(),
            _ => unreachable!("an fc trunk"),
        }
    }

    /// The LSTM baseline's memory (panics on another trunk).
    pub fn memory(&self) -> &EncodedLstm {
        match self {
            Trunk::Lstm(m) => m,
            _ => unreachable!("an LSTM trunk"),
        }
    }
}

/// Every network of one learner copy (online or target).
pub struct Nets {
    /// Offline algorithms: the dataset's observation statistics.
    pub obs_norm: Option<ObsNorm>,
    /// `learner.memory_deltas`: the scale of d_t.
    pub delta_norm: Option<DeltaNorm>,
    pub trunk: Trunk,
    /// g of TD3+TCL.
    pub g: Option<KeyNet>,
    /// W of (5), `[d_q, d_k]`.
    pub w: Option<Tensor>,
    /// The baselines' critic trunk (the value net's for PPO): the critics'
    /// own encoder and LSTM (`c_f`, `c_rnn`), or their frame encoder.
    pub critic_trunk: Option<Trunk>,
    /// The twin Q critics (off-policy algorithms).
    pub critic: Option<TwinCritic>,
    /// PPO's state-value net V(features) (`v.*`, to one output).
    pub value: Option<Mlp>,
    pub pi: Policy,
}

impl Nets {
    /// The twin critics of an off-policy algorithm.
    pub fn twin(&self) -> &TwinCritic {
        self.critic.as_ref().expect("off-policy algorithms have twin critics")
    }

    /// A baseline's critic trunk.
    pub fn critic_trunk(&self) -> &Trunk {
        self.critic_trunk.as_ref().expect("the baselines' critics have their own trunk")
    }
}

/// The parameter groups of one learner copy. `encoder` exists for TCL only:
/// f and h (the acting trunk) first, then g, then W (W has no EMA target).
pub struct Groups {
    pub encoder: Option<ParamGroup>,
    /// Entries of the encoder group that are the acting trunk (f, h).
    pub trunk_len: usize,
    pub critic: ParamGroup,
    pub actor: ParamGroup,
}

impl Groups {
    /// All groups, in checkpoint order.
    pub fn all(&self) -> Vec<&ParamGroup> {
        let mut v = Vec::with_capacity(3);
        if let Some(e) = &self.encoder {
            v.push(e);
        }
        v.push(&self.critic);
        v.push(&self.actor);
        v
    }
}

/// Builds one copy of an algorithm's networks.
pub fn build(algo: Algo, d: &Dims, mid: &Tensor, half: &Tensor, device: Device, seed: u64) -> (Nets, Groups) {
    let arch = algo.arch();
    let mut crit = GroupBuilder::new("critic", device, seed);
    let mut act = GroupBuilder::new("actor", device, seed);
    let feat = d.actor_features(arch);
    let mut trunk_len = 0;
    let (norm, deltas);
    let (trunk, g, w, critic_trunk, encoder) = match arch {
        Arch::Tcl => {
            let mut enc = GroupBuilder::new("encoder", device, seed);
            norm = obs_norm(&mut enc, algo, d);
            deltas = delta_norm(&mut enc, d);
            let trunk = Trunk::new(&mut enc, arch, d);
            trunk_len = enc.len();
            let g = KeyNet::new(&mut enc, "g", d.image, d.obs, d.hidden, d.d_k);
            let w = enc.param("W", &[d.d_q, d.d_k], Init::Uniform(1.0 / (d.d_k as f64).sqrt()));
            (trunk, Some(g), Some(w), None, Some(enc))
        }
        Arch::Lstm | Arch::Fc => {
            norm = obs_norm(&mut act, algo, d);
            deltas = delta_norm(&mut act, d);
            let trunk = Trunk::new(&mut act, arch, d);
            let critic_trunk = Trunk::baseline(&mut crit, arch, "c", d);
            (trunk, None, None, Some(critic_trunk), None)
        }
    };
    let (critic, value) = if algo.on_policy() {
        (None, Some(Mlp::new(&mut crit, "v", &[d.critic_features(arch), d.hidden, d.hidden, 1])))
    } else {
        (Some(TwinCritic::new(&mut crit, d.critic_features(arch), d.act, d.hidden)), None)
    };
    let pi = Policy::new(&mut act, "pi", feat, d.hidden, mid, half, PolicyHead::of(algo));
    let groups = Groups { encoder: encoder.map(|e| e.finish()), trunk_len, critic: crit.finish(), actor: act.finish() };
    (Nets { obs_norm: norm, delta_norm: deltas, trunk, g, w, critic_trunk, critic, value, pi }, groups)
}

/// The fc baseline's stacked features `[N, T, 3 obs]` of a window: for step
/// t, `[o_{t-2}, o_{t-1}, o_t]`, with the frames before an episode's start
/// (and before the window) zero. `keep[n, t] = 0` where row n starts an
/// episode at t.
pub fn frame_stack(obs: &Tensor, keep: &Tensor) -> Tensor {
    let (n, t_len, od) = (obs.size()[0], obs.size()[1], obs.size()[2]);
    let opts = (Kind::Float, obs.device());
    let pad = |x: &Tensor, k: i64, w: i64| Tensor::cat(&[Tensor::zeros([n, k, w], opts), x.narrow(1, 0, t_len - k)], 1);
    let k1 = keep.unsqueeze(-1);
    // o_{t-1} is from the same episode iff no start at t.
    let prev1 = pad(obs, 1, od) * &k1;
    // o_{t-2} needs no start at t and at t-1.
    let k2 = &k1 * pad(&k1, 1, 1);
    let prev2 = pad(obs, 2, od) * k2;
    Tensor::cat(&[prev2, prev1, obs.shallow_clone()], 2)
}

/// Steps whose frame stack is fully known from the window (the fc baseline
/// trains only on those): t >= 2, or an episode start at t or t-1 (t = 1),
/// or at t (t = 0). `[N, T]`, 0/1.
pub fn stack_known(first: &Tensor) -> Tensor {
    let t_len = first.size()[1];
    let known = Tensor::ones_like(first);
    known.narrow(1, 0, 1).copy_(&first.narrow(1, 0, 1));
    if t_len > 1 {
        let f01 = first.narrow(1, 0, 1).maximum(&first.narrow(1, 1, 1));
        known.narrow(1, 1, 1).copy_(&f01);
    }
    known
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frame_stack_zeroes_frames_before_an_episode_start() {
        // One row, 5 steps, obs = step index + 1; episode starts at step 3.
        let obs = Tensor::from_slice(&[1f32, 2., 3., 4., 5.]).view([1, 5, 1]);
        let first = Tensor::from_slice(&[0f32, 0., 0., 1., 0.]).view([1, 5]);
        let keep = 1.0 - &first;
        let s = frame_stack(&obs, &keep);
        let v = Vec::<f32>::try_from(s.reshape([-1])).unwrap();
        #[rustfmt::skip]
        let want = [0., 0., 1.,   0., 1., 2.,   1., 2., 3.,   0., 0., 4.,   0., 4., 5.];
        assert_eq!(v, want);
        let known = Vec::<f32>::try_from(stack_known(&first).reshape([-1])).unwrap();
        assert_eq!(known, [0., 0., 1., 1., 1.]);
    }
}
