//! The run directory: `runs/<name>-<timestamp>/` holding the resolved
//! config, logs, metrics.csv, eval.csv, checkpoints and curves.png.

use anyhow::{Context, Result};
use proto::Config;
use std::path::{Path, PathBuf};

/// Paths of one run.
#[derive(Debug, Clone)]
pub struct RunDir {
    pub root: PathBuf,
}

/// Progress saved for `--resume`.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Progress {
    pub run_id: String,
    pub env_steps: u64,
    pub episodes: u64,
    pub updates: u64,
    pub wall_s: f64,
    /// The last launch ran to its end (not stopped by a signal).
    #[serde(default)]
    pub finished: bool,
}

/// `YYYYmmdd-HHMMSS` in UTC.
pub fn timestamp() -> String {
    let secs = std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).unwrap_or_default().as_secs() as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    // Civil date from days since 1970-01-01 (Howard Hinnant's algorithm).
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + (m <= 2) as i64;
    format!("{y:04}{m:02}{d:02}-{:02}{:02}{:02}", rem / 3600, rem % 3600 / 60, rem % 60)
}

/// `s` with every character outside `[A-Za-z0-9_.=-]` replaced by `_`.
pub fn file_safe(s: &str) -> String {
    s.chars().map(|c| if c.is_ascii_alphanumeric() || "_.=-".contains(c) { c } else { '_' }).collect()
}

/// Bytes of a run directory's name before its timestamp, at most (a file
/// name has 255; the timestamp and a collision suffix follow).
pub const MAX_STEM: usize = 200;

/// The run directory's name before its timestamp: the run's name and its
/// tags (overrides, seed), file-safe. A longer one keeps its first bytes and
/// ends in a hash of the whole (the overrides are in the run's config.toml).
pub fn dir_stem(name: &str, tags: &[String]) -> String {
    let stem = std::iter::once(name.to_string()).chain(tags.iter().map(|t| file_safe(t))).collect::<Vec<_>>().join("-");
    if stem.len() <= MAX_STEM {
        return stem;
    }
    let hash = format!("-h{:08x}", proto::wire::text_hash(&stem) as u32);
    // file_safe leaves ASCII only, so every byte is a char boundary.
    format!("{}{hash}", &stem[..MAX_STEM - hash.len()])
}

/// Keys a run's result does not depend on: its name, where runs are kept,
/// its shared-memory id and ports, and the threads of learner and actors
/// (the same updates and actions, in other time).
pub const RESULT_FREE: [&str; 6] = ["run.name", "run.runs_dir", "run.run_id", "metrics.base_port", "learner.threads", "actor.threads"];

/// The key of an override `section.key=value`, trimmed.
pub fn override_key(assignment: &str) -> &str {
    assignment.split_once('=').map_or(assignment, |(k, _)| k).trim()
}

/// The tags of a run directory's name: the command line's overrides of keys
/// the result depends on (the others are in the run's config.toml only),
/// then the seed.
pub fn name_tags(overrides: &[String], seed: Option<u64>) -> Vec<String> {
    let kept = overrides.iter().filter(|o| !RESULT_FREE.contains(&override_key(o))).cloned();
    kept.chain(seed.map(|s| format!("seed{s}"))).collect()
}

/// A shared-memory namespace for a launch of the run in `root`, unique even
/// for launches in the same second on one machine: the directory name's
/// tail and 32 random bits, 64 characters of `[A-Za-z0-9-]` at most.
pub fn unique_run_id(root: &Path) -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u32(std::process::id());
    let random = h.finish() as u32;
    let stem: String = root.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default().chars().filter(|c| c.is_ascii_alphanumeric() || *c == '-').collect();
    let tail: String = stem.chars().rev().take(64 - 9).collect::<Vec<_>>().into_iter().rev().collect();
    // Never a leading '-': the id goes on command lines, where it would
    // read as a flag.
    let tail = match tail.trim_start_matches('-') {
        "" => "run",
        t => t,
    };
    format!("{tail}-{random:08x}")
}

