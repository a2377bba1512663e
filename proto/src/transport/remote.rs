//! The services between the launcher and `tcl join` on other hosts, carried
//! (with the actor-facing ones) by the link tunnel:
//!
//! - `control` (board, launcher -> hosts): the run's identity (link
//!   protocol, tcl version, config hash) that a joining host checks before
//!   it starts actors, their step budgets, and whether the run is stopping.
//! - `host.<name>` (board, host -> launcher): per actor of that host, its
//!   env steps, adopted snapshot version and whether it finished. A board
//!   holds only the newest value, so a lost message loses nothing.
//! - `reports` (`[u8]` report lines, header: actor id; host -> launcher):
//!   the remote actors' report lines (episodes, adoptions) for the
//!   launcher's status and metrics. Best effort: a lost line only thins the
//!   status's return average.

use crate::plan::ActorShare;
use super::{err_string, AckService, BoardPublisher, BoardSubscriber, Transport, TransportError};
use iceoryx2::prelude::*;

/// Version of the contract between launcher and joined hosts; bumped when
/// a link service or a board layout changes.
pub const LINK_VERSION: u64 = 1;

/// The `control` board's header: says the payload is a [`RunControl`].
const CONTROL_MAGIC: u64 = 0x7c1_c047_0001;

/// The tcl version as a number (major << 32 | minor << 16 | patch).
pub fn tcl_version() -> u64 {
    let mut v = env!("CARGO_PKG_VERSION").split('.').map(|p| p.parse::<u64>().unwrap_or(0));
    let (a, b, c) = (v.next().unwrap_or(0), v.next().unwrap_or(0), v.next().unwrap_or(0));
    (a << 32) | (b << 16) | c
}

/// Where the run is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Phase {
    Running,
    /// Hosts stop their actors (which flush to the replay) and exit.
    Stopping,
}

/// What the launcher tells joined hosts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RunControl {
    pub link_version: u64,
    pub tcl_version: u64,
    /// Hash of the run's resolved config: both sides must run the same one.
    pub config_hash: u64,
    pub phase: Phase,
    /// Each native actor's share of this launch (the run's budget, its
    /// random phase, its steps in earlier launches).
    pub share: ActorShare,
}

/// Words of the control payload this version writes.
const CONTROL_WORDS: usize = 7;
/// Words every control payload has: without the seventh (`share.before`,
/// from a launcher before it), that is 0.
const CONTROL_MIN_WORDS: usize = 6;

impl RunControl {
    fn words(&self) -> [u64; CONTROL_WORDS] {
        [self.link_version, self.tcl_version, self.config_hash, (self.phase == Phase::Stopping) as u64, self.share.steps, self.share.start, self.share.before]
    }

    fn from_words(w: &[u64]) -> Option<RunControl> {
        // A newer launcher may append words; an older payload is too short.
        if w.len() < CONTROL_MIN_WORDS {
            return None;
        }
        let phase = if w[3] == 0 { Phase::Running } else { Phase::Stopping };
        let share = ActorShare { steps: w[4], start: w[5], before: w.get(6).copied().unwrap_or(0) };
        Some(RunControl { link_version: w[0], tcl_version: w[1], config_hash: w[2], phase, share })
    }

    /// Why a host with `mine` cannot join a run announcing `self`, if it cannot.
    pub fn mismatch(&self, link_version: u64, tcl_version: u64, config_hash: u64) -> Option<String> {
        let ver = |v: u64| format!("{}.{}.{}", v >> 32, (v >> 16) & 0xffff, v & 0xffff);
        if self.link_version != link_version {
            return Some(format!("link protocol {} there, {link_version} here: run the same tcl version on both hosts", self.link_version));
        }
        if self.tcl_version != tcl_version {
            return Some(format!("tcl {} there, {} here: run the same tcl version on both hosts", ver(self.tcl_version), ver(tcl_version)));
        }
        if self.config_hash != config_hash {
            return Some(format!("the run's config differs (hash {:#x} there, {config_hash:#x} here): give `tcl join` the run directory's config.toml", self.config_hash));
        }
        None
    }
}

/// One remote actor's progress on its host's board.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ActorProgress {
    pub actor: u32,
    pub steps: u64,
    pub version: u64,
    pub finished: bool,
}

const PROGRESS_WORDS: usize = 4;

/// A board of `[u64]` words under `what`, published by this process.
pub struct BoardWriter {
    publisher: BoardPublisher,
    name: String,
    _svc: AckService,
}

/// The reading end of a board.
pub struct BoardReader {
    subscriber: BoardSubscriber,
    name: String,
    last: Option<(u64, Vec<u64>)>,
    _svc: AckService,
}

