//! `tcl join`: this host's share of a run launched on another host. It
//! starts a tunnel to the learner host (`--connect`), waits for the run's
//! `control` board and checks that both sides run the same link protocol,
//! tcl version and config (the run directory's `config.toml`, copied by
//! hand), then runs the actor ids `remote.hosts` gives this host, with the
//! budgets the launcher announces. It supervises them and the tunnel
//! (restart with backoff), publishes their progress on its `host.<name>`
//! board, forwards their report lines, and stops them (each flushes to the
//! replay) when the launcher says the run is stopping or on Ctrl-C.

use crate::plan;
use crate::serve;
use crate::supervise::{actor_args, after_exit, backoff, failure, restart_actor_args, seed_stream, spawn, stop_child, stop_children, AfterExit, Supervised};
use anyhow::{anyhow, bail, Result};
use proto::plan::Process;
use proto::report::Report;
use proto::transport::remote::{self, ActorProgress, Phase, RunControl};
use proto::transport::{domain, Transport};
use std::collections::{BTreeMap, HashMap};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct JoinCmd {
    /// The run's config: the run directory's config.toml, copied to this host.
    #[arg(long)]
    config: PathBuf,
    /// The run id the launcher printed (`tcl/<run-id>/`).
    #[arg(long)]
    run_id: String,
    /// This host's name in `remote.hosts`.
    #[arg(long)]
    host: String,
    /// The learner host's tunnel endpoint, e.g. tcp/10.0.0.1:7447.
    #[arg(long)]
    connect: String,
    /// Directory of this host's process logs (default: join-<run-id>-<host>).
    #[arg(long)]
    logs: Option<PathBuf>,
}

/// How often this host's progress board is published.
const BOARD_EVERY: Duration = Duration::from_millis(200);

/// The most a stopping actor is waited for (it flushes to the replay).
const ACTOR_GRACE: Duration = Duration::from_secs(20);

