//! A stopped cell's run, kept with its curve: `curves/<cell>/run/<run dir>/`
//! holds what `tcl launch --resume` needs (the run's config, progress,
//! curves, and its checkpoints: the learner's current generation, the
//! replay's checkpoint and insert log, the acting snapshot), so a sweep
//! resumes the cell on a fresh clone, whose `runs/` is empty, instead of
//! starting it from zero. Logs, locks and the checkpoints' previous
//! generations stay behind. A copy larger than [`MAX_BYTES`] is not kept (the
//! sweep says so): such a cell resumes only where its run directory is. A
//! finished cell's copy goes; its curve and policy stay ([`crate::kept`]).

use anyhow::{Context, Result};
use std::path::{Path, PathBuf};

/// The folder of a kept cell that holds its stopped run.
pub const DIR: &str = "run";

/// The most a kept run may take: a stopped cell's copy goes into git.
pub const MAX_BYTES: u64 = 64 << 20;

/// Where [`keep`] moves the copy it replaces until the new one is in place.
const OLD: &str = ".run.old";

/// The kept run of cell `name` in sweep directory `sweep`, if one is there
/// (the one being replaced, if a replacement stopped half way).
pub fn of(sweep: &Path, name: &str) -> Option<PathBuf> {
    let cell = crate::kept::dir_of(sweep, name);
    [cell.join(DIR), cell.join(OLD)].iter().find_map(|dir| {
        let mut runs: Vec<PathBuf> = std::fs::read_dir(dir).ok()?.flatten().map(|e| e.path()).filter(|p| p.join("progress.toml").is_file()).collect();
        runs.sort();
        runs.pop()
    })
}

/// Whether a file of a run directory's `checkpoints/` is needed to resume
/// it: not a previous generation (`*.prev*`), and of the learner's tensor
/// files only the one its manifest names (locks and temporaries, dot
/// files, are left out of every folder).
fn needed(file: &str, tensors: Option<&str>) -> bool {
    if file.contains(".prev") {
        return false;
    }
    if file.starts_with("learner-g") && file.ends_with(".safetensors") {
        return tensors == Some(file);
    }
    true
}

/// The tensor file the learner's checkpoint names.
fn current_tensors(checkpoints: &Path) -> Option<String> {
    let text = std::fs::read_to_string(checkpoints.join(learner::checkpoint::MANIFEST_FILE)).ok()?;
    let v: toml::Table = toml::from_str(&text).ok()?;
    v.get("tensors")?.as_str().map(str::to_string)
}

/// The files of `run` a resume needs, as (source, path relative to the
/// run): the run's own files, its checkpoints ([`needed`]) and its
/// TensorBoard events; no dot file (locks, temporaries) and no logs.
fn files(run: &Path) -> Result<Vec<(PathBuf, PathBuf)>> {
    let tensors = current_tensors(&run.join("checkpoints"));
    let mut out = Vec::new();
    for sub in ["", "checkpoints", "tb"] {
        let d = run.join(sub);
        if !d.is_dir() {
            continue;
        }
        for e in std::fs::read_dir(&d).with_context(|| format!("read {}", d.display()))? {
            let e = e.with_context(|| format!("read {}", d.display()))?;
            let f = e.file_name().to_string_lossy().into_owned();
            if e.file_type()?.is_file() && !f.starts_with('.') && (sub != "checkpoints" || needed(&f, tensors.as_deref())) {
                out.push((e.path(), Path::new(sub).join(f)));
            }
        }
    }
    Ok(out)
}

/// What [`keep`] did.
#[derive(Debug, PartialEq, Eq)]
pub enum Kept {
    /// The run is kept, this many bytes.
    Copied(u64),
    /// The run was not kept: it takes this many bytes, over [`MAX_BYTES`].
    TooLarge(u64),
}