impl BoardWriter {
    fn write(&self, header: u64, words: &[u64]) -> Result<(), TransportError> {
        let send_err = |e: String| TransportError::Send { service: self.name.clone(), msg: e };
        let mut s = self.publisher.loan_slice_uninit(words.len()).map_err(|e| send_err(err_string(e)))?;
        *s.user_header_mut() = header;
        s.write_from_slice(words).send().map_err(|e| send_err(err_string(e)))?;
        Ok(())
    }

    /// Publishes the run's control words.
    pub fn publish_control(&self, c: &RunControl) -> Result<(), TransportError> {
        self.write(CONTROL_MAGIC, &c.words())
    }

    /// Publishes a host's actors' progress.
    pub fn publish_progress(&self, actors: &[ActorProgress]) -> Result<(), TransportError> {
        let words: Vec<u64> = actors.iter().flat_map(|a| [a.actor as u64, a.steps, a.version, a.finished as u64]).collect();
        self.write(actors.len() as u64, &words)
    }
}

impl BoardReader {
    /// The newest value (header, words) seen so far, reading what came.
    fn newest(&mut self) -> Result<Option<&(u64, Vec<u64>)>, TransportError> {
        while let Some(s) = self.subscriber.receive().map_err(|e| TransportError::Receive { service: self.name.clone(), msg: err_string(e) })? {
            self.last = Some((*s.user_header(), s.payload().to_vec()));
        }
        Ok(self.last.as_ref())
    }

    /// The run's control words, once the launcher published them.
    pub fn control(&mut self) -> Result<Option<RunControl>, TransportError> {
        Ok(self.newest()?.and_then(|(h, w)| if *h == CONTROL_MAGIC { RunControl::from_words(w) } else { None }))
    }

    /// A host's actors' progress, once it published it.
    pub fn progress(&mut self) -> Result<Vec<ActorProgress>, TransportError> {
        Ok(self
            .newest()?
            .map(|(_, w)| w.chunks_exact(PROGRESS_WORDS).map(|c| ActorProgress { actor: c[0] as u32, steps: c[1], version: c[2], finished: c[3] != 0 }).collect())
            .unwrap_or_default())
    }
}

type ReportService = iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, [u8], u32>;

/// A host's end of `reports`.
pub struct ReportSender {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, [u8], u32>,
    name: String,
    _svc: ReportService,
}

/// The launcher's end of `reports`.
pub struct ReportReceiver {
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, [u8], u32>,
    name: String,
    _svc: ReportService,
}

/// The longest report line carried.
const MAX_REPORT: usize = 4096;

impl ReportSender {
    /// Sends one report line of `actor` (cut at 4 KiB).
    pub fn send(&self, actor: u32, line: &str) -> Result<(), TransportError> {
        let bytes = &line.as_bytes()[..line.len().min(MAX_REPORT)];
        let send_err = |e: String| TransportError::Send { service: self.name.clone(), msg: e };
        let mut s = self.publisher.loan_slice_uninit(bytes.len()).map_err(|e| send_err(err_string(e)))?;
        *s.user_header_mut() = actor;
        s.write_from_slice(bytes).send().map_err(|e| send_err(err_string(e)))?;
        Ok(())
    }
}

impl ReportReceiver {
    /// Every line that came since, with its actor id (lines that are not
    /// UTF-8 are passed over: the launcher parses and checks the rest).
    pub fn drain(&self, mut on_line: impl FnMut(u32, &str)) -> Result<(), TransportError> {
        while let Some(s) = self.subscriber.receive().map_err(|e| TransportError::Receive { service: self.name.clone(), msg: err_string(e) })? {
            if let Ok(line) = std::str::from_utf8(s.payload()) {
                on_line(*s.user_header(), line);
            }
        }
        Ok(())
    }
}

impl Transport {
    fn remote_board(&self, what: &str) -> Result<(String, AckService), TransportError> {
        // The launcher or a host, a tunnel, and tools.
        self.board_service(what, 4)
    }

    /// The launcher's `control` board.
    pub fn control_writer(&self) -> Result<BoardWriter, TransportError> {
        let (name, svc) = self.remote_board("control")?;
        let publisher = Self::board_publisher(&name, &svc, CONTROL_WORDS)?;
        Ok(BoardWriter { publisher, name, _svc: svc })
    }

    /// A host's view of `control`.
    pub fn control_reader(&self) -> Result<BoardReader, TransportError> {
        self.board_reader("control")
    }

    /// Host `host`'s progress board, written by its `tcl join`.
    pub fn progress_writer(&self, host: &str, actors: usize) -> Result<BoardWriter, TransportError> {
        let (name, svc) = self.remote_board(&format!("host.{host}"))?;
        let publisher = Self::board_publisher(&name, &svc, PROGRESS_WORDS * actors.max(1))?;
        Ok(BoardWriter { publisher, name, _svc: svc })
    }

    /// The launcher's view of host `host`'s progress.
    pub fn progress_reader(&self, host: &str) -> Result<BoardReader, TransportError> {
        self.board_reader(&format!("host.{host}"))
    }

