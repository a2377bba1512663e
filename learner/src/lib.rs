//! `learner`: the networks of TD3+TCL and its baselines (shared with the
//! actors for inference), the losses of equations (1)-(7), a checkpointable
//! Adam, the [`Learner`] that runs one update per batch of replay windows
//! (Algorithms 1-2 of the paper), and the learner process loop
//! ([`server::run`]). It must not step environments nor know how the replay
//! stores data (it reads batches through `proto::wire::BatchView`).
//!
//! Modules: [`nets`] (which networks each algorithm has), [`layers`],
//! [`conv`] (the CNN f and g for image observations) and [`lstm`]
//! (building blocks; the LSTM with in-window resets and a hand-written
//! backward), [`params`] (flat parameter groups), [`rng`] (seeded streams),
//! [`losses`] (one function per equation), [`adam`], [`temperature`] (SAC's alpha), [`batch`] (the input),
//! [`learner`] (the update), [`ppo`] (PPO's update), [`acting`] (batched inference for actors),
//! [`acting_file`] (the published snapshot on disk), [`checkpoint`] (save /
//! resume), [`versions`] (snapshot versions that survive a crash),
//! [`server`] (the process loop), [`metrics`] (its Prometheus metrics),
//! [`bench`] (update timing), [`latent_probe`] (the paper's Fig. 6
//! regression from memory to hidden state) and [`error`].

pub mod acting;
pub mod acting_file;
pub mod adam;
pub mod batch;
pub mod bench;
pub mod checkpoint;
pub mod conv;
pub mod error;
#[cfg(test)]
mod gradient_check;
pub mod latent_probe;
pub mod layers;
pub mod learner;
pub mod losses;
pub mod metrics;
pub mod lstm;
pub mod nets;
pub mod params;
pub mod precision;
pub mod ppo;
pub mod rng;
pub mod server;
#[cfg(test)]
mod target_check;
pub mod temperature;
pub mod versions;

pub use acting::{ActState, ActingNet};
pub use batch::Batch;
pub use checkpoint::Manifest;
pub use error::{LearnerError, Result};
pub use learner::{device_from_config, tune_allocator, Learner, Losses, SnapshotSource, UpdateStats};
pub use nets::{Algo, Arch};
