//! Two network hosts for a test: network namespaces joined by a veth pair,
//! with addresses only on the link the test made, and each "host" in its
//! own iceoryx2 domain (`TCL_DOMAIN`): namespaces do not separate shared
//! memory, domains do. Deleted when dropped.

use super::TCL;
use std::process::{Command, Stdio};
use std::sync::atomic::{AtomicU32, Ordering};

pub struct NetHosts {
    pub ns: [String; 2],
    pub addr: [String; 2],
    pub domain: [String; 2],
    veth: [String; 2],
}

fn ip(args: &[&str]) -> bool {
    Command::new("ip").args(args).stdout(Stdio::null()).stderr(Stdio::null()).status().is_ok_and(|s| s.success())
}

impl NetHosts {
    /// Two hosts, or `None` (with the reason printed) where namespaces
    /// cannot be made here (not root, no iproute2).
    pub fn make(tag: &str) -> Option<NetHosts> {
        static N: AtomicU32 = AtomicU32::new(0);
        // SAFETY: getuid has no preconditions.
        if unsafe { libc::getuid() } != 0 {
            println!("skipped: network namespaces need root");
            return None;
        }
        if !ip(&["-V"]) {
            println!("skipped: no `ip` (iproute2)");
            return None;
        }
        let k = N.fetch_add(1, Ordering::Relaxed);
        let id = format!("{}{k}", std::process::id() % 100_000);
        let ns = [format!("tcl-{tag}-{id}-a"), format!("tcl-{tag}-{id}-b")];
        // Interface names are at most 15 bytes.
        let veth = [format!("tv{id}a"), format!("tv{id}b")];
        let net = 16 + (std::process::id() as u32 * 7 + k) % 200;
        let addr = [format!("10.213.{net}.1"), format!("10.213.{net}.2")];
        let domain = [format!("{tag}-{id}-a"), format!("{tag}-{id}-b")];
        let h = NetHosts { ns, addr, domain, veth };
        let ok = ip(&["netns", "add", &h.ns[0]])
            && ip(&["netns", "add", &h.ns[1]])
            && ip(&["link", "add", &h.veth[0], "netns", &h.ns[0], "type", "veth", "peer", "name", &h.veth[1], "netns", &h.ns[1]])
            && (0..2).all(|i| {
                ip(&["-n", &h.ns[i], "addr", "add", &format!("{}/24", h.addr[i]), "dev", &h.veth[i]])
                    && ip(&["-n", &h.ns[i], "link", "set", &h.veth[i], "up"])
                    && ip(&["-n", &h.ns[i], "link", "set", "lo", "up"])
            });
        if !ok {
            println!("skipped: could not make network namespaces here");
            return None;
        }
        Some(h)
    }

    /// `tcl ARGS` on host `i`, in its namespace and domain.
    pub fn tcl(&self, i: usize, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", &self.ns[i], "env", &format!("TCL_DOMAIN={}", self.domain[i]), TCL]).args(args);
        c
    }

    /// Cuts (or restores) the link between the hosts.
    pub fn set_link(&self, up: bool) {
        assert!(ip(&["-n", &self.ns[0], "link", "set", &self.veth[0], if up { "up" } else { "down" }]), "ip link set");
    }
}

impl Drop for NetHosts {
    fn drop(&mut self) {
        // Deleting a namespace deletes its end of the veth pair, and so both.
        for ns in &self.ns {
            ip(&["netns", "del", ns]);
        }
    }
}
