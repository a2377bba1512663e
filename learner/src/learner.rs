//! The learner: one update of TD3+TCL (or a baseline) on a batch of windows.
//!
//! One update runs every network once over the window and shares the passes
//! between the losses:
//!
//! 1. online f (and g, h) over the window, target f', g', h' once (no grad);
//! 2. L_TCL (5)-(7) from q, k and the targets' q', k';
//! 3. the critic loss (1) with the target (2) from the target actor and
//!    critics on the target encoders' features of step t+1 (target-policy
//!    smoothing noise, min of the twins, done-masking on `terminated` only);
//! 4. every `policy_delay` updates the actor loss (3) (or TD3+BC's) on the
//!    same forward, with detached features and the critic's weights cut from
//!    the graph, then the EMA of every target.
//!
//! SAC (`sac*`) changes steps 3 and 4 only: the next action of the target
//! is sampled from the online policy and the target is the soft value
//! (SAC's (3), (5)); the actor loss is SAC's (7) on a reparameterised
//! sample, through both critics' minimum; the temperature takes a step on
//! (18) with every actor step ([`crate::temperature`]).
//!
//! One backward pass of the summed losses gives every gradient; the LSTMs
//! are differentiated by hand ([`crate::lstm`]) from the gradient of their
//! outputs, and f (the MLP, or for image observations the CNN of
//! [`crate::conv`]) from the gradient of z. Which loss reaches which network:
//!
//! | loss            | f | g | h | W | critics | actor |
//! |-----------------|---|---|---|---|---------|-------|
//! | critic (1)      | x |   | x |   | x       |       |
//! | TCL (7)         | x | x | x | x |         |       |
//! | actor (3)       |   |   |   |   |         | x     |
//!
//! Optimisers: Adam per group — encoders f, g, h, W (`encoder_lr`), critics
//! (`critic_lr`), actor (`actor_lr`). f and h get the sum of the TCL and the
//! critic gradient in one Adam; the critic's part is scaled by
//! `critic_lr / encoder_lr` (exact for plain SGD, 1 with the defaults), so
//! one backward through the LSTM serves both losses.
//!
//! Inputs are checked ([`Batch::validate`]) and an update whose gradients
//! are not finite is rejected before any parameter changes
//! ([`LearnerError::NonFinite`]), so the networks and their snapshots stay
//! finite.

use crate::adam::Adam;
use crate::batch::Batch;
use crate::error::{LearnerError, Result};
use crate::losses;
use crate::lstm::{reset_steps, LstmTrace};
use crate::nets::{self, Algo, Arch, Dims, Groups, MemoryForward, Nets, Trunk};
use crate::params::{layout_hash, ParamGroup};
use crate::precision;
use crate::rng::SplitMix64;
use crate::temperature::Temperature;
use proto::choices::Family;
use proto::config::{Config, Learner as LearnerConfig};
use proto::spec::EnvSpec;
use std::collections::HashMap;
use tch::{Device, Tensor};

pub use proto::choices::SnapshotSource;

/// Which losses an update applies. Training uses [`Losses::ALL`]; the
/// others exist to test what each loss changes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Losses {
    pub critic: bool,
    pub actor: bool,
    pub tcl: bool,
}

impl Losses {
    pub const ALL: Losses = Losses { critic: true, actor: true, tcl: true };
}

/// What one update did. Losses that were not computed are NaN.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateStats {
    /// Updates done before this one.
    pub update: u64,
    /// The actor and the targets were updated (every `policy_delay` updates).
    pub actor_updated: bool,
    /// (1), summed over both critics.
    pub critic_loss: f32,
    /// (3) (or TD3+BC's loss).
    pub actor_loss: f32,
    /// L_C of (5).
    pub info_nce: f32,
    /// Top-1 accuracy of InfoNCE.
    pub info_nce_accuracy: f32,
    /// L_R of (6).
    pub regularizer: f32,
    /// L_TCL of (7).
    pub tcl_loss: f32,
    /// Mean Q1, Q2 on the batch's actions, and mean target.
    pub q1_mean: f32,
    pub q2_mean: f32,
    pub target_mean: f32,
    /// TD3+BC's lambda (NaN for online algorithms).
    pub bc_lambda: f32,
    /// SAC's temperature alpha used in this update (NaN for TD3).
    pub temperature: f32,
    /// SAC: the policy's entropy estimate -mean log pi(a|o) on the actor
    /// step's samples; PPO: the mean entropy of its Gaussian (NaN for TD3
    /// and when the actor did not step).
    pub entropy: f32,
    /// PPO: mean approximate KL divergence of the updated policy from the
    /// behaviour policy, `E[(r - 1) - log r]` (NaN otherwise).
    pub approx_kl: f32,
    /// PPO: fraction of steps whose ratio left the clip range (NaN otherwise).
    pub clip_fraction: f32,
    /// L2 norms of the gradients (NaN where the group was not updated).
    pub grad_norm_encoder: f32,
    pub grad_norm_critic: f32,
    pub grad_norm_actor: f32,
}

/// Picks the device named by `learner.device`.
pub fn device_from_config(cfg: &LearnerConfig) -> Result<Device> {
    match cfg.device {
        proto::choices::Device::Cpu => Ok(Device::Cpu),
        proto::choices::Device::Cuda if tch::Cuda::is_available() => Ok(Device::Cuda(0)),
        proto::choices::Device::Cuda => Err(LearnerError::CudaUnavailable),
    }
}

