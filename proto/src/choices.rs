//! The config's enumerated values as types: `learner.algo`, `learner.device`,
//! `learner.precision`, `learner.initial_state`, `learner.snapshot_source` and `env.task` are parsed once, into these
//! enums, so no process compares strings. Each parses from (and prints as)
//! its config spelling; a wrong spelling is an error that lists the allowed
//! ones.

use serde::{Deserialize, Deserializer, Serialize, Serializer};
use std::fmt;
use std::str::FromStr;

/// A config spelling that is not one of the allowed.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("`{value}` is not a {what}: allowed one of {}", allowed.join(" | "))]
pub struct ChoiceError {
    pub what: &'static str,
    pub value: String,
    pub allowed: &'static [&'static str],
}

macro_rules! choice {
    ($(#[doc = $doc:literal])* $name:ident ($what:literal) { $($(#[doc = $vdoc:literal])* $variant:ident = $s:literal,)* }) => {
        $(#[doc = $doc])*
        #[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
        pub enum $name { $($(#[doc = $vdoc])* $variant,)* }

        impl $name {
            /// Every value, in the config's order.
            pub const ALL: &'static [$name] = &[$($name::$variant),*];
            /// Every config spelling, in the same order.
            pub const NAMES: &'static [&'static str] = &[$($s),*];

            /// The config spelling.
            pub fn name(self) -> &'static str {
                match self { $($name::$variant => $s,)* }
            }
        }

        impl fmt::Display for $name {
            fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str(self.name())
            }
        }

        impl FromStr for $name {
            type Err = ChoiceError;
            fn from_str(s: &str) -> Result<Self, ChoiceError> {
                match s {
                    $($s => Ok($name::$variant),)*
                    _ => Err(ChoiceError { what: $what, value: s.into(), allowed: Self::NAMES }),
                }
            }
        }

        impl Serialize for $name {
            fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
                s.serialize_str(self.name())
            }
        }

        impl<'de> Deserialize<'de> for $name {
            fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
                let s = String::deserialize(d)?;
                s.parse().map_err(serde::de::Error::custom)
            }
        }
    };
}

choice! {
    /// `learner.algo`: TD3+TCL (ours) and the baselines, online and offline.
    Algo ("learner.algo") {
        Td3Tcl = "td3-tcl",
        Td3Lstm = "td3-lstm",
        Td3 = "td3",
        Td3BcTcl = "td3-bc-tcl",
        Td3BcLstm = "td3-bc-lstm",
        Td3Bc = "td3-bc",
        Sac = "sac",
        SacLstm = "sac-lstm",
        SacBc = "sac-bc",
        SacBcLstm = "sac-bc-lstm",
        Ppo = "ppo",
        PpoLstm = "ppo-lstm",
    }
}

/// The objective an algorithm optimises.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Family {
    /// TD3 (and TD3+BC, TD3+TCL): a deterministic policy, the actor adds noise.
    Td3,
    /// SAC (and SAC+BC): a sampled policy, soft target, learned temperature.
    Sac,
    /// PPO: on-policy, clipped surrogate over GAE advantages.
    Ppo,
}

/// The network family of an algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Arch {
    /// f, g, h, W + actor and critics on [z, q].
    Tcl,
    /// Independent LSTMs for actor and critic.
    Lstm,
    /// Frame stack of 3, no memory.
    Fc,
}

impl Algo {
    /// Its network family.
    pub fn arch(self) -> Arch {
        match self {
            Algo::Td3Tcl | Algo::Td3BcTcl => Arch::Tcl,
            Algo::Td3Lstm | Algo::Td3BcLstm | Algo::SacLstm | Algo::SacBcLstm | Algo::PpoLstm => Arch::Lstm,
            Algo::Td3 | Algo::Td3Bc | Algo::Sac | Algo::SacBc | Algo::Ppo => Arch::Fc,
        }
    }

    /// Offline, with a behaviour-cloning term in the actor loss (TD3+BC,
    /// SAC+BC)?
    pub fn behaviour_cloning(self) -> bool {
        matches!(self, Algo::Td3BcTcl | Algo::Td3BcLstm | Algo::Td3Bc | Algo::SacBc | Algo::SacBcLstm)
    }

    /// Its objective.
    pub fn family(self) -> Family {
        match self {
            Algo::Sac | Algo::SacLstm | Algo::SacBc | Algo::SacBcLstm => Family::Sac,
            Algo::Ppo | Algo::PpoLstm => Family::Ppo,
            _ => Family::Td3,
        }
    }

