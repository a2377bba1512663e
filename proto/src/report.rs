//! Report lines: what actors and the learner tell the launcher on stdout,
//! one line per event. A line is `<kind> v=<VERSION> key=value ...`;
//! [`Report`]'s `Display` writes it and `FromStr` reads it back, so a key
//! renamed on one side is a parse error on the other, never a silent 0 or
//! NaN. Floats are written with enough digits to round-trip as the
//! launcher needs them (returns to 4 decimals, losses to 6 significant).

use std::collections::HashMap;
use std::fmt;
use std::str::FromStr;

/// Version of the line format; bumped when a kind's keys change.
pub const VERSION: u32 = 3;

/// One report line.
#[derive(Debug, Clone, PartialEq)]
pub enum Report {
    /// Actor: an episode of env `env` ended; `steps` are the actor's env steps so far.
    Episode { env: usize, ret: f64, length: u64, steps: u64, version: u64 },
    /// Actor: an evaluation of `episodes` deterministic episodes.
    Eval { steps: u64, version: u64, mean: f64, std: f64, success: f64, episodes: usize },
    /// Actor: adopted snapshot `version` at env step `steps`.
    Adopted { version: u64, steps: u64 },
    /// Actor: the watchdog expired (no fresh snapshot); drivers were told to stop and acting waits.
    Paused { steps: u64 },
    /// Actor: finished with `steps` env steps (the launcher counts them).
    Done { steps: u64 },
    /// Learner: progress and the last update's losses.
    Update(UpdateReport),
    /// Replay: its store and rate limiter.
    Replay(ReplayReport),
}

/// The replay's progress line.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ReplayReport {
    /// Transitions stored now.
    pub size: u64,
    /// Transitions inserted, all told.
    pub inserted: u64,
    /// Frames or transitions rejected by validation.
    pub rejected: u64,
    /// Batches sent to the learner.
    pub batches: u64,
    /// Seconds inserts waited on the rate limiter, all told.
    pub insert_wait_s: f64,
    /// Seconds sampling waited on the rate limiter or the minimum size, all told.
    pub sample_wait_s: f64,
}

/// The learner's progress line: counts, rate, the last update's losses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UpdateReport {
    pub updates: u64,
    pub version: u64,
    pub updates_per_s: f64,
    /// Critic loss (1).
    pub critic: f64,
    /// Actor loss (3).
    pub actor: f64,
    /// InfoNCE (5).
    pub info_nce: f64,
    /// InfoNCE top-1 accuracy.
    pub nce_acc: f64,
    /// Regulariser (6).
    pub reg: f64,
    /// Mean Q1 on the batch's actions.
    pub q: f64,
    /// Mean Q2 on the batch's actions.
    pub q2: f64,
    /// Mean critic target y of (2).
    pub target: f64,
    /// L_TCL of (7).
    pub tcl: f64,
    /// TD3+BC's lambda (NaN for online algorithms).
    pub bc_lambda: f64,
    /// SAC's temperature alpha (NaN for TD3).
    pub temperature: f64,
    /// The policy's entropy estimate (SAC, PPO; NaN otherwise).
    pub entropy: f64,
    /// PPO's approximate KL from the behaviour policy (NaN otherwise).
    pub approx_kl: f64,
    /// PPO's fraction of clipped ratios (NaN otherwise).
    pub clip_fraction: f64,
    /// Gradient norms of the encoders, critics and actor (NaN where not updated).
    pub grad_encoder: f64,
    pub grad_critic: f64,
    pub grad_actor: f64,
}

/// Why a line is not a report.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReportError {
    #[error("report line {line:?}: unknown kind `{kind}`")]
    Kind { line: String, kind: String },
    #[error("report line {line:?}: format version {got}, this build reads v={VERSION}")]
    Version { line: String, got: String },
    #[error("report line {line:?}: missing key `{key}`")]
    Missing { line: String, key: &'static str },
    #[error("report line {line:?}: `{key}={value}` is not a valid {ty}")]
    Value { line: String, key: &'static str, value: String, ty: &'static str },
}

impl Report {
    /// The line's first word.
    pub fn kind(&self) -> &'static str {
        match self {
            Report::Episode { .. } => "episode",
            Report::Eval { .. } => "eval",
            Report::Adopted { .. } => "adopted",
            Report::Paused { .. } => "paused",
            Report::Done { .. } => "done",
            Report::Update(_) => "update",
            Report::Replay(_) => "replay",
        }
    }
}

