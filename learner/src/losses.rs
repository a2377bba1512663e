//! The losses of TD3+TCL, one function per equation of the paper.
//!
//! Shapes: `N` windows; the training part of a window has `Tq = L1 + L2`
//! steps (burn-in already cut off). Masks are f32 0/1 and every mean is over
//! the masked-in elements only (0 if there are none).

use crate::precision::{add_bmm, bmm_into, full, low, products};
use tch::{Kind, Tensor};

/// Value used for masked-out logits (finite, so an all-masked row stays finite).
const MASKED_LOGIT: f64 = -1e9;

/// Mean of `x` over the elements where `mask` is 1 (0 where none is).
pub fn masked_mean(x: &Tensor, mask: &Tensor) -> Tensor {
    (x * mask).sum(Kind::Float) / mask.sum(Kind::Float).clamp_min(1.0)
}

/// What (5) returns besides the loss.
pub struct InfoNce {
    /// L_C, a scalar.
    pub loss: Tensor,
    /// Top-1 accuracy of picking the positive among the candidates, a scalar.
    pub accuracy: Tensor,
    /// Number of (query, positive) pairs that entered the loss, a scalar.
    pub pairs: Tensor,
}

/// The candidate keys of every (offset, query step) as `[L2, L1, N, d_k]`
/// strided views: `out[l-1, t, m] = k[m, t + l]`.
fn future(x: &Tensor, l1: i64) -> Tensor {
    let len = x.size()[1];
    // [N, L1+L2-1, ..] -> unfold time: [N, L2, .., L1]
    let u = x.narrow(1, 1, len - 1).unfold(1, l1, 1);
    if u.dim() == 4 {
        u.permute([1, 3, 0, 2])
    } else {
        u.permute([1, 2, 0])
    }
}

