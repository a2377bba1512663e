//! Feed-forward building blocks: a linear layer, an MLP, the tanh policy
//! head and the twin critics.
//!
//! Weights are stored `[in, out]` so a layer is one `addmm` (bias fused),
//! in the update's number format ([`crate::precision`]).
//! Every forward also has a `_detached` form that uses the weights without
//! gradient tracking: the actor loss (3) goes through the critic that way, so
//! it can never change the critic.

use crate::params::{GroupBuilder, Init};
use crate::precision::{self, full, low};
use proto::choices::Precision;
use tch::Tensor;

/// `y = x W + b`, W `[in, out]`.
#[derive(Debug)]
pub struct Linear {
    pub w: Tensor,
    pub b: Tensor,
    pub inp: i64,
    pub out: i64,
}

fn fan_in_bound(fan_in: i64) -> f64 {
    1.0 / (fan_in.max(1) as f64).sqrt()
}

impl Linear {
    /// Declares `{name}.w` and `{name}.b` (PyTorch's default initialisation).
    pub fn new(b: &mut GroupBuilder, name: &str, inp: i64, out: i64) -> Self {
        let bound = fan_in_bound(inp);
        let w = b.param(&format!("{name}.w"), &[inp, out], Init::Uniform(bound));
        let bias = b.param(&format!("{name}.b"), &[out], Init::Uniform(bound));
        Self { w, b: bias, inp, out }
    }

    /// The product in the update's format ([`precision`]): the output is
    /// in that format too.
    fn apply(x: &Tensor, w: &Tensor, b: &Tensor, out: i64) -> Tensor {
        let size = x.size();
        let rows: i64 = size[..size.len() - 1].iter().product();
        let y = low(b).addmm(&low(x).reshape([rows, *size.last().unwrap()]), &low(w));
        let mut shape = size[..size.len() - 1].to_vec();
        shape.push(out);
        y.view(shape.as_slice())
    }

    fn run(&self, x: &Tensor, detached: bool) -> Tensor {
        if detached {
            Self::apply(x, &self.w.detach(), &self.b.detach(), self.out)
        } else {
            Self::apply(x, &self.w, &self.b, self.out)
        }
    }

    /// Applies the layer to `x[.., in]` (output in f32).
    pub fn forward(&self, x: &Tensor) -> Tensor {
        full(&self.run(x, false))
    }

    /// Applies the layer with its weights cut from the graph.
    pub fn forward_detached(&self, x: &Tensor) -> Tensor {
        full(&self.run(x, true))
    }
}

/// Linear layers with ReLU between them (none after the last).
#[derive(Debug)]
pub struct Mlp {
    pub layers: Vec<Linear>,
}

impl Mlp {
    /// Layers `{name}.l0 .. {name}.l{n-1}` through the widths `dims`
    /// (`dims[0]` in, `dims[n]` out).
    pub fn new(b: &mut GroupBuilder, name: &str, dims: &[i64]) -> Self {
        assert!(dims.len() >= 2, "an MLP needs an input and an output width");
        let layers =
            dims.windows(2).enumerate().map(|(i, d)| Linear::new(b, &format!("{name}.l{i}"), d[0], d[1])).collect();
        Self { layers }
    }

    /// Hidden activations stay in the products' format; the output is f32.
    /// A scalar head (a critic's Q, PPO's V) takes its last product in
    /// f32: a value of order 100-1000 rounded to bf16 would lose the TD
    /// errors below its spacing (2-4).
    fn run(&self, x: &Tensor, detached: bool) -> Tensor {
        let mut h = low(x);
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            if i == last && l.out == 1 {
                return precision::scoped(Precision::F32, || l.run(&full(&h), detached));
            }
            h = l.run(&h, detached);
            if i < last {
                // In place: addmm does not keep its output for backward.
                h = h.relu_();
            }
        }
        full(&h)
    }

    pub fn forward(&self, x: &Tensor) -> Tensor {
        self.run(x, false)
    }

    pub fn forward_detached(&self, x: &Tensor) -> Tensor {
        self.run(x, true)
    }

    pub fn out_dim(&self) -> i64 {
        self.layers.last().unwrap().out
    }
}

