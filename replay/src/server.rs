//! The replay server loop: ingest transitions from every actor over the
//! `transitions` service, serve windows to the learner over `batches`, keep
//! the rate limiter, checkpoint periodically and at shutdown.

use crate::checkpoint::{self, CheckpointError};
use crate::limiter::{LimiterError, RateLimiter};
use proto::metrics::{ActorLabel, ReasonLabel, ReplayMetrics};
use crate::sample;
use crate::staging::Staging;
use crate::on_policy::EpisodeQueue;
use crate::store::{Dims, SequenceStore};
use proto::config::Replay as ReplayConfig;
use proto::plan::Plan;
use proto::report::{Report, ReplayReport};
use proto::rng::Rng;
use proto::transport::{Mark, Sizing, Transport, TransportError};
use crate::wal::{self, Wal, WalError};
use proto::wire::BatchLayout;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Everything the server needs to run.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    pub run_id: String,
    pub sizing: Sizing,
    /// The batches served: N windows of burn-in + L1 + L2 steps of the task's sizes.
    pub layout: BatchLayout,
    pub replay: ReplayConfig,
    /// Transitions sampled per transition inserted, the ratio the rate
    /// limiter keeps ([`proto::config::Config::samples_per_insert`]; 0 = none).
    pub samples_per_insert: f64,
    /// Checkpoint file: restored from when present, written periodically and at stop.
    pub checkpoint: Option<PathBuf>,
    /// Dataset preloaded when there is no checkpoint yet (offline RL).
    pub dataset: Option<PathBuf>,
    /// No actors: the rate limiter is off, batches are served as fast as
    /// the learner takes them.
    pub offline: bool,
    /// On-policy (PPO): serve fresh complete episodes once each
    /// ([`crate::on_policy`]), dropping those acted by snapshots older than
    /// the learner's credits allow; the rate limiter is off.
    pub on_policy: bool,
    /// Where windows start ([`sample::Starts::of`] the plan).
    pub starts: sample::Starts,
    pub seed: u64,
    /// Stored in checkpoints (task, run).
    pub note: String,
}

