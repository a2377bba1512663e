//! What a run's budget counts: env steps of all actors online, learner
//! updates offline (no actor steps an env for the replay). The progress
//! bar, eval.csv's x column and the figures' x axis follow it.

use proto::Config;

#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Budget {
    /// Env steps of all actors together (`actor.total_env_steps`).
    EnvSteps,
    /// Learner updates of an offline run (`learner.max_updates`).
    Updates,
}

impl Budget {
    /// The budget of a run with `actors` actors of any kind.
    pub fn of(actors: usize) -> Budget {
        if actors == 0 {
            Budget::Updates
        } else {
            Budget::EnvSteps
        }
    }

    /// The budget of `cfg`'s run.
    pub fn of_config(cfg: &Config) -> Budget {
        Budget::of(cfg.all_actors())
    }

    /// Its size in `cfg` (0 = until stopped).
    pub fn total(self, cfg: &Config) -> u64 {
        self.pick(cfg.actor.total_env_steps, cfg.learner.max_updates)
    }

    /// Of a run's counts, the one this budget counts.
    pub fn pick(self, env_steps: u64, updates: u64) -> u64 {
        match self {
            Budget::EnvSteps => env_steps,
            Budget::Updates => updates,
        }
    }

    /// Its unit, as text says it.
    pub fn unit(self) -> &'static str {
        match self {
            Budget::EnvSteps => "env steps",
            Budget::Updates => "updates",
        }
    }

    /// The eval.csv column of an evaluation's place in the budget.
    pub fn column(self) -> &'static str {
        match self {
            Budget::EnvSteps => "env_steps",
            Budget::Updates => "updates",
        }
    }

    /// The config key that sets it.
    pub fn key(self) -> &'static str {
        match self {
            Budget::EnvSteps => "actor.total_env_steps",
            Budget::Updates => "learner.max_updates",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::Budget;

    #[test]
    fn an_offline_run_is_measured_in_updates() {
        let mut cfg = proto::Config::default();
        cfg.env.actors = 0;
        cfg.learner.max_updates = 20_000;
        let b = Budget::of_config(&cfg);
        assert_eq!((b, b.total(&cfg), b.column(), b.unit()), (Budget::Updates, 20_000, "updates", "updates"));
        cfg.env.actors = 2;
        let b = Budget::of_config(&cfg);
        assert_eq!((b, b.total(&cfg), b.column()), (Budget::EnvSteps, cfg.actor.total_env_steps, "env_steps"));
    }
}
