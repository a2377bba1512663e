//! The [`Env`] trait every environment implements (a simulator here, a real
//! robot behind a process boundary later), its step/reset results, the typed
//! [`EnvError`], and the helpers the environments share: action validation
//! and clipping ([`clip_action`]) and the episode bookkeeping
//! ([`EpisodeClock`]) that implements Gymnasium's terminated/truncated rule.
//!
//! Semantics follow Gymnasium: `terminated` means the task reached a terminal
//! state (a value target would not bootstrap), `truncated` means the episode
//! was cut by the time limit at `max_episode_steps` (a target would
//! bootstrap); both can be true on the same step. The limit is applied
//! inside the env, so no wrapper is needed. After either, the env must be
//! reset before it is stepped again.

use proto::spec::{EnvSpec, SpecError};

/// Diagnostics for analysis that are never part of the observation:
/// named scalars (names in [`EnvSpec::info`], e.g. `success`) and the
/// privileged state (layout in [`EnvSpec::privileged`], e.g. the full
/// physical state for a latent-state probe).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Info {
    pub scalars: Vec<f64>,
    pub privileged: Vec<f32>,
}

impl Info {
    /// The scalar named `name` according to `spec`.
    pub fn scalar(&self, spec: &EnvSpec, name: &str) -> Option<f64> {
        spec.info_index(name).and_then(|i| self.scalars.get(i).copied())
    }
}

/// What `reset` returns: the first observation and its info.
#[derive(Debug, Clone, PartialEq)]
pub struct Reset {
    pub obs: Vec<f32>,
    pub info: Info,
}

/// What `step` returns.
#[derive(Debug, Clone, PartialEq)]
pub struct Step {
    pub obs: Vec<f32>,
    pub reward: f32,
    pub terminated: bool,
    pub truncated: bool,
    pub info: Info,
    /// The step did not happen as asked: a hardware driver timed out,
    /// failed or was safe-stopped before it, or a simulation diverged (and
    /// MuJoCo reset it) during it. `obs` is the last real
    /// observation, the episode is over (`truncated`), and the action and
    /// reward are not a transition: acting stores none for this step.
    pub cut: bool,
}

impl Step {
    /// The episode is over (terminated or truncated); reset before stepping.
    pub fn done(&self) -> bool {
        self.terminated || self.truncated
    }
}

/// Options for [`crate::make_env`]. A task refuses an option it does not
/// take with [`EnvError::BadOption`].
#[derive(Debug, Clone, Default, PartialEq)]
pub struct EnvOptions {
    /// Replace the task's episode limit (its `max_episode_steps`).
    pub max_episode_steps: Option<u32>,
    /// The object in the hand (the `pen` tasks only; default `pen`): one of
    /// [`crate::mujoco::pen::OBJECTS`]. The observation layout is the same
    /// for every object, so a policy trained on one runs on the others.
    pub object: Option<String>,
    /// Control steps per env step, the action held and the rewards summed
    /// (the `quadruped` tasks only; default 2, DMC Vision's action repeat).
    pub action_repeat: Option<u32>,
    /// The longest wait for a step's reply from a driver process (the
    /// `exec:` tasks only; the simulated tasks step in-process and ignore
    /// it). Past it the episode ends as truncated and the driver is told to
    /// stop. Default: [`crate::exec::STEP_TIMEOUT_PERIODS`] control periods
    /// of the driver's spec, at least [`crate::exec::MIN_STEP_TIMEOUT`].
    pub step_timeout: Option<std::time::Duration>,
    /// The longest wait for a driver's hello and for its reset replies
    /// (`exec:` tasks only, ignored by the others; default 30 s for the
    /// hello, 60 s for a reset).
    pub reset_timeout: Option<std::time::Duration>,
    /// End an episode, terminated, when the object falls below the drop
    /// height (the `pen` tasks only; default off): the rule of Adroit's Pen
    /// v0 (mj_envs, D4RL), which the paper trains on. Off, the tasks are
    /// gymnasium-robotics v1, which never terminates.
    pub end_on_drop: bool,
}

impl EnvOptions {
    /// The options a run config asks for (`[env]` section).
    pub fn from_config(env: &proto::config::Env) -> EnvOptions {
        EnvOptions {
            max_episode_steps: (env.max_episode_steps > 0).then_some(env.max_episode_steps),
            object: (!env.object.is_empty()).then(|| env.object.clone()),
            action_repeat: (env.action_repeat > 0).then_some(env.action_repeat),
            end_on_drop: env.end_on_drop,
            ..Default::default()
        }
    }
}

/// An environment. Seeded and deterministic: the same seed and actions give
/// the same episode. `Send`, so an actor can hold several and move them to
/// worker threads.
///
/// Nothing here assumes that reset is instant or cannot fail (a robot may
/// need to be brought back by a person, a link may drop); setting the
/// initial state is a separate, optional capability ([`Env::reset_to`]).
pub trait Env: Send {
    /// The observation layout, action bounds and limits; constant for the
    /// env's lifetime.
    fn spec(&self) -> &EnvSpec;

