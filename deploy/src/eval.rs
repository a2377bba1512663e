//! `tcl eval` and the end of `tcl launch`: evaluate a trained policy and
//! draw the run's curves.

use crate::policy::TorchPolicy;
use crate::rundir::RunDir;
use actor::acting::{self, EvalResult, Policy};
use anyhow::{bail, Context, Result};
use proto::Config;
use std::path::{Path, PathBuf};

/// The first episode seed of a deterministic evaluation (`tcl eval`, the
/// launch's final one, the probe's), apart from the training episodes'.
pub const EVAL_SEED: u64 = 1_000_000;

#[derive(clap::Args)]
pub struct EvalCmd {
    /// A run directory, a sweep cell (curves/<cell>/ with a kept policy),
    /// or an acting snapshot file (checkpoints/acting.bin).
    target: PathBuf,
    /// Episodes to run.
    #[arg(long, default_value_t = 10)]
    episodes: usize,
    /// Evaluate on another task with the same observation and action layout
    /// (e.g. an unseen object), without retraining.
    #[arg(long)]
    task: Option<String>,
    /// Put another object in the hand (pen tasks: cylinder-small, cylinder-long, cylinder-heavy, hammer;
    /// pick-screwdriver-touch: driver-small, core-of-wrap, rack-post, hammer).
    #[arg(long, conflicts_with = "objects")]
    object: Option<String>,
    /// The unseen-object table (the paper's Table I, in simulation): one row
    /// per object, the trained one first, e.g. `--objects pen,cylinder-small,hammer`
    /// or `--objects driver,driver-small,core-of-wrap,rack-post,hammer`;
    /// printed, and written to objects.csv and objects.md beside the snapshot's run.
    #[arg(long, value_delimiter = ',')]
    objects: Vec<String>,
    /// Config of the run (only needed for a snapshot file outside its run directory).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Seed of the first episode.
    #[arg(long, default_value_t = EVAL_SEED)]
    seed: u64,
}

/// Config and snapshot path of a run directory, a sweep's kept cell
/// (`curves/<cell>/`: config and policy side by side) or a snapshot file.
fn locate(target: &Path, config: Option<&Path>) -> Result<(Config, PathBuf)> {
    let kept = target.join(crate::kept::POLICY);
    let (beside, snap) = if target.is_dir() && kept.is_file() {
        (Some(target.join("config.toml")), kept)
    } else if target.is_dir() && !(RunDir { root: target.to_owned() }).checkpoints().is_dir() {
        bail!("{}: neither a run directory nor a sweep cell with its policy (a cell keeps it once it stops or finishes)", target.display());
    } else if target.is_dir() {
        let run = RunDir::open(target)?;
        let cfg = match config {
            Some(c) => Config::from_file(c)?,
            None => run.load_config()?,
        };
        return Ok((cfg, run.checkpoints().join(learner::server::ACTING_FILE)));
    } else {
        (target.parent().and_then(Path::parent).map(|run| run.join("config.toml")), target.to_owned())
    };
    let cfg_path = config.map(Path::to_owned).or(beside).context("give --config for a snapshot outside its run directory")?;
    Ok((Config::from_file(&cfg_path)?, snap))
}

/// A run's policy loaded from its acting snapshot, with an env to run it on.
pub struct Loaded {
    pub cfg: Config,
    pub task: String,
    pub env: Box<dyn actor::Env>,
    pub policy: TorchPolicy,
    /// The snapshot loaded into `policy`.
    pub params: Vec<f32>,
    pub version: u64,
    pub updates: u64,
}

/// Loads the snapshot of a run directory or snapshot file into its network,
/// on the run's task or on `task` / `object` when given.
pub fn load_policy(target: &Path, config: Option<&Path>, task: Option<&str>, object: Option<&str>) -> Result<Loaded> {
    let (cfg, snap) = locate(target, config)?;
    let task = task.unwrap_or(cfg.env.task.name()).to_string();
    let mut opts = actor::EnvOptions::from_config(&cfg.env);
    if let Some(o) = object {
        opts.object = Some(o.to_string());
    }
    let env = actor::make_env(&task, &opts)?;
    let spec = env.spec().clone();
    let mut policy = TorchPolicy::new(&cfg, &spec, 1).with_context(|| format!("task {task} does not fit the run's networks"))?;
    let learner::acting_file::ActingFile { layout_hash: hash, version, updates, params } = learner::acting_file::load(&snap)?;
    if hash != policy.layout_hash() || params.len() != policy.param_len() {
        bail!(
            "{} holds a network with layout hash {hash:#x} ({} floats); the config and task {task} give {:#x} ({} floats)",
            snap.display(),
            params.len(),
            policy.layout_hash(),
            policy.param_len()
        );
    }
    policy.load_flat(&params);
    Ok(Loaded { cfg, task, env, policy, params, version, updates })
}

/// Runs `episodes` deterministic episodes of the snapshot's policy.
pub fn evaluate(target: &Path, config: Option<&Path>, task: Option<&str>, object: Option<&str>, episodes: usize, seed: u64) -> Result<(EvalResult, u64, u64)> {
    let mut l = load_policy(target, config, task, object)?;
    Ok((acting::evaluate(&mut l.env, &mut l.policy, episodes, seed)?, l.version, l.updates))
}

fn describe(r: &EvalResult, version: u64, updates: u64) -> String {
    format!(
        "return {:.1} ± {:.1} over {} episodes, success {:.0}%, {:.0} steps an episode, {} ended by the time limit (snapshot v{version}, {updates} updates)",
        r.mean,
        r.std,
        r.returns.len(),
        100.0 * r.success,
        mean_length(r),
        r.time_limit
    )
}

