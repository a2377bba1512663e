//! Helpers shared by the `tcl` process tests.
#![allow(dead_code)]

pub mod netns;
pub mod run;

use std::process::Child;
use std::time::{Duration, Instant};

pub const TCL: &str = env!("CARGO_BIN_EXE_tcl");

/// A child process killed when dropped.
pub struct Proc(pub Child);

impl Drop for Proc {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

/// Polls `f` every 20 ms until it holds; panics naming `what` after `timeout`.
pub fn wait_for(what: &str, timeout: Duration, mut f: impl FnMut() -> bool) {
    let end = Instant::now() + timeout;
    while !f() {
        assert!(Instant::now() < end, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Polls `f` until it returns a value.
pub fn wait_some<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let mut out = None;
    wait_for(what, timeout, || {
        out = f();
        out.is_some()
    });
    out.unwrap()
}

pub fn kill(pid: i32, sig: i32) {
    // SAFETY: kill(2) on a pid the test started.
    unsafe { libc::kill(pid, sig) };
}

/// The text of `http://127.0.0.1:{port}/metrics`, if it answers.
pub fn scrape(port: u16) -> Option<String> {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(("127.0.0.1", port)).ok()?;
    s.set_read_timeout(Some(Duration::from_secs(2))).ok()?;
    s.write_all(b"GET /metrics HTTP/1.0\r\nHost: 127.0.0.1\r\n\r\n").ok()?;
    let mut body = String::new();
    s.read_to_string(&mut body).ok()?;
    Some(body)
}

/// The value of series `name` (with or without labels) in a scrape.
pub fn metric(text: &str, name: &str) -> Option<f64> {
    text.lines()
        .find(|l| l.strip_prefix(name).is_some_and(|rest| rest.starts_with(' ') || rest.starts_with('{')))
        .and_then(|l| l.rsplit(' ').next()?.parse().ok())
}
