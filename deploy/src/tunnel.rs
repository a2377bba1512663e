//! `tcl tunnel`: the iceoryx2 link tunnel over Zenoh as a process of the
//! run, one per host. It holds the linked services open with the run's
//! sizes (`proto::transport::remote::linked`: the actor-facing services and
//! the joined hosts' boards), mirrors only those of `tcl/<run-id>/`, and
//! moves their samples and events to and from the other hosts' tunnels.
//! The learner host's tunnel listens (`--listen`, started by `tcl launch`),
//! a joined host's connects (`--connect`, started by `tcl join`).

mod counted;

use crate::plan;
use crate::serve;
use anyhow::{anyhow, Context, Result};
use iceoryx2::prelude::*;
use iceoryx2_integrations_zenoh_link_carrier::ZenohCarrier;
use iceoryx2_link::Link;
use iceoryx2_link_tunnel::Tunnel;
use proto::metrics::TunnelMetrics;
use proto::plan::Process;
use proto::transport::{domain, remote, Transport};
use std::path::PathBuf;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};
use zenoh::Wait;

#[derive(clap::Args)]
pub struct TunnelCmd {
    /// Run config (TOML): the same file on every host.
    #[arg(long)]
    config: PathBuf,
    /// Shared-memory namespace of the run (`tcl/<run-id>/`).
    #[arg(long)]
    run_id: String,
    /// Zenoh endpoint to listen on (the learner host), e.g. tcp/0.0.0.0:7447.
    #[arg(long, conflicts_with = "connect", required_unless_present = "connect")]
    listen: Option<String>,
    /// Zenoh endpoint of the learner host's tunnel (a joined host).
    #[arg(long)]
    connect: Option<String>,
    /// Port of /metrics (default: metrics.base_port + 1000; 0 = off).
    #[arg(long)]
    metrics_port: Option<u16>,
}

/// How often the tunnel looks for services that appeared or went.
const DISCOVER_EVERY: Duration = Duration::from_millis(100);

/// How often the link state is read.
const LINK_EVERY: Duration = Duration::from_millis(250);

