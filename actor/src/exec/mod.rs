//! The hardware plug-in boundary: [`ExecEnv`] runs a *driver* — any program
//! that talks to a robot (or simulates one) — as a child process and speaks
//! the length-prefixed JSON protocol of [`protocol`] over its stdin and
//! stdout; the driver's stderr goes to the log. `make_env("exec:<command
//! line>", ..)` builds one (the command line is split by [`split_command`]).
//! PLUGIN.md at the workspace root specifies the protocol for driver authors
//! and shows the in-process alternative (implement [`crate::Env`] in Rust and
//! call [`crate::acting::run`]).
//!
//! Safety lives here, not in the driver's good will:
//! - actions are checked (length, finite: [`EnvError::InvalidAction`]) and
//!   clamped to the declared bounds before they are sent;
//! - a step without a reply within the step timeout ends the episode
//!   (`truncated`, the last observation repeated, reward 0) and sends
//!   `safe_stop`; late replies are recognised by their `id` and dropped;
//! - a driver that exits, closes its stdout or sends a malformed frame ends
//!   the episode the same way, is stopped (close, then SIGTERM, then
//!   SIGKILL to its process group), and is restarted with exponential
//!   backoff at the next reset; after [`ExecOptions::max_restarts`]
//!   restarts in a row without a completed step the env gives up with an
//!   error naming the command, the last failure and the driver's last
//!   stderr lines;
//! - [`SafeStopHandle`] (from any thread) and [`ExecEnv::safe_stop`] send
//!   `safe_stop` and end the current episode at its next step; the
//!   [`Watchdog`] tells the actor process when to use them (no fresh
//!   parameter snapshot for T seconds, or the learner gone).

pub mod cmdline;
pub mod json;
pub mod protocol;
pub mod watchdog;

pub use cmdline::split_command;
pub use protocol::{ProtocolError, MAX_FRAME_BYTES, PROTOCOL_VERSION};
pub use watchdog::{WatchState, Watchdog};

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Write};
use std::path::PathBuf;
use std::process::{Child, ChildStdin, ChildStdout, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::time::{Duration, Instant};

use proto::spec::EnvSpec;

use crate::env::{self, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step};
use protocol::{Envelope, FrameError};

/// The prefix of exec task names: `exec:<command line>`.
pub const TASK_PREFIX: &str = "exec:";

/// Without [`ExecOptions::step_timeout`], a step may take this many control
/// periods ...
pub const STEP_TIMEOUT_PERIODS: f64 = 10.0;
/// ... but never less than this.
pub const MIN_STEP_TIMEOUT: Duration = Duration::from_millis(250);

/// How an [`ExecEnv`] runs and guards its driver.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecOptions {
    /// Longest wait for a step reply; `None`: [`STEP_TIMEOUT_PERIODS`]
    /// control periods of the driver's spec, at least [`MIN_STEP_TIMEOUT`].
    pub step_timeout: Option<Duration>,
    /// Longest wait for a reset reply (a robot may need a person to reset it).
    pub reset_timeout: Duration,
    /// Longest wait for the driver's `hello` after it is started.
    pub hello_timeout: Duration,
    /// Replace the driver's `max_episode_steps` (the actor counts steps
    /// and truncates; the driver need not know).
    pub max_episode_steps: Option<u32>,
    /// Restarts in a row without a completed step before giving up.
    pub max_restarts: u32,
    /// Wait before the first restart of a row; doubled for each further one.
    pub restart_backoff: Duration,
    /// The longest wait between restarts.
    pub restart_backoff_max: Duration,
    /// How long a driver has to exit after `close` (and again after
    /// SIGTERM) before it is signalled (killed).
    pub close_grace: Duration,
    /// Append the driver's stderr here; `None`: to this process's stderr,
    /// each line prefixed with `[driver <pid>]`.
    pub stderr_log: Option<PathBuf>,
    /// How many of the driver's last stderr lines errors quote.
    pub stderr_tail: usize,
}

impl Default for ExecOptions {
    fn default() -> Self {
        Self {
            step_timeout: None,
            reset_timeout: Duration::from_secs(60),
            hello_timeout: Duration::from_secs(30),
            max_episode_steps: None,
            max_restarts: 5,
            restart_backoff: Duration::from_millis(500),
            restart_backoff_max: Duration::from_secs(10),
            close_grace: Duration::from_secs(2),
            stderr_log: None,
            stderr_tail: 20,
        }
    }
}

