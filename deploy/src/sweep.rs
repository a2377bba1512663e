//! `tcl sweep SPEC.toml`: a grid of tasks x algorithms x variants x seeds,
//! each cell a `tcl launch` run, `--jobs J` at a time, resumable: a
//! finished cell is skipped, a stopped one resumed, so a sweep can span
//! sessions. The sweep directory (`sweeps/<name>/` unless `--out`) holds
//! the cells' resolved configs (`configs/`), their runs (`runs/`), each
//! launch's own output (`logs/<cell>.log`), each cell's kept curve
//! (`curves/<cell>/`, see `kept.rs`; refreshed every minute while it runs),
//! `results.csv` (a row per finished run) and `results.md` (mean ± std over
//! seeds; `sweep/results.rs`), both rewritten after every finished run. All but `runs/` and
//! `logs/` is small and meant for git.
//!
//! ```toml
//! name = "pendulum-fig4"
//! algos = ["td3-tcl", "td3-lstm", "td3"]
//! seeds = [0, 1, 2, 3, 4]
//! set = ["actor.total_env_steps=20000"]          # every cell (optional)
//! [configs]                # task -> base config: a directory of <algo>.toml
//! pendulum-p = "deploy/configs/pendulum-p"      # (each algo its own shipped
//!                                               # config) or one file for all
//! # lunar-lander-p = "deploy/configs/lunar-lander-p/td3-tcl.toml"
//! [variants]                                      # optional extra axis
//! lr1e-3 = ["learner.critic_lr=1e-3", "learner.actor_lr=1e-3"]
//! ```

mod results;

use crate::dataset_id;
use crate::kept::{self, Keep};
use crate::kept_run;
use results::{overrides, recorded, row, write_results, Row};
use crate::rundir::{file_safe, RunDir, RESULT_FREE};
use crate::serve;
use anyhow::{bail, Context, Result};
use proto::Config;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Stdio};
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

