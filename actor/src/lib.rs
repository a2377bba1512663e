//! `actor`: the `Env` trait, the environments and the acting loop.
//!
//! - [`env`]: the [`Env`] trait (Gymnasium semantics), its results, the
//!   typed [`EnvError`] and the helpers the environments share.
//! - [`pendulum`], [`lunar_lander`], [`mujoco`] (the Adroit pen and the
//!   dm_control quadruped on MuJoCo): the environments; registered by task
//!   name in [`tasks`] and built by [`make_env`].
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

pub use env::{Env, EnvError, EnvOptions, Info, Reset, Step};
pub use proto::spec::{EnvSpec, ObsField};

/// A registered task: its name and a one-line description.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TaskInfo {
    pub name: &'static str,
    pub description: &'static str,
}

struct Registered {
    info: TaskInfo,
    make: fn(&EnvOptions) -> Result<Box<dyn Env>, EnvError>,
}

fn boxed<E: Env + 'static>(env: Result<E, EnvError>) -> Result<Box<dyn Env>, EnvError> {
    env.map(|e| Box::new(e) as Box<dyn Env>)
}

const REGISTRY: &[Registered] = &[
    Registered {
        info: TaskInfo { name: "pendulum", description: "Gymnasium Pendulum-v1 swing-up; observes cos θ, sin θ, θ̇" },
        make: |o| boxed(pendulum::Pendulum::new(pendulum::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pendulum-p",
            description: "Pendulum-v1 with the angular velocity removed; observes cos θ, sin θ",
        },
        make: |o| boxed(pendulum::Pendulum::new(pendulum::Variant::Partial, o)),
    },
    Registered {
        info: TaskInfo {
            name: "lunar-lander",
            description: "Gymnasium LunarLander-v3, continuous, on Box2D; observes the 8 Gymnasium values",
        },
        make: |o| boxed(lunar_lander::LunarLander::new(lunar_lander::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "lunar-lander-p",
            description: "continuous LunarLander-v3 with velocities removed; observes x, y, angle, leg contacts",
        },
        make: |o| boxed(lunar_lander::LunarLander::new(lunar_lander::Variant::Partial, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pen",
            description: "gymnasium-robotics AdroitHandPen-v1 on MuJoCo, 100 steps; observes v1's 45 values (object pose included)",
        },
        make: |o| boxed(mujoco::pen::Pen::new(mujoco::pen::Variant::Full, o)),
    },
    Registered {
        info: TaskInfo {
            name: "pen-touch",
            description: "AdroitHandPen-v1 by touch: observes 24 joint angles, 21 touch sensors and the goal (51), no object pose",
        },
        make: |o| boxed(mujoco::pen::Pen::new(mujoco::pen::Variant::Touch, o)),
    },
    Registered {
        info: TaskInfo {
            name: "quadruped-walk",
            description: "dm_control quadruped walk, action repeat 2; observes dm_control's 78 state values",
        },
        make: |o| boxed(mujoco::quadruped::Quadruped::new(mujoco::quadruped::Variant::State, o)),
    },
    Registered {
        info: TaskInfo {
            name: "quadruped-walk-pixels",
            description: "dm_control quadruped walk, action repeat 2; observes 64x64 RGB (CHW), blanked with probability 0.5",
        },
        make: |o| boxed(mujoco::quadruped::Quadruped::new(mujoco::quadruped::Variant::Pixels, o)),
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
    match REGISTRY.iter().find(|r| r.info.name == task) {
        Some(r) => (r.make)(options),
        None => Err(EnvError::UnknownTask { task: task.into(), known: REGISTRY.iter().map(|r| r.info.name.to_string()).collect() }),
    }
}
