//! `tcl env`: list the registered tasks, print a task's spec, and roll out
//! one episode to CSV. Only argument parsing and printing live here; the
//! rollout itself is `actor::rollout::rollout_files`.

use std::path::PathBuf;

use anyhow::Context;
use clap::{Args, Subcommand, ValueEnum};

#[derive(Debug, Subcommand)]
pub enum EnvCmd {
    /// List the registered tasks: a line of description each, the reference
    /// environment it conforms to and what it removes from its observation.
    List,
    /// Print a task's spec: observation layout, action bounds, limits,
    /// info scalars, privileged state and settable initial state.
    Info {
        /// Task name (see `tcl env list`).
        task: String,
        /// Print the spec as TOML instead of a table.
        #[arg(long)]
        toml: bool,
    },
    /// Roll out one episode and write it as CSV (one row per step: t,
    /// observation, action, reward, terminated, truncated, next
    /// observation, info scalars, privileged state).
    Rollout(RolloutArgs),
    /// Draw a task's state after some steps of a built-in policy to a PNG
    /// (from the task's `side` camera; the two robot tasks have one).
    Render(RenderArgs),
    /// Be a simulated robot behind the hardware plug-in boundary: speak the
    /// exec protocol (PLUGIN.md) on stdin/stdout with TASK as the robot, e.g.
    /// `env.exec_actors = ["tcl env driver --task hook-pull-tab-touch"]`.
    Driver(crate::driver::DriverArgs),
}

#[derive(Debug, Args)]
pub struct RenderArgs {
    /// Task name (see `tcl env list`).
    #[arg(long)]
    pub task: String,
    /// Seed of the episode.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Policy choosing the actions before the frame.
    #[arg(long, value_enum, default_value_t = PolicyArg::Heuristic)]
    pub policy: PolicyArg,
    /// Steps before the frame (it stops early where the episode ends).
    #[arg(long, default_value_t = 0)]
    pub steps: usize,
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// The PNG to write.
    #[arg(long)]
    pub out: PathBuf,
}

/// Which built-in policy chooses the actions.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum PolicyArg {
    /// Uniform random actions within the bounds, seeded by --seed.
    Random,
    /// The task's heuristic controller (reads the privileged state).
    Heuristic,
}

#[derive(Debug, Args)]
pub struct RolloutArgs {
    /// Task name (see `tcl env list`).
    #[arg(long)]
    pub task: String,
    /// Seed of the episode (terrain, initial state, noise, random policy).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Initial-state file: `name = value` lines for the task's initial-state
    /// components (see `tcl env info TASK`), e.g. `theta` and `theta_dot`
    /// for the pendulum; the lander's terrain heights, position, angle,
    /// velocities and initial force.
    #[arg(long)]
    pub state: Option<PathBuf>,
    /// Actions file: CSV, one action per line (`#` comments allowed).
    #[arg(long, conflicts_with = "policy")]
    pub actions: Option<PathBuf>,
    /// Policy choosing the actions when no actions file is given.
    #[arg(long, value_enum, default_value_t = PolicyArg::Random)]
    pub policy: PolicyArg,
    /// Stop after this many steps at most (default: the whole episode).
    #[arg(long)]
    pub steps: Option<usize>,
    /// Where to write the CSV.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write the episode's initial state here, in the --state format,
    /// so that `--seed S --state FILE` replays it.
    #[arg(long)]
    pub save_state: Option<PathBuf>,
}

impl EnvCmd {
    pub fn run(self) -> anyhow::Result<()> {
        match self {
            EnvCmd::List => {
                for t in actor::tasks() {
                    println!("{:<22} {}", t.name, t.description);
                    println!("{:<22}   conforms to: {}; removed: {}", "", t.conforms_to, t.removed);
                }
            }
            EnvCmd::Info { task, toml } => {
                let env = actor::make_env(&task, &actor::EnvOptions::default())?;
                let text = if toml { toml::to_string(env.spec()).context("writing the spec as TOML")? } else { env.spec().to_string() };
                // A reader that stops early (`| head`) is not an error.
                use std::io::Write;
                match std::io::stdout().lock().write_all(text.as_bytes()) {
                    Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => return Err(e.into()),
                    _ => {}
                }
            }
            EnvCmd::Rollout(a) => {
                let files = actor::rollout::RolloutFiles {
                    task: a.task,
                    seed: a.seed,
                    state: a.state,
                    actions: a.actions,
                    heuristic: a.policy == PolicyArg::Heuristic,
                    max_steps: a.steps,
                    out: a.out.clone(),
                    save_state: a.save_state,
                };
                let s = actor::rollout::rollout_files(&files)?;
                let end = if s.terminated {
                    "terminated"
                } else if s.truncated {
                    "truncated"
                } else {
                    "stopped"
                };
                println!("{} steps ({end}), return {:.3}, written to {}", s.steps, s.episode_return, a.out.display());
            }
            EnvCmd::Render(a) => render(&a)?,
            EnvCmd::Driver(a) => a.run()?,
        }
        Ok(())
    }
}

/// `tcl env render`: steps a built-in policy, then writes the frame.
fn render(a: &RenderArgs) -> anyhow::Result<()> {
    if a.width == 0 || a.height == 0 || a.width > 640 || a.height > 480 {
        anyhow::bail!("--width {} --height {}: each from 1 to the models' offscreen buffer, 640 x 480", a.width, a.height);
    }
    let mut env = actor::make_env(&a.task, &actor::EnvOptions::default())?;
    let spec = env.spec().clone();
    let mut policy: Box<dyn actor::policy::Policy> = match a.policy {
        PolicyArg::Heuristic => actor::policy::heuristic_for(&a.task).with_context(|| format!("{} has no heuristic controller; use --policy random", a.task))?,
        PolicyArg::Random => Box::new(actor::policy::RandomPolicy::new(&spec, a.seed)),
    };
    let first = env.reset(a.seed)?;
    let (mut obs, mut info) = (first.obs, first.info);
    let mut taken = 0;
    while taken < a.steps {
        let s = env.step(&policy.act(&obs, &info))?;
        taken += 1;
        if s.done() {
            break;
        }
        (obs, info) = (s.obs, s.info);
    }
    let rgb = env.render(a.width, a.height)?;
    image::save_buffer(&a.out, &rgb, a.width as u32, a.height as u32, image::ColorType::Rgb8).with_context(|| format!("write {}", a.out.display()))?;
    println!("{} after {taken} steps (seed {}): {} x {} written to {}", a.task, a.seed, a.width, a.height, a.out.display());
    Ok(())
}