/// Equation (5), the InfoNCE loss L_C with the log-bilinear score q^T W k.
///
/// Queries are the steps `t in 0..L1` of the training part (`q [N, L1, d_q]`),
/// keys all its steps (`k [N, L1+L2, d_k]`). The positive of query (n, t) at
/// offset `l in 1..=L2` is k[n, t+l]; its candidates are the keys k[m, t+l]
/// of every window m of the batch (N-1 negatives). Keys of invalid steps are
/// no candidates; a pair enters the loss only if both steps are valid and
/// no episode starts in (t, t+l] (it does not cross an episode end).
///
/// The returned loss is differentiable in q, W and k like an autograd loss.
/// Internally the scores are processed one offset l at a time (`[L1, N, N]`
/// instead of `[L2, L1, N, N]` at once, so the working set stays in cache),
/// the key mask enters the score GEMM as an extra column (0 or -1e9), and
/// the gradients follow from the softmax P in closed form:
/// `d(qW)_n = w_n (P k - k_n)` and `dk_m = sum_n w_n P_nm (qW)_n - w_m (qW)_m`
/// with pair weights w; they reach q, W and k through the graph of `q W`
/// and `k`.
pub fn info_nce_loss(q: &Tensor, w: &Tensor, k: &Tensor, valid: &Tensor, first: &Tensor) -> InfoNce {
    let l1 = q.size()[1];
    let tq = k.size()[1];
    assert!(tq > l1, "keys must extend past the queries");
    let l2 = tq - l1;
    let dev = q.device();
    let (pair, _) = info_nce_pairs(valid, first, l1);
    let pairs = pair.sum(Kind::Float);
    let weight = (&pair / pairs.clamp_min(1.0)).unsqueeze(-1); // [L2, L1, N, 1]
    let (qw_grad, k_grad, loss_sum, hits) = tch::no_grad(|| {
        let qw = q.detach().matmul(&w.detach()).transpose(0, 1).contiguous(); // [L1, N, dk]
        let dk = qw.size()[2];
        let ones = Tensor::ones([l1, qw.size()[1], 1], (Kind::Float, dev));
        let qw_aug = Tensor::cat(&[qw.shallow_clone(), ones], 2);
        // Keys, time-major, with the mask bias column: [Tq, N, dk + 1].
        let bias = (valid.transpose(0, 1).unsqueeze(-1) - 1.0) * (-MASKED_LOGIT);
        let keys_tm = Tensor::cat(&[k.detach().transpose(0, 1), bias], 2).contiguous();
        let mut qw_grad = qw.zeros_like();
        let k_grad = Tensor::zeros([tq, qw.size()[1], dk], (Kind::Float, dev));
        let mut loss_sum = Tensor::zeros([], (Kind::Float, dev));
        let mut hits = Tensor::zeros([], (Kind::Float, dev));
        // Work buffers reused across offsets; scores and probabilities in
        // the products' format (bf16 as under autocast, else f32).
        let n = qw.size()[1];
        let pk = products();
        let s = Tensor::empty([l1, n, n], (pk, dev));
        let p = Tensor::empty([l1, n, n], (pk, dev));
        let row_max = Tensor::empty([l1, n], (pk, dev));
        let mut tmp = Tensor::empty([l1, n, dk], (Kind::Float, dev));
        let wqw = Tensor::empty([l1, n, dk], (Kind::Float, dev));
        // Operands of the score products in the products' format, cast once.
        let (qw_aug, keys_low) = (low(&qw_aug), low(&keys_tm));
        for l in 1..=l2 {
            let keys = keys_low.narrow(0, l, l1); // keys[t, m] = (k[m, t + l], bias)
            let (keys_k_low, keys_k) = (keys.narrow(2, 0, dk), keys_tm.narrow(0, l, l1).narrow(2, 0, dk));
            let _ = qw_aug.bmm_out(&s, &keys.transpose(1, 2)); // [L1, N, N], masked keys at -1e9
            let (pair_l, w_l) = (pair.get(l - 1), weight.get(l - 1));
            let _ = s.amax_out(&row_max, [-1], false);
            hits += (s.diagonal(0, 1, 2).ge_tensor(&row_max).to_kind(Kind::Float) * &pair_l).sum(Kind::Float);
            // One pass for P; the loss needs log P on the diagonal only
            // (floored at the smallest normal f32: a pair whose positive
            // underflows counts 87.3, its gradient stays exact).
            let _ = s.internal_softmax_out(&p, -1, false);
            let log_pos = full(&p.diagonal(0, 1, 2)).clamp_min(f32::MIN_POSITIVE as f64).log();
            loss_sum -= (log_pos * &pair_l).sum(Kind::Float);
            bmm_into(&tmp, &p, &keys_k_low);
            tmp -= &keys_k;
            tmp *= &w_l;
            qw_grad += &tmp;
            let _ = qw.mul_out(&wqw, &w_l);
            let mut kg = k_grad.narrow(0, l, l1);
            add_bmm(&mut kg, &p.transpose(1, 2), &wqw);
            kg -= &wqw;
        }
        (qw_grad, k_grad.transpose(0, 1), loss_sum, hits)
    });
    let loss_value = loss_sum / pairs.clamp_min(1.0);
    let accuracy = hits / pairs.clamp_min(1.0);
    // Value = loss_value; gradient = qw_grad through q W, k_grad into k.
    let through_qw = (q.matmul(w).transpose(0, 1) * qw_grad).sum(Kind::Float);
    let through_k = (k * k_grad).sum(Kind::Float);
    let loss = loss_value + (&through_qw - through_qw.detach()) + (&through_k - through_k.detach());
    InfoNce { loss, accuracy, pairs }
}

/// The (query, positive) pairs of (5) that enter the loss, `[L2, L1, N]`
/// (0/1), and which candidate keys are valid, `[L2, L1, N]`:
/// `pair[l-1, t, n]` for query (n, t) and positive (n, t+l).
pub fn info_nce_pairs(valid: &Tensor, first: &Tensor, l1: i64) -> (Tensor, Tensor) {
    let episode = first.cumsum(1, Kind::Float);
    let key_valid = future(valid, l1);
    let q_valid = valid.narrow(1, 0, l1).transpose(0, 1).unsqueeze(0);
    let same = future(&episode, l1).eq_tensor(&episode.narrow(1, 0, l1).transpose(0, 1).unsqueeze(0));
    (&key_valid * q_valid * same.to_kind(Kind::Float), key_valid)
}

/// Equation (6), the regulariser L_R: squared distance of the query and key
/// to those of the EMA target encoders h'(f'(.)) and g', divided by d_q and
/// d_k, averaged over valid steps. `q*, k*`: `[N, Tq, d]`, `valid [N, Tq]`.
pub fn regularizer_loss(q: &Tensor, q_target: &Tensor, k: &Tensor, k_target: &Tensor, valid: &Tensor) -> Tensor {
    let d_q = q.size()[2] as f64;
    let d_k = k.size()[2] as f64;
    let dq = (q - q_target.detach()).square().sum_dim_intlist(-1, false, Kind::Float) / d_q;
    let dk = (k - k_target.detach()).square().sum_dim_intlist(-1, false, Kind::Float) / d_k;
    masked_mean(&(dq + dk), valid)
}

