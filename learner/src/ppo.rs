//! PPO (Schulman et al. 2017) inside the actor-learner system. A batch is N
//! whole episodes, each from its first step (the replay's on-policy queue,
//! `replay::on_policy`), acted by recent snapshots whose log pi(a|o) came
//! with every step. One [`Learner::update`] on it:
//!
//! 1. V of every frame from the value net as it is, then GAE(lambda)
//!    advantages and returns ([`losses::gae`]); advantages normalised over
//!    the batch's steps;
//! 2. `ppo_epochs` passes, each over the episodes shuffled into
//!    `ppo_minibatches` minibatches; per minibatch one optimiser step on the
//!    clipped surrogate ([`losses::ppo_clip_loss`], the ratio against the
//!    stored behaviour log-probability), the value loss
//!    ([`losses::value_loss`]) weighted by `value_coef`, minus
//!    `entropy_coef` times the Gaussian entropy; the gradients of actor and
//!    value net clipped to a global norm of `max_grad_norm`.
//!
//! The values come from the learner, not from the actors: they are exact
//! for the value net being trained (the actors' would lag by up to
//! `max_policy_lag` snapshots), and the snapshots stay the policy alone.
//! ppo-lstm runs its actor LSTM and the value net's LSTM over whole
//! episodes from a zero state, as acting did, and differentiates them by
//! hand like the other LSTM algorithms.

use crate::batch::Batch;
use crate::error::{LearnerError, Result};
use crate::layers::gaussian_entropy;
use crate::learner::{Learner, Losses, Manual, UpdateStats, ACT, CRIT};
use crate::losses::{self, masked_mean};
use crate::lstm::reset_steps;
use crate::nets::{self, Arch, Trunk};
use crate::rng::SplitMix64;
use tch::{Device, Kind, Tensor};

/// Stream ids of the minibatch shuffles.
const SHUFFLE_STREAM: u64 = 5 << 60;

/// Sums of a minibatch's figures.
#[derive(Default)]
struct Sums {
    policy: f64,
    value: f64,
    entropy: f64,
    approx_kl: f64,
    clip_fraction: f64,
    grad_critic: f64,
    grad_actor: f64,
    steps: f64,
}

impl Learner {
    pub(crate) fn update_ppo(&mut self, batch: &Batch, losses: Losses) -> Result<UpdateStats> {
        let t_len = self.window();
        batch.validate(t_len, self.dims.obs, self.dims.act, self.state_dim())?;
        if !(losses.critic || losses.actor) {
            return Err(LearnerError::Config {
                key: "losses".into(),
                value: format!("{losses:?}"),
                reason: "a PPO update needs the policy or the value loss".into(),
            });
        }
        let b = batch.to_device(self.device);
        self.fit_delta_scale(&b);
        let n = b.n();
        let tq = t_len - 1;
        let step_mask = b.mask.narrow(1, 0, tq);
        let (adv, ret, v_mean) = tch::no_grad(|| {
            let all = Tensor::arange(n, (Kind::Int64, self.device));
            let (_, critic_feat, _) = self.ppo_features(&b, &all, false);
            let v = self.online.value.as_ref().expect("PPO has a value net").forward(&critic_feat).squeeze_dim(-1);
            let (adv, ret) = losses::gae(&b.reward, &v, &b.terminated, &b.truncated, &b.mask, self.cfg.gamma, self.cfg.gae_lambda);
            (adv, ret, masked_mean(&v.narrow(1, 0, tq), &step_mask))
        });
        let mean = masked_mean(&adv, &step_mask);
        let std = masked_mean(&(&adv - &mean).square(), &step_mask).sqrt();
        let adv = (adv - mean) / (std + 1e-8) * &step_mask;

        let epochs = self.cfg.ppo_epochs as u64;
        let per = (n as usize).div_ceil(self.cfg.ppo_minibatches.min(n as usize));
        let mut sums = Sums::default();
        for epoch in 0..epochs {
            let mut rng = SplitMix64::new(self.seed, SHUFFLE_STREAM.wrapping_add(self.updates * epochs + epoch));
            let mut order: Vec<i64> = (0..n).collect();
            for i in (1..order.len()).rev() {
                order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
            }
            for rows in order.chunks(per) {
                let idx = Tensor::from_slice(rows).to_device(self.device);
                self.ppo_minibatch(&b, &idx, &adv, &ret, losses, &mut sums)?;
            }
        }
        let k = sums.steps.max(1.0);
        let opt_nan = |on: bool, v: f64| if on { (v / k) as f32 } else { f32::NAN };
        let stats = UpdateStats {
            update: self.updates,
            actor_updated: losses.actor,
            critic_loss: opt_nan(losses.critic, sums.value),
            actor_loss: opt_nan(losses.actor, sums.policy),
            info_nce: f32::NAN,
            info_nce_accuracy: f32::NAN,
            regularizer: f32::NAN,
            tcl_loss: f32::NAN,
            q1_mean: v_mean.double_value(&[]) as f32,
            q2_mean: f32::NAN,
            target_mean: masked_mean(&ret, &step_mask).double_value(&[]) as f32,
            bc_lambda: f32::NAN,
            temperature: f32::NAN,
            entropy: (sums.entropy / k) as f32,
            approx_kl: (sums.approx_kl / k) as f32,
            clip_fraction: (sums.clip_fraction / k) as f32,
            grad_norm_encoder: f32::NAN,
            grad_norm_critic: opt_nan(losses.critic, sums.grad_critic),
            grad_norm_actor: opt_nan(losses.actor, sums.grad_actor),
        };
        self.updates += 1;
        Ok(stats)
    }

