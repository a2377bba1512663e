//! Resolving a config file into a [`Plan`]: the config, validated, with its
//! task's spec from the actor registry (a pure function: no environment is
//! built to learn the sizes).

use anyhow::{Context, Result};
use proto::plan::Plan;
use proto::Config;
use std::path::Path;

/// The plan of a validated config.
pub fn of(config: Config) -> Result<Plan> {
    let spec = actor::task_spec(config.env.task.name(), &actor::EnvOptions::from_config(&config.env))
        .with_context(|| format!("the spec of env.task = {} with its [env] options", config.env.task))?;
    Ok(Plan::new(config, spec)?)
}

/// Reads, validates and resolves a config file.
pub fn load(path: &Path) -> Result<Plan> {
    of(Config::from_file(path)?)
}
