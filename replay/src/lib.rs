//! `replay`: the sequence replay server behind Algorithm 2. It owns the
//! storage of transitions per (actor, env) stream, window sampling, the
//! samples-per-insert rate limiter, crash-safe checkpoints and datasets; it
//! must not run networks nor step environments. Its modules:
//!
//! - [`store`]: the [`SequenceStore`] (FIFO ring of transitions with stream links).
//! - [`sample`]: uniform window starts and windows written into a batch view.
//! - [`on_policy`]: the FIFO of fresh complete episodes that PPO trains on.
//! - [`limiter`]: the [`RateLimiter`] (Reverb's SampleToInsertRatio).
//! - [`staging`]: frames drained from shared memory, waiting for the limiter.
//! - [`checkpoint`]: the crash-safe buffer file (also the `tclr` dataset format).
//! - [`meta_codec`]: the checkpoint metadata's bytes, decoded with explicit bounds.
//! - [`wal`]: the insert log beside it (what a kill -9 between checkpoints would lose).
//! - [`fuzz`]: the fuzz targets' entry points (checkpoint and log decoders).
//! - [`minari`]: Minari 0.5 datasets (HDF5), export and import.
//! - [`server`]: the replay process loop (its metrics: `proto::metrics::ReplayMetrics`).

pub mod checkpoint;
pub mod fuzz;
pub mod limiter;
pub mod meta_codec;
pub mod minari;
pub mod on_policy;
pub mod sample;
pub mod server;
pub mod staging;
pub mod store;
pub mod wal;

pub use limiter::RateLimiter;
pub use store::{Dims, SequenceStore};
