//! `tcl`: the command line of TCL-RL.

mod bench_transport;
mod cmd_config;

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
    /// Benchmarks (not tests): measured side by side with a baseline.
    #[command(subcommand)]
    Bench(BenchCmd),
}

#[derive(Subcommand)]
enum BenchCmd {
    /// iceoryx2 transitions and params vs a Unix-socket + bincode baseline.
    Transport(bench_transport::TransportBench),
    /// A process of the transport benchmark (started by it).
    #[command(hide = true)]
    TransportWorker(bench_transport::Worker),
}

fn main() {
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Config(c) => c.run(),
        Cmd::Bench(BenchCmd::Transport(b)) => b.run(),
        Cmd::Bench(BenchCmd::TransportWorker(w)) => w.run(),
    };
    if let Err(e) = result {
        eprintln!("error: {e:#}");
        std::process::exit(1);
    }
}
