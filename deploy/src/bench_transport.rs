//! `tcl bench transport`: iceoryx2 transitions/s and latency for 1, 2 and 4
//! actor processes, side by side with a Unix-domain-socket + bincode
//! baseline in the same run; and a params snapshot fanned out to many
//! subscriber processes. Workers are this binary, re-executed. With
//! `--link` the same rounds run once locally and once with the actors (and
//! params subscribers) in a second iceoryx2 domain joined by two `tcl
//! tunnel`s over Zenoh on loopback: on one machine that measures what the
//! tunnel costs, not a network.

use anyhow::{bail, Context, Result};
use proto::test_pattern;
use proto::transport::{Sizing, Transport};
use proto::wire::{self, monotonic_ns};
use serde::{Deserialize, Serialize};
use std::io::{BufRead, BufReader, BufWriter, Read, Write};
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

#[derive(clap::Args)]
pub struct TransportBench {
    /// Transitions each actor process sends per throughput round.
    #[arg(long, default_value_t = 200_000)]
    transitions: u64,
    /// Actor process counts to measure.
    #[arg(long, value_delimiter = ',', default_value = "1,2,4")]
    actors: Vec<usize>,
    /// Observation floats per transition (pen-touch: 51).
    #[arg(long, default_value_t = 51)]
    obs: usize,
    /// Action floats per transition (pen-touch: 24).
    #[arg(long, default_value_t = 24)]
    act: usize,
    /// Transitions of the paced latency round (one every 100 us).
    #[arg(long, default_value_t = 5_000)]
    latency_transitions: u64,
    /// Params subscriber processes.
    #[arg(long, default_value_t = 16)]
    subscribers: usize,
    /// Params snapshot size in MiB.
    #[arg(long, default_value_t = 4.0)]
    params_mib: f64,
    /// Snapshots published in the fan-out round.
    #[arg(long, default_value_t = 30)]
    snapshots: u64,
    /// Transitions per iceoryx2 frame to measure (an actor with E envs packs up to 2 E).
    #[arg(long, value_delimiter = ',', default_value = "1,32")]
    packs: Vec<usize>,
    /// Local vs through the link tunnel (two domains, Zenoh on loopback).
    #[arg(long)]
    link: bool,
}

#[derive(clap::Args)]
pub struct Worker {
    #[arg(long)]
    role: String,
    #[arg(long)]
    run: String,
    #[arg(long, default_value_t = 0)]
    actor: u32,
    #[arg(long, default_value_t = 0)]
    count: u64,
    #[arg(long, default_value_t = 0)]
    obs: usize,
    #[arg(long, default_value_t = 0)]
    act: usize,
    #[arg(long, default_value_t = 0)]
    paced_us: u64,
    #[arg(long)]
    socket: Option<PathBuf>,
    #[arg(long, default_value_t = 0)]
    len: usize,
    #[arg(long, default_value_t = 4)]
    max_actors: usize,
    #[arg(long, default_value_t = 16)]
    subscribers: usize,
    /// Params subscriber: do not copy the snapshot out (pure delivery).
    #[arg(long)]
    no_copy: bool,
    /// Socket baseline: buffer 64 KiB of messages per write instead of one write per transition.
    #[arg(long)]
    batched: bool,
    /// Transitions per iceoryx2 frame.
    #[arg(long, default_value_t = 1)]
    pack: usize,
    /// Service sizes from this run config (a linked round) instead.
    #[arg(long)]
    link_config: Option<PathBuf>,
}

const LAYOUT: u64 = 0x7c1_7c1;

/// A linked round's far side: its config (the tunnels' and every
/// process's service sizes), its domain and its two tunnels.
struct Linked {
    config: PathBuf,
    domain: String,
    sizing: Sizing,
    tunnels: Vec<Child>,
}