/// Makes glibc's allocator keep freed blocks of up to 32 MiB for reuse
/// instead of mapping fresh pages for every large tensor (an update
/// allocates and frees many 1-16 MiB tensors; with the defaults a good part
/// of them are page-faulted in anew each time). Process-wide and idempotent;
/// [`Learner::new`] calls it. glibc only (a no-op elsewhere).
pub fn tune_allocator() {
    #[cfg(all(target_os = "linux", target_env = "gnu"))]
    {
        static ONCE: std::sync::Once = std::sync::Once::new();
        ONCE.call_once(|| {
            // SAFETY: mallopt only changes allocator parameters.
            unsafe {
                libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
                libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
            }
        });
    }
}

/// Adam state of each group.
pub(crate) struct Optimizers {
    pub encoder: Option<Adam>,
    pub critic: Adam,
    pub actor: Adam,
}

/// The learner.
pub struct Learner {
    pub(crate) algo: Algo,
    pub(crate) cfg: LearnerConfig,
    pub(crate) dims: Dims,
    pub(crate) burn_in: i64,
    pub(crate) device: Device,
    pub(crate) precision: precision::Resolved,
    pub(crate) seed: u64,
    pub(crate) updates: u64,
    /// `learner.memory_deltas`: the scale of d_t is set (fitted or restored).
    pub(crate) delta_fitted: bool,
    pub(crate) online: Nets,
    pub(crate) online_groups: Groups,
    pub(crate) target: Nets,
    pub(crate) target_groups: Groups,
    pub(crate) opt: Optimizers,
    /// SAC's alpha (None for TD3).
    pub(crate) temperature: Option<Temperature>,
    low: Tensor,
    high: Tensor,
    half: Tensor,
    /// Per group (encoder, critic, actor): which entries autograd
    /// differentiates (the rest — LSTMs, and f for TCL — are done by hand).
    autograd: [Vec<bool>; 3],
}

/// Online forward of one update: the features the TD3 losses consume and
/// what the hand-written backward needs.
struct Forward {
    critic_feat: Tensor,
    actor_feat: Option<Tensor>,
    critic_feat_t: Tensor,
    actor_feat_t: Tensor,
    /// Extra loss mask (fc: steps with a known frame stack).
    known: Option<Tensor>,
    tcl: Option<TclTerms>,
    manual: Manual,
}

struct TclTerms {
    q: Tensor,
    k: Tensor,
    q_t: Tensor,
    k_t: Tensor,
}

pub(crate) enum Manual {
    None,
    Tcl { z: Tensor, z_leaf: Tensor, hs_leaf: Tensor, trace: LstmTrace },
    /// The critics' memory forward and its output leaf, and the actor's
    /// (when the actor is differentiated).
    Lstm { critic: MemoryForward, hc_leaf: Tensor, actor: Option<(MemoryForward, Tensor)> },
}

/// Group indices.
pub(crate) const ENC: usize = 0;
pub(crate) const CRIT: usize = 1;
pub(crate) const ACT: usize = 2;

/// Multiplies the gradient flowing through `x` by `s`, leaving its value.
fn scale_grad(x: &Tensor, s: f64) -> Tensor {
    let d = x.detach();
    &d + (x - &d) * s
}

/// Stream ids of the target noise: update u draws from stream
/// `NOISE_STREAM + u` of the seed, so the noise is a function of (seed, u).
const NOISE_STREAM: u64 = 1 << 62;
/// Stream ids of SAC's actor-loss samples, `ACTOR_NOISE_STREAM + u`.
const ACTOR_NOISE_STREAM: u64 = 3 << 61;

impl Learner {
    /// A learner for `cfg.learner` on the env `spec`, with windows of
    /// `cfg.replay.burn_in + l1 + l2` frames. Sets torch's thread count and
    /// seeds torch's generator with `seed`; the initial weights and the
    /// target noise come from the learner's own streams of `seed`
    /// ([`crate::rng`]).
    pub fn new(cfg: &Config, spec: &EnvSpec, device: Device, seed: u64) -> Result<Learner> {
        let lc = cfg.learner.clone();
        lc.validate().map_err(|e| LearnerError::Config {
            key: "learner".into(),
            value: String::new(),
            reason: e.to_string(),
        })?;
        let algo = lc.algo;
        let dims = Dims::new(&lc, spec)?;
        if device.is_cuda() && !tch::Cuda::is_available() {
            return Err(LearnerError::CudaUnavailable);
        }
        let cuda = if device.is_cuda() { proto::choices::Device::Cuda } else { proto::choices::Device::Cpu };
        let precision = precision::resolve(lc.precision, cuda, &precision::cpu_bf16());
        tch::set_num_threads(lc.threads as i32);
        tune_allocator();
        tch::manual_seed((seed & 0x7fff_ffff_ffff_ffff) as i64);
        let (mid, half) = nets::action_box(spec, device);
        let low = Tensor::from_slice(&spec.action_low).to_device(device);
        let high = Tensor::from_slice(&spec.action_high).to_device(device);
        let arch = algo.arch();
        let (online, online_groups) = nets::build(algo, &dims, &mid, &half, device, seed);
        let (target, target_groups) = nets::build(algo, &dims, &mid, &half, device, seed);
        for (t, o) in target_groups.all().into_iter().zip(online_groups.all()) {
            t.copy_from(o);
            for x in t.tensors() {
                let _ = x.set_requires_grad(false);
            }
        }
        let adam = |g: &ParamGroup, lr: f64| Adam::new(g.numel(), lr, device);
        let opt = Optimizers {
            encoder: online_groups.encoder.as_ref().map(|g| adam(g, lc.encoder_lr)),
            critic: adam(&online_groups.critic, lc.critic_lr),
            actor: adam(&online_groups.actor, lc.actor_lr),
        };
        let temperature = (algo.family() == Family::Sac).then(|| {
            let target = lc.target_entropy_per_action * dims.act as f64;
            Temperature::new(lc.init_temperature, target, lc.actor_lr, device)
        });
        let manual_prefixes: &[&str] = match arch {
            Arch::Tcl => &["f.", "h.lstm."],
            Arch::Lstm => &["a_rnn.", "c_rnn.", "a_f.", "c_f."],
            Arch::Fc => &[],
        };
        let flags = |g: Option<&ParamGroup>| -> Vec<bool> {
            g.map(|g| g.entries().iter().map(|e| !manual_prefixes.iter().any(|p| e.name.starts_with(p))).collect())
                .unwrap_or_default()
        };
        let autograd = [
            flags(online_groups.encoder.as_ref()),
            flags(Some(&online_groups.critic)),
            flags(Some(&online_groups.actor)),
        ];
        Ok(Learner {
            algo,
            cfg: lc,
            dims,
            burn_in: cfg.replay.burn_in as i64,
            device,
            precision,
            seed,
            updates: 0,
            delta_fitted: false,
            online,
            online_groups,
            target,
            target_groups,
            opt,
            temperature,
            low,
            high,
            half,
            autograd,
        })
    }

