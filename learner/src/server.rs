//! The learner process loop: take batches from the replay, run the
//! TD3+TCL updates, publish acting snapshots with versions that only grow,
//! keep a heartbeat while idle, checkpoint on a cadence and at stop, and
//! report progress as [`Report::Update`] lines.
//!
//! `deploy`'s `tcl learner` only parses arguments and wires this up.

use crate::acting_file;
use crate::error::Result;
use crate::learner::{device_from_config, Learner, SnapshotSource, UpdateStats};
use crate::metrics::LearnerMetrics;
use crate::versions::Versions;
use crate::Batch;
use proto::plan::Plan;
use proto::report::{Report, UpdateReport};
use proto::transport::{ParamsPublisher, Transport};
use std::collections::VecDeque;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

/// Longest time between two published snapshots, also while idle: a new
/// version of the same weights tells hardware actors' watchdogs the
/// learner lives.
pub const HEARTBEAT: Duration = Duration::from_secs(2);
/// Time between two progress reports.
pub const REPORT_EVERY: Duration = Duration::from_secs(1);
/// The acting snapshot beside the checkpoint (`tcl eval` loads it).
pub const ACTING_FILE: &str = "acting.bin";
/// The same snapshot for Python (`actor/py/load_policy.py`).
pub const ACTING_SAFETENSORS: &str = "acting.safetensors";

/// Everything the learner process needs to run.
#[derive(Debug, Clone)]
pub struct ServerOptions {
    pub plan: Plan,
    pub run_id: String,
    /// Restored from when it holds a checkpoint; written every
    /// `learner.checkpoint_every` updates and at stop.
    pub checkpoint_dir: Option<PathBuf>,
    /// Offline algorithms: the dataset's observation mean and std (std +
    /// 1e-3), set into a fresh learner (a restored one has its own).
    pub obs_stats: Option<(Vec<f32>, Vec<f32>)>,
}

/// What a run of the loop did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Summary {
    /// Updates of the learner at the start (restored) and at the end.
    pub restored_updates: u64,
    pub updates: u64,
    /// The last published snapshot version.
    pub version: u64,
}

/// Publishes snapshots under versions that only grow.
struct Snapshots {
    publisher: ParamsPublisher,
    versions: Versions,
    source: SnapshotSource,
    version: u64,
    last: Instant,
}

impl Snapshots {
    fn publish(&mut self, l: &Learner, m: &LearnerMetrics) -> Result<()> {
        self.version = self.versions.take()?;
        self.publisher.publish(self.version, l.updates(), &l.acting_snapshot(self.source))?;
        self.last = Instant::now();
        m.snapshot_version.set(self.version as i64);
        Ok(())
    }
}

fn save(opts: &ServerOptions, l: &Learner, s: &Snapshots) -> Result<()> {
    if let Some(dir) = &opts.checkpoint_dir {
        l.save_checkpoint(dir)?;
        let params = l.acting_snapshot(s.source);
        let hash = l.acting_layout_hash();
        acting_file::save(&dir.join(ACTING_FILE), hash, s.version, l.updates(), &params)?;
        let meta = acting_file::acting_metadata(&opts.plan.config.learner, &opts.plan.spec, s.version, l.updates(), hash);
        acting_file::save_safetensors(&dir.join(ACTING_SAFETENSORS), &l.acting_layout(), &params, &meta)?;
    }
    Ok(())
}

fn update_report(l: &Learner, version: u64, updates_per_s: f64, s: &UpdateStats) -> Report {
    Report::Update(UpdateReport {
        updates: l.updates(),
        version,
        updates_per_s,
        critic: s.critic_loss as f64,
        actor: s.actor_loss as f64,
        info_nce: s.info_nce as f64,
        nce_acc: s.info_nce_accuracy as f64,
        reg: s.regularizer as f64,
        q: s.q1_mean as f64,
        q2: s.q2_mean as f64,
        target: s.target_mean as f64,
        tcl: s.tcl_loss as f64,
        bc_lambda: s.bc_lambda as f64,
        temperature: s.temperature as f64,
        entropy: s.entropy as f64,
        approx_kl: s.approx_kl as f64,
        clip_fraction: s.clip_fraction as f64,
        grad_encoder: s.grad_norm_encoder as f64,
        grad_critic: s.grad_norm_critic as f64,
        grad_actor: s.grad_norm_actor as f64,
    })
}

