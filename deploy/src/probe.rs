//! `tcl probe`: the latent-state probe of the paper's Fig. 6. For each run,
//! its policy (with the run's exploration noise) collects training and
//! held-out rollouts; a four-layer MLP learns the privileged state of the
//! task (pen: object pose; pendulum: angle and velocity) from the policy's
//! memory h_t, and, as the control, from the observation o_t alone. R² on
//! the held-out rollouts says how much of the hidden state the memory holds
//! beyond what the observation shows. A second control is the memory of
//! the same networks at their initialisation reading the same rollouts
//! ([`crate::shadow`]); beside each run, its policy's deterministic return
//! and success rate (a probe of a policy that fails its task says little).

use crate::eval::load_policy;
use crate::policy::TorchPolicy;
use crate::shadow::{self, Shadowed};
use actor::acting::{visit_rollouts, Visit};
use anyhow::{bail, Context, Result};
use learner::latent_probe::{fit_probe, ProbeData, ProbeOptions, ProbeScore};
use std::fmt::Write as _;
use std::path::PathBuf;

#[derive(clap::Args)]
pub struct ProbeCmd {
    /// Run directories, sweep cells (curves/<cell>/ with a kept policy) or
    /// acting snapshots of td3-tcl or td3-lstm runs.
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
    /// Also draw predicted against true state on the held-out rollouts
    /// (memory probe; a row per run, a panel per component) to this PNG.
    #[arg(long)]
    plot: Option<PathBuf>,
    /// Components drawn per run in the plot (the first ones).
    #[arg(long, default_value_t = 6)]
    plot_components: usize,
    /// Deterministic episodes of each run's policy for the table's return
    /// and success columns (the episodes `tcl eval` runs by default).
    #[arg(long, default_value_t = 20)]
    eval_episodes: usize,
}

/// Pairs (memory -> privileged), (untrained memory -> privileged) and
/// (observation -> privileged) of rollouts.
struct Collected {
    memory: ProbeData,
    untrained: ProbeData,
    obs: ProbeData,
}

fn collect(l: &mut crate::eval::Loaded, untrained: &mut TorchPolicy, steps: u64, seed: u64, noise: f64) -> Result<Collected> {
    let spec = l.env.spec().clone();
    let y_dim = proto::spec::layout_dim(&spec.privileged);
    if y_dim == 0 {
        bail!("task {} reports no privileged state to probe for", l.task);
    }
    let mem_dim = l.cfg.learner.lstm_hidden;
    let mut c = Collected { memory: ProbeData::new(mem_dim, y_dim), untrained: ProbeData::new(mem_dim, y_dim), obs: ProbeData::new(spec.obs_dim(), y_dim) };
    let mut err: Option<anyhow::Error> = None;
    let mut policy = Shadowed::new(&mut l.policy, untrained, &spec);
    visit_rollouts(&mut l.env, &mut policy, steps, seed, noise, |v: Visit<'_>| {
        if err.is_some() {
            return;
        }
        let Some(m) = v.memory else {
            err = Some(anyhow::anyhow!("the {} policy has no learned memory to probe", l.cfg.learner.algo));
            return;
        };
        let (trained, untrained) = m.split_at(m.len() / 2);
        let y = &v.info.privileged;
        let pushed = c.memory.push(trained, y).and_then(|_| c.untrained.push(untrained, y)).and_then(|_| c.obs.push(v.obs, y));
        if let Err(e) = pushed {
            err = Some(e.into());
        }
    })?;
    match err {
        Some(e) => Err(e),
        None => Ok(c),
    }
}

/// One run's scores: from the memory, from the untrained memory and from
/// the observation; and its policy's deterministic evaluation.
pub struct RunProbe {
    pub run: PathBuf,
    pub algo: String,
    pub fields: Vec<String>,
    pub memory: ProbeScore,
    pub untrained: ProbeScore,
    pub obs: ProbeScore,
    pub policy: actor::acting::EvalResult,
    /// The held-out privileged states, row-major (the targets of both).
    pub truth: Vec<f32>,
}

/// Collects rollouts of `run`'s policy and fits both probes.
pub fn probe_run(run: &std::path::Path, cmd: &ProbeCmd) -> Result<RunProbe> {
    let mut l = load_policy(run, None, None, None)?;
    let noise = cmd.noise.unwrap_or(l.cfg.actor.expl_noise);
    let fields = proto::spec::component_names(&l.env.spec().privileged);
    let mut untrained = shadow::untrained(&l.cfg, l.env.spec(), l.cfg.run.seed, &l.params)?;
    // (Building a learner set torch's threads to the run's.)
    tch::set_num_threads(cmd.threads);
    let train = collect(&mut l, &mut untrained, cmd.train_steps, cmd.seed, noise)?;
    // Held-out episodes: seeds far from the training ones.
    let test = collect(&mut l, &mut untrained, cmd.test_steps, cmd.seed.wrapping_add(1 << 32), noise)?;
    let opts = ProbeOptions { hidden: cmd.hidden, epochs: cmd.epochs, seed: cmd.seed as i64, ..Default::default() };
    let memory = fit_probe(&train.memory, &test.memory, &opts).context("probe from the memory")?;
    let untrained = fit_probe(&train.untrained, &test.untrained, &opts).context("probe from the untrained memory")?;
    let obs = fit_probe(&train.obs, &test.obs, &opts).context("probe from the observation")?;
    let policy = actor::acting::evaluate(&mut l.env, &mut l.policy, cmd.eval_episodes, crate::eval::EVAL_SEED)?;
    Ok(RunProbe { run: run.to_owned(), algo: l.cfg.learner.algo.to_string(), fields, memory, untrained, obs, policy, truth: test.memory.y })
}

