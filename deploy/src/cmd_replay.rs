//! `tcl replay`: the sequence replay server as a process.

use crate::serve;
use anyhow::{Context, Result};
use crate::plan;
use proto::plan::Process;
use proto::Config;
use replay::server::{self, ServerOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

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

/// Dataset formats of `tcl replay export`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum DatasetFormat {
    /// The replay checkpoint format without the run's limiter and RNG state
    /// (`replay/src/checkpoint.rs`): one file.
    Tclr,
    /// A Minari dataset directory (HDF5; `replay/src/minari.rs`).
    Minari,
}

impl DatasetFormat {
    /// Readies `out` for a dataset of this format before any work is done
    /// for it: makes its parent directories, and refuses a Minari directory
    /// that already exists (a `tclr` file is replaced whole, atomically).
    pub fn prepare(self, out: &Path) -> Result<()> {
        if self == DatasetFormat::Minari && out.exists() {
            anyhow::bail!("{} already exists: a Minari dataset is written to a new directory (remove it or pick another --out)", out.display());
        }
        match out.parent().filter(|p| !p.as_os_str().is_empty()) {
            Some(dir) => std::fs::create_dir_all(dir).with_context(|| format!("create the directory {} of {}", dir.display(), out.display())),
            None => Ok(()),
        }
    }
}

