//! A one-layer LSTM with per-row state resets inside a window, and its
//! hand-written backward pass (BPTT).
//!
//! libtorch's fused `lstm` cannot reset the state of one row at a step in the
//! middle of a sequence, which a replay window needs wherever an episode
//! starts inside it. This module runs the recurrence step by step with the
//! state multiplied by a keep mask at such steps, and differentiates it by
//! hand rather than through autograd: the backward loop only carries the
//! recurrent gradients, and the weight gradients of all steps are then three
//! large matrix products (instead of one small one per step and gate), which
//! is what makes it cheaper than autograd through a step loop.
//!
//! The matrix products run in the update's number format
//! ([`crate::precision`]); gates, hidden and cell states stay f32.
//!
//! Gate order in the weights is `[i, f, o, g]` (the three sigmoid gates
//! first, so each activation is one op over a contiguous block).
//! Shapes: `w_ih [in, 4H]`, `w_hh [H, 4H]`, `b [4H]` (one bias).

use crate::params::{GroupBuilder, Init};
use crate::precision::{add_mm, full, low, mm};
use tch::{Kind, Tensor};

/// The LSTM's weights.
#[derive(Debug)]
pub struct Lstm {
    pub w_ih: Tensor,
    pub w_hh: Tensor,
    pub b: Tensor,
    pub input: i64,
    pub hidden: i64,
}

/// What the backward pass needs from a forward pass (all time-major).
pub struct LstmTrace {
    /// Inputs `[T, N, in]`.
    x: Tensor,
    /// Activated gates `[T, N, 4H]`.
    gates: Tensor,
    /// Hidden states `[T+1, N, H]`; slot 0 is the initial state.
    h: Tensor,
    /// Cell states `[T+1, N, H]`; slot 0 is the initial state.
    c: Tensor,
    /// tanh(c_t) `[T, N, H]`.
    tanh_c: Tensor,
    /// Keep mask `[T, N, 1]`: 0 where the state is reset before step t.
    keep: Tensor,
    /// Steps at which at least one row resets.
    resets: Vec<bool>,
}

/// Gradients of the LSTM's weights (and optionally of its input).
pub struct LstmGrads {
    pub w_ih: Tensor,
    pub w_hh: Tensor,
    pub b: Tensor,
    /// d loss / d x, `[N, T, in]` (zero before the first trained step).
    pub x: Option<Tensor>,
}

impl Lstm {
    /// Declares `{name}.w_ih`, `{name}.w_hh`, `{name}.b` (uniform in
    /// ±1/sqrt(H), as PyTorch initialises its LSTM), with `forget_bias`
    /// added to the forget gate's bias.
    pub fn new(b: &mut GroupBuilder, name: &str, input: i64, hidden: i64, forget_bias: f64) -> Self {
        let bound = 1.0 / (hidden as f64).sqrt();
        let w_ih = b.param(&format!("{name}.w_ih"), &[input, 4 * hidden], Init::Uniform(bound));
        let w_hh = b.param(&format!("{name}.w_hh"), &[hidden, 4 * hidden], Init::Uniform(bound));
        let bias = b.param(&format!("{name}.b"), &[4 * hidden], Init::Uniform(bound));
        if forget_bias != 0.0 {
            // Gate order [i, f, o, g]: the forget gate is the second block.
            let mut f = bias.narrow(0, hidden, hidden);
            f += forget_bias;
        }
        Self { w_ih, w_hh, b: bias, input, hidden }
    }

    /// Runs the window `x [N, T, in]` from a zero state; before step t the
    /// state of row n is multiplied by `keep[n, t]` (0 = episode start).
    /// `resets[t]` says whether any row of step t has keep 0 (steps without
    /// resets skip the masking). Returns the hidden states `[N, T, H]` (a
    /// view) and the trace for [`Lstm::backward`]. Runs without autograd.
    pub fn forward(&self, x: &Tensor, keep: &Tensor, resets: &[bool]) -> (Tensor, LstmTrace) {
        self.forward_from(x, keep, resets, None)
    }

