//! `tcl bench learner`: milliseconds per learner update (CPU or CUDA), this
//! project's learner (bf16 and f32, `--precision`) against the same TD3+TCL update written in
//! PyTorch (`learner/bench/reference.py`), side by side in one run: per
//! thread count, `rounds` alternating runs of each side (a fresh learner,
//! a fresh Python process), min and median over rounds of the mean of
//! `iters` updates. The PyTorch rows are the strongest plain versions a
//! user would write: fused `nn.LSTM` in f32 and under
//! `torch.autocast(bf16)`, and the `nn.LSTMCell` loop that handles resets.
//! Network sizes are the pen-touch config's (hidden 256, z 64, LSTM 128,
//! d_q = d_k = 64) for every task unless `--config` names a run config; the task gives the observation and action
//! sizes (and the CNN encoders for pixels, which the reference lacks).

use anyhow::{Context, Result};
use learner::bench::{update_ms, UpdateTiming};
use proto::config::Precision;

/// The PyTorch references that can run.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum Reference {
    /// Fused nn.LSTM, f32.
    Fused,
    /// Fused nn.LSTM under torch.autocast("cpu", dtype=torch.bfloat16).
    Autocast,
    /// The nn.LSTMCell loop with resets, f32.
    Cell,
}

impl Reference {
    fn args(self) -> &'static [&'static str] {
        match self {
            Reference::Fused => &["--lstm-impl", "fused"],
            Reference::Autocast => &["--lstm-impl", "fused", "--autocast"],
            Reference::Cell => &["--lstm-impl", "cell"],
        }
    }
    fn name(self) -> &'static str {
        match self {
            Reference::Fused => "pytorch nn.LSTM f32",
            Reference::Autocast => "pytorch nn.LSTM autocast-bf16",
            Reference::Cell => "pytorch LSTMCell loop f32",
        }
    }
}

#[derive(clap::Args)]
pub struct LearnerBench {
    /// Task whose observation and action sizes are used.
    #[arg(long, default_value = "pen-touch")]
    task: String,
    #[arg(long, default_value = "td3-tcl")]
    algo: String,
    /// Take task, algorithm, batch, window and network sizes from this run
    /// config instead (flags given beside it still apply).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
    /// Windows per batch [default: 256, or the config's].
    #[arg(long)]
    batch: Option<usize>,
    /// [default: 16, or the config's]
    #[arg(long)]
    l1: Option<usize>,
    /// [default: 16, or the config's]
    #[arg(long)]
    l2: Option<usize>,
    /// Torch threads (comma-separated list).
    #[arg(long, value_delimiter = ',', default_value = "2")]
    threads: Vec<usize>,
    /// Updates timed per run (after 3 warm-up updates).
    #[arg(long, default_value_t = 5)]
    iters: usize,
    /// Alternating runs per side.
    #[arg(long, default_value_t = 3)]
    rounds: usize,
    /// PyTorch references to run beside (comma-separated; none with --no-reference).
    #[arg(long, value_enum, value_delimiter = ',', default_value = "fused,autocast")]
    reference: Vec<Reference>,
    #[arg(long)]
    no_reference: bool,
    /// Where both sides run (cuda: batches from pinned host memory; the
    /// reference on the same GPU).
    #[arg(long, default_value = "cpu")]
    device: proto::config::Device,
    /// This learner's precisions (comma-separated); the first is the one
    /// the last column compares.
    #[arg(long, value_delimiter = ',', default_value = "bf16,f32")]
    precision: Vec<proto::config::Precision>,
}

/// One run of a PyTorch reference: mean (wall, cpu) ms per update.
fn reference(r: Reference, obs: usize, act: usize, threads: usize, iters: usize, cfg: &proto::config::Learner) -> Result<UpdateTiming> {
    let device = cfg.device.to_string();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../learner/bench/reference.py");
    let n = |x: usize| x.to_string();
    let (o, a, t, i) = (n(obs), n(act), n(threads), n(iters));
    let (b, l1, l2, h) = (n(cfg.batch_size), n(cfg.l1), n(cfg.l2), n(cfg.hidden));
    let (z, lstm, dq, dk, pd) = (n(cfg.z_dim), n(cfg.lstm_hidden), n(cfg.d_q), n(cfg.d_k), n(cfg.policy_delay));
    let mut args = vec!["--obs", &o, "--act", &a, "--threads", &t, "--iters", &i, "--batch", &b, "--l1", &l1, "--l2", &l2];
    args.extend(["--hidden", &h, "--z", &z, "--lstm", &lstm, "--d_q", &dq, "--d_k", &dk, "--policy_delay", &pd]);
    args.extend(r.args());
    args.extend(["--device", &device]);
    let out = actor::python::run_file(&script, &args).context("the PyTorch reference")?;
    let v: serde_json::Value = serde_json::from_str(&out).context("the reference's JSON line")?;
    let field = |k: &str| v[k].as_f64().with_context(|| format!("no {k} in {v}"));
    if v["lstm_in_f32"].as_bool() == Some(true) {
        eprintln!("# note: {}: oneDNN has no bf16 LSTM on this CPU, so its nn.LSTM ran in f32 (the rest under autocast)", r.name());
    }
    Ok(UpdateTiming { wall_ms: field("wall_ms")?, cpu_ms: field("cpu_ms")? })
}