/// Equation (7): L_TCL = L_C + alpha L_R.
pub fn tcl_loss(contrastive: &Tensor, regularizer: &Tensor, alpha: f64) -> Tensor {
    contrastive + regularizer * alpha
}

/// The clipped target-policy smoothing noise epsilon of (2), in action
/// units: `clip(sigma * n, -c, c) * half_range` from standard normal
/// samples `n` (`[.., act]`).
pub fn target_policy_noise(std_normal: &Tensor, sigma: f64, clip: f64, half: &Tensor) -> Tensor {
    (std_normal * sigma).clamp(-clip, clip) * half
}

/// The target of (1)-(2): `r + gamma (1 - terminated) y` where
/// `y = min_i Q'_i(o_{t+1}, pi'(o_{t+1}) + eps)` is given. Truncated steps
/// bootstrap (only `terminated` cuts the return).
pub fn td_target(reward: &Tensor, terminated: &Tensor, gamma: f64, next_min_q: &Tensor) -> Tensor {
    reward + (1.0 - terminated) * next_min_q * gamma
}

/// Equation (1) for both critics: the sum over i of the masked mean of
/// `(Q_i(o_t, a_t) - target)^2`.
pub fn critic_loss(q1: &Tensor, q2: &Tensor, target: &Tensor, mask: &Tensor) -> Tensor {
    let y = target.detach();
    masked_mean(&(q1 - &y).square(), mask) + masked_mean(&(q2 - &y).square(), mask)
}

/// Equation (3): the actor maximises Q1(o_t, pi(o_t)), so the loss is its
/// negated masked mean. `q_pi` must come from a critic whose weights are
/// cut from the graph.
pub fn actor_loss(q_pi: &Tensor, mask: &Tensor) -> Tensor {
    -masked_mean(q_pi, mask)
}

/// TD3+BC's actor loss: `-lambda mean Q1(o, pi(o)) + mean |pi(o) - a|^2`
/// with `lambda = bc_alpha / mean |Q1|` (not differentiated) and actions
/// measured in half-ranges. Returns (loss, lambda).
pub fn td3_bc_actor_loss(
    q_pi: &Tensor,
    pi: &Tensor,
    action: &Tensor,
    half: &Tensor,
    mask: &Tensor,
    bc_alpha: f64,
) -> (Tensor, Tensor) {
    let (lambda, bc) = behaviour_cloning_terms(q_pi, pi, action, half, mask, bc_alpha);
    (-masked_mean(q_pi, mask) * &lambda + bc, lambda)
}

/// What the BC losses share: TD3+BC's `lambda = bc_alpha / mean |Q|` (not
/// differentiated) and the cloning term, the mean squared distance of the
/// policy's action to the dataset's in half-ranges. Returns (lambda, term).
fn behaviour_cloning_terms(q: &Tensor, policy_action: &Tensor, action: &Tensor, half: &Tensor, mask: &Tensor, bc_alpha: f64) -> (Tensor, Tensor) {
    let lambda = (bc_alpha / masked_mean(&q.abs(), mask).clamp_min(1e-6)).detach();
    let bc = ((policy_action - action) / half).square().mean_dim(-1, false, Kind::Float);
    (lambda, masked_mean(&bc, mask))
}

/// SAC's soft state value of the next step inside the target of its
/// critic loss (Haarnoja et al. 2018b, eqs. (3) and (5)):
/// `min_i Q'_i(o', a') - alpha log pi(a'|o')` for `a' ~ pi(.|o')`; the
/// target is then [`td_target`] of it.
pub fn soft_value(next_min_q: &Tensor, next_log_prob: &Tensor, temperature: &Tensor) -> Tensor {
    next_min_q - temperature * next_log_prob
}

/// SAC's policy loss (Haarnoja et al. 2018b, eq. (7)):
/// `mean [alpha log pi(a|o) - min_i Q_i(o, a)]` for a reparameterised
/// `a ~ pi(.|o)`. `min_q_pi` must come from critics whose weights are cut
/// from the graph; the temperature is not differentiated.
pub fn sac_actor_loss(min_q_pi: &Tensor, log_prob: &Tensor, temperature: &Tensor, mask: &Tensor) -> Tensor {
    masked_mean(&(log_prob * temperature.detach() - min_q_pi), mask)
}