/// Mean steps of `r`'s episodes.
fn mean_length(r: &EvalResult) -> f64 {
    r.lengths.iter().sum::<u64>() as f64 / r.lengths.len().max(1) as f64
}

/// One row of the unseen-object table.
struct ObjectRow {
    object: String,
    trained: bool,
    result: EvalResult,
}

/// The objects in table order: the one the policy was trained on first,
/// then the others as given, each once.
fn object_order(trained: &str, given: &[String]) -> Vec<String> {
    let mut v = vec![trained.to_string()];
    for o in given {
        if !v.contains(o) {
            v.push(o.clone());
        }
    }
    v
}

fn objects_table(target: &Path, config: Option<&Path>, objects: &[String], episodes: usize, seed: u64) -> Result<(Vec<ObjectRow>, u64, u64, PathBuf)> {
    let (cfg, snap) = locate(target, config)?;
    let Some(default) = proto::config::objects_of(cfg.env.task).first() else {
        anyhow::bail!("--objects: env.task = {} takes no object (the pen tasks and pick-screwdriver-touch do)", cfg.env.task);
    };
    let trained = if cfg.env.object.is_empty() { default.to_string() } else { cfg.env.object.clone() };
    let mut rows = Vec::new();
    let (mut version, mut updates) = (0, 0);
    for object in object_order(&trained, objects) {
        let (r, v, u) = evaluate(target, config, None, Some(&object), episodes, seed).with_context(|| format!("object {object}"))?;
        (version, updates) = (v, u);
        rows.push(ObjectRow { trained: object == trained, object, result: r });
    }
    // Beside the run: the run directory, or the snapshot's run directory.
    let dir = if target.is_dir() { target.to_owned() } else { snap.parent().and_then(Path::parent).unwrap_or(Path::new(".")).to_owned() };
    Ok((rows, version, updates, dir))
}

fn write_objects(rows: &[ObjectRow], dir: &Path, version: u64, updates: u64) -> Result<String> {
    let mut md = String::from("| object | trained on | episodes | success rate | return |\n|---|---|---|---|---|\n");
    let mut csv = String::from("object,trained,episodes,success,return_mean,return_std,snapshot_version,updates\n");
    for r in rows {
        let e = &r.result;
        md.push_str(&format!("| {} | {} | {} | {:.0}% | {:.1} ± {:.1} |\n", r.object, if r.trained { "yes" } else { "no" }, e.returns.len(), 100.0 * e.success, e.mean, e.std));
        csv.push_str(&format!("{},{},{},{:.4},{:.4},{:.4},{version},{updates}\n", r.object, r.trained, e.returns.len(), e.success, e.mean, e.std));
    }
    std::fs::write(dir.join("objects.md"), &md).with_context(|| format!("write {}", dir.join("objects.md").display()))?;
    std::fs::write(dir.join("objects.csv"), csv).with_context(|| format!("write {}", dir.join("objects.csv").display()))?;
    Ok(md)
}

impl EvalCmd {
    pub fn run(self) -> Result<()> {
        if !self.objects.is_empty() {
            let (rows, v, u, dir) = objects_table(&self.target, self.config.as_deref(), &self.objects, self.episodes, self.seed)?;
            print!("{}", write_objects(&rows, &dir, v, u)?);
            println!("snapshot v{v}, {u} updates; written to {} and objects.md", dir.join("objects.csv").display());
            return Ok(());
        }
        let (r, v, u) = evaluate(&self.target, self.config.as_deref(), self.task.as_deref(), self.object.as_deref(), self.episodes, self.seed)?;
        println!("{}", describe(&r, v, u));
        Ok(())
    }
}


/// The evaluation at the end of a launch (`final_eval.toml` in the run).
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FinalEval {
    pub mean: f64,
    pub std: f64,
    pub success: f64,
    pub episodes: usize,
    pub snapshot_version: u64,
    pub updates: u64,
    /// Mean steps of an episode (0 in files written before it was kept).
    #[serde(default)]
    pub mean_length: f64,
    /// Episodes the time limit ended (truncated, not terminated).
    #[serde(default)]
    pub time_limit: usize,
}

/// After a launch: curves.png and a final evaluation (printed and written to `final_eval.toml`).
pub fn finish(root: &Path) -> Result<()> {
    let run = RunDir::open(root)?;
    let cfg = run.load_config()?;
    match crate::plot::plot(&[root.to_owned()], &run.curves_png(), false) {
        Ok(()) => println!("curves: {}", run.curves_png().display()),
        Err(e) => println!("curves: none ({e})"),
    }
    if run.checkpoints().join(learner::server::ACTING_FILE).exists() {
        let (r, v, u) = evaluate(root, None, None, None, cfg.actor.eval_episodes.max(10), EVAL_SEED)?;
        println!("eval: {}", describe(&r, v, u));
        let fe = FinalEval { mean: r.mean, std: r.std, success: r.success, episodes: r.returns.len(), snapshot_version: v, updates: u, mean_length: mean_length(&r), time_limit: r.time_limit };
        let text = toml::to_string(&fe).context("final eval as TOML")?;
        std::fs::write(run.final_eval(), text).with_context(|| format!("write {}", run.final_eval().display()))?;
    } else {
        println!("eval: no acting snapshot in {} yet", run.checkpoints().display());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_trained_object_comes_first_and_each_once() {
        let given: Vec<String> = ["hammer", "pen", "cylinder-small", "hammer"].map(String::from).to_vec();
        assert_eq!(object_order("pen", &given), ["pen", "hammer", "cylinder-small"]);
        assert_eq!(object_order("cylinder-long", &given), ["cylinder-long", "hammer", "pen", "cylinder-small"]);
    }
}
