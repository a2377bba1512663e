//! The seeded generator lives in `proto::rng` (shared by actors, replay and
//! learner); re-exported here for the environments.

pub use proto::rng::*;
