//! The hardware plug-in boundary end to end: `ExecEnv` driving the
//! reference driver `actor/py/robot_driver.py` (standard-library Python,
//! run with the project venv's interpreter when it is set up, else the
//! system `python3`) over the length-prefixed JSON protocol.
//!
//! Properties: the driver's episode equals the native `pendulum-p` env's
//! step for step; actions are clamped before they are sent and bad ones
//! never are; a hung step truncates the episode and sends `safe_stop`; a
//! crash truncates and the next reset restarts the driver, and a driver
//! that keeps crashing is given up with its command and stderr; malformed
//! replies and version mismatches give errors that name the field or both
//! versions; a safe-stop from another thread ends the episode; closing a
//! driver that ignores `close` and SIGTERM still stops it.

use std::path::PathBuf;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use actor::env::EnvError;
use actor::exec::json::Json;
use actor::exec::{ExecEnv, ExecOptions, WatchState, Watchdog, PROTOCOL_VERSION};
use actor::rng::Rng;
use actor::{make_env, Env, EnvOptions};
use proto::spec::{Slot, SpecError};

fn python() -> String {
    match actor::python::venv_python() {
        Some(p) => p.display().to_string(),
        None => "python3".into(),
    }
}

fn argv(args: &[&str]) -> Vec<String> {
    let mut v = vec![python(), "-B".into(), actor::python::script("robot_driver.py").display().to_string()];
    v.extend(args.iter().map(|s| s.to_string()));
    v
}

/// Options for tests: generous step timeout (the machine may be busy),
/// fast restarts.
fn fast() -> ExecOptions {
    ExecOptions {
        step_timeout: Some(Duration::from_secs(10)),
        restart_backoff: Duration::from_millis(10),
        close_grace: Duration::from_secs(2),
        ..Default::default()
    }
}

fn spawn(args: &[&str], opts: ExecOptions) -> ExecEnv {
    ExecEnv::spawn_argv(argv(args), opts).unwrap_or_else(|e| panic!("driver starts: {e}"))
}

fn temp_log(tag: &str) -> PathBuf {
    static N: AtomicU64 = AtomicU64::new(0);
    let p = std::env::temp_dir().join(format!("tcl-exec-{tag}-{}-{}.jsonl", std::process::id(), N.fetch_add(1, Ordering::Relaxed)));
    let _ = std::fs::remove_file(&p);
    p
}

/// The messages the driver logged, as (type, whole message).
fn logged(path: &PathBuf) -> Vec<(String, Json)> {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .map(|l| {
            let v = Json::parse(l).unwrap();
            let Some(Json::Str(t)) = v.get("type") else { panic!("{l}") };
            (t.clone(), v)
        })
        .collect()
}

fn types(path: &PathBuf) -> Vec<String> {
    logged(path).into_iter().map(|(t, _)| t).collect()
}

fn num(v: &Json) -> f64 {
    match v {
        Json::Num(t) => t.parse().unwrap(),
        other => panic!("{other:?}"),
    }
}

fn native() -> Box<dyn Env> {
    make_env("pendulum-p", &EnvOptions::default()).unwrap()
}

#[test]
fn episode_matches_native_pendulum_p_step_for_step() {
    // Through make_env, quoting the script path.
    let [py, b, script] = &argv(&[])[..] else { unreachable!() };
    let task = format!("exec:{py} {b} '{script}' --task pendulum-p");
    let opts = EnvOptions { step_timeout: Some(Duration::from_secs(10)), ..Default::default() };
    let mut exec = make_env(&task, &opts).unwrap();
    let mut sim = native();
    assert_eq!(exec.spec(), sim.spec(), "the hello carries the full spec");
    let mut rng = Rng::seed_from(7);
    for (theta, theta_dot) in [(std::f64::consts::PI, 0.0), (1.0, -7.5), (-20.0, 8.0), (0.3, 0.2)] {
        let a = exec.reset_to(0, &[theta, theta_dot]).unwrap();
        let b = sim.reset_to(0, &[theta, theta_dot]).unwrap();
        assert_eq!(a, b);
        assert_eq!(exec.initial_state(), sim.initial_state());
        for t in 0.. {
            // In and out of bounds (clipped on both sides).
            let u = rng.uniform(-3.0, 3.0) as f32;
            let (x, y) = (exec.step(&[u]).unwrap(), sim.step(&[u]).unwrap());
            assert_eq!(x, y, "theta0 {theta}: step {t} with action {u}");
            if y.done() {
                assert_eq!(t + 1, 200, "both truncate at the limit");
                break;
            }
        }
    }
}

