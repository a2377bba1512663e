//! `tcl env driver --task T`: a simulated robot behind the hardware plug-in
//! boundary. It speaks the exec protocol (`PLUGIN.md`, version 1) on stdin
//! and stdout as a real robot's driver does, with a registered task as the
//! robot, so a run can treat a simulated hand exactly as hardware (exec
//! actors: driver cuts, safe stops, the watchdog), and its buffer is the
//! kind of robot log the paper's offline runs learned from.
//!
//! `--error-every N` answers every N-th step with an `error` message
//! instead of stepping (a driver fault: the actor cuts the episode there and
//! sends `safe_stop`); a step the simulation could not take (it diverged)
//! is answered the same way. On exit it prints to stderr how many steps it
//! completed, how many it refused and how many safe stops it heard.

use std::io::{Read, Write};

use anyhow::{bail, Context, Result};
use clap::Args;
use serde_json::{json, Value};

use actor::{EnvOptions, Info};
use proto::spec::{EnvSpec, ObsField};

#[derive(Debug, Args)]
pub struct DriverArgs {
    /// The task the simulated robot runs (see `tcl env list`).
    #[arg(long)]
    pub task: String,
    /// Object for the tasks that take one: give the run's `env.object` (the
    /// actor checks the driver's layout, which is the same for every object).
    #[arg(long)]
    pub object: Option<String>,
    /// Answer every N-th step with an `error` (a driver fault); 0 = never.
    #[arg(long, default_value_t = 0)]
    pub error_every: u64,
}

/// A field as the protocol writes it: infinite bounds are `null`.
fn field(f: &ObsField) -> Value {
    let bound = |b: f32| if b.is_finite() { json!(b) } else { Value::Null };
    json!({"name": f.name, "size": f.size, "low": bound(f.low), "high": bound(f.high)})
}

/// The hello's `spec` object.
pub fn spec_json(s: &EnvSpec) -> Value {
    json!({
        "name": s.name,
        "obs": s.obs.iter().map(field).collect::<Vec<_>>(),
        "action_dim": s.action_dim,
        "action_low": s.action_low,
        "action_high": s.action_high,
        "max_episode_steps": s.max_episode_steps,
        "control_period_s": s.control_period_s,
        "info": s.info,
        "privileged": s.privileged.iter().map(field).collect::<Vec<_>>(),
        "init_state": s.init_state.iter().map(field).collect::<Vec<_>>(),
    })
}

fn info_json(i: &Info) -> Value {
    json!({"scalars": i.scalars, "privileged": i.privileged})
}

/// One frame as JSON, or `None` at the end of input (the framing is the
/// actor's own, `actor::exec::protocol`).
fn read_frame(input: &mut impl Read) -> Result<Option<Value>> {
    match actor::exec::protocol::read_frame(input)? {
        None => Ok(None),
        Some(body) => Ok(Some(serde_json::from_str(&body).context("a frame that is not JSON")?)),
    }
}

fn write_frame(out: &mut impl Write, v: &Value) -> Result<()> {
    actor::exec::protocol::write_frame(out, &serde_json::to_string(v)?)?;
    out.flush()?;
    Ok(())
}

fn numbers(v: &Value, key: &str) -> Result<Vec<f64>> {
    let a = v.get(key).and_then(Value::as_array).with_context(|| format!("field \"{key}\": expected an array"))?;
    a.iter().map(|x| x.as_f64().with_context(|| format!("field \"{key}\": expected numbers"))).collect()
}

/// What the driver did over its life.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Tally {
    pub steps: u64,
    pub faults: u64,
    pub safe_stops: u64,
}

/// Serves the protocol on `input` / `out` until `close` or the end of input.
pub fn serve(args: &DriverArgs, input: &mut impl Read, out: &mut impl Write) -> Result<Tally> {
    let opts = EnvOptions { object: args.object.clone(), ..Default::default() };
    let mut env = actor::make_env(&args.task, &opts)?;
    write_frame(out, &json!({"type": "hello", "protocol": 1, "spec": spec_json(env.spec()), "driver": format!("tcl env driver --task {}", args.task)}))?;
    let mut tally = Tally::default();
    let mut asked = 0u64;
    while let Some(msg) = read_frame(input)? {
        let id = msg.get("id").cloned().unwrap_or(Value::Null);
        match msg.get("type").and_then(Value::as_str) {
            Some("reset") => {
                let seed = msg.get("seed").and_then(Value::as_u64).unwrap_or(0);
                let r = match msg.get("state") {
                    Some(Value::Array(_)) => env.reset_to(seed, &numbers(&msg, "state")?),
                    _ => env.reset(seed),
                };
                match r {
                    Ok(r) => {
                        let state = env.initial_state().unwrap_or_default();
                        write_frame(out, &json!({"type": "reset", "id": id, "obs": r.obs, "info": info_json(&r.info), "state": state}))?
                    }
                    Err(e) => write_frame(out, &json!({"type": "error", "id": id, "message": e.to_string()}))?,
                }
            }
            Some("step") => {
                asked += 1;
                if args.error_every > 0 && asked.is_multiple_of(args.error_every) {
                    tally.faults += 1;
                    write_frame(out, &json!({"type": "error", "id": id, "message": format!("simulated fault on step {asked}")}))?;
                    continue;
                }
                let action: Vec<f32> = numbers(&msg, "action")?.into_iter().map(|a| a as f32).collect();
                match env.step(&action) {
                    // A step that did not happen (a diverged simulation): the
                    // protocol's way to say so is an error, which cuts the episode.
                    Ok(s) if s.cut => {
                        tally.faults += 1;
                        write_frame(out, &json!({"type": "error", "id": id, "message": format!("step {asked} did not happen (the simulation diverged)")}))?
                    }
                    Ok(s) => {
                        tally.steps += 1;
                        write_frame(
                            out,
                            &json!({"type": "step", "id": id, "obs": s.obs, "reward": s.reward, "terminated": s.terminated, "truncated": s.truncated, "info": info_json(&s.info)}),
                        )?
                    }
                    Err(e) => write_frame(out, &json!({"type": "error", "id": id, "message": e.to_string()}))?,
                }
            }
            Some("safe_stop") => tally.safe_stops += 1,
            Some("close") => break,
            other => bail!("unknown message type {other:?}"),
        }
    }
    Ok(tally)
}

