//! Mixed precision (`learner.precision`): a bf16 update follows the f32 one
//! closely, keeps its state in f32, and checkpoints move between the two.

mod common;

use common::{batch, learner_with, state, tiny_config};
use learner::{Learner, UpdateStats};
use proto::config::Precision;
use std::collections::HashMap;
use tch::{Kind, Tensor};

fn learner(algo: &str, p: Precision) -> Learner {
    let mut c = tiny_config(algo, 6, 4, 4);
    c.learner.precision = p;
    // Wide enough that bf16 rounding averages out, small enough to be quick.
    (c.learner.hidden, c.learner.lstm_hidden) = (64, 32);
    learner_with(&c, 11)
}

/// Cosine between the two learners' change of each weight tensor that
/// the f32 update changed (Adam's first step is ~lr * sign(g), so a
/// tensor's cosine is the share of its gradient signs bf16 got right).
fn cosines(before: &HashMap<String, Tensor>, f: &Learner, h_before: &HashMap<String, Tensor>, h: &Learner) -> Vec<(String, f64)> {
    let (after_f, after_h) = (f.online_params(), h.online_params());
    let mut v: Vec<(String, f64)> = before
        .keys()
        .filter_map(|n| {
            let (df, dh) = ((&after_f[n] - &before[n]).to_kind(Kind::Double), (&after_h[n] - &h_before[n]).to_kind(Kind::Double));
            let norms = df.norm().double_value(&[]) * dh.norm().double_value(&[]);
            // Weight matrices: a few-element bias flips signs by chance.
            (df.numel() >= 64 && df.norm().double_value(&[]) > 0.0)
                .then(|| (n.clone(), if norms > 0.0 { (&df * &dh).sum(Kind::Double).double_value(&[]) / norms } else { 0.0 }))
        })
        .collect();
    v.sort_by(|a, b| a.1.total_cmp(&b.1));
    v
}

#[test]
fn a_bf16_update_follows_the_f32_update_and_keeps_f32_state() {
    for algo in ["td3-tcl", "td3-lstm", "sac", "ppo"] {
        let (mut f, mut h) = (learner(algo, Precision::F32), learner(algo, Precision::Bf16));
        assert_eq!(h.precision().precision, Precision::Bf16);
        let b = batch(&f, 2);
        let (before_f, before_h) = (f.online_params(), h.online_params());
        let sf: UpdateStats = f.update(&b).unwrap();
        let sh: UpdateStats = h.update(&b).unwrap();
        let cos = cosines(&before_f, &f, &before_h, &h);
        let (worst, c) = &cos[0];
        assert!(*c > 0.8, "{algo}: the bf16 step of {worst} points elsewhere (cosine {c:.3}; all: {cos:?})");
        // Not the f32 step exactly: the products really ran in bf16.
        assert!(cos.iter().any(|(_, c)| *c < 1.0 - 1e-9), "{algo}: bf16 gave the f32 step exactly");
        for (name, a, b) in [("critic loss", sf.critic_loss, sh.critic_loss), ("InfoNCE", sf.info_nce, sh.info_nce)] {
            if a.is_finite() {
                let rel = ((a - b) / a).abs();
                assert!(rel < 0.03, "{algo}: {name} {a} in f32, {b} in bf16");
            }
        }
        for (n, t) in state(&h) {
            assert_eq!(t.kind(), Kind::Float, "{algo}: state tensor {n} is not f32");
        }
    }
}

#[test]
fn a_checkpoint_written_in_one_precision_resumes_in_the_other() {
    for (from, to) in [(Precision::Bf16, Precision::F32), (Precision::F32, Precision::Bf16)] {
        let dir = std::env::temp_dir().join(format!("learner-precision-{}-{from}", std::process::id()));
        let mut a = learner("td3-tcl", from);
        for i in 0..2 {
            a.update(&batch(&a, i)).unwrap();
        }
        a.save_checkpoint(&dir).unwrap();
        let mut b = learner("td3-tcl", to);
        let r = b.load_checkpoint(&dir).unwrap();
        assert_eq!(r.updates, 2);
        common::assert_bit_equal(&state(&a), &state(&b));
        let s = b.update(&batch(&b, 7)).unwrap();
        assert!(s.critic_loss.is_finite() && b.updates() == 3, "{from} -> {to}: {s:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}