impl ExecOptions {
    /// The options `make_env` uses: the defaults with the timeouts and the
    /// episode limit of `options`; the simulated tasks' options are refused.
    pub fn from_env_options(task: &str, options: &EnvOptions) -> Result<Self, EnvError> {
        if options.object.is_some() {
            return Err(EnvError::BadOption { task: task.into(), option: "object", reason: "only the pen tasks take an object".into() });
        }
        if options.action_repeat.is_some() {
            return Err(EnvError::BadOption {
                task: task.into(),
                option: "action_repeat",
                reason: "only the quadruped tasks take an action repeat (a driver repeats actions itself if it must)".into(),
            });
        }
        if options.max_episode_steps == Some(0) {
            return Err(EnvError::BadOption { task: task.into(), option: "max_episode_steps", reason: "must be at least 1".into() });
        }
        for (option, t) in [("step_timeout", options.step_timeout), ("reset_timeout", options.reset_timeout)] {
            if t == Some(Duration::ZERO) {
                return Err(EnvError::BadOption { task: task.into(), option, reason: "must be longer than zero".into() });
            }
        }
        let d = Self::default();
        Ok(Self {
            step_timeout: options.step_timeout,
            reset_timeout: options.reset_timeout.unwrap_or(d.reset_timeout),
            hello_timeout: options.reset_timeout.unwrap_or(d.hello_timeout),
            max_episode_steps: options.max_episode_steps,
            ..d
        })
    }
}

/// Counters of an [`ExecEnv`] (for metrics and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ExecStats {
    /// Driver processes started (the first one included).
    pub starts: u64,
    /// Restarts after a failure.
    pub restarts: u64,
    /// Steps completed by the driver.
    pub steps: u64,
    /// Steps that got no reply within the step timeout.
    pub step_timeouts: u64,
    /// Driver failures: exit, closed stdout, malformed frame or message,
    /// reset timeout.
    pub failures: u64,
    /// `error` messages from the driver.
    pub driver_errors: u64,
    /// Late replies (to a request that had timed out) that were dropped.
    pub stale_replies: u64,
    /// `safe_stop` messages sent.
    pub safe_stops: u64,
}

/// State shared with [`SafeStopHandle`]s.
struct Shared {
    /// The live driver's stdin writer (`None` between drivers).
    link: Mutex<Option<mpsc::Sender<Vec<u8>>>>,
    /// A safe-stop was requested; the episode ends at the next step.
    stop_requested: AtomicBool,
    safe_stops: AtomicU64,
}

impl Shared {
    fn send(&self, body: &str) -> bool {
        let link = self.link.lock().unwrap_or_else(|p| p.into_inner());
        link.as_ref().is_some_and(|tx| tx.send(protocol::frame_bytes(body)).is_ok())
    }

    fn safe_stop(&self, reason: &str) {
        self.stop_requested.store(true, Ordering::SeqCst);
        if self.send(&protocol::safe_stop_request(reason)) {
            self.safe_stops.fetch_add(1, Ordering::Relaxed);
        }
    }
}

/// Sends `safe_stop` to an [`ExecEnv`]'s driver from anywhere (another
/// thread, a signal-watching loop) without borrowing the env, and makes
/// the env end the current episode (truncated) at its next step, without
/// sending that step's action. The next reset resumes.
#[derive(Clone)]
pub struct SafeStopHandle(Arc<Shared>);

impl SafeStopHandle {
    /// Stop moving now; `reason` is passed to the driver for its log.
    pub fn safe_stop(&self, reason: &str) {
        self.0.safe_stop(reason);
    }
}

impl std::fmt::Debug for SafeStopHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("SafeStopHandle").field("stop_requested", &self.0.stop_requested.load(Ordering::Relaxed)).finish()
    }
}

/// What the stdout reader thread hands over.
enum Incoming {
    Frame(String),
    Bad(FrameError),
    Eof,
}

/// One running driver process.
struct Driver {
    child: Child,
    pid: u32,
    rx: mpsc::Receiver<Incoming>,
    stderr_done: mpsc::Receiver<()>,
}

