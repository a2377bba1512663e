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
use proto::wire::{BatchArrays, BatchLayout, BatchView};
use tch::{Device, Kind, Tensor};

/// N windows of T frames, one f32 tensor per [`proto::wire::BatchArray`] (`[N, T, width]`
/// for obs and actions, `[N, T]` for reward and the 0/1 flags, `[N, S]` for
/// the windows' initial acting states); the fields
/// are [`BatchArrays`]' (`batch.obs`, `batch.mask`, ...).
#[derive(Debug)]
pub struct Batch(pub BatchArrays<Tensor>);

impl std::ops::Deref for Batch {
    type Target = BatchArrays<Tensor>;
    fn deref(&self) -> &BatchArrays<Tensor> {
        &self.0
    }
}

impl std::ops::DerefMut for Batch {
    fn deref_mut(&mut self) -> &mut BatchArrays<Tensor> {
        &mut self.0
    }
}

/// Shape of array `a` in a batch of `n` windows of `t` frames.
fn shape(a: proto::wire::BatchArray, n: i64, t: i64, layout: &BatchLayout) -> Vec<i64> {
    match (a.per_window(), a.width(layout)) {
        (true, d) => vec![n, d.unwrap_or(1) as i64],
        (false, Some(d)) => vec![n, t, d as i64],
        (false, None) => vec![n, t],
    }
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

    /// Builds a batch from a payload split by its layout.
    pub fn from_view(layout: &BatchLayout, view: BatchView<'_>) -> Result<Batch> {
        let (n, t) = (layout.n as i64, layout.t as i64);
        let arrays = view.try_map(|a, data| {
            let want = layout.array_len(a);
            if data.len() != want {
                return Err(LearnerError::batch(a.name(), format!("has {} floats, expected {want}", data.len())));
            }
            Ok(Tensor::f_from_slice(data)?.view(shape(a, n, t, layout).as_slice()))
        })?;
        Ok(Batch(arrays))
    }

    /// Builds a batch from a whole flat payload (replay -> learner).
    pub fn from_payload(layout: &BatchLayout, payload: &[f32]) -> Result<Batch> {
        let view = layout.view(payload).map_err(|e| LearnerError::batch("payload", e.to_string()))?;
        Self::from_view(layout, view)
    }

    /// The batch on `device` (no copy where it already is there).
    pub fn to_device(&self, device: Device) -> Batch {
        Batch(self.0.as_ref().map(|_, x| {
            if device.is_cuda() && x.device() == Device::Cpu {
                // Through pinned host memory: the copy to the GPU is one DMA.
                x.pin_memory(device).to_device_(device, x.kind(), true, false)
            } else {
                x.to_device(device)
            }
        }))
    }

    /// Checks kinds, shapes and values: T frames, the given widths, finite
    /// numbers, 0/1 flags.
    pub fn validate(&self, t: i64, obs_dim: i64, act_dim: i64, state_dim: i64) -> Result<()> {
        let n = self.n();
        if n < 1 {
            return Err(LearnerError::batch("obs", "has no windows"));
        }
        let layout = BatchLayout { n: n as usize, t: t as usize, obs_dim: obs_dim as usize, act_dim: act_dim as usize, state_dim: state_dim as usize };
        for (a, x) in self.iter() {
            let (name, dim) = (a.name(), a.width(&layout));
            let want = shape(a, n, t, &layout);
            if x.size() != want {
                return Err(LearnerError::batch(
                    name,
                    format!(
                        "has shape {:?}, expected {want:?} ({})",
                        x.size(),
                        match (a.per_window(), dim.is_some()) {
                            (true, _) => "N, 2 x learner.lstm_hidden (+ obs with learner.memory_deltas) with learner.initial_state = \"stored\", else 0",
                            (false, true) => "N, T = burn_in + l1 + l2, dim",
                            (false, false) => "N, T = burn_in + l1 + l2",
                        }
                    ),
                ));
            }
            if x.kind() != Kind::Float {
                return Err(LearnerError::batch(name, format!("has kind {:?}, expected Float (f32)", x.kind())));
            }
            if !a.is_flag() {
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
