//! The resolved run: a [`Plan`] is built once from a validated [`Config`]
//! and the task's [`EnvSpec`], and derives everything the processes must
//! agree on — the batch layout, the service sizes, the actor count — so
//! that no process re-derives them by hand (or builds an environment just
//! to learn its sizes).

use crate::config::Config;
use crate::spec::EnvSpec;
use crate::transport::Sizing;
use crate::wire::BatchLayout;

/// The processes of a run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Process {
    Launcher,
    Replay,
    Learner,
    Actor(u32),
    /// The link tunnel to other hosts (`tcl tunnel`).
    Tunnel,
    /// An offline run's evaluator (`tcl actor --evaluate-only`): it
    /// evaluates the learner's snapshots and sends no transitions.
    Evaluator,
}

/// The tunnel's /metrics port above `metrics.base_port` (after any actor's).
pub const TUNNEL_PORT_OFFSET: u16 = 1000;
/// An offline run's evaluator's /metrics port above `metrics.base_port`
/// (it has no actors, so actor 0's).
pub const EVALUATOR_PORT_OFFSET: u16 = 3;

impl Process {
    /// Its name in logs and metrics labels (`replay`, `actor-3`, ...).
    pub fn name(self) -> String {
        match self {
            Process::Launcher => "launcher".into(),
            Process::Replay => "replay".into(),
            Process::Learner => "learner".into(),
            Process::Actor(i) => format!("actor-{i}"),
            Process::Tunnel => "tunnel".into(),
            Process::Evaluator => "evaluator".into(),
        }
    }

    /// Its /metrics port above `metrics.base_port`.
    fn port_offset(self) -> u16 {
        match self {
            Process::Launcher => 0,
            Process::Replay => 1,
            Process::Learner => 2,
            Process::Actor(i) => 3 + i as u16,
            Process::Tunnel => TUNNEL_PORT_OFFSET,
            Process::Evaluator => EVALUATOR_PORT_OFFSET,
        }
    }
}

/// What each actor process of a launch is given: its env steps, its
/// random phase (uniform random actions), and its env steps in the run's
/// earlier launches (its evaluations keep the run's schedule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ActorShare {
    pub steps: u64,
    pub start: u64,
    pub before: u64,
}

/// A config and the spec of its task, with what follows from both.
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    pub config: Config,
    pub spec: EnvSpec,
}

/// A config and spec that do not go together.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PlanError {
    #[error("env.task is `{task}` but the spec given is of `{spec}`")]
    Task { task: String, spec: String },
    #[error("learner.l1 + learner.l2 = {window} is shorter than an episode of {task} ({steps} steps and its final observation): {why} trains on whole episodes; set l1 + l2 >= {need}")]
    Window { why: String, task: String, window: usize, steps: u32, need: usize },
}

impl Plan {
    /// Pairs a validated config with the spec of its `env.task`.
    pub fn new(config: Config, spec: EnvSpec) -> Result<Plan, PlanError> {
        if spec.name != config.env.task.name() {
            return Err(PlanError::Task { task: config.env.task.to_string(), spec: spec.name });
        }
        let plan = Plan { config, spec };
        let need = plan.spec.max_episode_steps as usize + 1;
        let (algo, whole) = (plan.config.learner.algo, plan.whole_episodes());
        if whole && plan.window() < need {
            return Err(PlanError::Window {
                why: if algo.on_policy() { format!("the on-policy learner.algo = {algo}") } else { "learner.initial_state = episode".into() },
                task: plan.spec.name.clone(),
                window: plan.window(),
                steps: plan.spec.max_episode_steps,
                need,
            });
        }
        Ok(plan)
    }

    /// Whether every window is a whole episode from its first step: the
    /// on-policy algorithms' and `learner.initial_state = "episode"`'s.
    pub fn whole_episodes(&self) -> bool {
        self.config.learner.algo.on_policy() || self.config.learner.initial_state == crate::config::InitialState::Episode
    }

    /// Steps per sampled window: burn-in + L1 + L2.
    pub fn window(&self) -> usize {
        self.config.window()
    }

    /// The batch payload between replay and learner.
    pub fn batch_layout(&self) -> BatchLayout {
        BatchLayout {
            n: self.config.learner.batch_size,
            t: self.window(),
            obs_dim: self.spec.obs_dim(),
            act_dim: self.spec.action_dim,
            state_dim: self.state_dim(),
        }
    }

