//! The TOML config schema: every hyperparameter and deployment setting, each
//! with its default, a one-line doc and its allowed values. Unknown keys are
//! errors; `Config::validate` names the key, the value and the allowed range.

pub use crate::choices::{Algo, Arch, Device, InitialState, Precision, SnapshotSource, Task};
use serde::{Deserialize, Serialize};
use std::fmt;
use std::path::{Path, PathBuf};

/// What went wrong with a config, and where.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("cannot read config {path}: {source}")]
    Read { path: PathBuf, source: std::io::Error },
    #[error("config {path}: {message}")]
    Parse { path: PathBuf, message: String },
    #[error("config key `{key}` = {value}: allowed {allowed}")]
    Invalid { key: String, value: String, allowed: String },
}

/// The values a key may take.
#[derive(Debug, Clone, Copy)]
pub enum Rule {
    /// A number in the closed interval (floats must also be finite).
    Range(f64, f64),
    /// One of these strings.
    OneOf(&'static [&'static str]),
    /// A run or file name: 1..=64 of `[A-Za-z0-9_.-]`, or empty where noted.
    Name,
    /// Non-empty string(s).
    NonEmpty,
    /// Any value of the key's type.
    Any,
}

impl fmt::Display for Rule {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Rule::Range(lo, hi) => write!(f, "[{lo}, {hi}]"),
            Rule::OneOf(v) => write!(f, "one of {}", v.join(" | ")),
            Rule::Name => write!(f, "empty or 1-64 chars of [A-Za-z0-9_.-]"),
            Rule::NonEmpty => write!(f, "non-empty driver command lines"),
            Rule::Any => write!(f, "any"),
        }
    }
}

/// A config value that a [`Rule`] can check.
pub trait Checked: fmt::Debug {
    fn satisfies(&self, rule: &Rule) -> bool;
}

macro_rules! checked_number {
    ($($t:ty),*) => {$(
        impl Checked for $t {
            fn satisfies(&self, rule: &Rule) -> bool {
                let v = *self as f64;
                match rule {
                    Rule::Range(lo, hi) => v.is_finite() && v >= *lo && v <= *hi,
                    Rule::Any => v.is_finite(),
                    _ => false,
                }
            }
        }
    )*};
}
checked_number!(usize, u64, u32, u16, f64, f32);

impl Checked for Vec<String> {
    fn satisfies(&self, rule: &Rule) -> bool {
        match rule {
            Rule::Any => true,
            Rule::NonEmpty => self.iter().all(|c| !c.trim().is_empty()),
            _ => false,
        }
    }
}

impl Checked for bool {
    fn satisfies(&self, rule: &Rule) -> bool {
        matches!(rule, Rule::Any)
    }
}

impl Checked for String {
    fn satisfies(&self, rule: &Rule) -> bool {
        match rule {
            Rule::OneOf(v) => v.contains(&self.as_str()),
            Rule::Name => is_name(self) || self.is_empty(),
            Rule::NonEmpty => !self.trim().is_empty(),
            Rule::Any => true,
            Rule::Range(..) => false,
        }
    }
}

/// True for 1..=64 characters of `[A-Za-z0-9_.-]`.
pub fn is_name(s: &str) -> bool {
    (1..=64).contains(&s.len())
        && s.bytes().all(|b| b.is_ascii_alphanumeric() || b"_.-".contains(&b))
}

/// One key of a section, for `tcl config show` and docs.
#[derive(Debug, Clone)]
pub struct FieldInfo {
    pub key: &'static str,
    pub doc: &'static str,
    pub allowed: String,
    pub value: String,
}

fn check<T: Checked>(section: &str, key: &str, value: &T, rule: Rule) -> Result<(), ConfigError> {
    if value.satisfies(&rule) {
        Ok(())
    } else {
        Err(ConfigError::Invalid {
            key: format!("{section}.{key}"),
            value: format!("{value:?}"),
            allowed: rule.to_string(),
        })
    }
}

fn toml_literal<T: Serialize>(v: &T) -> String {
    toml::Value::try_from(v).map(|v| v.to_string()).unwrap_or_else(|e| format!("<{e}>"))
}