/// Bounds of a Gaussian policy's log standard deviation (SAC's usual
/// clamp: wide enough never to bind in practice, finite so a diverging head
/// cannot give a zero or infinite std).
pub const LOG_STD_MIN: f64 = -20.0;
pub const LOG_STD_MAX: f64 = 2.0;

/// How the policy's MLP output becomes an action.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum PolicyHead {
    /// TD3: the MLP gives the action's pre-tanh value u.
    Deterministic,
    /// SAC: the MLP gives the mean and log std of a Gaussian over u
    /// (`2 act` outputs, means first).
    Gaussian,
    /// PPO: the MLP gives the mean; the log std is a learned vector
    /// `{name}.log_std` `[act]` (initialised 0) of its own, independent of
    /// the observation (as SB3's and CleanRL's PPO): a state-dependent one
    /// lets a few large advantages push it to its clamp, where no gradient
    /// brings it back.
    GaussianLearnedStd,
}

impl PolicyHead {
    /// The head of an algorithm's family.
    pub fn of(algo: proto::choices::Algo) -> PolicyHead {
        use proto::choices::Family;
        match algo.family() {
            Family::Td3 => PolicyHead::Deterministic,
            Family::Sac => PolicyHead::Gaussian,
            Family::Ppo => PolicyHead::GaussianLearnedStd,
        }
    }

    pub fn stochastic(self) -> bool {
        self != PolicyHead::Deterministic
    }
}

/// The policy head: an MLP whose output goes through tanh onto the action
/// box `[low, high]` ([`PolicyHead`]). Stochastic heads give a Gaussian over
/// u, the action is `mid + half tanh(u)` for u sampled from it, and its
/// mode is `tanh(mean)`.
#[derive(Debug)]
pub struct Policy {
    pub mlp: Mlp,
    /// (high + low) / 2, `[act]`.
    pub mid: Tensor,
    /// (high - low) / 2, `[act]`.
    pub half: Tensor,
    pub head: PolicyHead,
    /// The learned log std of [`PolicyHead::GaussianLearnedStd`].
    pub log_std: Option<Tensor>,
}

/// An action drawn from a stochastic policy.
pub struct Sample {
    /// In action units, `[.., act]`.
    pub action: Tensor,
    /// log pi(a|o) of the squashed Gaussian, in the unit box `[-1, 1]^act`
    /// (tanh-corrected, [`squashed_gaussian_log_prob`]), `[..]`.
    pub log_prob: Tensor,
    /// The mode `mid + half tanh(mean)`, `[.., act]`.
    pub mode: Tensor,
}

impl Policy {
    /// A policy `{name}` from `feat` features through two hidden layers of
    /// `hidden` to `mid.len()` actions (and as many log stds for
    /// [`PolicyHead::Gaussian`]; `{name}.log_std` after the MLP for
    /// [`PolicyHead::GaussianLearnedStd`]).
    pub fn new(b: &mut GroupBuilder, name: &str, feat: i64, hidden: i64, mid: &Tensor, half: &Tensor, head: PolicyHead) -> Self {
        let act = mid.size()[0];
        let out = if head == PolicyHead::Gaussian { 2 * act } else { act };
        let mlp = Mlp::new(b, name, &[feat, hidden, hidden, out]);
        let log_std = (head == PolicyHead::GaussianLearnedStd).then(|| b.param(&format!("{name}.log_std"), &[act], Init::Zeros));
        Self { mlp, mid: mid.shallow_clone(), half: half.shallow_clone(), head, log_std }
    }

    fn act_dim(&self) -> i64 {
        self.mid.size()[0]
    }

    fn squash(&self, u: &Tensor) -> Tensor {
        u.tanh() * &self.half + &self.mid
    }

    /// Whether the policy is a distribution (SAC, PPO).
    pub fn stochastic(&self) -> bool {
        self.head.stochastic()
    }

    /// The deterministic action: pi(features) for TD3, the mode for SAC
    /// and PPO; in action units.
    pub fn forward(&self, feat: &Tensor) -> Tensor {
        let out = self.mlp.forward(feat);
        match self.head {
            PolicyHead::Gaussian => self.squash(&out.narrow(-1, 0, self.act_dim())),
            PolicyHead::Deterministic | PolicyHead::GaussianLearnedStd => self.squash(&out),
        }
    }

