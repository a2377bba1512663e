//! Feed-forward building blocks: a linear layer, an MLP, the tanh policy
//! head and the twin critics.
//!
//! Weights are stored `[in, out]` so a layer is one `addmm` (bias fused).
//! Every forward also has a `_detached` form that uses the weights without
//! gradient tracking: the actor loss (3) goes through the critic that way, so
//! it can never change the critic.

use crate::params::{GroupBuilder, Init};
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

    fn apply(x: &Tensor, w: &Tensor, b: &Tensor, out: i64) -> Tensor {
        let size = x.size();
        let rows: i64 = size[..size.len() - 1].iter().product();
        let y = b.addmm(&x.reshape([rows, *size.last().unwrap()]), w);
        let mut shape = size[..size.len() - 1].to_vec();
        shape.push(out);
        y.view(shape.as_slice())
    }

    /// Applies the layer to `x[.., in]`.
    pub fn forward(&self, x: &Tensor) -> Tensor {
        Self::apply(x, &self.w, &self.b, self.out)
    }

    /// Applies the layer with its weights cut from the graph.
    pub fn forward_detached(&self, x: &Tensor) -> Tensor {
        Self::apply(x, &self.w.detach(), &self.b.detach(), self.out)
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

    fn run(&self, x: &Tensor, detached: bool) -> Tensor {
        let mut h = x.shallow_clone();
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            h = if detached { l.forward_detached(&h) } else { l.forward(&h) };
            if i < last {
                // In place: addmm does not keep its output for backward.
                h = h.relu_();
            }
        }
        h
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

/// Maps the MLP's output through tanh onto the action box `[low, high]`.
#[derive(Debug)]
pub struct Policy {
    pub mlp: Mlp,
    /// (high + low) / 2, `[act]`.
    pub mid: Tensor,
    /// (high - low) / 2, `[act]`.
    pub half: Tensor,
}

impl Policy {
    /// A policy `{name}` from `feat` features through two hidden layers of
    /// `hidden` to `mid.len()` actions.
    pub fn new(b: &mut GroupBuilder, name: &str, feat: i64, hidden: i64, mid: &Tensor, half: &Tensor) -> Self {
        let act = mid.size()[0];
        Self {
            mlp: Mlp::new(b, name, &[feat, hidden, hidden, act]),
            mid: mid.shallow_clone(),
            half: half.shallow_clone(),
        }
    }

    /// pi(features), in action units.
    pub fn forward(&self, feat: &Tensor) -> Tensor {
        self.mlp.forward(feat).tanh() * &self.half + &self.mid
    }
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
}