/// The outcome of waiting for a reply.
enum Wait {
    Reply(Envelope),
    Timeout,
    /// The driver sent an `error` message.
    DriverError(String),
    /// The driver is unusable (exit, closed stdout, malformed frame or message).
    Failed(String),
}

/// Where the driver's stderr goes.
#[derive(Clone)]
enum Sink {
    Stderr,
    File(Arc<Mutex<std::fs::File>>),
}

/// An environment whose steps are carried out by a driver process (see the
/// module docs and PLUGIN.md).
pub struct ExecEnv {
    argv: Vec<String>,
    command: String,
    opts: ExecOptions,
    spec: EnvSpec,
    step_timeout: Duration,
    driver_name: Option<String>,
    driver: Option<Driver>,
    shared: Arc<Shared>,
    tail: Arc<Mutex<VecDeque<String>>>,
    sink: Sink,
    next_id: u64,
    clock: EpisodeClock,
    /// An episode is running (not ended by a failure, timeout or safe-stop).
    open: bool,
    last_obs: Vec<f32>,
    last_info: Info,
    initial: Option<Vec<f64>>,
    /// Restarts since the last completed step.
    restarts_in_row: u32,
    gave_up: Option<String>,
    last_failure: Option<String>,
    stats: ExecStats,
}

impl std::fmt::Debug for ExecEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExecEnv")
            .field("command", &self.command)
            .field("spec", &self.spec.name)
            .field("pid", &self.pid())
            .field("stats", &self.stats())
            .finish()
    }
}

/// `make_env` for `exec:<command line>`.
pub fn make(task: &str, options: &EnvOptions) -> Result<ExecEnv, EnvError> {
    let line = task.strip_prefix(TASK_PREFIX).unwrap_or(task);
    let opts = ExecOptions::from_env_options(task, options)?;
    ExecEnv::spawn(line, opts)
}

fn backend(task: &str, message: String) -> EnvError {
    EnvError::Backend { task: task.to_string(), message }
}

impl ExecEnv {
    /// Splits `command_line` ([`split_command`]), starts the driver and
    /// reads its `hello`.
    pub fn spawn(command_line: &str, opts: ExecOptions) -> Result<Self, EnvError> {
        let task = format!("{TASK_PREFIX}{command_line}");
        let argv = split_command(command_line)
            .map_err(|reason| EnvError::BadOption { task: task.clone(), option: "command", reason })?;
        Self::spawn_argv(argv, opts)
    }

    /// Starts the driver `argv[0]` with arguments `argv[1..]` and reads its
    /// `hello`.
    pub fn spawn_argv(argv: Vec<String>, opts: ExecOptions) -> Result<Self, EnvError> {
        let command = argv.iter().map(|w| if w.is_empty() || w.contains(char::is_whitespace) { format!("'{w}'") } else { w.clone() }).collect::<Vec<_>>().join(" ");
        let task = format!("{TASK_PREFIX}{command}");
        if argv.is_empty() {
            return Err(EnvError::BadOption { task, option: "command", reason: "the command line is empty (use exec:<program> [args...])".into() });
        }
        let sink = match &opts.stderr_log {
            None => Sink::Stderr,
            Some(path) => {
                let f = std::fs::OpenOptions::new().create(true).append(true).open(path).map_err(|e| EnvError::Unavailable {
                    task: task.clone(),
                    message: format!("cannot open the driver's stderr log {}: {e}", path.display()),
                })?;
                Sink::File(Arc::new(Mutex::new(f)))
            }
        };
        let placeholder = EnvSpec {
            name: task.clone(),
            obs: vec![],
            action_dim: 0,
            action_low: vec![],
            action_high: vec![],
            max_episode_steps: 1,
            control_period_s: 1.0,
            info: vec![],
            privileged: vec![],
            init_state: vec![],
        };
        let mut env = Self {
            argv,
            command,
            step_timeout: MIN_STEP_TIMEOUT,
            driver_name: None,
            driver: None,
            shared: Arc::new(Shared { link: Mutex::new(None), stop_requested: AtomicBool::new(false), safe_stops: AtomicU64::new(0) }),
            tail: Arc::new(Mutex::new(VecDeque::new())),
            sink,
            next_id: 1,
            clock: EpisodeClock::new(1),
            open: false,
            last_obs: vec![],
            last_info: Info::default(),
            initial: None,
            restarts_in_row: 0,
            gave_up: None,
            last_failure: None,
            stats: ExecStats::default(),
            spec: placeholder,
            opts,
        };
        let (driver, hello) = match env.start_driver() {
            Ok(x) => x,
            Err(StartError::Spawn(e)) => {
                return Err(EnvError::Unavailable {
                    task,
                    message: format!("could not start driver `{}`: {e} (is the program installed and on PATH?)", env.command),
                })
            }
            Err(StartError::Other(msg)) => return Err(backend(&task, env.with_tail(msg))),
        };
        let spec = env.apply_options(hello.spec);
        env.step_timeout = env.opts.step_timeout.unwrap_or_else(|| {
            Duration::from_secs_f64(spec.control_period_s * STEP_TIMEOUT_PERIODS).max(MIN_STEP_TIMEOUT)
        });
        env.clock = EpisodeClock::new(spec.max_episode_steps);
        env.last_obs = vec![0.0; spec.obs_dim()];
        env.last_info = Info { scalars: vec![0.0; spec.info.len()], privileged: vec![0.0; spec.privileged_dim()] };
        env.spec = spec;
        env.driver_name = hello.driver;
        env.driver = Some(driver);
        Ok(env)
    }