impl RunDir {
    /// Creates a fresh run directory `<runs_dir>/<name>[-<tag>...]-<timestamp>`
    /// (tags: the command line's overrides and seed, made file-name safe)
    /// and writes the resolved config. The directory is created atomically:
    /// launches in the same second get `-2`, `-3`, ... instead of sharing one.
    pub fn create(cfg: &Config, tags: &[String]) -> Result<RunDir> {
        let base = Path::new(&cfg.run.runs_dir);
        std::fs::create_dir_all(base).with_context(|| format!("create {}", base.display()))?;
        let stem = dir_stem(&cfg.run.name, tags);
        let stamp = timestamp();
        let mut k = 1;
        let root = loop {
            let name = if k == 1 { format!("{stem}-{stamp}") } else { format!("{stem}-{stamp}-{k}") };
            let root = base.join(name);
            match std::fs::create_dir(&root) {
                Ok(()) => break root,
                Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => k += 1,
                Err(e) => return Err(e).with_context(|| format!("create {}", root.display())),
            }
        };
        let d = RunDir { root };
        d.make_dirs()?;
        std::fs::write(d.config(), cfg.to_documented_toml()).with_context(|| format!("write {}", d.config().display()))?;
        Ok(d)
    }

    /// Makes the run's `logs/` and `checkpoints/` if they are missing (a
    /// fresh run, or one brought back without its logs: a sweep's kept copy).
    pub fn make_dirs(&self) -> Result<()> {
        for sub in [self.logs(), self.checkpoints()] {
            std::fs::create_dir_all(&sub).with_context(|| format!("create {}", sub.display()))?;
        }
        Ok(())
    }

    /// An existing run directory (for `--resume`, `eval`, `plot`).
    pub fn open(root: &Path) -> Result<RunDir> {
        let d = RunDir { root: root.to_owned() };
        anyhow::ensure!(d.config().exists(), "{} is not a run directory (no config.toml)", root.display());
        Ok(d)
    }

    pub fn config(&self) -> PathBuf {
        self.root.join("config.toml")
    }
    pub fn logs(&self) -> PathBuf {
        self.root.join("logs")
    }
    pub fn checkpoints(&self) -> PathBuf {
        self.root.join("checkpoints")
    }
    pub fn replay_checkpoint(&self) -> PathBuf {
        self.checkpoints().join("replay.ckpt")
    }
    pub fn metrics_csv(&self) -> PathBuf {
        self.root.join("metrics.csv")
    }
    pub fn eval_csv(&self) -> PathBuf {
        self.root.join("eval.csv")
    }
    /// TensorBoard events (`tensorboard --logdir runs`).
    pub fn tb(&self) -> PathBuf {
        self.root.join("tb")
    }
    /// What produced the run, one `[[launch]]` per launch.
    pub fn metadata(&self) -> PathBuf {
        self.root.join("metadata.toml")
    }
    /// Prometheus `file_sd_configs` targets when `metrics.base_port = 0`.
    pub fn prometheus_targets(&self) -> PathBuf {
        self.root.join("prometheus-targets.json")
    }
    /// The evaluation at the end of the last launch.
    pub fn final_eval(&self) -> PathBuf {
        self.root.join("final_eval.toml")
    }
    pub fn curves_png(&self) -> PathBuf {
        self.root.join("curves.png")
    }
    pub fn progress(&self) -> PathBuf {
        self.root.join("progress.toml")
    }

    pub fn load_config(&self) -> Result<Config> {
        Ok(Config::from_file(&self.config())?)
    }

    pub fn load_progress(&self) -> Result<Progress> {
        let p = self.progress();
        let text = std::fs::read_to_string(&p).with_context(|| format!("read {}", p.display()))?;
        toml::from_str(&text).with_context(|| format!("parse {}", p.display()))
    }

