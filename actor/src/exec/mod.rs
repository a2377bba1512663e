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
//! - [`ExecHandle::safe_stop`] (from any thread) and [`ExecEnv::safe_stop`] send
//!   `safe_stop` and end the current episode at its next step; the
//!   [`Watchdog`] tells the actor process when to use them (no fresh
//!   parameter snapshot for T seconds, or the learner gone).

pub mod cmdline;
pub mod fuzz;
pub mod json;
pub mod protocol;
pub mod watchdog;

pub use cmdline::split_command;
pub use protocol::{ProtocolError, MAX_FRAME_BYTES, PROTOCOL_VERSION};
pub use watchdog::{WatchState, Watchdog};

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, Read, Write};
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

/// The most a step timeout derived from the driver's own spec may be: a
/// driver cannot make its actor wait on it unboundedly by declaring a huge
/// control period (a longer wait is the user's `actor.step_timeout_s`).
pub const MAX_STEP_TIMEOUT: Duration = Duration::from_secs(10);

/// [`STEP_TIMEOUT_PERIODS`] control periods, within
/// [`MIN_STEP_TIMEOUT`]..=[`MAX_STEP_TIMEOUT`].
pub fn derived_step_timeout(control_period_s: f64) -> Duration {
    Duration::try_from_secs_f64(control_period_s * STEP_TIMEOUT_PERIODS).unwrap_or(MAX_STEP_TIMEOUT).clamp(MIN_STEP_TIMEOUT, MAX_STEP_TIMEOUT)
}

/// How an [`ExecEnv`] runs and guards its driver.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecOptions {
    /// Longest wait for a step reply; `None`: [`STEP_TIMEOUT_PERIODS`]
    /// control periods of the driver's spec, within [`MIN_STEP_TIMEOUT`] and
    /// [`MAX_STEP_TIMEOUT`] ([`derived_step_timeout`]).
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
        // A driver repeats actions itself if it must, and has no object to swap.
        options.check(task, &[])?;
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
    /// Steps that ended the episode without a reply from the driver
    /// (timeout, failure, driver error, pending safe-stop): their
    /// observation is the previous one repeated and their reward is 0, and
    /// their action may not have been carried out. An acting loop that
    /// compares this counter before and after a step knows which steps
    /// were cut.
    pub cut_steps: u64,
}

/// The counters behind [`ExecStats`], shared with [`ExecHandle`]s.
#[derive(Default)]
struct Counters {
    starts: AtomicU64,
    restarts: AtomicU64,
    steps: AtomicU64,
    step_timeouts: AtomicU64,
    failures: AtomicU64,
    driver_errors: AtomicU64,
    stale_replies: AtomicU64,
    safe_stops: AtomicU64,
    cut_steps: AtomicU64,
}

fn bump(c: &AtomicU64) {
    c.fetch_add(1, Ordering::Relaxed);
}

impl Counters {
    fn snapshot(&self) -> ExecStats {
        let g = |c: &AtomicU64| c.load(Ordering::Relaxed);
        ExecStats {
            starts: g(&self.starts),
            restarts: g(&self.restarts),
            steps: g(&self.steps),
            step_timeouts: g(&self.step_timeouts),
            failures: g(&self.failures),
            driver_errors: g(&self.driver_errors),
            stale_replies: g(&self.stale_replies),
            safe_stops: g(&self.safe_stops),
            cut_steps: g(&self.cut_steps),
        }
    }
}

/// State shared with [`ExecHandle`]s.
#[derive(Default)]
struct Shared {
    /// The live driver's stdin writer (`None` between drivers).
    link: Mutex<Option<mpsc::Sender<Vec<u8>>>>,
    /// A safe-stop was requested; the episode ends at the next step.
    stop_requested: AtomicBool,
    counters: Counters,
}

impl Shared {
    fn send(&self, body: &str) -> bool {
        let link = self.link.lock().unwrap_or_else(|p| p.into_inner());
        link.as_ref().is_some_and(|tx| tx.send(protocol::frame_bytes(body)).is_ok())
    }

    fn safe_stop(&self, reason: &str) {
        self.stop_requested.store(true, Ordering::SeqCst);
        if self.send(&protocol::safe_stop_request(reason)) {
            bump(&self.counters.safe_stops);
        }
    }
}