    pub fn algo(&self) -> Algo {
        self.algo
    }

    /// Floats of acting state each batch window carries
    /// ([`proto::config::Learner::stored_state_dim`]): with
    /// `learner.initial_state = "stored"`, (h, c) of the acting LSTM, then,
    /// with `learner.memory_deltas`, o_t - o_{t-1} at the window's first frame.
    pub fn state_dim(&self) -> i64 {
        self.cfg.stored_state_dim(self.dims.obs as usize) as i64
    }

    /// The initial state (h, c) of the acting LSTM for `batch`'s windows.
    fn initial(&self, batch: &Batch) -> Option<Tensor> {
        (self.state_dim() > 0).then(|| batch.state.narrow(1, 0, 2 * self.dims.lstm))
    }

    /// o_t - o_{t-1} at each window's first frame, as acting's memory read
    /// it (stored state with `learner.memory_deltas`), `[N, obs]`.
    fn stored_change(&self, batch: &Batch) -> Option<Tensor> {
        let hc = 2 * self.dims.lstm;
        (self.state_dim() > hc).then(|| batch.state.narrow(1, hc, self.dims.obs))
    }

    /// The number format of the update's products, and why it was picked.
    pub fn precision(&self) -> &precision::Resolved {
        &self.precision
    }

    pub fn device(&self) -> Device {
        self.device
    }

    /// Updates done so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Frames per window the learner expects: burn_in + l1 + l2.
    pub fn window(&self) -> i64 {
        self.burn_in + (self.cfg.l1 + self.cfg.l2) as i64
    }

    /// The online or target groups by index (encoder, critic, actor).
    pub(crate) fn groups(&self, target: bool) -> [Option<&ParamGroup>; 3] {
        let g = if target { &self.target_groups } else { &self.online_groups };
        [g.encoder.as_ref(), Some(&g.critic), Some(&g.actor)]
    }

    /// One update on `batch` (Algorithm 1's three update lines).
    pub fn update(&mut self, batch: &Batch) -> Result<UpdateStats> {
        self.update_with(batch, Losses::ALL)
    }

    /// One update applying only the chosen losses, its matrix products in
    /// the learner's precision ([`Learner::precision`]).
    pub fn update_with(&mut self, batch: &Batch, losses: Losses) -> Result<UpdateStats> {
        let p = self.precision.precision;
        precision::scoped(p, || {
            if self.algo.on_policy() {
                self.update_ppo(batch, losses)
            } else {
                self.update_off_policy(batch, losses)
            }
        })
    }

