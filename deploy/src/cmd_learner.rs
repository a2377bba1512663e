//! `tcl learner`: the learner process (`learner::server::run`): arguments,
//! wiring and exit codes only. Report lines (`update v=1 ...`) go to stdout
//! about once a second; notes go to stderr.

use crate::plan;
use crate::serve;
use anyhow::{Context, Result};
use learner::metrics::LearnerMetrics;
use learner::server::{self, ServerOptions};
use proto::plan::Process;
use std::io::Write;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct LearnerCmd {
    #[arg(long)]
    config: PathBuf,
    #[arg(long)]
    run_id: String,
    /// Directory of the learner checkpoint: restored from when present,
    /// written every learner.checkpoint_every updates and at shutdown.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Port of /metrics (default: metrics.base_port + 2; 0 = off).
    #[arg(long)]
    metrics_port: Option<u16>,
}

/// Offline algorithms: the mean and std (+ 1e-3, as TD3+BC) of the
/// dataset's observations.
fn dataset_obs_stats(plan: &proto::plan::Plan) -> Result<Option<(Vec<f32>, Vec<f32>)>> {
    let c = &plan.config;
    if !c.learner.algo.behaviour_cloning() || c.replay.dataset.is_empty() {
        return Ok(None);
    }
    let dims = replay::store::Dims { obs: plan.spec.obs_dim(), act: plan.spec.action_dim };
    let path = std::path::Path::new(&c.replay.dataset);
    let store = replay::server::load_dataset(path, dims, c.replay.capacity)?.store;
    let (mean, std) = store.obs_mean_std();
    Ok(Some((mean, std.into_iter().map(|s| s + 1e-3).collect())))
}

impl LearnerCmd {
    pub fn run(self) -> Result<()> {
        let plan = plan::load(&self.config)?;
        let stop = serve::stop_flag();
        tch::set_num_threads(plan.config.learner.threads as i32);
        let mut registry = proto::metrics::run_registry(&self.run_id);
        let metrics = LearnerMetrics::register(&mut registry);
        serve::serve_metrics(registry, self.metrics_port.unwrap_or(plan.metrics_port(Process::Learner)))?;
        let obs_stats = dataset_obs_stats(&plan)?;
        let opts = ServerOptions { plan, run_id: self.run_id, checkpoint_dir: self.checkpoint_dir, obs_stats };
        let mut out = std::io::stdout();
        server::run(
            &opts,
            &metrics,
            stop,
            |r| {
                let _ = writeln!(out, "{r}");
                let _ = out.flush();
            },
            |note| eprintln!("learner: {note}"),
        )
        .context("learner")?;
        Ok(())
    }
}
