//! `tcl launch CONFIG`: one command for a whole run. Creates the run
//! directory, starts replay, learner and N actors as child processes,
//! supervises them (restart with backoff; replay and learner restore from
//! their checkpoints), shows progress, writes metrics.csv and eval.csv, and
//! on Ctrl-C / SIGTERM stops every child in order (actors, learner, replay)
//! so checkpoints are written and no process or shared memory is left.

use crate::progress::{Budget, StatusBar};
use crate::rundir::{Progress, RunDir};
use crate::tensorboard::EventWriter;
use crate::serve;
use crate::supervise::{actor_args, after_exit, ask_to_stop, backoff, evaluator_args, failure, restart_actor_args, restart_evaluator_args, seed_stream, spawn, stop_child, wait_stopped, AfterExit, Supervised};
use anyhow::{bail, Context, Result};
use proto::transport::{Sizing, Transport};
use proto::metrics::{LaunchMetrics, RoleLabel};
use proto::plan::{ActorShare, Process};
use proto::report::{ReplayReport, Report, ReportError, UpdateReport};
use proto::Config;
use std::collections::{HashMap, VecDeque};
use std::io::{IsTerminal, Write};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::sync::mpsc;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct LaunchCmd {
    /// Run config (TOML); see `tcl config show`.
    config: Option<PathBuf>,
    /// Sets run.seed (also named in the run directory).
    #[arg(long, conflicts_with = "resume")]
    seed: Option<u64>,
    /// Overrides a key: `--set section.key=value`, checked as in the file
    /// (repeatable; written into the run's config.toml and its directory name).
    /// With --resume only a budget (actor.total_env_steps, learner.max_updates),
    /// raised: the run goes on from its checkpoints to the new budget.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    overrides: Vec<String>,
    /// Continue the run in this directory (its config, checkpoints and progress).
    #[arg(long, conflicts_with = "config")]
    resume: Option<PathBuf>,
    /// No progress bar (one status line every 10 s instead).
    #[arg(long)]
    quiet: bool,
}

/// What the launcher knows of the run, from the children's report lines.
#[derive(Default)]
struct Status {
    /// Steps reported by each actor's current process.
    actor_steps: HashMap<u32, u64>,
    /// Steps of each actor's earlier (crashed) processes.
    actor_base: HashMap<u32, u64>,
    actor_version: HashMap<u32, u64>,
    episodes: u64,
    recent: VecDeque<f64>,
    last_eval: Option<(u64, f64, f64, f64)>,
    /// The learner's and the replay's last reports.
    learner: Option<UpdateReport>,
    replay: Option<ReplayReport>,
    /// Env steps of the run before this launch (a resume).
    base_steps: u64,
    /// Learner updates of the run before this launch.
    base_updates: u64,
}

impl Status {
    fn env_steps(&self, base: u64) -> u64 {
        base + self.actor_steps.values().sum::<u64>() + self.actor_base.values().sum::<u64>()
    }
    fn mean_return(&self) -> f64 {
        if self.recent.is_empty() {
            f64::NAN
        } else {
            self.recent.iter().sum::<f64>() / self.recent.len() as f64
        }
    }
    /// Newest snapshot version minus the oldest an actor acts with; none
    /// before an actor reports one (an offline run has no actor).
    fn lag(&self) -> Option<u64> {
        let min = self.actor_version.values().copied().min()?;
        Some(self.version().saturating_sub(min))
    }
    /// The learner's updates, newest snapshot version and rate, from its last report.
    /// Until the learner reports (a restored one counts from its
    /// checkpoint), the run's updates before this launch.
    fn updates(&self) -> u64 {
        self.learner.map_or(self.base_updates, |u| u.updates.max(self.base_updates))
    }
    fn version(&self) -> u64 {
        self.learner.map_or(0, |u| u.version)
    }
    fn updates_rate(&self) -> f64 {
        self.learner.map_or(0.0, |u| u.updates_per_s)
    }
    /// An actor's current process has done at least `steps`.
    fn saw_steps(&mut self, actor: u32, steps: u64) {
        let e = self.actor_steps.entry(actor).or_insert(0);
        *e = (*e).max(steps);
    }
    /// The run's env steps when `actor` evaluated after `steps` of its own:
    /// its own count then, the others' as last reported. The counts of
    /// [`Self::env_steps`] come with ended episodes that the replay has
    /// stored, so they trail acting by the episodes under way and by the
    /// frames still in transit (a replay buffer's depth).
    fn env_steps_at(&self, base: u64, actor: u32, steps: u64) -> u64 {
        let seen = self.actor_steps.get(&actor).copied().unwrap_or(0);
        self.env_steps(base) + steps.saturating_sub(seen)
    }
}