    fn update_off_policy(&mut self, batch: &Batch, losses: Losses) -> Result<UpdateStats> {
        let t_len = self.window();
        batch.validate(t_len, self.dims.obs, self.dims.act, self.state_dim())?;
        let batch = self.normalised(batch.to_device(self.device));
        self.fit_delta_scale(&batch);
        let arch = self.algo.arch();
        let delay_step = self.updates.is_multiple_of(self.cfg.policy_delay as u64);
        let actor_on = delay_step && losses.actor;
        let sac = self.algo.family() == Family::Sac;
        let alpha = self.temperature.as_ref().map(|t| t.alpha());
        let tcl_on = losses.tcl && arch == Arch::Tcl;
        if !(losses.critic || actor_on || tcl_on) {
            return Err(LearnerError::Config {
                key: "losses".into(),
                value: format!("{losses:?}"),
                reason: "an update needs at least one loss".into(),
            });
        }

        let (b, tq) = (self.burn_in, t_len - self.burn_in);
        let train = |x: &Tensor| x.narrow(1, b, tq);
        let keep = 1.0 - &batch.first;
        let resets = reset_steps(&keep);
        let prev_a = self.memory_side(&batch.prev_action, &batch.obs, &keep, self.stored_change(&batch).as_ref());

        let fwd = match arch {
            Arch::Tcl => self.forward_tcl(&batch, &keep, &resets, &prev_a),
            // SAC's target samples the next action from the online actor.
            Arch::Lstm => self.forward_lstm(&batch, &keep, &resets, &prev_a, actor_on || sac),
            Arch::Fc => self.forward_fc(&batch, &keep, actor_on || sac),
        };
        let mut step_mask = train(&batch.mask);
        if let Some(k) = &fwd.known {
            // Not `*=`: step_mask is a view of the caller's batch.
            #[allow(clippy::assign_op_pattern)]
            {
                step_mask = step_mask * k;
            }
        }
        let crit_mask = step_mask.narrow(1, 0, tq - 1);

        // --- (1)-(2): critics.
        let a_data = train(&batch.action).narrow(1, 0, tq - 1);
        let crit_in = fwd.critic_feat.narrow(1, 0, tq - 1);
        let q1 = self.online.twin().q1.forward(&crit_in, &a_data);
        let q2 = self.online.twin().q2.forward(&crit_in, &a_data);
        let noise = |stream: u64, like: &Tensor| {
            let mut size = like.size();
            *size.last_mut().expect("features have a last dim") = self.dims.act;
            SplitMix64::new(self.seed, stream.wrapping_add(self.updates)).normal(&size, self.device)
        };
        let y = tch::no_grad(|| {
            let next_critic_feat = fwd.critic_feat_t.narrow(1, 1, tq - 1);
            let next_v = match &alpha {
                Some(alpha) => {
                    let feat = fwd.actor_feat.as_ref().expect("SAC computes the online actor features");
                    let feat = feat.narrow(1, 1, tq - 1);
                    let next = self.online.pi.sample(&feat, &noise(NOISE_STREAM, &feat));
                    let next_q = self.target.twin().min(&next_critic_feat, &next.action);
                    losses::soft_value(&next_q, &next.log_prob, alpha)
                }
                None => {
                    let next_a = self.target.pi.forward(&fwd.actor_feat_t.narrow(1, 1, tq - 1));
                    let eps = losses::target_policy_noise(
                        &noise(NOISE_STREAM, &next_a),
                        self.cfg.target_noise,
                        self.cfg.target_noise_clip,
                        &self.half,
                    );
                    let next_a = (next_a + eps).maximum(&self.low).minimum(&self.high);
                    self.target.twin().min(&next_critic_feat, &next_a)
                }
            };
            let r = train(&batch.reward).narrow(1, 0, tq - 1);
            let term = train(&batch.terminated).narrow(1, 0, tq - 1);
            losses::td_target(&r, &term, self.cfg.gamma, &next_v)
        });
        let l_critic = losses::critic_loss(&q1, &q2, &y, &crit_mask);

        // --- (5)-(7): TCL.
        let nan = || Tensor::from(f32::NAN).to_device(self.device);
        let (l_tcl, nce, reg, acc) = match (&fwd.tcl, tcl_on) {
            (Some(t), true) => {
                let valid = train(&batch.mask);
                let l1 = self.cfg.l1 as i64;
                let w = self.online.w.as_ref().expect("TCL has W");
                // learner.tcl_weight: L_TCL's gradient into q (so into h
                // and f) at that weight; W and g get it whole.
                let q = if self.cfg.tcl_weight == 1.0 { t.q.shallow_clone() } else { scale_grad(&t.q, self.cfg.tcl_weight) };
                let nce = losses::info_nce_loss(&q.narrow(1, 0, l1), w, &t.k, &valid, &train(&batch.first));
                let reg = losses::regularizer_loss(&q, &t.q_t, &t.k, &t.k_t, &valid);
                let l = losses::tcl_loss(&nce.loss, &reg, self.cfg.alpha);
                (Some(l), nce.loss.detach(), reg.detach(), nce.accuracy)
            }
            _ => (None, nan(), nan(), nan()),
        };

        // --- (3) (SAC: its (7)): actor, every policy_delay updates.
        let mut log_prob: Option<Tensor> = None;
        let (l_actor, bc_lambda) = match (&fwd.actor_feat, actor_on) {
            (Some(feat), true) if sac => {
                let alpha = alpha.as_ref().expect("SAC has a temperature");
                let s = self.online.pi.sample(feat, &noise(ACTOR_NOISE_STREAM, feat));
                let q_pi = self.online.twin().min_detached(&fwd.critic_feat.detach(), &s.action);
                log_prob = Some(s.log_prob.detach());
                if self.algo.behaviour_cloning() {
                    let (l, lambda) = losses::sac_bc_actor_loss(
                        &q_pi,
                        &s.log_prob,
                        alpha,
                        &s.mode,
                        &train(&batch.action),
                        &self.half,
                        &step_mask,
                        self.cfg.bc_alpha,
                    );
                    (Some(l), lambda)
                } else {
                    (Some(losses::sac_actor_loss(&q_pi, &s.log_prob, alpha, &step_mask)), nan())
                }
            }
            (Some(feat), true) => {
                let a_pi = self.online.pi.forward(feat);
                let q_pi = self.online.twin().q1.forward_detached(&fwd.critic_feat.detach(), &a_pi);
                if self.algo.behaviour_cloning() {
                    let (l, lambda) = losses::td3_bc_actor_loss(
                        &q_pi,
                        &a_pi,
                        &train(&batch.action),
                        &self.half,
                        &step_mask,
                        self.cfg.bc_alpha,
                    );
                    (Some(l), lambda)
                } else {
                    (Some(losses::actor_loss(&q_pi, &step_mask)), nan())
                }
            }
            _ => (None, nan()),
        };

        // --- One backward pass of the summed losses.
        let mut total: Option<Tensor> = None;
        let mut add = |l: &Tensor| {
            total = Some(match total.take() {
                Some(t) => t + l,
                None => l.shallow_clone(),
            })
        };
        if losses.critic {
            add(&l_critic);
        }
        if let Some(l) = &l_tcl {
            add(l);
        }
        if let Some(l) = &l_actor {
            add(l);
        }
        let total = total.expect("at least one loss");
        let grads = self.backward(&total, &fwd.manual)?;

        // --- Optimiser steps and EMA.
        let stepped = [arch == Arch::Tcl && (tcl_on || losses.critic), losses.critic, actor_on];
        // All gradients first: a non-finite one rejects the whole update
        // before anything changes.
        let mut norms = [f32::NAN; 3];
        let mut steps: Vec<(usize, Tensor, Tensor)> = Vec::with_capacity(3);
        for (i, grads) in grads.into_iter().enumerate() {
            let Some(g) = grads else { continue };
            if !stepped[i] {
                continue;
            }
            let group = self.groups(false)[i].expect("group with gradients exists");
            let flat = group.flatten_grads(&g);
            norms[i] = flat.norm().double_value(&[]) as f32;
            if !norms[i].is_finite() {
                return Err(LearnerError::NonFinite {
                    what: format!("gradient of the {} group (norm {})", group.name(), norms[i]),
                    update: self.updates,
                });
            }
            steps.push((i, group.flat().shallow_clone(), flat));
        }
        let temperature_grad = match (&self.temperature, &log_prob) {
            (Some(t), Some(lp)) => Some(t.gradient(lp, &step_mask, self.updates)?),
            _ => None,
        };
        for (i, param, flat) in steps {
            let opt = match i {
                ENC => self.opt.encoder.as_mut().expect("encoder optimiser"),
                CRIT => &mut self.opt.critic,
                _ => &mut self.opt.actor,
            };
            opt.step(&param, &flat);
        }
        if let (Some(t), Some(g)) = (self.temperature.as_mut(), &temperature_grad) {
            t.step(g);
        }
        self.update_targets(delay_step);

        let scalars = Tensor::stack(
            &[
                l_critic.detach(),
                l_actor.as_ref().map(|l| l.detach()).unwrap_or_else(nan),
                nce,
                acc,
                reg,
                l_tcl.as_ref().map(|l| l.detach()).unwrap_or_else(nan),
                losses::masked_mean(&q1.detach(), &crit_mask),
                losses::masked_mean(&q2.detach(), &crit_mask),
                losses::masked_mean(&y, &crit_mask),
                bc_lambda.reshape([]),
                alpha.as_ref().map(|a| a.shallow_clone()).unwrap_or_else(nan),
                log_prob.as_ref().map(|lp| -losses::masked_mean(lp, &step_mask)).unwrap_or_else(nan),
            ],
            0,
        );
        let v = Vec::<f32>::try_from(scalars.to_device(Device::Cpu)).map_err(LearnerError::Torch)?;
        let stats = UpdateStats {
            update: self.updates,
            actor_updated: actor_on,
            critic_loss: v[0],
            actor_loss: v[1],
            info_nce: v[2],
            info_nce_accuracy: v[3],
            regularizer: v[4],
            tcl_loss: v[5],
            q1_mean: v[6],
            q2_mean: v[7],
            target_mean: v[8],
            bc_lambda: v[9],
            temperature: v[10],
            entropy: v[11],
            approx_kl: f32::NAN,
            clip_fraction: f32::NAN,
            grad_norm_encoder: norms[ENC],
            grad_norm_critic: norms[CRIT],
            grad_norm_actor: norms[ACT],
        };
        self.updates += 1;
        Ok(stats)
    }

