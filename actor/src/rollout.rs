//! Rolling out one episode of a task and writing it as CSV — what
//! `tcl env rollout` runs — plus the file formats it reads:
//!
//! - **actions file**: CSV, one action per line (`action_dim`
//!   comma-separated numbers); blank lines and lines starting with `#` are
//!   skipped.
//! - **initial-state file**: one `name = value` line per component of the
//!   task's `init_state` layout (as `tcl env info` lists it and
//!   [`format_state`] writes it), or a single line of comma-separated values
//!   in layout order; `#` starts a comment.
//!
//! The CSV has one row per step: `t`, the observation the action was taken
//! in (`obs_*`), the action as given (`action_*`; the env clips it), the
//! `reward`, `terminated`, `truncated` (0/1), the next observation
//! (`next_obs_*`), the step's info scalars (`info_*`) and the privileged
//! state after the step (`priv_*`). Numbers are written in Rust's shortest
//! round-trip form.
//!
//! A rollout is one episode: it stops when the episode terminates or is
//! truncated, after `max_steps`, or when the actions file runs out.

use std::io::Write;
use std::path::{Path, PathBuf};

use proto::spec::{component_name, component_names, EnvSpec};

use crate::env::{Env, EnvError, EnvOptions, Info};
use crate::policy::{self, Policy, RandomPolicy};

/// Where the actions come from.
#[derive(Debug, Clone, PartialEq)]
pub enum ActionSource {
    /// Uniform random actions, seeded by the rollout seed.
    Random,
    /// The task's heuristic controller (see [`crate::policy`]).
    Heuristic,
    /// These actions, in order.
    Actions(Vec<Vec<f32>>),
}

/// One rollout to run.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutRequest {
    pub seed: u64,
    /// Start from this initial state (the task's `init_state` layout)
    /// instead of a seeded random one.
    pub init_state: Option<Vec<f64>>,
    pub actions: ActionSource,
    /// Stop after this many steps at most.
    pub max_steps: Option<usize>,
}

/// One step of a rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct StepRecord {
    pub obs: Vec<f32>,
    pub action: Vec<f32>,
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub next_obs: Vec<f32>,
    pub info: Info,
}

impl StepRecord {
    /// The episode ended on this step (terminated or truncated).
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// A rolled-out episode.
#[derive(Debug, Clone, PartialEq)]
pub struct Rollout {
    pub spec: EnvSpec,
    pub seed: u64,
    /// The initial state the episode started from, where the env reports it
    /// (feed it back with the same seed to replay the episode).
    pub initial_state: Option<Vec<f64>>,
    pub steps: Vec<StepRecord>,
}

/// Why a rollout could not run.
#[derive(Debug, thiserror::Error)]
pub enum RolloutError {
    #[error(transparent)]
    Env(#[from] EnvError),
    #[error("task {0} has no heuristic controller")]
    NoHeuristic(String),
    /// A malformed actions or state file; `line` 0 means the file as a whole.
    #[error("{}: {reason}", location(.file, *.line))]
    Parse { file: String, line: usize, reason: String },
    #[error("{path}: {source}")]
    Io { path: PathBuf, source: std::io::Error },
}

fn location(file: &str, line: usize) -> String {
    if line == 0 {
        file.to_string()
    } else {
        format!("{file}:{line}")
    }
}

impl Rollout {
    /// Sum of the rewards (in f64).
    pub fn episode_return(&self) -> f64 {
        self.steps.iter().map(|s| s.reward as f64).sum()
    }

