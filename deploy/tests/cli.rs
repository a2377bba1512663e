//! The `tcl` binary's config commands: errors name the key, show round-trips.

mod common;

use common::TCL;
use std::process::Command;

fn tcl(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(TCL).args(args).output().expect("run tcl");
    (out.status.success(), String::from_utf8_lossy(&out.stdout).into(), String::from_utf8_lossy(&out.stderr).into())
}

fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("tcl-cli-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::write(&p, text).unwrap();
    p
}

#[test]
fn shipped_configs_pass_check_and_sit_at_task_slash_algo() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut n = 0;
    for task_dir in std::fs::read_dir(dir).unwrap() {
        let task_dir = task_dir.unwrap().path();
        assert!(task_dir.is_dir(), "{}: configs live in <task>/<algo>.toml", task_dir.display());
        for e in std::fs::read_dir(&task_dir).unwrap() {
            let p = e.unwrap().path();
            let (ok, out, err) = tcl(&["config", "check", p.to_str().unwrap()]);
            assert!(ok, "{}: {err}", p.display());
            assert!(out.ends_with(": ok\n"), "{out}");
            let c = proto::Config::from_file(&p).unwrap();
            assert_eq!(c.env.task.name(), task_dir.file_name().unwrap().to_str().unwrap(), "{}", p.display());
            assert_eq!(c.learner.algo.name(), p.file_stem().unwrap().to_str().unwrap(), "{}", p.display());
            n += 1;
        }
    }
    assert!(n >= 6, "{n} configs");
}

/// The offline configs (Fig. 5) train what the task's td3-tcl.toml trains:
/// its networks, batch, windows, learning rates, snapshots, number format
/// and, where the algorithm has a memory, its `memory_deltas`.
#[test]
fn each_tasks_offline_configs_follow_its_td3_tcl_config() {
    use proto::config::Arch;
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/configs");
    let mut n = 0;
    for task_dir in std::fs::read_dir(dir).unwrap().map(|e| e.unwrap().path()) {
        let Ok(base) = proto::Config::from_file(&task_dir.join("td3-tcl.toml")) else { continue };
        // `memory` = whether the algorithm whose config it is has a memory.
        let shared = |c: &proto::Config, memory: bool| {
            let l = &c.learner;
            let mut v = vec![
                format!("sizes {} {} {} {} {}", l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k),
                format!("batch {} x {}+{}", l.batch_size, l.l1, l.l2),
                format!("lrs {} {} {}", l.critic_lr, l.actor_lr, l.encoder_lr),
                format!("snapshots every {} from {}", l.snapshot_every, l.snapshot_source),
                format!("precision {}", l.precision),
            ];
            if memory {
                v.push(format!("memory_deltas {}", l.memory_deltas));
            }
            v
        };
        for p in std::fs::read_dir(&task_dir).unwrap().map(|e| e.unwrap().path()) {
            let c = proto::Config::from_file(&p).unwrap();
            if !c.learner.algo.behaviour_cloning() {
                continue;
            }
            let memory = c.learner.algo.arch() != Arch::Fc;
            assert_eq!(shared(&c, memory), shared(&base, memory), "{} against its td3-tcl.toml", p.display());
            n += 1;
        }
    }
    assert!(n >= 10, "{n} offline configs");
}

#[test]
fn check_names_the_bad_key_value_and_range() {
    let p = temp_file("bad-range.toml", "[learner]\nbatch_size = 0\n");
    let (ok, _, err) = tcl(&["config", "check", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("learner.batch_size") && err.contains('0') && err.contains("[1, 65536]"), "{err}");
    let p = temp_file("bad-key.toml", "[replay]\ncapacityy = 10\n");
    let (ok, _, err) = tcl(&["config", "check", p.to_str().unwrap()]);
    assert!(!ok);
    assert!(err.contains("capacityy") && err.contains("bad-key.toml"), "{err}");
    let (ok, _, err) = tcl(&["config", "check", "/nonexistent/x.toml"]);
    assert!(!ok && err.contains("/nonexistent/x.toml"), "{err}");
}

#[test]
fn show_prints_a_config_that_checks() {
    let p = temp_file("partial.toml", "[env]\nactors = 3\n");
    let (ok, shown, err) = tcl(&["config", "show", p.to_str().unwrap()]);
    assert!(ok, "{err}");
    assert!(shown.contains("actors = 3") && shown.contains("# Number of actor processes"), "{shown}");
    let q = temp_file("shown.toml", &shown);
    let (ok, _, err) = tcl(&["config", "check", q.to_str().unwrap()]);
    assert!(ok, "{err}");
}

#[test]
fn bench_learner_times_this_learner_next_to_the_pytorch_reference() {
    let out = Command::new(TCL)
        .args(["bench", "learner", "--task", "pendulum-p", "--batch", "8", "--l1", "2", "--l2", "2", "--iters", "1", "--rounds", "1", "--reference", "fused,autocast"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("| tcl learner f32 | 2 |") && stdout.contains("| tcl learner bf16 | 2 |"), "{stdout}");
    if actor::python::venv_python().is_some() {
        assert!(stdout.contains("| pytorch nn.LSTM f32 | 2 |") && stdout.contains("| pytorch nn.LSTM autocast-bf16 | 2 |"), "{stdout}");
    }
}

#[test]
fn precision_is_resolved_with_its_reason_and_bf16_without_cpu_support_runs_with_a_warning() {
    let p = temp_file("bf16.toml", "[learner]\nprecision = \"bf16\"\n");
    let auto = temp_file("auto.toml", "[learner]\nprecision = \"auto\"\n");
    let show = |file: &std::path::Path, cpu: &str| {
        let out = Command::new(TCL).args(["config", "show", file.to_str().unwrap()]).env("TCL_CPU_BF16", cpu).output().unwrap();
        assert!(out.status.success());
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    assert!(show(&auto, "1").contains("# learner.precision resolves to bf16 (auto: TCL_CPU_BF16=1"), "{}", show(&auto, "1"));
    assert!(show(&auto, "0").contains("# learner.precision resolves to f32 (auto: TCL_CPU_BF16=0"));
    let slow = show(&p, "0");
    assert!(slow.contains("resolves to bf16") && slow.contains("# warning:") && slow.contains("slower"), "{slow}");
    assert!(!show(&p, "1").contains("# warning:"));
    // It still runs, and says so where it runs.
    let out = Command::new(TCL)
        .args(["bench", "learner", "--task", "pendulum-p", "--batch", "4", "--l1", "2", "--l2", "2", "--iters", "1", "--rounds", "1", "--no-reference", "--precision", "bf16"])
        .env("TCL_CPU_BF16", "0")
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.contains("# warning:") && stdout.contains("| tcl learner bf16 | 2 |"), "{stdout}");
}