/// SAC+BC's actor loss: SAC's (7) weighted by `lambda = bc_alpha / mean
/// |Q|` (TD3+BC's normalisation, not differentiated) plus the squared
/// distance of the policy's mode to the dataset action in half-ranges.
/// Returns (loss, lambda).
#[allow(clippy::too_many_arguments)]
pub fn sac_bc_actor_loss(
    min_q_pi: &Tensor,
    log_prob: &Tensor,
    temperature: &Tensor,
    mode: &Tensor,
    action: &Tensor,
    half: &Tensor,
    mask: &Tensor,
    bc_alpha: f64,
) -> (Tensor, Tensor) {
    let (lambda, bc) = behaviour_cloning_terms(min_q_pi, mode, action, half, mask, bc_alpha);
    (sac_actor_loss(min_q_pi, log_prob, temperature, mask) * &lambda + bc, lambda)
}

/// SAC's temperature loss (Haarnoja et al. 2018b, eq. (18)) in log alpha:
/// `-mean [log_alpha (log pi(a|o) + H)]` with the target entropy H; its
/// gradient raises alpha while the policy's entropy `-log pi` is below H.
pub fn temperature_loss(log_alpha: &Tensor, log_prob: &Tensor, target_entropy: f64, mask: &Tensor) -> Tensor {
    -masked_mean(&(log_alpha * (log_prob.detach() + target_entropy)), mask)
}

/// GAE(lambda) (Schulman et al. 2016, eqs. (11)-(16)) over windows `[N, T]`:
/// `delta_t = r_t + gamma (1 - terminated_t) V_{t+1} - V_t` and
/// `A_t = delta_t + gamma lambda (1 - done_t) A_{t+1}`, done = terminated or
/// truncated. A truncated step bootstraps from V of the frame after it
/// (its final observation); a terminated one does not; the recursion stops
/// at either. Returns (advantages, returns = A + V) for steps `0..T-1`
/// (`[N, T-1]`), zero where `mask` is 0.
pub fn gae(
    reward: &Tensor,
    value: &Tensor,
    terminated: &Tensor,
    truncated: &Tensor,
    mask: &Tensor,
    gamma: f64,
    lambda: f64,
) -> (Tensor, Tensor) {
    let t_len = value.size()[1];
    let done = terminated.maximum(truncated);
    let mut next_adv = value.select(1, 0).zeros_like();
    let mut out = Vec::with_capacity((t_len - 1) as usize);
    for t in (0..t_len - 1).rev() {
        let not_term = 1.0 - terminated.select(1, t);
        let delta = reward.select(1, t) + value.select(1, t + 1) * not_term * gamma - value.select(1, t);
        let a: Tensor = (delta + (1.0 - done.select(1, t)) * &next_adv * (gamma * lambda)) * mask.select(1, t);
        out.push(a.shallow_clone());
        next_adv = a;
    }
    out.reverse();
    let adv = Tensor::stack(&out, 1);
    let ret = (&adv + value.narrow(1, 0, t_len - 1)) * mask.narrow(1, 0, t_len - 1);
    (adv, ret)
}

/// PPO's clipped surrogate objective (Schulman et al. 2017, eq. (7)) as a
/// loss: `-mean min(r A, clip(r, 1 - eps, 1 + eps) A)` with the probability
/// ratio `r = exp(log_prob - behaviour_log_prob)`, its log bounded to
/// +-20 so that a near-deterministic policy cannot overflow it (far
/// outside the clip range either way; the clipped side has no gradient).
/// Returns (loss, ratio).
pub fn ppo_clip_loss(log_prob: &Tensor, behaviour_log_prob: &Tensor, advantage: &Tensor, clip: f64, mask: &Tensor) -> (Tensor, Tensor) {
    let ratio = (log_prob - behaviour_log_prob).clamp(-20.0, 20.0).exp();
    let surrogate = (&ratio * advantage).minimum(&(ratio.clamp(1.0 - clip, 1.0 + clip) * advantage));
    (-masked_mean(&surrogate, mask), ratio)
}