    /// Starts an episode whose randomness is fixed by `seed`.
    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError>;

    /// Applies one action: it must have `action_dim` finite components
    /// (else [`EnvError::InvalidAction`]); components outside the bounds are
    /// clipped to them. Fails with [`EnvError::NeedsReset`] before the first
    /// reset and after the episode ended.
    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError>;

    /// Starts an episode from the given initial state (layout
    /// [`EnvSpec::init_state`]), with the remaining randomness fixed by
    /// `seed`. Optional: by default [`EnvError::Unsupported`].
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        let _ = (seed, state);
        Err(EnvError::Unsupported { task: self.spec().name.clone(), capability: "setting the initial state" })
    }

    /// The initial state (layout [`EnvSpec::init_state`]) the current
    /// episode started from, where the env can report it; passing it to
    /// [`Env::reset_to`] with the same seed replays the episode.
    fn initial_state(&self) -> Option<Vec<f64>> {
        None
    }

    /// A picture of the current state for people (not an observation):
    /// `height` rows of `width` RGB pixels from the task's own camera.
    /// Tasks without one say so with [`EnvError::Unavailable`].
    fn render(&self, width: usize, height: usize) -> Result<Vec<u8>, EnvError> {
        let _ = (width, height);
        Err(EnvError::Unavailable { task: self.spec().name.clone(), message: "this task has no camera to render".into() })
    }
}