impl JoinCmd {
    pub fn run(self) -> Result<()> {
        domain::check_domain().map_err(|e| anyhow!(e))?;
        let plan = plan::load(&self.config)?;
        let cfg = plan.config.clone();
        let host = &self.host;
        let ids = cfg.remote_actor_ids(host).ok_or_else(|| anyhow!("host {host:?} is not in remote.hosts = {:?} of {}", cfg.remote.hosts, self.config.display()))?;
        let stop = serve::stop_flag();
        let logs = self.logs.clone().unwrap_or_else(|| PathBuf::from(format!("join-{}-{host}", self.run_id)));
        std::fs::create_dir_all(&logs).map_err(|e| anyhow!("create {}: {e}", logs.display()))?;
        let config = self.config.to_string_lossy().into_owned();
        let common = |sub: &str| vec![sub.to_string(), format!("--config={config}"), format!("--run-id={}", self.run_id)];
        let (tx, rx) = mpsc::channel::<(Process, String)>();
        let mut tunnel = Supervised::new(Process::Tunnel, [common("tunnel"), vec!["--connect".into(), self.connect.clone()]].concat());
        let t = Transport::open(&self.run_id, &format!("join-{host}"), plan.sizing())?;
        let mut control = t.control_reader()?;
        let board = t.progress_writer(host, ids.len())?;
        let reports = t.report_sender()?;
        let mut readers = Vec::new();
        eprintln!("tcl join: host {host}, run {}, actors {ids:?}, linking to {}", self.run_id, self.connect);

        // The link and the run's identity first.
        let timeout = Duration::from_secs_f64(cfg.remote.join_timeout_s);
        let start = Instant::now();
        let mut linked = false;
        let run = loop {
            if stop.load(Ordering::Relaxed) {
                stop_child(&mut tunnel, Duration::from_secs(5));
                return Ok(());
            }
            if let Some(why) = keep_running(&mut tunnel, &logs, &tx, &mut readers)? {
                bail!("host {host}: {why}");
            }
            while let Ok((_, line)) = rx.try_recv() {
                linked |= line.starts_with("link up");
            }
            if let Some(c) = control.control()? {
                if let Some(why) = c.mismatch(remote::LINK_VERSION, remote::tcl_version(), cfg.fingerprint()) {
                    stop_child(&mut tunnel, Duration::from_secs(5));
                    bail!("host {host}: cannot join run {} at {}: {why}", self.run_id, self.connect);
                }
                break c;
            }
            if start.elapsed() >= timeout {
                stop_child(&mut tunnel, Duration::from_secs(5));
                if linked {
                    bail!("host {host}: linked to {}, but no run {} announced itself there within {timeout:?}: check --run-id (the launcher prints the join command) and that both hosts run tcl {}", self.connect, self.run_id, env!("CARGO_PKG_VERSION"));
                }
                bail!("host {host}: no link to {} within {timeout:?}: is `tcl launch` running there with remote.listen on that address, and can this host reach it? (tunnel log: {})", self.connect, logs.join("tunnel.log").display());
            }
            std::thread::sleep(Duration::from_millis(50));
        };
        eprintln!("tcl join: run {} found; {} steps per actor", self.run_id, run.share.steps);

        let mut actors: Vec<Supervised> = ids
            .clone()
            .map(|i| {
                let mut a = actor_args(&common("actor"), i as u32, run.share, seed_stream(true));
                // Actor 0 evaluates, on whichever host it runs.
                if i == 0 {
                    a.push("--eval".into());
                }
                Supervised::new(Process::Actor(i as u32), a)
            })
            .collect();
        let mut progress = HostProgress { actors: ids.clone().map(|i| (i as u32, ActorProgress { actor: i as u32, ..Default::default() })).collect(), base: HashMap::new() };
        let mut last_board = Instant::now() - BOARD_EVERY;
        let mut dropped_reports = 0u64;
        // A child that failed in a way no restart cures (crate::exit): the
        // others are stopped and this host leaves the run with its error.
        let mut fatal: Option<String> = None;
        while !stop.load(Ordering::Relaxed) && fatal.is_none() {
            fatal = keep_running(&mut tunnel, &logs, &tx, &mut readers)?;
            if tunnel.child.is_none() || actors.iter().any(|a| a.child.is_none() && !a.finished) {
                // What a killed process left in this host's shared memory
                // (its ports would stall the others) goes before its restart.
                t.cleanup_dead_nodes();
            }
            for a in actors.iter_mut() {
                fatal = fatal.or(supervise_actor(a, &logs, &tx, &mut readers, &mut progress, run)?);
            }
            dropped_reports += progress.forward(&rx, &reports);
            if last_board.elapsed() >= BOARD_EVERY {
                last_board = Instant::now();
                board.publish_progress(&progress.board())?;
            }
            if control.control()?.is_some_and(|c| c.phase == Phase::Stopping) {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        stop_children(actors.iter_mut(), ACTOR_GRACE);
        // The final counts: the actors' last lines, then one more board.
        let deadline = Instant::now() + Duration::from_secs(5);
        while readers.iter().any(|r: &std::thread::JoinHandle<()>| !r.is_finished()) && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
        }
        dropped_reports += progress.forward(&rx, &reports);
        board.publish_progress(&progress.board())?;
        // Give the tunnel a moment to carry it, then close the link.
        std::thread::sleep(Duration::from_millis(500));
        stop_child(&mut tunnel, Duration::from_secs(5));
        if dropped_reports > 0 {
            eprintln!("tcl join: {dropped_reports} report lines could not be sent");
        }
        match fatal {
            Some(why) => bail!("host {host}: {why}"),
            None => Ok(()),
        }
    }
}

/// An evaluation's report line counted as the board counts: its steps
/// (those of the actor's current process) plus `earlier`, the steps of
/// the actor's earlier processes on this host.
fn counted_from(r: Report, earlier: u64) -> String {
    match r {
        Report::Eval { steps, version, mean, std, success, episodes } => Report::Eval { steps: earlier + steps, version, mean, std, success, episodes },
        other => other,
    }
    .to_string()
}

/// What this host's board says of its actors.
struct HostProgress {
    /// Each actor's newest progress, by actor id.
    actors: BTreeMap<u32, ActorProgress>,
    /// Steps of each actor's earlier (crashed) processes.
    base: HashMap<u32, u64>,
}

impl HostProgress {
    /// Takes the actors' report lines that came into the progress and sends
    /// them on to the launcher; returns how many could not be sent.
    fn forward(&mut self, rx: &mpsc::Receiver<(Process, String)>, reports: &remote::ReportSender) -> u64 {
        let mut dropped = 0;
        for (role, mut line) in rx.try_iter() {
            let Process::Actor(i) = role else { continue };
            if let (Ok(r), Some(p)) = (line.parse::<Report>(), self.actors.get_mut(&i)) {
                let b = self.base.get(&i).copied().unwrap_or(0);
                match r {
                    Report::Episode { steps, .. } | Report::Done { steps } => p.steps = p.steps.max(b + steps),
                    Report::Adopted { version, .. } => p.version = version,
                    Report::Eval { .. } => line = counted_from(r, b),
                    _ => {}
                }
            }
            dropped += reports.send(i, &line).is_err() as u64;
        }
        dropped
    }