/// A handle on an [`ExecEnv`] usable from anywhere (another thread, the
/// acting loop that only holds a `Box<dyn Env>`) without borrowing the env:
/// it sends `safe_stop` and reads the counters.
#[derive(Clone)]
pub struct ExecHandle(Arc<Shared>);

impl ExecHandle {
    /// Tells the driver to stop moving now (`reason` goes to its log) and
    /// makes the env end the current episode (truncated) at its next step,
    /// without sending that step's action. The next reset resumes.
    pub fn safe_stop(&self, reason: &str) {
        self.0.safe_stop(reason);
    }

    /// The env's counters now.
    pub fn stats(&self) -> ExecStats {
        self.0.counters.snapshot()
    }
}

impl std::fmt::Debug for ExecHandle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ExecHandle")
            .field("stop_requested", &self.0.stop_requested.load(Ordering::Relaxed))
            .field("stats", &self.stats())
            .finish()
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

/// A hardware actor's robot: the driver of `env` (`exec:<command line>`)
/// started, its layout checked against the spec the networks were built
/// for, and a handle for safe stops.
pub fn hardware(env: &str, options: &EnvOptions, trained: &EnvSpec) -> Result<(ExecEnv, ExecHandle), EnvError> {
    if !env.starts_with(TASK_PREFIX) {
        return Err(EnvError::BadOption { task: env.into(), option: "env", reason: format!("must be {TASK_PREFIX}<driver command>") });
    }
    let e = make(env, options)?;
    check_layout(crate::Env::spec(&e), trained)?;
    let handle = e.handle();
    Ok((e, handle))
}

/// Checks that a driver's spec fits the task the learner trains on: the
/// same observation layout (field sizes in order) and the same number of
/// action components, so the learner's networks and the replay's records
/// fit both. Names, bounds and limits may differ (a real sensor's range is
/// not the simulator's).
pub fn check_layout(driver: &EnvSpec, trained: &EnvSpec) -> Result<(), EnvError> {
    let sizes = |s: &EnvSpec| s.obs.iter().map(|f| format!("{}:{}", f.name, f.size)).collect::<Vec<_>>().join(", ");
    let same_obs = driver.obs.len() == trained.obs.len() && driver.obs.iter().zip(&trained.obs).all(|(a, b)| a.size == b.size);
    if !same_obs || driver.action_dim != trained.action_dim {
        return Err(EnvError::BadOption {
            task: driver.name.clone(),
            option: "env",
            reason: format!(
                "the driver's layout does not fit the trained task '{}': observation [{}] ({} values) and {} actions, \
                 but the task has [{}] ({} values) and {} actions",
                trained.name,
                sizes(driver),
                driver.obs_dim(),
                driver.action_dim,
                sizes(trained),
                trained.obs_dim(),
                trained.action_dim
            ),
        });
    }
    Ok(())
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
        let unknown_until_hello = EnvSpec {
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
            shared: Arc::new(Shared::default()),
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
            spec: unknown_until_hello,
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
        env.step_timeout = env.opts.step_timeout.unwrap_or_else(|| derived_step_timeout(spec.control_period_s));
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
        self.shared.counters.snapshot()
    }

    /// The last failure, timeout or driver error, as logged.
    pub fn last_failure(&self) -> Option<&str> {
        self.last_failure.as_deref()
    }

    /// The driver's last stderr lines (over all its restarts).
    pub fn stderr_tail(&self) -> Vec<String> {
        self.tail.lock().unwrap_or_else(|p| p.into_inner()).iter().cloned().collect()
    }

    /// A handle that sends `safe_stop` and reads the counters from
    /// anywhere (see [`ExecHandle`]).
    pub fn handle(&self) -> ExecHandle {
        ExecHandle(self.shared.clone())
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
        bump(&self.shared.counters.starts);
        let pid = child.id();
        let stdin = child.stdin.take().expect("piped stdin");
        let stdout = child.stdout.take().expect("piped stdout");
        let stderr = child.stderr.take().expect("piped stderr");
        let (tx, rx) = mpsc::sync_channel(FRAMES_AHEAD);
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
        let deadline = deadline_after(self.opts.hello_timeout);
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
        // Nobody reads its frames any more: a reader blocked on the bounded
        // channel is released, so the driver never blocks on its stdout
        // instead of seeing the close.
        drop(d.rx);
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
        bump(&self.shared.counters.failures);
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
        let deadline = deadline_after(timeout);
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
                        bump(&self.shared.counters.stale_replies);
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

    /// Ends the episode as truncated at the last real observation; the
    /// step is [`Step::cut`] (never stored as a transition).
    fn cut_episode(&mut self) -> Step {
        self.open = false;
        bump(&self.shared.counters.cut_steps);
        Step { obs: self.last_obs.clone(), reward: 0.0, terminated: false, truncated: true, info: self.last_info.clone(), cut: true }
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
            bump(&self.shared.counters.restarts);
            let wait = backoff(&self.opts, self.restarts_in_row);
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
                    bump(&self.shared.counters.failures);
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
                    bump(&self.shared.counters.driver_errors);
                    self.last_failure = Some(format!("reset: the driver reported: {m}"));
                    return Err(backend(&self.spec.name, format!("driver `{}` could not reset: {m}", self.command)));
                }
                Wait::Timeout => {
                    self.fail_driver(format!("reset reply: none within {timeout:?}"));
                }
                Wait::Failed(m) => self.fail_driver(m),
            }
        }
    }
}

