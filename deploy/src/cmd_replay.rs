//! `tcl replay`: the sequence replay server as a process.

use crate::serve;
use anyhow::{Context, Result};
use proto::transport::Sizing;
use proto::Config;
use replay::server::{self, ServerOptions};
use replay::Dims;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ReplayCmd {
    /// Run config (TOML).
    #[arg(long)]
    config: PathBuf,
    /// Shared-memory namespace of the run (`tcl/<run-id>/`).
    #[arg(long)]
    run_id: String,
    /// Checkpoint file: restored from when it exists, written every
    /// `replay.checkpoint_every_s` and at shutdown.
    #[arg(long)]
    checkpoint: Option<PathBuf>,
    /// Port of /metrics (default: metrics.base_port + 1; 0 = off).
    #[arg(long)]
    metrics_port: Option<u16>,
}

/// Observation and action sizes of the config's task.
pub fn task_dims(cfg: &Config) -> Result<Dims> {
    let env = actor::make_env(&cfg.env.task, &Default::default())?;
    let spec = env.spec();
    Ok(Dims { obs: spec.obs_dim(), act: spec.action_dim })
}

impl ReplayCmd {
    pub fn run(self) -> Result<()> {
        let cfg = Config::from_file(&self.config)?;
        let stop = serve::stop_flag();
        let mut registry = prometheus_client::registry::Registry::default();
        let metrics = replay::metrics::ReplayMetrics::register(&mut registry);
        let port = self.metrics_port.unwrap_or(if cfg.metrics.enabled { cfg.metrics.base_port + 1 } else { 0 });
        serve::serve_metrics(registry, port)?;
        let opts = ServerOptions {
            run_id: self.run_id.clone(),
            sizing: Sizing::from_config(&cfg),
            dims: task_dims(&cfg)?,
            replay: cfg.replay.clone(),
            batch_size: cfg.learner.batch_size,
            window: cfg.learner.l1 + cfg.learner.l2,
            updates_per_step: cfg.learner.updates_per_step,
            checkpoint: self.checkpoint.clone(),
            seed: cfg.run.seed,
            note: format!("task={} run={}", cfg.env.task, self.run_id),
        };
        let s = server::run(&opts, &metrics, stop).context("replay server")?;
        eprintln!(
            "replay: stopped; {} transitions inserted ({} restored), {} rejected, {} batches, {} checkpoints",
            s.inserted, s.restored, s.rejected, s.batches, s.checkpoints
        );
        Ok(())
    }
}