impl Linked {
    /// Two tunnels of run `run` joined on a free loopback port, linked.
    fn start(run: &str, max_actors: usize, subscribers: usize) -> Result<Linked> {
        let port = std::net::TcpListener::bind("127.0.0.1:0")?.local_addr()?.port();
        let config = std::env::temp_dir().join(format!("{run}.toml"));
        let text = format!(
            "[env]\nactors = 0\n[transport]\ntransition_buffer = 4096\nstall_timeout_ms = 5000\nspare_publishers = 1\nspare_subscribers = {}\n\
             [remote]\nlisten = \"tcp/127.0.0.1:{port}\"\nhosts = [\"bench:{max_actors}\"]\n[metrics]\nenabled = false\n",
            subscribers.saturating_sub(max_actors)
        );
        std::fs::write(&config, text)?;
        let cfg = proto::Config::from_file(&config)?;
        let domain = format!("b{}", monotonic_ns() % 1_000_000_000_000);
        let ep = format!("tcp/127.0.0.1:{port}");
        let mut tunnels = Vec::new();
        for (side, dom) in [("--listen", None), ("--connect", Some(&domain))] {
            let mut c = crate::serve::child_tcl()?;
            c.args(["tunnel", "--config", &config.to_string_lossy(), "--run-id", run, side, &ep]).stdin(Stdio::null()).stdout(Stdio::piped()).stderr(Stdio::null());
            if let Some(d) = dom {
                c.env(proto::transport::domain::DOMAIN_VAR, d);
            }
            tunnels.push(c.spawn().context("start a tunnel")?);
        }
        // Linked once the connecting side says so.
        let out = tunnels[1].stdout.take().expect("piped");
        let mut line = String::new();
        BufReader::new(out).read_line(&mut line)?;
        if !line.starts_with("link up") {
            bail!("the benchmark's tunnels did not link: `{}`", line.trim());
        }
        Ok(Linked { config, domain, sizing: Sizing::from_config(&cfg), tunnels })
    }
}

impl Drop for Linked {
    fn drop(&mut self) {
        for t in &mut self.tunnels {
            // SAFETY: kill(2) on our own child.
            unsafe { libc::kill(t.id() as i32, libc::SIGTERM) };
            let _ = t.wait();
        }
        let _ = std::fs::remove_file(&self.config);
    }
}

fn sizing(max_actors: usize, subscribers: usize) -> Sizing {
    Sizing {
        max_publishers: max_actors + 1,
        max_param_subscribers: subscribers + 1,
        max_nodes: max_actors + subscribers + 8,
        transition_buffer: 4096,
        stall_timeout: Duration::from_secs(5),
        resend_bytes: 64 << 20,
        resend_after: Duration::from_secs(1),
        first_remote: max_actors + 1,
        link_window: u64::MAX,
    }
}

/// The baseline's message: what a socket-based system would serialise.
#[derive(Serialize, Deserialize)]
struct UdsTransition {
    actor: u32,
    env: u32,
    episode: u64,
    step: u64,
    policy_version: u64,
    stamp_ns: u64,
    flags: u32,
    reward: f32,
    obs: Vec<f32>,
    action: Vec<f32>,
}

fn pace(paced_us: u64) {
    if paced_us > 0 {
        let until = Instant::now() + Duration::from_micros(paced_us);
        while Instant::now() < until {
            std::hint::spin_loop();
        }
    }
}

fn wait_for_go() -> Result<()> {
    println!("ready");
    std::io::stdout().flush()?;
    let mut line = String::new();
    std::io::stdin().read_line(&mut line)?;
    Ok(())
}

impl Worker {
    fn sizing(&self) -> Result<Sizing> {
        Ok(match &self.link_config {
            Some(c) => Sizing::from_config(&proto::Config::from_file(c)?),
            None => sizing(self.max_actors, self.subscribers),
        })
    }

    pub fn run(self) -> Result<()> {
        match self.role.as_str() {
            "iox-send" => self.iox_send(),
            "uds-send" => self.uds_send(),
            "params-recv" => self.params_recv(),
            r => bail!("unknown worker role `{r}`"),
        }
    }