fn min_median(mut v: Vec<f64>) -> (f64, f64) {
    v.sort_by(f64::total_cmp);
    (v[0], v[v.len() / 2])
}

impl LearnerBench {
    pub fn run(self) -> Result<()> {
        let (mut cfg, task) = match &self.config {
            Some(path) => {
                let cfg = proto::Config::from_file(path)?;
                let task = cfg.env.task.to_string();
                (cfg, task)
            }
            None => {
                let mut cfg = proto::Config::default();
                cfg.apply_override(&format!("learner.algo={}", self.algo))?;
                let l = &mut cfg.learner;
                (l.batch_size, l.l1, l.l2) = (256, 16, 16);
                (l.hidden, l.z_dim, l.lstm_hidden, l.d_q, l.d_k) = (256, 64, 128, 64, 64);
                (cfg, self.task.clone())
            }
        };
        let l = &mut cfg.learner;
        l.batch_size = self.batch.unwrap_or(l.batch_size);
        l.l1 = self.l1.unwrap_or(l.l1);
        l.l2 = self.l2.unwrap_or(l.l2);
        cfg.replay.burn_in = 0;
        cfg.learner.device = self.device;
        let spec = actor::task_spec(&task, &actor::EnvOptions::default())?;
        let (obs, act) = (spec.obs_dim(), spec.action_dim);
        let image = obs == 3 * 64 * 64;
        // The reference is TD3+TCL with MLP encoders only.
        let refs: Vec<Reference> = if self.no_reference || image || cfg.learner.algo != proto::config::Algo::Td3Tcl { vec![] } else { self.reference.clone() };
        let c = &cfg.learner;
        println!(
            "# tcl bench learner: {} on {} (obs {obs}, action {act}{}), batch {} x {}+{}, hidden {}, z {}, LSTM {}, d_q {}, d_k {}; {} updates per run, {} rounds",
            c.algo,
            task,
            if image { ", CNN encoders" } else { "" },
            c.batch_size,
            c.l1,
            c.l2,
            c.hidden,
            c.z_dim,
            c.lstm_hidden,
            c.d_q,
            c.d_k,
            self.iters,
            self.rounds
        );
        if refs.is_empty() && !self.no_reference {
            println!("# no PyTorch reference for this case (it has TD3+TCL with MLP encoders only)");
        }
        let precisions: Vec<Precision> = if self.precision.is_empty() { vec![Precision::F32] } else { self.precision.clone() };
        let cpu = learner::precision::cpu_bf16();
        let resolved: Vec<Precision> = precisions
            .iter()
            .map(|&p| {
                let r = learner::precision::resolve(p, self.device, &cpu);
                if let Some(w) = &r.warning {
                    println!("# warning: {w}");
                }
                r.precision
            })
            .collect();
        println!("# on {}; {}; `auto` resolves to {}", self.device, cpu.why, learner::precision::resolve(Precision::Auto, self.device, &cpu).precision);
        println!("| side | threads | wall ms/update (min / median) | cpu ms/update (min / median) | tcl learner {} / this side, wall (min) |", resolved[0]);
        println!("|---|---|---|---|---|");
        for &threads in &self.threads {
            cfg.learner.threads = threads;
            tch::set_num_threads(threads as i32);
            let mut rust: Vec<Vec<UpdateTiming>> = vec![vec![]; resolved.len()];
            let mut torch: Vec<Vec<UpdateTiming>> = vec![vec![]; refs.len()];
            for _ in 0..self.rounds.max(1) {
                for (k, &p) in resolved.iter().enumerate() {
                    cfg.learner.precision = p;
                    rust[k].push(update_ms(&cfg, &spec, 3, self.iters)?);
                }
                for (k, &r) in refs.iter().enumerate() {
                    torch[k].push(reference(r, obs, act, threads, self.iters, &cfg.learner)?);
                }
            }
            let rows = resolved
                .iter()
                .map(|p| format!("tcl learner {p}"))
                .zip(&rust)
                .chain(refs.iter().map(|r| r.name().to_string()).zip(&torch));
            let first = min_median(rust[0].iter().map(|t| t.wall_ms).collect()).0;
            for (name, times) in rows {
                let (w, wm) = min_median(times.iter().map(|t| t.wall_ms).collect());
                let (c, cm) = min_median(times.iter().map(|t| t.cpu_ms).collect());
                println!("| {name} | {threads} | {w:.1} / {wm:.1} | {c:.1} / {cm:.1} | {:.2} |", first / w);
            }
        }
        Ok(())
    }
}