    /// A tanh-squashed Gaussian policy that actors sample from (SAC, PPO);
    /// the TD3 family acts with a deterministic policy plus the actor's
    /// Gaussian noise.
    pub fn stochastic(self) -> bool {
        self.family() != Family::Td3
    }

    /// Trains on fresh episodes of its own snapshots only (PPO).
    pub fn on_policy(self) -> bool {
        self.family() == Family::Ppo
    }
}

choice! {
    /// `learner.device`: where the updates run.
    Device ("learner.device") {
        Cpu = "cpu",
        Cuda = "cuda",
    }
}

choice! {
    /// `learner.precision`: the number format of the update's matrix products.
    Precision ("learner.precision") {
        /// bf16 where the device has fast bf16 products (a CPU with AMX-BF16 or AVX512-BF16, or CUDA), f32 elsewhere.
        Auto = "auto",
        /// Every product in f32.
        F32 = "f32",
        /// Matrix products in bf16; weights, optimiser state, targets, cell states and loss sums in f32.
        Bf16 = "bf16",
    }
}

choice! {
    /// `learner.initial_state`: the LSTM state a training window starts from.
    InitialState ("learner.initial_state") {
        /// Zero (as at an episode start), then `replay.burn_in` steps without gradient.
        Zero = "zero",
        /// The state the acting policy had at the window's first step, sent by the actors with every transition and stored by the replay (R2D2), then `replay.burn_in` steps without gradient.
        Stored = "stored",
        /// Zero at an episode's first step: every window starts there (as acting's memory does) and holds the whole episode (l1 + l2 > the task's episode limit, no burn-in).
        Episode = "episode",
    }
}

choice! {
    /// `learner.snapshot_source`: which copy of the acting networks is published.
    SnapshotSource ("learner.snapshot_source") {
        /// The EMA targets (smoother).
        Ema = "ema",
        /// The online networks (Algorithm 1 acts with them).
        Online = "online",
    }
}

choice! {
    /// `env.task`: the registered simulated tasks (`tcl env list`).
    Task ("env.task") {
        Pendulum = "pendulum",
        PendulumP = "pendulum-p",
        LunarLander = "lunar-lander",
        LunarLanderP = "lunar-lander-p",
        Pen = "pen",
        PenTouch = "pen-touch",
        QuadrupedWalk = "quadruped-walk",
        QuadrupedWalkPixels = "quadruped-walk-pixels",
        PickScrewdriverTouch = "pick-screwdriver-touch",
        HookPullTabTouch = "hook-pull-tab-touch",
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_value_round_trips_through_its_spelling() {
        for a in Algo::ALL {
            assert_eq!(a.name().parse::<Algo>().unwrap(), *a);
        }
        for t in Task::ALL {
            assert_eq!(t.to_string().parse::<Task>().unwrap(), *t);
        }
        assert_eq!(Task::NAMES.len(), Task::ALL.len());
        assert_eq!("online".parse::<SnapshotSource>().unwrap(), SnapshotSource::Online);
    }

    #[test]
    fn a_wrong_spelling_lists_the_allowed() {
        let e = "tpu".parse::<Device>().unwrap_err().to_string();
        assert!(e.contains("`tpu`") && e.contains("learner.device") && e.contains("cpu | cuda"), "{e}");
    }

    #[test]
    fn families_and_offline_variants() {
        assert_eq!(Algo::Td3BcTcl.arch(), Arch::Tcl);
        assert_eq!(Algo::Td3Lstm.arch(), Arch::Lstm);
        assert!(Algo::Td3Bc.behaviour_cloning() && !Algo::Td3.behaviour_cloning());
        assert_eq!((Algo::Sac.arch(), Algo::SacBcLstm.arch()), (Arch::Fc, Arch::Lstm));
        assert!(Algo::SacBc.behaviour_cloning() && Algo::SacBc.stochastic() && !Algo::Td3Lstm.stochastic());
        assert!(Algo::PpoLstm.on_policy() && Algo::PpoLstm.stochastic() && !Algo::Sac.on_policy());
        assert_eq!((Algo::Ppo.arch(), Algo::PpoLstm.arch(), Algo::Ppo.family()), (Arch::Fc, Arch::Lstm, Family::Ppo));
    }
}