#[test]
fn default_step_timeout_is_ten_control_periods() {
    let env = spawn(&[], ExecOptions::default());
    assert_eq!(env.step_timeout(), Duration::from_millis(500), "10 x 0.05 s");
    assert_eq!(env.driver_name(), Some("robot_driver.py (simulated pendulum)"));
}

#[test]
fn actions_are_clamped_before_sending_and_bad_ones_never_sent() {
    let log = temp_log("clamp");
    let mut env = spawn(&["--log", log.to_str().unwrap()], fast());
    env.reset_to(0, &[0.5, 0.0]).unwrap();
    for a in [5.0f32, -1e6, 0.5] {
        env.step(&[a]).unwrap();
    }
    match env.step(&[f32::NAN]) {
        Err(EnvError::InvalidAction { source: SpecError::NotFinite { what: Slot::Action, index: 0, .. }, .. }) => {}
        other => panic!("{other:?}"),
    }
    match env.step(&[0.0, 1.0]) {
        Err(EnvError::InvalidAction { source: SpecError::Length { expected: 1, got: 2, .. }, .. }) => {}
        other => panic!("{other:?}"),
    }
    env.step(&[-0.25]).unwrap();
    drop(env);
    let sent: Vec<f64> = logged(&log).iter().filter(|(t, _)| t == "step").map(|(_, m)| {
        let Some(Json::Arr(a)) = m.get("action") else { panic!() };
        num(&a[0])
    }).collect();
    assert_eq!(sent, [2.0, -2.0, 0.5, -0.25], "clamped to [-2, 2]; the NaN and the 2-vector were not sent");
    assert_eq!(types(&log).last().map(String::as_str), Some("close"), "drop closes the driver");
    std::fs::remove_file(&log).ok();
}

#[test]
fn step_timeout_truncates_sends_safe_stop_and_drops_the_late_reply() {
    let log = temp_log("hang");
    // Long enough that the three normal steps never hit it on a loaded machine.
    let opts = ExecOptions { step_timeout: Some(Duration::from_millis(2000)), ..fast() };
    let mut env = spawn(&["--hang-after", "3", "--late-reply", "--log", log.to_str().unwrap()], opts);
    env.reset_to(0, &[1.0, 0.0]).unwrap();
    let mut last = None;
    for _ in 0..3 {
        let s = env.step(&[0.1]).unwrap();
        assert!(!s.done());
        last = Some(s);
    }
    let t = Instant::now();
    let s = env.step(&[0.1]).unwrap();
    let waited = t.elapsed();
    assert!(waited >= Duration::from_millis(2000) && waited < Duration::from_secs(10), "{waited:?}");
    let last = last.unwrap();
    assert!(s.truncated && !s.terminated);
    assert_eq!((s.obs, s.reward, s.info), (last.obs, 0.0, last.info), "the last observation, no reward");
    assert!(matches!(env.step(&[0.1]), Err(EnvError::NeedsReset { .. })), "the episode is over");
    let st = env.stats();
    assert_eq!((st.step_timeouts, st.safe_stops, st.failures, st.cut_steps, st.steps), (1, 1, 0, 1, 3));
    assert!(env.last_failure().unwrap().contains("step 4: no reply within 2000 ms"), "{:?}", env.last_failure());
    // The driver is still up; the next reset drops its late step reply.
    let pid = env.pid();
    env.reset_to(0, &[1.0, 0.0]).unwrap();
    assert_eq!(env.pid(), pid, "no restart after a timeout");
    assert_eq!(env.stats().stale_replies, 1);
    assert!(!env.step(&[0.1]).unwrap().done());
    assert_eq!(types(&log), ["_start", "reset", "step", "step", "step", "step", "safe_stop", "reset", "step"]);
    let (_, stop) = &logged(&log)[6];
    assert_eq!(stop.get("reason"), Some(&Json::Str("step 4: no reply within 2000 ms".into())));
    std::fs::remove_file(&log).ok();
}

