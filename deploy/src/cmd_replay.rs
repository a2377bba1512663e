//! `tcl replay`: the sequence replay server as a process.

use crate::serve;
use anyhow::{Context, Result};
use proto::transport::Sizing;
use proto::Config;
use replay::server::{self, ServerOptions};
use replay::Dims;
use std::path::PathBuf;

#[derive(clap::Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct ReplayCmd {
    #[command(subcommand)]
    sub: Option<DatasetCmd>,
    /// Run config (TOML).
    #[arg(long, required = true)]
    config: Option<PathBuf>,
    /// Shared-memory namespace of the run (`tcl/<run-id>/`).
    #[arg(long, required = true)]
    run_id: Option<String>,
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
    let env = actor::make_env(&cfg.env.task, &actor::EnvOptions::from_config(&cfg.env))?;
    let spec = env.spec();
    Ok(Dims { obs: spec.obs_dim(), act: spec.action_dim })
}

/// Offline datasets: the replay checkpoint format without the run's limiter
/// and RNG state (see `replay/src/checkpoint.rs`), loaded with
/// `replay.dataset`.
#[derive(clap::Subcommand)]
pub enum DatasetCmd {
    /// Write a replay checkpoint out as a dataset for offline training.
    Export {
        /// A replay checkpoint (runs/<run>/checkpoints/replay.ckpt).
        checkpoint: PathBuf,
        /// The dataset file to write.
        out: PathBuf,
    },
    /// Print what a checkpoint or dataset holds.
    Info { file: PathBuf },
}

impl DatasetCmd {
    fn run(self) -> Result<()> {
        match self {
            DatasetCmd::Export { checkpoint, out } => {
                let r = replay::checkpoint::load(&checkpoint, None, None)?;
                let note = format!("dataset exported from {}; {}", checkpoint.display(), r.note);
                replay::checkpoint::save(&out, &r.store, Default::default(), [0; 4], &note)?;
                println!("{}: {} transitions", out.display(), r.store.len());
            }
            DatasetCmd::Info { file } => {
                let r = replay::checkpoint::load(&file, None, None)?;
                let s = &r.store;
                let rets = s.episode_returns();
                let mean = rets.iter().sum::<f64>() / rets.len().max(1) as f64;
                let std = (rets.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / rets.len().max(1) as f64).sqrt();
                println!("file: {}", file.display());
                println!("note: {}", r.note);
                println!("dims: obs {} action {}", s.dims().obs, s.dims().act);
                println!("transitions: {} stored of {} inserted, capacity {}", s.len(), s.inserted(), s.capacity());
                println!("streams: {}", s.streams().len());
                println!("complete episodes: {} (return {mean:.2} ± {std:.2})", rets.len());
                println!("memory: {} bytes", s.memory_bytes());
            }
        }
        Ok(())
    }
}

impl ReplayCmd {
    pub fn run(self) -> Result<()> {
        if let Some(sub) = self.sub {
            return sub.run();
        }
        let (Some(config), Some(run_id)) = (self.config.as_ref(), self.run_id.clone()) else {
            anyhow::bail!("tcl replay needs --config and --run-id (or a subcommand: export, info)");
        };
        let cfg = Config::from_file(config)?;
        let stop = serve::stop_flag();
        let mut registry = prometheus_client::registry::Registry::default();
        let metrics = replay::metrics::ReplayMetrics::register(&mut registry);
        let port = self.metrics_port.unwrap_or(if cfg.metrics.enabled { cfg.metrics.base_port + 1 } else { 0 });
        serve::serve_metrics(registry, port)?;
        let opts = ServerOptions {
            run_id: run_id.clone(),
            sizing: Sizing::from_config(&cfg),
            dims: task_dims(&cfg)?,
            replay: cfg.replay.clone(),
            batch_size: cfg.learner.batch_size,
            window: cfg.learner.l1 + cfg.learner.l2,
            updates_per_step: cfg.learner.updates_per_step,
            checkpoint: self.checkpoint.clone(),
            dataset: (!cfg.replay.dataset.is_empty()).then(|| PathBuf::from(&cfg.replay.dataset)),
            offline: cfg.env.actors == 0 && cfg.env.exec_actors.is_empty(),
            seed: cfg.run.seed,
            note: format!("task={} run={run_id}", cfg.env.task),
        };
        let s = server::run(&opts, &metrics, stop).context("replay server")?;
        eprintln!(
            "replay: stopped; {} transitions inserted ({} restored), {} rejected, {} batches, {} checkpoints",
            s.inserted, s.restored, s.rejected, s.batches, s.checkpoints
        );
        Ok(())
    }
}
