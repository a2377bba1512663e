//! `tcl`: the command line of TCL-RL. `deploy` owns the binary, the
//! launcher, run directories, metrics endpoints, plots and shipped configs;
//! it must not hold algorithm logic: each process command is a thin adapter
//! over its crate's loop (`replay::server`, `learner::server`,
//! `actor::acting`). Its modules:
//!
//! - `cmd_replay`, `cmd_learner`, `cmd_actor`: the three process commands
//!   (arguments, wiring, exit codes).
//! - `launch`: `tcl launch`, the supervisor of a whole run; `rundir`: the
//!   run directory; `progress`: its status bar; `tensorboard`: the run's
//!   TensorBoard events; `metadata`: what produced the run.
//! - `plan`: a config file resolved into a `proto::plan::Plan`.
//! - `policy`: the learner's acting network behind the actor's `Policy`.
//! - `eval`, `probe`, `plot`: `tcl eval`, `tcl probe` (Fig. 6), `tcl plot`.
//! - `sweep`: `tcl sweep`, a resumable grid of runs with results tables;
//!   `collect`: `tcl collect`, a trained policy's rollouts as a dataset.
//! - `cmd_config`, `cmd_env`: `tcl config`, `tcl env`.
//! - `bench_transport`, `bench_replay`, `bench_learner`: `tcl bench transport | replay | learner`.
//! - `serve`: the stop flag and the `/metrics` endpoint; `supervise`:
//!   starting, restarting and stopping child processes.
//! - `tunnel`: `tcl tunnel`, the iceoryx2 link tunnel over Zenoh; `join`:
//!   `tcl join`, a host's actors for a run on another host.

mod bench_learner;
mod budget;
mod bench_replay;
mod bench_transport;
mod cmd_actor;
mod collect;
mod dataset_id;
mod cmd_config;
mod cmd_env;
mod cmd_learner;
mod cmd_replay;
mod driver;
mod eval;
mod exit;
mod figure;
mod hosts;
mod launch;
mod metadata;
mod plan;
mod plot;
mod policy;
mod probe;
mod progress;
mod rundir;
mod serve;
mod shadow;
mod supervise;
mod sweep;
mod tensorboard;
mod tunnel;
mod join;
mod kept;
mod kept_run;

use clap::{Parser, Subcommand};

#[derive(Parser)]
#[command(name = "tcl", version, about = "TD3 + Temporal Contrastive Learning for partially observable control, as a distributed actor-learner system")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Validate or print a run config (TOML).
    #[command(subcommand)]
    Config(cmd_config::ConfigCmd),
    /// Environments: list tasks, print a spec, roll out an episode to CSV.
    #[command(subcommand)]
    Env(cmd_env::EnvCmd),
    /// A whole training run: replay, learner and actors as supervised processes.
    Launch(launch::LaunchCmd),
    /// One actor process (started by `tcl launch`, or by hand).
    Actor(cmd_actor::ActorCmd),
    /// The learner process (started by `tcl launch`, or by hand).
    Learner(cmd_learner::LearnerCmd),
    /// Evaluate a run's (or a checkpoint's) policy: mean ± std return, success rate.
    Eval(eval::EvalCmd),
    /// Latent-state probe (paper Fig. 6): R² of the hidden state from the policy's memory.
    Probe(probe::ProbeCmd),
    /// A grid of runs (tasks x algorithms x variants x seeds), resumable, with results tables.
    Sweep(sweep::SweepCmd),
    /// Roll a trained policy (with exploration noise) into an offline dataset.
    Collect(collect::CollectCmd),
    /// Learning curves of one or more runs to PNG.
    Plot(plot::PlotCmd),
    /// The sequence replay server (started by `tcl launch`, or by hand).
    Replay(cmd_replay::ReplayCmd),
    /// The link tunnel to other hosts over Zenoh (started by `tcl launch` and `tcl join`).
    Tunnel(tunnel::TunnelCmd),
    /// Run this host's share of a running run's actors (`remote.hosts`), linked to the learner host.
    Join(join::JoinCmd),
    /// Benchmarks (not tests): measured side by side with a baseline.
    #[command(subcommand)]
    Bench(BenchCmd),
}

#[derive(Subcommand)]
enum BenchCmd {
    /// iceoryx2 transitions and params vs a Unix-socket + bincode baseline.
    Transport(bench_transport::TransportBench),
    /// Env steps/s per task, next to the Python Gymnasium env in the same run.
    Env {
        /// Seconds measured per task and side.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        /// Tasks to measure (default: every registered task).
        tasks: Vec<String>,
    },
    /// Sequence store inserts/s and sampled batches/s.
    Replay(bench_replay::ReplayBench),
    /// Milliseconds per learner update, next to the same update in PyTorch (fused LSTM, f32 and autocast-bf16).
    Learner(bench_learner::LearnerBench),
    /// A process of the transport benchmark (started by it).
    #[command(hide = true)]
    TransportWorker(bench_transport::Worker),
}