    fn apply_options(&self, mut spec: EnvSpec) -> EnvSpec {
        if let Some(n) = self.opts.max_episode_steps {
            spec.max_episode_steps = n;
        }
        spec
    }

    /// The command line the driver runs (words re-joined for display).
    pub fn command(&self) -> &str {
        &self.command
    }

    /// The driver's self-description from its `hello`, if it sent one.
    pub fn driver_name(&self) -> Option<&str> {
        self.driver_name.as_deref()
    }

    /// The process id of the running driver (`None` between a failure and
    /// the restart).
    pub fn pid(&self) -> Option<u32> {
        self.driver.as_ref().map(|d| d.pid)
    }

    /// The step timeout in force.
    pub fn step_timeout(&self) -> Duration {
        self.step_timeout
    }

    pub fn stats(&self) -> ExecStats {
        ExecStats { safe_stops: self.shared.safe_stops.load(Ordering::Relaxed), ..self.stats }
    }

    /// The last failure, timeout or driver error, as logged.
    pub fn last_failure(&self) -> Option<&str> {
        self.last_failure.as_deref()
    }

    /// The driver's last stderr lines (over all its restarts).
    pub fn stderr_tail(&self) -> Vec<String> {
        self.tail.lock().unwrap_or_else(|p| p.into_inner()).iter().cloned().collect()
    }

    /// A handle that sends `safe_stop` from anywhere (see [`SafeStopHandle`]).
    pub fn safe_stop_handle(&self) -> SafeStopHandle {
        SafeStopHandle(self.shared.clone())
    }

    /// Tells the driver to stop moving now and ends the current episode at
    /// the next step (which returns `truncated` without sending its action);
    /// the next reset resumes.
    pub fn safe_stop(&mut self, reason: &str) {
        self.shared.safe_stop(reason);
    }

    /// Stops the driver (`close`; then SIGTERM and SIGKILL to its process
    /// group if it does not exit within [`ExecOptions::close_grace`]) and
    /// returns its exit status (`None` if none was running).
    pub fn close(mut self) -> Option<ExitStatus> {
        let d = self.driver.take()?;
        Some(self.shutdown(d))
    }

    // -- driver processes ---------------------------------------------------