    /// [`Lstm::forward`] from the initial state `init = [N, 2 H]` (h then c
    /// per row; data, not differentiated) instead of zero; it too is
    /// multiplied by `keep[n, 0]`.
    pub fn forward_from(&self, x: &Tensor, keep: &Tensor, resets: &[bool], init: Option<&Tensor>) -> (Tensor, LstmTrace) {
        tch::no_grad(|| self.forward_inner(x, keep, resets, init))
    }

    fn forward_inner(&self, x: &Tensor, keep: &Tensor, resets: &[bool], init: Option<&Tensor>) -> (Tensor, LstmTrace) {
        let (n, t_len) = (x.size()[0], x.size()[1]);
        if let Some(s) = init {
            assert_eq!(s.size(), [n, 2 * self.hidden], "an initial state is (h, c) per row");
        }
        let hd = self.hidden;
        let opts = (Kind::Float, x.device());
        let x_tm = x.transpose(0, 1).contiguous();
        let keep_tm = keep.transpose(0, 1).unsqueeze(-1).contiguous();
        let w_hh = low(&self.w_hh.detach());
        // Input projections of all steps at once (gates and states in f32).
        let gates = full(&low(&self.b.detach()).addmm(&low(&x_tm.view([t_len * n, self.input])), &low(&self.w_ih.detach())))
            .view([t_len, n, 4 * hd]);
        let h = Tensor::empty([t_len + 1, n, hd], opts);
        let c = Tensor::empty([t_len + 1, n, hd], opts);
        match init {
            Some(s) => {
                let k = keep.narrow(1, 0, 1).to_kind(Kind::Float);
                h.get(0).copy_(&(s.narrow(1, 0, hd) * &k));
                c.get(0).copy_(&(s.narrow(1, hd, hd) * &k));
            }
            None => {
                let _ = h.get(0).zero_();
                let _ = c.get(0).zero_();
            }
        }
        let tanh_c = Tensor::empty([t_len, n, hd], opts);
        for t in 0..t_len {
            let (mut hp, mut cp) = (h.get(t), c.get(t));
            if t > 0 && resets[t as usize] {
                // New tensors, not `*=`: h and c keep the unmasked states.
                let k = keep_tm.get(t);
                (hp, cp) = (&hp * &k, &cp * &k);
            }
            let mut g = gates.get(t);
            add_mm(&mut g, &hp, &w_hh);
            let _ = g.narrow(1, 0, 3 * hd).sigmoid_();
            let _ = g.narrow(1, 3 * hd, hd).tanh_();
            let (gi, gf, go, gg) =
                (g.narrow(1, 0, hd), g.narrow(1, hd, hd), g.narrow(1, 2 * hd, hd), g.narrow(1, 3 * hd, hd));
            let mut cn = c.get(t + 1);
            let _ = gf.mul_out(&cn, &cp);
            let _ = cn.addcmul_(&gi, &gg);
            let tc = tanh_c.get(t);
            let _ = cn.tanh_out(&tc);
            let _ = go.mul_out(&h.get(t + 1), &tc);
        }
        let out = h.narrow(0, 1, t_len).transpose(0, 1);
        let trace = LstmTrace { x: x_tm, gates, h, c, tanh_c, keep: keep_tm, resets: resets.to_vec() };
        (out, trace)
    }

    /// Backpropagates `d_out [N, T - stop, H]` (the loss gradient of the
    /// hidden states of steps `stop..T`) through the window; steps before
    /// `stop` (burn-in) get no gradient. `need_dx` also returns d x.
    pub fn backward(&self, tr: &LstmTrace, d_out: &Tensor, stop: i64, need_dx: bool) -> LstmGrads {
        tch::no_grad(|| self.backward_inner(tr, d_out, stop, need_dx))
    }

