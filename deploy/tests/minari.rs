//! Minari conformance: datasets `tcl replay export --format minari` writes
//! load in Minari itself (the project venv's minari 0.5), and datasets
//! Minari writes import into the replay, value for value.

mod common;

use common::TCL;
use proto::wire::{flags, TransitionHeader};
use replay::{Dims, SequenceStore};
use std::path::PathBuf;
use std::process::Command;

/// One episode as the summary of actor/py/minari_ref.py lists it.
#[derive(Debug, Default, PartialEq)]
struct Episode {
    obs: Vec<f64>,
    action: Vec<f64>,
    reward: Vec<f64>,
    terminated: Vec<f64>,
    truncated: Vec<f64>,
}

/// (episodes, steps, obs dim, act dim) and the episodes of a summary.
fn parse(text: &str) -> ([usize; 4], Vec<Episode>) {
    let mut head = [0; 4];
    let mut eps: Vec<Episode> = Vec::new();
    for line in text.lines() {
        let mut it = line.split_whitespace();
        let key = it.next().unwrap_or("");
        let vals: Vec<f64> = it.map(|v| v.parse().unwrap()).collect();
        match key {
            "dataset" => head.iter_mut().zip(&vals).for_each(|(h, v)| *h = *v as usize),
            "episode" => eps.push(Episode::default()),
            "obs" => eps.last_mut().unwrap().obs = vals,
            "action" => eps.last_mut().unwrap().action = vals,
            "reward" => eps.last_mut().unwrap().reward = vals,
            "terminated" => eps.last_mut().unwrap().terminated = vals,
            "truncated" => eps.last_mut().unwrap().truncated = vals,
            _ => panic!("unexpected line {line}"),
        }
    }
    (head, eps)
}

/// The store's complete episodes in the same shape.
fn episodes_of(s: &SequenceStore) -> Vec<Episode> {
    s.episodes()
        .iter()
        .map(|e| {
            let frames = e.steps.iter().chain(e.final_obs.as_ref());
            let flag = |bit: u32| e.steps.iter().map(|&x| ((s.step_at(x).1 & bit) != 0) as u8 as f64).collect();
            Episode {
                obs: frames.flat_map(|&x| s.obs_at(x).iter().map(|v| *v as f64)).collect(),
                action: e.steps.iter().flat_map(|&x| s.action_at(x).iter().map(|v| *v as f64)).collect(),
                reward: e.steps.iter().map(|&x| s.step_at(x).0 as f64).collect(),
                terminated: flag(flags::TERMINATED),
                truncated: flag(flags::TRUNCATED),
            }
        })
        .collect()
}

fn temp_dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("tcl-minari-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn minari_ref(args: &[&str]) -> String {
    actor::python::run_script("minari_ref.py", args).unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn an_exported_run_buffer_loads_in_minari_unchanged() {
    // A run directory with a pendulum-p buffer: two actors interleaved,
    // episodes of 7 steps, terminated or truncated, and one still running.
    let dir = temp_dir("export");
    let run = dir.join("run");
    std::fs::create_dir_all(run.join("checkpoints")).unwrap();
    std::fs::write(run.join("config.toml"), "[env]\ntask = \"pendulum-p\"\n").unwrap();
    let mut s = SequenceStore::new(10_000, Dims { obs: 2, act: 1 });
    let mut rng = proto::rng::Rng::seed_from(5);
    for ep in 0..4u64 {
        for step in 0..=7u64 {
            for actor in 0..2u32 {
                let mut f = if step == 0 { flags::FIRST } else { 0 };
                if step == 6 {
                    f |= if (ep + actor as u64).is_multiple_of(2) { flags::TERMINATED } else { flags::TRUNCATED };
                }
                if step == 7 {
                    f = flags::FINAL_OBS;
                }
                let h = TransitionHeader { actor, episode: ep, step, sender: 9 + actor as u64, flags: f, reward: rng.normal() as f32, ..Default::default() };
                let obs = [rng.uniform(-1.0, 1.0) as f32, rng.uniform(-1.0, 1.0) as f32];
                s.insert(&h, &obs, &[rng.uniform(-2.0, 2.0) as f32]);
            }
        }
    }
    s.insert(&TransitionHeader { episode: 4, flags: flags::FIRST, sender: 9, ..Default::default() }, &[0.5, 0.5], &[0.0]);
    let ckpt = run.join("checkpoints/replay.ckpt");
    replay::checkpoint::save(&ckpt, &s, Default::default(), [0; 4], "test").unwrap();
    let root = dir.join("datasets");
    let out = root.join("test/export-v0");
    let o = Command::new(TCL).args(["replay", "export"]).arg(&ckpt).arg(&out).args(["--format", "minari", "--dataset-id", "test/export-v0"]).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(String::from_utf8_lossy(&o.stdout).contains("8 episodes, 56 steps"), "{}", String::from_utf8_lossy(&o.stdout));
    let (head, eps) = parse(&minari_ref(&["read", root.to_str().unwrap(), "test/export-v0"]));
    assert_eq!(head, [8, 56, 2, 1]);
    assert_eq!(eps, episodes_of(&s), "Minari reads back exactly what the buffer held");
    // Exporting over an existing dataset is refused and leaves it whole.
    let o = Command::new(TCL).args(["replay", "export"]).arg(&ckpt).arg(&out).args(["--format", "minari"]).output().unwrap();
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("already exists"));
    assert_eq!(parse(&minari_ref(&["read", root.to_str().unwrap(), "test/export-v0"])).0, [8, 56, 2, 1]);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_dataset_minari_wrote_imports_into_the_replay() {
    let dir = temp_dir("import");
    let (head, want) = parse(&minari_ref(&["write", dir.to_str().unwrap(), "test/rand-v0", "6", "7"]));
    assert_eq!(head[0], 6);
    let path = dir.join("test/rand-v0");
    let (store, info) = replay::minari::import(&path, Dims { obs: 2, act: 1 }, 1000).unwrap();
    assert_eq!((info.total_episodes, info.total_steps, info.algorithm.as_str()), (6, head[1], "random"));
    let got = episodes_of(&store);
    assert_eq!(got.len(), 6);
    for (g, w) in got.iter().zip(&want) {
        assert_eq!((&g.obs, &g.action, &g.terminated, &g.truncated), (&w.obs, &w.action, &w.terminated, &w.truncated));
        // Rewards are f64 in the file and f32 in the replay.
        assert!(g.reward.iter().zip(&w.reward).all(|(a, b)| (a - b).abs() <= 1e-6 * b.abs().max(1.0)), "{:?} vs {:?}", g.reward, w.reward);
    }
    // The CLI reads it too, and a replay of other dims refuses it by name.
    let o = Command::new(TCL).args(["replay", "info"]).arg(&path).output().unwrap();
    assert!(String::from_utf8_lossy(&o.stdout).contains("complete episodes: 6"), "{}", String::from_utf8_lossy(&o.stdout));
    let e = replay::minari::import(&path, Dims { obs: 3, act: 1 }, 1000).unwrap_err().to_string();
    assert!(e.contains("rand-v0") && e.contains("takes 3"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
