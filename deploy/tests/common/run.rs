//! A `tcl launch` run in a temporary directory, and what tests read of it.

use super::{Proc, TCL};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

pub fn small_config(dir: &Path, name: &str, total: u64) -> PathBuf {
    small_config_of(dir, name, total, "pendulum-p")
}

/// `small_config` for another task.
pub fn small_config_of(dir: &Path, name: &str, total: u64, task: &str) -> PathBuf {
    let text = format!(
        "[run]\nname = \"{name}\"\nruns_dir = \"{}\"\n\
         [env]\ntask = \"{task}\"\nactors = 2\n\
         [actor]\nstart_steps = 200\ntotal_env_steps = {total}\neval_every = 400\neval_episodes = 1\n\
         [replay]\nmin_size = 100\ncheckpoint_every_s = 0.5\nspi_tolerance = 2000\n\
         [learner]\nbatch_size = 8\nl1 = 4\nl2 = 4\nhidden = 32\nz_dim = 16\nlstm_hidden = 16\nd_q = 16\nd_k = 16\n\
         threads = 1\nupdates_per_step = 0.25\nsnapshot_every = 10\ncheckpoint_every = 50\n\
         [metrics]\nenabled = false\n",
        dir.display()
    );
    let p = dir.join(format!("{name}.toml"));
    std::fs::write(&p, text).unwrap();
    p
}

pub fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcl-launch-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

pub fn launch(args: &[&str]) -> Proc {
    Proc(Command::new(TCL).arg("launch").args(args).arg("--quiet").stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap())
}

/// The run directory the launcher created under `dir`.
pub fn run_dir(dir: &Path, name: &str) -> Option<PathBuf> {
    std::fs::read_dir(dir).ok()?.filter_map(|e| e.ok()).map(|e| e.path()).find(|p| p.is_dir() && p.file_name().unwrap().to_string_lossy().starts_with(name))
}

/// Last complete row of metrics.csv as (env_steps, version).
pub fn progress(run: &Path) -> Option<(u64, u64)> {
    let c = last_metrics_row(run)?;
    Some((c.get(1)?.parse().ok()?, c.get(6)?.parse().ok()?))
}

/// The learner's updates in the last complete row of metrics.csv.
pub fn updates(run: &Path) -> Option<u64> {
    last_metrics_row(run)?.get(4)?.parse().ok()
}

fn last_metrics_row(run: &Path) -> Option<Vec<String>> {
    let text = std::fs::read_to_string(run.join("metrics.csv")).ok()?;
    // Only complete rows count.
    let (complete, _) = text.rsplit_once('\n')?;
    let last = complete.lines().rfind(|l| !l.starts_with("time_s"))?;
    Some(last.split(',').map(String::from).collect())
}

/// Pids of processes whose command line mentions `needle`.
pub fn pids_with(needle: &str, also: &str) -> Vec<i32> {
    let mut v = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else { continue };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else { continue };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(needle) && cmd.contains(also) && !cmd.contains(" launch ") {
            v.push(pid);
        }
    }
    v
}

pub fn run_id_of(run: &Path) -> String {
    let text = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    text.lines().find_map(|l| l.strip_prefix("run_id = ")).unwrap().trim_matches('"').to_string()
}

pub fn adopted_versions(run: &Path, actor: u32) -> Vec<u64> {
    let text = std::fs::read_to_string(run.join("logs").join(format!("actor-{actor}.out"))).unwrap_or_default();
    text.lines()
        .filter_map(|l| match l.parse() {
            Ok(proto::report::Report::Adopted { version, .. }) => Some(version),
            _ => None,
        })
        .collect()
}

/// Run directories under `dir` whose names start with `prefix`.
pub fn run_dirs(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir).unwrap().flatten().map(|e| e.path()).filter(|p| p.is_dir() && p.file_name().unwrap().to_string_lossy().starts_with(prefix)).collect();
    v.sort();
    v
}

/// No two of the stored transitions at `slots` are the same (observation
/// and action bit for bit: continuous values repeat only when a transition
/// was stored twice).
pub fn assert_stored_once(store: &replay::SequenceStore, slots: &[usize]) {
    let bits = |s: usize| store.obs_at(s).iter().chain(store.action_at(s)).map(|x| x.to_bits()).collect::<Vec<u32>>();
    let distinct: std::collections::HashSet<Vec<u32>> = slots.iter().map(|&s| bits(s)).collect();
    assert_eq!(distinct.len(), slots.len(), "a transition is stored twice");
}

