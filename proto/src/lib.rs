//! `proto`: what the processes of TCL-RL agree on — wire types, service
//! names, environment specs, the config schema and the iceoryx2 transport.
//! It depends on neither tch nor MuJoCo.

pub mod config;
pub mod probe;
pub mod rng;
pub mod spec;
pub mod transport;
pub mod wire;

pub use config::{Config, ConfigError};
pub use transport::{Sizing, Transport, TransportError};