/// PPO's value loss (the squared-error term of Schulman et al. 2017,
/// eq. (9)): `mean (V - R)^2 / 2` against the GAE returns R.
pub fn value_loss(value: &Tensor, returns: &Tensor, mask: &Tensor) -> Tensor {
    masked_mean(&(value - returns.detach()).square(), mask) * 0.5
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    fn t3(data: &[f32], s: [i64; 3]) -> Tensor {
        Tensor::from_slice(data).view(s)
    }

    #[test]
    fn critic_loss_is_the_sum_of_both_masked_mean_squared_errors() {
        // (1) by hand: Q1 = [1, 2, 9], Q2 = [0, 4, 9], y = [1, 1, 0], mask [1, 1, 0].
        let t = |v: &[f32]| Tensor::from_slice(v);
        let l = critic_loss(&t(&[1., 2., 9.]), &t(&[0., 4., 9.]), &t(&[1., 1., 0.]), &t(&[1., 1., 0.]));
        // Q1: (0 + 1) / 2; Q2: (1 + 9) / 2.
        assert!((l.double_value(&[]) - 5.5).abs() < 1e-6);
        // The target is not differentiated.
        let y = t(&[1., 1., 0.]).set_requires_grad(true);
        let q = t(&[1., 2., 9.]).set_requires_grad(true);
        let l = critic_loss(&q, &q, &y, &t(&[1., 1., 0.]));
        let g = Tensor::run_backward(&[l], &[&q, &y], false, false);
        assert_eq!(Vec::<f32>::try_from(&g[0]).unwrap(), [0.0, 2.0, 0.0]);
        assert!(!g[1].defined() || g[1].abs().sum(Kind::Float).double_value(&[]) == 0.0);
    }

    #[test]
    fn the_actor_loss_descends_toward_higher_q() {
        // (3): L = -mean Q; a gradient step on L raises Q.
        let q = Tensor::from_slice(&[1f32, -2.0, 3.0]).set_requires_grad(true);
        let mask = Tensor::from_slice(&[1f32, 1.0, 0.0]);
        let l = actor_loss(&q, &mask);
        assert!((l.double_value(&[]) - 0.5).abs() < 1e-6);
        let g = Tensor::run_backward(&[l], &[&q], false, false).remove(0);
        assert_eq!(Vec::<f32>::try_from(&g).unwrap(), [-0.5, -0.5, 0.0], "dL/dQ < 0 on the masked-in steps");
    }

    #[test]
    fn tcl_loss_adds_alpha_times_the_regulariser() {
        // (7) by hand: L_C = 2, L_R = 0.5, alpha = 3.
        let l = tcl_loss(&Tensor::from(2f32), &Tensor::from(0.5f32), 3.0);
        assert!((l.double_value(&[]) - 3.5).abs() < 1e-6);
    }

    #[test]
    fn the_temperature_loss_raises_alpha_below_the_target_entropy() {
        // (18): entropy -log pi = 1 < H = 2: d loss / d log alpha < 0 (alpha rises).
        let log_alpha = Tensor::from_slice(&[0.3f32]).set_requires_grad(true);
        let log_prob = Tensor::from_slice(&[-1f32, -1.0]);
        let l = temperature_loss(&log_alpha, &log_prob, 2.0, &Tensor::ones([2], (Kind::Float, tch::Device::Cpu)));
        let g = Tensor::run_backward(&[l], &[&log_alpha], false, false).remove(0);
        assert!((g.double_value(&[0]) + 1.0).abs() < 1e-6, "{g}");
    }

    #[test]
    fn gae_bootstraps_on_truncation_not_on_termination() {
        // Two rows of 4 frames, gamma 0.5, lambda 0.5, V = [1, 2, 3, 4].
        // Row 0: truncated after step 1 (frame 2 is its final observation,
        // frame 3 padding). Row 1: terminated after step 1.
        let t2 = |v: &[f32]| Tensor::from_slice(v).view([2, 4]);
        let value = t2(&[1., 2., 3., 4., 1., 2., 3., 4.]);
        let reward = t2(&[1., 1., 0., 0., 1., 1., 0., 0.]);
        let trunc = t2(&[0., 1., 0., 0., 0., 0., 0., 0.]);
        let term = t2(&[0., 0., 0., 0., 0., 1., 0., 0.]);
        let mask = t2(&[1., 1., 0., 0., 1., 1., 0., 0.]);
        let (adv, ret) = gae(&reward, &value, &term, &trunc, &mask, 0.5, 0.5);
        let a = Vec::<f32>::try_from(adv.reshape([-1])).unwrap();
        // Row 0: delta_1 = 1 + 0.5 * 3 - 2 = 0.5 (bootstrap from the final
        // observation's V); A_1 = 0.5 (done). delta_0 = 1 + 0.5 * 2 - 1 = 1;
        // A_0 = 1 + 0.25 * 0.5 = 1.125.
        // Row 1: delta_1 = 1 - 2 = -1 (no bootstrap); A_0 = 1 + 0.25 * -1 = 0.75.
        assert_eq!(a, [1.125, 0.5, 0.0, 0.75, -1.0, 0.0]);
        let r = Vec::<f32>::try_from(ret.reshape([-1])).unwrap();
        assert_eq!(r, [2.125, 2.5, 0.0, 1.75, 1.0, 0.0]);
    }

    #[test]
    fn the_clipped_surrogate_takes_the_pessimistic_side() {
        // eps = 0.2; ratios 1.5, 0.5, 1.1 with advantages +1, +1, -1.
        let old = Tensor::zeros([3], (Kind::Float, tch::Device::Cpu));
        let lp = Tensor::from_slice(&[1.5f32.ln(), 0.5f32.ln(), 1.1f32.ln()]).set_requires_grad(true);
        let adv = Tensor::from_slice(&[1f32, 1.0, -1.0]);
        let mask = Tensor::ones([3], (Kind::Float, tch::Device::Cpu));
        let (l, _) = ppo_clip_loss(&lp, &old, &adv, 0.2, &mask);
        // min(1.5, 1.2) = 1.2; min(0.5, 0.8) = 0.5; min(-1.1, -1.1) = -1.1.
        assert!((l.double_value(&[]) + (1.2 + 0.5 - 1.1) / 3.0).abs() < 1e-6, "{l}");
        // The clipped term has no gradient; the others do.
        let g = Vec::<f32>::try_from(Tensor::run_backward(&[l], &[&lp], false, false).remove(0)).unwrap();
        assert_eq!(g[0], 0.0);
        assert!((g[1] + 0.5 / 3.0).abs() < 1e-6 && (g[2] - 1.1 / 3.0).abs() < 1e-6, "{g:?}");
    }

    /// InfoNCE by explicit loops in f64 over the valid pairs only.
    fn hand_info_nce(q: &Tensor, w: &Tensor, k: &Tensor, valid: &Tensor, first: &Tensor) -> (f64, f64) {
        let (n, l1, dq) = (q.size()[0], q.size()[1], q.size()[2]);
        let (tq, dk) = (k.size()[1], k.size()[2]);
        let qv = |a: i64, b: i64, c: i64| q.double_value(&[a, b, c]);
        let kv = |a: i64, b: i64, c: i64| k.double_value(&[a, b, c]);
        let ok = |a: i64, b: i64| valid.double_value(&[a, b]) > 0.5;
        let starts = |a: i64, from: i64, to: i64| (from..=to).any(|s| first.double_value(&[a, s]) > 0.5);
        let score = |nq: i64, t: i64, mk: i64, j: i64| {
            let mut s = 0.0;
            for a in 0..dq {
                for b in 0..dk {
                    s += qv(nq, t, a) * w.double_value(&[a, b]) * kv(mk, j, b);
                }
            }
            s
        };
        let (mut total, mut count, mut hits) = (0.0, 0.0, 0.0);
        for l in 1..(tq - l1 + 1) {
            for t in 0..l1 {
                for i in 0..n {
                    if !(ok(i, t) && ok(i, t + l) && !starts(i, t + 1, t + l)) {
                        continue;
                    }
                    let cands: Vec<(i64, f64)> =
                        (0..n).filter(|&m| ok(m, t + l)).map(|m| (m, score(i, t, m, t + l))).collect();
                    let lse = cands.iter().map(|c| c.1.exp()).sum::<f64>().ln();
                    let pos = cands.iter().find(|c| c.0 == i).unwrap().1;
                    total += lse - pos;
                    count += 1.0;
                    let best =
                        cands.iter().cloned().fold((-1, f64::NEG_INFINITY), |a, c| if c.1 > a.1 { c } else { a });
                    hits += (best.0 == i) as i32 as f64;
                }
            }
        }
        (total / count, hits / count)
    }

    /// (5) written plainly with autograd over all offsets at once.
    fn info_nce_autograd(q: &Tensor, w: &Tensor, k: &Tensor, valid: &Tensor, first: &Tensor) -> Tensor {
        let l1 = q.size()[1];
        let (pair, key_valid) = info_nce_pairs(valid, first, l1);
        let qw = q.matmul(w).transpose(0, 1);
        let logits = qw.unsqueeze(0).matmul(&future(k, l1).transpose(-1, -2));
        let logits = logits.masked_fill(&key_valid.unsqueeze(2).eq(0.0), MASKED_LOGIT);
        let log_p = logits.log_softmax(-1, Kind::Float).diagonal(0, -2, -1);
        -(log_p * &pair).sum(Kind::Float) / pair.sum(Kind::Float).clamp_min(1.0)
    }

    #[test]
    fn info_nce_gradients_equal_autograd_of_the_plain_formula() {
        tch::manual_seed(9);
        let (n, l1, l2, d) = (5, 3, 4, 6);
        let o = (Kind::Float, Device::Cpu);
        let q = Tensor::randn([n, l1, d], o).set_requires_grad(true);
        let w = Tensor::randn([d, d], o).set_requires_grad(true);
        let k = Tensor::randn([n, l1 + l2, d], o).set_requires_grad(true);
        let valid = Tensor::ones([n, l1 + l2], o);
        let first = Tensor::zeros([n, l1 + l2], o);
        let _ = valid.get(0).get(4).fill_(0.0);
        let _ = first.get(2).get(2).fill_(1.0);
        let fused = info_nce_loss(&q, &w, &k, &valid, &first).loss;
        let plain = info_nce_autograd(&q, &w, &k, &valid, &first);
        assert!((fused.double_value(&[]) - plain.double_value(&[])).abs() < 1e-5);
        let gf = Tensor::run_backward(&[fused], &[&q, &w, &k], false, false);
        let gp = Tensor::run_backward(&[plain], &[&q, &w, &k], false, false);
        for (a, b) in gf.iter().zip(&gp) {
            let d = (a - b).abs().max().double_value(&[]);
            assert!(d < 1e-5, "{d}");
        }
    }

    #[test]
    fn info_nce_equals_a_hand_computation_on_a_tiny_example() {
        // N = 2, L1 = 1, L2 = 1, d = 2: one pair per window.
        let q = t3(&[1.0, 0.0, 0.0, 1.0], [2, 1, 2]);
        let w = Tensor::from_slice(&[2.0f32, 0.0, 0.0, 1.0]).view([2, 2]);
        let k = t3(&[9.0, 9.0, 1.0, 0.5, 9.0, 9.0, 0.0, 2.0], [2, 2, 2]);
        let valid = Tensor::ones([2, 2], (Kind::Float, Device::Cpu));
        let first = Tensor::zeros([2, 2], (Kind::Float, Device::Cpu));
        // Scores s[n][m] = q_n W k_{m,1}: q0 W = (2, 0), q1 W = (0, 1);
        // k_{0,1} = (1, .5), k_{1,1} = (0, 2) -> s = [[2, 0], [.5, 2]].
        let l0 = -(2f64 - (2f64.exp() + 0f64.exp()).ln());
        let l1 = -(2f64 - (0.5f64.exp() + 2f64.exp()).ln());
        let out = info_nce_loss(&q, &w, &k, &valid, &first);
        assert!((out.loss.double_value(&[]) - (l0 + l1) / 2.0).abs() < 1e-6);
        assert_eq!(out.accuracy.double_value(&[]), 1.0);
        assert_eq!(out.pairs.double_value(&[]), 2.0);
    }

    #[test]
    fn masked_pairs_and_invalid_keys_do_not_contribute() {
        tch::manual_seed(7);
        let (n, l1, l2, d) = (4, 3, 3, 5);
        let q = Tensor::randn([n, l1, d], (Kind::Float, Device::Cpu));
        let w = Tensor::randn([d, d], (Kind::Float, Device::Cpu));
        let k = Tensor::randn([n, l1 + l2, d], (Kind::Float, Device::Cpu));
        let valid = Tensor::ones([n, l1 + l2], (Kind::Float, Device::Cpu));
        let first = Tensor::zeros([n, l1 + l2], (Kind::Float, Device::Cpu));
        // Window 1: episode ends at step 2, the final-obs frame 3 is invalid,
        // a new episode starts at 4. Window 2: padding from step 5.
        let _ = valid.get(1).get(3).fill_(0.0);
        let _ = first.get(1).get(4).fill_(1.0);
        let _ = valid.get(2).get(5).fill_(0.0);
        let out = info_nce_loss(&q, &w, &k, &valid, &first);
        let (want, acc) = hand_info_nce(&q, &w, &k, &valid, &first);
        assert!((out.loss.double_value(&[]) - want).abs() < 1e-5, "{} vs {want}", out.loss.double_value(&[]));
        assert!((out.accuracy.double_value(&[]) - acc).abs() < 1e-6);
        // 4 windows x 9 pairs, minus the masked ones.
        let all = (n * l1 * l2) as f64;
        assert!(out.pairs.double_value(&[]) < all);
        // Keys of invalid steps are neither positives nor negatives.
        let k2 = k.copy();
        let _ = k2.get(1).get(3).fill_(1e3);
        let _ = k2.get(2).get(5).fill_(-1e3);
        let out2 = info_nce_loss(&q, &w, &k2, &valid, &first);
        assert_eq!(out.loss.double_value(&[]), out2.loss.double_value(&[]));
        // And a pair crossing the episode start carries no gradient to its query.
        let qg = q.copy().set_requires_grad(true);
        let only_cross = {
            // Row 1, query step 2: its positives 3 (invalid), 4, 5 (new episode).
            let out = info_nce_loss(&qg, &w, &k, &valid, &first);
            Tensor::run_backward(&[out.loss], &[&qg], false, false).remove(0)
        };
        assert_eq!(only_cross.get(1).get(2).abs().sum(Kind::Float).double_value(&[]), 0.0);
        assert!(only_cross.get(1).get(1).abs().sum(Kind::Float).double_value(&[]) > 0.0);
    }

    #[test]
    fn target_noise_is_clipped_relative_to_the_half_range() {
        let half = Tensor::from_slice(&[2.0f32, 0.5]);
        let n = crate::rng::SplitMix64::new(1, 0).normal(&[20000, 2], Device::Cpu);
        let eps = target_policy_noise(&n, 0.4, 0.5, &half);
        let col = |i: i64| eps.select(1, i);
        assert!((col(0).abs().max().double_value(&[]) - 1.0).abs() < 1e-6, "clip at c * half = 1");
        assert!((col(1).abs().max().double_value(&[]) - 0.25).abs() < 1e-6, "clip at c * half = 0.25");
        // Clipping at 1.25 sigma: a good part of the mass sits at the bound.
        let at_bound = col(0).abs().ge(1.0 - 1e-6).to_kind(Kind::Float).mean(Kind::Float).double_value(&[]);
        assert!(at_bound > 0.15 && at_bound < 0.27, "{at_bound}");
        assert!(col(0).mean(Kind::Float).double_value(&[]).abs() < 0.03);
    }

    #[test]
    fn td_target_bootstraps_through_truncation_only() {
        let r = Tensor::from_slice(&[1.0f32, 1.0, 1.0]);
        let term = Tensor::from_slice(&[0.0f32, 1.0, 0.0]);
        let next = Tensor::from_slice(&[10.0f32, 10.0, 10.0]);
        let y = Vec::<f32>::try_from(td_target(&r, &term, 0.5, &next)).unwrap();
        assert_eq!(y, vec![6.0, 1.0, 6.0]);
    }

    #[test]
    fn td3_bc_scales_q_by_alpha_over_mean_abs_q_and_adds_the_bc_term() {
        let q = Tensor::from_slice(&[1.0f32, 3.0, 100.0]).set_requires_grad(true);
        let mask = Tensor::from_slice(&[1.0f32, 1.0, 0.0]);
        let pi = Tensor::from_slice(&[0.5f32, 0.0, 9.0]).view([3, 1]);
        let a = Tensor::zeros([3, 1], (Kind::Float, Device::Cpu));
        let half = Tensor::from_slice(&[0.5f32]);
        let (loss, lambda) = td3_bc_actor_loss(&q, &pi, &a, &half, &mask, 2.5);
        // lambda = 2.5 / mean|Q| = 2.5 / 2; loss = -lambda * 2 + mean((pi - a) / half)^2 = -2.5 + 0.5.
        assert!((lambda.double_value(&[]) - 1.25).abs() < 1e-6);
        assert!((loss.double_value(&[]) + 2.0).abs() < 1e-6);
        // lambda is a constant for the gradient: dL/dQ = -lambda / 2 on valid rows.
        let g = Vec::<f32>::try_from(Tensor::run_backward(&[loss], &[&q], false, false).remove(0)).unwrap();
        assert_eq!(g, vec![-0.625, -0.625, 0.0]);
    }

    #[test]
    fn regularizer_divides_by_the_widths_and_masks() {
        let q = Tensor::ones([1, 2, 4], (Kind::Float, Device::Cpu));
        let k = Tensor::ones([1, 2, 2], (Kind::Float, Device::Cpu));
        let zq = q.zeros_like();
        let zk = k.zeros_like() + 3.0;
        let valid = Tensor::from_slice(&[1.0f32, 0.0]).view([1, 2]);
        // |1-0|^2 * 4 / 4 + |1-3|^2 * 2 / 2 = 1 + 4.
        let r = regularizer_loss(&q, &zq, &k, &zk, &valid).double_value(&[]);
        assert!((r - 5.0).abs() < 1e-6);
    }
}