impl ProbeCmd {
    pub fn run(self) -> Result<()> {
        tch::set_num_threads(self.threads);
        let mut table = String::new();
        let mut csv = String::new();
        let mut fields: Option<Vec<String>> = None;
        let mut probes = Vec::new();
        for run in &self.runs {
            let p = probe_run(run, &self).with_context(|| format!("probe {}", run.display()))?;
            match &fields {
                Some(f) if *f != p.fields => bail!("{} probes {:?}, the runs before it {:?}: probe one task at a time", run.display(), p.fields, f),
                _ => fields = Some(p.fields.clone()),
            }
            if table.is_empty() {
                writeln!(table, "| run | algo | policy return | policy success | input | {} | mean R² |", p.fields.iter().map(|f| format!("R² {f}")).collect::<Vec<_>>().join(" | "))?;
                writeln!(table, "|---|---|---|---|---|{}---|", "---|".repeat(p.fields.len()))?;
                writeln!(csv, "run,algo,policy_return,policy_success,input,{},mean_r2", p.fields.iter().map(|f| format!("r2_{f}")).collect::<Vec<_>>().join(","))?;
            }
            let (ret, success) = (format!("{:.1} ± {:.1}", p.policy.mean, p.policy.std), format!("{:.0}%", 100.0 * p.policy.success));
            for (input, key, s) in [("memory h_t", "memory", &p.memory), ("untrained memory", "untrained", &p.untrained), ("observation o_t", "observation", &p.obs)] {
                let cells: Vec<String> = s.r2.iter().map(|r| format!("{r:.3}")).collect();
                writeln!(table, "| {} | {} | {ret} | {success} | {input} | {} | {:.3} |", p.run.display(), p.algo, cells.join(" | "), s.mean_r2())?;
                writeln!(csv, "{},{},{:.2},{:.3},{key},{},{:.4}", p.run.display(), p.algo, p.policy.mean, p.policy.success, cells.join(","), s.mean_r2())?;
            }
            probes.push(p);
        }
        print!("{table}");
        if let Some(path) = &self.csv {
            std::fs::write(path, csv).with_context(|| format!("write {}", path.display()))?;
            println!("csv: {}", path.display());
        }
        if let Some(path) = &self.plot {
            plot_predictions(&probes, self.plot_components, path)?;
            println!("plot: {}", path.display());
        }
        Ok(())
    }
}

/// Predicted against true value per component (the paper's Fig. 6 view),
/// one row of panels per run, with the identity line.
fn plot_predictions(probes: &[RunProbe], components: usize, out: &std::path::Path) -> Result<()> {
    use plotters::prelude::*;
    let cols = probes.iter().map(|p| p.fields.len()).max().unwrap_or(1).min(components.max(1));
    crate::figure::save(out, (260 * cols as u32, 260 * probes.len() as u32), |root| {
        root.fill(&WHITE)?;
        for (probe, panels) in probes.iter().zip(root.split_evenly((probes.len(), cols)).chunks(cols)) {
            let dim = probe.fields.len();
            for (c, area) in panels.iter().enumerate().take(dim) {
                let pts: Vec<(f32, f32)> = probe.truth.chunks(dim).zip(probe.memory.predicted.chunks(dim)).map(|(t, y)| (t[c], y[c])).collect();
                let lo = pts.iter().map(|p| p.0.min(p.1)).fold(f32::MAX, f32::min);
                let hi = pts.iter().map(|p| p.0.max(p.1)).fold(f32::MIN, f32::max);
                let (lo, hi) = if hi > lo { (lo, hi) } else { (lo - 1.0, lo + 1.0) };
                let mut chart = ChartBuilder::on(area)
                    .caption(format!("{} {}: R² {:.3}", probe.algo, probe.fields[c], probe.memory.r2[c]), ("sans-serif", 13))
                    .margin(6)
                    .x_label_area_size(22)
                    .y_label_area_size(34)
                    .build_cartesian_2d(lo..hi, lo..hi)?;
                chart.configure_mesh().max_light_lines(2).x_desc("true").y_desc("predicted").label_style(("sans-serif", 10)).draw()?;
                chart.draw_series(pts.iter().map(|&(x, y)| Circle::new((x, y), 1, BLUE.mix(0.3).filled())))?;
                chart.draw_series(LineSeries::new([(lo, lo), (hi, hi)], BLACK.stroke_width(1)))?;
            }
        }
        Ok(())
    })
}
