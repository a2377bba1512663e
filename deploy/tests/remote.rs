//! Actors on another network host: `tcl launch` (replay, learner, the
//! listening tunnel) in one network namespace and iceoryx2 domain, `tcl
//! join` (tunnel and actors) in another, linked only by a veth pair. Skipped
//! with a message where namespaces cannot be made (not root).

mod common;

use common::netns::NetHosts;
use common::run::*;
use common::{wait_for, wait_some, Proc};
use proto::wire::flags;
use std::path::{Path, PathBuf};
use std::process::Stdio;
use std::time::Duration;

const PORT: u16 = 7447;

/// A pendulum-p config whose actors all run on host "far".
fn remote_config(dir: &Path, name: &str, total: u64, listen: &str) -> PathBuf {
    let p = small_config(dir, name, total);
    let text = std::fs::read_to_string(&p).unwrap().replace("actors = 2", "actors = 0");
    std::fs::write(&p, format!("{text}[remote]\nlisten = \"{listen}\"\nhosts = [\"far:2\"]\njoin_timeout_s = 20.0\n")).unwrap();
    p
}

/// The frames a tunnel's log says it moved out and in.
fn moved(log: &Path) -> (u64, u64) {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    let line = text.lines().rfind(|l| l.contains(" frames (")).unwrap_or_else(|| panic!("no summary in {}:\n{text}", log.display()));
    let nums: Vec<u64> = line.split_whitespace().filter_map(|w| w.parse().ok()).collect();
    (nums[0], nums[1])
}

/// Every counted env step stored once and in order (the checks of the
/// replay-kill tests). `exact`: nothing stored beyond what was counted
/// (not so after an actor's kill -9: what it had stored since its last
/// report was never counted).
fn assert_nothing_lost_or_doubled(run: &Path, exact: bool) {
    let progress = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    assert!(progress.contains("finished = true"), "{progress}");
    let steps: u64 = progress.lines().find_map(|l| l.strip_prefix("env_steps = ")).unwrap().parse().unwrap();
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    let real: Vec<usize> = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & flags::FINAL_OBS == 0).collect();
    assert!(steps > 0 && real.len() as u64 >= steps && (!exact || real.len() as u64 <= steps + 2), "{} transitions stored for {steps} env steps", real.len());
    // The replay's rate limiter held the far actors to the learner's pace
    // (updates_per_step = 0.25 after min_size = 100): a run it took for
    // offline would race ahead with a handful of updates.
    let updates: u64 = progress.lines().find_map(|l| l.strip_prefix("updates = ")).unwrap().parse().unwrap();
    assert!(updates as f64 >= 0.5 * 0.25 * (steps - 100) as f64, "{updates} updates for {steps} env steps");
    assert_eq!(r.store.breaks(), 0, "a lost or doubled step breaks its stream");
    assert_stored_once(&r.store, &real);
}

struct Remote {
    hosts: NetHosts,
    dir: PathBuf,
    run: PathBuf,
    launcher: Proc,
    join: Proc,
}

/// A run of `total` steps with both actors on the far host, started.
fn start(tag: &str, total: u64) -> Option<Remote> {
    let hosts = NetHosts::make(tag)?;
    let dir = temp_dir(tag);
    let listen = format!("tcp/{}:{PORT}", hosts.addr[0]);
    let cfg = remote_config(&dir, tag, total, &listen);
    let launcher = Proc(hosts.tcl(0, &["launch", cfg.to_str().unwrap(), "--quiet"]).stdout(Stdio::null()).stderr(Stdio::null()).spawn().unwrap());
    let run = wait_some("run dir", Duration::from_secs(30), || run_dir(&dir, tag).filter(|r| r.join("progress.toml").exists()));
    let run_id = run_id_of(&run);
    let logs = dir.join("far");
    let join = Proc(
        hosts
            .tcl(1, &["join", "--config", run.join("config.toml").to_str().unwrap(), "--run-id", &run_id, "--host", "far", "--connect", &listen, "--logs", logs.to_str().unwrap()])
            .stdout(Stdio::null())
            .stderr(std::fs::File::create(dir.join("join.err")).unwrap())
            .spawn()
            .unwrap(),
    );
    Some(Remote { hosts, dir, run, launcher, join })
}

impl Remote {
    /// Both sides end cleanly; the far side's tunnel carried the run.
    fn finish(mut self) -> Remote {
        let logs = self.run.join("logs");
        let st = wait_some("the launcher to end", Duration::from_secs(240), || self.launcher.0.try_wait().unwrap());
        assert!(st.success(), "launcher failed; logs in {}", logs.display());
        let st = wait_some("join to end", Duration::from_secs(60), || self.join.0.try_wait().unwrap());
        assert!(st.success(), "join failed: {}", std::fs::read_to_string(self.dir.join("join.err")).unwrap_or_default());
        let (out, inn) = moved(&self.dir.join("far/tunnel.log"));
        assert!(out > 0 && inn > 0, "the far tunnel moved {out} frames out, {inn} in: the run did not cross the link");
        let (out, inn) = moved(&self.run.join("logs/tunnel.log"));
        assert!(out > 0 && inn > 0, "the learner host's tunnel moved {out} out, {inn} in");
        for a in [0, 1] {
            assert!(self.dir.join(format!("far/actor-{a}.out")).exists(), "actor {a} ran on the far host");
            assert!(!self.run.join(format!("logs/actor-{a}.out")).exists(), "actor {a} ran on the learner host");
        }
        self
    }
}