#[test]
fn crash_ends_the_episode_and_the_next_reset_restarts_the_driver() {
    let log = temp_log("crash");
    let mut env = spawn(&["--crash-after", "5", "--log", log.to_str().unwrap()], fast());
    let mut sim = native();
    let pid = env.pid().unwrap();
    for episode in 0..2 {
        env.reset_to(0, &[2.0, 1.0]).unwrap();
        sim.reset_to(0, &[2.0, 1.0]).unwrap();
        let mut last = None;
        for _ in 0..5 {
            let (x, y) = (env.step(&[0.7]).unwrap(), sim.step(&[0.7]).unwrap());
            assert_eq!(x, y, "episode {episode}");
            last = Some(x);
        }
        let s = env.step(&[0.7]).unwrap();
        assert!(s.truncated, "the crash ends the episode");
        assert_eq!(s.obs, last.unwrap().obs);
        assert_eq!(env.pid(), None, "the driver is gone until the next reset");
        let f = env.last_failure().unwrap();
        assert!(f.contains("step 6") && f.contains("exit status: 3"), "{f}");
        assert!(env.stderr_tail().iter().any(|l| l.contains("simulated crash at step 6")), "{:?}", env.stderr_tail());
    }
    env.reset(1).unwrap();
    assert_ne!(env.pid(), Some(pid), "a new process");
    let st = env.stats();
    assert_eq!((st.starts, st.restarts, st.failures), (3, 2, 2));
    assert_eq!(types(&log).iter().filter(|t| *t == "_start").count(), 3);
    std::fs::remove_file(&log).ok();
}

#[test]
fn a_driver_that_keeps_crashing_is_given_up_with_its_command_and_stderr() {
    let opts = ExecOptions { max_restarts: 2, ..fast() };
    let mut env = spawn(&["--crash-after", "0"], opts);
    let mut err = None;
    for _ in 0..10 {
        match env.reset(0) {
            Ok(_) => assert!(env.step(&[0.0]).unwrap().truncated),
            Err(e) => {
                err = Some(e);
                break;
            }
        }
    }
    let e = err.expect("gives up").to_string();
    assert!(e.contains("robot_driver.py --crash-after 0"), "names the command: {e}");
    assert!(e.contains("failed 3 times in a row") && e.contains("max_restarts = 2"), "{e}");
    assert!(e.contains("simulated crash at step 1"), "quotes the driver's stderr: {e}");
    assert_eq!(env.stats().restarts, 2);
    assert_eq!(env.reset(0).unwrap_err().to_string(), e, "and stays given up");
}

#[test]
fn malformed_replies_end_the_episode_with_an_error_naming_the_field() {
    let cases = [
        ("reward", "step 3: step reply: field \"reward\": expected a number, got \"abc\""),
        ("obs-length", "step 3: step reply: field \"obs\": expected 2 numbers (the spec's obs_dim), got 1"),
        ("not-json", "step 3: step reply: invalid JSON at byte 0"),
        ("stdout-text", "step 3: step reply: frame length"),
    ];
    for (kind, want) in cases {
        let mut env = spawn(&["--garbage-after", "2", "--garbage", kind], fast());
        env.reset(0).unwrap();
        env.step(&[0.0]).unwrap();
        env.step(&[0.0]).unwrap();
        let s = env.step(&[0.0]).unwrap();
        assert!(s.truncated, "{kind}");
        let f = env.last_failure().unwrap();
        assert!(f.starts_with(want), "{kind}: {f}");
        assert_eq!(env.pid(), None, "a driver out of protocol is stopped");
        env.reset(0).unwrap();
        assert_eq!(env.stats().restarts, 1);
    }
    // Persistent garbage surfaces as the reset's error once restarts run out.
    let mut env = spawn(&["--garbage-after", "0"], ExecOptions { max_restarts: 1, ..fast() });
    env.reset(0).unwrap();
    assert!(env.step(&[0.0]).unwrap().truncated);
    env.reset(0).unwrap();
    assert!(env.step(&[0.0]).unwrap().truncated);
    let e = env.reset(0).unwrap_err().to_string();
    assert!(e.contains("step reply: field \"reward\": expected a number, got \"abc\""), "{e}");
}

#[test]
fn a_version_mismatch_names_both_versions() {
    for (args, theirs) in [(&["--bad-version"][..], 2), (&["--bad-version", "7"][..], 7)] {
        let e = ExecEnv::spawn_argv(argv(args), fast()).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, EnvError::Backend { .. }), "{e:?}");
        assert!(
            msg.contains(&format!("speaks protocol version {theirs}, this actor speaks version {PROTOCOL_VERSION}")),
            "{msg}"
        );
    }
}