    /// Floats of acting state each transition carries: (h, c) of the
    /// acting LSTM with `learner.initial_state = "stored"`, else none.
    pub fn state_dim(&self) -> usize {
        self.config.learner.stored_state_dim(self.spec.obs_dim())
    }

    /// iceoryx2 service sizes every process of the run opens with.
    pub fn sizing(&self) -> Sizing {
        Sizing::from_config(&self.config)
    }

    /// Actors that step environments: native ones, hardware ones and those
    /// on other hosts.
    pub fn actors(&self) -> usize {
        self.config.all_actors()
    }

    /// No actors at all: the learner trains from `replay.dataset` only.
    pub fn offline(&self) -> bool {
        self.actors() == 0
    }

    /// The /metrics port of `process` (0 = metrics off, or with
    /// `metrics.base_port = 0` none unless the launcher passes one).
    pub fn metrics_port(&self, process: Process) -> u16 {
        let m = &self.config.metrics;
        if m.enabled && m.base_port != 0 {
            m.base_port.saturating_add(process.port_offset())
        } else {
            0
        }
    }

    /// Floats of one transition on the wire: observation, action and
    /// acting state.
    pub fn transition_floats(&self) -> usize {
        self.spec.obs_dim() + self.spec.action_dim + self.state_dim()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(name: &str, obs: usize, act: usize) -> EnvSpec {
        EnvSpec::boxed(name, obs, act)
    }

    #[test]
    fn on_policy_and_episode_windows_must_hold_a_whole_episode() {
        let mut ppo = Config::default();
        ppo.learner.algo = crate::choices::Algo::Ppo;
        let mut episode = Config::default();
        episode.learner.initial_state = crate::config::InitialState::Episode;
        for (mut c, why) in [(ppo, "the on-policy learner.algo = ppo"), (episode, "learner.initial_state = episode")] {
            (c.learner.l1, c.learner.l2) = (184, 16);
            let e = Plan::new(c.clone(), spec("pendulum-p", 2, 1)).unwrap_err();
            assert!(matches!(e, PlanError::Window { window: 200, steps: 200, need: 201, .. }), "{e}");
            assert!(e.to_string().contains(&format!("{why} trains on whole episodes; set l1 + l2 >= 201")), "{e}");
            c.learner.l1 = 185;
            let p = Plan::new(c, spec("pendulum-p", 2, 1)).unwrap();
            assert!(p.whole_episodes() && p.state_dim() == 0);
        }
        assert!(!Plan::new(Config::default(), spec("pendulum-p", 2, 1)).unwrap().whole_episodes());
    }

    #[test]
    fn the_layout_follows_config_and_spec() {
        let mut c = Config::default();
        c.replay.burn_in = 4;
        c.learner.l1 = 8;
        c.learner.l2 = 6;
        c.learner.batch_size = 32;
        let p = Plan::new(c, spec("pendulum-p", 2, 1)).unwrap();
        assert_eq!(p.window(), 18);
        assert_eq!(p.batch_layout(), BatchLayout { n: 32, t: 18, obs_dim: 2, act_dim: 1, state_dim: 0 });
        assert_eq!(p.transition_floats(), 3);
        assert_eq!(p.actors(), 2);
        assert!(!p.offline());
        // Actors on other hosts only: an online run all the same.
        let mut r = p.config.clone();
        r.env.actors = 0;
        r.remote.listen = "tcp/0.0.0.0:7447".into();
        r.remote.hosts = vec!["far:2".into()];
        let r = Plan::new(r, spec("pendulum-p", 2, 1)).unwrap();
        assert_eq!(r.actors(), 2);
        assert!(!r.offline(), "remote actors make a run online (its rate limiter on)");
        let base = p.config.metrics.base_port;
        assert_eq!([p.metrics_port(Process::Launcher), p.metrics_port(Process::Replay), p.metrics_port(Process::Learner), p.metrics_port(Process::Actor(2))], [base, base + 1, base + 2, base + 5]);
        let mut q = p.clone();
        q.config.metrics.enabled = false;
        assert_eq!(q.metrics_port(Process::Actor(0)), 0);
        assert_eq!(Process::Actor(3).name(), "actor-3");
    }

    #[test]
    fn a_spec_of_another_task_is_refused() {
        let e = Plan::new(Config::default(), spec("pen-touch", 51, 24)).unwrap_err();
        assert!(e.to_string().contains("pendulum-p") && e.to_string().contains("pen-touch"), "{e}");
    }
}