#[test]
fn actors_on_another_host_run_the_whole_run_over_the_link_and_lose_nothing() {
    let Some(r) = start("remote", 3000) else { return };
    // A host with another config (a changed seed) is refused, naming why.
    let bad = r.dir.join("bad.toml");
    let text = std::fs::read_to_string(r.run.join("config.toml")).unwrap().replace("seed = 0", "seed = 1");
    std::fs::write(&bad, text).unwrap();
    let listen = format!("tcp/{}:{PORT}", r.hosts.addr[0]);
    let out = std::process::Command::new("ip")
        .args(["netns", "exec", &r.hosts.ns[1], "env", &format!("TCL_DOMAIN=o{}", std::process::id() % 100_000), common::TCL, "join", "--config", bad.to_str().unwrap()])
        .args(["--run-id", &run_id_of(&r.run), "--host", "far", "--connect", &listen, "--logs", r.dir.join("bad").to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("the run's config differs"), "{e}");
    // One asking for a run id the far side does not have: linked, no run.
    let text = std::fs::read_to_string(r.run.join("config.toml")).unwrap().replace("join_timeout_s = 20.0", "join_timeout_s = 10.0");
    std::fs::write(&bad, text).unwrap();
    let out = std::process::Command::new("ip")
        .args(["netns", "exec", &r.hosts.ns[1], "env", &format!("TCL_DOMAIN=n{}", std::process::id() % 100_000), common::TCL, "join", "--config", bad.to_str().unwrap()])
        .args(["--run-id", "nobody-here", "--host", "far", "--connect", &listen, "--logs", r.dir.join("nobody").to_str().unwrap()])
        .output()
        .unwrap();
    let e = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && e.contains("but no run nobody-here announced itself"), "{e}");
    let r = r.finish();
    assert_nothing_lost_or_doubled(&r.run, true);
    // The joined actors adopted the learner's snapshots over the link.
    let lines = std::fs::read_to_string(r.dir.join("far/actor-1.out")).unwrap();
    assert!(lines.lines().any(|l| matches!(l.parse(), Ok(proto::report::Report::Adopted { version, .. }) if version > 0)), "no snapshot reached the far host");
    drop(r.hosts);
}

#[test]
fn a_link_cut_for_5_s_a_killed_far_tunnel_and_a_killed_far_actor_are_recovered_losing_nothing() {
    let Some(r) = start("cut", 12000) else { return };
    wait_for("far actors stepping", Duration::from_secs(60), || progress(&r.run).is_some_and(|(s, _)| s >= 2000));
    r.hosts.set_link(false);
    // Reports count acknowledged steps: what was in flight when the link
    // went may still be counted (episodes of 200 steps), then nothing.
    std::thread::sleep(Duration::from_secs(2));
    let (cut, _) = progress(&r.run).unwrap();
    std::thread::sleep(Duration::from_secs(3));
    let (stalled, _) = progress(&r.run).unwrap();
    r.hosts.set_link(true);
    assert_eq!(stalled, cut, "the far actors went on counting steps while the link was cut");
    // Then the far host's tunnel is killed -9: its supervisor restarts it.
    wait_for("the run going on", Duration::from_secs(60), || progress(&r.run).is_some_and(|(s, _)| s >= stalled + 1000));
    let connecting = |pid: &i32| std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| String::from_utf8_lossy(&c).contains("--connect"));
    let far_tunnel: Vec<i32> = pids_with(" tunnel ", &run_id_of(&r.run)).into_iter().filter(connecting).collect();
    assert_eq!(far_tunnel.len(), 1, "{far_tunnel:?}");
    common::kill(far_tunnel[0], libc::SIGKILL);
    // Then a far actor: its supervisor restarts it too.
    wait_for("the tunnel back", Duration::from_secs(60), || progress(&r.run).is_some_and(|(s, _)| s >= stalled + 2500));
    let second = |pid: &i32| std::fs::read(format!("/proc/{pid}/cmdline")).is_ok_and(|c| String::from_utf8_lossy(&c).contains("--actor\x001\x00"));
    let actor: Vec<i32> = pids_with(" actor ", &run_id_of(&r.run)).into_iter().filter(second).collect();
    assert_eq!(actor.len(), 1, "{actor:?}");
    common::kill(actor[0], libc::SIGKILL);
    let r = r.finish();
    let join_log = std::fs::read_to_string(r.dir.join("join.err")).unwrap();
    assert!(join_log.contains("tunnel exited") && join_log.contains("actor-1 exited"), "{join_log}");
    assert_nothing_lost_or_doubled(&r.run, false);
    assert!(stalled < 12000, "the run ended during the cut");

}

#[test]
fn join_says_why_it_cannot_join_and_never_hangs() {
    let dir = temp_dir("join-bad");
    let cfg = small_config(&dir, "bad", 500);
    let text = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, format!("{text}[remote]\nlisten = \"tcp/127.0.0.1:1\"\nhosts = [\"far:1\"]\njoin_timeout_s = 1.5\n")).unwrap();
    let join = |host: &str| {
        let start = std::time::Instant::now();
        let out = std::process::Command::new(common::TCL)
            .args(["join", "--config", cfg.to_str().unwrap(), "--run-id", "nobody-here", "--host", host, "--connect", "tcp/127.0.0.1:1", "--logs", dir.join("logs").to_str().unwrap()])
            .output()
            .unwrap();
        assert!(start.elapsed() < Duration::from_secs(20), "join hung");
        assert!(!out.status.success());
        String::from_utf8_lossy(&out.stderr).into_owned()
    };
    let e = join("far");
    assert!(e.contains("host far: no link to tcp/127.0.0.1:1"), "{e}");
    let e = join("near");
    assert!(e.contains("host \"near\" is not in remote.hosts"), "{e}");
}