impl fmt::Display for Report {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} v={VERSION} ", self.kind())?;
        match self {
            Report::Episode { env, ret, length, steps, version } => {
                write!(f, "env={env} return={ret:.4} length={length} steps={steps} version={version}")
            }
            Report::Eval { steps, version, mean, std, success, episodes } => {
                write!(f, "steps={steps} version={version} mean={mean:.4} std={std:.4} success={success:.4} episodes={episodes}")
            }
            Report::Adopted { version, steps } => write!(f, "version={version} steps={steps}"),
            Report::Paused { steps } => write!(f, "steps={steps} reason=no-fresh-snapshot"),
            Report::Done { steps } => write!(f, "steps={steps}"),
            Report::Update(u) => write!(
                f,
                "updates={} version={} updates_per_s={:.2} critic={:.6e} actor={:.6e} info_nce={:.6e} nce_acc={:.4} reg={:.6e} q={:.6e} q2={:.6e} target={:.6e} tcl={:.6e} bc_lambda={:.6e} temperature={:.6e} entropy={:.6e} approx_kl={:.6e} clip_fraction={:.4} grad_encoder={:.6e} grad_critic={:.6e} grad_actor={:.6e}",
                u.updates, u.version, u.updates_per_s, u.critic, u.actor, u.info_nce, u.nce_acc, u.reg, u.q, u.q2, u.target, u.tcl, u.bc_lambda, u.temperature, u.entropy, u.approx_kl, u.clip_fraction, u.grad_encoder, u.grad_critic, u.grad_actor
            ),
            Report::Replay(r) => write!(
                f,
                "size={} inserted={} rejected={} batches={} insert_wait_s={:.3} sample_wait_s={:.3}",
                r.size, r.inserted, r.rejected, r.batches, r.insert_wait_s, r.sample_wait_s
            ),
        }
    }
}

/// The `key=value` words of one line, with typed lookups that name the key.
struct Fields<'a> {
    line: &'a str,
    kv: HashMap<&'a str, &'a str>,
}

impl<'a> Fields<'a> {
    fn get<T: FromStr>(&self, key: &'static str, ty: &'static str) -> Result<T, ReportError> {
        let v = self.kv.get(key).ok_or_else(|| ReportError::Missing { line: self.line.into(), key })?;
        v.parse().map_err(|_| ReportError::Value { line: self.line.into(), key, value: v.to_string(), ty })
    }
    fn u64(&self, key: &'static str) -> Result<u64, ReportError> {
        self.get(key, "count")
    }
    fn usize(&self, key: &'static str) -> Result<usize, ReportError> {
        self.get(key, "count")
    }
    /// A float; `NaN` and `inf` are accepted (a loss may be undefined).
    fn f64(&self, key: &'static str) -> Result<f64, ReportError> {
        self.get(key, "number")
    }
}

impl FromStr for Report {
    type Err = ReportError;