/// The oldest version among `published` (version, updates at publish) whose
/// policy is at most `max_lag` updates behind `updates`; older entries are
/// forgotten (the list keeps the newest).
fn min_fresh_version(published: &mut VecDeque<(u64, u64)>, updates: u64, max_lag: u64) -> u64 {
    // The newest stays: it is the policy actors act with now.
    while published.len() > 1 && published[0].1 + max_lag < updates {
        published.pop_front();
    }
    published.front().map(|&(v, _)| v).unwrap_or(0)
}

/// Runs the learner until `stop` or `learner.max_updates`; `say` gets the
/// process's human-readable notes (restored from, stopped at).
pub fn run(
    opts: &ServerOptions,
    metrics: &LearnerMetrics,
    stop: &AtomicBool,
    mut report: impl FnMut(&Report),
    mut say: impl FnMut(&str),
) -> Result<Summary> {
    let cfg = &opts.plan.config;
    let lc = &cfg.learner;
    let device = device_from_config(lc)?;
    let mut l = Learner::new(cfg, &opts.plan.spec, device, cfg.run.seed)?;
    // One learner writes a checkpoint directory at a time (a resumed run's
    // new learner waits, by restarts, for a killed launch's old one to go).
    let _dir_lock = match &opts.checkpoint_dir {
        Some(dir) => {
            std::fs::create_dir_all(dir).map_err(|source| crate::LearnerError::Io { path: dir.clone(), source })?;
            Some(proto::transport::RoleLock::at(&dir.join(".learner.lock"), &format!("learner checkpoint {}", dir.display()))?)
        }
        None => None,
    };
    if let Some(dir) = &opts.checkpoint_dir {
        if Learner::has_checkpoint(dir) {
            let r = l.load_checkpoint(dir)?;
            if let Some(why) = &r.skipped {
                say(&format!("the newest checkpoint generation is unusable ({why}); using the previous one"));
            }
            say(&format!("restored at {} updates from {}", r.updates, r.manifest.display()));
        }
    }
    let p = l.precision();
    say(&format!("precision {} ({})", p.precision, p.why));
    if let Some(w) = &p.warning {
        say(&format!("warning: {w}"));
    }
    let restored_updates = l.updates();
    if let (0, Some((mean, std))) = (restored_updates, &opts.obs_stats) {
        l.set_obs_normalisation(mean, std)?;
        say(&format!("observations normalised by the dataset's statistics (mean {mean:.3?}, std {std:.3?})"));
    }
    let layout = opts.plan.batch_layout();
    let t = Transport::open(&opts.run_id, "learner", opts.plan.sizing())?;
    let mut rx = t.batch_receiver(layout, cfg.replay.prefetch)?;
    let source = lc.snapshot_source;
    let snapshot = l.acting_snapshot(source);
    let hash = l.acting_layout_hash();
    say(&format!("{} on {device:?}, snapshots of {} floats, layout {hash:#018x}", lc.algo, snapshot.len()));
    let snapshot_every = lc.snapshot_every as u64;
    let mut snaps = Snapshots {
        publisher: t.params_publisher(snapshot.len(), hash)?,
        versions: Versions::open(opts.checkpoint_dir.as_deref(), 1 + l.updates() / snapshot_every)?,
        source,
        version: 0,
        last: Instant::now(),
    };
    snaps.publish(&l, metrics)?;
    // On-policy: (version, updates) of recent snapshots, so the replay can
    // drop episodes acted more than max_policy_lag updates ago.
    let mut published: VecDeque<(u64, u64)> = VecDeque::from([(snaps.version, l.updates())]);
    let (mut last_report, mut last_updates) = (Instant::now(), l.updates());
    let mut last_stats = None;
    let mut said_scale = false;
    while !stop.load(Ordering::Relaxed) && (lc.max_updates == 0 || l.updates() < lc.max_updates) {
        let wait = Instant::now();
        let got = rx.recv_with(Duration::from_millis(50), |_, p| Batch::from_payload(&layout, p))?;
        metrics.batch_wait_seconds.inc_by(wait.elapsed().as_secs_f64());
        let Some(batch) = got else {
            snaps.publisher.maintain()?;
            if snaps.last.elapsed() >= HEARTBEAT {
                snaps.publish(&l, metrics)?;
            }
            continue;
        };
        let stats = l.update(&batch?.to_device(device))?;
        if !said_scale {
            if let Some(scale) = l.fitted_delta_scale() {
                let scale: Vec<String> = scale.iter().map(|v| format!("{v:.2e}")).collect();
                say(&format!("memory deltas: observation changes scaled by [{}] (their RMS in the first batch with two steps of an episode, or the checkpoint's)", scale.join(", ")));
                said_scale = true;
            }
        }
        metrics.updates.inc();
        last_stats = Some(stats);
        if l.updates() % snapshot_every == 0 || snaps.last.elapsed() >= HEARTBEAT {
            snaps.publish(&l, metrics)?;
            if lc.algo.on_policy() {
                published.push_back((snaps.version, l.updates()));
                rx.set_min_policy_version(min_fresh_version(&mut published, l.updates(), lc.max_policy_lag));
            }
        }
        if lc.checkpoint_every > 0 && l.updates() % lc.checkpoint_every as u64 == 0 {
            // A failed periodic checkpoint keeps the previous generation and
            // training going; the one at shutdown reports its error.
            if let Err(e) = save(opts, &l, &snaps) {
                metrics.checkpoint_errors.inc();
                say(&format!("checkpoint at {} updates failed, the previous one kept: {e}", l.updates()));
            }
        }
        if last_report.elapsed() >= REPORT_EVERY {
            let rate = (l.updates() - last_updates) as f64 / last_report.elapsed().as_secs_f64();
            (last_report, last_updates) = (Instant::now(), l.updates());
            metrics.updates_per_second.set(rate);
            crate::metrics::record(metrics, &stats);
            report(&update_report(&l, snaps.version, rate, &stats));
        }
    }
    // The budget's last update is published too (an offline run's
    // evaluator evaluates it), whether or not snapshot_every divides it.
    if lc.max_updates > 0 && l.updates() >= lc.max_updates && l.updates() % snapshot_every != 0 {
        snaps.publish(&l, metrics)?;
    }
    save(opts, &l, &snaps)?;
    if let Some(s) = last_stats {
        report(&update_report(&l, snaps.version, 0.0, &s));
    }
    say(&format!("stopped at {} updates, snapshot version {}", l.updates(), snaps.version));
    Ok(Summary { restored_updates, updates: l.updates(), version: snaps.version })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fresh_versions_are_those_at_most_max_lag_updates_behind() {
        // Versions 1 and 2 published at update 0 (2: a heartbeat, same
        // weights), 3 at update 5, 4 at update 9.
        let mut p: VecDeque<(u64, u64)> = [(1, 0), (2, 0), (3, 5), (4, 9)].into();
        assert_eq!(min_fresh_version(&mut p.clone(), 4, 4), 1, "updates 0 is 4 behind 4: fresh");
        assert_eq!(min_fresh_version(&mut p.clone(), 5, 4), 3, "updates 0 is 5 behind: versions 1, 2 stale");
        assert_eq!(min_fresh_version(&mut p, 30, 4), 4, "the newest stays fresh");
        assert_eq!(p.len(), 1);
    }
}