    fn backward_inner(&self, tr: &LstmTrace, d_out: &Tensor, stop: i64, need_dx: bool) -> LstmGrads {
        let t_len = tr.gates.size()[0];
        let n = tr.gates.size()[1];
        let hd = self.hidden;
        let steps = t_len - stop;
        let opts = (Kind::Float, tr.gates.device());
        let w_hh_t = low(&self.w_hh.detach()).tr();
        // Gradient flowing into h_t: external part, plus the recurrent part added below.
        let dh = d_out.transpose(0, 1).contiguous();
        let d_gates = Tensor::empty([steps, n, 4 * hd], opts);
        let mut dc_carry: Option<Tensor> = None;
        for s in (0..steps).rev() {
            let t = s + stop;
            let g = tr.gates.get(t);
            let (gi, gf, go, gg) =
                (g.narrow(1, 0, hd), g.narrow(1, hd, hd), g.narrow(1, 2 * hd, hd), g.narrow(1, 3 * hd, hd));
            let reset = t > 0 && tr.resets[t as usize];
            let keep = tr.keep.get(t);
            let cp = if reset { tr.c.get(t) * &keep } else { tr.c.get(t) };
            let tc = tr.tanh_c.get(t);
            let dh_t = dh.get(s);
            // dc = dh * o * (1 - tanh(c)^2) + carried dc
            let mut dc = Tensor::tanh_backward(&(&dh_t * &go), &tc);
            if let Some(carry) = &dc_carry {
                let _ = dc.g_add_(carry);
            }
            let da = d_gates.get(s);
            let (da_i, da_f, da_o, da_g) =
                (da.narrow(1, 0, hd), da.narrow(1, hd, hd), da.narrow(1, 2 * hd, hd), da.narrow(1, 3 * hd, hd));
            let _ = dc.mul_out(&da_i, &gg);
            let _ = dc.mul_out(&da_f, &cp);
            let _ = dh_t.mul_out(&da_o, &tc);
            let sig_grad = da.narrow(1, 0, 3 * hd);
            let _ = Tensor::sigmoid_backward_grad_input(&sig_grad, &sig_grad, &g.narrow(1, 0, 3 * hd));
            let _ = dc.mul_out(&da_g, &gi);
            let _ = Tensor::tanh_backward_grad_input(&da_g, &da_g, &gg);
            if s > 0 {
                let mut carry = dc * &gf;
                let mut prev = dh.get(s - 1);
                if reset {
                    carry *= &keep;
                    let rec = full(&low(&da).mm(&w_hh_t)) * &keep;
                    prev += rec;
                } else {
                    add_mm(&mut prev, &da, &w_hh_t);
                }
                dc_carry = Some(carry);
            }
        }
        let da = d_gates.view([steps * n, 4 * hd]);
        let b = da.sum_dim_intlist(0, false, Kind::Float);
        // The products of all steps at once, with da cast once.
        let da_low = low(&da);
        let x = tr.x.narrow(0, stop, steps).reshape([steps * n, self.input]);
        let w_ih = mm(&x.tr(), &da_low);
        let mut hp = tr.h.narrow(0, stop, steps);
        let first_reset = (stop.max(1)..t_len).any(|t| tr.resets[t as usize]);
        if first_reset {
            // A new tensor, not `*=`: the trace stays unmasked.
            hp = &hp * tr.keep.narrow(0, stop, steps);
        }
        let w_hh = mm(&hp.reshape([steps * n, hd]).tr(), &da_low);
        let dx = need_dx.then(|| {
            let dx_tm = mm(&da_low, &self.w_ih.detach().tr()).view([steps, n, self.input]);
            let full =
                if stop > 0 { Tensor::cat(&[Tensor::zeros([stop, n, self.input], opts), dx_tm], 0) } else { dx_tm };
            full.transpose(0, 1)
        });
        LstmGrads { w_ih, w_hh, b, x: dx }
    }

    /// One step for acting: `x [E, in]`, state `(h, c)` `[E, H]` (already
    /// reset where needed). Returns the new `(h, c)`.
    pub fn step(&self, x: &Tensor, h: &Tensor, c: &Tensor) -> (Tensor, Tensor) {
        let hd = self.hidden;
        let g = self.b.addmm(x, &self.w_ih).addmm(h, &self.w_hh);
        let sig = g.narrow(1, 0, 3 * hd).sigmoid();
        let gg = g.narrow(1, 3 * hd, hd).tanh();
        let c_new = sig.narrow(1, hd, hd) * c + sig.narrow(1, 0, hd) * gg;
        let h_new = sig.narrow(1, 2 * hd, hd) * c_new.tanh();
        (h_new, c_new)
    }
}

