//! Process plumbing shared by the `tcl` subcommands that run as services:
//! a stop flag set by SIGINT/SIGTERM, and the Prometheus `/metrics`
//! endpoint on 127.0.0.1.

use anyhow::{Context, Result};
use prometheus_client::registry::Registry;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

static STOP: AtomicBool = AtomicBool::new(false);
static FORCE: AtomicBool = AtomicBool::new(false);
static INSTALL: std::sync::Once = std::sync::Once::new();

/// The process-wide stop flag, set on the first SIGINT or SIGTERM (handlers
/// through `signal-hook`); a second one also sets [`forced`].
pub fn stop_flag() -> &'static AtomicBool {
    INSTALL.call_once(|| {
        for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
            // SAFETY: the handler only swaps and stores atomics, which is async-signal-safe.
            let installed = unsafe {
                signal_hook::low_level::register(sig, || {
                    if STOP.swap(true, Ordering::SeqCst) {
                        FORCE.store(true, Ordering::SeqCst);
                    }
                })
            };
            if let Err(e) = installed {
                eprintln!("warning: cannot handle signal {sig}: {e}; Ctrl-C will not stop cleanly");
            }
        }
        // A supervised child starts with both blocked (see child_tcl): one
        // that arrived while it started is handled now, as a stop.
        // SAFETY: changes this thread's signal mask only.
        unsafe {
            let set = stop_signals();
            libc::pthread_sigmask(libc::SIG_UNBLOCK, &set, std::ptr::null_mut());
        }
    });
    &STOP
}

/// SIGINT and SIGTERM as a signal set.
fn stop_signals() -> libc::sigset_t {
    // SAFETY: sigemptyset/sigaddset initialise the set they are given.
    unsafe {
        let mut set: libc::sigset_t = std::mem::zeroed();
        libc::sigemptyset(&mut set);
        libc::sigaddset(&mut set, libc::SIGINT);
        libc::sigaddset(&mut set, libc::SIGTERM);
        set
    }
}

/// A second SIGINT or SIGTERM arrived: stop now, without the grace periods.
pub fn forced() -> bool {
    FORCE.load(Ordering::SeqCst)
}

/// A `tcl` subcommand as a supervised child: in its own process group (a
/// terminal's Ctrl-C reaches only the supervisor, which stops its children
/// in order) and sent SIGTERM when the supervisor dies — also when it dies
/// while the child starts: the child begins with SIGINT and SIGTERM blocked
/// (pending, not lost, and not the default action that would end it before
/// it can stop cleanly) until [`stop_flag`] installs their handlers, and a
/// supervisor already gone by then is told by a SIGTERM of its own.
pub fn child_tcl() -> Result<std::process::Command> {
    use std::os::unix::process::CommandExt;
    // The running build itself, also once its file has been replaced (a
    // rebuild while a launcher or sweep runs): a supervisor and its children
    // are one build, so none reads a config.toml with keys it does not know.
    let path = std::env::current_exe().context("locate the tcl binary")?;
    let own = std::path::Path::new("/proc/self/exe");
    let mut cmd = std::process::Command::new(if own.exists() { own } else { path.as_path() });
    // Named as the binary's path in process listings.
    let shown = path.to_string_lossy();
    cmd.arg0(shown.strip_suffix(" (deleted)").unwrap_or(&shown));
    cmd.process_group(0);
    let supervisor = std::process::id() as libc::pid_t;
    let set = stop_signals();
    // SAFETY: sigprocmask, prctl, getppid and raise are async-signal-safe;
    // called between fork and exec (the mask survives exec).
    unsafe {
        cmd.pre_exec(move || {
            libc::sigprocmask(libc::SIG_BLOCK, &set, std::ptr::null_mut());
            libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
            if libc::getppid() != supervisor {
                libc::raise(libc::SIGTERM);
            }
            Ok(())
        });
    }
    Ok(cmd)
}

/// Serves `registry` at `http://127.0.0.1:<port>/metrics` on a background
/// thread. Port 0 disables the endpoint.
pub fn serve_metrics(registry: Registry, port: u16) -> Result<()> {
    if port == 0 {
        return Ok(());
    }
    let server = tiny_http::Server::http(("127.0.0.1", port))
        .map_err(|e| anyhow::anyhow!("{e}"))
        .with_context(|| format!("cannot serve metrics on 127.0.0.1:{port} (port taken? set metrics.base_port)"))?;
    let registry = Arc::new(registry);
    std::thread::Builder::new().name("metrics".into()).spawn(move || {
        for req in server.incoming_requests() {
            let (code, body) = if req.url() == "/metrics" {
                let mut s = String::new();
                match prometheus_client::encoding::text::encode(&mut s, &registry) {
                    Ok(()) => (200, s),
                    Err(e) => (500, e.to_string()),
                }
            } else {
                (404, "see /metrics\n".to_string())
            };
            let header = tiny_http::Header::from_bytes(&b"Content-Type"[..], &b"application/openmetrics-text; version=1.0.0; charset=utf-8"[..]).unwrap();
            let _ = req.respond(tiny_http::Response::from_string(body).with_status_code(code).with_header(header));
        }
    })?;
    Ok(())
}
