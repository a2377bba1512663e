//! A seeded schedule of kill -9s (actors, the replay, the learner, then the
//! launcher once) through one pendulum-p run, resumed to its end; then the
//! invariants: nothing lost or doubled, versions that only grow, loadable
//! checkpoints, no process or shared-memory node left.
//!
//! `TCL_CHAOS_SEED=N` replays another schedule (the seed is printed).

mod common;

use common::run::*;
use common::{kill, wait_for, wait_some, TCL};
use proto::wire::flags;
use std::process::Command;
use std::time::Duration;

const TOTAL: u64 = 8000;

#[test]
fn a_run_killed_at_random_loses_and_doubles_nothing() {
    let seed: u64 = std::env::var("TCL_CHAOS_SEED").ok().and_then(|s| s.parse().ok()).unwrap_or(1);
    println!("chaos seed {seed} (TCL_CHAOS_SEED)");
    let mut rng = proto::rng::Rng::seed_from(seed);
    let victims = [" --actor 0", " --actor 1", " replay ", " learner "];
    // Five kills, one in each 900-step stretch from 500 on (a restart takes
    // a few hundred steps of the others), then the launcher's near 6000.
    let schedule: Vec<(u64, &str)> = (0..5).map(|k| (500 + 900 * k + rng.next_u64() % 600, victims[(rng.next_u64() % 4) as usize])).collect();
    let launcher_at = 5600 + rng.next_u64() % 400;
    println!("schedule: {schedule:?}, then the launcher at {launcher_at}");

    let dir = temp_dir("chaos");
    let cfg = small_config(&dir, "chaos", TOTAL);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("checkpoint_every_s = 0.5", "checkpoint_every_s = 0.3");
    std::fs::write(&cfg, text).unwrap();
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "chaos"));
    let key = run.to_string_lossy().into_owned();
    for (steps, who) in &schedule {
        wait_for("progress", Duration::from_secs(180), || progress(&run).is_some_and(|(s, _)| s >= *steps));
        let pid = wait_some(who, Duration::from_secs(30), || pids_with(&key, who).first().copied());
        println!("kill -9 of{who}at {:?} (env steps, version)", progress(&run));
        kill(pid, libc::SIGKILL);
        wait_for("the restart", Duration::from_secs(60), || pids_with(&key, who).iter().any(|p| *p != pid));
    }
    wait_for("progress", Duration::from_secs(180), || progress(&run).is_some_and(|(s, _)| s >= launcher_at));
    kill(l.0.id() as i32, libc::SIGKILL);
    l.0.wait().unwrap();
    let p = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    assert!(p.contains("finished = false"), "the run ended before the launcher was killed: lower the schedule\n{p}");
    wait_for("every child gone", Duration::from_secs(60), || pids_with(&key, "--run-id").is_empty());
    let out = Command::new(TCL).args(["launch", "--resume"]).arg(&run).arg("--quiet").output().unwrap();
    assert!(out.status.success(), "resume failed: {}", String::from_utf8_lossy(&out.stderr));

    // Finished, and nothing of it left running or in shared memory.
    let p = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    let field = |k: &str| p.lines().find_map(|l| l.strip_prefix(k)).unwrap().trim().to_string();
    assert_eq!(field("finished = "), "true");
    let (counted, episodes): (u64, u64) = (field("env_steps = ").parse().unwrap(), field("episodes = ").parse().unwrap());
    assert!(counted >= TOTAL);
    assert!(pids_with(&key, "--run-id").is_empty(), "processes left");
    assert_eq!(proto::transport::Transport::run_nodes(&run_id_of(&run)), 0, "shared-memory nodes left");

    // Nothing lost: an actor reports an episode (and the launcher counts
    // its steps) once the replay has made its frames durable, so every
    // counted step's transition is stored, and every reported episode
    // whole. (Steps a process did after its last report — killed, or
    // stopped with the launcher gone — may be stored too, uncounted.)
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    let real: Vec<usize> = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & flags::FINAL_OBS == 0).collect();
    let stored = real.len() as u64;
    assert!(stored >= counted, "{stored} transitions stored for {counted} counted env steps");
    let complete = r.store.episodes().len() as u64;
    assert!(complete >= episodes, "{complete} complete episodes stored, {episodes} reported");
    // Nothing doubled: a resend starts where the durable mark stood, so a
    // doubled frame breaks its stream, and no transition (continuous
    // observations and actions) is stored twice.
    assert_eq!(r.store.breaks(), 0, "a lost or doubled step breaks its stream");
    assert_stored_once(&r.store, &real);
    let log = std::fs::read_to_string(run.join("logs/replay.log")).unwrap();
    let restores = log.matches("the insert log restored").count();
    assert!(restores >= 1, "the resumed replay restores from its log: {log}");
    assert_eq!(restores, log.matches("; 0 lost;").count(), "{log}");

    // Versions never go back: each actor adopts ever newer snapshots, across
    // restarts of itself and of the learner.
    for a in 0..2 {
        let v = adopted_versions(&run, a);
        assert!(!v.is_empty() && v.windows(2).all(|w| w[0] <= w[1]), "actor {a} adopted {v:?}");
    }
    // The learner's checkpoint loads: its acting snapshot evaluates.
    let ev = Command::new(TCL).args(["eval"]).arg(&run).args(["--episodes", "1"]).output().unwrap();
    assert!(ev.status.success(), "eval failed: {}", String::from_utf8_lossy(&ev.stderr));
}