    /// `batch` with its observations normalised by the dataset's statistics
    /// (offline algorithms; others get it back as it is).
    fn normalised(&self, mut batch: Batch) -> Batch {
        if let Some(n) = &self.online.obs_norm {
            batch.obs = n.apply(&batch.obs);
        }
        batch
    }

    /// What the memories read beside z_t over a window: a_{t-1} (zeroed
    /// where `keep` is 0) and, with `learner.memory_deltas`, d_t
    /// ([`nets::DeltaNorm`]; the first frame's change is `first_change` when
    /// the window starts from a stored state); online and target copies
    /// share its scale.
    pub(crate) fn memory_side(&self, prev_action: &Tensor, obs: &Tensor, keep: &Tensor, first_change: Option<&Tensor>) -> Tensor {
        let prev_a = prev_action * keep.unsqueeze(-1);
        match &self.online.delta_norm {
            Some(d) => d.side_input(&prev_a, obs, keep, first_change),
            None => prev_a,
        }
    }

    /// `learner.memory_deltas`: until it is set, sets the scale of d_t
    /// (online and target) to the RMS of the observation changes in
    /// `batch` ([`nets::DeltaNorm::scale_of`]): the first batch that has
    /// two consecutive steps of one episode. A restored learner keeps its
    /// checkpoint's.
    pub(crate) fn fit_delta_scale(&mut self, batch: &Batch) {
        let (Some(o), Some(t)) = (&self.online.delta_norm, &self.target.delta_norm) else { return };
        if self.delta_fitted {
            return;
        }
        let keep = 1.0 - &batch.first;
        if let Some(scale) = nets::DeltaNorm::scale_of(&batch.obs, &keep, &batch.mask) {
            tch::no_grad(|| {
                for n in [o, t] {
                    n.scale.shallow_clone().copy_(&scale);
                }
            });
            self.delta_fitted = true;
        }
    }

    /// The scale of d_t per observation dimension (`learner.memory_deltas`;
    /// ones until it is set).
    pub fn delta_scale(&self) -> Option<Vec<f32>> {
        self.online.delta_norm.as_ref().map(|d| Vec::<f32>::try_from(&d.scale.to_device(Device::Cpu)).expect("f32 scale"))
    }

    /// The scale of d_t once it is set from a batch or restored (None
    /// before, and without `learner.memory_deltas`).
    pub fn fitted_delta_scale(&self) -> Option<Vec<f32>> {
        self.delta_scale().filter(|_| self.delta_fitted)
    }

