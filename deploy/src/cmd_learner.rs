//! `tcl learner`: the learner process — consumes replay batches, runs the
//! TD3+TCL updates, publishes acting snapshots every
//! `learner.snapshot_every` updates, checkpoints for resume. Prints a
//! report line (`update ...`) about once a second on stdout.

use crate::policy::save_acting;
use crate::serve;
use anyhow::{Context, Result};
use learner::{Batch, BatchSlices, Learner, SnapshotSource};
use prometheus_client::metrics::{counter::Counter, gauge::Gauge};
use proto::transport::{Sizing, Transport};
use proto::wire::BatchLayout;
use proto::Config;
use std::io::Write;
use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct LearnerCmd {
    #[arg(long)]
    config: PathBuf,
    #[arg(long)]
    run_id: String,
    /// Directory of the learner checkpoint: restored from when present,
    /// written every learner.checkpoint_every updates and at shutdown.
    #[arg(long)]
    checkpoint_dir: Option<PathBuf>,
    /// Port of /metrics (default: metrics.base_port + 2; 0 = off).
    #[arg(long)]
    metrics_port: Option<u16>,
}

type GaugeF = Gauge<f64, AtomicU64>;

/// Longest time between two published snapshots, also while idle.
const HEARTBEAT: Duration = Duration::from_secs(2);

/// Versions a learner reserves at a time in its checkpoint directory.
const VERSION_BLOCK: u64 = 1000;
/// The file that holds the reserved versions' end.
pub const VERSIONS_FILE: &str = "versions";

/// Snapshot versions that only grow, also across a learner crash: actors
/// adopt only a version above the one they hold, and a learner restored
/// from an older checkpoint has lost count of what it published since. So
/// versions are reserved in blocks, their end written to `versions` next to
/// the checkpoint before any of them is used; a restarted learner starts
/// past the last reserved block.
struct Versions {
    path: Option<PathBuf>,
    next: u64,
    reserved: u64,
}

impl Versions {
    /// Starts at `floor` or past what an earlier learner of this run reserved.
    fn open(dir: Option<&std::path::Path>, floor: u64) -> Result<Versions> {
        let path = dir.map(|d| d.join(VERSIONS_FILE));
        let reserved = match &path {
            Some(p) if p.exists() => {
                let text = std::fs::read_to_string(p).with_context(|| format!("read {}", p.display()))?;
                text.trim().parse::<u64>().with_context(|| format!("{}: {:?} is not a version count", p.display(), text.trim()))?
            }
            _ => 0,
        };
        Ok(Versions { path, next: floor.max(reserved), reserved })
    }

    /// The next version (reserving a new block first when needed).
    fn take(&mut self) -> Result<u64> {
        let v = self.next;
        if v >= self.reserved {
            self.reserved = v + VERSION_BLOCK;
            if let Some(p) = &self.path {
                let tmp = p.with_extension("tmp");
                std::fs::write(&tmp, format!("{}\n", self.reserved)).with_context(|| format!("write {}", tmp.display()))?;
                std::fs::rename(&tmp, p).with_context(|| format!("write {}", p.display()))?;
            }
        }
        self.next += 1;
        Ok(v)
    }
}

/// The learner's Prometheus metrics.
#[derive(Default)]
struct Metrics {
    updates: Counter,
    version: Gauge,
    updates_per_s: GaugeF,
    batch_wait_seconds: Counter<f64, AtomicU64>,
    critic_loss: GaugeF,
    actor_loss: GaugeF,
    info_nce: GaugeF,
    info_nce_accuracy: GaugeF,
    regularizer: GaugeF,
    q_mean: GaugeF,
    grad_norm_encoder: GaugeF,
    grad_norm_critic: GaugeF,
    grad_norm_actor: GaugeF,
}