#[test]
fn a_driver_error_ends_the_episode_and_keeps_the_driver() {
    let mut env = spawn(&["--error-after", "2"], fast());
    env.reset(0).unwrap();
    env.step(&[0.0]).unwrap();
    env.step(&[0.0]).unwrap();
    let pid = env.pid();
    let s = env.step(&[0.0]).unwrap();
    assert!(s.truncated);
    assert!(env.last_failure().unwrap().contains("simulated joint limit: motors stopped"));
    assert_eq!((env.pid(), env.stats().driver_errors, env.stats().safe_stops), (pid, 1, 1));
    env.reset(0).unwrap();
    assert!(!env.step(&[0.0]).unwrap().done());
    assert_eq!(env.stats().restarts, 0);
}

#[test]
fn a_safe_stop_from_the_watchdog_ends_the_episode_at_the_next_step() {
    let log = temp_log("stop");
    let mut env = spawn(&["--log", log.to_str().unwrap()], fast());
    let handle = env.handle();
    let mut dog = Watchdog::new(Duration::from_millis(50));
    env.reset(3).unwrap();
    assert!(!env.step(&[0.0]).unwrap().done());
    std::thread::sleep(Duration::from_millis(80)); // no snapshot arrived
    assert_eq!(dog.poll(), WatchState::JustExpired);
    let h = handle.clone();
    std::thread::spawn(move || h.safe_stop("no fresh snapshot for 50 ms")).join().unwrap();
    assert_eq!(dog.poll(), WatchState::Expired, "reported once");
    let s = env.step(&[1.0]).unwrap();
    assert!(s.truncated, "the stopped episode ends");
    assert!(matches!(env.step(&[0.0]), Err(EnvError::NeedsReset { .. })));
    dog.feed();
    env.reset(4).unwrap();
    assert!(!env.step(&[0.0]).unwrap().done(), "the reset resumes");
    env.safe_stop("operator");
    assert!(env.step(&[0.0]).unwrap().truncated);
    let st = handle.stats();
    assert_eq!((st.safe_stops, st.cut_steps, st.steps), (2, 2, 2), "the handle sees the counters");
    drop(env);
    assert_eq!(types(&log), ["_start", "reset", "step", "safe_stop", "reset", "step", "safe_stop", "close"], "stopped steps are not sent");
    std::fs::remove_file(&log).ok();
}

#[test]
fn start_up_failures_say_what_went_wrong() {
    let e = ExecEnv::spawn("/nonexistent/robot-driver --port x", fast()).unwrap_err();
    assert!(matches!(e, EnvError::Unavailable { .. }) && e.to_string().contains("/nonexistent/robot-driver"), "{e}");
    let e = ExecEnv::spawn_argv(
        vec![python(), "-c".into(), "import sys; sys.stderr.write('no robot on /dev/ttyUSB0\\n'); sys.exit(4)".into()],
        fast(),
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("before its hello") && e.contains("exit status: 4") && e.contains("no robot on /dev/ttyUSB0"), "{e}");
    for (task, option) in [("exec:", "command"), ("exec:python3 'unterminated", "command")] {
        match make_env(task, &EnvOptions::default()) {
            Err(EnvError::BadOption { option: o, .. }) => assert_eq!(o, option),
            other => panic!("{task}: {:?}", other.err()),
        }
    }
    let o = EnvOptions { object: Some("pen".into()), ..Default::default() };
    assert!(matches!(make_env("exec:python3 x.py", &o), Err(EnvError::BadOption { option: "object", .. })));
}

#[test]
fn closing_escalates_to_sigkill_for_a_driver_that_ignores_close() {
    let opts = ExecOptions { close_grace: Duration::from_millis(200), ..fast() };
    let env = spawn(&["--ignore-close"], opts);
    let pid = env.pid().unwrap() as i32;
    let t = Instant::now();
    let status = env.close().unwrap();
    assert!(t.elapsed() < Duration::from_secs(3));
    use std::os::unix::process::ExitStatusExt;
    assert_eq!(status.signal(), Some(libc::SIGKILL), "{status:?}");
    // SAFETY: signal 0 only checks whether the process exists.
    assert_eq!(unsafe { libc::kill(pid, 0) }, -1, "the driver is gone");
}