    /// Writes the episode as CSV (see the module docs for the columns).
    pub fn write_csv<W: Write>(&self, mut w: W) -> std::io::Result<()> {
        let obs = component_names(&self.spec.obs);
        let mut header = vec!["t".to_string()];
        header.extend(obs.iter().map(|n| format!("obs_{n}")));
        header.extend((0..self.spec.action_dim).map(|i| format!("action_{i}")));
        header.extend(["reward", "terminated", "truncated"].map(String::from));
        header.extend(obs.iter().map(|n| format!("next_obs_{n}")));
        header.extend(self.spec.info.iter().map(|n| format!("info_{n}")));
        header.extend(component_names(&self.spec.privileged).iter().map(|n| format!("priv_{n}")));
        writeln!(w, "{}", header.join(","))?;
        for (t, s) in self.steps.iter().enumerate() {
            let mut row = vec![t.to_string()];
            row.extend(s.obs.iter().map(f32::to_string));
            row.extend(s.action.iter().map(f32::to_string));
            row.push(s.reward.to_string());
            row.push((s.terminated as u8).to_string());
            row.push((s.truncated as u8).to_string());
            row.extend(s.next_obs.iter().map(f32::to_string));
            row.extend(s.info.scalars.iter().map(f64::to_string));
            row.extend(s.info.privileged.iter().map(f32::to_string));
            writeln!(w, "{}", row.join(","))?;
        }
        w.flush()
    }
}

/// Rolls out one episode of `env` as `request` says.
pub fn rollout(env: &mut dyn Env, request: &RolloutRequest) -> Result<Rollout, RolloutError> {
    let spec = env.spec().clone();
    let mut policy: Option<Box<dyn Policy>> = match &request.actions {
        ActionSource::Random => Some(Box::new(RandomPolicy::new(&spec, request.seed))),
        ActionSource::Heuristic => {
            Some(policy::heuristic_for(&spec.name).ok_or_else(|| RolloutError::NoHeuristic(spec.name.clone()))?)
        }
        ActionSource::Actions(_) => None,
    };
    let given: &[Vec<f32>] = match &request.actions {
        ActionSource::Actions(a) => a,
        _ => &[],
    };
    let reset = match &request.init_state {
        Some(state) => env.reset_to(request.seed, state)?,
        None => env.reset(request.seed)?,
    };
    let initial_state = env.initial_state();
    let (mut obs, mut info) = (reset.obs, reset.info);
    let limit = request.max_steps.unwrap_or(usize::MAX);
    let mut steps = Vec::new();
    for t in 0..limit {
        let action = match policy.as_mut() {
            Some(p) => p.act(&obs, &info),
            None => match given.get(t) {
                Some(a) => a.clone(),
                None => break,
            },
        };
        let step = env.step(&action)?;
        let done = step.done();
        steps.push(StepRecord {
            obs: std::mem::replace(&mut obs, step.obs.clone()),
            action,
            reward: step.reward,
            terminated: step.terminated,
            truncated: step.truncated,
            next_obs: step.obs,
            info: step.info.clone(),
        });
        info = step.info;
        if done {
            break;
        }
    }
    Ok(Rollout { spec, seed: request.seed, initial_state, steps })
}

fn content_lines(text: &str) -> impl Iterator<Item = (usize, &str)> {
    text.lines().enumerate().map(|(i, l)| (i + 1, l.split('#').next().unwrap_or("").trim())).filter(|(_, l)| !l.is_empty())
}

fn parse_number<T: std::str::FromStr>(file: &str, line: usize, s: &str) -> Result<T, RolloutError> {
    s.trim().parse().map_err(|_| RolloutError::Parse { file: file.into(), line, reason: format!("'{}' is not a number", s.trim()) })
}

/// Parses an actions file (see the module docs); `file` names it in errors.
/// Each line must have `action_dim` finite values.
pub fn parse_actions(text: &str, spec: &EnvSpec, file: &str) -> Result<Vec<Vec<f32>>, RolloutError> {
    content_lines(text)
        .map(|(line, l)| {
            let action = l.split(',').map(|v| parse_number::<f32>(file, line, v)).collect::<Result<Vec<_>, _>>()?;
            spec.check_action(&action).map_err(|e| RolloutError::Parse { file: file.into(), line, reason: e.to_string() })?;
            Ok(action)
        })
        .collect()
}

/// Parses an initial-state file for `spec` (see the module docs); `file`
/// names it in errors. Checks the values against the layout's bounds.
pub fn parse_state(text: &str, spec: &EnvSpec, file: &str) -> Result<Vec<f64>, RolloutError> {
    let names = component_names(&spec.init_state);
    if names.is_empty() {
        return Err(EnvError::Unsupported { task: spec.name.clone(), capability: "setting the initial state" }.into());
    }
    let lines: Vec<(usize, &str)> = content_lines(text).collect();
    let err = |line: usize, reason: String| RolloutError::Parse { file: file.into(), line, reason };
    let state: Vec<f64> = if lines.iter().any(|(_, l)| l.contains('=')) {
        let mut values: Vec<Option<f64>> = vec![None; names.len()];
        for &(line, l) in &lines {
            let (name, value) = l.split_once('=').ok_or_else(|| err(line, "expected 'name = value'".into()))?;
            let name = name.trim();
            let i = names.iter().position(|n| n == name).ok_or_else(|| {
                err(line, format!("unknown state component '{name}'; {} has: {}", spec.name, names.join(", ")))
            })?;
            values[i] = Some(parse_number(file, line, value)?);
        }
        let last = lines.last().map_or(0, |l| l.0);
        values
            .iter()
            .enumerate()
            .map(|(i, v)| v.ok_or_else(|| err(last, format!("missing state component '{}'", names[i]))))
            .collect::<Result<_, _>>()?
    } else {
        let (line, l) = *lines.first().ok_or_else(|| err(0, "no values".into()))?;
        if lines.len() > 1 {
            return Err(err(lines[1].0, "expected one line of comma-separated values".into()));
        }
        l.split(',').map(|v| parse_number(file, line, v)).collect::<Result<_, _>>()?
    };
    spec.check_init_state(&state).map_err(|e| err(0, e.to_string()))?;
    Ok(state)
}

/// Writes an initial state in the named form [`parse_state`] reads.
pub fn format_state(spec: &EnvSpec, state: &[f64]) -> String {
    let mut out = format!("# initial state of {}\n", spec.name);
    for (i, v) in state.iter().enumerate() {
        let name = component_name(&spec.init_state, i).unwrap_or_else(|| format!("extra{i}"));
        out.push_str(&format!("{name} = {v}\n"));
    }
    out
}

/// A rollout described by files, as the CLI takes it.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutFiles {
    pub task: String,
    pub seed: u64,
    /// Initial-state file.
    pub state: Option<PathBuf>,
    /// Actions file; if absent, `heuristic` chooses between the random
    /// policy (false) and the heuristic controller (true).
    pub actions: Option<PathBuf>,
    pub heuristic: bool,
    pub max_steps: Option<usize>,
    /// Where the CSV goes.
    pub out: PathBuf,
    /// Where to write the episode's initial state, if wanted.
    pub save_state: Option<PathBuf>,
}

/// What [`rollout_files`] did.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutSummary {
    pub steps: usize,
    pub episode_return: f64,
    pub terminated: bool,
    pub truncated: bool,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> RolloutError + '_ {
    move |source| RolloutError::Io { path: path.into(), source }
}

