//! Supervising child processes, shared by `tcl launch` (a whole run) and
//! `tcl join` (a host's actors and tunnel): start with logs, restart with
//! backoff, stop with SIGTERM then SIGKILL.

use crate::serve;
use anyhow::{Context, Result};
use proto::plan::{ActorShare, Process};
use std::io::{BufRead, BufReader, Write};
use std::path::Path;
use std::process::{Child, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// A child the supervisor keeps running.
pub struct Supervised {
    pub role: Process,
    pub args: Vec<String>,
    pub child: Option<Child>,
    pub restarts: u32,
    pub next_start: Instant,
    pub finished: bool,
}

impl Supervised {
    pub fn new(role: Process, args: Vec<String>) -> Supervised {
        Supervised { role, args, child: None, restarts: 0, next_start: Instant::now(), finished: false }
    }
}

/// The most a child is waited for once the stop was forced.
const FORCED_GRACE: Duration = Duration::from_secs(2);

/// Starts a child with stderr to `<logs>/<role>.log` and stdout to
/// `<logs>/<role>.out`; its stdout lines also go to `lines` from a reader
/// thread, whose handle is returned with it.
pub fn spawn(role: Process, args: &[String], logs: &Path, lines: &mpsc::Sender<(Process, String)>) -> Result<(Child, std::thread::JoinHandle<()>)> {
    let open = |ext: &str| {
        let p = logs.join(format!("{}.{ext}", role.name()));
        std::fs::OpenOptions::new().create(true).append(true).open(&p).with_context(|| format!("open the log {}", p.display()))
    };
    let log = open("log")?;
    let mut cmd = serve::child_tcl()?;
    cmd.args(args).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(log);
    let mut child = cmd.spawn().with_context(|| format!("start {}", role.name()))?;
    let out = child.stdout.take().unwrap();
    let tx = lines.clone();
    let mut log_out = open("out")?;
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(out).lines().map_while(Result::ok) {
            let _ = writeln!(log_out, "{line}");
            if tx.send((role, line)).is_err() {
                break;
            }
        }
    });
    Ok((child, reader))
}

fn signal(child: &Child, sig: i32) {
    // SAFETY: plain kill(2) on our own child's pid.
    unsafe { libc::kill(child.id() as i32, sig) };
}

/// Sends SIGTERM and waits up to `grace` (2 s once a second Ctrl-C forced
/// the stop), then SIGKILL.
pub fn stop_child(s: &mut Supervised, grace: Duration) {
    ask_to_stop(s);
    wait_stopped(s, grace);
}

/// Stops children together: SIGTERM to each, then waits for each as
/// [`stop_child`] does; none goes on working while another stops.
pub fn stop_children<'a>(children: impl IntoIterator<Item = &'a mut Supervised>, grace: Duration) {
    let mut children: Vec<&mut Supervised> = children.into_iter().collect();
    for c in &children {
        ask_to_stop(c);
    }
    for c in &mut children {
        wait_stopped(c, grace);
    }
}

/// Sends SIGTERM, without waiting for the child to end.
pub fn ask_to_stop(s: &Supervised) {
    if let Some(c) = &s.child {
        signal(c, libc::SIGTERM);
    }
}

/// Waits up to `grace` (2 s once a second Ctrl-C forced the stop) for a
/// child asked to stop to end, then SIGKILL.
pub fn wait_stopped(s: &mut Supervised, grace: Duration) {
    if let Some(mut c) = s.child.take() {
        let start = Instant::now();
        loop {
            if let Ok(Some(_)) = c.try_wait() {
                return;
            }
            let limit = if serve::forced() { grace.min(FORCED_GRACE) } else { grace };
            if start.elapsed() >= limit {
                let _ = c.kill();
                let _ = c.wait();
                return;
            }
            std::thread::sleep(Duration::from_millis(20));
        }
    }
}

/// What a supervisor does with a child that exited.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AfterExit {
    /// It did its work (a clean exit of a child with a budget: actors, the
    /// evaluator, a learner with `learner.max_updates`).
    Finished,
    /// It failed in a way no restart cures ([`crate::exit`]): stop the run.
    Failed,
    /// It crashed, was killed, or exited when it should not have: restart.
    Restart,
}

/// Decides [`AfterExit`] from a child's exit status; `has_budget` says a
/// clean exit means done (otherwise it is restarted).
pub fn after_exit(status: std::process::ExitStatus, has_budget: bool) -> AfterExit {
    if status.success() && has_budget {
        AfterExit::Finished
    } else if crate::exit::is_permanent_code(status.code()) {
        AfterExit::Failed
    } else {
        AfterExit::Restart
    }
}

/// The error line of a child that [`AfterExit::Failed`], from its log
/// (`<logs>/<role>.log`).
pub fn failure(role: Process, logs: &Path) -> String {
    let log = logs.join(format!("{}.log", role.name()));
    format!("{} failed and a restart cannot cure it: {} (log: {})", role.name(), last_error(&log), log.display())
}

/// The last `error:` line of a log.
fn last_error(log: &Path) -> String {
    let text = std::fs::read_to_string(log).unwrap_or_default();
    text.lines().rev().find(|l| l.starts_with("error:")).map(|l| l.trim_start_matches("error:").trim().to_string()).unwrap_or_else(|| "no error line in its log".into())
}