/// Defines a config section: the struct, its defaults, per-key docs and rules.
macro_rules! section {
    (
        $(#[doc = $sdoc:literal])*
        $name:ident = $key:literal {
            $( #[doc = $doc:literal] $field:ident : $ty:ty = $default:expr, $rule:expr; )*
        }
    ) => {
        $(#[doc = $sdoc])*
        #[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
        #[serde(deny_unknown_fields, default)]
        pub struct $name {
            $( #[doc = $doc] pub $field: $ty, )*
        }

        impl Default for $name {
            fn default() -> Self {
                Self { $( $field: $default.into(), )* }
            }
        }

        impl $name {
            /// The section's name in the TOML file.
            pub const KEY: &'static str = $key;

            /// Every key with its doc, allowed values and current value.
            pub fn fields(&self) -> Vec<FieldInfo> {
                vec![$(FieldInfo {
                    key: stringify!($field),
                    doc: $doc.trim(),
                    allowed: $rule.to_string(),
                    value: toml_literal(&self.$field),
                }),*]
            }

            /// Checks every key against its rule.
            pub fn validate(&self) -> Result<(), ConfigError> {
                $( check($key, stringify!($field), &self.$field, $rule)?; )*
                Ok(())
            }
        }
    };
}

/// A config value of one of the enumerated types of [`crate::choices`]:
/// valid by construction (the parse refused other spellings).
macro_rules! checked_choice {
    ($($t:ty),*) => {$(
        impl Checked for $t {
            fn satisfies(&self, rule: &Rule) -> bool {
                match rule {
                    Rule::OneOf(v) => v.contains(&self.name()),
                    Rule::Any => true,
                    _ => false,
                }
            }
        }
    )*};
}
checked_choice!(Algo, Device, InitialState, Precision, SnapshotSource, Task);

/// The objects of the pen tasks (`env.object`; empty = `pen`).
pub const PEN_OBJECTS: &[&str] = &["pen", "cylinder-small", "cylinder-long", "cylinder-heavy", "hammer"];
/// The objects of `pick-screwdriver-touch` (Table I's; empty = `driver`).
pub const DRIVER_OBJECTS: &[&str] = &["driver", "driver-small", "core-of-wrap", "rack-post", "hammer"];
const OBJECT_VALUES: &[&str] = &["", "pen", "cylinder-small", "cylinder-long", "cylinder-heavy", "hammer", "driver", "driver-small", "core-of-wrap", "rack-post"];

/// The objects `task` takes (`env.object`), the one an empty value means
/// first; none for a task without objects.
pub fn objects_of(task: Task) -> &'static [&'static str] {
    match task {
        Task::Pen | Task::PenTouch => PEN_OBJECTS,
        Task::PickScrewdriverTouch => DRIVER_OBJECTS,
        _ => &[],
    }
}

section! {
    /// Identity of a run.
    Run = "run" {
        /// Name of the run; the run directory is `<runs_dir>/<name>-<timestamp>`.
        name: String = "pendulum-p-td3-tcl", Rule::Name;
        /// Shared-memory namespace `tcl/<run_id>/`; empty = derived from name and start time.
        run_id: String = "", Rule::Name;
        /// Master seed; each process and env derives its own from it.
        seed: u64 = 0u64, Rule::Range(0.0, 4294967295.0);
        /// Directory under which run directories are created (relative to the working dir).
        runs_dir: String = "runs", Rule::Any;
    }
}

section! {
    /// The task and how many copies of it are stepped.
    Env = "env" {
        /// Task name (`tcl env list`).
        task: Task = Task::PendulumP, Rule::OneOf(Task::NAMES);
        /// Number of actor processes (0 = offline: learn from replay.dataset only).
        actors: usize = 2usize, Rule::Range(0.0, 256.0);
        /// Environment instances per actor process (batched inference).
        envs_per_actor: usize = 1usize, Rule::Range(1.0, 1024.0);
        /// Hardware actors beside the native ones: driver command lines (PLUGIN.md); each must match the task's layout.
        exec_actors: Vec<String> = Vec::<String>::new(), Rule::NonEmpty;
        /// Object for the pen tasks (pen, cylinder-small, cylinder-long, cylinder-heavy, hammer; empty = pen) and pick-screwdriver-touch (driver, driver-small, core-of-wrap, rack-post, hammer; empty = driver).
        object: String = "", Rule::OneOf(OBJECT_VALUES);
        /// Control steps per env step for the quadruped tasks; 0 = the task's default (2).
        action_repeat: u32 = 0u32, Rule::Range(0.0, 100.0);
        /// Episode limit override; 0 = the task's own.
        max_episode_steps: u32 = 0u32, Rule::Range(0.0, 1e9);
        /// Pen tasks: end an episode (terminated) when the object drops below 0.075 m, as Adroit's Pen v0 (mj_envs, D4RL; the paper's) does; false = gymnasium-robotics v1, which never terminates.
        end_on_drop: bool = false, Rule::Any;
    }
}

section! {
    /// Acting: exploration and evaluation.
    Actor = "actor" {
        /// Env steps (all actors together) of uniform random actions before the policy acts.
        start_steps: u64 = 1000u64, Rule::Range(0.0, 1e9);
        /// Std of the Gaussian exploration noise, as a fraction of the action half-range (TD3; SAC and PPO actors sample their own policy instead).
        expl_noise: f64 = 0.1, Rule::Range(0.0, 10.0);
        /// Total env steps of the run (all actors together); 0 = until stopped.
        total_env_steps: u64 = 15000u64, Rule::Range(0.0, 1e12);
        /// Run deterministic evaluation episodes every this many env steps (offline, with env.actors = 0: learner updates); 0 = never.
        eval_every: u64 = 1000u64, Rule::Range(0.0, 1e12);
        /// Episodes per evaluation.
        eval_episodes: usize = 5usize, Rule::Range(1.0, 10000.0);
        /// Hardware actors: seconds without a fresh snapshot before the robot is safe-stopped and acting pauses.
        watchdog_s: f64 = 10.0, Rule::Range(0.1, 1e6);
        /// Hardware actors: seconds a step may wait for the driver; 0 = 10 control periods of the driver's spec, within 0.25-10 s.
        step_timeout_s: f64 = 0.0, Rule::Range(0.0, 1e4);
        /// Torch threads for inference in each actor.
        threads: usize = 1usize, Rule::Range(1.0, 256.0);
    }
}

section! {
    /// The sequence replay server (Algorithm 2's store).
    Replay = "replay" {
        /// Capacity in transitions (FIFO eviction).
        capacity: usize = 1_000_000usize, Rule::Range(64.0, 1e9);
        /// Transitions stored before the learner may sample.
        min_size: usize = 1000usize, Rule::Range(1.0, 1e9);
        /// Sampled transitions per inserted transition (Reverb SampleToInsertRatio); 0 = from learner.updates_per_step.
        samples_per_insert: f64 = 0.0, Rule::Range(0.0, 1e6);
        /// Allowed deviation from samples_per_insert, in sampled transitions.
        spi_tolerance: f64 = 100_000.0, Rule::Range(0.0, 1e12);
        /// Burn-in steps before each window (R2D2-style, not trained on).
        burn_in: usize = 0usize, Rule::Range(0.0, 4096.0);
        /// Batches prefetched for the learner.
        prefetch: usize = 4usize, Rule::Range(1.0, 64.0);
        /// Seconds between buffer checkpoints; 0 = only at shutdown.
        checkpoint_every_s: f64 = 60.0, Rule::Range(0.0, 1e7);
        /// Milliseconds between fsyncs of the insert log beside the checkpoint (every stored transition since the last checkpoint); actors hear a transition acknowledged once it is synced, and resend the rest after a replay restart. 0 = no log: acknowledged once in memory, and a kill -9 loses what came after the last checkpoint.
        sync_every_ms: u64 = 100u64, Rule::Range(0.0, 3.6e6);
        /// Dataset preloaded into an empty replay (`tcl replay export`): a dataset file or a Minari dataset directory; empty = none.
        dataset: String = "", Rule::Any;
    }
}

section! {
    /// The learner: TD3+TCL (Algorithms 1-2, equations (1)-(7)) and baselines.
    Learner = "learner" {
        /// Algorithm: td3-tcl (ours), td3-lstm, td3 (fc, frame stack), sac, sac-lstm, ppo, ppo-lstm (on-policy), and the offline variants (td3-bc-tcl, td3-bc-lstm, td3-bc, sac-bc, sac-bc-lstm).
        algo: Algo = Algo::Td3Tcl, Rule::OneOf(Algo::NAMES);
        /// Device for updates.
        device: Device = Device::Cpu, Rule::OneOf(Device::NAMES);
        /// Number format of the update's matrix products (`tcl config show` says what auto picked and why).
        precision: Precision = Precision::Auto, Rule::OneOf(Precision::NAMES);
        /// Torch intra-op threads.
        threads: usize = 2usize, Rule::Range(1.0, 256.0);
        /// Mini-batch size N (windows per batch).
        batch_size: usize = 64usize, Rule::Range(1.0, 65536.0);
        /// L1: steps of backpropagation through time.
        l1: usize = 8usize, Rule::Range(1.0, 4096.0);
        /// L2: steps of future prediction (positives k_{t+l}, l in 1..L2).
        l2: usize = 8usize, Rule::Range(1.0, 4096.0);
        /// Discount factor gamma of (1).
        gamma: f64 = 0.99, Rule::Range(0.0, 1.0);
        /// EMA rate tau of the target critic and actor.
        tau: f64 = 0.005, Rule::Range(0.0, 1.0);
        /// EMA rate of the target encoders f', g', h' of (6).
        encoder_tau: f64 = 0.005, Rule::Range(0.0, 1.0);
        /// Adam learning rate of the critics; their gradient into f and h is scaled by critic_lr / encoder_lr (f, h step with the encoder Adam).
        critic_lr: f64 = 3e-4, Rule::Range(0.0, 1.0);
        /// Adam learning rate of the actor.
        actor_lr: f64 = 3e-4, Rule::Range(0.0, 1.0);
        /// Adam learning rate of the encoders under L_TCL (7).
        encoder_lr: f64 = 3e-4, Rule::Range(0.0, 1.0);
        /// alpha of (7): weight of the regulariser L_R.
        alpha: f64 = 1.0, Rule::Range(0.0, 1e3);
        /// Weight of L_TCL (7) in the gradient into the query q = h(f(o), a) and so into h and f, the memory critic and actor read (W and g train on L_TCL itself); 1 = the paper, 0 = the critic alone shapes the memory. Below 1 when the contrastive gradient swamps the critic's (BENCHMARKS.md, the memory task).
        tcl_weight: f64 = 1.0, Rule::Range(0.0, 1e3);
        /// Added to the initial forget-gate bias of every LSTM the learner builds (0 = PyTorch's uniform initialisation; 1 = Jozefowicz et al. 2015, Keras's unit_forget_bias). A forget gate open from the start keeps what the memory saw for longer, which windows from a stored state need to learn to read it (BENCHMARKS.md, the memory task).
        lstm_forget_bias: f64 = 0.0, Rule::Range(-10.0, 10.0);
        /// Actor (3) and target updates every this many critic updates.
        policy_delay: usize = 2usize, Rule::Range(1.0, 1000.0);
        /// sigma of the target-policy smoothing noise in (2), fraction of the action half-range.
        target_noise: f64 = 0.2, Rule::Range(0.0, 10.0);
        /// c: clip of the target-policy smoothing noise in (2).
        target_noise_clip: f64 = 0.5, Rule::Range(0.0, 10.0);
        /// TD3+BC weight of the Q term (offline algorithms only).
        bc_alpha: f64 = 2.5, Rule::Range(0.0, 1e3);
        /// SAC: initial temperature alpha of the entropy term (learned from there).
        init_temperature: f64 = 1.0, Rule::Range(1e-6, 1e6);
        /// SAC: target entropy per action dimension; the temperature is tuned toward this times |A| (-1 = SAC's -|A|).
        target_entropy_per_action: f64 = -1.0, Rule::Range(-100.0, 100.0);
        /// PPO: passes over each batch of episodes.
        ppo_epochs: usize = 10usize, Rule::Range(1.0, 1000.0);
        /// PPO: minibatches per pass (the batch's episodes split among them).
        ppo_minibatches: usize = 4usize, Rule::Range(1.0, 65536.0);
        /// PPO: clip range epsilon of the probability ratio.
        ppo_clip: f64 = 0.2, Rule::Range(0.0, 10.0);
        /// PPO: lambda of GAE(lambda).
        gae_lambda: f64 = 0.95, Rule::Range(0.0, 1.0);
        /// PPO: weight of the entropy bonus.
        entropy_coef: f64 = 0.0, Rule::Range(0.0, 100.0);
        /// PPO: weight of the value loss.
        value_coef: f64 = 0.5, Rule::Range(0.0, 1000.0);
        /// PPO: clip of the global gradient norm of actor and value net; 0 = none.
        max_grad_norm: f64 = 0.5, Rule::Range(0.0, 1e6);
        /// PPO: episodes acted by a snapshot more than this many versions behind the learner's newest are dropped (and counted).
        max_policy_lag: u64 = 4u64, Rule::Range(0.0, 1e9);
        /// Width of the hidden layers of f, g, actor and critics.
        hidden: usize = 128usize, Rule::Range(1.0, 65536.0);
        /// Size of z = f(o).
        z_dim: usize = 32usize, Rule::Range(1.0, 65536.0);
        /// LSTM hidden size of h.
        lstm_hidden: usize = 64usize, Rule::Range(1.0, 65536.0);
        /// d_q: size of the query q = h(z, a).
        d_q: usize = 32usize, Rule::Range(1.0, 65536.0);
        /// d_k: size of the key k = g(o, r).
        d_k: usize = 32usize, Rule::Range(1.0, 65536.0);
        /// Updates per inserted env step, enforced by the replay's rate limiter (0 = as fast as possible).
        updates_per_step: f64 = 1.0, Rule::Range(0.0, 1e4);
        /// Publish a parameter snapshot every this many updates.
        snapshot_every: usize = 50usize, Rule::Range(1.0, 1e9);
        /// The LSTM state a training window starts from: zero, or the acting policy's state stored with the transition (td3-tcl's h, the LSTM baselines' actor LSTM; the critics' own LSTM starts from zero; with memory_deltas also the last observation), both refreshed by replay.burn_in steps; or episode: windows start only at an episode's first step (zero there, as in acting) and hold the whole episode (l1 + l2 > the task's episode limit, burn_in 0).
        initial_state: InitialState = InitialState::Zero, Rule::OneOf(InitialState::NAMES);
        /// Memory algorithms (td3-tcl and the LSTM baselines): their LSTMs also read the observation's change since the last step, d_t = (o_t - o_{t-1}) / s (zero at an episode's first step), s the per-dimension RMS of the changes in the learner's first batch; for hidden rates (velocities) that move the observation by a small fraction of its range per step.
        memory_deltas: bool = false, Rule::Any;
        /// Which copy of the acting networks is published: the EMA target or the online one.
        snapshot_source: SnapshotSource = SnapshotSource::Ema, Rule::OneOf(SnapshotSource::NAMES);
        /// Checkpoint the learner every this many updates; 0 = only at shutdown.
        checkpoint_every: usize = 5000usize, Rule::Range(0.0, 1e12);
        /// Stop after this many updates (required offline); 0 = until stopped.
        max_updates: u64 = 0u64, Rule::Range(0.0, 1e12);
    }
}

section! {
    /// iceoryx2 services (sizes are minimums every process agrees on).
    Transport = "transport" {
        /// Frames (one per actor step, up to 2 x envs_per_actor transitions each) buffered per actor in the replay's subscriber before backpressure.
        transition_buffer: usize = 128usize, Rule::Range(1.0, 1048576.0);
        /// Extra publishers beyond the actors (hardware actors, tools, benchmarks).
        spare_publishers: usize = 4usize, Rule::Range(0.0, 1024.0);
        /// Extra params subscribers beyond the actors (evaluators, tools).
        spare_subscribers: usize = 4usize, Rule::Range(0.0, 1024.0);
        /// Milliseconds a frame send waits on a full replay buffer before it reports a stall.
        stall_timeout_ms: u64 = 2000u64, Rule::Range(1.0, 3.6e6);
        /// MiB of sent frames each actor keeps until the replay has made them durable, to resend after a replay restart; a full buffer applies backpressure (never drops).
        resend_buffer_mb: usize = 64usize, Rule::Range(1.0, 65536.0);
        /// Milliseconds a sent frame may stay untaken, the replay taking nothing more of its actor meanwhile, before the actor takes it as lost on the way (a link tunnel) and sends again from it.
        resend_after_ms: u64 = 1000u64, Rule::Range(10.0, 3.6e6);
    }
}

section! {
    /// Actors on other hosts (`tcl join`), linked to this one by the iceoryx2 link tunnel over Zenoh.
    Remote = "remote" {
        /// Zenoh endpoint the learner host's tunnel listens on, e.g. "tcp/0.0.0.0:7447"; empty = no tunnel (every actor local).
        listen: String = "", Rule::Any;
        /// Other hosts as "name:actors", e.g. ["cpu-a:4"]; host k runs the actor ids after the local and hardware ones and those of the hosts before it.
        hosts: Vec<String> = Vec::<String>::new(), Rule::Any;
        /// Milliseconds between the tunnel's looks for new local data (data from other hosts wakes it at once).
        poll_ms: u64 = 2u64, Rule::Range(1.0, 10000.0);
        /// Seconds `tcl join` waits for the link and the run before it gives up with an error.
        join_timeout_s: f64 = 30.0, Rule::Range(0.1, 1e6);
    }
}

section! {
    /// Prometheus endpoints on 127.0.0.1.
    Metrics = "metrics" {
        /// Serve /metrics from every process.
        enabled: bool = true, Rule::Any;
        /// Port of the launcher; replay, learner and actor i use base_port + 1, + 2, + 3 + i; 0 = free ports picked at launch and recorded in the run directory (prometheus-targets.json).
        base_port: u16 = 9400u16, Rule::Range(0.0, 65000.0);
    }
}

/// A whole run's config.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Config {
    pub run: Run,
    pub env: Env,
    pub actor: Actor,
    pub replay: Replay,
    pub learner: Learner,
    pub transport: Transport,
    pub remote: Remote,
    pub metrics: Metrics,
}

impl Learner {
    /// Floats of acting state each transition and window carries for
    /// observations of `obs_dim` floats: with `initial_state = "stored"`,
    /// (h, c) of the acting LSTM and, with `memory_deltas`, the change
    /// o_t - o_{t-1} the memory reads at the transition's step (zero from a
    /// fresh state); else none.
    pub fn stored_state_dim(&self, obs_dim: usize) -> usize {
        match self.initial_state {
            InitialState::Stored => 2 * self.lstm_hidden + if self.memory_deltas { obs_dim } else { 0 },
            InitialState::Zero | InitialState::Episode => 0,
        }
    }
}

/// One other host of `remote.hosts`: its name and how many actors it runs.
#[derive(Debug, Clone, PartialEq)]
pub struct RemoteHost {
    pub name: String,
    pub actors: usize,
}

impl Remote {
    /// The hosts of `remote.hosts`, in order.
    pub fn host_list(&self) -> Vec<RemoteHost> {
        self.hosts.iter().filter_map(|h| parse_host(h).ok()).collect()
    }

    /// Actors on other hosts, all together.
    pub fn actors(&self) -> usize {
        self.host_list().iter().map(|h| h.actors).sum()
    }

    fn check_hosts(&self) -> Result<(), ConfigError> {
        let invalid = |value: String, allowed: String| Err(ConfigError::Invalid { key: "remote.hosts".into(), value, allowed });
        let mut seen = std::collections::HashSet::new();
        for h in &self.hosts {
            let host = match parse_host(h) {
                Ok(host) => host,
                Err(why) => return invalid(format!("{h:?}"), why),
            };
            if !seen.insert(host.name.clone()) {
                return invalid(format!("{h:?}"), format!("each host once (\"{}\" is named twice)", host.name));
            }
        }
        if !self.hosts.is_empty() && self.listen.trim().is_empty() {
            return Err(ConfigError::Invalid { key: "remote.listen".into(), value: "\"\"".into(), allowed: "a Zenoh endpoint such as \"tcp/0.0.0.0:7447\" when remote.hosts names hosts".into() });
        }
        Ok(())
    }
}

fn parse_host(h: &str) -> Result<RemoteHost, String> {
    let why = || "\"name:actors\" with a name of 1-64 chars of [A-Za-z0-9_.-] and 1-256 actors".to_string();
    let (name, n) = h.rsplit_once(':').ok_or_else(why)?;
    let actors: usize = n.trim().parse().map_err(|_| why())?;
    if !is_name(name) || !(1..=256).contains(&actors) {
        return Err(why());
    }
    Ok(RemoteHost { name: name.to_string(), actors })
}

impl Config {
    /// A hash of every value: the hosts of one run must agree on it.
    pub fn fingerprint(&self) -> u64 {
        crate::wire::text_hash(&toml::to_string(self).unwrap_or_default())
    }

    /// Transitions sampled per transition inserted, the ratio the replay's
    /// rate limiter keeps: `replay.samples_per_insert`, or one batch of N
    /// windows per `1 / learner.updates_per_step` inserts; 0 (no ratio)
    /// offline and on-policy.
    pub fn samples_per_insert(&self) -> f64 {
        if self.all_actors() == 0 || self.learner.algo.on_policy() {
            0.0
        } else if self.replay.samples_per_insert > 0.0 {
            self.replay.samples_per_insert
        } else {
            self.learner.updates_per_step * self.sampled_per_batch() as f64
        }
    }

    /// Steps per sampled window: burn-in + L1 + L2.
    pub fn window(&self) -> usize {
        self.replay.burn_in + self.learner.l1 + self.learner.l2
    }

    /// Transitions in one batch: N windows.
    pub fn sampled_per_batch(&self) -> usize {
        self.learner.batch_size * self.window()
    }

    /// Actor ids of every host together: local, hardware, then remote.
    pub fn all_actors(&self) -> usize {
        self.env.actors + self.env.exec_actors.len() + self.remote.actors()
    }

    /// The first actor id of remote host `name` and its actor count.
    pub fn remote_actor_ids(&self, name: &str) -> Option<std::ops::Range<usize>> {
        let mut first = self.env.actors + self.env.exec_actors.len();
        for h in self.remote.host_list() {
            if h.name == name {
                return Some(first..first + h.actors);
            }
            first += h.actors;
        }
        None
    }

    /// Reads, parses and validates a TOML file.
    pub fn from_file(path: &Path) -> Result<Config, ConfigError> {
        let text = std::fs::read_to_string(path)
            .map_err(|source| ConfigError::Read { path: path.to_owned(), source })?;
        Self::from_toml(&text, path)
    }

    /// Parses and validates TOML text; `origin` names it in errors.
    pub fn from_toml(text: &str, origin: &Path) -> Result<Config, ConfigError> {
        let cfg: Config = toml::from_str(text).map_err(|e| ConfigError::Parse {
            path: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        cfg.validate()?;
        Ok(cfg)
    }

    /// Checks every key, then the relations between keys.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.run.validate()?;
        self.env.validate()?;
        self.actor.validate()?;
        self.replay.validate()?;
        self.learner.validate()?;
        self.transport.validate()?;
        self.remote.validate()?;
        self.remote.check_hosts()?;
        self.metrics.validate()?;
        let window = self.window();
        if self.replay.min_size < window {
            return Err(ConfigError::Invalid {
                key: "replay.min_size".into(),
                value: self.replay.min_size.to_string(),
                allowed: format!(
                    ">= learner.l1 + learner.l2 + replay.burn_in = {window} (one window must fit)"
                ),
            });
        }
        if self.all_actors() == 0 && (self.replay.dataset.is_empty() || self.learner.max_updates == 0) {
            return Err(ConfigError::Invalid {
                key: "env.actors".into(),
                value: "0".into(),
                allowed: "0 only for offline runs, which need replay.dataset and learner.max_updates > 0".into(),
            });
        }
        let objects = objects_of(self.env.task);
        if !self.env.object.is_empty() && !objects.contains(&self.env.object.as_str()) {
            let allowed = if objects.is_empty() {
                format!("empty: env.task = {} takes no object", self.env.task)
            } else {
                format!("empty or one of {} for env.task = {}", objects.join(" | "), self.env.task)
            };
            return Err(ConfigError::Invalid { key: "env.object".into(), value: self.env.object.clone(), allowed });
        }
        if self.learner.algo.on_policy() {
            self.validate_on_policy()?;
        }
        if self.learner.initial_state != InitialState::Zero {
            let (algo, state) = (self.learner.algo, self.learner.initial_state);
            let refuse = |why: String| Err(ConfigError::Invalid { key: "learner.initial_state".into(), value: state.to_string(), allowed: why });
            if algo.arch() == Arch::Fc {
                return refuse(format!("zero for learner.algo = {algo} (a frame stack has no recurrent state)"));
            }
            if algo.on_policy() {
                return refuse(format!("zero for the on-policy learner.algo = {algo} (its windows start at an episode's first step)"));
            }
            if state == InitialState::Stored && self.all_actors() == 0 {
                return refuse("zero or episode for an offline run (a dataset carries no acting state)".into());
            }
            if state == InitialState::Episode && self.replay.burn_in != 0 {
                return Err(ConfigError::Invalid {
                    key: "replay.burn_in".into(),
                    value: self.replay.burn_in.to_string(),
                    allowed: "0 with learner.initial_state = episode (windows start from an episode's true state; a burn-in would leave its first steps untrained)".into(),
                });
            }
        }
        if self.learner.lstm_forget_bias != 0.0 && self.learner.algo.arch() == Arch::Fc {
            return Err(ConfigError::Invalid {
                key: "learner.lstm_forget_bias".into(),
                value: self.learner.lstm_forget_bias.to_string(),
                allowed: format!("0 for learner.algo = {} (a frame stack has no LSTM)", self.learner.algo),
            });
        }
        if self.learner.memory_deltas && self.learner.algo.arch() == Arch::Fc {
            return Err(ConfigError::Invalid {
                key: "learner.memory_deltas".into(),
                value: "true".into(),
                allowed: format!("false for learner.algo = {} (a frame stack has no memory to feed)", self.learner.algo),
            });
        }
        if self.learner.algo.behaviour_cloning() && self.replay.dataset.is_empty() {
            return Err(ConfigError::Invalid {
                key: "learner.algo".into(),
                value: self.learner.algo.to_string(),
                allowed: "an offline algorithm (with behaviour cloning) only with replay.dataset set".into(),
            });
        }
        if (1..1024).contains(&self.metrics.base_port) {
            return Err(ConfigError::Invalid {
                key: "metrics.base_port".into(),
                value: self.metrics.base_port.to_string(),
                allowed: "0 (free ports) or [1024, 65000]".into(),
            });
        }
        // The replay's rate limiter keeps sampled - spi x inserted within
        // +-tolerance: a window narrower than one insert plus one batch can
        // block both sides.
        let (spi, batch) = (self.samples_per_insert(), self.sampled_per_batch() as f64);
        if spi > 0.0 && 2.0 * self.replay.spi_tolerance < spi + batch {
            return Err(ConfigError::Invalid {
                key: "replay.spi_tolerance".into(),
                value: self.replay.spi_tolerance.to_string(),
                allowed: format!(">= (samples per insert {spi} + {batch} transitions per batch) / 2 = {} (else inserts and samples can both block)", (spi + batch) / 2.0),
            });
        }
        if self.replay.min_size > self.replay.capacity {
            return Err(ConfigError::Invalid {
                key: "replay.min_size".into(),
                value: self.replay.min_size.to_string(),
                allowed: format!("<= replay.capacity = {}", self.replay.capacity),
            });
        }
        Ok(())
    }

    /// What an on-policy algorithm needs: fresh episodes of its own
    /// snapshots, served once each.
    fn validate_on_policy(&self) -> Result<(), ConfigError> {
        let algo = self.learner.algo;
        let invalid = |key: &str, value: String, why: &str| {
            Err(ConfigError::Invalid { key: key.into(), value, allowed: format!("{why} for the on-policy learner.algo = {algo}") })
        };
        if self.replay.samples_per_insert != 0.0 {
            return invalid("replay.samples_per_insert", self.replay.samples_per_insert.to_string(), "0 (each episode is served once; there is no ratio to keep)");
        }
        if !self.replay.dataset.is_empty() {
            return invalid("replay.dataset", self.replay.dataset.clone(), "empty (it trains on its own fresh episodes)");
        }
        if self.replay.burn_in != 0 {
            return invalid("replay.burn_in", self.replay.burn_in.to_string(), "0 (windows start at an episode's first step)");
        }
        if self.actor.start_steps != 0 {
            return invalid("actor.start_steps", self.actor.start_steps.to_string(), "0 (random actions carry no behaviour probability)");
        }
        if self.learner.snapshot_source != SnapshotSource::Online {
            return invalid("learner.snapshot_source", self.learner.snapshot_source.to_string(), "online (actors act with the policy being optimised)");
        }
        if self.learner.ppo_minibatches > self.learner.batch_size {
            return invalid("learner.ppo_minibatches", self.learner.ppo_minibatches.to_string(), &format!("<= learner.batch_size = {} (a minibatch holds whole episodes)", self.learner.batch_size));
        }
        Ok(())
    }

    /// Applies one `section.key=value` override (the value a TOML literal,
    /// or a bare string), checked by the same rules as the file: an unknown
    /// section or key, a value of the wrong type or out of range is an error
    /// naming the key, and the config is left as it was.
    pub fn apply_override(&mut self, assignment: &str) -> Result<(), ConfigError> {
        self.apply_overrides(&[assignment])
    }

    /// Applies overrides in order and checks the result once, so that keys
    /// which must agree (capacity and min_size, say) can change together.
    /// On an error the config is left as it was.
    pub fn apply_overrides<S: AsRef<str>>(&mut self, assignments: &[S]) -> Result<(), ConfigError> {
        let mut cfg = self.clone();
        for a in assignments {
            cfg = cfg.with_key(a.as_ref())?;
        }
        cfg.validate()?;
        *self = cfg;
        Ok(())
    }

    /// This config with one `section.key=value` set (types checked, not yet the rules).
    fn with_key(&self, assignment: &str) -> Result<Config, ConfigError> {
        let invalid = |key: &str, value: &str, allowed: String| ConfigError::Invalid { key: key.into(), value: value.into(), allowed };
        let Some((key, value)) = assignment.split_once('=') else {
            return Err(invalid(assignment, "", "an override section.key=value".into()));
        };
        let (key, value) = (key.trim(), value.trim());
        let sections = self.sections();
        let Some((section, field)) = key.split_once('.') else {
            return Err(invalid(key, value, "an override section.key=value".into()));
        };
        let Some((_, fields)) = sections.iter().find(|(s, _)| *s == section) else {
            let names: Vec<&str> = sections.iter().map(|(s, _)| *s).collect();
            return Err(invalid(key, value, format!("a key of one of the sections {}", names.join(", "))));
        };
        if !fields.iter().any(|f| f.key == field) {
            let keys: Vec<&str> = fields.iter().map(|f| f.key).collect();
            return Err(invalid(key, value, format!("a key of [{section}]: {}", keys.join(", "))));
        }
        let literal = toml::from_str::<toml::Table>(&format!("x = {value}")).ok().and_then(|mut t| t.remove("x"));
        let v = literal.unwrap_or_else(|| toml::Value::String(value.to_string()));
        let mut table = toml::Value::try_from(self).map_err(|e| invalid(key, value, e.to_string()))?;
        table[section][field] = v.clone();
        let parsed: Result<Config, toml::de::Error> = table.clone().try_into();
        match parsed {
            Ok(cfg) => Ok(cfg),
            // A bare word that read as a number or boolean, for a text key.
            Err(_) if !v.is_str() => {
                table[section][field] = toml::Value::String(value.to_string());
                table.try_into().map_err(|e: toml::de::Error| invalid(key, value, e.message().to_string()))
            }
            Err(e) => Err(invalid(key, value, e.message().to_string())),
        }
    }

    /// Every section's fields, in file order.
    pub fn sections(&self) -> Vec<(&'static str, Vec<FieldInfo>)> {
        vec![
            (Run::KEY, self.run.fields()),
            (Env::KEY, self.env.fields()),
            (Actor::KEY, self.actor.fields()),
            (Replay::KEY, self.replay.fields()),
            (Learner::KEY, self.learner.fields()),
            (Transport::KEY, self.transport.fields()),
            (Remote::KEY, self.remote.fields()),
            (Metrics::KEY, self.metrics.fields()),
        ]
    }

    /// The resolved config as TOML, each key preceded by its doc and allowed values.
    pub fn to_documented_toml(&self) -> String {
        let mut out = String::new();
        for (section, fields) in self.sections() {
            out.push_str(&format!("[{section}]\n"));
            for f in fields {
                out.push_str(&format!("# {} (allowed: {})\n{} = {}\n", f.doc, f.allowed, f.key, f.value));
            }
            out.push('\n');
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(s: &str) -> Result<Config, ConfigError> {
        Config::from_toml(s, Path::new("test.toml"))
    }

    #[test]
    fn defaults_are_valid_and_round_trip_through_show() {
        let c = Config::default();
        c.validate().unwrap();
        let shown = c.to_documented_toml();
        assert_eq!(parse(&shown).unwrap(), c);
        // Every section is shown: one whose values differ from the defaults too.
        let mut c = Config::default();
        c.remote.listen = "tcp/0.0.0.0:7447".into();
        c.remote.hosts = vec!["cpu-a:2".into()];
        c.transport.resend_after_ms = 50;
        assert_eq!(parse(&c.to_documented_toml()).unwrap(), c);
    }

    #[test]
    fn remote_hosts_take_the_actor_ids_after_the_local_ones_and_bad_ones_are_named() {
        let mut c = Config::default();
        c.env.actors = 2;
        c.env.exec_actors = vec!["python3 d.py".into()];
        c.remote.listen = "tcp/0.0.0.0:7447".into();
        c.remote.hosts = vec!["a:2".into(), "b:3".into()];
        c.validate().unwrap();
        assert_eq!(c.all_actors(), 8);
        assert_eq!(c.remote_actor_ids("a"), Some(3..5));
        assert_eq!(c.remote_actor_ids("b"), Some(5..8));
        assert_eq!(c.remote_actor_ids("c"), None);
        c.env.actors = 0;
        c.env.exec_actors.clear();
        c.validate().expect("remote actors only: an online run");
        for bad in ["a", "a:0", "a:x", "a/b:1", "a:300"] {
            c.remote.hosts = vec![bad.into()];
            let e = c.validate().unwrap_err().to_string();
            assert!(e.contains("remote.hosts") && e.contains(bad), "{e}");
        }
        c.remote.hosts = vec!["a:1".into(), "a:2".into()];
        assert!(c.validate().unwrap_err().to_string().contains("named twice"));
        c.remote.hosts = vec!["a:1".into()];
        c.remote.listen.clear();
        assert!(c.validate().unwrap_err().to_string().contains("remote.listen"));
    }

    #[test]
    fn unknown_key_is_named() {
        let e = parse("[learner]\nbatch_sise = 3\n").unwrap_err().to_string();
        assert!(e.contains("batch_sise"), "{e}");
        assert!(e.contains("test.toml"), "{e}");
        let e = parse("[lerner]\n").unwrap_err().to_string();
        assert!(e.contains("lerner"), "{e}");
    }

    #[test]
    fn out_of_range_names_key_value_and_range() {
        let e = parse("[learner]\ngamma = 1.5\n").unwrap_err().to_string();
        assert!(e.contains("learner.gamma") && e.contains("1.5") && e.contains("[0, 1]"), "{e}");
        let e = parse("[learner]\ndevice = \"tpu\"\n").unwrap_err().to_string();
        assert!(e.contains("learner.device") && e.contains("cpu | cuda") && e.contains("line 2"), "{e}");
        let e = parse("[env]\ntask = \"cartpole\"\n").unwrap_err().to_string();
        assert!(e.contains("env.task") && e.contains("pendulum-p") && e.contains("`cartpole`"), "{e}");
        let e = parse("[run]\nname = \"a b\"\n").unwrap_err().to_string();
        assert!(e.contains("run.name"), "{e}");
    }

    #[test]
    fn wrong_type_is_a_parse_error_naming_the_key() {
        let e = parse("[env]\nactors = \"two\"\n").unwrap_err().to_string();
        assert!(e.contains("actors"), "{e}");
    }

    #[test]
    fn cross_field_rules_hold() {
        let e = parse("[replay]\nmin_size = 4\n").unwrap_err().to_string();
        assert!(e.contains("replay.min_size") && e.contains("16"), "{e}");
        let e = parse("[replay]\ncapacity = 100\nmin_size = 200\n").unwrap_err().to_string();
        assert!(e.contains("replay.capacity"), "{e}");
    }

    #[test]
    fn a_rate_limit_window_narrower_than_an_insert_and_a_batch_is_refused() {
        // Batches of 4 windows of 8 steps, one update per env step: 32
        // transitions sampled per insert and per batch, so the window must
        // be at least 32 wide.
        let base = "[learner]\nbatch_size = 4\nl1 = 4\nl2 = 4\nupdates_per_step = 1.0\n[replay]\nmin_size = 16\n";
        let c = parse(&format!("{base}spi_tolerance = 32\n")).unwrap();
        assert_eq!((c.samples_per_insert(), c.sampled_per_batch()), (32.0, 32));
        let e = parse(&format!("{base}spi_tolerance = 31\n")).unwrap_err().to_string();
        assert!(e.contains("replay.spi_tolerance") && e.contains("31") && e.contains(">= (samples per insert 32 + 32 transitions per batch) / 2 = 32"), "{e}");
        // replay.samples_per_insert, when set, is the ratio; burn-in steps are sampled too.
        let e = parse(&format!("{base}spi_tolerance = 40\nsamples_per_insert = 100.0\nburn_in = 2\n")).unwrap_err().to_string();
        assert!(e.contains("(samples per insert 100 + 40 transitions per batch) / 2 = 70"), "{e}");
        // On-policy, there is no ratio to keep.
        let ppo = parse("[actor]\nstart_steps = 0\n[learner]\nalgo = \"ppo\"\nsnapshot_source = \"online\"\n[replay]\nspi_tolerance = 0\n").unwrap();
        assert_eq!(ppo.samples_per_insert(), 0.0);
    }

    #[test]
    fn an_initial_state_other_than_zero_needs_a_memory_and_episode_windows_no_burn_in() {
        for state in ["stored", "episode"] {
            parse(&format!("[learner]\nalgo = \"td3-lstm\"\ninitial_state = \"{state}\"\n")).unwrap();
            let e = parse(&format!("[learner]\nalgo = \"td3\"\ninitial_state = \"{state}\"\n")).unwrap_err().to_string();
            assert!(e.contains("learner.initial_state") && e.contains(state) && e.contains("frame stack"), "{e}");
            let ppo = format!("[actor]\nstart_steps = 0\n[learner]\nalgo = \"ppo-lstm\"\nsnapshot_source = \"online\"\ninitial_state = \"{state}\"\n[replay]\nspi_tolerance = 0\n");
            let e = parse(&ppo).unwrap_err().to_string();
            assert!(e.contains("learner.initial_state") && e.contains("on-policy"), "{e}");
        }
        // Offline: a dataset has episodes but no acting states.
        let offline = "[env]\nactors = 0\n[learner]\nalgo = \"td3-bc-tcl\"\nmax_updates = 10\n[replay]\ndataset = \"d.tclr\"\n";
        parse(offline).unwrap();
        let stored = offline.replace("max_updates = 10", "max_updates = 10\ninitial_state = \"stored\"");
        assert!(parse(&stored).unwrap_err().to_string().contains("no acting state"));
        parse(&offline.replace("max_updates = 10", "max_updates = 10\ninitial_state = \"episode\"")).unwrap();
        // A burn-in would eat an episode's first steps.
        let e = parse("[learner]\ninitial_state = \"episode\"\n[replay]\nburn_in = 4\n").unwrap_err().to_string();
        assert!(e.contains("replay.burn_in") && e.contains("0 with learner.initial_state = episode"), "{e}");
    }

    #[test]
    fn memory_deltas_need_a_memory() {
        for algo in ["td3-tcl", "td3-lstm", "sac-lstm"] {
            parse(&format!("[learner]\nalgo = \"{algo}\"\nmemory_deltas = true\n")).unwrap();
        }
        for algo in ["td3", "sac"] {
            let e = parse(&format!("[learner]\nalgo = \"{algo}\"\nmemory_deltas = true\n")).unwrap_err().to_string();
            assert!(e.contains("learner.memory_deltas") && e.contains("frame stack"), "{algo}: {e}");
        }
    }

    #[test]
    fn a_forget_bias_needs_an_lstm() {
        for algo in ["td3-tcl", "td3-lstm", "sac-lstm"] {
            parse(&format!("[learner]\nalgo = \"{algo}\"\nlstm_forget_bias = 1.0\n")).unwrap();
        }
        for algo in ["td3", "sac"] {
            parse(&format!("[learner]\nalgo = \"{algo}\"\nlstm_forget_bias = 0.0\n")).unwrap();
            let e = parse(&format!("[learner]\nalgo = \"{algo}\"\nlstm_forget_bias = 1.0\n")).unwrap_err().to_string();
            assert!(e.contains("learner.lstm_forget_bias") && e.contains("no LSTM"), "{algo}: {e}");
        }
    }

    #[test]
    fn offline_needs_a_dataset_and_an_update_budget() {
        let e = parse("[env]\nactors = 0\n").unwrap_err().to_string();
        assert!(e.contains("env.actors") && e.contains("replay.dataset"), "{e}");
        parse("[env]\nactors = 0\n[replay]\ndataset = \"d.tclr\"\n[learner]\nmax_updates = 10\nalgo = \"td3-bc-tcl\"\n").unwrap();
        for algo in ["td3-bc", "sac-bc-lstm"] {
            let e = parse(&format!("[learner]\nalgo = \"{algo}\"\n")).unwrap_err().to_string();
            assert!(e.contains("learner.algo") && e.contains("replay.dataset"), "{algo}: {e}");
        }
    }

    #[test]
    fn on_policy_algorithms_refuse_what_they_cannot_use() {
        let base = "[actor]\nstart_steps = 0\n[learner]\nalgo = \"ppo\"\nsnapshot_source = \"online\"\n";
        parse(base).unwrap();
        for (extra, key) in [
            ("[replay]\nsamples_per_insert = 8.0\n", "replay.samples_per_insert"),
            ("[replay]\ndataset = \"d.tclr\"\n", "replay.dataset"),
            ("[replay]\nburn_in = 4\n", "replay.burn_in"),
        ] {
            let e = parse(&format!("{base}{extra}")).unwrap_err().to_string();
            assert!(e.contains(key) && e.contains("on-policy"), "{key}: {e}");
        }
        let e = parse("[learner]\nalgo = \"ppo-lstm\"\nsnapshot_source = \"online\"\n").unwrap_err().to_string();
        assert!(e.contains("actor.start_steps"), "{e}");
        let e = parse("[actor]\nstart_steps = 0\n[learner]\nalgo = \"ppo\"\n").unwrap_err().to_string();
        assert!(e.contains("learner.snapshot_source"), "{e}");
    }

    #[test]
    fn object_values_are_every_tasks_objects_or_empty() {
        assert_eq!(OBJECT_VALUES[0], "");
        for task in Task::ALL {
            assert!(objects_of(*task).iter().all(|o| OBJECT_VALUES.contains(o)), "{task}");
        }
        let all: usize = OBJECT_VALUES[1..].iter().filter(|o| PEN_OBJECTS.contains(o) || DRIVER_OBJECTS.contains(o)).count();
        assert_eq!(all, OBJECT_VALUES.len() - 1);
    }

    #[test]
    fn an_object_must_be_one_of_its_tasks() {
        let e = parse("[env]\ntask = \"pen-touch\"\nobject = \"driver\"\n").unwrap_err().to_string();
        assert!(e.contains("env.object") && e.contains("driver") && e.contains("cylinder-small") && e.contains("pen-touch"), "{e}");
        let e = parse("[env]\ntask = \"pendulum-p\"\nobject = \"pen\"\n").unwrap_err().to_string();
        assert!(e.contains("env.object") && e.contains("takes no object"), "{e}");
        assert!(parse("[env]\ntask = \"pick-screwdriver-touch\"\nobject = \"hammer\"\n").is_ok());
        assert!(parse("[env]\ntask = \"pen\"\nobject = \"hammer\"\n").is_ok());
    }

    #[test]
    fn overrides_apply_and_are_checked_like_the_file() {
        let mut c = Config::default();
        c.apply_override("learner.batch_size=32").unwrap();
        c.apply_override("learner.algo = td3-lstm").unwrap();
        c.apply_override("env.task=\"lunar-lander-p\"").unwrap();
        c.apply_override("run.seed=3").unwrap();
        assert_eq!((c.learner.batch_size, c.learner.algo, c.env.task, c.run.seed), (32, Algo::Td3Lstm, Task::LunarLanderP, 3));
        let before = c.clone();
        for (bad, names) in [
            ("learner.batch_sise=3", ["learner.batch_sise", "batch_size"]),
            ("lerner.tau=0.1", ["lerner.tau", "learner"]),
            ("learner.gamma=1.5", ["learner.gamma", "[0, 1]"]),
            ("learner.algo=sac9", ["learner.algo", "td3-tcl"]),
            ("env.actors=two", ["env.actors", "two"]),
            ("learner", ["learner", "section.key=value"]),
        ] {
            let e = c.apply_override(bad).unwrap_err().to_string();
            for n in names {
                assert!(e.contains(n), "{bad}: {e}");
            }
        }
        assert_eq!(c, before, "a refused override changes nothing");
        // Keys that must agree change together; a text key takes a bare number.
        c.apply_overrides(&["replay.capacity=100", "replay.min_size=50", "run.name=123"]).unwrap();
        assert_eq!((c.replay.capacity, c.replay.min_size, c.run.name.as_str()), (100, 50, "123"));
    }

    #[test]
    fn nan_is_rejected() {
        let e = parse("[learner]\ntau = nan\n").unwrap_err().to_string();
        assert!(e.contains("learner.tau"), "{e}");
    }
}
