//! `tests`: the multi-process end-to-end, fault and bad-input tests of the
//! transport (`tests/transport.rs`, with the `transport-peer` process in
//! `src/bin`). This library holds the helpers they share: unique run ids,
//! service sizes and child processes that never outlive a test. It owns no
//! production code.

use proto::transport::Sizing;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};
use std::time::Duration;

/// Service sizes every test process uses.
pub fn test_sizing() -> Sizing {
    Sizing {
        max_publishers: 8,
        max_param_subscribers: 8,
        max_nodes: 24,
        transition_buffer: 256,
        stall_timeout: Duration::from_millis(500),
        resend_bytes: 16 << 20,
        resend_after: Duration::from_secs(1),
        first_remote: 8,
        link_window: u64::MAX,
    }
}

/// A run id no other test or run uses.
pub fn unique_run(tag: &str) -> String {
    static N: AtomicU32 = AtomicU32::new(0);
    format!("t-{tag}-{}-{}", std::process::id(), N.fetch_add(1, Ordering::Relaxed))
}

/// A child process killed when dropped.
pub struct Peer(pub Child);

impl Peer {
    /// Starts the `transport-peer` binary with `args`, stdin and stdout piped.
    pub fn spawn(exe: &str, args: &[String]) -> Peer {
        let child = Command::new(exe)
            .args(args)
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .spawn()
            .expect("spawn transport-peer");
        Peer(child)
    }

    /// Reads one line of the child's stdout.
    pub fn line(&mut self) -> String {
        use std::io::Read;
        let out = self.0.stdout.as_mut().expect("piped stdout");
        let mut line = Vec::new();
        let mut byte = [0u8; 1];
        while out.read(&mut byte).unwrap_or(0) == 1 && byte[0] != b'\n' {
            line.push(byte[0]);
        }
        String::from_utf8_lossy(&line).into_owned()
    }

    /// Closes the child's stdin: a lingering peer takes it as its cue to end.
    pub fn release(&mut self) {
        drop(self.0.stdin.take());
    }

    /// Waits for a normal exit.
    pub fn wait_ok(&mut self) {
        let st = self.0.wait().expect("wait");
        assert!(st.success(), "peer failed: {st}");
    }
}

impl Drop for Peer {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}
