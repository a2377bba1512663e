//! `tcl collect RUN_DIR --steps N --out DATASET`: rolls a trained policy,
//! with its run's exploration noise, into an offline dataset (the paper's
//! Fig. 5 trains the offline algorithms on data TD3+TCL collected), in the
//! project's format or as a Minari dataset, the same two kinds
//! `tcl replay export` writes and `replay.dataset` loads.

use crate::cmd_replay::DatasetFormat;
use crate::eval::load_policy;
use crate::progress::{Budget, StatusBar};
use anyhow::{Context, Result};
use proto::wire::{flags, TransitionHeader};
use replay::{Dims, SequenceStore};
use std::io::IsTerminal;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct CollectCmd {
    /// The run whose policy acts (its checkpoints/acting.bin), or a sweep
    /// cell (curves/<cell>/ with a kept policy).
    run: PathBuf,
    /// Env steps to collect.
    #[arg(long)]
    steps: u64,
    /// The dataset file (tclr) or directory (minari) to write.
    #[arg(long)]
    out: PathBuf,
    #[arg(long, value_enum, default_value_t = DatasetFormat::Tclr)]
    format: DatasetFormat,
    /// Exploration noise (default: the run's actor.expl_noise).
    #[arg(long)]
    noise: Option<f64>,
    /// Seed of the first episode.
    #[arg(long, default_value_t = 2_000_000)]
    seed: u64,
    /// Minari dataset id (default `tcl/<task>/<algo>-collected-v0`).
    #[arg(long)]
    dataset_id: Option<String>,
}

/// The record of step `t` of `episode` with `bits` of [`flags`].
fn header(episode: u64, t: u64, bits: u32, reward: f32, version: u64, dims: Dims) -> TransitionHeader {
    TransitionHeader { episode, step: t, policy_version: version, flags: bits, obs_dim: dims.obs as u32, act_dim: dims.act as u32, reward, ..Default::default() }
}

impl CollectCmd {
    pub fn run(self) -> Result<()> {
        anyhow::ensure!(self.steps > 0, "--steps must be at least 1");
        self.format.prepare(&self.out)?;
        let mut l = load_policy(&self.run, None, None, None)?;
        let spec = l.env.spec().clone();
        let dims = Dims { obs: spec.obs_dim(), act: spec.action_dim };
        let noise = self.noise.unwrap_or(l.cfg.actor.expl_noise);
        // Every step, and a final-observation record per episode.
        let mut store = SequenceStore::new((2 * self.steps) as usize, dims);
        let zero = vec![0.0f32; dims.act];
        let version = l.version;
        let mut bar = StatusBar::new(Budget::EnvSteps, self.steps, 0, std::io::stderr().is_terminal());
        let mut done = 0u64;
        let episodes = actor::acting::visit_rollouts(&mut l.env, &mut l.policy, self.steps, self.seed, noise, |v| {
            let st = v.outcome;
            let mut bits = if v.t == 0 { flags::FIRST } else { 0 };
            if st.terminated {
                bits |= flags::TERMINATED;
            } else if st.truncated {
                bits |= flags::TRUNCATED;
            }
            store.insert(&header(v.episode, v.t, bits, st.reward, version, dims), v.obs, v.action);
            if st.done() {
                store.insert(&header(v.episode, v.t + 1, flags::FINAL_OBS, 0.0, version, dims), &st.obs, &zero);
            }
            done += 1;
            if done.is_multiple_of(1000) {
                bar.update(done, &format!("{} episodes", v.episode + 1));
            }
        })?;
        bar.finish();
        let note = format!("collected by tcl collect from {} (snapshot v{version}, noise {noise}, {episodes} episodes)", self.run.display());
        match self.format {
            DatasetFormat::Tclr => {
                replay::checkpoint::save(&self.out, &store, Default::default(), [0; 4], &note).with_context(|| format!("write {}", self.out.display()))?;
            }
            DatasetFormat::Minari => {
                let algo = l.cfg.learner.algo.to_string();
                let id = self.dataset_id.clone().unwrap_or_else(|| format!("tcl/{}/{algo}-collected-v0", l.task));
                let meta = replay::minari::ExportMeta { dataset_id: &id, spec: &spec, algorithm: &algo, description: &note };
                replay::minari::export(&store, &self.out, &meta)?;
            }
        }
        let rets = store.episode_returns();
        let mean = rets.iter().sum::<f64>() / rets.len().max(1) as f64;
        println!("{}: {} transitions, {episodes} episodes ({} complete, return {mean:.1}), noise {noise}", self.out.display(), store.len(), rets.len());
        Ok(())
    }
}