/// Copies what resuming stopped run `run` needs into the kept copy of cell
/// `name`, replacing an earlier kept run of the cell once the new copy is
/// whole. A run too large to keep drops the earlier copy (an older point of
/// the run than its curve now shows, which a clone must not resume).
pub fn keep(sweep: &Path, name: &str, run: &Path) -> Result<Kept> {
    let files = files(run)?;
    let bytes: u64 = files.iter().map(|(p, _)| std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)).sum();
    if bytes > MAX_BYTES {
        remove(sweep, name);
        return Ok(Kept::TooLarge(bytes));
    }
    let cell = crate::kept::dir_of(sweep, name);
    let run_name = run.file_name().with_context(|| format!("{} has no directory name", run.display()))?;
    let partial = cell.join(format!(".{DIR}.partial"));
    let _ = std::fs::remove_dir_all(&partial);
    let copied = files.iter().try_for_each(|(src, rel)| {
        let dst = partial.join(run_name).join(rel);
        std::fs::create_dir_all(dst.parent().expect("a file under the copy")).with_context(|| format!("create {}", dst.display()))?;
        std::fs::copy(src, &dst).map(|_| ()).with_context(|| format!("copy {} to {}", src.display(), dst.display()))
    });
    if let Err(e) = copied {
        let _ = std::fs::remove_dir_all(&partial);
        return Err(e);
    }
    // The old copy steps aside ([`of`] still finds it) until the new one is in.
    let (dir, old) = (cell.join(DIR), cell.join(OLD));
    let _ = std::fs::remove_dir_all(&old);
    if dir.exists() {
        std::fs::rename(&dir, &old).with_context(|| format!("rename {} to {}", dir.display(), old.display()))?;
    }
    std::fs::rename(&partial, &dir).with_context(|| format!("rename {} to {}", partial.display(), dir.display()))?;
    let _ = std::fs::remove_dir_all(&old);
    Ok(Kept::Copied(bytes))
}

/// [`keep`], said: its outcome or error goes to stderr, and a sweep goes on.
pub fn keep_or_say(sweep: &Path, name: &str, run: &Path) {
    use std::io::Write;
    let line = match keep(sweep, name, run) {
        Ok(Kept::Copied(_)) => return,
        Ok(Kept::TooLarge(b)) => format!(
            "tcl sweep: {name}: its run takes {:.0} MiB, over the {} MiB a kept copy may (none is kept); it resumes only from {}",
            b as f64 / (1 << 20) as f64,
            MAX_BYTES >> 20,
            run.display()
        ),
        Err(e) => format!("tcl sweep: keeping the run of {name}: {e:#}"),
    };
    let _ = writeln!(std::io::stderr(), "{line}");
}

/// Removes the kept run of cell `name` (it finished: its copy is no longer needed).
pub fn remove(sweep: &Path, name: &str) {
    let cell = crate::kept::dir_of(sweep, name);
    for d in [DIR, OLD] {
        let _ = std::fs::remove_dir_all(cell.join(d));
    }
}

/// Puts the kept run of cell `name` back into `runs_dir` under its own
/// directory name (copied whole into a temporary first, so a failed copy
/// leaves no half run behind), and returns it; `None` without a kept run.
pub fn restore(sweep: &Path, name: &str, runs_dir: &Path) -> Result<Option<PathBuf>> {
    let Some(kept) = of(sweep, name) else { return Ok(None) };
    let run_name = kept.file_name().expect("a kept run has a name").to_owned();
    let to = runs_dir.join(&run_name);
    anyhow::ensure!(!to.exists(), "{} exists: not replaced by the kept run {}", to.display(), kept.display());
    std::fs::create_dir_all(runs_dir).with_context(|| format!("create {}", runs_dir.display()))?;
    let tmp = runs_dir.join(format!(".{}.restoring", run_name.to_string_lossy()));
    let _ = std::fs::remove_dir_all(&tmp);
    copy_tree(&kept, &tmp)?;
    std::fs::rename(&tmp, &to).with_context(|| format!("rename {} to {}", tmp.display(), to.display()))?;
    Ok(Some(to))
}