/// Where this side's Zenoh session goes.
pub enum Endpoint<'a> {
    Listen(&'a str),
    Connect(&'a str),
}

/// A Zenoh session config: peer mode, no multicast scouting (a run's
/// tunnels find each other through the endpoint alone, never another run's
/// on the LAN), and a connecting side that keeps retrying in the background
/// (after a link loss too) instead of failing at start.
pub fn zenoh_config(ep: Endpoint<'_>) -> Result<zenoh::Config> {
    let mut c = zenoh::Config::default();
    let set = |c: &mut zenoh::Config, key: &str, value: String| c.insert_json5(key, &value).map_err(|e| anyhow!("zenoh config {key} = {value}: {e}"));
    set(&mut c, "mode", "\"peer\"".into())?;
    set(&mut c, "scouting/multicast/enabled", "false".into())?;
    if let Ok(extra) = std::env::var("TCL_ZENOH_SET") {
        for kv in extra.split(';').filter(|s| !s.is_empty()) {
            let (k, v) = kv.split_once('=').ok_or_else(|| anyhow!("TCL_ZENOH_SET: `{kv}` is not key=value"))?;
            set(&mut c, k, v.into())?;
        }
    }
    match ep {
        Endpoint::Listen(e) => set(&mut c, "listen/endpoints", format!("[{}]", json_string(e)))?,
        Endpoint::Connect(e) => {
            set(&mut c, "connect/endpoints", format!("[{}]", json_string(e)))?;
            set(&mut c, "connect/timeout_ms", "-1".into())?;
            set(&mut c, "connect/exit_on_failure", "false".into())?;
            set(&mut c, "connect/retry", "{ period_init_ms: 200, period_max_ms: 1000, period_increase_factor: 2 }".into())?;
        }
    }
    Ok(c)
}

fn json_string(s: &str) -> String {
    serde_json::Value::String(s.to_string()).to_string()
}

impl TunnelCmd {
    pub fn run(self) -> Result<()> {
        domain::check_domain().map_err(|e| anyhow!(e))?;
        let plan = plan::load(&self.config)?;
        let cfg = &plan.config;
        let stop = serve::stop_flag();
        let mut registry = proto::metrics::run_registry(&self.run_id);
        let m = TunnelMetrics::register(&mut registry);
        serve::serve_metrics(registry, self.metrics_port.unwrap_or(plan.metrics_port(Process::Tunnel)))?;
        let (ep, what) = match (&self.listen, &self.connect) {
            (Some(l), _) => (Endpoint::Listen(l), format!("listening on {l}")),
            (None, Some(c)) => (Endpoint::Connect(c), format!("connecting to {c}")),
            (None, None) => unreachable!("clap requires one"),
        };
        let t = Transport::open(&self.run_id, "tunnel", plan.sizing())?;
        // IOX2_LOG_LEVEL=trace shows what every bridge moves (the link's own log).
        iceoryx2::prelude::set_log_level_from_env_or(LogLevel::Error);
        let monitor = std::env::var("IOX2_LOG_LEVEL").is_ok_and(|l| l.eq_ignore_ascii_case("trace"));
        let hosts: Vec<String> = cfg.remote.host_list().into_iter().map(|h| h.name).collect();
        let _held = t.hold_linked_services(&hosts)?;
        let replay_wake = t.transitions_ready_notifier()?;
        let session = zenoh::open(zenoh_config(ep)?).wait().map_err(|e| anyhow!("zenoh session {what}: {e}"))?;
        let carrier = ZenohCarrier::open(session.clone()).map_err(|e| anyhow!("zenoh carrier: {e}"))?;
        let prefix = format!("tcl/{}/", self.run_id);
        let node_name = format!("{prefix}tunnel-link");
        let node = NodeBuilder::new()
            .config(domain::iceoryx_config())
            .name(&NodeName::new(&node_name).map_err(|e| anyhow!("node name {node_name}: {e:?}"))?)
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| anyhow!("the tunnel's node {node_name}: {e:?}"))?;
        let counted = counted::Counted::new(carrier, m.clone(), prefix.clone());
        let totals = counted.totals();
        let filter_prefix = prefix.clone();
        let link = Link::new(node, Tunnel::new(counted, domain::iceoryx_config()));
        let link = if monitor { link.with_monitoring() } else { link };
        let mut link = link.with_filter(move |name: &ServiceName| name.as_str().strip_prefix(filter_prefix.as_str()).is_some_and(remote::linked));
        let wake = link.listener().map_err(|e| anyhow!("the tunnel's wake listener: {e:?}"))?;
        eprintln!("tcl tunnel: run {} {what}, domain {}", self.run_id, domain::domain().unwrap_or("default"));
        let poll = Duration::from_millis(cfg.remote.poll_ms);
        let (mut last_discover, mut last_link) = (Instant::now() - DISCOVER_EVERY, Instant::now() - LINK_EVERY);
        let mut up = false;
        while !stop.load(Ordering::Relaxed) {
            if last_discover.elapsed() >= DISCOVER_EVERY {
                last_discover = Instant::now();
                if let Err(e) = link.discover() {
                    eprintln!("tcl tunnel: discovery: {e}");
                }
            }
            let before = totals.get()[2];
            if link.propagate().is_err() {
                m.propagation_errors.inc();
            }
            if totals.get()[2] > before {
                // What came in is published now: wake the replay for it.
                let _ = replay_wake.notify();
            }
            if last_link.elapsed() >= LINK_EVERY {
                last_link = Instant::now();
                let peers = session.info().peers_zid().wait().count();
                m.peers.set(peers as i64);
                // On stdout: the supervisor (`tcl join`) reads the link state.
                if up && peers == 0 {
                    m.link_downs.inc();
                    println!("link down");
                } else if !up && peers > 0 {
                    println!("link up {peers}");
                }
                up = peers > 0;
                m.link_up.set(up as i64);
            }
            // Remote arrivals and offer changes wake at once; local data is
            // looked for every poll.
            let _ = wake.timed_wait(|_| {}, poll);
        }
        drop(link);
        let [fo, bo, fi, bi] = totals.get();
        eprintln!("tcl tunnel: moved {fo} frames ({bo} bytes) out, {fi} frames ({bi} bytes) in; the link went down {} times", m.link_downs.get());
        session.close().wait().map_err(|e| anyhow!("closing the zenoh session: {e}")).context("tunnel shutdown")?;
        Ok(())
    }
}