impl DriverArgs {
    pub fn run(&self) -> Result<()> {
        let (stdin, stdout) = (std::io::stdin(), std::io::stdout());
        let tally = serve(self, &mut stdin.lock(), &mut stdout.lock())?;
        eprintln!("tcl env driver: {} steps, {} faults, {} safe stops", tally.steps, tally.faults, tally.safe_stops);
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn frames(msgs: &[Value]) -> Vec<u8> {
        let mut out = Vec::new();
        for m in msgs {
            write_frame(&mut out, m).unwrap();
        }
        out
    }

    fn replies(bytes: &[u8]) -> Vec<Value> {
        let mut r = bytes;
        std::iter::from_fn(|| read_frame(&mut r).unwrap()).collect()
    }

    #[test]
    fn it_says_hello_then_answers_resets_steps_and_faults() {
        let args = DriverArgs { task: "hook-pull-tab-touch".into(), object: None, error_every: 2 };
        let input = frames(&[
            json!({"type": "reset", "id": 1, "seed": 3}),
            json!({"type": "step", "id": 2, "action": [0.0, 0.5, -1.0]}),
            json!({"type": "step", "id": 3, "action": [0.0, 0.5, -1.0]}),
            json!({"type": "safe_stop", "reason": "test"}),
            json!({"type": "close"}),
        ]);
        let mut out = Vec::new();
        let tally = serve(&args, &mut input.as_slice(), &mut out).unwrap();
        assert_eq!(tally, Tally { steps: 1, faults: 1, safe_stops: 1 });
        let r = replies(&out);
        assert_eq!(r[0]["type"], "hello");
        assert_eq!(r[0]["spec"]["action_dim"], 3);
        assert!(r[0]["spec"]["obs"][0]["low"].is_null(), "an infinite bound is null");
        assert_eq!((r[1]["type"].as_str(), r[1]["id"].as_u64()), (Some("reset"), Some(1)));
        assert_eq!(r[1]["obs"].as_array().unwrap().len(), 12);
        assert_eq!(r[1]["state"].as_array().unwrap().len(), 11, "the initial state it started from");
        assert_eq!((r[2]["type"].as_str(), r[2]["id"].as_u64()), (Some("step"), Some(2)));
        assert_eq!((r[3]["type"].as_str(), r[3]["id"].as_u64()), (Some("error"), Some(3)));
        assert_eq!(r.len(), 4);
        // A reset to the state it reported replays the same first observation.
        let state = r[1]["state"].clone();
        let again = frames(&[json!({"type": "reset", "id": 9, "seed": 3, "state": state}), json!({"type": "close"})]);
        let mut out = Vec::new();
        serve(&args, &mut again.as_slice(), &mut out).unwrap();
        assert_eq!(replies(&out)[1]["obs"], r[1]["obs"]);
    }

    #[test]
    fn bad_messages_are_errors_that_name_the_field() {
        let args = DriverArgs { task: "hook-pull-tab-touch".into(), object: None, error_every: 0 };
        let run = |msgs: &[Value]| serve(&args, &mut frames(msgs).as_slice(), &mut Vec::new());
        let e = run(&[json!({"type": "reset", "id": 1}), json!({"type": "step", "id": 2, "action": "x"})]).unwrap_err();
        assert!(format!("{e:#}").contains("\"action\""), "{e:#}");
        let e = run(&[json!({"type": "dance"})]).unwrap_err();
        assert!(format!("{e:#}").contains("dance"), "{e:#}");
        // A wrong-length action is the env's typed error, sent back as an `error` reply.
        let mut out = Vec::new();
        serve(&args, &mut frames(&[json!({"type": "reset", "id": 1}), json!({"type": "step", "id": 2, "action": [1.0]})]).as_slice(), &mut out).unwrap();
        let r = replies(&out);
        assert_eq!(r[2]["type"], "error");
        assert!(r[2]["message"].as_str().unwrap().contains("action"), "{}", r[2]);
        let unknown = DriverArgs { task: "no-such-task".into(), object: None, error_every: 0 };
        assert!(serve(&unknown, &mut [].as_slice(), &mut Vec::new()).is_err());
    }
}