/// Per-step "does any row reset here" flags from a keep mask `[N, T]`.
pub fn reset_steps(keep: &Tensor) -> Vec<bool> {
    let any: Tensor = keep.lt(0.5).any_dim(0, false).to_device(tch::Device::Cpu);
    Vec::<bool>::try_from(&any).expect("bool vector")
}

#[cfg(test)]
mod tests {
    use super::*;
    use tch::Device;

    /// The same recurrence written with autograd-tracked ops, as ground
    /// truth; the state is cut from the graph before step `stop` (burn-in).
    fn autograd_lstm(l: &Lstm, x: &Tensor, keep: &Tensor, stop: i64, init: Option<&Tensor>) -> Tensor {
        let (n, t_len) = (x.size()[0], x.size()[1]);
        let hd = l.hidden;
        let (mut h, mut c) = match init {
            Some(s) => (s.narrow(1, 0, hd).copy(), s.narrow(1, hd, hd).copy()),
            None => (Tensor::zeros([n, hd], (Kind::Float, Device::Cpu)), Tensor::zeros([n, hd], (Kind::Float, Device::Cpu))),
        };
        let mut outs = Vec::new();
        for t in 0..t_len {
            if t == stop {
                h = h.detach();
                c = c.detach();
            }
            let k = keep.narrow(1, t, 1);
            h = &h * &k;
            c = &c * &k;
            let g = x.select(1, t).matmul(&l.w_ih) + h.matmul(&l.w_hh) + &l.b;
            let i = g.narrow(1, 0, hd).sigmoid();
            let f = g.narrow(1, hd, hd).sigmoid();
            let o = g.narrow(1, 2 * hd, hd).sigmoid();
            let gg = g.narrow(1, 3 * hd, hd).tanh();
            c = f * &c + i * gg;
            h = o * c.tanh();
            outs.push(h.shallow_clone());
        }
        Tensor::stack(&outs, 1)
    }

    fn max_abs_diff(a: &Tensor, b: &Tensor) -> f64 {
        (a - b).abs().max().double_value(&[])
    }

    #[test]
    fn forward_and_backward_match_autograd_with_resets_and_burn_in() {
        check_against_autograd(false);
    }

    #[test]
    fn from_a_stored_state_forward_and_backward_match_autograd() {
        check_against_autograd(true);
    }

    fn check_against_autograd(from_state: bool) {
        tch::manual_seed(3);
        let mut b = GroupBuilder::new("t", Device::Cpu, 3);
        let l = Lstm::new(&mut b, "lstm", 5, 7, 0.0);
        let _g = b.finish();
        let (n, t_len, stop) = (4, 9, 2);
        let x = Tensor::randn([n, t_len, 5], (Kind::Float, Device::Cpu)).set_requires_grad(true);
        // Row 1 starts an episode at step 4, row 3 at steps 1 and 6.
        let keep = Tensor::ones([n, t_len], (Kind::Float, Device::Cpu));
        for (r, s) in [(1, 4), (3, 1), (3, 6)] {
            let _ = keep.get(r).get(s).fill_(0.0);
        }
        let resets = reset_steps(&keep);
        assert_eq!(resets.iter().filter(|r| **r).count(), 3);
        let w_out = Tensor::randn([n, t_len - stop, 7], (Kind::Float, Device::Cpu));

        let init = from_state.then(|| Tensor::randn([n, 14], (Kind::Float, Device::Cpu)));
        let (out, trace) = l.forward_from(&x.detach(), &keep, &resets, init.as_ref());
        let reference = autograd_lstm(&l, &x, &keep, stop, init.as_ref());
        assert!(max_abs_diff(&out, &reference) < 1e-6);

        let loss = (reference.narrow(1, stop, t_len - stop) * &w_out).sum(Kind::Float);
        let want = Tensor::run_backward(&[loss], &[&l.w_ih, &l.w_hh, &l.b, &x], false, false);
        let got = l.backward(&trace, &w_out, stop, true);
        let dx = got.x.unwrap();
        for (name, g, w) in [
            ("w_ih", &got.w_ih, &want[0]),
            ("w_hh", &got.w_hh, &want[1]),
            ("b", &got.b, &want[2]),
            ("x", &dx, &want[3]),
        ] {
            let d = max_abs_diff(g, w);
            assert!(d < 1e-5, "{name}: max diff {d}");
        }
        // Burn-in steps get no input gradient.
        assert_eq!(dx.narrow(1, 0, stop).abs().sum(Kind::Float).double_value(&[]), 0.0);
    }