/// Commands that only print (tables, listings, a dry run) end quietly when
/// the reader of their output goes away (`| head`), as a Unix tool does.
/// The processes of a run keep ignoring SIGPIPE (Rust's default): an actor
/// outlives a launcher that died, and its pipe with it.
fn quiet_on_closed_output(cmd: &Cmd) {
    let prints = matches!(cmd, Cmd::Config(_) | Cmd::Env(_) | Cmd::Sweep(sweep::SweepCmd { dry_run: true, .. }));
    if prints {
        // SAFETY: sets a signal's disposition to its default before any
        // thread is started; no handler runs.
        unsafe {
            libc::signal(libc::SIGPIPE, libc::SIG_DFL);
        }
    }
}

fn main() {
    let cli = Cli::parse();
    quiet_on_closed_output(&cli.cmd);
    let result = match cli.cmd {
        Cmd::Config(c) => c.run(),
        Cmd::Env(c) => c.run(),
        Cmd::Replay(c) => c.run(),
        Cmd::Tunnel(c) => c.run(),
        Cmd::Join(c) => c.run(),
        Cmd::Launch(c) => c.run(),
        Cmd::Actor(c) => c.run(),
        Cmd::Learner(c) => c.run(),
        Cmd::Eval(c) => c.run(),
        Cmd::Plot(c) => c.run(),
        Cmd::Sweep(c) => c.run(),
        Cmd::Collect(c) => c.run(),
        Cmd::Probe(c) => c.run(),
        Cmd::Bench(BenchCmd::Transport(b)) => b.run(),
        Cmd::Bench(BenchCmd::Env { seconds, tasks }) => bench_env(seconds, &tasks),
        Cmd::Bench(BenchCmd::Replay(b)) => b.run(),
        Cmd::Bench(BenchCmd::Learner(b)) => b.run(),
        Cmd::Bench(BenchCmd::TransportWorker(w)) => w.run(),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(exit::code(&e));
    }
}

/// `tcl bench env`: Rust and Python side by side, one task at a time; per
/// wall second and per CPU second (the fairer ratio on a busy machine).
fn bench_env(seconds: f64, tasks: &[String]) -> anyhow::Result<()> {
    let names: Vec<String> = if tasks.is_empty() { actor::tasks().iter().map(|t| t.name.to_string()).collect() } else { tasks.to_vec() };
    println!("| task | Rust steps/s | Python steps/s | ratio | Rust steps/CPU-s | Python steps/CPU-s | ratio |");
    println!("|---|---|---|---|---|---|---|");
    let cpu = |r: &actor::bench::BenchResult| r.steps_per_cpu_s().map(|v| format!("{v:.0}")).unwrap_or_else(|| "-".into());
    for name in &names {
        let rust = actor::bench::env_steps(name, seconds)?;
        match actor::bench::python_env_steps(name, seconds) {
            Ok(py) => {
                let cpu_ratio = match (rust.steps_per_cpu_s(), py.steps_per_cpu_s()) {
                    (Some(a), Some(b)) => format!("{:.1}x", a / b),
                    _ => String::new(),
                };
                println!(
                    "| {name} | {:.0} | {:.0} | {:.1}x | {} | {} | {cpu_ratio} |",
                    rust.steps_per_s(),
                    py.steps_per_s(),
                    rust.steps_per_s() / py.steps_per_s(),
                    cpu(&rust),
                    cpu(&py)
                )
            }
            Err(e) => println!("| {name} | {:.0} | ({e}) | | {} | | |", rust.steps_per_s(), cpu(&rust)),
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The command lines the launcher gives its children parse, whatever
    /// the run id looks like.
    #[test]
    fn the_launchers_child_command_lines_parse() {
        let common = |sub: &str| vec![sub.to_string(), "--config=runs/r/config.toml".into(), "--run-id=-looks-like-a-flag".into()];
        let mut evaluator = supervise::evaluator_args(&common("actor"), 12_000);
        supervise::restart_evaluator_args(&mut evaluator, 15_000);
        assert!(evaluator.ends_with(&["--evaluated-to".to_string(), "15000".to_string()]), "{evaluator:?}");
        let actor = supervise::actor_args(&common("actor"), 1, proto::plan::ActorShare { steps: 500, start: 100, before: 2_000 }, 7);
        for args in [evaluator, actor, common("replay"), common("learner")] {
            let line = std::iter::once("tcl".to_string()).chain(args.iter().cloned());
            if let Err(e) = Cli::try_parse_from(line) {
                panic!("{args:?}: {e}");
            }
        }
        // --evaluated-to belongs to the evaluator only.
        let bad = ["tcl", "actor", "--config=c", "--run-id=r", "--actor", "0", "--evaluated-to", "5"];
        assert!(Cli::try_parse_from(bad).is_err());
    }
}