    /// The board's words: every actor, by id.
    fn board(&self) -> Vec<ActorProgress> {
        self.actors.values().copied().collect()
    }
}

/// Starts `p` when it is due, and restarts it with backoff when it exits;
/// returns why not when a restart cannot cure its exit.
fn keep_running(p: &mut Supervised, logs: &std::path::Path, tx: &mpsc::Sender<(Process, String)>, readers: &mut Vec<std::thread::JoinHandle<()>>) -> Result<Option<String>> {
    if p.child.is_none() && !p.finished && Instant::now() >= p.next_start {
        let (child, reader) = spawn(p.role, &p.args, logs, tx)?;
        p.child = Some(child);
        readers.push(reader);
    }
    if let Some(c) = p.child.as_mut() {
        if let Some(st) = c.try_wait()? {
            p.child = None;
            if after_exit(st, false) == AfterExit::Failed {
                p.finished = true;
                return Ok(Some(failure(p.role, logs)));
            }
            p.restarts += 1;
            p.next_start = Instant::now() + backoff(p.restarts);
            eprintln!("tcl join: {} exited ({st}); restart {} in {:?}", p.role.name(), p.restarts, backoff(p.restarts));
        }
    }
    Ok(None)
}

/// [`keep_running`] for an actor: one that exits cleanly has finished; a
/// restarted one does only the steps it has left, on a new seed stream;
/// returns why not when a restart cannot cure its exit.
fn supervise_actor(
    a: &mut Supervised,
    logs: &std::path::Path,
    tx: &mpsc::Sender<(Process, String)>,
    readers: &mut Vec<std::thread::JoinHandle<()>>,
    progress: &mut HostProgress,
    run: RunControl,
) -> Result<Option<String>> {
    let Process::Actor(i) = a.role else { return Ok(None) };
    if let Some(c) = a.child.as_mut() {
        if let Some(st) = c.try_wait()? {
            a.child = None;
            match after_exit(st, true) {
                AfterExit::Finished => {
                    a.finished = true;
                    if let Some(p) = progress.actors.get_mut(&i) {
                        p.finished = true;
                    }
                    return Ok(None);
                }
                AfterExit::Failed => {
                    a.finished = true;
                    return Ok(Some(failure(a.role, logs)));
                }
                AfterExit::Restart => {}
            }
            let done = progress.actors.get(&i).map_or(0, |p| p.steps);
            progress.base.insert(i, done);
            a.restarts += 1;
            a.next_start = Instant::now() + backoff(a.restarts);
            restart_actor_args(&mut a.args, done, run.share);
            eprintln!("tcl join: {} exited ({st}); restart {} in {:?}", a.role.name(), a.restarts, backoff(a.restarts));
        }
    }
    if a.child.is_none() && !a.finished && Instant::now() >= a.next_start {
        let (child, reader) = spawn(a.role, &a.args, logs, tx)?;
        a.child = Some(child);
        readers.push(reader);
    }
    Ok(None)
}

#[cfg(test)]
mod tests {
    use proto::report::Report;

    #[test]
    fn an_evaluation_counts_the_steps_of_the_actors_earlier_processes() {
        let eval = |steps| Report::Eval { steps, version: 7, mean: -20.5, std: 3.0, success: 0.0, episodes: 5 };
        assert_eq!(super::counted_from(eval(300), 1200).parse::<Report>().unwrap(), eval(1500));
        assert_eq!(super::counted_from(eval(300), 0), eval(300).to_string());
        let done = Report::Done { steps: 300 };
        assert_eq!(super::counted_from(done.clone(), 1200), done.to_string(), "the board counts the others itself");
    }
}