/// A progress line on stdout; a closed stdout (the terminal or pipe gone)
/// must not stop a sweep whose runs go on, so a failed write is dropped.
macro_rules! say {
    ($($t:tt)*) => {{
        use std::io::Write;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

#[derive(clap::Args)]
pub struct SweepCmd {
    /// The sweep spec (TOML; see `deploy/src/sweep.rs`).
    spec: PathBuf,
    /// Runs at a time (default: the cores over the learner's threads).
    #[arg(long)]
    jobs: Option<usize>,
    /// The sweep directory (default: sweeps/<name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Say what each cell would do (skip, resume, start, rerun) and start
    /// nothing; like the sweep, refuse with the cells whose inputs are missing.
    #[arg(long)]
    pub dry_run: bool,
    /// Run only the cells matching one of these (a cell's name, task,
    /// algorithm, variant or `seedS`; comma-separated or repeated); the
    /// others keep their runs, curves and rows as they are.
    #[arg(long, value_delimiter = ',')]
    pub only: Vec<String>,
}

/// A sweep spec as written.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Spec {
    pub name: String,
    /// Task -> its base config.
    pub configs: BTreeMap<String, PathBuf>,
    pub algos: Vec<String>,
    pub seeds: Vec<u64>,
    /// Overrides of every cell.
    #[serde(default)]
    pub set: Vec<String>,
    /// Named override sets: a grid axis (none = one unnamed variant).
    #[serde(default)]
    pub variants: BTreeMap<String, Vec<String>>,
}

/// One run of the grid.
#[derive(Debug, Clone)]
pub struct Cell {
    pub task: String,
    pub algo: String,
    pub variant: String,
    pub seed: u64,
    /// Its name: the run's name and the prefix of its directory.
    pub name: String,
    pub config: Config,
}

/// Which of `cells` `--only` picks (all when it is empty); a value that
/// matches no cell is refused, with what it can match.
fn chosen(cells: &[Cell], only: &[String]) -> Result<Vec<bool>> {
    // What a value can name (a variant only where the grid has them).
    let keys = |c: &Cell| [c.task.clone(), c.algo.clone(), c.variant.clone(), format!("seed{}", c.seed)].into_iter().filter(|k| !k.is_empty());
    let matches = |c: &Cell, v: &str| c.name == v || keys(c).any(|k| k == v);
    if let Some(v) = only.iter().find(|v| !cells.iter().any(|c| matches(c, v))) {
        let mut allowed: Vec<String> = cells.iter().flat_map(keys).collect();
        allowed.sort();
        allowed.dedup();
        bail!("--only {v:?} matches no cell of the sweep (allowed: a cell name or one of {})", allowed.join(", "));
    }
    Ok(cells.iter().map(|c| only.is_empty() || only.iter().any(|v| matches(c, v))).collect())
}

/// A cell's name: `task-algo[-variant]-seedS`, file-safe.
fn cell_name(task: &str, algo: &str, variant: &str, seed: u64) -> String {
    let variant = if variant.is_empty() { String::new() } else { format!("-{}", file_safe(variant).replace('=', "_")) };
    format!("{task}-{algo}{variant}-seed{seed}")
}

impl Spec {
    /// The names of its cells in the order `cells` gives them, without
    /// reading their configs.
    pub fn cell_names(&self) -> Vec<String> {
        let variants: Vec<&str> = if self.variants.is_empty() { vec![""] } else { self.variants.keys().map(String::as_str).collect() };
        let mut out = Vec::new();
        for &seed in &self.seeds {
            for task in self.configs.keys() {
                for algo in &self.algos {
                    out.extend(variants.iter().map(|variant| cell_name(task, algo, variant, seed)));
                }
            }
        }
        out
    }
}

/// Every cell of `spec`, its config resolved and checked; an error names
/// the cell and the key before anything starts.
pub fn cells(spec: &Spec, runs_dir: &Path) -> Result<Vec<Cell>> {
    if !proto::config::is_name(&spec.name) {
        bail!("sweep name {:?}: 1-64 chars of [A-Za-z0-9_.-]", spec.name);
    }
    if spec.configs.is_empty() || spec.algos.is_empty() || spec.seeds.is_empty() {
        bail!("a sweep needs at least one entry in each of configs, algos and seeds");
    }
    let variants: Vec<(String, Vec<String>)> =
        if spec.variants.is_empty() { vec![(String::new(), vec![])] } else { spec.variants.iter().map(|(k, v)| (k.clone(), v.clone())).collect() };
    let mut out = Vec::new();
    for (task, path) in &spec.configs {
        for algo in &spec.algos {
            // A directory holds one config per algorithm; a file serves all.
            let file = if path.is_dir() { path.join(format!("{algo}.toml")) } else { path.clone() };
            let base = Config::from_file(&file).with_context(|| format!("base config of {task} for {algo}"))?;
            if base.env.task.name() != task {
                bail!("configs.{task} = {}: its env.task is {}", file.display(), base.env.task);
            }
            for (variant, sets) in &variants {
                for &seed in &spec.seeds {
                    let name = cell_name(task, algo, variant, seed);
                    if !proto::config::is_name(&name) {
                        bail!("cell {name}: its name (task-algo[-variant]-seed) must be 1-64 chars of [A-Za-z0-9_.-]; shorten the variant name");
                    }
                    if out.iter().any(|c: &Cell| c.name == name) {
                        bail!("two cells are named {name}: variant names must differ in [A-Za-z0-9_.-]");
                    }
                    let mut cfg = base.clone();
                    let forced = [
                        format!("learner.algo={algo}"),
                        format!("run.seed={seed}"),
                        format!("run.name=\"{name}\""),
                        format!("run.runs_dir=\"{}\"", runs_dir.display()),
                        // Cells run side by side: their own namespace and free ports.
                        "run.run_id=\"\"".to_string(),
                        "metrics.base_port=0".to_string(),
                    ];
                    let all: Vec<&String> = spec.set.iter().chain(sets).chain(&forced).collect();
                    cfg.apply_overrides(&all).with_context(|| format!("cell {name}"))?;
                    out.push(Cell { task: task.clone(), algo: algo.clone(), variant: variant.clone(), seed, name, config: cfg });
                }
            }
        }
    }
    // Seed by seed: every task, algorithm and variant gets its first seed
    // before any gets its second, so a sweep stopped early has compared them.
    out.sort_by_key(|c| spec.seeds.iter().position(|&s| s == c.seed));
    Ok(out)
}

/// The run directory of a cell, if one exists (`<name>-YYYYmmdd-HHMMSS[-k]`).
fn run_of(runs_dir: &Path, name: &str) -> Option<PathBuf> {
    let prefix = format!("{name}-");
    let mut found: Vec<PathBuf> = std::fs::read_dir(runs_dir)
        .ok()?
        .flatten()
        .map(|e| e.path())
        .filter(|p| {
            let f = p.file_name().map(|f| f.to_string_lossy().into_owned()).unwrap_or_default();
            f.strip_prefix(&prefix).is_some_and(|rest| rest.len() >= 15 && rest.as_bytes()[..8].iter().all(u8::is_ascii_digit) && rest.as_bytes()[8] == b'-')
        })
        .collect();
    found.sort();
    found.pop()
}

/// Where a cell stands.
#[derive(Debug, Clone, PartialEq)]
enum State {
    Fresh,
    Stopped(PathBuf),
    Finished(PathBuf),
}

fn state(cell: &Cell, runs_dir: &Path) -> State {
    let Some(run) = run_of(runs_dir, &cell.name) else { return State::Fresh };
    let d = RunDir { root: run.clone() };
    // The launch says it ran to its end (not stopped), and evaluated.
    let done = d.load_progress().is_ok_and(|p| p.finished) && d.final_eval().exists();
    if done {
        State::Finished(run)
    } else {
        State::Stopped(run)
    }
}

/// Keys whose value differs between a cell's config when it ran and now
/// (`section.key`), its base config having changed since; those of
/// [`RESULT_FREE`] (a run made by another sweep's cell differs in its name
/// only) are not compared. A key added to the schema since
/// reads as its default on both sides.
fn changed_keys(then: &Config, now: &Config) -> Vec<String> {
    let value = |c: &Config| toml::Value::try_from(c).unwrap_or(toml::Value::Table(Default::default()));
    let (a, b) = (value(then), value(now));
    let (Some(a), Some(b)) = (a.as_table(), b.as_table()) else { return vec![] };
    let mut out = Vec::new();
    for (section, sa) in a {
        let (Some(sa), Some(sb)) = (sa.as_table(), b.get(section).and_then(|v| v.as_table())) else { continue };
        for (key, va) in sa {
            let name = format!("{section}.{key}");
            if RESULT_FREE.contains(&name.as_str()) {
                continue;
            }
            if sb.get(key) != Some(va) {
                out.push(name);
            }
        }
    }
    out
}

/// The cell's config as it ran, if that differs from its config now: the
/// keys that differ. What it ran with is its run's own `config.toml`, or,
/// its run gone, its kept copy's, or the sweep's `configs/<name>.toml`
/// (rewritten whenever the cell starts, so it alone can be newer than the run).
fn stale(dir: &Path, cell: &Cell, run: Option<&Path>) -> Option<Vec<String>> {
    let then = run_config(dir, cell, run).or_else(|| Config::from_file(&dir.join("configs").join(format!("{}.toml", cell.name))).ok())?;
    Some(changed_keys(&then, &cell.config)).filter(|k| !k.is_empty())
}

/// The config a run of the cell wrote: its run's own, or, the run gone, its
/// kept copy's.
fn run_config(dir: &Path, cell: &Cell, run: Option<&Path>) -> Option<Config> {
    let sources = run.map(|r| r.join("config.toml")).into_iter().chain([kept::dir_of(dir, &cell.name).join("config.toml")]);
    sources.filter(|p| p.exists()).find_map(|p| Config::from_file(&p).ok())
}

/// Whether a cell's row in results.csv, recorded with the overrides
/// `then_overrides`, is the cell's result now: its overrides are the same,
/// or they are written otherwise (a variant now naming a default it kept)
/// and the config its run wrote, `then`, resolves to the cell's config now.
/// Without that config only the overrides can tell (`configs/` is no
/// witness: it is rewritten when a cell starts, before it has a result).
fn record_holds(then_overrides: &str, now_overrides: &str, then: Option<&Config>, now: &Config) -> bool {
    then_overrides == now_overrides || then.is_some_and(|t| changed_keys(t, now).is_empty())
}

/// Why an offline cell must run again though its config is the same: its
/// dataset's contents are not those its run (or, the run gone, its kept
/// copy) recorded ([`dataset_id`]; `now` gives the dataset's).
fn dataset_stale(dir: &Path, cell: &Cell, run: Option<&Path>, now: &mut dyn FnMut(&str) -> Result<dataset_id::Fingerprint, String>) -> Result<Option<String>, String> {
    let data = &cell.config.replay.dataset;
    if data.is_empty() {
        return Ok(None);
    }
    let kept = kept::dir_of(dir, &cell.name);
    let dirs: Vec<&Path> = run.into_iter().chain([kept.as_path()]).collect();
    dataset_id::changed(&dirs, data, now)
}

/// The run directory a cell's state names, if any.
fn run_in(st: &State) -> Option<&Path> {
    match st {
        State::Fresh => None,
        State::Stopped(r) | State::Finished(r) => Some(r),
    }
}

/// What a fresh start of cell `name` gives up, said: its kept copy's
/// stopped run, whose checkpoints are not in `runs/` (run directories are
/// not in git: a fresh clone resumes nothing).
fn from_zero(dir: &Path, runs_dir: &Path, name: &str) -> String {
    match kept::stopped_at(dir, name).filter(|_| run_of(runs_dir, name).is_none()) {
        Some(at) => format!(" from zero (its stopped run, at {at} steps in curves/, is not in runs/; its curve is replaced)"),
        None => String::new(),
    }
}

/// A cell planned to resume its kept run ([`kept_run`]) with that run put
/// back into `runs_dir` (said after `tag`), and any other state as it is;
/// why not, if it cannot be.
fn put_back(dir: &Path, runs_dir: &Path, name: &str, tag: &str, st: State) -> Result<State, String> {
    match st {
        State::Stopped(kept) if kept.starts_with(kept::dir_of(dir, name)) => match kept_run::restore(dir, name, runs_dir) {
            Ok(Some(run)) => {
                say!("{tag}: its stopped run is back from its kept copy ({})", run.display());
                Ok(State::Stopped(run))
            }
            r => Err(format!("its kept run ({}) cannot be put back: {}", kept.display(), r.err().map_or("it is gone".to_string(), |e| format!("{e:#}")))),
        },
        st => Ok(st),
    }
}

/// A cell's launch in flight: `before` is a run directory of the cell that
/// existed when it started afresh (an older run), never taken for its own.
struct Running {
    index: usize,
    child: Child,
    started: Instant,
    before: Option<PathBuf>,
}

fn start(cell: &Cell, st: &State, config: &Path, log: &Path) -> Result<Child> {
    let out = std::fs::OpenOptions::new().create(true).append(true).open(log).with_context(|| format!("open {}", log.display()))?;
    // Each run in its own process group: a terminal's Ctrl-C reaches the
    // sweep only, which stops each run once; runs die with the sweep.
    let mut cmd = serve::child_tcl()?;
    match st {
        // With the cell's budget, which may have been raised since it ran.
        State::Stopped(run) => {
            let budget = crate::budget::Budget::of_config(&cell.config);
            cmd.args(["launch", "--resume"]).arg(run).arg("--set").arg(format!("{}={}", budget.key(), budget.total(&cell.config)))
        }
        _ => cmd.arg("launch").arg(config),
    };
    cmd.arg("--quiet").stdin(Stdio::null()).stdout(out.try_clone()?).stderr(out);
    cmd.spawn().with_context(|| format!("start the run of {}", cell.name))
}

impl SweepCmd {
    pub fn run(self) -> Result<()> {
        let text = std::fs::read_to_string(&self.spec).with_context(|| format!("read {}", self.spec.display()))?;
        let spec: Spec = toml::from_str(&text).with_context(|| format!("sweep spec {}", self.spec.display()))?;
        let dir = self.out.clone().unwrap_or_else(|| Path::new("sweeps").join(&spec.name));
        let runs_dir = dir.join("runs");
        let cells = cells(&spec, &runs_dir)?;
        let chosen = chosen(&cells, &self.only)?;
        let threads = cells.iter().map(|c| c.config.learner.threads).max().unwrap_or(1).max(1);
        let cores = std::thread::available_parallelism().map(|n| n.get()).unwrap_or(1);
        let jobs = self.jobs.unwrap_or((cores / threads).max(1)).max(1);
        let stop = serve::stop_flag();
        let total = cells.len();
        let mut rows: Vec<Row> = Vec::new();
        let mut queue = Vec::new();
        // Stale cells, whose kept curves go once the sweep starts.
        let mut rerun = Vec::new();
        let earlier = recorded(&dir);
        let mut fingerprints: BTreeMap<String, Result<dataset_id::Fingerprint, String>> = BTreeMap::new();
        let mut fingerprint = |p: &str| fingerprints.entry(p.to_string()).or_insert_with(|| dataset_id::of(p).map_err(|e| format!("{e:#}"))).clone();
        for (i, c) in cells.iter().enumerate() {
            let recorded = earlier.get(&(c.task.clone(), c.algo.clone(), c.variant.clone(), c.seed));
            let st = match state(c, &runs_dir) {
                // No run here (a fresh clone): the stopped run kept with its
                // curve resumes (put back into runs/ once the sweep holds
                // its directory).
                State::Fresh if chosen[i] => kept_run::of(&dir, &c.name).map_or(State::Fresh, State::Stopped),
                st => st,
            };
            let then = run_config(&dir, c, run_in(&st));
            let record = recorded.filter(|r| record_holds(&r.overrides, &overrides(&spec, c), then.as_ref(), &c.config));
            let ran = record.is_some() || st != State::Fresh;
            if !chosen[i] {
                // Its row as it stands: its finished run's, else the one recorded.
                match (&st, recorded) {
                    (State::Finished(run), _) => rows.push(row(i, c, run)?),
                    (_, Some(r)) => rows.push(Row { index: i, cell: c.clone(), figures: r.figures.clone() }),
                    _ => {}
                }
                say!("[{}/{total}] {}: not in --only, left as it is", i + 1, c.name);
                continue;
            }
            let mut why = stale(&dir, c, run_in(&st)).unwrap_or_default();
            if ran && !why.iter().any(|k| k == "replay.dataset") {
                match dataset_stale(&dir, c, run_in(&st), &mut fingerprint) {
                    Ok(changed) => why.extend(changed),
                    // Refused below, before anything starts, if the cell must run.
                    Err(e) => say!("[{}/{total}] {}: its dataset cannot be read to compare ({e}); taken as unchanged", i + 1, c.name),
                }
            }
            if let (Some(run), Some(then)) = (run_in(&st), &then) {
                if crate::budget::only_raised(&why, then, &c.config) {
                    // Only its budget grew: its run goes on from its checkpoints.
                    let budget = crate::budget::Budget::of_config(then);
                    say!("[{}/{total}] {}: its budget was raised ({} {} -> {}); goes on from its run", i + 1, c.name, budget.key(), budget.total(then), budget.total(&c.config));
                    queue.push((i, State::Stopped(run.to_path_buf())));
                    continue;
                }
            }
            if ran && !why.is_empty() {
                // Its base config or dataset changed since it ran: neither its
                // result nor its checkpoints hold for what it has now, nor its curve.
                say!("[{}/{total}] {}: its config or dataset changed since it ran ({}); runs again", i + 1, c.name, why.join(", "));
                rerun.push(i);
                queue.push((i, State::Fresh));
                continue;
            }
            match (st, record) {
                (State::Finished(run), _) => {
                    say!("[{}/{total}] {}: finished, skipped ({})", i + 1, c.name, run.display());
                    rows.push(row(i, c, &run)?);
                    if !self.dry_run {
                        kept::keep_or_say(&dir, &c.name, &run, Keep::Finished);
                    }
                }
                // Its run is gone (a fresh clone keeps only the results).
                (State::Fresh, Some(r)) => {
                    say!("[{}/{total}] {}: finished, skipped (recorded in results.csv)", i + 1, c.name);
                    rows.push(Row { index: i, cell: c.clone(), figures: r.figures.clone() });
                }
                (st, _) => queue.push((i, st)),
            }
        }
        // A cell that would start needs its inputs now, not after the cells
        // before it have run.
        let missing: Vec<String> = queue
            .iter()
            .filter_map(|(i, _)| crate::launch::check_inputs(&cells[*i].config).err().map(|e| format!("cell {}: {e:#}", cells[*i].name)))
            .collect();
        if !missing.is_empty() {
            bail!("nothing started:\n  {}", missing.join("\n  "));
        }
        // One sweep a directory at a time: each rewrites results.csv from
        // what it knows (held until this function returns).
        let _lock = if self.dry_run {
            None
        } else {
            std::fs::create_dir_all(&dir).with_context(|| format!("create {}", dir.display()))?;
            Some(proto::transport::RoleLock::at(&dir.join(".sweep.lock"), &format!("sweep directory {}", dir.display()))?)
        };
        if !self.dry_run {
            for sub in [&runs_dir, &dir.join("configs"), &dir.join("logs")] {
                std::fs::create_dir_all(sub).with_context(|| format!("create {}", sub.display()))?;
            }
            std::fs::write(dir.join("spec.toml"), &text)?;
            for &i in &rerun {
                let _ = std::fs::remove_dir_all(kept::dir_of(&dir, &cells[i].name));
            }
        }
        if self.dry_run {
            for (i, st) in &queue {
                let what = match st {
                    State::Stopped(run) => format!("would resume {}", run.display()),
                    _ => format!("would start{}", from_zero(&dir, &runs_dir, &cells[*i].name)),
                };
                say!("[{}/{total}] {}: {what}", i + 1, cells[*i].name);
            }
            say!("tcl sweep {}: {total} runs, {} to do (dry run: nothing started)", spec.name, queue.len());
            return Ok(());
        }
        write_results(&dir, &spec, &mut rows)?;
        // Kept curves follow the cells, as results.csv does.
        for (name, path) in kept::all(&dir) {
            if !cells.iter().any(|c| c.name == name) {
                say!("tcl sweep: {} is no longer a cell of the sweep; its kept curve is removed", name);
                let _ = std::fs::remove_dir_all(path);
            }
        }
        say!("tcl sweep {}: {total} runs, {} to do, {jobs} at a time, in {}", spec.name, queue.len(), dir.display());
        queue.reverse();
        let mut running: Vec<Running> = Vec::new();
        let mut failed = 0;
        let mut kept_at = Instant::now();
        // A launch's own run, once it has made it.
        let own_run = |r: &Running| run_of(&runs_dir, &cells[r.index].name).filter(|run| Some(run) != r.before.as_ref());
        let keep_running = |running: &[Running], what: Keep| {
            for r in running {
                if let Some(run) = own_run(r) {
                    kept::keep_or_say(&dir, &cells[r.index].name, &run, what);
                }
            }
        };
        while !queue.is_empty() || !running.is_empty() {
            while running.len() < jobs && !stop.load(Ordering::Relaxed) {
                let Some((i, st)) = queue.pop() else { break };
                let c = &cells[i];
                let st = match put_back(&dir, &runs_dir, &c.name, &format!("[{}/{total}] {}", i + 1, c.name), st) {
                    Ok(st) => st,
                    Err(why) => {
                        say!("[{}/{total}] {}: {why}; left as it is, not run", i + 1, c.name);
                        failed += 1;
                        continue;
                    }
                };
                let config = dir.join("configs").join(format!("{}.toml", c.name));
                std::fs::write(&config, c.config.to_documented_toml())?;
                let what = if matches!(st, State::Stopped(_)) { "resumed".to_string() } else { format!("started{}", from_zero(&dir, &runs_dir, &c.name)) };
                if st == State::Fresh {
                    // A rerun's copy must not show the old run's curve.
                    let _ = std::fs::remove_dir_all(kept::dir_of(&dir, &c.name));
                }
                say!("[{}/{total}] {}: {what}", i + 1, c.name);
                let log = dir.join("logs").join(format!("{}.log", c.name));
                let before = if st == State::Fresh { run_of(&runs_dir, &c.name) } else { None };
                running.push(Running { index: i, child: start(c, &st, &config, &log)?, started: Instant::now(), before });
            }
            if stop.load(Ordering::Relaxed) {
                // Each run stops in order and keeps its checkpoints; a rerun resumes it.
                for r in &running {
                    // SAFETY: plain kill(2) on our own child's pid.
                    unsafe { libc::kill(r.child.id() as i32, libc::SIGINT) };
                }
                for r in running.iter_mut() {
                    let _ = r.child.wait();
                }
                // Stopped: each keeps the policy its shutdown saved, and its run.
                keep_running(&running, Keep::Stopped);
                say!("tcl sweep: stopped; run it again to resume");
                return Ok(());
            }
            let mut k = 0;
            while k < running.len() {
                if let Some(status) = running[k].child.try_wait()? {
                    let st = if own_run(&running[k]).is_some() { state(&cells[running[k].index], &runs_dir) } else { State::Fresh };
                    let Running { index: i, started: t0, .. } = running.remove(k);
                    let c = &cells[i];
                    match st {
                        State::Finished(run) if status.success() => {
                            kept::keep_or_say(&dir, &c.name, &run, Keep::Finished);
                            let r = row(i, c, &run)?;
                            say!("[{}/{total}] {}: done in {:.0} s, {} steps, final return {:.1} ± {:.1}", i + 1, c.name, t0.elapsed().as_secs_f64(), r.figures.env_steps, r.figures.mean, r.figures.std);
                            rows.push(r);
                            write_results(&dir, &spec, &mut rows)?;
                        }
                        st => {
                            failed += 1;
                            if let State::Stopped(run) = st {
                                kept::keep_or_say(&dir, &c.name, &run, Keep::Stopped);
                            }
                            let log = dir.join("logs").join(format!("{}.log", c.name));
                            if status.success() {
                                // Stopped from outside (a signal to its launcher): resumable.
                                say!("[{}/{total}] {}: stopped before its budget; run the sweep again to resume it (see {})", i + 1, c.name, log.display());
                            } else {
                                say!("[{}/{total}] {}: failed ({status}); see {}", i + 1, c.name, log.display());
                            }
                        }
                    }
                } else {
                    k += 1;
                }
            }
            if kept_at.elapsed() >= kept::EVERY {
                keep_running(&running, Keep::Curve);
                kept_at = Instant::now();
            }
            std::thread::sleep(Duration::from_millis(200));
        }
        say!("tcl sweep {}: {} of {total} runs finished{}; results in {} and results.md", spec.name, rows.len(), if failed > 0 { format!(", {failed} failed") } else { String::new() }, dir.join("results.csv").display());
        if failed > 0 {
            bail!("{failed} runs failed");
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_directory_gives_each_algorithm_its_own_file() {
        let dir = std::env::temp_dir().join(format!("tcl-sweep-cells-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let write = |algo: &str, delay: usize| {
            let mut c = Config::default();
            c.learner.algo = algo.parse().unwrap();
            c.learner.policy_delay = delay;
            std::fs::write(dir.join(format!("{algo}.toml")), c.to_documented_toml()).unwrap();
        };
        write("td3", 2);
        write("sac", 1);
        let spec = |algos: &[&str]| Spec {
            name: "s".into(),
            configs: [("pendulum-p".to_string(), dir.clone())].into(),
            algos: algos.iter().map(|a| a.to_string()).collect(),
            seeds: vec![0],
            set: vec![],
            variants: Default::default(),
        };
        let cells = cells(&spec(&["td3", "sac"]), Path::new("runs")).unwrap();
        let delays: Vec<(String, usize)> = cells.iter().map(|c| (c.algo.clone(), c.config.learner.policy_delay)).collect();
        assert_eq!(delays, [("td3".to_string(), 2), ("sac".to_string(), 1)]);
        let e = format!("{:#}", cells_err(&spec(&["td3-lstm"])));
        assert!(e.contains("td3-lstm") && e.contains("td3-lstm.toml"), "{e}");
        // Cells come seed by seed; their names without configs are the same.
        let mut grid = spec(&["td3", "sac"]);
        grid.seeds = vec![4, 1];
        grid.variants = [("a=1".to_string(), vec![]), ("b".to_string(), vec![])].into();
        let names: Vec<String> = super::cells(&grid, Path::new("runs")).unwrap().into_iter().map(|c| c.name).collect();
        let want = ["td3-a_1-seed4", "td3-b-seed4", "sac-a_1-seed4", "sac-b-seed4", "td3-a_1-seed1", "td3-b-seed1", "sac-a_1-seed1", "sac-b-seed1"];
        assert_eq!(names, want.map(|n| format!("pendulum-p-{n}")));
        assert_eq!(grid.cell_names(), names);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_cell_whose_base_config_changed_since_it_ran_is_stale() {
        let dir = std::env::temp_dir().join(format!("tcl-sweep-stale-{}", std::process::id()));
        std::fs::create_dir_all(dir.join("configs")).unwrap();
        let mut now = Config::default();
        now.learner.memory_deltas = true;
        now.run.runs_dir = "elsewhere/runs".into();
        let cell = Cell { task: "pendulum-p".into(), algo: "td3-tcl".into(), variant: String::new(), seed: 0, name: "c".into(), config: now.clone() };
        assert_eq!(stale(&dir, &cell, None), None, "never started: nothing to compare");
        let mut then = Config::default();
        then.metrics.base_port = 0;
        then.learner.threads = 7;
        then.run.name = "another-sweeps-cell".into();
        std::fs::write(dir.join("configs/c.toml"), then.to_documented_toml()).unwrap();
        assert_eq!(stale(&dir, &cell, None), Some(vec!["learner.memory_deltas".to_string()]), "name, runs_dir, ports and threads are not compared");
        // configs/ is rewritten when a cell starts: a run's own config says
        // what it ran with (a rerun that stopped before making its run).
        let run = dir.join("runs/c-20261221-000000");
        std::fs::create_dir_all(&run).unwrap();
        std::fs::write(run.join("config.toml"), then.to_documented_toml()).unwrap();
        std::fs::write(dir.join("configs/c.toml"), now.to_documented_toml()).unwrap();
        assert_eq!(stale(&dir, &cell, Some(&run)), Some(vec!["learner.memory_deltas".to_string()]));
        assert_eq!(stale(&dir, &cell, None), None);
        // A config written before a key existed reads it as its default.
        let old_text: String = now.to_documented_toml().lines().filter(|l| !l.starts_with("memory_deltas")).map(|l| format!("{l}\n")).collect();
        std::fs::write(dir.join("configs/c.toml"), old_text).unwrap();
        let mut plain = cell.clone();
        plain.config.learner.memory_deltas = false;
        assert_eq!(stale(&dir, &plain, None), None);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_recorded_row_holds_when_its_overrides_or_its_resolved_config_are_the_cells() {
        let now = Config::default();
        let mut other = Config::default();
        other.replay.burn_in = 16;
        let mut threads = Config::default();
        threads.learner.threads = 3;
        let (was, is) = ("replay.burn_in=16", "learner.initial_state=zero replay.burn_in=16");
        assert!(record_holds(is, is, None, &now), "the same overrides: no config needed");
        assert!(record_holds(is, is, Some(&other), &now), "a changed base config is the staleness check's to catch");
        assert!(record_holds(was, is, Some(&now), &now), "written otherwise, resolved the same");
        assert!(record_holds(was, is, Some(&threads), &now), "threads do not change what is learned");
        assert!(!record_holds(was, is, Some(&other), &now), "written otherwise and resolved otherwise");
        assert!(!record_holds(was, is, None, &now), "no copy of what it ran with: only the overrides tell");
    }

    #[test]
    fn only_picks_cells_by_name_task_algo_variant_or_seed_and_refuses_what_matches_none() {
        let cell = |algo: &str, variant: &str, seed: u64| Cell {
            task: "pen-touch".into(),
            algo: algo.into(),
            variant: variant.into(),
            seed,
            name: cell_name("pen-touch", algo, variant, seed),
            config: Config::default(),
        };
        let cells = [cell("td3-tcl", "", 0), cell("td3", "", 0), cell("sac-lstm", "", 1), cell("td3", "", 1)];
        let pick = |only: &[&str]| chosen(&cells, &only.iter().map(|s| s.to_string()).collect::<Vec<_>>()).unwrap();
        assert_eq!(pick(&[]), [true; 4]);
        assert_eq!(pick(&["td3"]), [false, true, false, true], "td3 is not a prefix match of td3-tcl");
        assert_eq!(pick(&["td3", "sac-lstm"]), [false, true, true, true]);
        assert_eq!(pick(&["seed0"]), [true, true, false, false]);
        assert_eq!(pick(&["pen-touch-td3-tcl-seed0"]), [true, false, false, false]);
        assert_eq!(pick(&["pen-touch"]), [true; 4]);
        let e = format!("{:#}", chosen(&cells, &["sac".to_string()]).unwrap_err());
        assert!(e.contains("\"sac\"") && e.contains("sac-lstm") && e.contains("seed1"), "{e}");
    }

    fn cells_err(spec: &Spec) -> anyhow::Error {
        cells(spec, Path::new("runs")).expect_err("refused")
    }
}
