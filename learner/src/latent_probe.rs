//! The latent-state probe of the paper's Sec. V-B (Fig. 6): a four-layer MLP
//! regression from a policy's memory representation to the privileged state
//! the observation leaves out (the pen's pose, the pendulum's velocity),
//! trained by MSE on one set of rollouts and scored on another.
//!
//! The score per target component is the coefficient of determination R² on
//! the held-out set: 1 - SSE / SST, with SST taken around the held-out mean.
//! R² near 1: the representation determines the hidden state; near 0: it
//! tells no more than the mean. Inputs and targets are standardised with the
//! training set's statistics.

use crate::error::{LearnerError, Result};
use tch::nn::{self, Module, OptimizerConfig};
use tch::{Device, Kind, Tensor};

/// Rows of (input, target) pairs, row-major.
#[derive(Debug, Clone, Default)]
pub struct ProbeData {
    pub x_dim: usize,
    pub y_dim: usize,
    pub x: Vec<f32>,
    pub y: Vec<f32>,
}

impl ProbeData {
    pub fn new(x_dim: usize, y_dim: usize) -> ProbeData {
        ProbeData { x_dim, y_dim, x: Vec::new(), y: Vec::new() }
    }

    /// Appends one pair; the lengths must be the declared dims.
    pub fn push(&mut self, x: &[f32], y: &[f32]) -> Result<()> {
        if x.len() != self.x_dim || y.len() != self.y_dim {
            return Err(LearnerError::Probe(format!(
                "a pair of {} inputs and {} targets does not fit dims {} and {}",
                x.len(),
                y.len(),
                self.x_dim,
                self.y_dim
            )));
        }
        self.x.extend_from_slice(x);
        self.y.extend_from_slice(y);
        Ok(())
    }