/// One evaluation report: env steps, version, mean, std, success, episodes.
struct EvalRow(u64, f64, f64, f64, f64, f64);

impl Status {
    /// Takes one report line of a child into the status; an `eval` line is
    /// also handed to `on_eval`.
    fn absorb(&mut self, role: Process, line: &str, on_eval: &mut dyn FnMut(EvalRow) -> Result<()>) -> Result<()> {
        // Lines that are not reports (a child's free text) are passed over;
        // a report-kind line that does not parse is a contract break: say so.
        let report = match line.parse::<Report>() {
            Ok(r) => r,
            Err(ReportError::Kind { .. }) => return Ok(()),
            Err(e) => {
                eprintln!("tcl launch: {} sent a bad report line: {e}", role.name());
                return Ok(());
            }
        };
        match (role, report) {
            (Process::Actor(i), Report::Episode { ret, steps, .. }) => {
                self.episodes += 1;
                self.recent.push_back(ret);
                if self.recent.len() > 20 {
                    self.recent.pop_front();
                }
                self.saw_steps(i, steps);
            }
            (Process::Actor(i), Report::Adopted { version, .. }) => {
                self.actor_version.insert(i, version);
            }
            (Process::Actor(i), Report::Done { steps }) => self.saw_steps(i, steps),
            (Process::Actor(_) | Process::Evaluator, Report::Eval { steps, version, mean, std, success, episodes }) => {
                // Online, at the run's env steps; an offline evaluator's
                // `steps` are the learner updates of the snapshot.
                let x = match role {
                    Process::Actor(i) => self.env_steps_at(self.base_steps, i, steps),
                    _ => steps,
                };
                let row = EvalRow(x, version as f64, mean, std, success, episodes as f64);
                self.last_eval = Some((row.0, row.2, row.3, row.4));
                on_eval(row)?;
            }
            (Process::Learner, Report::Update(u)) => self.learner = Some(u),
            (Process::Replay, Report::Replay(r)) => {
                self.replay = Some(r);
            }
            _ => {}
        }
        Ok(())
    }
}

/// The run's place in its budget: env steps online, learner updates offline
/// (the x of its progress bar, TensorBoard scalars and evaluations).
fn budget_position(budget: Budget, env_steps: u64, s: &Status) -> u64 {
    budget.pick(env_steps, s.updates())
}

/// The run's scalars for TensorBoard at `x`, its place in the budget.
fn tb_scalars(tb: &mut EventWriter, x: u64, steps_per_s: f64, s: &Status, base: &Progress) -> std::io::Result<()> {
    let mut v: Vec<(&str, f64)> = vec![
        ("run/env_steps_per_s", steps_per_s),
        ("run/episodes", (s.episodes + base.episodes) as f64),
        ("run/episode_return", s.mean_return()),
        ("learner/updates", s.updates() as f64),
        ("learner/updates_per_s", s.updates_rate()),
    ];
    if let Some(lag) = s.lag() {
        v.push(("learner/policy_lag", lag as f64));
    }
    if let Some(u) = &s.learner {
        v.extend([
            ("learner/critic_loss", u.critic),
            ("learner/actor_loss", u.actor),
            ("learner/info_nce", u.info_nce),
            ("learner/info_nce_accuracy", u.nce_acc),
            ("learner/regularizer", u.reg),
            ("learner/tcl_loss", u.tcl),
            ("learner/q1_mean", u.q),
            ("learner/q2_mean", u.q2),
            ("learner/target_mean", u.target),
            ("learner/bc_lambda", u.bc_lambda),
            ("learner/temperature", u.temperature),
            ("learner/entropy", u.entropy),
            ("learner/approx_kl", u.approx_kl),
            ("learner/clip_fraction", u.clip_fraction),
            ("learner/grad_norm_encoder", u.grad_encoder),
            ("learner/grad_norm_critic", u.grad_critic),
            ("learner/grad_norm_actor", u.grad_actor),
        ]);
    }
    if let Some(r) = &s.replay {
        v.extend([
            ("replay/size", r.size as f64),
            ("replay/rejected", r.rejected as f64),
            ("replay/insert_wait_s", r.insert_wait_s),
            ("replay/sample_wait_s", r.sample_wait_s),
        ]);
    }
    tb.scalars(x as i64, &v)
}

/// Rows go out in one write each, so a reader never sees half a row.
fn write_eval(csv: &mut std::fs::File, e: &EvalRow, t: f64) -> Result<()> {
    csv.write_all(format!("{t:.1},{},{},{},{},{},{}\n", e.0, e.1, e.2, e.3, e.4, e.5).as_bytes())?;
    Ok(())
}