fn read(path: &Path) -> Result<String, RolloutError> {
    std::fs::read_to_string(path).map_err(io(path))
}

/// Reads the files, rolls out the episode and writes the CSV (and the
/// initial state, if asked).
pub fn rollout_files(req: &RolloutFiles) -> Result<RolloutSummary, RolloutError> {
    let mut env = crate::make_env(&req.task, &EnvOptions::default())?;
    let spec = env.spec().clone();
    let init_state = match &req.state {
        Some(path) => Some(parse_state(&read(path)?, &spec, &path.display().to_string())?),
        None => None,
    };
    let actions = match (&req.actions, req.heuristic) {
        (Some(path), _) => ActionSource::Actions(parse_actions(&read(path)?, &spec, &path.display().to_string())?),
        (None, true) => ActionSource::Heuristic,
        (None, false) => ActionSource::Random,
    };
    let request = RolloutRequest { seed: req.seed, init_state, actions, max_steps: req.max_steps };
    let episode = rollout(env.as_mut(), &request)?;

    let file = std::fs::File::create(&req.out).map_err(io(&req.out))?;
    episode.write_csv(std::io::BufWriter::new(file)).map_err(io(&req.out))?;
    if let (Some(path), Some(state)) = (&req.save_state, &episode.initial_state) {
        std::fs::write(path, format_state(&spec, state)).map_err(io(path))?;
    }
    let last = episode.steps.last();
    Ok(RolloutSummary {
        steps: episode.steps.len(),
        episode_return: episode.episode_return(),
        terminated: last.is_some_and(|s| s.terminated),
        truncated: last.is_some_and(|s| s.truncated),
    })
}
