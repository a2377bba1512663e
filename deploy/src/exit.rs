//! Exit codes of the `tcl` process commands, read by the launcher: 1 for a
//! failure a restart may cure (a crash, a lost transport), [`PERMANENT`]
//! for one it cannot: input found bad at start (an offline dataset smaller
//! than `replay.min_size`, a config that does not load) or a role of the
//! run already held by a live process; clap's [`USAGE`] for a command line
//! it cannot parse. The launcher restarts the first with backoff and stops
//! the run on the others, naming the process and its log.

use proto::TransportError;
use replay::server::ServerError;

/// The exit code of a failure no restart can cure.
pub const PERMANENT: i32 = 3;

/// The exit code of a command line the process could not parse (clap's).
/// The launcher made that command line, so a restart would repeat it.
pub const USAGE: i32 = 2;

/// Whether a child's exit `code` says a restart cannot cure its failure.
pub fn is_permanent_code(code: Option<i32>) -> bool {
    matches!(code, Some(PERMANENT) | Some(USAGE))
}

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
        assert!(is_permanent_code(Some(PERMANENT)) && is_permanent_code(Some(USAGE)));
        assert!(!is_permanent_code(Some(1)) && !is_permanent_code(None), "a crash or a signal is restarted");
    }

    #[test]
    fn a_command_line_clap_refuses_exits_with_usage() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[arg(long)]
            run_id: String,
        }
        let e = Cli::try_parse_from(["tcl", "--run-id", "-metrics"]).err().expect("a value like a flag is refused");
        assert_eq!(e.exit_code(), USAGE);
        assert_eq!(Cli::try_parse_from(["tcl", "--run-id=-metrics"]).unwrap().run_id, "-metrics", "the = form takes any id");
    }
}
