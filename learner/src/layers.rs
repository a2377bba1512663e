//! Feed-forward building blocks: a linear layer, an MLP, the tanh policy
//! head and a critic whose first layer is split into a feature part and an
//! action part (so the feature part can be shared between the critic loss
//! and the actor loss of one update).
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
                h = h.relu();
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

/// One critic Q(features, a): `relu(feat Wf + b + a Wa)`, then a hidden
/// layer, then a scalar.
#[derive(Debug)]
pub struct Critic {
    pub feat_in: Linear,
    pub act_in: Tensor,
    pub hidden: Linear,
    pub out: Linear,
}

impl Critic {
    pub fn new(b: &mut GroupBuilder, name: &str, feat: i64, act: i64, hidden: i64) -> Self {
        let feat_in = Linear::new(b, &format!("{name}.l0"), feat, hidden);
        let bound = fan_in_bound(feat + act);
        let act_in = b.param(&format!("{name}.l0.wa"), &[act, hidden], Init::Uniform(bound));
        let hidden_l = Linear::new(b, &format!("{name}.l1"), hidden, hidden);
        let out = Linear::new(b, &format!("{name}.l2"), hidden, 1);
        Self { feat_in, act_in, hidden: hidden_l, out }
    }

    /// The feature part of the first layer, `feat Wf + b`: computed once per
    /// update and shared by the critic and actor losses.
    pub fn feature_part(&self, feat: &Tensor) -> Tensor {
        self.feat_in.forward(feat)
    }

    /// Q from a precomputed feature part (`[.., hidden]`) and actions;
    /// returns `[..]`.
    pub fn from_feature_part(&self, pre: &Tensor, a: &Tensor) -> Tensor {
        let size = a.size();
        let rows: i64 = size[..size.len() - 1].iter().product();
        let h = pre
            .reshape([rows, self.feat_in.out])
            .addmm(&a.reshape([rows, *size.last().unwrap()]), &self.act_in)
            .relu();
        let h = self.hidden.forward(&h).relu();
        self.out.forward(&h).view(&size[..size.len() - 1])
    }

    /// Q from a precomputed (detached) feature part with every weight cut
    /// from the graph: gradients reach only `a`.
    pub fn from_feature_part_detached(&self, pre: &Tensor, a: &Tensor) -> Tensor {
        let size = a.size();
        let rows: i64 = size[..size.len() - 1].iter().product();
        let h = pre
            .reshape([rows, self.feat_in.out])
            .addmm(&a.reshape([rows, *size.last().unwrap()]), &self.act_in.detach())
            .relu();
        let h = self.hidden.forward_detached(&h).relu();
        self.out.forward_detached(&h).view(&size[..size.len() - 1])
    }

    /// Q(feat, a).
    pub fn forward(&self, feat: &Tensor, a: &Tensor) -> Tensor {
        self.from_feature_part(&self.feature_part(feat), a)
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