    /// A stream cut into two windows, the second started from the state
    /// the first ended in, gives the outputs of one window over the whole
    /// stream: what a stored state buys.
    #[test]
    fn a_window_from_the_state_its_predecessor_ended_in_continues_the_stream() {
        tch::manual_seed(5);
        let mut b = GroupBuilder::new("t", Device::Cpu, 5);
        let l = Lstm::new(&mut b, "lstm", 3, 6, 0.0);
        let _g = b.finish();
        let x = Tensor::randn([2, 10, 3], (Kind::Float, Device::Cpu));
        let ones = |t: i64| Tensor::ones([2, t], (Kind::Float, Device::Cpu));
        let (whole, _) = l.forward(&x, &ones(10), &reset_steps(&ones(10)));
        let (first, tr) = l.forward(&x.narrow(1, 0, 4), &ones(4), &reset_steps(&ones(4)));
        let end = Tensor::cat(&[tr.h.get(4), tr.c.get(4)], 1);
        let (second, _) = l.forward_from(&x.narrow(1, 4, 6), &ones(6), &reset_steps(&ones(6)), Some(&end));
        assert!(max_abs_diff(&first, &whole.narrow(1, 0, 4)) < 1e-6);
        assert!(max_abs_diff(&second, &whole.narrow(1, 4, 6)) < 1e-6);
        let (cold, _) = l.forward(&x.narrow(1, 4, 6), &ones(6), &reset_steps(&ones(6)));
        assert!(max_abs_diff(&cold, &whole.narrow(1, 4, 6)) > 1e-3, "a zero start should differ");
        // An episode start at the window's first step zeroes the stored state.
        let keep = ones(6);
        let _ = keep.get(1).get(0).fill_(0.0);
        let (restart, _) = l.forward_from(&x.narrow(1, 4, 6), &keep, &reset_steps(&keep), Some(&end));
        assert!(max_abs_diff(&restart.get(1), &cold.get(1)) < 1e-6);
        assert!(max_abs_diff(&restart.get(0), &second.get(0)) < 1e-6);
    }

    #[test]
    fn step_matches_the_window_forward() {
        tch::manual_seed(4);
        let mut b = GroupBuilder::new("t", Device::Cpu, 4);
        let l = Lstm::new(&mut b, "lstm", 3, 6, 0.0);
        let _g = b.finish();
        let x = Tensor::randn([2, 5, 3], (Kind::Float, Device::Cpu));
        let keep = Tensor::ones([2, 5], (Kind::Float, Device::Cpu));
        let (out, _) = l.forward(&x, &keep, &reset_steps(&keep));
        let (mut h, mut c) =
            (Tensor::zeros([2, 6], (Kind::Float, Device::Cpu)), Tensor::zeros([2, 6], (Kind::Float, Device::Cpu)));
        tch::no_grad(|| {
            for t in 0..5 {
                (h, c) = l.step(&x.select(1, t), &h, &c);
                assert!(max_abs_diff(&h, &out.select(1, t)) < 1e-6);
            }
        });
    }

    #[test]
    fn the_forget_bias_is_added_to_the_forget_gate_only() {
        let bias = |fb: f64| {
            let mut b = GroupBuilder::new("t", Device::Cpu, 5);
            let _l = Lstm::new(&mut b, "lstm", 3, 6, fb);
            let g = b.finish();
            g.tensors()[g.index_of("lstm.b").unwrap()].copy()
        };
        let d = bias(2.0) - bias(0.0);
        // Gates [i, f, o, g] of 6 each: 2 on f, 0 elsewhere.
        let want: Vec<f32> = (0..24).map(|j| if (6..12).contains(&j) { 2.0 } else { 0.0 }).collect();
        assert!(max_abs_diff(&d, &Tensor::from_slice(&want)) < 1e-6, "{d}");
    }
}
