//! Exit codes of the `tcl` process commands, read by the launcher: 1 for a
//! failure a restart may cure (a crash, a lost transport), [`PERMANENT`]
//! for one it cannot: input found bad at start (an offline dataset smaller
//! than `replay.min_size`, a config that does not load) or a role of the
//! run already held by a live process. The launcher restarts the first with backoff and stops the
//! run on the second, naming the process and its log.

use proto::TransportError;
use replay::server::ServerError;

/// The exit code of a failure no restart can cure.
pub const PERMANENT: i32 = 3;

/// Whether `e` (or an error it wraps) is one a restart cannot cure.
pub fn is_permanent(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        // (A checkpoint still held is not permanent: it is the process of
        // a killed launcher, shutting down; the restart after it succeeds.)
        let role_taken = |t: &TransportError| matches!(t, TransportError::RoleTaken { .. });
        // The run's config file does not change between restarts.
        c.downcast_ref::<proto::config::ConfigError>().is_some()
            || c.downcast_ref::<TransportError>().is_some_and(role_taken)
            || c.downcast_ref::<learner::LearnerError>().is_some_and(|l| matches!(l, learner::LearnerError::Transport(t) if role_taken(t)))
            || c.downcast_ref::<ServerError>().is_some_and(|s| match s {
                ServerError::DatasetTooSmall { .. } | ServerError::Dataset { .. } => true,
                ServerError::Transport(t) => role_taken(t),
                _ => false,
            })
    })
}

/// The exit code for `e`.
pub fn code(e: &anyhow::Error) -> i32 {
    if is_permanent(e) {
        PERMANENT
    } else {
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_config_that_does_not_load_is_permanent_a_crash_is_not() {
        let bad = proto::Config::from_toml("[env]\nactors = -1\n", std::path::Path::new("c.toml")).unwrap_err();
        assert_eq!(code(&anyhow::Error::from(bad).context("load the plan")), PERMANENT);
        assert_eq!(code(&anyhow::anyhow!("the replay went away")), 1);
    }
}
