//! Helpers shared by the `tcl` process tests.
#![allow(dead_code)]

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
