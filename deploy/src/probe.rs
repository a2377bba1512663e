//! `tcl probe`: the latent-state probe of the paper's Fig. 6. For each run,
//! its policy (with the run's exploration noise) collects training and
//! held-out rollouts; a four-layer MLP learns the privileged state of the
//! task (pen: object pose; pendulum: angle and velocity) from the policy's
//! memory h_t, and, as the control, from the observation o_t alone. R² on
//! the held-out rollouts says how much of the hidden state the memory holds
//! beyond what the observation shows.

use crate::report::load_policy;
use actor::acting::{visit_rollouts, Visit};
use anyhow::{bail, Context, Result};
use learner::latent_probe::{fit_probe, ProbeData, ProbeOptions, ProbeScore};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ProbeCmd {
    /// Run directories (or acting snapshots) of td3-tcl or td3-lstm runs.
    #[arg(required = true)]
    runs: Vec<PathBuf>,
    /// Env steps of training rollouts per run.
    #[arg(long, default_value_t = 50_000)]
    train_steps: u64,
    /// Env steps of held-out rollouts per run (other episode seeds).
    #[arg(long, default_value_t = 10_000)]
    test_steps: u64,
    /// Passes of the probe over its training pairs.
    #[arg(long, default_value_t = 30)]
    epochs: usize,
    /// Width of the probe's hidden layers.
    #[arg(long, default_value_t = 256)]
    hidden: i64,
    /// Seed of the rollouts and the probe.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Exploration noise during the rollouts; default: the run's actor.expl_noise.
    #[arg(long)]
    noise: Option<f64>,
    /// Torch threads.
    #[arg(long, default_value_t = 2)]
    threads: i32,
    /// Also write the table as CSV here.
    #[arg(long)]
    csv: Option<PathBuf>,
}

/// Pairs (memory -> privileged) and (observation -> privileged) of rollouts.
struct Collected {
    memory: ProbeData,
    obs: ProbeData,
}

fn collect(l: &mut crate::report::Loaded, steps: u64, seed: u64, noise: f64) -> Result<Collected> {
    let spec = l.env.spec().clone();
    let y_dim = proto::spec::layout_dim(&spec.privileged);
    if y_dim == 0 {
        bail!("task {} reports no privileged state to probe for", l.task);
    }
    let mem_dim = l.cfg.learner.lstm_hidden;
    let mut c = Collected { memory: ProbeData::new(mem_dim, y_dim), obs: ProbeData::new(spec.obs_dim(), y_dim) };
    let mut err: Option<anyhow::Error> = None;
    visit_rollouts(&mut l.env, &mut l.policy, steps, seed, noise, |v: Visit<'_>| {
        if err.is_some() {
            return;
        }
        let Some(m) = v.memory else {
            err = Some(anyhow::anyhow!("the {} policy has no learned memory to probe", l.cfg.learner.algo));
            return;
        };
        let pushed = c.memory.push(&m, &v.info.privileged).and_then(|_| c.obs.push(v.obs, &v.info.privileged));
        if let Err(e) = pushed {
            err = Some(e.into());
        }
    })?;
    match err {
        Some(e) => Err(e),
        None => Ok(c),
    }
}

/// One run's scores: from the memory and from the observation.
pub struct RunProbe {
    pub run: PathBuf,
    pub algo: String,
    pub fields: Vec<String>,
    pub memory: ProbeScore,
    pub obs: ProbeScore,
}

/// Collects rollouts of `run`'s policy and fits both probes.
pub fn probe_run(run: &std::path::Path, cmd: &ProbeCmd) -> Result<RunProbe> {
    let mut l = load_policy(run, None, None, None)?;
    let noise = cmd.noise.unwrap_or(l.cfg.actor.expl_noise);
    let fields = proto::spec::component_names(&l.env.spec().privileged);
    let train = collect(&mut l, cmd.train_steps, cmd.seed, noise)?;
    // Held-out episodes: seeds far from the training ones.
    let test = collect(&mut l, cmd.test_steps, cmd.seed.wrapping_add(1 << 32), noise)?;
    let opts = ProbeOptions { hidden: cmd.hidden, epochs: cmd.epochs, seed: cmd.seed as i64, ..Default::default() };
    let memory = fit_probe(&train.memory, &test.memory, &opts).context("probe from the memory")?;
    let obs = fit_probe(&train.obs, &test.obs, &opts).context("probe from the observation")?;
    Ok(RunProbe { run: run.to_owned(), algo: l.cfg.learner.algo.clone(), fields, memory, obs })
}

impl ProbeCmd {
    pub fn run(self) -> Result<()> {
        tch::set_num_threads(self.threads);
        let mut table = String::new();
        let mut csv = String::new();
        let mut fields: Option<Vec<String>> = None;
        for run in &self.runs {
            let p = probe_run(run, &self).with_context(|| format!("probe {}", run.display()))?;
            match &fields {
                Some(f) if *f != p.fields => bail!("{} probes {:?}, the runs before it {:?}: probe one task at a time", run.display(), p.fields, f),
                _ => fields = Some(p.fields.clone()),
            }
            if table.is_empty() {
                writeln!(table, "| run | algo | input | {} | mean R² |", p.fields.iter().map(|f| format!("R² {f}")).collect::<Vec<_>>().join(" | "))?;
                writeln!(table, "|---|---|---|{}---|", "---|".repeat(p.fields.len()))?;
                writeln!(csv, "run,algo,input,{},mean_r2", p.fields.iter().map(|f| format!("r2_{f}")).collect::<Vec<_>>().join(","))?;
            }
            for (input, s) in [("memory h_t", &p.memory), ("observation o_t", &p.obs)] {
                let cells: Vec<String> = s.r2.iter().map(|r| format!("{r:.3}")).collect();
                writeln!(table, "| {} | {} | {input} | {} | {:.3} |", p.run.display(), p.algo, cells.join(" | "), s.mean_r2())?;
                writeln!(csv, "{},{},{},{},{:.4}", p.run.display(), p.algo, input.split(' ').next().unwrap(), cells.join(","), s.mean_r2())?;
            }
        }
        print!("{table}");
        if let Some(path) = &self.csv {
            std::fs::write(path, csv).with_context(|| format!("write {}", path.display()))?;
            println!("csv: {}", path.display());
        }
        Ok(())
    }
}
