//! `actor`: the `Env` trait, the environments, the hardware plug-in
//! boundary and the acting loop. It owns stepping environments; it must not
//! know how the replay stores data nor depend on libtorch (the networks sit
//! behind [`acting::Policy`]).
//!
//! - [`env`]: the [`Env`] trait (Gymnasium semantics), its results, the
//!   typed [`EnvError`], the one check of which [`TaskOption`]s a task
//!   takes, and the helpers the environments share.
//! - [`pendulum`], [`lunar_lander`], [`mujoco`] (the Adroit pen and the
//!   dm_control quadruped on MuJoCo): the environments; registered by task
//!   name in [`tasks`] (each entry declares the options it takes), built by
//!   [`make_env`], their specs given by [`task_spec`] without building one.
//! - [`exec`]: environments behind a driver process (the hardware plug-in,
//!   `PLUGIN.md`), its protocol and watchdog.
//! - [`acting`]: the acting loop of an actor process (its metrics:
//!   `proto::metrics::ActorMetrics`).
//! - [`snapshot_eval`]: an offline run's evaluator, which evaluates the
//!   learner's snapshots every so many updates.
//! - [`policy`]: the random policy and the privileged heuristic
//!   controllers (a port of Gymnasium's lander heuristic).
//! - [`rollout`]: rolling out one episode and writing it as CSV; parsing
//!   action and initial-state files (what `tcl env rollout` runs).
//! - [`bench`]: env steps per second, next to Gymnasium's.
//! - [`python`]: locating the project venv's Python and the reference
//!   scripts in `actor/py/`.
//! - [`rng`]: the seeded generator behind every random draw.

pub mod acting;
pub mod bench;
pub mod env;
pub mod exec;
pub mod lunar_lander;
pub mod mujoco;
pub mod pendulum;
pub mod policy;
pub mod python;
pub mod rng;
pub mod rollout;
pub mod snapshot_eval;

pub use env::{Env, EnvError, EnvOptions, Info, Reset, Step, TaskOption};
pub use proto::spec::{EnvSpec, ObsField};

/// A registered task: its name and a one-line description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskInfo {
    pub name: &'static str,
    pub description: &'static str,
    /// The reference environment it conforms to (tested against it).
    pub conforms_to: &'static str,
    /// What the reference observes that this task does not ("-" for none).
    pub removed: &'static str,
}

struct Registered {
    info: TaskInfo,
    /// The task-specific options it takes (checked by [`EnvOptions::check`]).
    takes: &'static [TaskOption],
    /// Its spec under the options, without building the environment.
    spec: fn(&EnvOptions) -> Result<EnvSpec, EnvError>,
    make: fn(&EnvOptions) -> Result<Box<dyn Env>, EnvError>,
}

fn boxed<E: Env + 'static>(env: Result<E, EnvError>) -> Result<Box<dyn Env>, EnvError> {
    env.map(|e| Box::new(e) as Box<dyn Env>)
}

