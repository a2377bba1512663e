//! SAC's learned temperature alpha (Haarnoja et al. 2018b, section 5): one
//! scalar, optimised in log space by its own Adam (the actor's learning
//! rate) on the loss of [`crate::losses::temperature_loss`], stepped
//! together with the actor, so its Adam step count is the actor's.

use crate::adam::Adam;
use crate::error::{LearnerError, Result};
use crate::losses;
use tch::{Device, Kind, Tensor};

pub struct Temperature {
    /// log alpha, `[1]`.
    pub log_alpha: Tensor,
    pub adam: Adam,
    /// H of (18): `learner.target_entropy_per_action` times |A|.
    pub target_entropy: f64,
}

impl Temperature {
    pub fn new(init: f64, target_entropy: f64, lr: f64, device: Device) -> Temperature {
        let log_alpha = Tensor::from_slice(&[init.ln() as f32]).to_device(device);
        Temperature { log_alpha, adam: Adam::new(1, lr, device), target_entropy }
    }

    /// alpha, a scalar without gradient.
    pub fn alpha(&self) -> Tensor {
        self.log_alpha.detach().exp().reshape([])
    }

    /// The gradient of (18) in log alpha for the policy's `log_prob` of
    /// its own samples on the `mask`ed steps, `[1]`; refuses a non-finite one.
    pub fn gradient(&self, log_prob: &Tensor, mask: &Tensor, update: u64) -> Result<Tensor> {
        let log_alpha = self.log_alpha.detach().set_requires_grad(true);
        let loss = losses::temperature_loss(&log_alpha, log_prob, self.target_entropy, mask);
        let g = Tensor::f_run_backward(&[loss], &[log_alpha], false, false)?.remove(0);
        let v = g.double_value(&[0]);
        if !v.is_finite() {
            return Err(LearnerError::NonFinite { what: format!("gradient of the temperature ({v})"), update });
        }
        Ok(g.to_kind(Kind::Float))
    }

    /// One Adam step with a gradient from [`Temperature::gradient`].
    pub fn step(&mut self, grad: &Tensor) {
        self.adam.step(&self.log_alpha, grad);
    }

    /// Checkpoint entries: the value and its Adam moments.
    pub fn state_tensors(&self) -> Vec<(String, Tensor)> {
        vec![
            ("online/temperature/log_alpha".into(), self.log_alpha.shallow_clone()),
            ("adam_m/temperature/log_alpha".into(), self.adam.m.shallow_clone()),
            ("adam_v/temperature/log_alpha".into(), self.adam.v.shallow_clone()),
        ]
    }
}