    /// Mean and (clamped) log std of the Gaussian over u (stochastic only).
    pub fn gaussian(&self, feat: &Tensor) -> (Tensor, Tensor) {
        let out = self.mlp.forward(feat);
        let a = self.act_dim();
        match (self.head, &self.log_std) {
            (PolicyHead::Gaussian, _) => (out.narrow(-1, 0, a), out.narrow(-1, a, a).clamp(LOG_STD_MIN, LOG_STD_MAX)),
            (PolicyHead::GaussianLearnedStd, Some(ls)) => {
                let log_std = ls.clamp(LOG_STD_MIN, LOG_STD_MAX).expand_as(&out);
                (out, log_std)
            }
            _ => panic!("a deterministic policy has no distribution"),
        }
    }

    /// A reparameterised sample `u = mean + std * noise` (noise standard
    /// normal, `[.., act]`), differentiable in the policy's weights.
    pub fn sample(&self, feat: &Tensor, std_normal: &Tensor) -> Sample {
        let (mean, log_std) = self.gaussian(feat);
        let u = &mean + log_std.exp() * std_normal;
        Sample {
            action: self.squash(&u),
            log_prob: squashed_gaussian_log_prob(&u, &mean, &log_std),
            mode: self.squash(&mean),
        }
    }

    /// log pi(a|o) of a given action `a` (action units, `[.., act]`) under
    /// the Gaussian `(mean, log_std)` of [`Policy::gaussian`]: u = atanh of
    /// a in the unit box (clamped `EDGE` inside it), then
    /// [`squashed_gaussian_log_prob`]. Actors record the behaviour
    /// probability this way and PPO recomputes it the same way, so the
    /// ratio of a policy to itself is exactly 1.
    pub fn log_prob_of(&self, mean: &Tensor, log_std: &Tensor, action: &Tensor) -> Tensor {
        let x = ((action - &self.mid) / &self.half).clamp(-1.0 + EDGE, 1.0 - EDGE);
        squashed_gaussian_log_prob(&x.atanh(), mean, log_std)
    }

    /// A sampled action (action units) and its behaviour log-probability
    /// as actors record it ([`Policy::log_prob_of`]), from one forward.
    pub fn sample_recorded(&self, feat: &Tensor, std_normal: &Tensor) -> (Tensor, Tensor) {
        let (mean, log_std) = self.gaussian(feat);
        let action = self.squash(&(&mean + log_std.exp() * std_normal));
        let log_prob = self.log_prob_of(&mean, &log_std, &action);
        (action, log_prob)
    }
}

/// How close to the box's edge an action is taken when its density is
/// evaluated (tanh reaches +-1 in f32 for |u| > ~9).
const EDGE: f64 = 1e-6;

/// The entropy of a Gaussian over u (before tanh) with `log_std`, summed
/// over the action dimensions: `sum (log_std + (1 + log 2 pi) / 2)`; PPO's
/// entropy bonus (the squashed density has no closed form).
pub fn gaussian_entropy(log_std: &Tensor) -> Tensor {
    (log_std + 0.5 * (1.0 + (2.0 * std::f64::consts::PI).ln())).sum_dim_intlist(-1, false, tch::Kind::Float)
}

/// log pi(a|o) for `a = tanh(u)`, `u ~ N(mean, exp(log_std)^2)`, summed over
/// the action dimensions (SAC, Haarnoja et al. 2018b, appendix C, eq. (21)):
/// `sum_i [log N(u_i) - log(1 - tanh(u_i)^2)]`, the Jacobian term in the
/// stable form `log(1 - tanh(u)^2) = 2 (log 2 - u - softplus(-2 u))`.
pub fn squashed_gaussian_log_prob(u: &Tensor, mean: &Tensor, log_std: &Tensor) -> Tensor {
    let z = (u - mean) / log_std.exp();
    let gauss = z.square() * -0.5 - log_std - 0.5 * (2.0 * std::f64::consts::PI).ln();
    // -log(1 - tanh(u)^2) / 2
    let half_neg_log_det = (u.neg() * 2.0).softplus() + u - std::f64::consts::LN_2;
    (gauss + half_neg_log_det * 2.0).sum_dim_intlist(-1, false, tch::Kind::Float)
}