    fn iox_send(&self) -> Result<()> {
        let t = Transport::open(&self.run, &format!("bench-actor-{}", self.actor), self.sizing()?)?;
        let tx = t.transition_sender_packed(self.actor, self.obs + self.act, self.pack)?;
        // Ready once the receiver is seen (across a link that takes a moment).
        let seen = Instant::now();
        while tx.replay_instance() == 0 {
            tx.acknowledged()?;
            if seen.elapsed() > Duration::from_secs(30) {
                bail!("actor {}: no receiver seen in 30 s", self.actor);
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        wait_for_go()?;
        let every = if self.paced_us > 0 { 1 } else { 64 };
        let paced = self.paced_us;
        test_pattern::send_pattern(&tx, self.actor, (self.obs, self.act), 0..self.count, every, |_| pace(paced))?;
        tx.close(Duration::from_secs(60))?;
        Ok(())
    }

    fn uds_send(&self) -> Result<()> {
        let path = self.socket.as_ref().context("--socket")?;
        let stream = UnixStream::connect(path).with_context(|| format!("connect {}", path.display()))?;
        let mut w = BufWriter::with_capacity(1 << 16, stream);
        wait_for_go()?;
        let cfg = bincode::config::standard();
        let (mut obs, mut act) = (vec![0.0; self.obs], vec![0.0; self.act]);
        for seq in 0..self.count {
            test_pattern::fill_pattern(self.actor, seq, &mut obs, &mut act);
            let h = test_pattern::pattern_header(seq, test_pattern::PATTERN_EPISODE_LEN);
            let msg = UdsTransition {
                actor: self.actor,
                env: 0,
                episode: h.episode,
                step: h.step,
                policy_version: seq,
                stamp_ns: monotonic_ns(),
                flags: h.flags,
                reward: h.reward,
                obs: obs.clone(),
                action: act.clone(),
            };
            let bytes = bincode::serde::encode_to_vec(&msg, cfg)?;
            w.write_all(&(bytes.len() as u32).to_le_bytes())?;
            w.write_all(&bytes)?;
            if !self.batched {
                w.flush()?;
            }
            pace(self.paced_us);
        }
        w.flush()?;
        Ok(())
    }

    fn params_recv(&self) -> Result<()> {
        let t = Transport::open(&self.run, &format!("bench-sub-{}", self.actor), self.sizing()?)?;
        let mut sub = t.params_subscriber(self.len, LAYOUT)?;
        let mut buf = vec![0.0f32; self.len];
        wait_for_go()?;
        while sub.version() < self.count {
            sub.wait(Duration::from_millis(200))?;
            let adopted = sub.poll_with(|_, p| {
                let delivered = monotonic_ns();
                if !self.no_copy {
                    buf.copy_from_slice(p);
                }
                (delivered, monotonic_ns())
            })?;
            if let Some((h, (delivered, copied))) = adopted {
                println!("got {} {delivered} {copied}", h.version);
                std::io::stdout().flush()?;
            }
        }
        Ok(())
    }
}

struct Workers {
    children: Vec<Child>,
    stdins: Vec<ChildStdin>,
    lines: mpsc::Receiver<(usize, String)>,
}

impl Workers {
    fn spawn(args: impl Fn(usize) -> Vec<String>, n: usize, linked: Option<&Linked>) -> Result<Workers> {
        Self::spawn_while(args, n, linked, || Ok(()))
    }

    /// [`Self::spawn`], calling `idle` every 50 ms until all are ready (a
    /// receiver republishes its board: senders behind a link see it only then).
    fn spawn_while(args: impl Fn(usize) -> Vec<String>, n: usize, linked: Option<&Linked>, mut idle: impl FnMut() -> Result<()>) -> Result<Workers> {
        let exe = std::env::current_exe()?;
        let (tx, lines) = mpsc::channel();
        let mut children = Vec::new();
        let mut stdins = Vec::new();
        for i in 0..n {
            let mut cmd = Command::new(&exe);
            cmd.args(["bench", "transport-worker"]).args(args(i)).stdin(Stdio::piped()).stdout(Stdio::piped());
            if let Some(l) = linked {
                cmd.env(proto::transport::domain::DOMAIN_VAR, &l.domain).arg(format!("--link-config={}", l.config.display()));
            }
            let mut child = cmd.spawn().context("spawn benchmark worker")?;
            stdins.push(child.stdin.take().unwrap());
            let out = child.stdout.take().unwrap();
            let tx = tx.clone();
            std::thread::spawn(move || {
                for line in BufReader::new(out).lines().map_while(Result::ok) {
                    if tx.send((i, line)).is_err() {
                        break;
                    }
                }
            });
            children.push(child);
        }
        let w = Workers { children, stdins, lines };
        let (mut ready, start) = (0, Instant::now());
        while ready < n {
            match w.lines.recv_timeout(Duration::from_millis(50)) {
                Ok((_, l)) if l == "ready" => ready += 1,
                Ok((i, l)) => bail!("worker {i} said `{l}` instead of ready"),
                Err(_) if start.elapsed() < Duration::from_secs(60) => idle()?,
                Err(_) => bail!("{} of {n} workers did not get ready in 60 s", n - ready),
            }
        }
        Ok(w)
    }

    fn go(&mut self) -> Result<()> {
        for s in &mut self.stdins {
            s.write_all(b"go\n")?;
            s.flush()?;
        }
        Ok(())
    }

    fn finish(mut self) -> Result<()> {
        for c in &mut self.children {
            let st = c.wait()?;
            if !st.success() {
                bail!("benchmark worker failed: {st}");
            }
        }
        Ok(())
    }
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64
}

/// One measured round.
struct Round {
    rate: f64,
    p50_us: f64,
    p99_us: f64,
}

impl Round {
    fn from(total: u64, elapsed: Duration, mut lat: Vec<u64>) -> Round {
        lat.sort_unstable();
        Round {
            rate: total as f64 / elapsed.as_secs_f64(),
            p50_us: percentile(&lat, 0.5) / 1e3,
            p99_us: percentile(&lat, 0.99) / 1e3,
        }
    }
}

impl TransportBench {
    fn worker_args(&self, role: &str, run: &str, i: usize, count: u64, paced_us: u64) -> Vec<String> {
        let max_actors = self.actors.iter().copied().max().unwrap_or(1);
        vec![
            format!("--role={role}"),
            format!("--run={run}"),
            format!("--actor={i}"),
            format!("--count={count}"),
            format!("--obs={}", self.obs),
            format!("--act={}", self.act),
            format!("--paced-us={paced_us}"),
            format!("--max-actors={max_actors}"),
            format!("--subscribers={}", self.subscribers),
        ]
    }

    fn iox_round(&self, actors: usize, count: u64, paced_us: u64, pack: usize) -> Result<Round> {
        self.iox_round_over(actors, count, paced_us, pack, false)
    }

    /// A round with the senders local, or in a second domain behind the link.
    fn iox_round_over(&self, actors: usize, count: u64, paced_us: u64, pack: usize, link: bool) -> Result<Round> {
        let run = format!("bench-{}-{}", std::process::id(), monotonic_ns() % 1_000_000_000);
        let max_actors = self.actors.iter().copied().max().unwrap_or(1);
        let linked = if link { Some(Linked::start(&run, max_actors, self.subscribers)?) } else { None };
        let t = Transport::open(&run, "bench-replay", linked.as_ref().map_or_else(|| sizing(max_actors, self.subscribers), |l| l.sizing))?;
        let rx = t.transition_receiver((self.obs as u32, self.act as u32))?;
        let mut w = Workers::spawn_while(
            |i| {
                let mut a = self.worker_args("iox-send", &run, i, count, paced_us);
                a.push(format!("--pack={pack}"));
                a
            },
            actors,
            linked.as_ref(),
            || Ok(rx.publish_acks()?),
        )?;
        let total = count * actors as u64;
        let mut got = 0u64;
        let mut bad = 0u64;
        let mut rejected = 0u64;
        let mut lat = Vec::with_capacity(total as usize);
        let mut next = vec![0u64; actors];
        let (mut frame_stamp, mut now) = (0u64, 0u64);
        let start = Instant::now();
        w.go()?;
        while got < total {
            let n = rx.drain(
                4096,
                |f| {
                    got += 1;
                    // The records of one frame arrive together: one clock read per frame.
                    if f.header.stamp_ns != frame_stamp {
                        (frame_stamp, now) = (f.header.stamp_ns, monotonic_ns());
                    }
                    lat.push(now.saturating_sub(f.header.stamp_ns));
                    let a = f.header.actor as usize;
                    if test_pattern::pattern_seq(&f) != next[a] {
                        bad += 1;
                    }
                    next[a] = test_pattern::pattern_seq(&f) + 1;
                },
                |_| rejected += 1,
            )?;
            if n == 0 {
                rx.wait(Duration::from_millis(5))?;
            }
            if rejected > 0 {
                bail!("iceoryx2 round: {rejected} invalid transitions");
            }
            if start.elapsed() > Duration::from_secs(300) {
                bail!("iceoryx2 round timed out with {got}/{total} transitions");
            }
        }
        let elapsed = start.elapsed();
        w.finish()?;
        if bad + rejected > 0 {
            bail!("{bad} transitions arrived out of order, {rejected} invalid");
        }
        Ok(Round::from(total, elapsed, lat))
    }

    fn uds_round(&self, actors: usize, count: u64, paced_us: u64, batched: bool) -> Result<Round> {
        let dir = std::env::temp_dir().join(format!("tcl-bench-{}-{}", std::process::id(), monotonic_ns()));
        std::fs::create_dir_all(&dir)?;
        let path = dir.join("s");
        let listener = UnixListener::bind(&path)?;
        let run = "uds".to_string();
        let mut w = Workers::spawn(
            |i| {
                let mut a = self.worker_args("uds-send", &run, i, count, paced_us);
                a.push(format!("--socket={}", path.display()));
                if batched {
                    a.push("--batched".into());
                }
                a
            },
            actors,
            None,
        )?;
        let mut readers = Vec::new();
        for _ in 0..actors {
            let (stream, _) = listener.accept()?;
            readers.push(std::thread::spawn(move || -> Result<Vec<u64>> {
                let mut r = BufReader::with_capacity(1 << 16, stream);
                let cfg = bincode::config::standard();
                let mut lat = Vec::with_capacity(count as usize);
                let mut buf = Vec::new();
                for seq in 0..count {
                    let mut len = [0u8; 4];
                    r.read_exact(&mut len)?;
                    buf.resize(u32::from_le_bytes(len) as usize, 0);
                    r.read_exact(&mut buf)?;
                    let (m, _): (UdsTransition, usize) = bincode::serde::decode_from_slice(&buf, cfg)?;
                    if m.policy_version != seq || wire::first_non_finite(&m.obs).is_some() || wire::first_non_finite(&m.action).is_some() {
                        bail!("socket baseline: bad transition {seq}");
                    }
                    lat.push(monotonic_ns().saturating_sub(m.stamp_ns));
                }
                Ok(lat)
            }));
        }
        let start = Instant::now();
        w.go()?;
        let mut lat = Vec::new();
        for r in readers {
            lat.extend(r.join().map_err(|_| anyhow::anyhow!("reader panicked"))??);
        }
        let elapsed = start.elapsed();
        w.finish()?;
        let _ = std::fs::remove_dir_all(&dir);
        Ok(Round::from(count * actors as u64, elapsed, lat))
    }

    /// Per snapshot: ms from publish start until the last subscriber (a)
    /// holds it in shared memory, (b) has copied it out.
    fn params_round(&self, copy: bool) -> Result<(Vec<f64>, Vec<f64>)> {
        self.params_round_over(copy, false)
    }

    /// A fan-out round with the subscribers local, or behind the link.
    fn params_round_over(&self, copy: bool, link: bool) -> Result<(Vec<f64>, Vec<f64>)> {
        let run = format!("bench-p-{}-{}", std::process::id(), monotonic_ns() % 1_000_000_000);
        let len = (self.params_mib * 1024.0 * 1024.0 / 4.0) as usize;
        let max_actors = self.actors.iter().copied().max().unwrap_or(1);
        let linked = if link { Some(Linked::start(&run, max_actors, self.subscribers)?) } else { None };
        let t = Transport::open(&run, "bench-learner", linked.as_ref().map_or_else(|| sizing(max_actors, self.subscribers), |l| l.sizing))?;
        let publisher = t.params_publisher(len, LAYOUT)?;
        let mut w = Workers::spawn(
            |i| {
                let mut a = self.worker_args("params-recv", &run, i, self.snapshots, 0);
                a.push(format!("--len={len}"));
                if !copy {
                    a.push("--no-copy".into());
                }
                a
            },
            self.subscribers,
            linked.as_ref(),
        )?;
        w.go()?;
        let params: Vec<f32> = (0..len).map(|i| (i % 1000) as f32).collect();
        let (mut delivered, mut copied) = (Vec::new(), Vec::new());
        for v in 1..=self.snapshots {
            std::thread::sleep(Duration::from_millis(20));
            let t0 = monotonic_ns();
            publisher.publish(v, v, &params)?;
            let (mut last_d, mut last_c) = (t0, t0);
            let mut seen = 0;
            while seen < self.subscribers {
                let (i, l) = w.lines.recv_timeout(Duration::from_secs(10)).context("subscriber silent")?;
                let parts: Vec<&str> = l.split_whitespace().collect();
                match parts.as_slice() {
                    ["got", ver, d, c] if ver.parse::<u64>()? == v => {
                        last_d = last_d.max(d.parse()?);
                        last_c = last_c.max(c.parse()?);
                        seen += 1;
                    }
                    _ => bail!("subscriber {i}: unexpected `{l}` for v{v}"),
                }
            }
            delivered.push((last_d - t0) as f64 / 1e6);
            copied.push((last_c - t0) as f64 / 1e6);
        }
        w.finish()?;
        Ok((delivered, copied))
    }

    /// `--link`: each round local, then through the tunnel.
    fn run_link(&self) -> Result<()> {
        println!("# tcl bench transport --link: obs {} + action {} f32 per transition", self.obs, self.act);
        println!();
        println!("Each actor process sends {} transitions as fast as it can, to a receiver in this process: local (one iceoryx2 domain) and linked (the actors in a second domain, two `tcl tunnel`s over Zenoh TCP on 127.0.0.1). One machine: this is the tunnel's cost, not a network's.", self.transitions);
        println!();
        println!("| actors | transitions per frame | local /s | linked /s | linked / local | linked p50 / p99 us |");
        println!("|---|---|---|---|---|---|");
        for &a in &self.actors {
            for &pack in &self.packs {
                let local = self.iox_round_over(a, self.transitions, 0, pack, false)?;
                let linked = self.iox_round_over(a, self.transitions, 0, pack, true)?;
                println!("| {a} | {pack} | {:.0} | {:.0} | {:.3} | {:.0} / {:.0} |", local.rate, linked.rate, linked.rate / local.rate, linked.p50_us, linked.p99_us);
            }
        }
        println!();
        println!("Params: {:.1} MiB snapshots to {} subscriber processes, {} snapshots, ms from publish until the last subscriber has copied it out:", self.params_mib, self.subscribers, self.snapshots);
        for (what, link) in [("local", false), ("linked", true)] {
            let (_, mut t) = self.params_round_over(true, link)?;
            t.sort_by(|a, b| a.total_cmp(b));
            let q = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
            println!("- {what}: median {:.2}, p90 {:.2}, max {:.2}", q(0.5), q(0.9), q(1.0));
        }
        Ok(())
    }

    pub fn run(self) -> Result<()> {
        if self.link {
            return self.run_link();
        }
        println!("# tcl bench transport: obs {} + action {} f32 per transition", self.obs, self.act);
        println!();
        println!("Saturated rounds: each actor process sends {} transitions as fast as it can.", self.transitions);
        println!("Socket baselines: one write per transition (each delivered when sent, as with iceoryx2), and 64 KiB batched writes.");
        println!();
        println!("| actors | transitions per frame | iceoryx2 /s | socket /s | ratio | socket batched /s | ratio | iceoryx2 p50 / p99 us | socket p50 / p99 us |");
        println!("|---|---|---|---|---|---|---|---|---|");
        for &a in &self.actors {
            let uds = self.uds_round(a, self.transitions, 0, false)?;
            let bat = self.uds_round(a, self.transitions, 0, true)?;
            for &pack in &self.packs {
                let iox = self.iox_round(a, self.transitions, 0, pack)?;
                println!(
                    "| {a} | {pack} | {:.0} | {:.0} | {:.1}x | {:.0} | {:.1}x | {:.1} / {:.1} | {:.1} / {:.1} |",
                    iox.rate, uds.rate, iox.rate / uds.rate, bat.rate, iox.rate / bat.rate,
                    iox.p50_us, iox.p99_us, uds.p50_us, uds.p99_us
                );
            }
        }
        let iox = self.iox_round(1, self.latency_transitions, 100, 1)?;
        let uds = self.uds_round(1, self.latency_transitions, 100, false)?;
        println!();
        println!(
            "Paced latency (1 actor, one transition every 100 us, receiver sleeping on an event): iceoryx2 p50 {:.1} us, p99 {:.1} us; socket+bincode p50 {:.1} us, p99 {:.1} us",
            iox.p50_us, iox.p99_us, uds.p50_us, uds.p99_us
        );
        let (d, _) = self.params_round(false)?;
        let (_, c) = self.params_round(true)?;
        println!();
        println!(
            "Params fan-out: {:.1} MiB snapshot to {} subscriber processes over {} snapshots, ms from publish start until the last subscriber:",
            self.params_mib, self.subscribers, d.len()
        );
        for (what, mut t) in [("holds it (subscribers only take it, zero copy)", d), ("has copied it out (every subscriber copies 4 MiB)", c)] {
            t.sort_by(|a, b| a.total_cmp(b));
            let q = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
            println!("- {what}: median {:.2}, p90 {:.2}, max {:.2}", q(0.5), q(0.9), q(1.0));
        }
        Ok(())
    }
}
