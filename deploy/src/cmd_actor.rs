//! `tcl actor`: one actor process — E environments, batched CPU inference
//! with the newest snapshot, transitions to the replay. Prints one report
//! line per episode, adoption and evaluation on stdout (read by the launcher).

use crate::plan;
use crate::policy::TorchPolicy;
use crate::serve;
use actor::acting::{self, ActingOptions, Evaluator, Policy};
use anyhow::{Context, Result};
use proto::metrics::ActorMetrics;
use proto::plan::Process;
use proto::report::Report;
use proto::transport::Transport;
use std::io::Write;
use std::path::PathBuf;
use std::time::Duration;

#[derive(clap::Args)]
pub struct ActorCmd {
    #[arg(long)]
    config: PathBuf,
    #[arg(long)]
    run_id: String,
    /// Actor id (0-based; below env.actors + len(env.exec_actors) + transport.spare_publishers).
    #[arg(long)]
    actor: u32,
    /// Stop after this many env steps of this actor (default: its share of actor.total_env_steps).
    #[arg(long)]
    max_steps: Option<u64>,
    /// Random-action steps of this actor (default: its share of
    /// actor.start_steps; 0 for a hardware actor).
    #[arg(long)]
    start_steps: Option<u64>,
    /// Run evaluation episodes every actor.eval_every env steps (of the whole run).
    #[arg(long)]
    eval: bool,
    /// Only evaluate (an offline run's evaluator): every actor.eval_every
    /// learner updates and at learner.max_updates (then it exits), the
    /// newest snapshot's actor.eval_episodes episodes;
    /// no transitions are sent (the launcher passes --actor 0; --max-steps
    /// and --start-steps do not apply).
    #[arg(long, conflicts_with_all = ["eval", "env", "max_steps", "start_steps"])]
    evaluate_only: bool,
    /// With --evaluate-only: learner updates already evaluated (a
    /// restarted or resumed evaluator goes on from the next threshold).
    #[arg(long, default_value_t = 0, requires = "evaluate_only")]
    evaluated_to: u64,
    /// Seed stream of this process (0 = the run's seed as it is; the
    /// launcher gives a restarted or resumed actor another, so that it does
    /// not repeat an earlier process's episodes and noise).
    #[arg(long, default_value_t = 0)]
    stream: u64,
    /// This actor's env steps in earlier processes of the run (the launcher
    /// passes them to a resumed or restarted actor): its evaluations every
    /// actor.eval_every run steps go on from there.
    #[arg(long, default_value_t = 0)]
    steps_before: u64,
    /// Step a hardware robot through a driver process instead of env.task
    /// (`exec:<command line>`, see PLUGIN.md); its layout must match env.task's.
    #[arg(long)]
    env: Option<String>,
    /// Port of /metrics (default: metrics.base_port + 3 + actor; 0 = off).
    #[arg(long)]
    metrics_port: Option<u16>,
}

impl ActorCmd {
    /// `--evaluate-only`: [`actor::snapshot_eval::run`] until stopped.
    fn evaluate_snapshots(&self, plan: &proto::plan::Plan, stop: &std::sync::atomic::AtomicBool) -> Result<()> {
        let cfg = &plan.config;
        anyhow::ensure!(cfg.actor.eval_every > 0, "--evaluate-only with actor.eval_every = 0: nothing to do");
        let env_opts = actor::EnvOptions::from_config(&cfg.env);
        let mut env = actor::make_env(cfg.env.task.name(), &env_opts)?;
        tch::manual_seed(cfg.run.seed as i64);
        let mut policy = TorchPolicy::new(cfg, &plan.spec, 1)?;
        let t = Transport::open(&self.run_id, "evaluator", plan.sizing())?;
        let mut params = t.params_subscriber(policy.param_len(), policy.layout_hash())?;
        eprintln!("evaluator: {} episodes of {} every {} updates, policy of {} floats", cfg.actor.eval_episodes, cfg.env.task, cfg.actor.eval_every, policy.param_len());
        let mut registry = proto::metrics::run_registry(&self.run_id);
        let metrics = ActorMetrics::register(&mut registry);
        serve::serve_metrics(registry, self.metrics_port.unwrap_or(plan.metrics_port(Process::Evaluator)))?;
        let mut out = std::io::stdout();
        let eval = Evaluator { env: &mut env, policy: &mut policy };
        let schedule = actor::snapshot_eval::Schedule { every: cfg.actor.eval_every, from: self.evaluated_to, last: cfg.learner.max_updates, episodes: cfg.actor.eval_episodes, seed: cfg.run.seed };
        let n = actor::snapshot_eval::run(eval, &mut params, schedule, stop, |e| {
            metrics.record(e);
            let _ = writeln!(out, "{e}");
            let _ = out.flush();
        })
        .context("evaluator")?;
        eprintln!("evaluator: {n} evaluations");
        Ok(())
    }

