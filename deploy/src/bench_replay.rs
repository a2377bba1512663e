//! `tcl bench replay`: the sequence store's insert rate and the sampler's
//! batch rate at pen-touch sizes (obs 51, action 24), N windows of T steps.

use anyhow::Result;
use proto::rng::Rng;
use proto::wire::{flags, BatchLayout, TransitionHeader};
use replay::{sample, Dims, SequenceStore};
use proto::transport::Mark;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct ReplayBench {
    /// Store capacity in transitions.
    #[arg(long, default_value_t = 1_000_000)]
    capacity: usize,
    #[arg(long, default_value_t = 51)]
    obs: usize,
    #[arg(long, default_value_t = 24)]
    act: usize,
    /// Windows per batch.
    #[arg(long, default_value_t = 256)]
    n: usize,
    /// Steps per window (L1 + L2).
    #[arg(long, default_value_t = 32)]
    t: usize,
    /// Batches sampled.
    #[arg(long, default_value_t = 200)]
    batches: usize,
    /// Skip timing the dataset formats (writes and reads the full store
    /// under the temp dir otherwise).
    #[arg(long)]
    no_datasets: bool,
}

/// Size of a file, or of all files under a directory, in bytes.
fn disk_bytes(p: &std::path::Path) -> u64 {
    if p.is_dir() {
        std::fs::read_dir(p).map(|d| d.flatten().map(|e| disk_bytes(&e.path())).sum()).unwrap_or(0)
    } else {
        std::fs::metadata(p).map(|m| m.len()).unwrap_or(0)
    }
}