    fn start_driver(&mut self) -> Result<(Driver, protocol::Hello), StartError> {
        let mut cmd = Command::new(&self.argv[0]);
        cmd.args(&self.argv[1..])
            .env("TCL_EXEC_PROTOCOL", PROTOCOL_VERSION.to_string())
            .stdin(Stdio::piped())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        // Its own process group: a Ctrl-C at the terminal reaches the actor,
        // which stops the driver in order; signals on shutdown reach the
        // driver's own children too.
        std::os::unix::process::CommandExt::process_group(&mut cmd, 0);
        let mut child = cmd.spawn().map_err(StartError::Spawn)?;
        self.stats.starts += 1;
        let pid = child.id();
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, rx) = mpsc::channel();
        spawn_reader(stdout, tx, pid);
        let (done_tx, stderr_done) = mpsc::channel();
        spawn_stderr(stderr, pid, self.sink.clone(), self.tail.clone(), self.opts.stderr_tail, done_tx);
        *self.shared.link.lock().unwrap_or_else(|p| p.into_inner()) = Some(spawn_writer(stdin, pid));
        let mut d = Driver { child, pid, rx, stderr_done };
        match self.await_hello(&mut d) {
            Ok(h) => Ok((d, h)),
            Err(msg) => {
                self.shutdown(d);
                Err(StartError::Other(msg))
            }
        }
    }

    fn await_hello(&mut self, d: &mut Driver) -> Result<protocol::Hello, String> {
        let deadline = Instant::now() + self.opts.hello_timeout;
        let cmd = &self.command;
        let body = match recv(d, deadline) {
            Got::Frame(b) => b,
            Got::Timeout => return Err(format!("driver `{cmd}` sent no hello within {:?}", self.opts.hello_timeout)),
            Got::Bad(e) => return Err(format!("driver `{cmd}`: hello: {e}")),
            Got::Eof => return Err(format!("driver `{cmd}` {} before its hello", exit_note(&mut d.child))),
        };
        let env = protocol::parse_envelope(&body, "hello").map_err(|e| format!("driver `{cmd}`: {e}"))?;
        if env.kind == "error" {
            return Err(format!("driver `{cmd}` reported an error instead of its hello: {}", env.error_message()));
        }
        match protocol::parse_hello(&env) {
            Ok(Ok(h)) => Ok(h),
            Ok(Err(theirs)) => Err(format!(
                "driver `{cmd}` speaks protocol version {theirs}, this actor speaks version {PROTOCOL_VERSION}; \
                 update the driver or the actor so that both speak the same version (see PLUGIN.md)"
            )),
            Err(e) => Err(format!("driver `{cmd}`: {e}")),
        }
    }

    /// Stops a driver in order (close, grace, SIGTERM, grace, SIGKILL) and
    /// reaps it.
    fn shutdown(&mut self, mut d: Driver) -> ExitStatus {
        self.shared.send(&protocol::close_request());
        // Dropping the writer closes the driver's stdin once the queued
        // frames are written: end of input means "close" too.
        self.shared.link.lock().unwrap_or_else(|p| p.into_inner()).take();
        let grace = self.opts.close_grace;
        let status = wait_exit(&mut d.child, grace)
            .or_else(|| {
                signal_group(&mut d.child, libc::SIGTERM);
                wait_exit(&mut d.child, grace)
            })
            .unwrap_or_else(|| {
                signal_group(&mut d.child, libc::SIGKILL);
                d.child.wait().expect("wait for a killed driver")
            });
        // Let the stderr thread drain, so errors quote the last lines.
        let _ = d.stderr_done.recv_timeout(Duration::from_millis(500));
        status
    }

    fn with_tail(&self, msg: String) -> String {
        let tail = self.stderr_tail();
        if tail.is_empty() {
            return format!("{msg} (the driver wrote nothing to stderr)");
        }
        let lines: Vec<String> = tail.iter().map(|l| format!("  | {l}")).collect();
        format!("{msg}; the driver's last stderr lines:\n{}", lines.join("\n"))
    }

    fn fail_driver(&mut self, what: String) {
        self.stats.failures += 1;
        let pid = self.pid().map(|p| p.to_string()).unwrap_or_else(|| "-".into());
        eprintln!(
            "exec driver `{}` (pid {pid}) failed: {what}; the episode ends (truncated) and the driver is restarted at the next reset",
            self.command
        );
        self.last_failure = Some(what);
        if let Some(d) = self.driver.take() {
            self.shared.safe_stop("the actor is stopping this driver after a failure");
            self.shutdown(d);
        }
    }

    fn next_id(&mut self) -> u64 {
        let id = self.next_id;
        self.next_id += 1;
        id
    }

    /// Sends a request and waits for the reply with its id (dropping late
    /// replies to earlier requests).
    fn request(&mut self, body: &str, id: u64, kind: &str, context: &str, timeout: Duration) -> Wait {
        let deadline = Instant::now() + timeout;
        self.shared.send(body);
        let Some(d) = self.driver.as_mut() else { return Wait::Failed("no driver is running".into()) };
        loop {
            match recv(d, deadline) {
                Got::Timeout => return Wait::Timeout,
                Got::Eof => return Wait::Failed(format!("{context}: the driver {}", exit_note(&mut d.child))),
                Got::Bad(e) => return Wait::Failed(format!("{context}: {e}")),
                Got::Frame(body) => {
                    let env = match protocol::parse_envelope(&body, context) {
                        Ok(env) => env,
                        Err(e) => return Wait::Failed(e.to_string()),
                    };
                    if env.id.is_some_and(|i| i < id) {
                        self.stats.stale_replies += 1;
                        continue;
                    }
                    if env.kind == "error" && env.id.is_none_or(|i| i == id) {
                        return Wait::DriverError(env.error_message());
                    }
                    if env.id != Some(id) {
                        let got = env.id.map(|i| i.to_string()).unwrap_or_else(|| "none".into());
                        return Wait::Failed(
                            protocol::unexpected(context, "id", format!("expected {id} (the request's id), got {got}")).to_string(),
                        );
                    }
                    if env.kind != kind {
                        return Wait::Failed(
                            protocol::unexpected(context, "type", format!("expected \"{kind}\", got \"{}\"", env.kind)).to_string(),
                        );
                    }
                    return Wait::Reply(env);
                }
            }
        }
    }

    /// Ends the episode as truncated, repeating the last observation.
    fn cut_episode(&mut self) -> Step {
        self.open = false;
        Step { obs: self.last_obs.clone(), reward: 0.0, terminated: false, truncated: true, info: self.last_info.clone() }
    }

    fn backoff(&self) -> Duration {
        let k = self.restarts_in_row.saturating_sub(1).min(30);
        self.opts.restart_backoff.saturating_mul(1 << k).min(self.opts.restart_backoff_max)
    }

    /// Restarts the driver if it is not running (with backoff, giving up
    /// after `max_restarts` in a row).
    fn ensure_driver(&mut self) -> Result<(), EnvError> {
        while self.driver.is_none() {
            if let Some(msg) = &self.gave_up {
                return Err(backend(&self.spec.name, msg.clone()));
            }
            if self.restarts_in_row >= self.opts.max_restarts {
                let msg = self.with_tail(format!(
                    "driver `{}` failed {} times in a row without completing a step; giving up (max_restarts = {}). Last failure: {}",
                    self.command,
                    self.restarts_in_row + 1,
                    self.opts.max_restarts,
                    self.last_failure.as_deref().unwrap_or("none recorded")
                ));
                self.gave_up = Some(msg.clone());
                return Err(backend(&self.spec.name, msg));
            }
            self.restarts_in_row += 1;
            self.stats.restarts += 1;
            let wait = self.backoff();
            eprintln!("exec driver `{}`: restart {} in a row in {wait:?}", self.command, self.restarts_in_row);
            std::thread::sleep(wait);
            match self.start_driver() {
                Ok((d, hello)) => {
                    let spec = self.apply_options(hello.spec);
                    if spec != self.spec {
                        let msg = format!(
                            "driver `{}` announced a different spec after its restart (was {:?}, now {:?}); a driver must keep its spec",
                            self.command, self.spec, spec
                        );
                        self.shutdown(d);
                        self.gave_up = Some(msg.clone());
                        return Err(backend(&self.spec.name, msg));
                    }
                    self.driver = Some(d);
                }
                Err(StartError::Spawn(e)) => self.last_failure = Some(format!("could not start the driver: {e}")),
                Err(StartError::Other(msg)) => {
                    self.stats.failures += 1;
                    self.last_failure = Some(msg);
                }
            }
        }
        Ok(())
    }

    fn do_reset(&mut self, seed: u64, state: Option<&[f64]>) -> Result<Reset, EnvError> {
        self.open = false;
        self.shared.stop_requested.store(false, Ordering::SeqCst);
        loop {
            self.ensure_driver()?;
            let id = self.next_id();
            let body = protocol::reset_request(id, seed, state);
            let timeout = self.opts.reset_timeout;
            match self.request(&body, id, "reset", "reset reply", timeout) {
                Wait::Reply(env) => match protocol::parse_reset(&env, &self.spec) {
                    Ok(r) => {
                        self.clock.start();
                        self.open = true;
                        self.last_obs = r.obs.clone();
                        self.last_info = r.info.clone();
                        self.initial = r.state.or_else(|| state.map(<[f64]>::to_vec));
                        return Ok(Reset { obs: r.obs, info: r.info });
                    }
                    Err(e) => self.fail_driver(e.to_string()),
                },
                Wait::DriverError(m) => {
                    self.stats.driver_errors += 1;
                    self.last_failure = Some(format!("reset: the driver reported: {m}"));
                    return Err(backend(&self.spec.name, format!("driver `{}` could not reset: {m}", self.command)));
                }
                Wait::Timeout => {
                    self.shared.safe_stop("reset timed out");
                    self.fail_driver(format!("reset reply: none within {timeout:?}"));
                }
                Wait::Failed(m) => self.fail_driver(m),
            }
        }
    }
}

