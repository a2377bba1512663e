//! Process plumbing shared by the `tcl` subcommands that run as services:
//! a stop flag set by SIGINT/SIGTERM, and the Prometheus `/metrics`
//! endpoint on 127.0.0.1.

use anyhow::{Context, Result};
use prometheus_client::registry::Registry;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

static STOP: AtomicBool = AtomicBool::new(false);

extern "C" fn on_signal(_: libc::c_int) {
    STOP.store(true, Ordering::SeqCst);
}

/// The process-wide stop flag, set on SIGINT or SIGTERM.
pub fn stop_flag() -> &'static AtomicBool {
    // SAFETY: the handler only stores to an atomic, which is signal-safe.
    unsafe {
        libc::signal(libc::SIGINT, on_signal as *const () as libc::sighandler_t);
        libc::signal(libc::SIGTERM, on_signal as *const () as libc::sighandler_t);
    }
    &STOP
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