/// The wait before restart number `restarts`: 0.5 s doubling, at most 30 s.
pub fn backoff(restarts: u32) -> Duration {
    Duration::from_millis((500u64 << restarts.min(6)).min(30_000))
}

/// The seed stream of an actor process: 0 for a fresh run's first
/// processes (reproducible); for a restart or a resume a random nonzero one
/// (a crash's timing is not reproducible anyway), so that no process
/// repeats the episodes and exploration noise of an earlier one.
pub fn seed_stream(fresh: bool) -> u64 {
    use std::hash::{BuildHasher, Hasher};
    if fresh {
        return 0;
    }
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(std::time::SystemTime::now().duration_since(std::time::UNIX_EPOCH).map_or(0, |d| d.as_nanos()));
    h.finish() | 1
}

/// Sets the value after `key` in a child's arguments.
fn set_arg(args: &mut [String], key: &str, value: &str) {
    if let Some(i) = args.iter().position(|a| a == key) {
        args[i + 1] = value.to_string();
    }
}

/// A restarted actor process counts from 0 again: given the `done` steps of
/// its earlier processes, it does only what is left of its budget and its
/// random phase, on a new seed stream.
pub fn restart_actor_args(args: &mut [String], done: u64, share: ActorShare) {
    set_arg(args, "--max-steps", &share.steps.saturating_sub(done).max(1).to_string());
    set_arg(args, "--start-steps", &share.start.saturating_sub(done).to_string());
    set_arg(args, "--steps-before", &(share.before + done).to_string());
    set_arg(args, "--stream", &seed_stream(false).to_string());
}

/// The arguments of an offline run's evaluator, which evaluates from the
/// first threshold past `evaluated_to` learner updates (those before were
/// evaluated by an earlier process or launch).
pub fn evaluator_args(common: &[String], evaluated_to: u64) -> Vec<String> {
    let mut a = common.to_vec();
    a.extend(["--actor".into(), "0".into(), "--evaluate-only".into(), "--evaluated-to".into(), evaluated_to.to_string()]);
    a
}

/// A restarted evaluator goes on past what was `evaluated_to`.
pub fn restart_evaluator_args(args: &mut [String], evaluated_to: u64) {
    set_arg(args, "--evaluated-to", &evaluated_to.to_string());
}

/// The arguments of actor `actor`'s process: its share and seed stream
/// (`common` names the config and the run).
pub fn actor_args(common: &[String], actor: u32, share: ActorShare, stream: u64) -> Vec<String> {
    let mut a = common.to_vec();
    a.extend(["--actor".into(), actor.to_string(), "--max-steps".into(), share.steps.to_string(), "--start-steps".into(), share.start.to_string()]);
    a.extend(["--steps-before".into(), share.before.to_string(), "--stream".into(), stream.to_string()]);
    a
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::os::unix::process::ExitStatusExt;

    fn exited(code: i32) -> std::process::ExitStatus {
        std::process::ExitStatus::from_raw(code << 8)
    }

    #[test]
    fn a_clean_exit_finishes_a_budgeted_child_a_permanent_code_stops_the_rest_restart() {
        assert_eq!(after_exit(exited(0), true), AfterExit::Finished);
        assert_eq!(after_exit(exited(0), false), AfterExit::Restart, "a service that exits is restarted");
        for code in [crate::exit::PERMANENT, crate::exit::USAGE] {
            assert_eq!(after_exit(exited(code), true), AfterExit::Failed);
            assert_eq!(after_exit(exited(code), false), AfterExit::Failed);
        }
        assert_eq!(after_exit(exited(1), true), AfterExit::Restart, "a crash is restarted");
        let killed = std::process::ExitStatus::from_raw(libc::SIGKILL);
        assert_eq!(after_exit(killed, true), AfterExit::Restart, "a signal is restarted");
    }

    #[test]
    fn a_failure_names_the_role_its_last_error_line_and_its_log() {
        let dir = std::env::temp_dir().join(format!("tcl-supervise-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(dir.join("actor-3.log"), "starting\nerror: old\nerror: env.name \"x\": unknown task\nbye\n").unwrap();
        let why = failure(Process::Actor(3), &dir);
        assert!(why.starts_with("actor-3 failed and a restart cannot cure it: env.name \"x\": unknown task (log: "), "{why}");
        assert!(why.contains("actor-3.log"), "{why}");
        assert!(failure(Process::Learner, &dir).contains("no error line in its log"));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn a_restarted_actor_gets_what_is_left_and_all_it_did_before() {
        let share = ActorShare { steps: 5_000, start: 1_000, before: 12_000 };
        let mut a = actor_args(&["actor".into()], 0, share, 0);
        restart_actor_args(&mut a, 1_500, share);
        let value = |k: &str| a[a.iter().position(|x| x == k).unwrap() + 1].clone();
        assert_eq!((value("--max-steps"), value("--start-steps"), value("--steps-before")), ("3500".into(), "0".into(), "13500".into()));
        assert_ne!(value("--stream"), "0", "a restarted actor takes a new seed stream");
    }
}