enum StartError {
    Spawn(std::io::Error),
    Other(String),
}

enum Got {
    Frame(String),
    Bad(FrameError),
    Eof,
    Timeout,
}

fn recv(d: &mut Driver, deadline: Instant) -> Got {
    let left = deadline.saturating_duration_since(Instant::now());
    match d.rx.recv_timeout(left) {
        Ok(Incoming::Frame(b)) => Got::Frame(b),
        Ok(Incoming::Bad(e)) => Got::Bad(e),
        Ok(Incoming::Eof) | Err(mpsc::RecvTimeoutError::Disconnected) => Got::Eof,
        Err(mpsc::RecvTimeoutError::Timeout) => Got::Timeout,
    }
}

/// "exited with exit status: 3" / "closed its stdout", waiting briefly for
/// the exit status.
fn exit_note(child: &mut Child) -> String {
    match wait_exit(child, Duration::from_millis(300)) {
        Some(s) => format!("exited ({s})"),
        None => "closed its stdout".into(),
    }
}

fn wait_exit(child: &mut Child, within: Duration) -> Option<ExitStatus> {
    let deadline = Instant::now() + within;
    loop {
        match child.try_wait() {
            Ok(Some(s)) => return Some(s),
            Ok(None) if Instant::now() < deadline => std::thread::sleep(Duration::from_millis(5)),
            _ => return None,
        }
    }
}