    /// Sets the observation normalisation of an offline algorithm (online
    /// and target copies) to a dataset's per-dimension mean and std (TD3+BC
    /// adds 1e-3 to the std; pass it so). Refuses other algorithms, wrong
    /// lengths and non-finite or non-positive stds.
    pub fn set_obs_normalisation(&mut self, mean: &[f32], std: &[f32]) -> Result<()> {
        let bad = |reason: String| LearnerError::Config { key: "replay.dataset".into(), value: String::new(), reason };
        let obs = self.dims.obs as usize;
        if mean.len() != obs || std.len() != obs {
            return Err(bad(format!("observation statistics of {} / {} values for {obs} observation dims", mean.len(), std.len())));
        }
        if mean.iter().any(|m| !m.is_finite()) || std.iter().any(|s| !s.is_finite() || *s <= 0.0) {
            return Err(bad("observation statistics must be finite with std > 0".into()));
        }
        let (Some(o), Some(t)) = (&self.online.obs_norm, &self.target.obs_norm) else {
            return Err(bad(format!("{} does not normalise observations (offline algorithms do)", self.algo)));
        };
        let (m, s) = (Tensor::from_slice(mean).to_device(self.device), Tensor::from_slice(std).to_device(self.device));
        tch::no_grad(|| {
            for n in [o, t] {
                n.mean.shallow_clone().copy_(&m);
                n.std.shallow_clone().copy_(&s);
            }
        });
        Ok(())
    }

    /// EMA of the targets: the encoders f', g', h' of (6) with
    /// `encoder_tau` every update (the encoders step every update, and L_R
    /// compares against them every update); critics and actor with `tau`
    /// on delay steps only, as TD3 (W has no target).
    fn update_targets(&self, delay_step: bool) {
        tch::no_grad(|| {
            if let (Some(t), Some(o)) = (&self.target_groups.encoder, &self.online_groups.encoder) {
                let w = o.index_of("W").expect("encoder has W");
                let n = o.prefix_numel(w);
                let _ = t.flat().narrow(0, 0, n).lerp_(&o.flat().narrow(0, 0, n), self.cfg.encoder_tau);
            }
            if delay_step {
                let (t, o) = (&self.target_groups, &self.online_groups);
                let _ = t.critic.flat().shallow_clone().lerp_(o.critic.flat(), self.cfg.tau);
                let _ = t.actor.flat().shallow_clone().lerp_(o.actor.flat(), self.cfg.tau);
            }
        })
    }

    /// TD3+TCL: z = f(o), q = h(z, a_prev), k = g(o, r) online and target.
    fn forward_tcl(&self, batch: &Batch, keep: &Tensor, resets: &[bool], prev_a: &Tensor) -> Forward {
        let (b, tq) = (self.burn_in, batch.t() - self.burn_in);
        let train = |x: &Tensor| x.narrow(1, b, tq);
        let Trunk::Tcl { f, h } = &self.online.trunk else { unreachable!("TCL trunk") };
        let g = self.online.g.as_ref().expect("TCL has g");
        let z = f.forward(&batch.obs);
        let z_leaf = z.detach().set_requires_grad(true);
        let init = self.initial(batch);
        let init = init.as_ref();
        let (hs, trace) = h.lstm.forward_from(&Tensor::cat(&[z.detach(), prev_a.shallow_clone()], 2), keep, resets, init);
        let hs_leaf = hs.narrow(1, b, tq).detach().set_requires_grad(true);
        let q = h.head.forward(&hs_leaf);
        // k_t = g(o_t, r) with r the reward stored with step t (Algorithm 2
        // samples o, a and r at the same indices).
        let (key_obs, key_r) = (train(&batch.obs), train(&batch.reward));
        let k = g.forward(&key_obs, &key_r);
        let (z_t, q_t, k_t) = tch::no_grad(|| {
            let Trunk::Tcl { f: ft, h: ht } = &self.target.trunk else { unreachable!("TCL trunk") };
            let z_t = ft.forward(&batch.obs);
            let (hs_t, _) =
                ht.lstm.forward_from(&Tensor::cat(&[z_t.shallow_clone(), prev_a.shallow_clone()], 2), keep, resets, init);
            let q_t = ht.head.forward(&hs_t.narrow(1, b, tq));
            let k_t = self.target.g.as_ref().expect("TCL has g").forward(&key_obs, &key_r);
            (z_t, q_t, k_t)
        });
        let feat = Tensor::cat(&[train(&z_leaf), q.shallow_clone()], 2);
        let ratio = self.cfg.critic_lr / self.cfg.encoder_lr;
        let critic_feat =
            if ratio != 1.0 && ratio.is_finite() { scale_grad(&feat, ratio) } else { feat.shallow_clone() };
        let feat_t = Tensor::cat(&[train(&z_t), q_t.shallow_clone()], 2);
        Forward {
            critic_feat,
            actor_feat: Some(feat.detach()),
            critic_feat_t: feat_t.shallow_clone(),
            actor_feat_t: feat_t,
            known: None,
            tcl: Some(TclTerms { q, k, q_t, k_t }),
            manual: Manual::Tcl { z, z_leaf, hs_leaf, trace },
        }
    }