/// An evaluation into eval.csv, TensorBoard and the metrics.
fn record_eval(e: &EvalRow, m: &LaunchMetrics, tb: &mut EventWriter, csv: &mut std::fs::File, t: f64) -> Result<()> {
    m.eval_return.set(e.2);
    m.eval_success.set(e.4);
    tb.scalars(e.0 as i64, &[("eval/return_mean", e.2), ("eval/return_std", e.3), ("eval/success", e.4)])?;
    write_eval(csv, e, t)
}

/// One row of metrics.csv.
fn write_row(csv: &mut std::fs::File, t: f64, steps: u64, s: &Status, base: &Progress) -> Result<()> {
    let row = format!("{t:.1},{steps},{},{:.3},{},{:.2},{},{}\n", s.episodes + base.episodes, s.mean_return(), s.updates(), s.updates_rate(), s.version(), s.lag().map_or("NaN".into(), |l| l.to_string()));
    csv.write_all(row.as_bytes())?;
    Ok(())
}

/// The free /metrics ports of a run's processes (`metrics.base_port = 0`).
#[derive(Default)]
struct PortPlan {
    ports: Vec<(Process, u16)>,
    /// Held until every port is picked, so no two picks get the same port.
    held: Vec<std::net::TcpListener>,
}

impl PortPlan {
    /// A port no other process listens on now (the kernel's pick for port 0).
    fn pick(&mut self, p: Process) -> Result<u16> {
        let l = std::net::TcpListener::bind(("127.0.0.1", 0)).context("pick a free port for /metrics")?;
        let port = l.local_addr().context("pick a free port for /metrics")?.port();
        self.held.push(l);
        self.ports.push((p, port));
        Ok(port)
    }

    /// Frees the picked ports for the processes that will listen on them.
    fn release(&mut self) {
        self.held.clear();
    }

    /// Prometheus file-based service discovery (`file_sd_configs`): one
    /// target group per process, labelled with its job and the run id.
    fn write_targets(&self, path: &std::path::Path, run_id: &str) -> Result<()> {
        let groups: Vec<serde_json::Value> = self
            .ports
            .iter()
            .map(|(p, port)| {
                let job = match p {
                    Process::Actor(_) => "tcl-actor".to_string(),
                    other => format!("tcl-{}", other.name()),
                };
                serde_json::json!({"targets": [format!("127.0.0.1:{port}")], "labels": {"job": job, "process": p.name(), "run_id": run_id}})
            })
            .collect();
        std::fs::write(path, serde_json::to_string_pretty(&groups)?).with_context(|| format!("write {}", path.display()))
    }
}

/// Seconds between two TensorBoard scalar records.
const TB_EVERY: Duration = Duration::from_secs(2);
/// How long a finished offline run waits for its evaluator's last evaluation.
const EVALUATOR_GRACE: Duration = Duration::from_secs(60);