/// Signals the driver's process group, if the driver has not been reaped
/// (an unreaped pid cannot have been reused).
fn signal_group(child: &mut Child, sig: libc::c_int) {
    if let Ok(None) = child.try_wait() {
        // SAFETY: kill(2) with a negative pid signals the process group the
        // driver leads (it was started with process_group(0)).
        unsafe {
            libc::kill(-(child.id() as libc::pid_t), sig);
        }
    }
}

fn spawn_reader(stdout: ChildStdout, tx: mpsc::Sender<Incoming>, pid: u32) {
    std::thread::Builder::new()
        .name(format!("exec-stdout-{pid}"))
        .spawn(move || {
            let mut r = BufReader::new(stdout);
            loop {
                let msg = match protocol::read_frame(&mut r) {
                    Ok(Some(body)) => Incoming::Frame(body),
                    Ok(None) => Incoming::Eof,
                    Err(e) => Incoming::Bad(e),
                };
                let last = !matches!(msg, Incoming::Frame(_));
                if tx.send(msg).is_err() || last {
                    return;
                }
            }
        })
        .expect("spawn the driver's stdout reader");
}

fn spawn_writer(mut stdin: ChildStdin, pid: u32) -> mpsc::Sender<Vec<u8>> {
    let (tx, rx) = mpsc::channel::<Vec<u8>>();
    std::thread::Builder::new()
        .name(format!("exec-stdin-{pid}"))
        .spawn(move || {
            for frame in rx {
                if stdin.write_all(&frame).and_then(|()| stdin.flush()).is_err() {
                    return; // the driver is gone; the reader reports it
                }
            }
        })
        .expect("spawn the driver's stdin writer");
    tx
}

