//! A sweep's kept curves: `curves/<cell>/` in the sweep directory holds a
//! copy of each cell's resolved config, evaluation curve and progress
//! (`config.toml`, `eval.csv`, `progress.toml`, `final_eval.toml`, and an
//! offline cell's `dataset.toml`): what the
//! sweep's figures are drawn from, a few KiB a cell, so they go into git
//! while `runs/` (checkpoints, logs) does not. A cell is kept while it runs
//! (every `EVERY`), when it stops and when it finishes: a sweep committed
//! mid-run carries its partial curves, and `tcl plot SWEEP_DIR` draws its
//! finished cells from a clone without their runs. When it stops or
//! finishes, its policy (the acting snapshot, 0.1-1.5 MB) is kept too, so
//! `tcl eval`, `tcl probe` and `tcl collect` work on `curves/<cell>/` in a
//! clone without the run; a stopped cell also keeps what resuming its run
//! needs ([`crate::kept_run`]).

use crate::rundir::RunDir;
use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The files of a run directory a kept cell copies (an offline run's
/// dataset fingerprint among them, [`crate::dataset_id`]).
const FILES: [&str; 5] = ["config.toml", "eval.csv", "progress.toml", "final_eval.toml", crate::dataset_id::FILE];

/// The policy a stopped or finished cell keeps: the run's last acting
/// snapshot, under the same name as in its checkpoints.
pub const POLICY: &str = learner::server::ACTING_FILE;

/// How often a running cell's copy is refreshed.
pub const EVERY: Duration = Duration::from_secs(60);

/// The kept copy of cell `name` in sweep directory `sweep`.
pub fn dir_of(sweep: &Path, name: &str) -> PathBuf {
    sweep.join("curves").join(name)
}

/// What [`keep`] copies: the curve alone (a running cell), or the curve
/// and the policy (a stopped or finished one); [`keep_or_say`] also keeps a
/// stopped cell's run ([`crate::kept_run`]) and drops a finished one's.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Keep {
    Curve,
    Stopped,
    Finished,
}

/// Copies the files of `run` into the kept copy of `name`, each replaced
/// whole (a reader never sees half a file); one the run lacks (a run not
/// yet evaluated at its end, or not yet checkpointed) is removed from the
/// copy, so a rerun's copy never mixes with an older run's. A running
/// cell's copy ([`Keep::Curve`]) leaves the policy kept before as it is.
pub fn keep(sweep: &Path, name: &str, run: &Path, what: Keep) -> Result<()> {
    let to = dir_of(sweep, name);
    std::fs::create_dir_all(&to).with_context(|| format!("create {}", to.display()))?;
    let policy = (what != Keep::Curve).then(|| (RunDir { root: run.to_owned() }.checkpoints().join(POLICY), to.join(POLICY)));
    for (src, dst) in FILES.iter().map(|f| (run.join(f), to.join(f))).chain(policy) {
        match std::fs::read(&src) {
            Ok(bytes) => proto::durable::write_atomic(&dst, &bytes).with_context(|| format!("write {}", dst.display()))?,
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
                if dst.exists() {
                    std::fs::remove_file(&dst).with_context(|| format!("remove {}", dst.display()))?;
                }
            }
            Err(e) => return Err(e).with_context(|| format!("read {}", src.display())),
        }
    }
    Ok(())
}

/// `keep`, an error said but not fatal: a sweep's runs go on without their
/// copy. A stopped cell's run is kept with it, a finished cell's kept run goes.
pub fn keep_or_say(sweep: &Path, name: &str, run: &Path, what: Keep) {
    if let Err(e) = keep(sweep, name, run, what) {
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "tcl sweep: keeping the curve of {name}: {e:#}");
    }
    match what {
        Keep::Curve => {}
        Keep::Stopped => crate::kept_run::keep_or_say(sweep, name, run),
        Keep::Finished => crate::kept_run::remove(sweep, name),
    }
}

/// How far the stopped run behind the kept copy of `name` had got, if its
/// copy says it was stopped part way (env steps, or updates where it had no
/// actors): what starting the cell afresh gives up.
pub fn stopped_at(sweep: &Path, name: &str) -> Option<u64> {
    let p = RunDir { root: dir_of(sweep, name) }.load_progress().ok()?;
    let at = if p.env_steps > 0 { p.env_steps } else { p.updates };
    (!p.finished && at > 0).then_some(at)
}