fn copy_tree(from: &Path, to: &Path) -> Result<()> {
    std::fs::create_dir_all(to).with_context(|| format!("create {}", to.display()))?;
    for e in std::fs::read_dir(from).with_context(|| format!("read {}", from.display()))? {
        let e = e.with_context(|| format!("read {}", from.display()))?;
        let (src, dst) = (e.path(), to.join(e.file_name()));
        if e.file_type()?.is_dir() {
            copy_tree(&src, &dst)?;
        } else {
            std::fs::copy(&src, &dst).with_context(|| format!("copy {} to {}", src.display(), dst.display()))?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(p: &Path, text: &str) {
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }

    #[test]
    fn a_stopped_run_is_kept_without_logs_locks_or_old_generations_and_restored_whole() {
        let root = std::env::temp_dir().join(format!("tcl-kept-run-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        let run = root.join("runs/c-20261225-000000");
        for (f, text) in [
            ("config.toml", "cfg"),
            ("progress.toml", "finished = false"),
            ("eval.csv", "e"),
            ("metrics.csv", "m"),
            (".launch.lock", "1"),
            ("logs/learner.log", "log"),
            ("tb/events.out.tfevents.1", "tb"),
            ("checkpoints/learner.toml", "tensors = \"learner-g00000002.safetensors\"\n"),
            ("checkpoints/learner.prev.toml", "tensors = \"learner-g00000001.safetensors\"\n"),
            ("checkpoints/learner-g00000001.safetensors", "old"),
            ("checkpoints/learner-g00000002.safetensors", "new"),
            ("checkpoints/replay.ckpt", "r"),
            ("checkpoints/replay.ckpt.prev", "r0"),
            ("checkpoints/replay.ckpt.wal", "w"),
            ("checkpoints/replay.ckpt.wal.prev", "w0"),
            ("checkpoints/.replay.ckpt.lock", "1"),
            ("checkpoints/acting.bin", "a"),
            ("checkpoints/versions", "7"),
        ] {
            write(&run.join(f), text);
        }
        assert_eq!(of(&root, "c"), None);
        assert_eq!(keep(&root, "c", &run).unwrap(), Kept::Copied(72));
        let kept = of(&root, "c").expect("kept");
        assert_eq!(kept, crate::kept::dir_of(&root, "c").join(DIR).join("c-20261225-000000"));
        let mut got: Vec<String> = Vec::new();
        fn walk(d: &Path, base: &Path, out: &mut Vec<String>) {
            for e in std::fs::read_dir(d).unwrap().flatten() {
                if e.path().is_dir() {
                    walk(&e.path(), base, out);
                } else {
                    out.push(e.path().strip_prefix(base).unwrap().display().to_string());
                }
            }
        }
        walk(&kept, &kept, &mut got);
        got.sort();
        assert_eq!(
            got,
            [
                "checkpoints/acting.bin",
                "checkpoints/learner-g00000002.safetensors",
                "checkpoints/learner.toml",
                "checkpoints/replay.ckpt",
                "checkpoints/replay.ckpt.wal",
                "checkpoints/versions",
                "config.toml",
                "eval.csv",
                "metrics.csv",
                "progress.toml",
                "tb/events.out.tfevents.1"
            ]
        );
        // Kept again later: the newer copy replaces the older whole.
        write(&run.join("checkpoints/replay.ckpt"), "r2");
        keep(&root, "c", &run).unwrap();
        assert_eq!(std::fs::read_to_string(kept.join("checkpoints/replay.ckpt")).unwrap(), "r2");
        assert!(!crate::kept::dir_of(&root, "c").join(format!(".{DIR}.partial")).exists());

        // A fresh clone: no runs/ of the cell; the kept run comes back under its own name.
        let fresh = root.join("fresh/runs");
        std::fs::create_dir_all(&fresh).unwrap();
        let back = restore(&root, "c", &fresh).unwrap().expect("restored");
        assert_eq!(back, fresh.join("c-20261225-000000"));
        assert_eq!(std::fs::read_to_string(back.join("checkpoints/learner-g00000002.safetensors")).unwrap(), "new");
        assert_eq!(std::fs::read_to_string(back.join("progress.toml")).unwrap(), "finished = false");
        // Never over a run that is there.
        let e = restore(&root, "c", &fresh).unwrap_err().to_string();
        assert!(e.contains("exists"), "{e}");
        assert_eq!(restore(&root, "absent", &fresh).unwrap(), None);

        // A replacement stopped between its two renames: the old copy is still found.
        let cell = crate::kept::dir_of(&root, "c");
        std::fs::rename(cell.join(DIR), cell.join(OLD)).unwrap();
        assert_eq!(of(&root, "c"), Some(cell.join(OLD).join("c-20261225-000000")));
        keep(&root, "c", &run).unwrap();
        assert_eq!(of(&root, "c"), Some(kept.clone()));
        assert!(!cell.join(OLD).exists());
        // Finished: the copy goes.
        remove(&root, "c");
        assert_eq!(of(&root, "c"), None);
        // Too large: not kept, and an earlier copy (an older point of the run) goes.
        keep(&root, "c", &run).unwrap();
        let f = std::fs::File::create(run.join("checkpoints/replay.ckpt")).unwrap();
        f.set_len(MAX_BYTES + 1).unwrap();
        assert!(matches!(keep(&root, "c", &run).unwrap(), Kept::TooLarge(b) if b > MAX_BYTES));
        assert_eq!(of(&root, "c"), None);
        std::fs::remove_dir_all(&root).unwrap();
    }
}