    pub fn run(self) -> Result<()> {
        let plan = plan::load(&self.config)?;
        let cfg = &plan.config;
        let stop = serve::stop_flag();
        tch::set_num_threads(cfg.actor.threads as i32);
        if self.evaluate_only {
            return self.evaluate_snapshots(&plan, stop);
        }
        let actors = plan.actors().max(1) as u64;
        let mut env_opts = actor::EnvOptions::from_config(&cfg.env);
        if cfg.actor.step_timeout_s > 0.0 {
            env_opts.step_timeout = Some(Duration::from_secs_f64(cfg.actor.step_timeout_s));
        }
        // The networks follow env.task's layout; a driver must match it.
        let spec = &plan.spec;
        let (mut envs, mut handles): (Vec<Box<dyn actor::Env>>, Vec<actor::exec::ExecHandle>) = (Vec::new(), Vec::new());
        match self.env.as_deref() {
            Some(driver) => {
                // One robot per actor process, and no second driver for evaluation.
                let (e, handle) = actor::exec::hardware(driver, &env_opts, spec)?;
                handles.push(handle);
                envs.push(Box::new(e));
            }
            None => {
                for _ in 0..cfg.env.envs_per_actor {
                    envs.push(actor::make_env(cfg.env.task.name(), &env_opts)?);
                }
            }
        }
        let envs_n = envs.len();
        let hardware = !handles.is_empty();
        tch::manual_seed((cfg.run.seed ^ self.stream).wrapping_add(self.actor as u64) as i64);
        let mut policy = TorchPolicy::new(cfg, spec, envs_n)?;
        let t = Transport::open(&self.run_id, &format!("actor-{}", self.actor), plan.sizing())?;
        // One frame per step: each env's transition and, at an episode's end, its final observation.
        let tx = t.transition_sender_packed(self.actor, plan.transition_floats(), 2 * envs_n)?;
        let mut params = t.params_subscriber(policy.param_len(), policy.layout_hash())?;
        eprintln!(
            "actor {}: {} x {}, policy of {} floats, layout {:#018x}",
            self.actor,
            envs_n,
            self.env.as_deref().unwrap_or(cfg.env.task.name()),
            policy.param_len(),
            policy.layout_hash()
        );
        let eval_here = self.eval && !hardware;
        let mut eval_env = if eval_here { Some(actor::make_env(cfg.env.task.name(), &env_opts)?) } else { None };
        let mut eval_policy = if eval_here { Some(TorchPolicy::new(cfg, spec, 1)?) } else { None };
        let mut watchdog = actor::exec::Watchdog::new(Duration::from_secs_f64(cfg.actor.watchdog_s));
        let safety = hardware.then(|| actor::acting::Safety { watchdog: &mut watchdog, handles: &handles });
        let eval = match (eval_env.as_mut(), eval_policy.as_mut()) {
            (Some(env), Some(p)) => Some(Evaluator { env, policy: p as &mut dyn Policy }),
            _ => None,
        };
        let opts = ActingOptions {
            actor: self.actor,
            seed: cfg.run.seed,
            // Hardware acts with the policy from its first step (uniform random
            // targets on a real robot are unsafe), as the launcher starts it.
            start_steps: self.start_steps.unwrap_or(if hardware { 0 } else { cfg.actor.start_steps.div_ceil(actors) }),
            expl_noise: cfg.actor.expl_noise,
            max_steps: self.max_steps.unwrap_or(cfg.actor.total_env_steps.div_ceil(actors)),
            eval_every: cfg.actor.eval_every.div_ceil(actors),
            eval_episodes: cfg.actor.eval_episodes,
            episodes_per_snapshot: if cfg.learner.algo.on_policy() { (cfg.learner.batch_size as u64).div_ceil(actors) } else { 0 },
            state_dim: plan.state_dim(),
            stream: self.stream,
            steps_before: self.steps_before,
        };
        let mut registry = proto::metrics::run_registry(&self.run_id);
        let metrics = ActorMetrics::register(&mut registry);
        serve::serve_metrics(registry, self.metrics_port.unwrap_or(plan.metrics_port(Process::Actor(self.actor))))?;
        let mut out = std::io::stdout();
        let mut say = |e: &Report| {
            metrics.record(e);
            // A launcher that died leaves a broken pipe: the transitions still go out.
            let _ = writeln!(out, "{e}");
            let _ = out.flush();
        };
        let acted = acting::run(&opts, &mut envs, eval, safety, &mut policy, &tx, &mut params, stop, &mut say).with_context(|| format!("actor {}", self.actor))?;
        let stalls = tx.stalls();
        let steps = acting::finish(&tx, stop, acted, |note| eprintln!("actor {}: {note}", self.actor), &mut say).context("flush transitions to the replay")?;
        // Every step durable, since the last episode's end too (the launcher reads this).
        say(&Report::Done { steps });
        eprintln!("actor {}: {steps} env steps, {stalls} stalls on a full replay, {} frames resent (to a restarted replay, or {} times after frames were lost on a link)", self.actor, tx.resent(), tx.losses());
        Ok(())
    }
}