/// Runs a whole training; returns the run directory.
pub fn launch(cfg: Config, run: RunDir, resumed: Option<Progress>, quiet: bool) -> Result<PathBuf> {
    let stop = serve::stop_flag();
    let base = resumed.clone().unwrap_or_default();
    let run_id = match (cfg.run.run_id.is_empty(), resumed.is_some()) {
        (true, _) => crate::rundir::unique_run_id(&run.root),
        // A resume must not share the namespace with what a crashed launch left.
        (false, true) => {
            let id = format!("{}-r{}", cfg.run.run_id, crate::rundir::timestamp());
            id.chars().rev().take(64).collect::<Vec<_>>().into_iter().rev().collect()
        }
        (false, false) => cfg.run.run_id.clone(),
    };
    // One launcher per run directory and per run id: a second launch (or
    // resume) of a live run is refused (held until this function returns,
    // released by the kernel on a kill). A fresh directory made for a
    // refused launch goes again.
    let locks = proto::transport::RoleLock::at(&run.root.join(".launch.lock"), &format!("run directory {}", run.root.display()))
        .and_then(|dir| Ok((dir, proto::transport::RoleLock::acquire(&run_id, "launcher")?)));
    let _locks = match locks {
        Ok(l) => l,
        Err(e) => {
            if resumed.is_none() {
                let _ = std::fs::remove_dir_all(&run.root);
            }
            return Err(e.into());
        }
    };
    if resumed.is_some() {
        go_on(&run, &base, &cfg)?;
    }
    // Leftovers of crashed processes from earlier runs go first.
    Transport::open(&run_id, "launcher-start", Sizing::from_config(&cfg))?.cleanup_dead_nodes();
    let config = run.config().to_string_lossy().into_owned();
    let ckpt = run.checkpoints().to_string_lossy().into_owned();
    let remaining = if cfg.actor.total_env_steps == 0 { 0 } else { cfg.actor.total_env_steps.saturating_sub(base.env_steps).max(1) };
    let all_actors = cfg.all_actors().max(1) as u64;
    let per_actor = remaining.div_ceil(all_actors);
    // Each native actor's share; hardware actors have no random phase.
    let native = ActorShare { steps: per_actor, start: start_steps_per_native_actor(&cfg, base.env_steps), before: base.env_steps / all_actors };
    let share_of = |i: u32| if (i as usize) < cfg.env.actors { native } else { ActorShare { start: 0, ..native } };
    // Joined hosts (remote.hosts): their actors, the control board, the tunnel.
    let mut hosts = crate::hosts::Hosts::open(&cfg, &run_id, Sizing::from_config(&cfg), native)?;
    // metrics.base_port = 0: a free port per process, passed to it and
    // recorded for Prometheus' file-based discovery.
    let free_ports = cfg.metrics.enabled && cfg.metrics.base_port == 0;
    let mut ports = PortPlan::default();
    let launcher_port = if free_ports { ports.pick(Process::Launcher)? } else { cfg.metrics.base_port };
    let mut port_of = |p: Process| -> Result<Vec<String>> {
        if !free_ports {
            return Ok(vec![]);
        }
        let port = ports.pick(p)?;
        Ok(vec!["--metrics-port".into(), port.to_string()])
    };
    let common = |sub: &str| vec![sub.to_string(), format!("--config={config}"), format!("--run-id={run_id}")];
    let budget = Budget::of_config(&cfg);
    let mut procs = vec![
        Supervised::new(Process::Replay, [common("replay"), vec!["--checkpoint".into(), run.replay_checkpoint().to_string_lossy().into()], port_of(Process::Replay)?].concat()),
        Supervised::new(Process::Learner, [common("learner"), vec!["--checkpoint-dir".into(), ckpt.clone()], port_of(Process::Learner)?].concat()),
    ];
    for i in 0..cfg.env.actors as u32 {
        let mut a = [actor_args(&common("actor"), i, native, seed_stream(resumed.is_none())), port_of(Process::Actor(i))?].concat();
        if i == 0 {
            a.push("--eval".into());
        }
        procs.push(Supervised::new(Process::Actor(i), a));
    }
    // An offline run has no actor to evaluate: an evaluator does, every
    // actor.eval_every updates.
    let evaluated_before = run.last_evaluated();
    if budget == Budget::Updates && cfg.actor.eval_every > 0 {
        procs.push(Supervised::new(Process::Evaluator, [evaluator_args(&common("actor"), evaluated_before), port_of(Process::Evaluator)?].concat()));
    }
    // Hardware actors (PLUGIN.md) take the ids after the native ones.
    for (k, cmd) in cfg.env.exec_actors.iter().enumerate() {
        let i = (cfg.env.actors + k) as u32;
        let a = [actor_args(&common("actor"), i, share_of(i), seed_stream(resumed.is_none())), vec!["--env".into(), format!("{}{cmd}", actor::exec::TASK_PREFIX)], port_of(Process::Actor(i))?].concat();
        procs.push(Supervised::new(Process::Actor(i), a));
    }
    if hosts.is_some() {
        procs.push(Supervised::new(Process::Tunnel, [common("tunnel"), vec!["--listen".into(), cfg.remote.listen.clone()], port_of(Process::Tunnel)?].concat()));
        let joins = crate::hosts::Hosts::join_commands(&cfg, &run_id, &config);
        std::fs::write(run.root.join("join.txt"), joins.join("\n") + "\n")?;
        for j in &joins {
            eprintln!("tcl launch: on the other host: {j}");
        }
    }
    let (tx, rx) = mpsc::channel::<(Process, String)>();
    let mut status = Status { base_steps: base.env_steps, base_updates: base.updates, ..Status::default() };
    let mut registry = proto::metrics::run_registry(&run_id);
    let m = LaunchMetrics::register(&mut registry);
    registry.register(
        "tcl_run",
        "The run: task, algorithm and seed (run_id, as on every series)",
        prometheus_client::metrics::info::Info::new(vec![
            ("task".to_string(), cfg.env.task.to_string()),
            ("algo".to_string(), cfg.learner.algo.to_string()),
            ("seed".to_string(), cfg.run.seed.to_string()),
        ]),
    );
    crate::metadata::LaunchMetadata::now().append_to(&run.metadata())?;
    let mut tb = EventWriter::create(&run.tb()).with_context(|| format!("create the TensorBoard events file in {}", run.tb().display()))?;
    tb.hparams(&cfg.run.name, &crate::tensorboard::config_hparams(&cfg))?;
    let mut last_tb = (Instant::now(), base.env_steps);
    ports.release();
    if cfg.metrics.enabled {
        serve::serve_metrics(registry, launcher_port)?;
        if free_ports {
            ports.write_targets(&run.prometheus_targets(), &run_id)?;
        }
    }
    let new_files = resumed.is_none();
    let mut metrics_csv = csv_file(&run.metrics_csv(), "time_s,env_steps,episodes,mean_return,updates,updates_per_s,version,policy_lag", new_files)?;
    let mut eval_csv = csv_file(&run.eval_csv(), &format!("time_s,{},version,mean_return,std_return,success,episodes", budget.column()), new_files)?;
    let start = Instant::now();
    let mut last_row = Instant::now();
    let tty = std::io::stderr().is_terminal() && !quiet;
    eprintln!("tcl launch: run {} (id {run_id}), {} actors + {} hardware + {} on other hosts, task {}", run.root.display(), cfg.env.actors, cfg.env.exec_actors.len(), cfg.remote.actors(), cfg.env.task);
    let mut bar = StatusBar::new(budget, budget.total(&cfg), budget.pick(base.env_steps, base.updates), tty);
    let mut done_at: Option<Instant> = None;
    let mut readers = Vec::new();
    // A child that failed in a way no restart cures (crate::exit).
    let mut fatal: Option<String> = None;
    while !stop.load(Ordering::Relaxed) && fatal.is_none() {
        // Start or restart what is not running.
        for p in procs.iter_mut() {
            if p.child.is_none() && !p.finished && Instant::now() >= p.next_start {
                let (child, reader) = spawn(p.role, &p.args, &run.logs(), &tx)?;
                p.child = Some(child);
                readers.push(reader);
            }
            if let Some(c) = p.child.as_mut() {
                if let Some(st) = c.try_wait()? {
                    p.child = None;
                    let has_budget = matches!(p.role, Process::Actor(_) | Process::Evaluator) || (p.role == Process::Learner && cfg.learner.max_updates > 0);
                    let after = after_exit(st, has_budget);
                    if after == AfterExit::Finished {
                        p.finished = true;
                    } else if after == AfterExit::Failed {
                        fatal = Some(failure(p.role, &run.logs()));
                        p.finished = true;
                    } else {
                        p.restarts += 1;
                        m.restarts.get_or_create(&RoleLabel { role: p.role.name() }).inc();
                        p.next_start = Instant::now() + backoff(p.restarts);
                        bar.println(&format!("tcl launch: {} exited ({st}); restart {} in {:?} (log: {})", p.role.name(), p.restarts, backoff(p.restarts), run.logs().join(format!("{}.log", p.role.name())).display()));
                        if p.role == Process::Evaluator {
                            let evaluated_to = status.last_eval.map_or(evaluated_before, |e| e.0);
                            restart_evaluator_args(&mut p.args, evaluated_to);
                        }
                        if let Process::Actor(i) = p.role {
                            // A restarted actor counts from 0 again: keep what
                            // it did, and give it only the steps it has left.
                            let done = status.actor_steps.remove(&i).unwrap_or(0);
                            let base_i = status.actor_base.entry(i).or_insert(0);
                            *base_i += done;
                            restart_actor_args(&mut p.args, *base_i, share_of(i));
                        }
                    }
                }
            }
        }
        // Reports: the children's, then the joined hosts'.
        let mut remote_lines = Vec::new();
        if let Some(h) = hosts.as_mut() {
            h.poll(|i, line| remote_lines.push((Process::Actor(i), line.to_string())))?;
            for p in h.progress.values() {
                status.saw_steps(p.actor, p.steps);
                if p.version > 0 {
                    status.actor_version.insert(p.actor, p.version);
                }
            }
        }
        let local_lines: Vec<_> = rx.try_iter().collect();
        for (role, line) in local_lines.into_iter().chain(remote_lines) {
            status.absorb(role, &line, &mut |e| record_eval(&e, &m, &mut tb, &mut eval_csv, start.elapsed().as_secs_f64() + base.wall_s))?;
        }
        let steps = status.env_steps(base.env_steps);
        if last_row.elapsed() >= Duration::from_secs(1) {
            last_row = Instant::now();
            let t = start.elapsed().as_secs_f64() + base.wall_s;
            write_row(&mut metrics_csv, t, steps, &status, &base)?;
            // Totals are counters: they only grow, also across a resume.
            m.env_steps.inner().fetch_max(steps, Ordering::Relaxed);
            m.episodes.inner().fetch_max(status.episodes + base.episodes, Ordering::Relaxed);
            m.updates.inner().fetch_max(status.updates(), Ordering::Relaxed);
            m.mean_return.set(status.mean_return());
            m.policy_lag.set(status.lag().unwrap_or(0) as i64);
            if last_tb.0.elapsed() >= TB_EVERY {
                let rate = steps.saturating_sub(last_tb.1) as f64 / last_tb.0.elapsed().as_secs_f64();
                last_tb = (Instant::now(), steps);
                tb_scalars(&mut tb, budget_position(budget, steps, &status), rate, &status, &base)?;
                tb.flush()?;
            }
            run.save_progress(&Progress { run_id: run_id.clone(), env_steps: steps, episodes: status.episodes + base.episodes, updates: status.updates(), wall_s: t, finished: false })?;
        }
        let line = format!(
            "episodes {:>5} | return {:>9.2} | updates {:>7} ({:>5.1}/s) | version {} lag {} | eval {}",
            status.episodes + base.episodes,
            status.mean_return(),
            status.updates(),
            status.updates_rate(),
            status.version(),
            status.lag().map_or("-".into(), |l| l.to_string()),
            status.last_eval.map(|e| format!("{:.1}", e.1)).unwrap_or_else(|| "-".into())
        );
        bar.update(budget_position(budget, steps, &status), &line);
        let actors_done = cfg.all_actors() > 0 && procs.iter().filter(|p| matches!(p.role, Process::Actor(_))).all(|p| p.finished) && hosts.as_ref().is_none_or(|h| h.all_finished());
        let learner_done = procs.iter().any(|p| p.role == Process::Learner && p.finished);
        // An offline run's evaluator evaluates the last snapshot, then exits.
        let evaluated = procs.iter().filter(|p| p.role == Process::Evaluator).all(|p| p.finished);
        if (actors_done && cfg.actor.total_env_steps > 0) || learner_done {
            // Give the learner a moment to publish its last stats, then stop.
            let t = *done_at.get_or_insert_with(Instant::now);
            if t.elapsed() > Duration::from_millis(500) && evaluated {
                break;
            }
            if t.elapsed() > EVALUATOR_GRACE {
                bar.println(&format!("tcl launch: the evaluator did not evaluate the last snapshot within {EVALUATOR_GRACE:?} of the learner's end; stopped (the final evaluation below covers it)"));
                break;
            }
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    bar.finish();
    let interrupted = stop.load(Ordering::Relaxed) || fatal.is_some();
    // Stop: ask the replay, the local actors and the evaluator at once, then
    // stop the joined hosts' actors. A stopping replay stores and
    // acknowledges what the actors flush, its rate limiter aside, and
    // lingers until every sender has left. (Asked after the actors, a
    // replay still paced their flush to the learner, and an actor whose
    // grace ran out was killed with frames unacknowledged and its last
    // episodes uncounted.) Then the learner, and the tunnel last.
    let acting: fn(Process) -> bool = |r| matches!(r, Process::Actor(_) | Process::Evaluator);
    for p in procs.iter().filter(|p| p.role == Process::Replay || acting(p.role)) {
        ask_to_stop(p);
    }
    if let Some(h) = hosts.as_mut() {
        h.stop(Duration::from_secs(30))?;
    }
    for p in procs.iter_mut().filter(|p| acting(p.role)) {
        wait_stopped(p, Duration::from_secs(20));
    }
    // The replay lingers while a sender is attached (the tunnel, for joined
    // hosts' actors), then writes its checkpoint: time for both.
    for p in procs.iter_mut().filter(|p| p.role == Process::Replay) {
        wait_stopped(p, replay::server::LINGER + Duration::from_secs(45));
    }
    for role in [Process::Learner, Process::Tunnel] {
        for p in procs.iter_mut().filter(|p| p.role == role) {
            stop_child(p, Duration::from_secs(20));
        }
    }
    // The children's last lines (an actor's final `done`, the learner's last
    // `update`) may still be in their reader threads: take them all, then
    // write the final row so metrics.csv ends where the run ended.
    // A reader ends when its child's stdout closes; one held open by a
    // stray grandchild is not waited for past the deadline.
    let deadline = Instant::now() + Duration::from_secs(10);
    while readers.iter().any(|r| !r.is_finished()) && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(10));
    }
    while let Ok((role, line)) = rx.try_recv() {
        status.absorb(role, &line, &mut |e| record_eval(&e, &m, &mut tb, &mut eval_csv, start.elapsed().as_secs_f64() + base.wall_s))?;
    }
    let t = start.elapsed().as_secs_f64() + base.wall_s;
    write_row(&mut metrics_csv, t, status.env_steps(base.env_steps), &status, &base)?;
    let rate = status.env_steps(base.env_steps).saturating_sub(last_tb.1) as f64 / last_tb.0.elapsed().as_secs_f64().max(1e-3);
    let end = budget_position(budget, status.env_steps(base.env_steps), &status);
    tb_scalars(&mut tb, end, rate, &status, &base)?;
    tb.session_end(end as i64, !stop.load(Ordering::Relaxed))?;
    tb.flush()?;
    run.save_progress(&Progress { run_id: run_id.clone(), env_steps: status.env_steps(base.env_steps), episodes: status.episodes + base.episodes, updates: status.updates(), wall_s: t, finished: !interrupted })?;
    Transport::open(&run_id, "launcher-end", Sizing::from_config(&cfg))?.cleanup_dead_nodes();
    if let Some(f) = fatal {
        anyhow::bail!("{f}");
    }
    if interrupted {
        eprintln!("tcl launch: stopped; checkpoints in {}; continue with `tcl launch --resume {}`", run.checkpoints().display(), run.root.display());
    }
    Ok(run.root.clone())
}

