//! `replay`: the sequence replay server behind Algorithm 2 — storage of
//! transitions per (actor, env) stream, uniform window sampling, the
//! samples-per-insert rate limiter, crash-safe checkpoints and datasets
//! (the project's format and Minari HDF5).

pub mod checkpoint;
pub mod limiter;
pub mod minari;
pub mod sample;
pub mod store;

pub use limiter::RateLimiter;
pub use store::{Dims, SequenceStore};
pub mod metrics;
pub mod server;
pub mod staging;