fn spawn_stderr(
    stderr: std::process::ChildStderr,
    pid: u32,
    sink: Sink,
    tail: Arc<Mutex<VecDeque<String>>>,
    keep: usize,
    done: mpsc::Sender<()>,
) {
    std::thread::Builder::new()
        .name(format!("exec-stderr-{pid}"))
        .spawn(move || {
            let mut r = BufReader::new(stderr);
            let mut buf = Vec::new();
            loop {
                buf.clear();
                match r.read_until(b'\n', &mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(_) => {}
                }
                let line = String::from_utf8_lossy(&buf).trim_end_matches(['\n', '\r']).to_string();
                match &sink {
                    Sink::Stderr => eprintln!("[driver {pid}] {line}"),
                    Sink::File(f) => {
                        let mut f = f.lock().unwrap_or_else(|p| p.into_inner());
                        let _ = writeln!(f, "[driver {pid}] {line}");
                    }
                }
                let mut t = tail.lock().unwrap_or_else(|p| p.into_inner());
                t.push_back(format!("[pid {pid}] {line}"));
                while t.len() > keep {
                    t.pop_front();
                }
            }
            let _ = done.send(());
        })
        .expect("spawn the driver's stderr reader");
}

impl env::Env for ExecEnv {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// Sends `reset {seed}`, restarting a failed driver first (with
    /// backoff). Fails when the driver reports an error, or when it cannot
    /// be restarted.
    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError> {
        self.do_reset(seed, None)
    }

    /// Checks and clamps the action, sends `step`, and waits up to the step
    /// timeout. A timeout, a driver failure or error, or a pending
    /// safe-stop end the episode as truncated with the last observation.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check_running(&self.spec.name)?;
        if !self.open {
            return Err(EnvError::NeedsReset { task: self.spec.name.clone(), reason: "after the episode ended" });
        }
        self.spec.check_action(action).map_err(|source| EnvError::InvalidAction { task: self.spec.name.clone(), source })?;
        let clamped: Vec<f32> =
            action.iter().zip(self.spec.action_low.iter().zip(&self.spec.action_high)).map(|(a, (lo, hi))| a.clamp(*lo, *hi)).collect();
        if self.shared.stop_requested.swap(false, Ordering::SeqCst) {
            return Ok(self.cut_episode());
        }
        let id = self.next_id();
        let n = self.clock.steps() + 1;
        let timeout = self.step_timeout;
        match self.request(&protocol::step_request(id, &clamped), id, "step", "step reply", timeout) {
            Wait::Reply(env) => match protocol::parse_step(&env, &self.spec) {
                Ok(r) => {
                    self.restarts_in_row = 0;
                    self.stats.steps += 1;
                    let mut truncated = self.clock.tick(r.terminated) || r.truncated;
                    if self.shared.stop_requested.swap(false, Ordering::SeqCst) {
                        truncated = true; // stopped during the step: the episode is over
                    }
                    self.open = !(truncated || r.terminated);
                    self.last_obs = r.obs.clone();
                    self.last_info = r.info.clone();
                    Ok(Step { obs: r.obs, reward: r.reward, terminated: r.terminated, truncated, info: r.info })
                }
                Err(e) => {
                    self.fail_driver(format!("step {n}: {e}"));
                    Ok(self.cut_episode())
                }
            },
            Wait::Timeout => {
                self.stats.step_timeouts += 1;
                let what = format!("step {n}: no reply within {} ms", timeout.as_millis());
                eprintln!("exec driver `{}`: {what}; sent safe_stop, the episode ends (truncated)", self.command);
                self.shared.safe_stop(&what);
                self.last_failure = Some(what);
                Ok(self.cut_episode())
            }
            Wait::DriverError(m) => {
                self.stats.driver_errors += 1;
                let what = format!("step {n}: the driver reported: {m}");
                eprintln!("exec driver `{}`: {what}; sent safe_stop, the episode ends (truncated)", self.command);
                self.shared.safe_stop(&what);
                self.last_failure = Some(what);
                Ok(self.cut_episode())
            }
            Wait::Failed(m) => {
                self.fail_driver(format!("step {n}: {m}"));
                Ok(self.cut_episode())
            }
        }
    }

    /// Sends `reset {seed, state}`; needs a driver whose spec declares an
    /// `init_state` layout.
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        if self.spec.init_state.is_empty() {
            return Err(EnvError::Unsupported { task: self.spec.name.clone(), capability: "setting the initial state" });
        }
        env::check_init_state(&self.spec, state)?;
        self.do_reset(seed, Some(state))
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        self.initial.clone()
    }
}

impl Drop for ExecEnv {
    fn drop(&mut self) {
        if let Some(d) = self.driver.take() {
            self.shutdown(d);
        }
    }
}