/// Random-phase steps of each native actor: `actor.start_steps`, less what
/// a resumed run did, split among the native actors. Hardware actors never
/// act at random (uniform random targets on a real robot are unsafe): they
/// act with the policy from their first step, and a run of hardware actors
/// only has no random phase.
fn start_steps_per_native_actor(cfg: &Config, done: u64) -> u64 {
    let left = cfg.actor.start_steps.saturating_sub(done);
    let native = cfg.env.actors + cfg.remote.actors();
    if native == 0 {
        0
    } else {
        left.div_ceil(native as u64)
    }
}

fn csv_file(path: &std::path::Path, header: &str, fresh: bool) -> Result<std::fs::File> {
    let exists = path.exists();
    let mut f = std::fs::OpenOptions::new().create(true).append(true).open(path).with_context(|| format!("open {}", path.display()))?;
    if fresh || !exists {
        writeln!(f, "{header}")?;
    }
    Ok(f)
}

/// A resumed run, held by this launcher, made ready to go on: no longer
/// finished, without the last launch's final evaluation (a sweep would take
/// it for this one's), and with `cfg`'s budget in config.toml, which every
/// process of the run reads, if `cfg` raised it.
fn go_on(run: &RunDir, base: &Progress, cfg: &Config) -> Result<()> {
    if base.finished {
        run.save_progress(&Progress { finished: false, ..base.clone() })?;
    }
    match std::fs::remove_file(run.final_eval()) {
        Err(e) if e.kind() != std::io::ErrorKind::NotFound => return Err(e).with_context(|| format!("remove {}", run.final_eval().display())),
        _ => {}
    }
    if run.load_config()? != *cfg {
        proto::durable::write_atomic(&run.config(), cfg.to_documented_toml().as_bytes()).with_context(|| format!("write {}", run.config().display()))?;
    }
    Ok(())
}

