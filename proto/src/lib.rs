//! `proto`: what the processes of TCL-RL agree on — every contract between
//! them, typed. It owns the config schema and its validation, the resolved
//! [`plan::Plan`] that derives the batch layout and service sizes once, env
//! specs, report lines, wire headers and the iceoryx2 transport. It must not
//! depend on tch, MuJoCo or any other crate of the workspace. Its modules:
//!
//! - [`choices`]: the config's enumerated values (algorithm, device,
//!   snapshot source, task) as types.
//! - [`config`]: the TOML config schema, its defaults and validation.
//! - [`durable`]: files replaced whole or not at all, fsynced.
//! - [`fuzz`]: the fuzz targets' entry points (arbitrary bytes in).
//! - [`metrics`]: one way to declare a process's Prometheus metrics.
//! - [`plan`]: the config resolved with its task's spec: batch layout,
//!   service sizes, actor count, metrics ports.
//! - [`report`]: the report lines actors and the learner print and the
//!   launcher reads back.
//! - [`rng`]: the small seeded random number generator.
//! - [`spec`]: environment specs (observation layout, action bounds).
//! - [`test_pattern`]: deterministic transition streams for transport tests
//!   and benchmarks.
//! - [`transport`]: the iceoryx2 transport, its service names and ports.
//! - [`wire`]: the headers that travel in shared memory and their checks;
//!   the batch payload's arrays and views.

pub mod choices;
pub mod config;
pub mod durable;
pub mod fuzz;
pub mod metrics;
pub mod plan;
pub mod report;
pub mod rng;
pub mod spec;
pub mod test_pattern;
pub mod transport;
pub mod wire;

pub use config::{Config, ConfigError};
pub use transport::{Sizing, Transport, TransportError};