    fn board_reader(&self, what: &str) -> Result<BoardReader, TransportError> {
        let (name, svc) = self.remote_board(what)?;
        let subscriber = Self::board_subscriber(&name, &svc)?;
        Ok(BoardReader { subscriber, name, last: None, _svc: svc })
    }

    fn reports_service(&self) -> Result<(String, ReportService), TransportError> {
        let (s, n) = self.service_name("reports")?;
        let svc = self
            .node
            .service_builder(&n)
            .publish_subscribe::<[u8]>()
            .user_header::<u32>()
            .enable_safe_overflow(true)
            .history_size(0)
            .subscriber_max_buffer_size(1024)
            .subscriber_max_borrowed_samples(2)
            .max_publishers(self.sizing.max_publishers)
            .max_subscribers(4)
            .max_nodes(self.sizing.max_nodes)
            .open_or_create()
            .map_err(|e| TransportError::Service { service: s.clone(), msg: err_string(e) })?;
        Ok((s, svc))
    }

    /// A host's sender of its actors' report lines.
    pub fn report_sender(&self) -> Result<ReportSender, TransportError> {
        let (name, svc) = self.reports_service()?;
        let publisher = svc
            .publisher_builder()
            .initial_max_slice_len(MAX_REPORT)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(|e| TransportError::Port { service: name.clone(), msg: err_string(e) })?;
        Ok(ReportSender { publisher, name, _svc: svc })
    }

    /// The launcher's receiver of remote actors' report lines.
    pub fn report_receiver(&self) -> Result<ReportReceiver, TransportError> {
        let (name, svc) = self.reports_service()?;
        let subscriber = svc.subscriber_builder().create().map_err(|e| TransportError::Port { service: name.clone(), msg: err_string(e) })?;
        Ok(ReportReceiver { subscriber, name, _svc: svc })
    }
}

/// The linked services of a run, held open with the run's sizes by its
/// tunnels: the link then bridges them as they are and never creates one
/// with iceoryx2's default sizes (which no process of the run could open).
pub struct LinkedServices {
    _held: Vec<Box<dyn std::any::Any>>,
}

impl Transport {
    /// Opens (or creates) every service [`linked`] names, `hosts` being
    /// the names of the joined hosts.
    pub fn hold_linked_services(&self, hosts: &[String]) -> Result<LinkedServices, TransportError> {
        let mut held: Vec<Box<dyn std::any::Any>> = vec![
            Box::new(self.transitions_service()?.1),
            Box::new(self.transitions_ready()?.1),
            Box::new(self.acks_service()?.1),
            Box::new(self.params_service()?.1),
            Box::new(self.params_ready()?.1),
            Box::new(self.remote_board("control")?.1),
            Box::new(self.reports_service()?.1),
        ];
        for h in hosts {
            held.push(Box::new(self.remote_board(&format!("host.{h}"))?.1));
        }
        Ok(LinkedServices { _held: held })
    }
}

/// The services a link tunnel of run `run_id` carries between hosts, by
/// their names' tails: the actor-facing ones and the joined hosts' own.
/// Everything else (the learner's batches) stays on its host.
pub fn linked(tail: &str) -> bool {
    matches!(tail, "transitions" | "transitions.ready" | "transitions.acks" | "params" | "params.ready" | "control" | "reports") || tail.starts_with("host.")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn control_words_round_trip_and_a_mismatch_is_named() {
        let c = RunControl { link_version: LINK_VERSION, tcl_version: tcl_version(), config_hash: 7, phase: Phase::Stopping, share: ActorShare { steps: 500, start: 100, before: 2_000 } };
        assert_eq!(RunControl::from_words(&c.words()), Some(c));
        let older = RunControl::from_words(&c.words()[..6]).expect("six words are a control");
        assert_eq!(older.share, ActorShare { before: 0, ..c.share }, "an older launcher's control: no steps before");
        assert_eq!(RunControl::from_words(&c.words()[..5]), None, "a short payload is no control");
        assert_eq!(c.mismatch(LINK_VERSION, tcl_version(), 7), None);
        assert!(c.mismatch(LINK_VERSION, tcl_version(), 8).unwrap().contains("config differs"));
        assert!(c.mismatch(LINK_VERSION + 1, tcl_version(), 7).unwrap().contains("link protocol"));
        assert!(c.mismatch(LINK_VERSION, tcl_version() + 1, 7).unwrap().contains("tcl 0.1."));
    }

    #[test]
    fn only_actor_facing_and_host_services_are_linked() {
        for t in ["transitions", "transitions.ready", "transitions.acks", "params", "params.ready", "control", "reports", "host.cpu-a"] {
            assert!(linked(t), "{t}");
        }
        for t in ["batches", "batches.ready", "batches.credits", "launcher"] {
            assert!(!linked(t), "{t}");
        }
    }
}
