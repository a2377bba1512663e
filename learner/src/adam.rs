//! Adam over a flat parameter buffer, written out so that its moments and
//! step count can be checkpointed (tch's `nn::Optimizer` cannot export them)
//! and restored bit-exactly. Same update as `torch.optim.Adam` (no weight
//! decay, no amsgrad).

use tch::{Device, Kind, Tensor};

/// Adam state of one parameter group.
#[derive(Debug)]
pub struct Adam {
    pub lr: f64,
    pub beta1: f64,
    pub beta2: f64,
    pub eps: f64,
    /// Steps taken.
    pub step: u64,
    /// First moment, `[numel]`.
    pub m: Tensor,
    /// Second moment, `[numel]`.
    pub v: Tensor,
}

impl Adam {
    /// Fresh state for `numel` parameters (betas 0.9 / 0.999, eps 1e-8).
    pub fn new(numel: i64, lr: f64, device: Device) -> Self {
        let z = || Tensor::zeros([numel], (Kind::Float, device));
        Self { lr, beta1: 0.9, beta2: 0.999, eps: 1e-8, step: 0, m: z(), v: z() }
    }

    /// One step on the flat `param` with the flat gradient `grad`.
    pub fn step(&mut self, param: &Tensor, grad: &Tensor) {
        tch::no_grad(|| {
            self.step += 1;
            let _ = self.m.lerp_(grad, 1.0 - self.beta1);
            let _ = self.v.lerp_(&grad.square(), 1.0 - self.beta2);
            let bc1 = 1.0 - self.beta1.powi(self.step as i32);
            let bc2 = 1.0 - self.beta2.powi(self.step as i32);
            let mut denom = self.v.sqrt();
            denom /= bc2.sqrt();
            denom += self.eps;
            let mut p = param.shallow_clone();
            let _ = p.addcdiv_(&(&self.m * (-self.lr / bc1)), &denom);
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_each_parameter_by_lr_against_its_gradient_sign() {
        let p = Tensor::from_slice(&[1.0f32, 1.0, 1.0]);
        let g = Tensor::from_slice(&[0.5f32, -2.0, 0.0]);
        let mut a = Adam::new(3, 0.1, Device::Cpu);
        a.step(&p, &g);
        let v = Vec::<f32>::try_from(&p).unwrap();
        // Bias-corrected m / sqrt(v) = sign(g) on the first step.
        assert!((v[0] - 0.9).abs() < 1e-6 && (v[1] - 1.1).abs() < 1e-6 && v[2] == 1.0, "{v:?}");
        assert_eq!(a.step, 1);
    }
}