/// What a fresh run reads before it starts is there and readable: its
/// task takes the `[env]` options it is given (an option it does not take
/// would fail every actor, again at each restart), and `replay.dataset`
/// (a missing or corrupt one would only fail the replay). Returns the
/// dataset's fingerprint, which the run records ([`crate::dataset_id`]).
pub fn check_inputs(cfg: &Config) -> Result<Option<crate::dataset_id::Fingerprint>> {
    let plan = crate::plan::of(cfg.clone())?;
    if !cfg.env.exec_actors.is_empty() {
        actor::exec::ExecOptions::from_env_options("exec:", &actor::EnvOptions::from_config(&cfg.env))
            .context("env.exec_actors: a hardware actor takes none of the simulated tasks' [env] options")?;
    }
    let dataset = &cfg.replay.dataset;
    if dataset.is_empty() {
        return Ok(None);
    }
    let path = std::path::Path::new(dataset);
    if !path.exists() {
        let from = match std::env::current_dir() {
            Ok(cwd) if path.is_relative() => format!(" (from {})", cwd.display()),
            _ => String::new(),
        };
        bail!(
            "replay.dataset = {dataset:?}: no such file or directory{from}; make one with `tcl collect RUN_DIR --steps N --out {dataset}` or `tcl replay export`, or name a Minari dataset directory"
        );
    }
    let dims = replay::store::Dims { obs: plan.spec.obs_dim(), act: plan.spec.action_dim };
    let loaded = replay::server::load_dataset(path, dims, cfg.replay.capacity)?;
    let have = loaded.store.len();
    if plan.offline() && have < cfg.replay.min_size {
        bail!("replay.dataset = {dataset:?}: {have} transitions, fewer than replay.min_size = {}: with no actors the learner would wait forever", cfg.replay.min_size);
    }
    if plan.offline() && loaded.dropped > 0 {
        bail!(
            "replay.dataset = {dataset:?} holds {} transitions, more than replay.capacity = {}: an offline run would train on its newest {have} only; raise replay.capacity to at least {}",
            have + loaded.dropped,
            cfg.replay.capacity,
            have + loaded.dropped
        );
    }
    Ok(Some(crate::dataset_id::of(dataset).with_context(|| format!("replay.dataset = {dataset:?}"))?))
}