    /// The progress a resumed run continues from. A run that never wrote
    /// `progress.toml` and has no checkpoints (stopped in its first
    /// second) starts at zero; a missing file beside checkpoints, or one
    /// that does not parse, is an error naming it: the run's env-step and
    /// episode counts would silently restart at 0.
    pub fn resume_progress(&self) -> Result<Progress> {
        let p = self.progress();
        if !p.exists() {
            // Lock files (dot files) are not checkpoints.
            let ckpts = std::fs::read_dir(self.checkpoints())
                .map(|d| d.flatten().any(|e| !e.file_name().to_string_lossy().starts_with('.')))
                .unwrap_or(false);
            anyhow::ensure!(
                !ckpts,
                "{} is missing but {} holds checkpoints: resuming would restart the run's env-step and episode counts at 0 (restore the file, or start a new run)",
                p.display(),
                self.checkpoints().display()
            );
            return Ok(Progress::default());
        }
        self.load_progress()
    }

    /// Writes progress durably ([`proto::durable`]).
    pub fn save_progress(&self, p: &Progress) -> Result<()> {
        let path = self.progress();
        proto::durable::write_atomic(&path, toml::to_string(p)?.as_bytes()).with_context(|| format!("write {}", path.display()))
    }

    /// The budget position (eval.csv's second column) of the last
    /// evaluation eval.csv holds; 0 without one. A resumed evaluator goes on
    /// from here, not from where the run stopped: an evaluation cut short
    /// by the stop is then made by the first snapshot after the resume.
    /// A torn last line (a kill mid-write) does not count.
    pub fn last_evaluated(&self) -> u64 {
        let text = std::fs::read_to_string(self.eval_csv()).unwrap_or_default();
        let row = |l: &str| {
            let f: Vec<&str> = l.split(',').collect();
            if f.len() == 7 { f[1].parse::<u64>().ok() } else { None }
        };
        text.lines().skip(1).filter_map(row).last().unwrap_or(0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A fresh, empty run directory under the temp dir, unique to this test process.
    fn empty_run_dir(name: &str) -> (PathBuf, RunDir) {
        let root = std::env::temp_dir().join(format!("tcl-rundir-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        std::fs::create_dir_all(&root).unwrap();
        (root.clone(), RunDir { root })
    }

    #[test]
    fn resuming_never_silently_restarts_the_counts() {
        let (root, d) = empty_run_dir("progress");
        // Stopped before its first progress: zero.
        assert_eq!(d.resume_progress().unwrap().env_steps, 0);
        let p = Progress { env_steps: 1234, episodes: 6, ..Default::default() };
        d.save_progress(&p).unwrap();
        assert_eq!(d.resume_progress().unwrap().env_steps, 1234);
        std::fs::write(d.progress(), "env_steps = [").unwrap();
        let e = format!("{:#}", d.resume_progress().unwrap_err());
        assert!(e.contains("progress.toml") && e.contains("parse"), "{e}");
        std::fs::remove_file(d.progress()).unwrap();
        std::fs::create_dir_all(d.checkpoints()).unwrap();
        std::fs::write(d.replay_checkpoint(), b"x").unwrap();
        let e = format!("{:#}", d.resume_progress().unwrap_err());
        assert!(e.contains("progress.toml is missing") && e.contains("checkpoints"), "{e}");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn a_resumed_evaluator_goes_on_from_the_last_evaluation_in_eval_csv() {
        let (root, d) = empty_run_dir("evals");
        assert_eq!(d.last_evaluated(), 0, "no eval.csv");
        let head = "time_s,updates,version,mean_return,std_return,success,episodes\n";
        std::fs::write(d.eval_csv(), head).unwrap();
        assert_eq!(d.last_evaluated(), 0, "no evaluation yet");
        std::fs::write(d.eval_csv(), format!("{head}10.0,5000,50,-900.1,10.0,0,5\n20.0,10000,100,-300.0,5.0,0,5\n")).unwrap();
        assert_eq!(d.last_evaluated(), 10_000);
        std::fs::write(d.eval_csv(), format!("{head}10.0,5000,50,-900.1,10.0,0,5\n20.0,10000,100,-300.0,5.0,0,5\n30.0,150")).unwrap();
        assert_eq!(d.last_evaluated(), 10_000, "a torn last row is not an evaluation");
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn long_override_lists_give_names_a_file_system_takes_and_tell_apart() {
        let tags: Vec<String> = (0..12).map(|i| format!("learner.some_long_key_{i}=0.001")).collect();
        let a = super::dir_stem("lunar-lander-p-td3-tcl", &tags);
        assert_eq!(a.len(), super::MAX_STEM, "{a}");
        assert!(a.starts_with("lunar-lander-p-td3-tcl-learner.some_long_key_0=0.001"), "{a}");
        let mut other = tags.clone();
        other[11] = "learner.some_long_key_11=0.002".into();
        assert_ne!(a, super::dir_stem("lunar-lander-p-td3-tcl", &other), "a difference past the cut still shows");
        let short = super::dir_stem("run", &["seed3".to_string()]);
        assert_eq!(short, "run-seed3");
        let root = std::env::temp_dir().join(format!("tcl-rundir-long-{}", std::process::id()));
        let mut cfg = proto::Config::default();
        cfg.run.runs_dir = root.display().to_string();
        let d = super::RunDir::create(&cfg, &tags).unwrap();
        assert!(d.root.exists());
        std::fs::remove_dir_all(&root).unwrap();
    }

    #[test]
    fn names_carry_the_overrides_that_change_the_result_and_the_seed_only() {
        let sets: Vec<String> = ["learner.max_updates=30000", "learner.threads=1", " metrics.base_port = 0", "run.runs_dir=/tmp/diag", "learner.bc_alpha=0", "actor.threads=2", "run.name=x", "run.run_id=y"].map(String::from).to_vec();
        assert_eq!(super::name_tags(&sets, Some(3)), ["learner.max_updates=30000", "learner.bc_alpha=0", "seed3"]);
        assert_eq!(super::name_tags(&[], None), Vec::<String>::new());
        assert_eq!(super::dir_stem("pendulum-p-td3-bc", &super::name_tags(&sets, None)), "pendulum-p-td3-bc-learner.max_updates=30000-learner.bc_alpha=0");
    }

    #[test]
    fn run_ids_are_unique_short_and_never_start_like_a_flag() {
        // The 55-character tail of this name (filtered) starts at the '-'
        // before "metrics": an id cut there read as a flag and every child
        // of the launch exited on its command line.
        let root = Path::new("runs/pendulum-p-td3-bc-learner.max_updates=100000-learner.threads=1-metrics.base_port=0-run.runs_dir=_tmp_diag_runs-20261221-074848");
        let (a, b) = (super::unique_run_id(root), super::unique_run_id(root));
        for id in [&a, &b] {
            assert!(id.len() <= 64, "{id}");
            assert!(id.starts_with(|c: char| c.is_ascii_alphanumeric()), "{id}");
            assert!(id.chars().all(|c| c.is_ascii_alphanumeric() || c == '-'), "{id}");
            assert!(id.starts_with("metricsbaseport0-") && id.contains("20261221-074848"), "{id}");
        }
        assert_ne!(a, b, "two launches of one directory get two namespaces");
        assert!(super::unique_run_id(Path::new("runs/---")).starts_with("run-"));
    }

    #[test]
    fn timestamp_has_the_documented_shape() {
        let t = super::timestamp();
        assert_eq!(t.len(), 15, "{t}");
        assert_eq!(&t[8..9], "-");
        assert!(t.starts_with("20"), "{t}");
    }
}