impl Metrics {
    fn register(r: &mut prometheus_client::registry::Registry) -> Metrics {
        let m = Metrics::default();
        let r = r.sub_registry_with_prefix("tcl_learner");
        r.register("updates", "Updates done", m.updates.clone());
        r.register("snapshot_version", "Version of the last published snapshot", m.version.clone());
        r.register("updates_per_second", "Updates per second (last second)", m.updates_per_s.clone());
        r.register("batch_wait_seconds", "Time spent waiting for replay batches", m.batch_wait_seconds.clone());
        r.register("critic_loss", "Critic loss (1), both critics", m.critic_loss.clone());
        r.register("actor_loss", "Actor loss (3)", m.actor_loss.clone());
        r.register("info_nce", "InfoNCE loss (5)", m.info_nce.clone());
        r.register("info_nce_accuracy", "InfoNCE top-1 accuracy", m.info_nce_accuracy.clone());
        r.register("regularizer", "Regulariser (6)", m.regularizer.clone());
        r.register("q_mean", "Mean Q1 on batch actions", m.q_mean.clone());
        r.register("grad_norm_encoder", "Gradient norm of the encoders", m.grad_norm_encoder.clone());
        r.register("grad_norm_critic", "Gradient norm of the critics", m.grad_norm_critic.clone());
        r.register("grad_norm_actor", "Gradient norm of the actor", m.grad_norm_actor.clone());
        m
    }
}

fn batch_from(layout: &BatchLayout, p: &[f32]) -> learner::Result<Batch> {
    let s = |name| &p[layout.range(name)];
    Batch::from_slices(
        layout.n as i64,
        layout.t as i64,
        layout.obs_dim as i64,
        layout.act_dim as i64,
        BatchSlices {
            obs: s("obs"),
            action: s("action"),
            prev_action: s("prev_action"),
            reward: s("reward"),
            terminated: s("terminated"),
            truncated: s("truncated"),
            mask: s("mask"),
            first: s("first"),
        },
    )
}