impl LaunchCmd {
    pub fn run(self) -> Result<()> {
        let (cfg, run, resumed) = match (&self.config, &self.resume) {
            (_, Some(dir)) => {
                let run = RunDir::open(dir)?;
                run.make_dirs()?;
                // A raised budget is written into config.toml by `launch`,
                // once it holds the run.
                let cfg = crate::budget::raise(&run.load_config()?, &self.overrides)?;
                let p = run.resume_progress()?;
                (cfg, run, Some(p))
            }
            (Some(c), None) => {
                let mut cfg = Config::from_file(c)?;
                let mut sets = self.overrides.clone();
                if let Some(seed) = self.seed {
                    sets.push(format!("run.seed={seed}"));
                }
                let tags = crate::rundir::name_tags(&self.overrides, self.seed);
                cfg.apply_overrides(&sets).context("--set / --seed")?;
                let dataset = check_inputs(&cfg)?;
                let run = RunDir::create(&cfg, &tags)?;
                if let Some(fp) = dataset {
                    crate::dataset_id::record(&run.root, &fp)?;
                }
                (cfg, run, None)
            }
            (None, None) => bail!("give a config file or --resume RUN_DIR"),
        };
        let root = launch(cfg, run, resumed, self.quiet)?;
        crate::eval::finish(&root)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hardware_actors_never_act_at_random() {
        let mut cfg = Config::default();
        cfg.actor.start_steps = 1000;
        cfg.env.actors = 2;
        cfg.env.exec_actors = vec!["python3 driver.py".into()];
        // The random phase is split among the 2 native actors only.
        assert_eq!(start_steps_per_native_actor(&cfg, 0), 500);
        assert_eq!(start_steps_per_native_actor(&cfg, 400), 300);
        assert_eq!(start_steps_per_native_actor(&cfg, 5000), 0);
        cfg.env.actors = 0;
        assert_eq!(start_steps_per_native_actor(&cfg, 0), 0, "hardware actors only: no random phase");
    }

    #[test]
    fn an_evaluation_is_placed_at_the_steps_its_actor_had_acted() {
        let mut s = Status { base_steps: 1000, ..Status::default() };
        let mut rows = Vec::new();
        let episode = |steps| Report::Episode { env: 0, ret: -100.0, length: 200, steps, version: 3 };
        let eval = |steps, mean| Report::Eval { steps, version: 4, mean, std: 1.0, success: 0.0, episodes: 5 };
        for (role, report) in [
            (Process::Actor(0), episode(200)),
            (Process::Actor(1), episode(400)),
            // Actor 0 is 150 steps into its next episode when it evaluates.
            (Process::Actor(0), eval(350, -50.0)),
            // An evaluation at a count already reported adds nothing.
            (Process::Actor(1), eval(400, -40.0)),
        ] {
            s.absorb(role, &report.to_string(), &mut |r| {
                rows.push((r.0, r.2));
                Ok(())
            })
            .unwrap();
        }
        assert_eq!(rows, [(1000 + 350 + 400, -50.0), (1000 + 200 + 400, -40.0)]);
        assert_eq!(s.env_steps(s.base_steps), 1600, "the budget still counts stored episodes only");
    }

    #[test]
    fn policy_lag_is_unknown_until_an_actor_acts() {
        let line = "update v=3 updates=1016 version=121 updates_per_s=2.2 critic=1.0e0 actor=NaN info_nce=NaN nce_acc=NaN reg=NaN q=1.0e0 q2=1.0e0 target=1.0e0 tcl=NaN bc_lambda=1.0e0 temperature=NaN entropy=NaN approx_kl=NaN clip_fraction=NaN grad_encoder=NaN grad_critic=1.0e0 grad_actor=NaN";
        let Ok(Report::Update(u)) = line.parse::<Report>() else { panic!("not an update line") };
        let mut s = Status { learner: Some(u), ..Status::default() };
        assert_eq!(s.lag(), None, "an offline run's snapshots are not lagging: nothing acts with them");
        s.actor_version.insert(0, 118);
        s.actor_version.insert(1, 120);
        assert_eq!(s.lag(), Some(3), "the oldest adopted snapshot counts");
    }
}