    pub fn len(&self) -> usize {
        match self.x.len().checked_div(self.x_dim) {
            Some(n) => n,
            None => self.y.len() / self.y_dim.max(1),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn tensors(&self) -> Result<(Tensor, Tensor)> {
        let n = self.len() as i64;
        let x = Tensor::f_from_slice(&self.x)?.view([n, self.x_dim as i64]);
        let y = Tensor::f_from_slice(&self.y)?.view([n, self.y_dim as i64]);
        Ok((x, y))
    }
}

/// Training settings of the probe.
#[derive(Debug, Clone)]
pub struct ProbeOptions {
    /// Width of the three hidden layers.
    pub hidden: i64,
    pub epochs: usize,
    pub batch: i64,
    pub lr: f64,
    pub seed: i64,
}

impl Default for ProbeOptions {
    fn default() -> Self {
        ProbeOptions { hidden: 256, epochs: 30, batch: 256, lr: 1e-3, seed: 0 }
    }
}

/// Held-out scores per target component.
#[derive(Debug, Clone)]
pub struct ProbeScore {
    /// R² per component.
    pub r2: Vec<f64>,
    /// MSE per component, in the target's own units.
    pub mse: Vec<f64>,
    /// The held-out predictions, row-major like the targets.
    pub predicted: Vec<f32>,
}

impl ProbeScore {
    pub fn mean_r2(&self) -> f64 {
        self.r2.iter().sum::<f64>() / self.r2.len().max(1) as f64
    }
}

/// Mean and std per column (std floored so constant columns stay finite).
fn column_stats(t: &Tensor) -> (Tensor, Tensor) {
    let mean = t.mean_dim(0, true, Kind::Float);
    let std = t.std_dim(0, false, true).clamp_min(1e-6);
    (mean, std)
}

/// Four linear layers with ReLU between them: in -> h -> h -> h -> out.
fn probe_net(vs: &nn::Path, x_dim: i64, hidden: i64, y_dim: i64) -> nn::Sequential {
    let cfg = nn::LinearConfig::default();
    nn::seq()
        .add(nn::linear(vs / "l1", x_dim, hidden, cfg))
        .add_fn(|x| x.relu())
        .add(nn::linear(vs / "l2", hidden, hidden, cfg))
        .add_fn(|x| x.relu())
        .add(nn::linear(vs / "l3", hidden, hidden, cfg))
        .add_fn(|x| x.relu())
        .add(nn::linear(vs / "l4", hidden, y_dim, cfg))
}

/// R² and MSE of `pred` against `y` per column.
pub fn r_squared(pred: &Tensor, y: &Tensor) -> (Vec<f64>, Vec<f64>) {
    let err = (pred - y).square().mean_dim(0, false, Kind::Float);
    let var = (y - y.mean_dim(0, true, Kind::Float)).square().mean_dim(0, false, Kind::Float);
    let mse: Vec<f32> = Vec::<f32>::try_from(err.shallow_clone()).expect("f32 column");
    let var: Vec<f32> = Vec::<f32>::try_from(var).expect("f32 column");
    let r2 = mse.iter().zip(&var).map(|(e, v)| if *v > 0.0 { 1.0 - *e as f64 / *v as f64 } else { 0.0 }).collect();
    (r2, mse.iter().map(|e| *e as f64).collect())
}

/// Trains the probe on `train` and scores it on `test` (paper Sec. V-B).
pub fn fit_probe(train: &ProbeData, test: &ProbeData, opts: &ProbeOptions) -> Result<ProbeScore> {
    if train.x_dim != test.x_dim || train.y_dim != test.y_dim {
        return Err(LearnerError::Probe(format!(
            "train pairs ({} -> {}) and test pairs ({} -> {}) differ in dims",
            train.x_dim, train.y_dim, test.x_dim, test.y_dim
        )));
    }
    if train.len() < 2 || test.len() < 2 {
        return Err(LearnerError::Probe(format!("needs at least 2 train and 2 test pairs, got {} and {}", train.len(), test.len())));
    }
    if let Some(i) = train.x.iter().chain(&train.y).chain(&test.x).chain(&test.y).position(|v| !v.is_finite()) {
        return Err(LearnerError::Probe(format!("non-finite value at flat index {i} of the probe data")));
    }
    tch::manual_seed(opts.seed);
    let (x, y) = train.tensors()?;
    let (tx, ty) = test.tensors()?;
    let (xm, xs) = column_stats(&x);
    let (ym, ys) = column_stats(&y);
    let norm_x = |t: &Tensor| (t - &xm) / &xs;
    let (x, y) = (norm_x(&x), (&y - &ym) / &ys);
    let vs = nn::VarStore::new(Device::Cpu);
    let net = probe_net(&vs.root(), train.x_dim as i64, opts.hidden, train.y_dim as i64);
    let mut opt = nn::Adam::default().build(&vs, opts.lr)?;
    let n = train.len() as i64;
    for _ in 0..opts.epochs {
        let perm = Tensor::randperm(n, (Kind::Int64, Device::Cpu));
        let mut start = 0;
        while start < n {
            let idx = perm.narrow(0, start, opts.batch.min(n - start));
            let loss = (net.forward(&x.index_select(0, &idx)) - y.index_select(0, &idx)).square().mean(Kind::Float);
            opt.backward_step(&loss);
            start += opts.batch;
        }
    }
    let pred = tch::no_grad(|| net.forward(&norm_x(&tx)) * &ys + &ym);
    let (r2, mse) = r_squared(&pred, &ty);
    let predicted = Vec::<f32>::try_from(pred.contiguous().view([-1]))?;
    Ok(ProbeScore { r2, mse, predicted })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::rng::Rng;

    /// Pairs whose target is `f(x)` plus noise of std `noise`.
    fn data(n: usize, seed: u64, noise: f64, f: impl Fn(&[f32]) -> Vec<f32>) -> ProbeData {
        let mut rng = Rng::seed_from(seed);
        let mut d = ProbeData::new(4, 2);
        for _ in 0..n {
            let x: Vec<f32> = (0..4).map(|_| rng.normal() as f32).collect();
            let y: Vec<f32> = f(&x).iter().map(|v| v + (noise * rng.normal()) as f32).collect();
            d.push(&x, &y).unwrap();
        }
        d
    }

    #[test]
    fn r_squared_is_one_for_a_perfect_fit_and_zero_for_the_mean() {
        let y = Tensor::from_slice(&[1.0f32, 2.0, 3.0, 4.0, 5.0, 9.0]).view([3, 2]);
        let (r2, mse) = r_squared(&y, &y);
        assert_eq!(r2, vec![1.0, 1.0]);
        assert_eq!(mse, vec![0.0, 0.0]);
        let mean = y.mean_dim(0, true, Kind::Float).expand([3, 2], false);
        let (r2, mse) = r_squared(&mean, &y);
        assert!(r2.iter().all(|r| r.abs() < 1e-6), "{r2:?}");
        // Column 0 is 1, 3, 5: variance 8/3.
        assert!((mse[0] - 8.0 / 3.0).abs() < 1e-5, "{mse:?}");
    }

    #[test]
    fn a_nonlinear_function_of_the_input_is_recovered_and_noise_is_not() {
        let f = |x: &[f32]| vec![x[0] * x[1], (x[2] as f64).sin() as f32 * 2.0];
        let opts = ProbeOptions { epochs: 40, ..Default::default() };
        let s = fit_probe(&data(4000, 1, 0.0, f), &data(1000, 2, 0.0, f), &opts).unwrap();
        assert!(s.r2.iter().all(|r| *r > 0.9), "{:?}", s.r2);
        // Targets independent of the input: nothing to recover.
        let g = |_: &[f32]| vec![0.0, 0.0];
        let s = fit_probe(&data(4000, 3, 1.0, g), &data(1000, 4, 1.0, g), &opts).unwrap();
        assert!(s.r2.iter().all(|r| *r < 0.1), "{:?}", s.r2);
    }

    #[test]
    fn bad_probe_data_is_refused_with_its_reason() {
        let mut d = ProbeData::new(2, 1);
        assert!(d.push(&[1.0], &[0.0]).unwrap_err().to_string().contains("does not fit"));
        d.push(&[1.0, f32::NAN], &[0.0]).unwrap();
        d.push(&[1.0, 2.0], &[1.0]).unwrap();
        let e = fit_probe(&d, &d, &ProbeOptions::default()).unwrap_err().to_string();
        assert!(e.contains("non-finite"), "{e}");
        let other = ProbeData::new(3, 1);
        assert!(fit_probe(&d, &other, &ProbeOptions::default()).unwrap_err().to_string().contains("differ"));
    }
}
