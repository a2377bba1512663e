//! `tcl config`: validate a config or print it resolved, with docs.

use anyhow::Result;
use clap::Subcommand;
use proto::Config;
use std::path::PathBuf;

#[derive(Subcommand)]
pub enum ConfigCmd {
    /// Check FILE: unknown keys, types and ranges; names the key on error.
    Check { file: PathBuf },
    /// Print FILE (or the defaults) resolved, every key with its doc and allowed values.
    Show { file: Option<PathBuf> },
}

impl ConfigCmd {
    pub fn run(self) -> Result<()> {
        match self {
            ConfigCmd::Check { file } => {
                // The keys, then what follows from the task (its spec).
                crate::plan::load(&file)?;
                println!("{}: ok", file.display());
            }
            ConfigCmd::Show { file } => {
                let cfg = match file {
                    Some(f) => Config::from_file(&f)?,
                    None => Config::default(),
                };
                print!("{}", cfg.to_documented_toml());
                let p = learner::precision::resolve(cfg.learner.precision, cfg.learner.device, &learner::precision::cpu_bf16());
                println!("\n# learner.precision resolves to {} ({})", p.precision, p.why);
                if let Some(w) = p.warning {
                    println!("# warning: {w}");
                }
            }
        }
        Ok(())
    }
}