/// Export and load times of both dataset formats for `store`.
fn time_datasets(store: &SequenceStore) -> Result<()> {
    let dir = std::env::temp_dir().join(format!("tcl-bench-datasets-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir)?;
    let mib = |b: u64| b as f64 / (1 << 20) as f64;
    let tclr = dir.join("bench.tclr");
    let t = Instant::now();
    replay::checkpoint::save(&tclr, store, Default::default(), [0; 4], "bench")?;
    let save = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let back = replay::checkpoint::load(&tclr, None, None)?;
    let load = t.elapsed().as_secs_f64();
    println!("- tclr dataset: write {save:.2} s, load {load:.2} s, {:.0} MiB, {} transitions", mib(disk_bytes(&tclr)), back.store.len());
    drop(back);
    let spec = proto::spec::EnvSpec {
        name: "bench".into(),
        obs: vec![proto::spec::ObsField::new("x", store.dims().obs, -1.0, 1.0)],
        action_dim: store.dims().act,
        action_low: vec![-1.0; store.dims().act],
        action_high: vec![1.0; store.dims().act],
        max_episode_steps: 100,
        control_period_s: 0.01,
        info: vec![],
        privileged: vec![],
        init_state: vec![],
    };
    let minari = dir.join("bench-v0");
    let meta = replay::minari::ExportMeta { dataset_id: "tcl/bench-v0", spec: &spec, algorithm: "bench", description: "tcl bench replay" };
    let t = Instant::now();
    let sum = replay::minari::export(store, &minari, &meta)?;
    let save = t.elapsed().as_secs_f64();
    let t = Instant::now();
    let (back, _) = replay::minari::import(&minari, store.dims(), store.capacity())?;
    let load = t.elapsed().as_secs_f64();
    println!(
        "- Minari dataset: write {save:.2} s, load {load:.2} s, {:.0} MiB, {} episodes, {} steps ({} transitions with final observations)",
        mib(disk_bytes(&minari)),
        sum.episodes,
        sum.steps,
        back.len()
    );
    std::fs::remove_dir_all(&dir)?;
    Ok(())
}

/// Inserts `total` transitions of 4 interleaved actors (100-step episodes
/// with final-observation frames); `after` hears each insert's index and header.
fn insert_all(store: &mut SequenceStore, total: u64, obs: &[f32], act: &[f32], mut after: impl FnMut(u64, &TransitionHeader)) {
    let mut steps = [0u64; 4];
    let mut episodes = [0u64; 4];
    for k in 0..total {
        let a = (k % 4) as usize;
        let step = steps[a];
        let f = match step {
            0 => flags::FIRST,
            99 => flags::TRUNCATED,
            100 => flags::FINAL_OBS,
            _ => 0,
        };
        let h = TransitionHeader { actor: a as u32, sender: 1 + a as u64, episode: episodes[a], step, flags: f, reward: 1.0, ..Default::default() };
        let index = store.inserted();
        store.insert(&h, obs, act);
        after(index, &h);
        if step == 100 {
            steps[a] = 0;
            episodes[a] += 1;
        } else {
            steps[a] += 1;
        }
    }
}

impl ReplayBench {
    pub fn run(self) -> Result<()> {
        let dims = Dims { obs: self.obs, act: self.act };
        let mut store = SequenceStore::new(self.capacity, dims);
        let (obs, act) = (vec![0.5f32; self.obs], vec![0.1f32; self.act]);
        // 4 actors x 1 env, 100-step episodes with final-observation frames, interleaved.
        let total = self.capacity as u64 + self.capacity as u64 / 2; // wraps: eviction is measured too
        let start = Instant::now();
        insert_all(&mut store, total, &obs, &act, |_, _| {});
        let ins = start.elapsed().as_secs_f64();
        // The same with every insert logged and fsynced every 100 ms, as the replay server does.
        let dir = std::env::temp_dir().join(format!("tcl-bench-wal-{}", std::process::id()));
        std::fs::create_dir_all(&dir)?;
        let log = dir.join("bench.wal");
        let mut wal = replay::wal::Wal::start(&log, &[Mark::default(); 4], Duration::from_millis(100))?;
        let mut logged_store = SequenceStore::new(self.capacity, dims);
        let start = Instant::now();
        let mut syncs = 0u64;
        insert_all(&mut logged_store, total, &obs, &act, |index, h| {
            wal.append(index, Mark { sender: h.sender, next: index + 1 }, h, &obs, &act, &[]);
            if index % 256 == 0 && wal.sync_if_due().ok().flatten().is_some() {
                syncs += 1;
            }
        });
        wal.sync().map_err(anyhow::Error::msg)?;
        let logged = start.elapsed().as_secs_f64();
        let log_bytes = wal.bytes();
        drop(wal);
        let _ = std::fs::remove_dir_all(&dir);
        let layout = BatchLayout { n: self.n, t: self.t, obs_dim: self.obs, act_dim: self.act, state_dim: 0 };
        let mut out = vec![0.0f32; layout.len()];
        let mut rng = Rng::seed_from(1);
        let start = Instant::now();
        for _ in 0..self.batches {
            sample::sample_batch(&store, &mut rng, &layout, &mut out, sample::Starts::Anywhere);
        }
        let smp = start.elapsed().as_secs_f64();
        println!("# tcl bench replay: obs {} + action {}, capacity {}", self.obs, self.act, self.capacity);
        println!("- inserts: {:.0}/s ({} transitions incl. {} evictions, {:.2} s)", total as f64 / ins, total, total - self.capacity as u64, ins);
        println!(
            "- inserts with the insert log: {:.0}/s ({:.0} MiB/s to the log, {syncs} fsyncs at 100 ms, {:.2} s)",
            total as f64 / logged,
            log_bytes as f64 / (1 << 20) as f64 / logged,
            logged
        );
        println!(
            "- sampling: {:.1} batches/s of N={} x T={} ({:.0} window steps/s, {:.2} MiB per batch)",
            self.batches as f64 / smp,
            self.n,
            self.t,
            (self.batches * self.n * self.t) as f64 / smp,
            layout.len() as f64 * 4.0 / (1 << 20) as f64
        );
        println!(
            "- memory: {:.1} MiB for {} transitions ({} bytes each)",
            store.memory_bytes() as f64 / (1 << 20) as f64,
            self.capacity,
            SequenceStore::bytes_per_transition(dims, 0)
        );
        if !self.no_datasets {
            time_datasets(&store)?;
        }
        Ok(())
    }
}