#[derive(Debug, thiserror::Error)]
pub enum ServerError {
    #[error(transparent)]
    Transport(#[from] TransportError),
    #[error(transparent)]
    Checkpoint(#[from] CheckpointError),
    #[error(transparent)]
    Limiter(#[from] LimiterError),
    #[error(transparent)]
    Wal(#[from] WalError),
    #[error(transparent)]
    Minari(#[from] crate::minari::MinariError),
    #[error("replay.capacity = {capacity} transitions of {per} bytes needs {need_gib:.1} GiB, but only {avail_gib:.1} GiB of memory is available: lower replay.capacity")]
    Memory { capacity: usize, per: usize, need_gib: f64, avail_gib: f64 },
    #[error("replay.dataset = {path:?}: {why}")]
    Dataset { path: PathBuf, why: String },
    #[error("{path}: {have} transitions, fewer than replay.min_size = {min_size}: with no actors to add more the learner would wait forever (lower replay.min_size or use a larger dataset)")]
    DatasetTooSmall { path: PathBuf, have: usize, min_size: usize },
}

impl ServerOptions {
    /// The options of a run's plan; `checkpoint` is the replay's file.
    pub fn from_plan(plan: &Plan, run_id: &str, checkpoint: Option<PathBuf>) -> ServerOptions {
        let c = &plan.config;
        ServerOptions {
            run_id: run_id.to_string(),
            sizing: plan.sizing(),
            layout: plan.batch_layout(),
            replay: c.replay.clone(),
            samples_per_insert: c.samples_per_insert(),
            checkpoint,
            dataset: (!c.replay.dataset.is_empty()).then(|| PathBuf::from(&c.replay.dataset)),
            offline: plan.offline(),
            on_policy: c.learner.algo.on_policy(),
            starts: sample::Starts::of(plan),
            seed: c.run.seed,
            note: format!("task={} run={run_id}", c.env.task),
        }
    }

    /// Observation and action sizes of the stored transitions.
    pub fn dims(&self) -> Dims {
        Dims { obs: self.layout.obs_dim, act: self.layout.act_dim }
    }
}

/// An offline dataset as loaded into a store of some capacity.
pub struct Dataset {
    /// Its newest transitions, as many as the capacity holds.
    pub store: SequenceStore,
    /// Its oldest transitions that did not fit (0 when it all did).
    pub dropped: usize,
}

/// The transitions of an offline dataset: a Minari dataset directory or a
/// `tclr` file (the checkpoint format), the newest `capacity` of them.
pub fn load_dataset(path: &std::path::Path, dims: Dims, capacity: usize) -> Result<Dataset, ServerError> {
    let why = |e: &dyn std::fmt::Display| ServerError::Dataset { path: path.to_owned(), why: e.to_string() };
    Ok(if crate::minari::is_minari_dir(path) {
        let store = crate::minari::import(path, dims, capacity).map_err(|e| why(&e))?.0;
        let dropped = store.inserted() as usize - store.len();
        Dataset { store, dropped }
    } else if path.is_dir() {
        return Err(why(&"a directory, but not a Minari dataset (it has no data/metadata.json)"));
    } else {
        let r = checkpoint::load(path, Some(dims), Some(capacity)).map_err(|e| why(&e))?;
        Dataset { store: r.store, dropped: r.dropped }
    })
}

/// What a server run did.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Summary {
    pub restored: usize,
    /// Transitions neither the checkpoint nor the insert log held at start.
    pub lost: u64,
    pub inserted: u64,
    pub rejected: u64,
    pub batches: u64,
    pub checkpoints: u64,
}

/// The replay's state, separate from its ports so it can be tested alone.
pub struct Replay {
    pub store: SequenceStore,
    pub limiter: RateLimiter,
    pub rng: Rng,
    pub layout: BatchLayout,
    pub burn_in: usize,
    pub starts: sample::Starts,
    /// On-policy: the episodes not yet served.
    pub episodes: Option<EpisodeQueue>,
}

impl Replay {
    /// A fresh replay, or the one in `opts.checkpoint` when that file exists.
    pub fn open(opts: &ServerOptions) -> Result<(Replay, usize), ServerError> {
        let r = &opts.replay;
        let layout = opts.layout;
        let dims = opts.dims();
        let per_batch = (layout.n * layout.t) as f64;
        let mut limiter = RateLimiter::new(opts.samples_per_insert, r.min_size, r.spi_tolerance, per_batch as u64)?;
        let mut rng = Rng::seed_stream(opts.seed, 0x7e91a7);
        let mut restored = 0;
        let per = SequenceStore::bytes_per_transition(dims, layout.state_dim);
        let need = (r.capacity * per) as u64;
        if let Some(avail) = crate::store::available_memory() {
            if need > avail {
                let gib = |b: u64| b as f64 / (1u64 << 30) as f64;
                return Err(ServerError::Memory { capacity: r.capacity, per, need_gib: gib(need), avail_gib: gib(avail) });
            }
        }
        let resume = opts.checkpoint.as_ref().filter(|p| p.exists() || checkpoint::previous_of(p).exists());
        let store = match (resume, &opts.dataset) {
            (Some(p), _) => {
                let (c, skipped) = checkpoint::load_with_fallback(p, Some(dims), Some(r.capacity))?;
                if let Some(why) = skipped {
                    eprintln!("replay: the newest checkpoint is unusable ({why}); restored the previous one, {}", checkpoint::previous_of(p).display());
                }
                limiter.restore(c.limiter);
                rng = Rng::from_state(c.rng);
                restored = c.store.len();
                if c.store.state_dim() != layout.state_dim && layout.state_dim > 0 {
                    eprintln!("replay: the checkpoint holds {} floats of acting state per transition, this run {}: its windows start from zero states", c.store.state_dim(), layout.state_dim);
                }
                c.store.into_state_dim(layout.state_dim)
            }
            (None, Some(d)) => {
                // A dataset brings transitions, not the limiter or RNG of the run that made it.
                let Dataset { store, dropped } = load_dataset(d, dims, r.capacity)?;
                if dropped > 0 {
                    eprintln!("replay: {}: its oldest {dropped} transitions do not fit in replay.capacity = {} and were left out", d.display(), r.capacity);
                }
                if opts.offline && store.len() < r.min_size {
                    return Err(ServerError::DatasetTooSmall { path: d.clone(), have: store.len(), min_size: r.min_size });
                }
                restored = store.len();
                store.into_state_dim(layout.state_dim)
            }
            (None, None) => SequenceStore::with_state(r.capacity, dims, layout.state_dim),
        };
        let episodes = opts.on_policy.then(EpisodeQueue::new);
        Ok((Replay { store, limiter, rng, layout, burn_in: r.burn_in, starts: opts.starts, episodes }, restored))
    }

    /// Transitions one batch samples.
    pub fn per_batch(&self) -> u64 {
        (self.layout.n * self.layout.t) as u64
    }

    /// Writes a checkpoint atomically, keeping the one it replaces as the
    /// fallback ([`checkpoint::save_keeping_previous`]).
    pub fn save(&self, path: &std::path::Path, note: &str) -> Result<(), CheckpointError> {
        checkpoint::save_keeping_previous(path, &self.store, self.limiter.state(), self.rng.state(), note)
    }
}

const LOG_FIRST_REJECTS: u64 = 10;

/// Time between two progress reports.
pub const REPORT_EVERY: Duration = Duration::from_secs(1);

fn replay_report(replay: &Replay, summary: &Summary, metrics: &ReplayMetrics) -> Report {
    Report::Replay(ReplayReport {
        size: replay.store.len() as u64,
        inserted: replay.store.inserted(),
        rejected: summary.rejected,
        batches: summary.batches,
        insert_wait_s: metrics.insert_blocked_seconds.get(),
        sample_wait_s: metrics.sample_blocked_seconds.get(),
    })
}

/// Runs until `stop` is set; checkpoints at the end. `report` hears a
/// [`Report::Replay`] about once a second.
pub fn run(opts: &ServerOptions, metrics: &ReplayMetrics, stop: &AtomicBool, mut report: impl FnMut(&Report)) -> Result<Summary, ServerError> {
    // One replay writes a checkpoint file at a time.
    let _ckpt_lock = match &opts.checkpoint {
        Some(p) => {
            let name = p.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
            let lock = p.with_file_name(format!(".{name}.lock"));
            Some(proto::transport::RoleLock::at(&lock, &format!("replay checkpoint {}", p.display()))?)
        }
        None => None,
    };
    let (mut replay, restored) = Replay::open(opts)?;
    if restored > 0 {
        let from = opts.checkpoint.as_ref().filter(|p| p.exists() || checkpoint::previous_of(p).exists()).or(opts.dataset.as_ref()).unwrap();
        eprintln!("replay: restored {restored} transitions from {}", from.display());
    }
    let mut summary = Summary { restored, ..Default::default() };
    let actors = opts.sizing.max_publishers;
    // The insert log adds what the checkpoint lacks, then starts anew.
    let log = opts.checkpoint.as_ref().filter(|_| opts.replay.sync_every_ms > 0).map(|p| wal::log_of(p));
    let sync_every = Duration::from_millis(opts.replay.sync_every_ms);
    let mut stored = vec![Mark::default(); actors];
    let mut wal = None;
    if let (Some(lp), Some(ckpt)) = (&log, &opts.checkpoint) {
        let limiter = &mut replay.limiter;
        let rec = wal::recover(lp, &mut replay.store, actors, || limiter.on_insert())?;
        if rec.applied + rec.skipped + rec.lost + rec.torn_bytes > 0 {
            eprintln!(
                "replay: the insert log restored {} transitions beyond the checkpoint ({} it held already; {} lost; {} bytes of a torn record ignored)",
                rec.applied, rec.skipped, rec.lost, rec.torn_bytes
            );
        }
        metrics.restored_from_log.set(rec.applied as i64);
        metrics.lost_at_start.set(rec.lost as i64);
        summary.restored += rec.applied as usize;
        summary.lost = rec.lost;
        stored = rec.marks;
        // Something came back (or a torn tail must go): into a checkpoint,
        // then a new generation. Else the current one goes on, so that the
        // previous one still backs the previous checkpoint.
        wal = Some(if rec.applied > 0 || rec.torn_bytes > 0 {
            checkpoint_now(&replay, ckpt, opts, metrics, &mut summary)?;
            Wal::start(lp, &stored, sync_every)?
        } else {
            Wal::resume(lp, &stored, sync_every)?
        });
    }
    let t = Transport::open(&opts.run_id, "replay", opts.sizing)?;
    let l = &opts.layout;
    let rx = t.transition_receiver_durable((l.obs_dim as u32, l.act_dim as u32, l.state_dim as u32), &stored)?;
    let mut tx = t.batch_sender(replay.layout, opts.replay.prefetch)?;
    metrics.capacity.set(replay.store.capacity() as i64);
    metrics.memory_bytes.set(replay.store.memory_bytes() as i64);
    let every = (opts.replay.checkpoint_every_s > 0.0).then(|| Duration::from_secs_f64(opts.replay.checkpoint_every_s));
    let mut last_ckpt = Instant::now();
    let mut last_cleanup = Instant::now();
    let mut last_report = Instant::now();
    let mut starved = false;
    let mut insert_blocked: Option<Instant> = None;
    let mut sample_blocked: Option<Instant> = None;
    let k = replay.per_batch();
    let mut staging = Staging::new(opts.sizing.transition_buffer * opts.sizing.max_publishers);
    while !stop.load(Ordering::Relaxed) {
        let mut progress = false;
        // Take every actor's queued frames (while staging has room), then
        // store as many as the limiter allows, actors in turn.
        if staging.has_room() {
            let n = rx.drain(
                usize::MAX,
                |f| staging.push(&f),
                |e| {
                    summary.rejected += 1;
                    metrics.rejected.get_or_create(&ReasonLabel { reason: e.reason() }).inc();
                    if summary.rejected <= LOG_FIRST_REJECTS || summary.rejected.is_multiple_of(1000) {
                        eprintln!("replay: rejected #{}: {e}", summary.rejected);
                    }
                },
            )?;
            progress |= n > 0;
        }
        // While the limiter would sample but no window can start yet (every
        // stored step is its stream's newest), inserts must not wait on it.
        let budget = if starved { 4096 } else { replay.limiter.insert_budget(replay.store.len(), 4096) };
        if budget > 0 {
            if let Some(s) = insert_blocked.take() {
                metrics.insert_blocked_seconds.inc_by(s.elapsed().as_secs_f64());
            }
            let n = insert_staged(&mut staging, &mut replay, &mut wal, &mut stored, metrics, budget);
            progress |= n > 0;
        } else if insert_blocked.is_none() && !staging.is_empty() {
            insert_blocked = Some(Instant::now());
        }
        // Actors hear what is durable (without a log: what is stored).
        acknowledge(&rx, wal.as_mut(), log.is_some(), &stored, metrics, false)?;
        // Serve the learner.
        if let (Some(q), true) = (replay.episodes.as_mut(), tx.has_room()?) {
            if let Some(starts) = q.take(&replay.store, replay.layout.n, tx.min_policy_version()) {
                let (store, layout) = (&replay.store, replay.layout);
                let sent = tx.send_with(store.inserted(), 0, |out| {
                    for (row, &s) in starts.iter().enumerate() {
                        sample::write_window(store, s, row, &layout, out);
                    }
                    true
                })?;
                if sent {
                    summary.batches += 1;
                    metrics.sampled_batches.inc();
                    metrics.sampled_transitions.inc_by(k);
                    metrics.episodes_served.inc_by(starts.len() as u64);
                    progress = true;
                }
            }
        } else if replay.episodes.is_none() && tx.has_room()? {
            if replay.limiter.can_sample(replay.store.len(), k) {
                if let Some(s) = sample_blocked.take() {
                    metrics.sample_blocked_seconds.inc_by(s.elapsed().as_secs_f64());
                }
                let (store, rng, layout, from) = (&replay.store, &mut replay.rng, replay.layout, replay.starts);
                let inserted = store.inserted();
                let mut filled = false;
                let sent = tx.send_with(inserted, replay.burn_in as u32, |out| {
                    filled = sample::sample_batch(store, rng, &layout, out, from).is_some();
                    filled
                })?;
                // No window can start yet (not: no learner took the batch).
                starved = !filled;
                if sent {
                    replay.limiter.on_sample(k);
                    summary.batches += 1;
                    metrics.sampled_batches.inc();
                    metrics.sampled_transitions.inc_by(k);
                    progress = true;
                }
            } else if sample_blocked.is_none() {
                sample_blocked = Some(Instant::now());
            }
        }
        metrics.size.set(replay.store.len() as i64);
        metrics.inserted.inner().store(replay.store.inserted(), Ordering::Relaxed);
        metrics.stream_breaks.set(replay.store.breaks() as i64);
        metrics.frames_dropped.get_or_create(&ReasonLabel { reason: "duplicate" }).inner().store(rx.duplicates(), Ordering::Relaxed);
        metrics.frames_dropped.get_or_create(&ReasonLabel { reason: "stale" }).inner().store(rx.stale(), Ordering::Relaxed);
        metrics.frames_dropped.get_or_create(&ReasonLabel { reason: "gap" }).inner().store(rx.gaps(), Ordering::Relaxed);
        metrics.frames_lost.set(rx.lost() as i64);
        if last_report.elapsed() >= REPORT_EVERY {
            last_report = Instant::now();
            if let Some(q) = &replay.episodes {
                record_episodes(q, metrics);
            }
            report(&replay_report(&replay, &summary, metrics));
        }
        if let (Some(every), Some(path)) = (every, &opts.checkpoint) {
            if last_ckpt.elapsed() >= every {
                // A failed periodic checkpoint (disk full, say) keeps the
                // previous file and the replay running; the final one at
                // shutdown reports its error.
                match checkpoint_and_rotate(&replay, path, opts, metrics, &mut summary, &mut wal, log.as_deref(), &stored, &rx) {
                    Ok(()) => {}
                    Err(e) => {
                        metrics.checkpoint_errors.inc();
                        eprintln!("replay: checkpoint failed, kept the previous one, retrying in {every:?}: {e}");
                    }
                }
                last_ckpt = Instant::now();
            }
        }
        if !progress {
            // Only after a drain came back empty: what dead actors delivered is in.
            if last_cleanup.elapsed() > Duration::from_secs(1) {
                t.cleanup_dead_nodes();
                last_cleanup = Instant::now();
            }
            rx.wait(Duration::from_millis(50))?;
        }
    }
    // Stopped. Actors stopping at the same moment (a launcher that died
    // signals every child at once) still flush to this replay: store and
    // acknowledge, limiter aside, until every sender has left (or LINGER).
    let stopped = Instant::now();
    loop {
        rx.drain(usize::MAX, |f| staging.push(&f), |_| summary.rejected += 1)?;
        insert_staged(&mut staging, &mut replay, &mut wal, &mut stored, metrics, u64::MAX);
        acknowledge(&rx, wal.as_mut(), log.is_some(), &stored, metrics, true)?;
        rx.publish_acks()?;
        t.cleanup_dead_nodes();
        if rx.publishers() == 0 || stopped.elapsed() >= LINGER {
            break;
        }
        rx.wait(Duration::from_millis(10))?;
    }
    if let Some(path) = &opts.checkpoint {
        checkpoint_and_rotate(&replay, path, opts, metrics, &mut summary, &mut wal, log.as_deref(), &stored, &rx)?;
    }
    rx.publish_acks()?;
    summary.inserted = replay.store.inserted();
    report(&replay_report(&replay, &summary, metrics));
    Ok(summary)
}

/// The on-policy queue's figures into the metrics (once a second).
fn record_episodes(q: &EpisodeQueue, metrics: &ReplayMetrics) {
    let c = q.counts;
    metrics.episodes_queued.set(q.len() as i64);
    for (reason, v) in [("stale", c.stale), ("evicted", c.evicted), ("unusable", c.unusable)] {
        metrics.episodes_dropped.get_or_create(&ReasonLabel { reason }).inner().store(v, Ordering::Relaxed);
    }
}

/// How long a stopped replay keeps taking frames from senders still attached.
pub const LINGER: Duration = Duration::from_secs(15);

/// Stores up to `budget` staged transitions (as the limiter allows),
/// logging each and moving its sender's mark.
fn insert_staged(staging: &mut Staging, replay: &mut Replay, wal: &mut Option<Wal>, stored: &mut [Mark], metrics: &ReplayMetrics, budget: u64) -> u64 {
    let store = &mut replay.store;
    let limiter = &mut replay.limiter;
    let mut episodes = replay.episodes.as_mut();
    let max_steps = replay.layout.t - 1;
    staging.pop_fair(budget, |h, obs, act, state, mark| {
        let index = store.inserted();
        store.insert_with_state(h, obs, act, state);
        if let Some(w) = wal.as_mut() {
            w.append(index, mark, h, obs, act, state);
        }
        if let Some(m) = stored.get_mut(h.actor as usize) {
            *m = mark;
        }
        if let Some(q) = episodes.as_deref_mut() {
            q.on_insert(store, max_steps);
        }
        limiter.on_insert();
        metrics.inserted_by_actor.get_or_create(&ActorLabel { actor: h.actor }).inc();
    })
}

/// Tells the receiver what actors may forget: with a log, what its last
/// fsync made durable (fsyncing when due, or now with `now`); without one,
/// what is stored.
fn acknowledge(rx: &proto::transport::TransitionReceiver, wal: Option<&mut Wal>, logged: bool, stored: &[Mark], metrics: &ReplayMetrics, now: bool) -> Result<(), ServerError> {
    match wal {
        Some(w) => {
            let start = Instant::now();
            let synced = if now { w.sync().map(|_| Some(w.durable())) } else { w.sync_if_due() };
            match synced {
                Ok(Some(durable)) => {
                    rx.acknowledge(durable);
                    metrics.log_sync_seconds.set(start.elapsed().as_secs_f64());
                    metrics.log_bytes.set(w.bytes() as i64);
                    rx.publish_acks()?;
                }
                Ok(None) => {}
                Err(e) => {
                    if metrics.log_errors.get() == 0 {
                        eprintln!("replay: the insert log {} failed ({e}): nothing more is acknowledged until the next checkpoint starts a new one", w.path().display());
                    }
                    metrics.log_errors.inc();
                }
            }
        }
        // A log that could not be started acknowledges nothing.
        None if logged => {}
        None => rx.acknowledge(stored),
    }
    Ok(())
}

/// A checkpoint, then a new log generation; everything stored (now in
/// the checkpoint) is acknowledged. The log is fsynced first, so a crash
/// between the two finds every mark the checkpoint holds in the log. A log
/// that cannot be started is retried after the next checkpoint.
#[allow(clippy::too_many_arguments)]
fn checkpoint_and_rotate(
    replay: &Replay,
    path: &std::path::Path,
    opts: &ServerOptions,
    metrics: &ReplayMetrics,
    summary: &mut Summary,
    wal: &mut Option<Wal>,
    log: Option<&std::path::Path>,
    stored: &[Mark],
    rx: &proto::transport::TransitionReceiver,
) -> Result<(), ServerError> {
    if let Some(w) = wal.as_mut() {
        // A failed log is replaced below; the checkpoint still goes on.
        let _ = w.sync();
    }
    checkpoint_now(replay, path, opts, metrics, summary)?;
    let Some(log) = log else { return Ok(()) };
    *wal = None;
    match Wal::start(log, stored, Duration::from_millis(opts.replay.sync_every_ms)) {
        Ok(w) => {
            metrics.log_bytes.set(w.bytes() as i64);
            *wal = Some(w);
            rx.acknowledge(stored);
        }
        Err(e) => {
            metrics.log_errors.inc();
            eprintln!("replay: cannot start a new insert log ({e}); acknowledging nothing until the next checkpoint");
        }
    }
    Ok(())
}

fn checkpoint_now(replay: &Replay, path: &std::path::Path, opts: &ServerOptions, metrics: &ReplayMetrics, summary: &mut Summary) -> Result<(), ServerError> {
    let start = Instant::now();
    replay.save(path, &opts.note)?;
    summary.checkpoints += 1;
    metrics.checkpoints.inc();
    metrics.checkpoint_seconds.set(start.elapsed().as_secs_f64());
    Ok(())
}
