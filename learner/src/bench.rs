//! Update timing (not a test): synthetic windows with episode boundaries,
//! and the mean wall time of `Learner::update`. `tcl bench learner`
//! runs it side by side with the PyTorch reference `bench/reference.py`.

use crate::batch::Batch;
use crate::error::Result;
use crate::learner::Learner;
use crate::rng::SplitMix64;
use proto::config::Config;
use proto::spec::EnvSpec;
use proto::wire::BatchArrays;
use std::time::Instant;
use tch::{Device, Kind, Tensor};

/// N random windows of T frames where each window starts `offset` steps
/// into an episode of `episode_len` steps; a window that reaches the
/// episode's end holds the final-observation frame (mask 0) and then the
/// next episode (first = 1). Deterministic for a seed.
pub fn synthetic_batch(n: i64, t: i64, obs: i64, act: i64, episode_len: i64, seed: u64) -> Batch {
    let mut rng = SplitMix64::new(seed, 0x5eed);
    let offsets: Vec<i64> = (0..n).map(|_| (rng.next_u64() % (episode_len as u64 + 1)) as i64).collect();
    // Position of frame j of window i in its stream: the frame index inside
    // an episode of episode_len steps + 1 final-obs frame.
    let pos = Tensor::from_slice(&offsets).unsqueeze(1) + Tensor::arange(t, (Kind::Int64, Device::Cpu)).unsqueeze(0);
    let pos = pos.remainder(episode_len + 1);
    let flag = |x: Tensor| x.to_kind(Kind::Float);
    let uniform = |rng: &mut SplitMix64, shape: &[i64]| {
        Tensor::from_slice(&rng.uniform(shape.iter().product::<i64>() as usize, -1.0, 1.0)).view(shape)
    };
    Batch(BatchArrays {
        obs: rng.normal(&[n, t, obs], Device::Cpu),
        action: uniform(&mut rng, &[n, t, act]),
        prev_action: uniform(&mut rng, &[n, t, act]),
        reward: rng.normal(&[n, t], Device::Cpu),
        log_prob: rng.normal(&[n, t], Device::Cpu) - 1.0,
        terminated: Tensor::zeros([n, t], (Kind::Float, Device::Cpu)),
        truncated: flag(pos.eq(episode_len - 1)),
        mask: 1.0 - flag(pos.eq(episode_len)),
        first: flag(pos.eq(0)),
        state: Tensor::zeros([n, 0], (Kind::Float, Device::Cpu)),
    })
}

/// Seconds of CPU time this process has used (all threads).
pub fn process_cpu_s() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    // SAFETY: clock_gettime writes into the timespec we own.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// Timing of a run of updates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateTiming {
    /// Mean wall-clock milliseconds per update.
    pub wall_ms: f64,
    /// Mean process CPU milliseconds per update (all threads; includes
    /// OpenMP spin-waiting).
    pub cpu_ms: f64,
}

/// Mean time per update over `iters` updates (after `warmup`) of a learner
/// for `cfg` on `spec`, on `cfg.learner.device` (CPU: with
/// `cfg.learner.threads` threads; CUDA: batches from pinned host memory,
/// timed to the end of the update's work on the GPU).
pub fn update_ms(cfg: &Config, spec: &EnvSpec, warmup: usize, iters: usize) -> Result<UpdateTiming> {
    let device = crate::learner::device_from_config(&cfg.learner)?;
    let mut learner = Learner::new(cfg, spec, device, 0)?;
    let t = learner.window();
    let batches: Vec<Batch> = (0..4)
        .map(|i| {
            synthetic_batch(
                cfg.learner.batch_size as i64,
                t,
                spec.obs_dim() as i64,
                spec.action_dim as i64,
                200,
                i as u64,
            )
        })
        .collect();
    // With stored initial states: windows that start from a state.
    let sd = learner.state_dim();
    let batches: Vec<Batch> = batches
        .into_iter()
        .map(|mut b| {
            b.state = Tensor::rand([b.n(), sd], (Kind::Float, Device::Cpu)) - 0.5;
            b
        })
        .collect();
    for i in 0..warmup {
        learner.update(&batches[i % batches.len()])?;
    }
    let start = Instant::now();
    let cpu = process_cpu_s();
    for i in 0..iters {
        learner.update(&batches[i % batches.len()])?;
    }
    if let Device::Cuda(d) = device {
        tch::Cuda::synchronize(d as i64);
    }
    let per = |x: f64| x * 1e3 / iters.max(1) as f64;
    Ok(UpdateTiming { wall_ms: per(start.elapsed().as_secs_f64()), cpu_ms: per(process_cpu_s() - cpu) })
}