    /// td3-lstm: independent encoders and LSTMs over [enc(o_t), a_{t-1}]
    /// for critic and actor.
    fn forward_lstm(&self, batch: &Batch, keep: &Tensor, resets: &[bool], prev_a: &Tensor, actor_on: bool) -> Forward {
        let (b, tq) = (self.burn_in, batch.t() - self.burn_in);
        // The actor's LSTM starts from the acting state when it is stored;
        // the critics' own LSTM, which no actor runs, from zero.
        let run = |t: &Trunk, init: Option<&Tensor>| t.memory().forward(&batch.obs, prev_a, keep, resets, init);
        let init = self.initial(batch);
        let init = init.as_ref();
        let critic = run(self.online.critic_trunk(), None);
        let hc_leaf = critic.hs.narrow(1, b, tq).detach().set_requires_grad(true);
        let actor = actor_on.then(|| {
            let a = run(&self.online.trunk, init);
            let leaf = a.hs.narrow(1, b, tq).detach().set_requires_grad(true);
            (a, leaf)
        });
        let (hc_t, ha_t) = tch::no_grad(|| {
            let hc_t = run(self.target.critic_trunk(), None).hs;
            let ha_t = run(&self.target.trunk, init).hs;
            (hc_t.narrow(1, b, tq), ha_t.narrow(1, b, tq))
        });
        Forward {
            critic_feat: hc_leaf.shallow_clone(),
            actor_feat: actor.as_ref().map(|(_, l)| l.shallow_clone()),
            critic_feat_t: hc_t,
            actor_feat_t: ha_t,
            known: None,
            tcl: None,
            manual: Manual::Lstm { critic, hc_leaf, actor },
        }
    }

    /// td3 (fc): a stack of the last 3 frames (observations, or the codes
    /// of each side's own image encoder).
    fn forward_fc(&self, batch: &Batch, keep: &Tensor, actor_on: bool) -> Forward {
        let (b, tq) = (self.burn_in, batch.t() - self.burn_in);
        // Without image encoders the stack has no parameters: one for all four.
        let shared = (!self.dims.image).then(|| nets::frame_stack(&batch.obs, keep).narrow(1, b, tq));
        let stack = |t: &Trunk| match &shared {
            Some(s) => s.shallow_clone(),
            None => nets::frame_stack(&t.frames(&batch.obs), keep).narrow(1, b, tq),
        };
        let known = nets::stack_known(&batch.first).narrow(1, b, tq);
        let (critic_feat_t, actor_feat_t) =
            tch::no_grad(|| (stack(self.target.critic_trunk()), stack(&self.target.trunk)));
        Forward {
            critic_feat: stack(self.online.critic_trunk()),
            actor_feat: actor_on.then(|| stack(&self.online.trunk)),
            critic_feat_t,
            actor_feat_t,
            known: Some(known),
            tcl: None,
            manual: Manual::None,
        }
    }

    /// Gradients of `total` for every entry of every online group:
    /// autograd for the MLPs (and the LSTM outputs / z as leaves), then
    /// the LSTMs by hand, then f from dz.
    pub(crate) fn backward(&self, total: &Tensor, manual: &Manual) -> Result<[Option<Vec<Option<Tensor>>>; 3]> {
        let groups = self.groups(false);
        let mut inputs: Vec<Tensor> = Vec::new();
        let mut slots: Vec<(usize, usize)> = Vec::new();
        for (gi, g) in groups.iter().enumerate() {
            let Some(g) = g else { continue };
            for (ei, t) in g.tensors().iter().enumerate() {
                if self.autograd[gi][ei] {
                    inputs.push(t.shallow_clone());
                    slots.push((gi, ei));
                }
            }
        }
        let leaves: Vec<Tensor> = match manual {
            Manual::None => vec![],
            Manual::Tcl { z_leaf, hs_leaf, .. } => vec![z_leaf.shallow_clone(), hs_leaf.shallow_clone()],
            Manual::Lstm { hc_leaf, actor, .. } => {
                let mut v = vec![hc_leaf.shallow_clone()];
                if let Some((_, ha)) = actor {
                    v.push(ha.shallow_clone());
                }
                v
            }
        };
        let n_params = inputs.len();
        inputs.extend(leaves.iter().map(|l| l.shallow_clone()));
        let mut out = Tensor::f_run_backward(&[total], &inputs, false, false)?;
        let leaf_grads: Vec<Tensor> = out.split_off(n_params);
        let mut grads: [Option<Vec<Option<Tensor>>>; 3] =
            [0, 1, 2].map(|i| groups[i].map(|g| (0..g.entries().len()).map(|_| None).collect()));
        for ((gi, ei), g) in slots.into_iter().zip(out) {
            if g.defined() {
                grads[gi].as_mut().unwrap()[ei] = Some(g);
            }
        }
        let or_zeros = |g: &Tensor, like: &Tensor| if g.defined() { g.shallow_clone() } else { like.zeros_like() };
        let mut put = |gi: usize, name: &str, t: Tensor| {
            let idx = groups[gi].and_then(|g| g.index_of(name)).unwrap_or_else(|| panic!("no parameter {name}"));
            grads[gi].as_mut().unwrap()[idx] = Some(t);
        };
        match manual {
            Manual::None => {}
            Manual::Tcl { z, z_leaf, hs_leaf, trace } => {
                let Trunk::Tcl { f, h } = &self.online.trunk else { unreachable!() };
                let d_hs = or_zeros(&leaf_grads[1], hs_leaf);
                let lg = h.lstm.backward(trace, &d_hs, self.burn_in, true);
                put(ENC, "h.lstm.w_ih", lg.w_ih);
                put(ENC, "h.lstm.w_hh", lg.w_hh);
                put(ENC, "h.lstm.b", lg.b);
                let dz = or_zeros(&leaf_grads[0], z_leaf) + lg.x.expect("dx").narrow(2, 0, self.dims.z);
                let enc = groups[ENC].expect("TCL has an encoder group");
                for (name, g) in nets::encoder_gradients(enc, "f.", f, z, &dz)? {
                    put(ENC, &name, g);
                }
            }
            Manual::Lstm { critic, hc_leaf, actor } => {
                let crit = groups[CRIT].expect("critic group");
                let m = self.online.critic_trunk().memory();
                for (name, g) in m.gradients(crit, critic, &or_zeros(&leaf_grads[0], hc_leaf), self.burn_in)? {
                    put(CRIT, &name, g);
                }
                if let Some((fwd, ha_leaf)) = actor {
                    let act = groups[ACT].expect("actor group");
                    let m = self.online.trunk.memory();
                    for (name, g) in m.gradients(act, fwd, &or_zeros(&leaf_grads[1], ha_leaf), self.burn_in)? {
                        put(ACT, &name, g);
                    }
                }
            }
        }
        Ok(grads)
    }