/// The kept copies in sweep directory `sweep`, by cell name.
pub fn all(sweep: &Path) -> Vec<(String, PathBuf)> {
    let mut v: Vec<(String, PathBuf)> = std::fs::read_dir(sweep.join("curves"))
        .into_iter()
        .flatten()
        .flatten()
        .filter(|e| e.path().join("config.toml").exists())
        .map(|e| (e.file_name().to_string_lossy().into_owned(), e.path()))
        .collect();
    v.sort();
    v
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_copy_of_a_run_stopped_part_way_says_how_far_it_got() {
        let sweep = std::env::temp_dir().join(format!("tcl-kept-stopped-{}", std::process::id()));
        let progress = |name: &str, text: &str| {
            std::fs::create_dir_all(dir_of(&sweep, name)).unwrap();
            std::fs::write(dir_of(&sweep, name).join("progress.toml"), text).unwrap();
        };
        progress("online", "run_id = \"a\"\nenv_steps = 10400\nepisodes = 104\nupdates = 619\nwall_s = 412.5\nfinished = false\n");
        progress("offline", "run_id = \"b\"\nenv_steps = 0\nepisodes = 0\nupdates = 32000\nwall_s = 900.0\nfinished = false\n");
        progress("done", "run_id = \"c\"\nenv_steps = 30000\nepisodes = 300\nupdates = 20000\nwall_s = 9000.0\nfinished = true\n");
        progress("torn", "run_id = \"d\"\nenv_st");
        assert_eq!(stopped_at(&sweep, "online"), Some(10_400));
        assert_eq!(stopped_at(&sweep, "offline"), Some(32_000), "an offline run counts updates");
        assert_eq!(stopped_at(&sweep, "done"), None, "a finished run gives nothing up");
        assert_eq!(stopped_at(&sweep, "torn"), None);
        assert_eq!(stopped_at(&sweep, "absent"), None);
        std::fs::remove_dir_all(&sweep).unwrap();
    }

    #[test]
    fn a_kept_cell_mirrors_its_run_and_drops_what_a_rerun_lacks() {
        let root = std::env::temp_dir().join(format!("tcl-kept-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = root.join("runs/c-20261221-000000");
        std::fs::create_dir_all(run.join("checkpoints")).unwrap();
        for (f, text) in [("config.toml", "a"), ("eval.csv", "b"), ("progress.toml", "c"), ("final_eval.toml", "d"), ("metrics.csv", "e")] {
            std::fs::write(run.join(f), text).unwrap();
        }
        std::fs::write(run.join("checkpoints").join(POLICY), "p").unwrap();
        std::fs::write(run.join("checkpoints").join("learner.ckpt"), "big").unwrap();
        let names = |d: &Path| {
            let mut n: Vec<String> = std::fs::read_dir(d).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
            n.sort();
            n
        };
        // While it runs: the curve only.
        keep(&root, "c", &run, Keep::Curve).unwrap();
        let kept = dir_of(&root, "c");
        assert_eq!(names(&kept), ["config.toml", "eval.csv", "final_eval.toml", "progress.toml"], "only the small files; no checkpoints, no metrics.csv");
        assert_eq!(std::fs::read_to_string(kept.join("eval.csv")).unwrap(), "b");
        // Stopped or finished: the policy too, and still no checkpoint.
        keep(&root, "c", &run, Keep::Finished).unwrap();
        assert_eq!(names(&kept), [POLICY, "config.toml", "eval.csv", "final_eval.toml", "progress.toml"]);
        assert_eq!(std::fs::read_to_string(kept.join(POLICY)).unwrap(), "p");
        // A rerun, not yet evaluated at its end: the old final eval must go;
        // while it runs its old policy stays, once it stops without a
        // snapshot of its own it goes.
        std::fs::remove_file(run.join("final_eval.toml")).unwrap();
        std::fs::remove_file(run.join("checkpoints").join(POLICY)).unwrap();
        std::fs::write(run.join("eval.csv"), "b2").unwrap();
        keep(&root, "c", &run, Keep::Curve).unwrap();
        assert!(!kept.join("final_eval.toml").exists());
        assert!(kept.join(POLICY).exists());
        assert_eq!(std::fs::read_to_string(kept.join("eval.csv")).unwrap(), "b2");
        keep(&root, "c", &run, Keep::Finished).unwrap();
        assert!(!kept.join(POLICY).exists());
        assert_eq!(all(&root), vec![("c".to_string(), kept)]);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
