//! placeholder-free empty crate, filled by its issue.