const REGISTRY: &[Registered] = &[
    Registered {
        info: TaskInfo { name: "pendulum", description: "Gymnasium Pendulum-v1 swing-up; observes cos θ, sin θ, θ̇", conforms_to: "Gymnasium Pendulum-v1", removed: "-" },
        takes: &[],
        spec: |o| env::apply_options(pendulum::spec(pendulum::Variant::Full), o),
        make: |o| boxed(pendulum::Pendulum::new(pendulum::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pendulum-p",
            description: "Pendulum-v1 with the angular velocity removed; observes cos θ, sin θ", conforms_to: "Gymnasium Pendulum-v1", removed: "angular velocity (pomdp-baselines' Pendulum-P)",
        },
        takes: &[],
        spec: |o| env::apply_options(pendulum::spec(pendulum::Variant::Partial), o),
        make: |o| boxed(pendulum::Pendulum::new(pendulum::Variant::Partial, o)),
    },
    Registered {
        info: TaskInfo {
            name: "lunar-lander",
            description: "Gymnasium LunarLander-v3, continuous, on Box2D; observes the 8 Gymnasium values", conforms_to: "Gymnasium LunarLanderContinuous-v3 (LunarLander-v3, continuous=True)", removed: "-",
        },
        takes: &[],
        spec: |o| env::apply_options(lunar_lander::spec(lunar_lander::Variant::Full), o),
        make: |o| boxed(lunar_lander::LunarLander::new(lunar_lander::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "lunar-lander-p",
            description: "continuous LunarLander-v3 with velocities removed; observes x, y, angle, leg contacts", conforms_to: "Gymnasium LunarLanderContinuous-v3 (LunarLander-v3, continuous=True)", removed: "x and y velocity, angular velocity",
        },
        takes: &[],
        spec: |o| env::apply_options(lunar_lander::spec(lunar_lander::Variant::Partial), o),
        make: |o| boxed(lunar_lander::LunarLander::new(lunar_lander::Variant::Partial, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pen",
            description: "gymnasium-robotics AdroitHandPen-v1 on MuJoCo, 100 steps; observes v1's 45 values (object pose included)", conforms_to: "gymnasium-robotics AdroitHandPen-v1", removed: "-",
        },
        takes: mujoco::pen::OPTIONS,
        spec: |o| mujoco::pen::spec_with(mujoco::pen::Variant::Full, o),
        make: |o| boxed(mujoco::pen::Pen::new(mujoco::pen::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pen-touch",
            description: "AdroitHandPen-v1 by touch: observes 24 joint angles, 21 touch sensors and the goal (51), no object pose", conforms_to: "gymnasium-robotics AdroitHandPen-v1", removed: "object position, orientation and velocity, goal-relative terms (touch sensors added)",
        },
        takes: mujoco::pen::OPTIONS,
        spec: |o| mujoco::pen::spec_with(mujoco::pen::Variant::Touch, o),
        make: |o| boxed(mujoco::pen::Pen::new(mujoco::pen::Variant::Touch, o)),
    },
    Registered {
        info: TaskInfo {
            name: "quadruped-walk",
            description: "dm_control quadruped walk, action repeat 2; observes dm_control's 78 state values", conforms_to: "dm_control suite quadruped walk", removed: "-",
        },
        takes: mujoco::quadruped::OPTIONS,
        spec: |o| mujoco::quadruped::spec_with(mujoco::quadruped::Variant::State, o),
        make: |o| boxed(mujoco::quadruped::Quadruped::new(mujoco::quadruped::Variant::State, o)),
    },
    Registered {
        info: TaskInfo {
            name: "quadruped-walk-pixels",
            description: "dm_control quadruped walk, action repeat 2; observes 64x64 RGB (CHW), blanked with probability 0.5", conforms_to: "dm_control suite quadruped walk (pixels from camera 2)", removed: "the whole state (64x64 RGB instead, half the frames blanked)",
        },
        takes: mujoco::quadruped::OPTIONS,
        spec: |o| mujoco::quadruped::spec_with(mujoco::quadruped::Variant::Pixels, o),
        make: |o| boxed(mujoco::quadruped::Quadruped::new(mujoco::quadruped::Variant::Pixels, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pick-screwdriver-touch",
            description: "the paper's Pick Screwdriver on the Adroit hand and arm (relocate model), 200 steps; observes fingertip forces and contact points, 21 touch sensors, 30 joint angles, the last action (111)",
            conforms_to: "gymnasium-robotics AdroitHandRelocate-v1 (arm and hand)",
            removed: "object pose and target (relocate's ball replaced by a screwdriver on a rack; touch and fingertip forces added)",
        },
        takes: mujoco::screwdriver::OPTIONS,
        spec: mujoco::screwdriver::spec_with,
        make: |o| boxed(mujoco::screwdriver::PickScrewdriver::new(o)),
    },
    Registered {
        info: TaskInfo {
            name: "hook-pull-tab-touch",
            description: "the paper's Hook pull-tab: a finger with a nail hooks a can's tab by touch, 100 steps; observes its force and contact point, its 3 joints, the last action (12)",
            conforms_to: "- (this project's model)",
            removed: "the can's position (random within 1 cm) and the tab's angle",
        },
        takes: mujoco::pull_tab::OPTIONS,
        spec: mujoco::pull_tab::spec_with,
        make: |o| boxed(mujoco::pull_tab::PullTab::new(o)),
    },
];

/// The registered tasks, in a stable order.
pub fn tasks() -> Vec<TaskInfo> {
    REGISTRY.iter().map(|r| r.info).collect()
}

/// Builds the environment registered as `task`.
pub fn make_env(task: &str, options: &EnvOptions) -> Result<Box<dyn Env>, EnvError> {
    // `exec:<command line>`: a driver process behind the plug-in boundary.
    if task.starts_with(exec::TASK_PREFIX) {
        return boxed(exec::make(task, options));
    }
    let r = registered(task)?;
    options.check(task, r.takes)?;
    (r.make)(options)
}

/// The spec `make_env(task, options)` would have, without building the
/// environment (the quadruped tasks read their model for its sizes; the
/// others are pure). A driver's spec is known only from its hello.
pub fn task_spec(task: &str, options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    let r = registered(task)?;
    options.check(task, r.takes)?;
    (r.spec)(options)
}

fn registered(task: &str) -> Result<&'static Registered, EnvError> {
    REGISTRY
        .iter()
        .find(|r| r.info.name == task)
        .ok_or_else(|| EnvError::UnknownTask { task: task.into(), known: REGISTRY.iter().map(|r| r.info.name.to_string()).collect() })
}

/// The registered tasks that take `option`.
pub fn tasks_taking(option: TaskOption) -> Vec<&'static str> {
    REGISTRY.iter().filter(|r| r.takes.contains(&option)).map(|r| r.info.name).collect()
}