/// Everything that can go wrong with an environment.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EnvError {
    #[error("unknown task '{task}'; known tasks: {}", known.join(", "))]
    UnknownTask { task: String, known: Vec<String> },
    /// An action of the wrong length or with a non-finite component;
    /// `source` names the expected length or the index of the bad value.
    #[error("task {task}: invalid {source}")]
    InvalidAction { task: String, source: SpecError },
    /// An initial state of the wrong length, non-finite or out of bounds.
    #[error("task {task}: invalid {source}")]
    InvalidState { task: String, source: SpecError },
    #[error("task {task}: step called {reason}; call reset first")]
    NeedsReset { task: String, reason: &'static str },
    #[error("task {task} does not support {capability}")]
    Unsupported { task: String, capability: &'static str },
    #[error("task {task}: option {option}: {reason}")]
    BadOption { task: String, option: &'static str, reason: String },
    /// A failure of whatever runs the environment (a simulator, a robot link).
    #[error("task {task}: {message}")]
    Backend { task: String, message: String },
    /// Something the environment needs is not installed on this machine
    /// (model assets, an offscreen renderer); `message` names what is
    /// missing, where it was looked for, and what installs it.
    #[error("task {task} is unavailable: {message}")]
    Unavailable { task: String, message: String },
}

/// Validates `action` against `spec` (length `N == action_dim`, finite) and
/// returns it clipped component-wise to `[action_low, action_high]`.
/// Out-of-bound actions are not an error: they are clipped, as Gymnasium's
/// Pendulum and LunarLander do themselves.
pub fn clip_action<const N: usize>(spec: &EnvSpec, action: &[f32]) -> Result<[f32; N], EnvError> {
    debug_assert_eq!(spec.action_dim, N);
    spec.check_action(action).map_err(|source| EnvError::InvalidAction { task: spec.name.clone(), source })?;
    let mut out = [0.0f32; N];
    for (i, o) in out.iter_mut().enumerate() {
        *o = action[i].clamp(spec.action_low[i], spec.action_high[i]);
    }
    Ok(out)
}

/// Validates an initial state against `spec` (length, finite, bounds).
pub fn check_init_state(spec: &EnvSpec, state: &[f64]) -> Result<(), EnvError> {
    spec.check_init_state(state).map_err(|source| EnvError::InvalidState { task: spec.name.clone(), source })
}

/// Picks the components `indices` of a full observation: how the
/// partially observed ("-P") variants are derived from the full ones.
pub fn select(full: &[f32], indices: &[usize]) -> Vec<f32> {
    indices.iter().map(|&i| full[i]).collect()
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Phase {
    NotStarted,
    Running,
    Ended,
}

/// Episode bookkeeping shared by the environments: counts steps, decides
/// truncation at the limit (Gymnasium's `TimeLimit`: `truncated` once the
/// step count reaches the limit, whether or not the step also terminated),
/// and refuses steps outside an episode.
#[derive(Debug, Clone)]
pub struct EpisodeClock {
    max_steps: u32,
    steps: u32,
    phase: Phase,
}

impl EpisodeClock {
    pub fn new(max_steps: u32) -> Self {
        Self { max_steps, steps: 0, phase: Phase::NotStarted }
    }

    /// A new episode starts.
    pub fn start(&mut self) {
        self.steps = 0;
        self.phase = Phase::Running;
    }

    /// Fails unless an episode is running (call before simulating a step).
    pub fn check_running(&self, task: &str) -> Result<(), EnvError> {
        match self.phase {
            Phase::Running => Ok(()),
            Phase::NotStarted => Err(EnvError::NeedsReset { task: task.into(), reason: "before the first reset" }),
            Phase::Ended => Err(EnvError::NeedsReset { task: task.into(), reason: "after the episode ended" }),
        }
    }

    /// Counts a simulated step that did (or did not) terminate; returns
    /// whether it is truncated.
    pub fn tick(&mut self, terminated: bool) -> bool {
        self.steps += 1;
        let truncated = self.steps >= self.max_steps;
        if terminated || truncated {
            self.phase = Phase::Ended;
        }
        truncated
    }

    /// Steps taken in the current episode.
    pub fn steps(&self) -> u32 {
        self.steps
    }
}

/// A task-specific option of [`EnvOptions`]. Every task takes
/// `max_episode_steps`, and the timeouts (which only driver processes use);
/// each registered task declares which of these it takes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskOption {
    /// [`EnvOptions::object`].
    Object,
    /// [`EnvOptions::action_repeat`].
    ActionRepeat,
    /// [`EnvOptions::end_on_drop`].
    EndOnDrop,
}

impl TaskOption {
    pub const ALL: [TaskOption; 3] = [TaskOption::Object, TaskOption::ActionRepeat, TaskOption::EndOnDrop];

    /// The option's name (as in [`EnvError::BadOption`] and the config).
    pub fn name(self) -> &'static str {
        match self {
            TaskOption::Object => "object",
            TaskOption::ActionRepeat => "action_repeat",
            TaskOption::EndOnDrop => "end_on_drop",
        }
    }

    fn is_set(self, o: &EnvOptions) -> bool {
        match self {
            TaskOption::Object => o.object.is_some(),
            TaskOption::ActionRepeat => o.action_repeat.is_some(),
            TaskOption::EndOnDrop => o.end_on_drop,
        }
    }
}

impl EnvOptions {
    /// The one check of which options a task takes: refuses an option that
    /// `takes` (the task's declaration) does not list, naming the tasks that
    /// do take it, and a zero episode limit or timeout.
    pub fn check(&self, task: &str, takes: &[TaskOption]) -> Result<(), EnvError> {
        for opt in TaskOption::ALL {
            if opt.is_set(self) && !takes.contains(&opt) {
                return Err(EnvError::BadOption {
                    task: task.into(),
                    option: opt.name(),
                    reason: format!("{task} does not take it; the tasks that do: {}", crate::tasks_taking(opt).join(", ")),
                });
            }
        }
        if self.max_episode_steps == Some(0) {
            return Err(EnvError::BadOption { task: task.into(), option: "max_episode_steps", reason: "must be at least 1".into() });
        }
        for (option, t) in [("step_timeout", self.step_timeout), ("reset_timeout", self.reset_timeout)] {
            if t == Some(std::time::Duration::ZERO) {
                return Err(EnvError::BadOption { task: task.into(), option, reason: "must be longer than zero".into() });
            }
        }
        Ok(())
    }
}

/// Applies [`EnvOptions`] to the spec of a task that takes no task-specific
/// option: checks them, then sets the episode limit.
pub(crate) fn apply_options(spec: EnvSpec, options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    options.check(&spec.name, &[])?;
    apply_episode_limit(spec, options)
}

/// Applies `max_episode_steps` of [`EnvOptions`] to a task's spec, once
/// [`EnvOptions::check`] has passed.
pub(crate) fn apply_episode_limit(mut spec: EnvSpec, options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    if let Some(n) = options.max_episode_steps {
        spec.max_episode_steps = n;
    }
    Ok(spec)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proto::spec::{ObsField, Slot};

    fn spec() -> EnvSpec {
        EnvSpec {
            name: "x".into(),
            obs: vec![ObsField::scalar("a", -1.0, 1.0)],
            action_dim: 2,
            action_low: vec![-1.0, 0.0],
            action_high: vec![1.0, 2.0],
            max_episode_steps: 3,
            control_period_s: 0.1,
            info: vec![],
            privileged: vec![],
            init_state: vec![],
        }
    }

    #[test]
    fn clip_action_clips_and_validates() {
        let s = spec();
        assert_eq!(clip_action::<2>(&s, &[5.0, -3.0]).unwrap(), [1.0, 0.0]);
        assert_eq!(clip_action::<2>(&s, &[0.25, 1.5]).unwrap(), [0.25, 1.5]);
        match clip_action::<2>(&s, &[0.0, f32::INFINITY]) {
            Err(EnvError::InvalidAction { task, source: SpecError::NotFinite { what: Slot::Action, index: 1, .. } }) => {
                assert_eq!(task, "x")
            }
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn clock_truncates_at_limit_and_refuses_after_end() {
        let mut c = EpisodeClock::new(3);
        assert!(c.check_running("x").is_err());
        c.start();
        assert!(!c.tick(false));
        assert!(!c.tick(false));
        assert!(c.tick(false), "third step of three is truncated");
        assert!(matches!(c.check_running("x"), Err(EnvError::NeedsReset { .. })));
        c.start();
        assert!(!c.tick(true));
        assert!(c.check_running("x").is_err(), "terminated episodes end too");
    }
}
