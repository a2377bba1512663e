//! The learner's input: a batch of N replay windows of T = burn_in + L1 + L2
//! consecutive frames of one (actor, env) stream, as contiguous tensors.
//!
//! Frame t of a window carries o_t, the action a_t taken from it, the
//! reward r_{t+1} that followed, a_{t-1} (`prev_action`) and the flags.
//! The next observation of step t is frame t + 1 of the same window, so
//! critic targets exist for steps 0..T-2. After the last step of an episode
//! the stream holds a frame with only the final observation (flag
//! `FINAL_OBS` on the wire): it has `mask = 0` (never a training step) but
//! serves as o_{t+1} of the truncated or terminated step before it. Frames
//! past the end of a stream are padding with `mask = 0`.
//!
//! Requirement on the sampler: every valid (`mask = 1`) step t < T-1 that is
//! not terminated is followed in the window by its o_{t+1}.

use crate::error::{LearnerError, Result};
use tch::{Device, Kind, Tensor};

/// N windows of T frames. Every tensor is f32; flags are 0/1.
#[derive(Debug)]
pub struct Batch {
    /// o_t, `[N, T, obs_dim]`.
    pub obs: Tensor,
    /// a_t, `[N, T, act_dim]`, in env units.
    pub action: Tensor,
    /// a_{t-1}, `[N, T, act_dim]` (ignored, taken as zero, where `first`).
    pub prev_action: Tensor,
    /// r_{t+1}, `[N, T]`.
    pub reward: Tensor,
    /// The episode ended in a terminal state after step t (no bootstrap), `[N, T]`.
    pub terminated: Tensor,
    /// The episode was cut after step t (bootstrap through it), `[N, T]`.
    pub truncated: Tensor,
    /// Step t is a valid training step, `[N, T]`.
    pub mask: Tensor,
    /// Step t is the first of an episode (the LSTM state is zero there), `[N, T]`.
    pub first: Tensor,
}

/// The per-field host data of a batch, for [`Batch::from_slices`].
pub struct BatchSlices<'a> {
    pub obs: &'a [f32],
    pub action: &'a [f32],
    pub prev_action: &'a [f32],
    pub reward: &'a [f32],
    pub terminated: &'a [f32],
    pub truncated: &'a [f32],
    pub mask: &'a [f32],
    pub first: &'a [f32],
}

impl Batch {
    /// Number of windows.
    pub fn n(&self) -> i64 {
        self.obs.size()[0]
    }

    /// Frames per window.
    pub fn t(&self) -> i64 {
        self.obs.size()[1]
    }

    /// Builds a batch from row-major host slices (`[N, T, dim]` resp. `[N, T]`).
    pub fn from_slices(n: i64, t: i64, obs_dim: i64, act_dim: i64, s: BatchSlices<'_>) -> Result<Batch> {
        let field = |name: &'static str, data: &[f32], dim: Option<i64>| -> Result<Tensor> {
            let want = (n * t * dim.unwrap_or(1)) as usize;
            if data.len() != want {
                return Err(LearnerError::batch(name, format!("has {} floats, expected {want}", data.len())));
            }
            let x = Tensor::f_from_slice(data)?;
            Ok(match dim {
                Some(d) => x.view([n, t, d]),
                None => x.view([n, t]),
            })
        };
        Ok(Batch {
            obs: field("obs", s.obs, Some(obs_dim))?,
            action: field("action", s.action, Some(act_dim))?,
            prev_action: field("prev_action", s.prev_action, Some(act_dim))?,
            reward: field("reward", s.reward, None)?,
            terminated: field("terminated", s.terminated, None)?,
            truncated: field("truncated", s.truncated, None)?,
            mask: field("mask", s.mask, None)?,
            first: field("first", s.first, None)?,
        })
    }

    /// The batch on `device` (no copy where it already is there).
    pub fn to_device(&self, device: Device) -> Batch {
        let m = |x: &Tensor| x.to_device(device);
        Batch {
            obs: m(&self.obs),
            action: m(&self.action),
            prev_action: m(&self.prev_action),
            reward: m(&self.reward),
            terminated: m(&self.terminated),
            truncated: m(&self.truncated),
            mask: m(&self.mask),
            first: m(&self.first),
        }
    }

    /// Checks kinds, shapes and values: T frames, the given widths, finite
    /// numbers, 0/1 flags.
    pub fn validate(&self, t: i64, obs_dim: i64, act_dim: i64) -> Result<()> {
        let n = self.n();
        let fields: [(&'static str, &Tensor, Option<i64>); 8] = [
            ("obs", &self.obs, Some(obs_dim)),
            ("action", &self.action, Some(act_dim)),
            ("prev_action", &self.prev_action, Some(act_dim)),
            ("reward", &self.reward, None),
            ("terminated", &self.terminated, None),
            ("truncated", &self.truncated, None),
            ("mask", &self.mask, None),
            ("first", &self.first, None),
        ];
        if n < 1 {
            return Err(LearnerError::batch("obs", "has no windows"));
        }
        for (name, x, dim) in fields {
            let want: Vec<i64> = match dim {
                Some(d) => vec![n, t, d],
                None => vec![n, t],
            };
            if x.size() != want {
                return Err(LearnerError::batch(
                    name,
                    format!(
                        "has shape {:?}, expected {want:?} (N, T = burn_in + l1 + l2{})",
                        x.size(),
                        if dim.is_some() { ", dim" } else { "" }
                    ),
                ));
            }
            if x.kind() != Kind::Float {
                return Err(LearnerError::batch(name, format!("has kind {:?}, expected Float (f32)", x.kind())));
            }
            if dim.is_some() || name == "reward" {
                let bad = x.isfinite().logical_not().nonzero();
                if bad.size()[0] > 0 {
                    let idx = Vec::<i64>::try_from(bad.get(0)).unwrap_or_default();
                    return Err(LearnerError::batch(name, format!("is not finite at index {idx:?}")));
                }
            } else {
                let bad = x.ne(0.0).logical_and(&x.ne(1.0)).nonzero();
                if bad.size()[0] > 0 {
                    let idx = Vec::<i64>::try_from(bad.get(0)).unwrap_or_default();
                    return Err(LearnerError::batch(name, format!("is not a 0/1 flag at index {idx:?}")));
                }
            }
        }
        Ok(())
    }
}
