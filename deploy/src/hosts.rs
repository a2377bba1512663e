//! The launcher's side of joined hosts (`remote.hosts`): the `control`
//! board it announces the run on, the hosts' progress boards and the report
//! lines of their actors. The launcher also runs the listening tunnel.

use anyhow::Result;
use proto::plan::ActorShare;
use proto::transport::remote::{self, ActorProgress, BoardReader, BoardWriter, Phase, ReportReceiver, RunControl};
use proto::transport::{Sizing, Transport};
use proto::Config;
use std::collections::HashMap;
use std::time::{Duration, Instant};

/// How often the control board is published again (a host that joins late
/// reads the newest at once anyway: boards keep their last value).
const CONTROL_EVERY: Duration = Duration::from_millis(500);

pub struct Hosts {
    control: BoardWriter,
    boards: Vec<(String, BoardReader)>,
    reports: ReportReceiver,
    run: RunControl,
    last_control: Instant,
    /// Every remote actor's newest progress, by actor id.
    pub progress: HashMap<u32, ActorProgress>,
    _transport: Transport,
}

impl Hosts {
    /// The launcher's end for `cfg`'s hosts, or `None` without any.
    pub fn open(cfg: &Config, run_id: &str, sizing: Sizing, share: ActorShare) -> Result<Option<Hosts>> {
        let hosts = cfg.remote.host_list();
        if hosts.is_empty() {
            return Ok(None);
        }
        let t = Transport::open(run_id, "launcher-link", sizing)?;
        let mut boards = Vec::new();
        let mut progress = HashMap::new();
        for h in &hosts {
            boards.push((h.name.clone(), t.progress_reader(&h.name)?));
            for i in cfg.remote_actor_ids(&h.name).expect("a listed host") {
                progress.insert(i as u32, ActorProgress { actor: i as u32, ..Default::default() });
            }
        }
        let run = RunControl {
            link_version: remote::LINK_VERSION,
            tcl_version: remote::tcl_version(),
            config_hash: cfg.fingerprint(),
            phase: Phase::Running,
            // Joined hosts run native actors: their share, random phase included.
            share,
        };
        let h = Hosts { control: t.control_writer()?, reports: t.report_receiver()?, boards, run, last_control: Instant::now() - CONTROL_EVERY, progress, _transport: t };
        h.control.publish_control(&h.run)?;
        Ok(Some(h))
    }

    /// The command each host runs to join (`config` is the run's config.toml there).
    pub fn join_commands(cfg: &Config, run_id: &str, config: &str) -> Vec<String> {
        let ep = advertised(&cfg.remote.listen);
        cfg.remote.host_list().iter().map(|h| format!("tcl join --config {config} --run-id={run_id} --host {} --connect {ep}", h.name)).collect()
    }

    /// Publishes the control board when due, reads the hosts' boards, and
    /// hands each report line that came to `on_line` (actor id, line).
    pub fn poll(&mut self, mut on_line: impl FnMut(u32, &str)) -> Result<()> {
        if self.last_control.elapsed() >= CONTROL_EVERY {
            self.last_control = Instant::now();
            self.control.publish_control(&self.run)?;
        }
        for (_, b) in self.boards.iter_mut() {
            for p in b.progress()? {
                if let Some(slot) = self.progress.get_mut(&p.actor) {
                    *slot = p;
                }
            }
        }
        self.reports.drain(|i, line| {
            if self.progress.contains_key(&i) {
                on_line(i, line)
            }
        })?;
        Ok(())
    }

    /// Every remote actor finished its budget.
    pub fn all_finished(&self) -> bool {
        self.progress.values().all(|p| p.finished)
    }

    /// Tells the hosts the run is stopping and waits up to `grace` for
    /// their actors to flush and stop (their boards say so).
    pub fn stop(&mut self, grace: Duration) -> Result<()> {
        self.run.phase = Phase::Stopping;
        self.control.publish_control(&self.run)?;
        let start = Instant::now();
        while start.elapsed() < grace {
            self.poll(|_, _| {})?;
            if self.all_finished() {
                break;
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        // Joined hosts stop on Stopping even with actors unfinished.
        Ok(())
    }
}

/// The endpoint a host connects to for one the launcher listens on: a
/// wildcard address becomes this host's name.
fn advertised(listen: &str) -> String {
    for any in ["0.0.0.0", "[::]"] {
        if let Some(rest) = listen.split_once('/').and_then(|(proto, addr)| addr.strip_prefix(any).map(|port| (proto, port))) {
            let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map(|h| h.trim().to_string()).unwrap_or_else(|_| "<this-host>".into());
            return format!("{}/{host}{}", rest.0, rest.1);
        }
    }
    listen.to_string()
}