impl LearnerCmd {
    pub fn run(self) -> Result<()> {
        let cfg = Config::from_file(&self.config)?;
        let stop = serve::stop_flag();
        tch::set_num_threads(cfg.learner.threads as i32);
        let spec = actor::make_env(&cfg.env.task, &actor::EnvOptions::from_config(&cfg.env))?.spec().clone();
        let device = learner::device_from_config(&cfg.learner)?;
        let mut l = Learner::new(&cfg, &spec, device, cfg.run.seed)?;
        if let Some(dir) = &self.checkpoint_dir {
            if dir.join(learner::checkpoint::MANIFEST_FILE).exists() {
                l.load_checkpoint(dir).with_context(|| format!("restore the learner from {}", dir.display()))?;
                eprintln!("learner: restored at {} updates from {}", l.updates(), dir.display());
            }
        }
        let source = SnapshotSource::parse(&cfg.learner.snapshot_source)?;
        let layout = BatchLayout { n: cfg.learner.batch_size, t: cfg.replay.burn_in + cfg.learner.l1 + cfg.learner.l2, obs_dim: spec.obs_dim(), act_dim: spec.action_dim };
        let t = Transport::open(&self.run_id, "learner", Sizing::from_config(&cfg))?;
        let mut rx = t.batch_receiver(layout, cfg.replay.prefetch)?;
        let hash = l.acting_layout_hash();
        let snapshot = l.acting_snapshot(source);
        let publisher = t.params_publisher(snapshot.len(), hash)?;
        eprintln!("learner: {} on {device:?}, snapshots of {} floats, layout {hash:#018x}", cfg.learner.algo, snapshot.len());
        let mut versions = Versions::open(self.checkpoint_dir.as_deref(), 1 + l.updates() / cfg.learner.snapshot_every as u64)?;
        let mut version = versions.take()?;
        publisher.publish(version, l.updates(), &snapshot)?;
        let mut registry = prometheus_client::registry::Registry::default();
        let m = Metrics::register(&mut registry);
        m.version.set(version as i64);
        let port = self.metrics_port.unwrap_or(if cfg.metrics.enabled { cfg.metrics.base_port + 2 } else { 0 });
        serve::serve_metrics(registry, port)?;
        let save = |l: &Learner, version: u64| -> Result<()> {
            if let Some(dir) = &self.checkpoint_dir {
                l.save_checkpoint(dir)?;
                save_acting(&dir.join("acting.bin"), hash, version, l.updates(), &l.acting_snapshot(source))?;
            }
            Ok(())
        };
        let mut out = std::io::stdout();
        let (mut last_report, mut last_updates) = (Instant::now(), l.updates());
        let mut last_stats = None;
        let max_updates = cfg.learner.max_updates;
        let mut last_publish = Instant::now();
        while !stop.load(Ordering::Relaxed) && (max_updates == 0 || l.updates() < max_updates) {
            let wait = Instant::now();
            let got = rx.recv_with(Duration::from_millis(50), |_, p| batch_from(&layout, p))?;
            let Some(batch) = got else {
                m.batch_wait_seconds.inc_by(wait.elapsed().as_secs_f64());
                publisher.maintain()?;
                if last_publish.elapsed() >= HEARTBEAT {
                    // Idle (waiting for data): a new version of the same
                    // weights tells hardware actors' watchdogs the learner lives.
                    version = versions.take()?;
                    publisher.publish(version, l.updates(), &l.acting_snapshot(source))?;
                    last_publish = Instant::now();
                    m.version.set(version as i64);
                }
                continue;
            };
            m.batch_wait_seconds.inc_by(wait.elapsed().as_secs_f64());
            let stats = l.update(&batch?.to_device(device))?;
            m.updates.inc();
            last_stats = Some(stats);
            if l.updates() % cfg.learner.snapshot_every as u64 == 0 || last_publish.elapsed() >= HEARTBEAT {
                version = versions.take()?;
                publisher.publish(version, l.updates(), &l.acting_snapshot(source))?;
                last_publish = Instant::now();
                m.version.set(version as i64);
            }
            if cfg.learner.checkpoint_every > 0 && l.updates() % cfg.learner.checkpoint_every as u64 == 0 {
                save(&l, version)?;
            }
            if last_report.elapsed() >= Duration::from_secs(1) {
                let rate = (l.updates() - last_updates) as f64 / last_report.elapsed().as_secs_f64();
                (last_report, last_updates) = (Instant::now(), l.updates());
                m.updates_per_s.set(rate);
                let s = stats;
                for (g, v) in [
                    (&m.critic_loss, s.critic_loss),
                    (&m.actor_loss, s.actor_loss),
                    (&m.info_nce, s.info_nce),
                    (&m.info_nce_accuracy, s.info_nce_accuracy),
                    (&m.regularizer, s.regularizer),
                    (&m.q_mean, s.q1_mean),
                    (&m.grad_norm_encoder, s.grad_norm_encoder),
                    (&m.grad_norm_critic, s.grad_norm_critic),
                    (&m.grad_norm_actor, s.grad_norm_actor),
                ] {
                    if v.is_finite() {
                        g.set(v as f64);
                    }
                }
                let _ = writeln!(
                    out,
                    "update updates={} version={version} updates_per_s={rate:.2} critic={:.5} actor={:.5} info_nce={:.5} nce_acc={:.4} reg={:.6} q={:.3}",
                    l.updates(), s.critic_loss, s.actor_loss, s.info_nce, s.info_nce_accuracy, s.regularizer, s.q1_mean
                );
                let _ = out.flush();
            }
        }
        save(&l, version)?;
        if let Some(s) = last_stats {
            let _ = writeln!(out, "update updates={} version={version} updates_per_s=0 critic={:.5}", l.updates(), s.critic_loss);
        }
        eprintln!("learner: stopped at {} updates, snapshot version {version}", l.updates());
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn versions_grow_across_a_restart_that_lost_count() {
        let dir = std::env::temp_dir().join(format!("tcl-versions-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let mut v = Versions::open(Some(&dir), 1).unwrap();
        let first: Vec<u64> = (0..1500).map(|_| v.take().unwrap()).collect();
        assert_eq!((first[0], first[1499]), (1, 1500));
        // A crash: the restarted learner's checkpoint says version 40.
        let mut v = Versions::open(Some(&dir), 40).unwrap();
        assert!(v.take().unwrap() > 1500, "no version of the crashed learner is reused");
        // A checkpoint ahead of the reservation wins.
        let mut v = Versions::open(Some(&dir), 10_000).unwrap();
        assert_eq!(v.take().unwrap(), 10_000);
        std::fs::write(dir.join(VERSIONS_FILE), "x").unwrap();
        let e = Versions::open(Some(&dir), 1).err().unwrap();
        assert!(format!("{e:#}").contains("is not a version count"), "{e:#}");
        let mut v = Versions::open(None, 7).unwrap();
        assert_eq!((v.take().unwrap(), v.take().unwrap()), (7, 8));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