    fn from_str(line: &str) -> Result<Report, ReportError> {
        let line = line.trim();
        let mut words = line.split_whitespace();
        let kind = words.next().unwrap_or("");
        let kv: HashMap<&str, &str> = words.filter_map(|w| w.split_once('=')).collect();
        let f = Fields { line, kv };
        let known = ["episode", "eval", "adopted", "paused", "done", "update", "replay"];
        if !known.contains(&kind) {
            return Err(ReportError::Kind { line: line.into(), kind: kind.into() });
        }
        match f.kv.get("v") {
            Some(v) if *v == VERSION.to_string() => {}
            got => return Err(ReportError::Version { line: line.into(), got: got.unwrap_or(&"(none)").to_string() }),
        }
        Ok(match kind {
            "episode" => Report::Episode { env: f.usize("env")?, ret: f.f64("return")?, length: f.u64("length")?, steps: f.u64("steps")?, version: f.u64("version")? },
            "eval" => Report::Eval {
                steps: f.u64("steps")?,
                version: f.u64("version")?,
                mean: f.f64("mean")?,
                std: f.f64("std")?,
                success: f.f64("success")?,
                episodes: f.usize("episodes")?,
            },
            "adopted" => Report::Adopted { version: f.u64("version")?, steps: f.u64("steps")? },
            "paused" => Report::Paused { steps: f.u64("steps")? },
            "done" => Report::Done { steps: f.u64("steps")? },
            "replay" => Report::Replay(ReplayReport {
                size: f.u64("size")?,
                inserted: f.u64("inserted")?,
                rejected: f.u64("rejected")?,
                batches: f.u64("batches")?,
                insert_wait_s: f.f64("insert_wait_s")?,
                sample_wait_s: f.f64("sample_wait_s")?,
            }),
            _ => Report::Update(UpdateReport {
                updates: f.u64("updates")?,
                version: f.u64("version")?,
                updates_per_s: f.f64("updates_per_s")?,
                critic: f.f64("critic")?,
                actor: f.f64("actor")?,
                info_nce: f.f64("info_nce")?,
                nce_acc: f.f64("nce_acc")?,
                reg: f.f64("reg")?,
                q: f.f64("q")?,
                q2: f.f64("q2")?,
                target: f.f64("target")?,
                tcl: f.f64("tcl")?,
                bc_lambda: f.f64("bc_lambda")?,
                temperature: f.f64("temperature")?,
                entropy: f.f64("entropy")?,
                approx_kl: f.f64("approx_kl")?,
                clip_fraction: f.f64("clip_fraction")?,
                grad_encoder: f.f64("grad_encoder")?,
                grad_critic: f.f64("grad_critic")?,
                grad_actor: f.f64("grad_actor")?,
            }),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn every_kind() -> Vec<Report> {
        vec![
            Report::Episode { env: 3, ret: -123.4567, length: 200, steps: 4000, version: 17 },
            Report::Eval { steps: 5000, version: 20, mean: -150.25, std: 12.5, success: 0.4, episodes: 5 },
            Report::Adopted { version: 9, steps: 1200 },
            Report::Paused { steps: 77 },
            Report::Done { steps: 7500 },
            Report::Update(UpdateReport {
                updates: 1234,
                version: 25,
                updates_per_s: 41.5,
                critic: 0.012345,
                actor: -3.25,
                info_nce: 2.0794,
                nce_acc: 0.125,
                reg: 1.5e-6,
                q: -12.75,
                q2: -12.5,
                target: -12.625,
                tcl: 2.0794,
                bc_lambda: f64::NAN,
                temperature: 0.25,
                entropy: -1.5,
                approx_kl: 0.0125,
                clip_fraction: 0.25,
                grad_encoder: 0.5,
                grad_critic: 1.25,
                grad_actor: f64::NAN,
            }),
            Report::Replay(ReplayReport { size: 4096, inserted: 5000, rejected: 2, batches: 77, insert_wait_s: 1.25, sample_wait_s: 0.5 }),
        ]
    }

    #[test]
    fn every_kind_round_trips() {
        for r in every_kind() {
            let line = r.to_string();
            assert!(line.starts_with(&format!("{} v={VERSION} ", r.kind())), "{line}");
            // NaN != NaN: compare the lines the two write.
            assert_eq!(line.parse::<Report>().unwrap().to_string(), line);
        }
        let r = Report::Adopted { version: 9, steps: 1200 };
        assert_eq!(r.to_string().parse::<Report>().unwrap(), r);
    }

    #[test]
    fn undefined_losses_survive_as_nan() {
        let nan = f64::NAN;
        let u = UpdateReport { updates: 1, version: 1, updates_per_s: 0.0, critic: 1.0, actor: nan, info_nce: nan, nce_acc: nan, reg: nan, q: 0.0, q2: 0.0, target: 0.0, tcl: nan, bc_lambda: nan, temperature: nan, entropy: nan, approx_kl: nan, clip_fraction: nan, grad_encoder: nan, grad_critic: 1.0, grad_actor: nan };
        let Report::Update(back) = Report::Update(u).to_string().parse().unwrap() else { panic!() };
        assert!(back.actor.is_nan() && back.info_nce.is_nan() && back.critic == 1.0);
    }

    #[test]
    fn a_renamed_key_is_an_error_naming_it() {
        let line = Report::Adopted { version: 3, steps: 4 }.to_string().replace("version=", "ver=");
        let e = line.parse::<Report>().unwrap_err();
        assert!(matches!(e, ReportError::Missing { key: "version", .. }), "{e}");
        assert!(e.to_string().contains("`version`"), "{e}");
    }

    #[test]
    fn bad_values_versions_and_kinds_are_errors() {
        let e = "done v=3 steps=lots".parse::<Report>().unwrap_err();
        assert!(matches!(e, ReportError::Value { key: "steps", .. }), "{e}");
        let e = "done v=2 steps=3".parse::<Report>().unwrap_err();
        assert!(matches!(e, ReportError::Version { .. }), "{e}");
        let e = "done steps=3".parse::<Report>().unwrap_err();
        assert!(matches!(e, ReportError::Version { .. }), "{e}");
        let e = "learner: restored at 5 updates".parse::<Report>().unwrap_err();
        assert!(matches!(e, ReportError::Kind { .. }), "{e}");
        assert!("".parse::<Report>().is_err());
    }
}