/// The wait before restart number `k` of a row (1-based): the initial
/// backoff, doubled for each further restart, at most the maximum.
fn backoff(opts: &ExecOptions, k: u32) -> Duration {
    opts.restart_backoff.saturating_mul(1 << k.saturating_sub(1).min(30)).min(opts.restart_backoff_max)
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

/// `now + d`, saturating far in the future (a timeout of `Duration::MAX`
/// means "wait for ever").
fn deadline_after(d: Duration) -> Instant {
    let now = Instant::now();
    now.checked_add(d).unwrap_or_else(|| now + Duration::from_secs(100 * 365 * 24 * 3600))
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
    let deadline = deadline_after(within);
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

/// Frames read ahead of the actor: the protocol is request/reply, so one
/// is in flight and a few are stale replies; when the actor reads none
/// (a watchdog pause) the reader blocks and the driver's stdout pipe fills,
/// instead of memory growing with whatever the driver writes.
const FRAMES_AHEAD: usize = 4;
/// Longest driver stderr line kept; the rest of a longer line is skipped.
const MAX_STDERR_LINE: usize = 4096;

fn spawn_reader(stdout: ChildStdout, tx: mpsc::SyncSender<Incoming>, pid: u32) {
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

/// The next line of `r` without its line end, at most [`MAX_STDERR_LINE`]
/// bytes of it (the rest of a longer line is skipped, a bounded chunk at a
/// time, and the cut said); None at the end.
fn capped_line(r: &mut impl BufRead) -> Option<String> {
    let mut buf = Vec::new();
    match r.by_ref().take(MAX_STDERR_LINE as u64).read_until(b'\n', &mut buf) {
        Ok(0) | Err(_) => return None,
        Ok(_) => {}
    }
    let mut line = String::from_utf8_lossy(&buf).trim_end_matches(['\n', '\r']).to_string();
    if !buf.ends_with(b"\n") && buf.len() == MAX_STDERR_LINE {
        let mut skipped = 0u64;
        loop {
            buf.clear();
            match r.by_ref().take(MAX_STDERR_LINE as u64).read_until(b'\n', &mut buf) {
                Ok(0) | Err(_) => break,
                Ok(n) => skipped += n as u64,
            }
            if buf.ends_with(b"\n") {
                // The line end is not content.
                skipped -= if buf.ends_with(b"\r\n") { 2 } else { 1 };
                break;
            }
        }
        if skipped > 0 {
            line.push_str(&format!(" [line cut at {MAX_STDERR_LINE} bytes, {skipped} more skipped]"));
        }
    }
    Some(line)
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
            while let Some(line) = capped_line(&mut r) {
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
                    bump(&self.shared.counters.steps);
                    let mut truncated = self.clock.tick(r.terminated) || r.truncated;
                    if self.shared.stop_requested.swap(false, Ordering::SeqCst) {
                        truncated = true; // stopped during the step: the episode is over
                    }
                    self.open = !(truncated || r.terminated);
                    self.last_obs = r.obs.clone();
                    self.last_info = r.info.clone();
                    Ok(Step { obs: r.obs, reward: r.reward, terminated: r.terminated, truncated, info: r.info, cut: false })
                }
                Err(e) => {
                    self.fail_driver(format!("step {n}: {e}"));
                    Ok(self.cut_episode())
                }
            },
            Wait::Timeout => {
                bump(&self.shared.counters.step_timeouts);
                let what = format!("step {n}: no reply within {} ms", timeout.as_millis());
                eprintln!("exec driver `{}`: {what}; sent safe_stop, the episode ends (truncated)", self.command);
                self.shared.safe_stop(&what);
                self.last_failure = Some(what);
                Ok(self.cut_episode())
            }
            Wait::DriverError(m) => {
                bump(&self.shared.counters.driver_errors);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pendulum::{spec, Variant};

    #[test]
    fn a_driver_cannot_choose_an_unbounded_step_timeout() {
        assert_eq!(derived_step_timeout(0.05), Duration::from_millis(500));
        assert_eq!(derived_step_timeout(0.001), MIN_STEP_TIMEOUT);
        assert_eq!(derived_step_timeout(1e9), MAX_STEP_TIMEOUT);
        assert_eq!(derived_step_timeout(f64::MAX), MAX_STEP_TIMEOUT);
    }

    #[test]
    fn driver_stderr_lines_are_capped_and_the_cut_said() {
        let long = "x".repeat(3 * MAX_STDERR_LINE + 10);
        let text = format!("first\r\n{long}\nlast");
        let mut r = std::io::Cursor::new(text.into_bytes());
        assert_eq!(capped_line(&mut r).as_deref(), Some("first"));
        let cut = capped_line(&mut r).unwrap();
        assert!(cut.starts_with(&"x".repeat(MAX_STDERR_LINE)) && cut.len() < MAX_STDERR_LINE + 100, "{}", cut.len());
        assert!(cut.ends_with(&format!("[line cut at {MAX_STDERR_LINE} bytes, {} more skipped]", 2 * MAX_STDERR_LINE + 10)), "{}", &cut[MAX_STDERR_LINE..]);
        assert_eq!(capped_line(&mut r).as_deref(), Some("last"));
        assert_eq!(capped_line(&mut r), None);
        // A line of exactly the cap is whole.
        let exact = "y".repeat(MAX_STDERR_LINE);
        let mut r = std::io::Cursor::new(format!("{exact}\r\nnext\n").into_bytes());
        assert_eq!(capped_line(&mut r), Some(exact));
        assert_eq!(capped_line(&mut r).as_deref(), Some("next"));
    }

    #[test]
    fn check_layout_compares_observation_sizes_and_action_dim() {
        let p = spec(Variant::Partial);
        let mut renamed = p.clone();
        renamed.name = "real-pendulum".into();
        renamed.obs[0].name = "c".into();
        renamed.action_high = vec![1.0];
        check_layout(&renamed, &p).unwrap();
        let e = check_layout(&spec(Variant::Full), &p).unwrap_err().to_string();
        assert!(e.contains("(3 values)") && e.contains("(2 values)") && e.contains("'pendulum-p'"), "{e}");
        let mut merged = p.clone();
        merged.obs = vec![proto::spec::ObsField::new("cs", 2, -1.0, 1.0)];
        assert!(check_layout(&merged, &p).is_err(), "same total, other fields");
    }

    #[test]
    fn options_from_env_options() {
        let o = EnvOptions { step_timeout: Some(Duration::from_millis(40)), max_episode_steps: Some(9), ..Default::default() };
        let x = ExecOptions::from_env_options("exec:x", &o).unwrap();
        assert_eq!((x.step_timeout, x.max_episode_steps, x.reset_timeout), (Some(Duration::from_millis(40)), Some(9), Duration::from_secs(60)));
        let bad = EnvOptions { step_timeout: Some(Duration::ZERO), ..Default::default() };
        assert!(matches!(ExecOptions::from_env_options("exec:x", &bad), Err(EnvError::BadOption { option: "step_timeout", .. })));
        let bad = EnvOptions { action_repeat: Some(2), ..Default::default() };
        assert!(matches!(ExecOptions::from_env_options("exec:x", &bad), Err(EnvError::BadOption { option: "action_repeat", .. })));
    }

    #[test]
    fn backoff_doubles_up_to_the_limit() {
        let opts = ExecOptions { restart_backoff: Duration::from_millis(500), restart_backoff_max: Duration::from_secs(10), ..Default::default() };
        let waits: Vec<_> = [1u32, 2, 3, 4, 5, 6, 7, 1000].iter().map(|&k| backoff(&opts, k).as_millis()).collect();
        assert_eq!(waits, [500, 1000, 2000, 4000, 8000, 10000, 10000, 10000]);
    }
}