    /// (name, shape) of the acting network's tensors, in snapshot order —
    /// equal to [`crate::ActingNet::layout`] for the same config.
    pub fn acting_layout(&self) -> Vec<(String, Vec<i64>)> {
        let g = &self.online_groups;
        let mut v = match &g.encoder {
            Some(e) => e.layout()[..g.trunk_len].to_vec(),
            None => vec![],
        };
        v.extend(g.actor.layout());
        v
    }

    /// [`proto::wire::layout_hash`] of [`Learner::acting_layout`].
    pub fn acting_layout_hash(&self) -> u64 {
        layout_hash(&self.acting_layout())
    }

    /// The acting networks (trunk, pi) as one flat f32 vector, from the EMA
    /// targets or the online networks; loads into [`crate::ActingNet::load_flat`].
    pub fn acting_snapshot(&self, source: SnapshotSource) -> Vec<f32> {
        let g = match source {
            SnapshotSource::Ema => &self.target_groups,
            SnapshotSource::Online => &self.online_groups,
        };
        let flat = match &g.encoder {
            Some(e) => {
                Tensor::cat(&[e.flat().narrow(0, 0, e.prefix_numel(g.trunk_len)), g.actor.flat().shallow_clone()], 0)
            }
            None => g.actor.flat().shallow_clone(),
        };
        Vec::<f32>::try_from(flat.to_device(Device::Cpu)).expect("f32 snapshot")
    }

    /// The deterministic actions pi chooses at every frame of each window
    /// of `batch` (`[N, T, act]`), with the recurrent state reset where
    /// `first` is set — what [`crate::ActingNet::act_step`] gives when fed the
    /// same frames one by one.
    pub fn window_actions(&self, batch: &Batch, source: SnapshotSource) -> Result<Tensor> {
        batch.validate(batch.t(), self.dims.obs, self.dims.act, self.state_dim())?;
        let b = self.normalised(batch.to_device(self.device));
        let nets = match source {
            SnapshotSource::Ema => &self.target,
            SnapshotSource::Online => &self.online,
        };
        let keep = 1.0 - &b.first;
        let resets = reset_steps(&keep);
        let prev_a = self.memory_side(&b.prev_action, &b.obs, &keep, self.stored_change(&b).as_ref());
        let init = self.initial(&b);
        Ok(tch::no_grad(|| match &nets.trunk {
            Trunk::Tcl { f, h } => {
                let z = f.forward(&b.obs);
                let (hs, _) = h.lstm.forward_from(&Tensor::cat(&[z.shallow_clone(), prev_a], 2), &keep, &resets, init.as_ref());
                nets.pi.forward(&Tensor::cat(&[z, h.head.forward(&hs)], 2))
            }
            Trunk::Lstm(m) => nets.pi.forward(&m.forward(&b.obs, &prev_a, &keep, &resets, init.as_ref()).hs),
            Trunk::Fc { .. } => nets.pi.forward(&nets::frame_stack(&nets.trunk.frames(&b.obs), &keep)),
        }))
    }

    /// Every online, target and optimiser tensor by a unique name (for
    /// checkpoints and bit-exact comparisons).
    pub fn state_tensors(&self) -> Vec<(String, Tensor)> {
        let mut v = Vec::new();
        let opts = [self.opt.encoder.as_ref(), Some(&self.opt.critic), Some(&self.opt.actor)];
        for (gi, (o, t)) in self.groups(false).into_iter().zip(self.groups(true)).enumerate() {
            let (Some(o), Some(t)) = (o, t) else { continue };
            let adam = opts[gi].expect("optimiser per group");
            for (e, (ot, tt)) in o.entries().iter().zip(o.tensors().iter().zip(t.tensors())) {
                let narrow = |x: &Tensor| x.narrow(0, e.offset, e.numel).view(e.shape.as_slice());
                v.push((format!("online/{}/{}", o.name(), e.name), ot.detach()));
                v.push((format!("target/{}/{}", o.name(), e.name), tt.detach()));
                v.push((format!("adam_m/{}/{}", o.name(), e.name), narrow(&adam.m)));
                v.push((format!("adam_v/{}/{}", o.name(), e.name), narrow(&adam.v)));
            }
        }
        if let Some(t) = &self.temperature {
            v.extend(t.state_tensors());
        }
        v
    }

    /// Named parameters of the online groups (`group/name` -> tensor), for tests.
    pub fn online_params(&self) -> HashMap<String, Tensor> {
        let mut m = HashMap::new();
        for g in self.groups(false).into_iter().flatten() {
            for (e, t) in g.entries().iter().zip(g.tensors()) {
                m.insert(format!("{}/{}", g.name(), e.name), t.detach().copy());
            }
        }
        m
    }

    /// Named parameters of the target groups, for tests.
    pub fn target_params(&self) -> HashMap<String, Tensor> {
        let mut m = HashMap::new();
        for g in self.groups(true).into_iter().flatten() {
            for (e, t) in g.entries().iter().zip(g.tensors()) {
                m.insert(format!("{}/{}", g.name(), e.name), t.detach().copy());
            }
        }
        m
    }
}
