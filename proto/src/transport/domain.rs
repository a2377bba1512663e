//! The iceoryx2 domain of this process: which shared-memory world its nodes
//! and services live in. By default iceoryx2's own (its config files, else
//! its defaults). `TCL_DOMAIN=<name>` (1-16 of `[A-Za-z0-9_.-]`: iceoryx2's
//! event sockets live under the root path, and a Unix socket's path has at
//! most 108 bytes) gives the process a domain of its own: files under `<iceoryx2 root>/tcl-<name>/`
//! and shared memory prefixed `tcl_<name>_`, so that processes of two
//! domains on one machine see nothing of each other, as on two hosts. Only
//! the link tunnel (`tcl tunnel`) joins domains. Every process of one host
//! must agree, so the launcher and `tcl join` pass it on to their children.

use iceoryx2::config::Config;
use iceoryx2::prelude::{FileName, Path, SemanticString};
use std::sync::OnceLock;

/// The environment variable naming this process's domain.
pub const DOMAIN_VAR: &str = "TCL_DOMAIN";

/// The longest domain name (its event sockets' paths must fit 108 bytes).
pub const MAX_DOMAIN: usize = 16;

/// This process's domain name, if `TCL_DOMAIN` gives one.
pub fn domain() -> Option<&'static str> {
    resolved().as_ref().map(|(name, _)| name.as_str())
}

/// The iceoryx2 config every node of this process is created with.
pub fn iceoryx_config() -> &'static Config {
    match resolved() {
        Some((_, config)) => config,
        None => Config::global_config(),
    }
}

/// An error for a bad `TCL_DOMAIN`, checked once at start-up so that a
/// process never runs in a domain other than the one asked for.
pub fn check_domain() -> Result<(), String> {
    match std::env::var(DOMAIN_VAR) {
        Ok(v) if !v.is_empty() => domain_config(&v).map(|_| ()),
        _ => Ok(()),
    }
}

fn resolved() -> &'static Option<(String, Config)> {
    static DOMAIN: OnceLock<Option<(String, Config)>> = OnceLock::new();
    DOMAIN.get_or_init(|| match std::env::var(DOMAIN_VAR) {
        Ok(v) if !v.is_empty() => match domain_config(&v) {
            Ok(c) => Some((v, c)),
            // `check_domain` refuses it before any node exists; a caller
            // that skipped that check must not silently share the default
            // domain either.
            Err(e) => panic!("{e}"),
        },
        _ => None,
    })
}

/// The iceoryx2 config of domain `name`: the global one with its own root
/// directory and shared-memory prefix.
pub fn domain_config(name: &str) -> Result<Config, String> {
    if !crate::config::is_name(name) || name.len() > MAX_DOMAIN {
        return Err(format!("{DOMAIN_VAR}={name:?}: a domain is 1-{MAX_DOMAIN} characters of [A-Za-z0-9_.-]"));
    }
    // iceoryx2 warns on stderr when it finds no config file: not an error here.
    iceoryx2::prelude::set_log_level(iceoryx2::prelude::LogLevel::Error);
    let mut c = Config::global_config().clone();
    let base = String::from_utf8_lossy(c.global.root_path().as_bytes()).into_owned();
    let root = format!("{}/tcl-{name}/", base.trim_end_matches('/'));
    let path = Path::new(root.as_bytes()).map_err(|e| format!("{DOMAIN_VAR}={name:?}: root path {root}: {e:?}"))?;
    c.global.set_root_path(&path);
    let prefix = format!("tcl_{name}_");
    c.global.prefix = FileName::new(prefix.as_bytes()).map_err(|e| format!("{DOMAIN_VAR}={name:?}: prefix {prefix}: {e:?}"))?;
    Ok(c)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_domain_has_its_own_root_and_prefix_and_a_bad_name_is_refused() {
        let a = domain_config("host-a").unwrap();
        let b = domain_config("host-b").unwrap();
        let root = |c: &Config| String::from_utf8_lossy(c.global.root_path().as_bytes()).into_owned();
        assert!(root(&a).ends_with("/tcl-host-a/"), "{}", root(&a));
        assert_ne!(root(&a), root(&b));
        assert_ne!(a.global.prefix, b.global.prefix);
        assert_ne!(a.global.prefix, Config::global_config().global.prefix);
        for bad in ["no/slash", "seventeen-chars-x"] {
            let e = domain_config(bad).unwrap_err();
            assert!(e.contains("TCL_DOMAIN") && e.contains(bad), "{e}");
        }
    }
}