    /// The actor's and the value net's features `[n, T, .]` of the windows
    /// `rows` of `b`, and what the hand-written LSTM backward needs (`grad`:
    /// the LSTM outputs become leaves to differentiate).
    fn ppo_features(&self, b: &Batch, rows: &Tensor, grad: bool) -> (Tensor, Tensor, Manual) {
        let sel = |x: &Tensor| x.index_select(0, rows);
        let (obs, keep) = (sel(&b.obs), 1.0 - sel(&b.first));
        match self.algo.arch() {
            Arch::Fc => {
                if !self.dims.image {
                    // No encoders: one parameter-free stack for both.
                    let s = nets::frame_stack(&obs, &keep);
                    return (s.shallow_clone(), s, Manual::None);
                }
                let stack = |t: &Trunk| nets::frame_stack(&t.frames(&obs), &keep);
                (stack(&self.online.trunk), stack(self.online.critic_trunk()), Manual::None)
            }
            Arch::Lstm => {
                let resets = reset_steps(&keep);
                let prev_a = self.memory_side(&sel(&b.prev_action), &obs, &keep, None);
                let run = |t: &Trunk| t.memory().forward(&obs, &prev_a, &keep, &resets, None);
                let (critic, actor) = (run(self.online.critic_trunk()), run(&self.online.trunk));
                let leaf = |h: &Tensor| if grad { h.detach().set_requires_grad(true) } else { h.shallow_clone() };
                let (hc, ha) = (leaf(&critic.hs), leaf(&actor.hs));
                let manual = Manual::Lstm { critic, hc_leaf: hc.shallow_clone(), actor: Some((actor, ha.shallow_clone())) };
                (ha, hc, manual)
            }
            Arch::Tcl => unreachable!("no PPO with the TCL encoder"),
        }
    }

    /// One optimiser step on the episodes `rows`.
    fn ppo_minibatch(&mut self, b: &Batch, rows: &Tensor, adv: &Tensor, ret: &Tensor, losses: Losses, sums: &mut Sums) -> Result<()> {
        let sel = |x: &Tensor| x.index_select(0, rows);
        let tq = b.t() - 1;
        let mask = sel(&b.mask).narrow(1, 0, tq);
        let (actor_feat, critic_feat, manual) = self.ppo_features(b, rows, true);
        let af = actor_feat.narrow(1, 0, tq);
        let pi = &self.online.pi;
        let (mean, log_std) = pi.gaussian(&af);
        let log_prob = pi.log_prob_of(&mean, &log_std, &sel(&b.action).narrow(1, 0, tq));
        let behaviour = sel(&b.log_prob).narrow(1, 0, tq);
        let (l_pi, ratio) = losses::ppo_clip_loss(&log_prob, &behaviour, &sel(adv), self.cfg.ppo_clip, &mask);
        let entropy = masked_mean(&gaussian_entropy(&log_std), &mask);
        let value = self.online.value.as_ref().expect("PPO has a value net").forward(&critic_feat.narrow(1, 0, tq)).squeeze_dim(-1);
        let l_v = losses::value_loss(&value, &sel(ret), &mask);
        let zero = || Tensor::zeros([], (Kind::Float, self.device));
        let policy_part = if losses.actor { &l_pi - &entropy * self.cfg.entropy_coef } else { zero() };
        let value_part = if losses.critic { &l_v * self.cfg.value_coef } else { zero() };
        let grads = self.backward(&(policy_part + value_part), &manual)?;
        let groups = self.groups(false);
        let mut flats: Vec<(usize, Tensor)> = Vec::with_capacity(2);
        for (i, on) in [(CRIT, losses.critic), (ACT, losses.actor)] {
            let (Some(g), Some(grad)) = (groups[i], grads[i].as_ref()) else { continue };
            if on {
                flats.push((i, g.flatten_grads(grad)));
            }
        }
        let norms: Vec<f64> = flats.iter().map(|(_, f)| f.norm().double_value(&[])).collect();
        let total = norms.iter().map(|x| x * x).sum::<f64>().sqrt();
        if !total.is_finite() {
            return Err(LearnerError::NonFinite { what: format!("PPO gradient (global norm {total})"), update: self.updates });
        }
        let max = self.cfg.max_grad_norm;
        let scale = if max > 0.0 && total > max { max / (total + 1e-6) } else { 1.0 };
        for ((i, flat), norm) in flats.into_iter().zip(&norms) {
            let param = self.groups(false)[i].expect("group").flat().shallow_clone();
            let opt = if i == CRIT { &mut self.opt.critic } else { &mut self.opt.actor };
            opt.step(&param, &(flat * scale));
            if i == CRIT {
                sums.grad_critic += norm;
            } else {
                sums.grad_actor += norm;
            }
        }
        let scalar = |x: &Tensor| x.to_device(Device::Cpu).double_value(&[]);
        let (ratio, log_ratio) = (ratio.detach(), (&log_prob - &behaviour).detach());
        sums.policy += scalar(&l_pi);
        sums.value += scalar(&l_v);
        sums.entropy += scalar(&entropy);
        sums.approx_kl += scalar(&masked_mean(&((&ratio - 1.0) - log_ratio), &mask));
        sums.clip_fraction += scalar(&masked_mean(&(&ratio - 1.0).abs().gt(self.cfg.ppo_clip).to_kind(Kind::Float), &mask));
        sums.steps += 1.0;
        Ok(())
    }
}
