//! A sweep's kept curves: `curves/<cell>/` in the sweep directory holds a
//! copy of each cell's resolved config, evaluation curve and progress
//! (`config.toml`, `eval.csv`, `progress.toml`, `final_eval.toml`): what the
//! sweep's figures are drawn from, a few KiB a cell, so they go into git
//! while `runs/` (checkpoints, logs) does not. A cell is kept while it runs
//! (every `EVERY`), when it stops and when it finishes: a sweep committed
//! mid-run carries its partial curves, and `tcl plot SWEEP_DIR` draws its
//! finished cells from a clone without their runs.

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The files of a run directory a kept cell copies.
const FILES: [&str; 4] = ["config.toml", "eval.csv", "progress.toml", "final_eval.toml"];

/// How often a running cell's copy is refreshed.
pub const EVERY: Duration = Duration::from_secs(60);

/// The kept copy of cell `name` in sweep directory `sweep`.
pub fn dir_of(sweep: &Path, name: &str) -> PathBuf {
    sweep.join("curves").join(name)
}

/// Copies the files of `run` into the kept copy of `name`, each replaced
/// whole (a reader never sees half a file); one the run lacks (a run not
/// yet evaluated at its end) is removed from the copy, so a rerun's copy
/// never mixes with an older run's.
pub fn keep(sweep: &Path, name: &str, run: &Path) -> Result<()> {
    let to = dir_of(sweep, name);
    std::fs::create_dir_all(&to).with_context(|| format!("create {}", to.display()))?;
    for f in FILES {
        let (src, dst) = (run.join(f), to.join(f));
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

/// `keep`, an error said but not fatal: a sweep's runs go on without their copy.
pub fn keep_or_say(sweep: &Path, name: &str, run: &Path) {
    if let Err(e) = keep(sweep, name, run) {
        use std::io::Write;
        let _ = writeln!(std::io::stderr(), "tcl sweep: keeping the curve of {name}: {e:#}");
    }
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
    fn a_kept_cell_mirrors_its_run_and_drops_what_a_rerun_lacks() {
        let root = std::env::temp_dir().join(format!("tcl-kept-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = root.join("runs/c-20261221-000000");
        std::fs::create_dir_all(run.join("checkpoints")).unwrap();
        for (f, text) in [("config.toml", "a"), ("eval.csv", "b"), ("progress.toml", "c"), ("final_eval.toml", "d"), ("metrics.csv", "e")] {
            std::fs::write(run.join(f), text).unwrap();
        }
        keep(&root, "c", &run).unwrap();
        let kept = dir_of(&root, "c");
        let mut names: Vec<String> = std::fs::read_dir(&kept).unwrap().flatten().map(|e| e.file_name().to_string_lossy().into_owned()).collect();
        names.sort();
        assert_eq!(names, ["config.toml", "eval.csv", "final_eval.toml", "progress.toml"], "only the small files; no checkpoints, no metrics.csv");
        assert_eq!(std::fs::read_to_string(kept.join("eval.csv")).unwrap(), "b");
        // A rerun, not yet evaluated at its end: the old final eval must go.
        std::fs::remove_file(run.join("final_eval.toml")).unwrap();
        std::fs::write(run.join("eval.csv"), "b2").unwrap();
        keep(&root, "c", &run).unwrap();
        assert!(!kept.join("final_eval.toml").exists());
        assert_eq!(std::fs::read_to_string(kept.join("eval.csv")).unwrap(), "b2");
        assert_eq!(all(&root), vec![("c".to_string(), kept)]);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