/// Offline datasets, loaded with `replay.dataset`.
#[derive(clap::Subcommand)]
pub enum DatasetCmd {
    /// Write a replay checkpoint out as a dataset for offline training.
    Export {
        /// A replay checkpoint (runs/<run>/checkpoints/replay.ckpt).
        checkpoint: PathBuf,
        /// The dataset file (tclr) or directory (minari) to write.
        out: PathBuf,
        #[arg(long, value_enum, default_value_t = DatasetFormat::Tclr)]
        format: DatasetFormat,
        /// Minari dataset id, `(namespace/)name-v<version>`; default `tcl/<task>/<algo>-v0`.
        #[arg(long)]
        dataset_id: Option<String>,
        /// Run config of the checkpoint (task and algorithm); default: the
        /// run directory's config.toml.
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Print what a checkpoint, dataset file or Minari dataset holds.
    Info { file: PathBuf },
}

/// The config of the run a checkpoint belongs to.
fn run_config(checkpoint: &std::path::Path, config: Option<&std::path::Path>) -> Result<Config> {
    let path = match config {
        Some(c) => c.to_owned(),
        None => checkpoint
            .parent()
            .and_then(std::path::Path::parent)
            .map(|r| r.join("config.toml"))
            .filter(|p| p.exists())
            .context("give --config: the checkpoint is not inside a run directory with a config.toml")?,
    };
    Ok(Config::from_file(&path)?)
}

/// A store's figures; `capacity` is the one it was written with.
fn print_store(s: &replay::SequenceStore, capacity: usize) {
    let rets = s.episode_returns();
    let mean = rets.iter().sum::<f64>() / rets.len().max(1) as f64;
    let std = (rets.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / rets.len().max(1) as f64).sqrt();
    println!("dims: obs {} action {}", s.dims().obs, s.dims().act);
    println!("transitions: {} stored of {} inserted, capacity {capacity}", s.len(), s.inserted());
    println!("streams: {}", s.streams().len());
    println!("complete episodes: {} (return {mean:.2} ± {std:.2})", rets.len());
    println!("memory: {} bytes", s.memory_bytes());
}

impl DatasetCmd {
    fn run(self) -> Result<()> {
        if let DatasetCmd::Export { out, format, .. } = &self {
            format.prepare(out)?;
        }
        match self {
            DatasetCmd::Export { checkpoint, out, format: DatasetFormat::Tclr, .. } => {
                let r = replay::checkpoint::load(&checkpoint, None, None)?;
                let note = format!("dataset exported from {}; {}", checkpoint.display(), r.note);
                replay::checkpoint::save(&out, &r.store, Default::default(), [0; 4], &note)?;
                println!("{}: {} transitions", out.display(), r.store.len());
            }
            DatasetCmd::Export { checkpoint, out, format: DatasetFormat::Minari, dataset_id, config } => {
                let cfg = run_config(&checkpoint, config.as_deref())?;
                let r = replay::checkpoint::load(&checkpoint, None, None)?;
                let spec = plan::of(cfg.clone())?.spec;
                let id = dataset_id.unwrap_or_else(|| format!("tcl/{}/{}-v0", cfg.env.task, cfg.learner.algo));
                let description = format!("{} on {} by TCL-RL, exported from {}; {}", cfg.learner.algo, cfg.env.task, checkpoint.display(), r.note);
                let meta = replay::minari::ExportMeta { dataset_id: &id, spec: &spec, algorithm: cfg.learner.algo.name(), description: &description };
                let s = replay::minari::export(&r.store, &out, &meta)?;
                println!(
                    "{}: Minari dataset {id}: {} episodes, {} steps ({} complete episodes without a stored final observation left out)",
                    out.display(),
                    s.episodes,
                    s.steps,
                    s.without_final_obs
                );
                println!("load it with minari.load_dataset(\"{id}\") after placing it at $MINARI_DATASETS_PATH/{id}");
            }
            DatasetCmd::Info { file } if replay::minari::is_minari_dir(&file) => {
                let i = replay::minari::info(&file)?;
                let dims = replay::Dims { obs: i.obs_dim, act: i.act_dim };
                // Sized by what the file holds, not by what metadata.json claims.
                let frames = replay::minari::stored_frames(&file)?;
                let (store, _) = replay::minari::import(&file, dims, frames.max(1))?;
                println!("minari dataset: {} ({})", i.dataset_id, file.display());
                println!("algorithm: {}", i.algorithm);
                println!("description: {}", i.description);
                println!("episodes: {}, steps: {}", i.total_episodes, i.total_steps);
                print_store(&store, store.capacity());
            }
            DatasetCmd::Info { file } => {
                let r = replay::checkpoint::load(&file, None, None)?;
                println!("file: {}", file.display());
                println!("note: {}", r.note);
                print_store(&r.store, r.capacity);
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
        let plan = plan::load(config)?;
        let stop = serve::stop_flag();
        let mut registry = proto::metrics::run_registry(&run_id);
        let metrics = proto::metrics::ReplayMetrics::register(&mut registry);
        serve::serve_metrics(registry, self.metrics_port.unwrap_or(plan.metrics_port(Process::Replay)))?;
        let opts = ServerOptions::from_plan(&plan, &run_id, self.checkpoint.clone());
        let mut out = std::io::stdout();
        let s = server::run(&opts, &metrics, stop, |r| {
            let _ = writeln!(out, "{r}");
            let _ = out.flush();
        })
        .context("replay server")?;
        eprintln!(
            "replay: stopped; {} transitions inserted ({} restored), {} rejected, {} batches, {} checkpoints",
            s.inserted, s.restored, s.rejected, s.batches, s.checkpoints
        );
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::DatasetFormat;

    #[test]
    fn a_dataset_out_gets_its_directories_and_an_existing_minari_directory_is_refused_up_front() {
        let root = std::env::temp_dir().join(format!("tcl-dataset-out-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let file = root.join("new/dirs/data.tclr");
        DatasetFormat::Tclr.prepare(&file).unwrap();
        assert!(root.join("new/dirs").is_dir() && !file.exists(), "the parent is made, the file is not");
        let minari = root.join("minari/tcl/x-v0");
        DatasetFormat::Minari.prepare(&minari).unwrap();
        assert!(root.join("minari/tcl").is_dir() && !minari.exists());
        std::fs::create_dir_all(&minari).unwrap();
        let e = DatasetFormat::Minari.prepare(&minari).unwrap_err().to_string();
        assert!(e.contains("x-v0 already exists"), "{e}");
        // A file where a directory must go: the error names both.
        std::fs::write(&file, b"").unwrap();
        let e = DatasetFormat::Tclr.prepare(&file.join("x.tclr")).unwrap_err().to_string();
        assert!(e.contains("data.tclr") && e.contains("x.tclr"), "{e}");
        // A bare file name needs no directory.
        DatasetFormat::Tclr.prepare(std::path::Path::new("bare.tclr")).unwrap();
        std::fs::remove_dir_all(&root).unwrap();
    }
}