/// One critic Q(features, a): an MLP on `[features, a]` through two
/// hidden layers to a scalar.
#[derive(Debug)]
pub struct Critic {
    pub mlp: Mlp,
}

impl Critic {
    pub fn new(b: &mut GroupBuilder, name: &str, feat: i64, act: i64, hidden: i64) -> Self {
        Self { mlp: Mlp::new(b, name, &[feat + act, hidden, hidden, 1]) }
    }

    /// Q(feat, a), `[..]`.
    pub fn forward(&self, feat: &Tensor, a: &Tensor) -> Tensor {
        self.mlp.forward(&Tensor::cat(&[feat, a], -1)).squeeze_dim(-1)
    }

    /// Q(feat, a) with every weight cut from the graph: gradients reach
    /// only the inputs.
    pub fn forward_detached(&self, feat: &Tensor, a: &Tensor) -> Tensor {
        self.mlp.forward_detached(&Tensor::cat(&[feat, a], -1)).squeeze_dim(-1)
    }
}

/// The twin critics Q1, Q2 of TD3.
#[derive(Debug)]
pub struct TwinCritic {
    pub q1: Critic,
    pub q2: Critic,
}

impl TwinCritic {
    /// Declares `q1.*` and `q2.*`.
    pub fn new(b: &mut GroupBuilder, feat: i64, act: i64, hidden: i64) -> Self {
        Self { q1: Critic::new(b, "q1", feat, act, hidden), q2: Critic::new(b, "q2", feat, act, hidden) }
    }

    /// min(Q1, Q2)(feat, a), for targets (2).
    pub fn min(&self, feat: &Tensor, a: &Tensor) -> Tensor {
        self.q1.forward(feat, a).min_other(&self.q2.forward(feat, a))
    }

    /// min(Q1, Q2)(feat, a) with the critics' weights cut from the graph
    /// (SAC's actor loss).
    pub fn min_detached(&self, feat: &Tensor, a: &Tensor) -> Tensor {
        self.q1.forward_detached(feat, a).min_other(&self.q2.forward_detached(feat, a))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Kind;

    /// The squashed density against a numeric one: the probability that
    /// tanh(u) falls in a small interval around a, from the Gaussian CDF at
    /// atanh of its ends, divided by the interval's width.
    #[test]
    fn the_tanh_corrected_log_prob_matches_a_numeric_density() {
        let d = |v: &[f64]| Tensor::from_slice(v).to_kind(Kind::Double);
        let cdf = |x: f64| 0.5 * (1.0 + d(&[x / std::f64::consts::SQRT_2]).erf().double_value(&[0]));
        let (mean, log_std) = (0.3f64, -0.4f64);
        let std = log_std.exp();
        for u in [-1.5f64, 0.2, 0.9, 2.0] {
            let a = u.tanh();
            let w = 1e-5;
            let p = cdf(((a + w / 2.0).atanh() - mean) / std) - cdf(((a - w / 2.0).atanh() - mean) / std);
            let numeric = (p / w).ln();
            let got = squashed_gaussian_log_prob(&d(&[u]).view([1, 1]), &d(&[mean]).view([1, 1]), &d(&[log_std]).view([1, 1]))
                .double_value(&[0]);
            assert!((got - numeric).abs() < 1e-3, "u {u}: {got} vs numeric {numeric}");
        }
        // Independent dimensions add.
        let u = Tensor::from_slice(&[0.2f32, -1.0]).view([1, 2]);
        let m = Tensor::from_slice(&[0.1f32, 0.0]).view([1, 2]);
        let s = Tensor::from_slice(&[-0.5f32, 0.3]).view([1, 2]);
        let both = squashed_gaussian_log_prob(&u, &m, &s).double_value(&[0]);
        let one = |i: i64| squashed_gaussian_log_prob(&u.narrow(1, i, 1), &m.narrow(1, i, 1), &s.narrow(1, i, 1)).double_value(&[0]);
        assert!((both - one(0) - one(1)).abs() < 1e-5);
    }
}
