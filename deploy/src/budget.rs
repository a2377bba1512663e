//! What a run's budget counts: env steps of all actors online, learner
//! updates offline (no actor steps an env for the replay). The progress
//! bar, eval.csv's x column and the figures' x axis follow it. A run's
//! budget may be raised after it stopped or finished: it goes on from its
//! checkpoints (`tcl launch --resume RUN --set KEY=N`; a sweep whose budget
//! grew does the same for its cells' runs).

use anyhow::{bail, Context, Result};
use proto::Config;

/// The keys a resumed run may change: how long it trains, not how.
pub const KEYS: [&str; 2] = ["actor.total_env_steps", "learner.max_updates"];

/// Whether budget `b` is budget `a` or more (0 = until stopped, more than any).
fn not_lower(a: u64, b: u64) -> bool {
    b == 0 || (a != 0 && b >= a)
}

/// The config a run of `cfg` goes on with: `sets` (`section.key=value`)
/// applied, each the key of the budget the run counts ([`Budget::key`])
/// and not lowering it. Errors name the key and what is allowed.
pub fn raise(cfg: &Config, sets: &[String]) -> Result<Config> {
    let budget = Budget::of_config(cfg);
    let own = budget.key();
    for s in sets {
        let key = crate::rundir::override_key(s);
        if !KEYS.contains(&key) {
            bail!("--set {s} with --resume: a resumed run changes only its budget ({}); start a new run to change {key}", KEYS.join(", "));
        }
        if key != own {
            bail!("--set {s} with --resume: this run counts its budget in {} ({own}); {key} does not end it", budget.unit());
        }
    }
    let mut out = cfg.clone();
    out.apply_overrides(sets).context("--set with --resume")?;
    let (was, now) = (budget.total(cfg), budget.total(&out));
    if !not_lower(was, now) {
        bail!("--set {own}={now} with --resume: the run's budget is {was}; a resumed run's budget may only be raised (to {was} or more, or 0 for no limit)");
    }
    Ok(out)
}

/// Whether `now` differs from `then`, in the keys `changed`, only by
/// raising the budget a run of `then` counts: such a run can go on to
/// `now` ([`raise`]).
pub fn only_raised(changed: &[String], then: &Config, now: &Config) -> bool {
    let budget = Budget::of_config(then);
    changed.len() == 1 && changed[0] == budget.key() && Budget::of_config(now) == budget && not_lower(budget.total(then), budget.total(now))
}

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
    use super::*;

    #[test]
    fn a_resumed_runs_budget_may_be_raised_and_nothing_else_changed() {
        let mut cfg = Config::default();
        cfg.actor.total_env_steps = 30_000;
        let sets = |s: &[&str]| s.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        let up = raise(&cfg, &sets(&["actor.total_env_steps=60000"])).unwrap();
        assert_eq!(up.actor.total_env_steps, 60_000);
        assert_eq!(raise(&cfg, &sets(&["actor.total_env_steps=30000"])).unwrap(), cfg, "the same budget: nothing changes");
        assert_eq!(raise(&cfg, &sets(&["actor.total_env_steps=0"])).unwrap().actor.total_env_steps, 0, "0: until stopped");
        let e = format!("{:#}", raise(&cfg, &sets(&["actor.total_env_steps=20000"])).unwrap_err());
        assert!(e.contains("actor.total_env_steps=20000") && e.contains("30000") && e.contains("only be raised"), "{e}");
        let e = format!("{:#}", raise(&cfg, &sets(&["learner.batch_size=64"])).unwrap_err());
        assert!(e.contains("learner.batch_size") && e.contains("actor.total_env_steps, learner.max_updates"), "{e}");
        let e = format!("{:#}", raise(&cfg, &sets(&["actor.total_env_steps=-1"])).unwrap_err());
        assert!(e.contains("actor.total_env_steps"), "{e}");
        // A sweep's cell: its config now against its run's.
        let mut unlimited = cfg.clone();
        unlimited.actor.total_env_steps = 0;
        let keys = |k: &[&str]| k.iter().map(|x| x.to_string()).collect::<Vec<_>>();
        assert!(only_raised(&keys(&["actor.total_env_steps"]), &cfg, &up));
        assert!(only_raised(&keys(&["actor.total_env_steps"]), &cfg, &unlimited));
        assert!(!only_raised(&keys(&["actor.total_env_steps"]), &up, &cfg), "lowered");
        assert!(!only_raised(&keys(&["actor.total_env_steps"]), &unlimited, &cfg), "from no limit to one");
        assert!(!only_raised(&keys(&["actor.total_env_steps", "learner.batch_size"]), &cfg, &up), "and another key");
        assert!(!only_raised(&[], &cfg, &cfg), "nothing changed: nothing to raise");
        // An offline run counts updates: actor.total_env_steps does not end it.
        let mut offline = Config::default();
        offline.env.actors = 0;
        offline.replay.dataset = "d.tclr".into();
        offline.learner.algo = "td3-bc".parse().unwrap();
        offline.learner.max_updates = 20_000;
        let more = raise(&offline, &sets(&["learner.max_updates=50000"])).unwrap();
        assert_eq!(more.learner.max_updates, 50_000);
        assert!(only_raised(&keys(&["learner.max_updates"]), &offline, &more));
        let e = format!("{:#}", raise(&offline, &sets(&["actor.total_env_steps=90000"])).unwrap_err());
        assert!(e.contains("counts its budget in updates (learner.max_updates)"), "{e}");
        let mut steps = offline.clone();
        steps.actor.total_env_steps = 90_000;
        assert!(!only_raised(&keys(&["actor.total_env_steps"]), &offline, &steps), "not the budget it counts");
        let e = format!("{:#}", raise(&cfg, &sets(&["learner.max_updates=10"])).unwrap_err());
        assert!(e.contains("counts its budget in env steps (actor.total_env_steps)"), "{e}");
    }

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
