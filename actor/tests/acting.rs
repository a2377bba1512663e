//! The acting loop over real shared memory, with a small deterministic
//! policy standing in for the networks.

use actor::acting::{self, ActingOptions, Evaluator, Policy};
use proto::report::Report;
use proto::transport::{ParamsError, Sizing, Transport};
use proto::wire::flags;
use std::sync::atomic::AtomicBool;
use std::time::Duration;

/// a = clip(w . obs + b + 0.5 * prev), with a per-env step counter as its
/// "recurrent state" (so resets are observable).
struct Linear {
    w: Vec<f32>,
    state: Vec<u64>,
    obs_dim: usize,
}

impl Policy for Linear {
    fn param_len(&self) -> usize {
        self.w.len()
    }
    fn layout_hash(&self) -> u64 {
        proto::wire::layout_hash([("w", &[self.w.len() as i64][..])])
    }
    fn load_flat(&mut self, p: &[f32]) {
        self.w.copy_from_slice(p);
    }
    fn reset(&mut self, e: usize) {
        self.state[e] = 0;
    }
    fn act(&mut self, obs: &[f32], prev: &[f32], out: &mut [f32]) {
        for e in 0..out.len() {
            let o = &obs[e * self.obs_dim..(e + 1) * self.obs_dim];
            let v: f32 = o.iter().zip(&self.w).map(|(a, b)| a * b).sum::<f32>() + self.w[self.obs_dim] + 0.5 * prev[e];
            out[e] = v.clamp(-2.0, 2.0);
            self.state[e] += 1;
        }
    }
}

// act gives the mode 0; act_sampled returns the noise it was handed.
struct Sampler;
impl Policy for Sampler {
    fn param_len(&self) -> usize {
        0
    }
    fn layout_hash(&self) -> u64 {
        0
    }
    fn load_flat(&mut self, _: &[f32]) {}
    fn reset(&mut self, _: usize) {}
    fn act(&mut self, _: &[f32], _: &[f32], out: &mut [f32]) {
        out.fill(0.0);
    }
    fn samples(&self) -> bool {
        true
    }
    fn act_sampled(&mut self, _: &[f32], _: &[f32], std_normal: &[f32], out: &mut [f32], _: &mut [f32]) {
        for (o, n) in out.iter_mut().zip(std_normal) {
            *o = n.clamp(-2.0, 2.0);
        }
    }
}

fn sizing() -> Sizing {
    Sizing { max_publishers: 4, max_param_subscribers: 4, max_nodes: 16, transition_buffer: 8192, stall_timeout: Duration::from_millis(200), resend_bytes: 16 << 20, resend_after: Duration::from_secs(1), first_remote: 4, link_window: u64::MAX }
}

#[test]
fn transitions_are_tagged_flagged_and_complete() {
    let run = format!("t-acting-{}", std::process::id());
    let t = Transport::open(&run, "actor-test", sizing()).unwrap();
    let rx = t.transition_receiver((2, 1)).unwrap();
    let mut policy = Linear { w: vec![0.0; 3], state: vec![0; 2], obs_dim: 2 };
    let publisher = t.params_publisher(3, policy.layout_hash()).unwrap();
    publisher.publish(7, 70, &[0.3, -0.2, 0.1]).unwrap();
    let tx = t.transition_sender(1, 3).unwrap();
    rx.publish_acks().unwrap(); // as the replay's loop does: the sender learns of it
    let mut params = t.params_subscriber(3, policy.layout_hash()).unwrap();
    publisher.maintain().unwrap(); // a late subscriber gets the history
    let mut envs: Vec<Box<dyn actor::Env>> = (0..2).map(|_| actor::make_env("pendulum-p", &Default::default()).unwrap()).collect();
    let opts = ActingOptions { actor: 1, seed: 3, start_steps: 100, expl_noise: 0.0, max_steps: 1000, eval_every: 0, eval_episodes: 1, episodes_per_snapshot: 0, state_dim: 0, stream: 0, steps_before: 0 };
    let mut events = Vec::new();
    let stop = AtomicBool::new(false);
    let acted = acting::run(&opts, &mut envs, None, None, &mut policy, &tx, &mut params, &stop, |e| events.push(e.clone())).unwrap();
    assert_eq!(acted.steps, 1000);
    // Nothing taken yet: no episode is reported before the replay has it.
    assert!(!events.iter().any(|e| matches!(e, Report::Episode { .. })));
    assert_eq!(acted.unreported.len(), 4);
    let mut frames = Vec::new();
    rx.drain(usize::MAX, |f| frames.push((*f.header, f.obs.to_vec(), f.action.to_vec())), |e| panic!("{e}")).unwrap();
    acting::finish(&tx, &stop, acted, |_| {}, |e| events.push(e.clone())).unwrap();
    // 1000 steps over 2 envs = 500 per env = 2.5 episodes of 200: 2 finals each.
    assert_eq!(frames.len(), 1000 + 4);
    assert!(events.contains(&Report::Adopted { version: 7, steps: 0 }));
    assert_eq!(events.iter().filter(|e| matches!(e, Report::Episode { .. })).count(), 4);
    for e in 0..2u32 {
        let mine: Vec<_> = frames.iter().filter(|f| f.0.env == e).collect();
        let mut expect_step = 0;
        let mut expect_ep = 0;
        for (h, obs, act) in &mine {
            assert_eq!(h.actor, 1);
            assert_eq!((h.episode, h.step), (expect_ep, expect_step), "env {e}");
            assert_eq!(h.policy_version, 7, "every action came from snapshot 7");
            assert_eq!(h.flags & flags::FIRST != 0, h.step == 0);
            assert_eq!(obs.len(), 2);
            if h.flags & flags::FINAL_OBS != 0 {
                assert_eq!(h.step, 200);
                expect_ep += 1;
                expect_step = 0;
            } else {
                assert!((-2.0..=2.0).contains(&act[0]));
                assert_eq!(h.flags & flags::TRUNCATED != 0, h.step == 199);
                expect_step += 1;
            }
        }
    }
    // After start_steps (100 steps = 50 rounds of 2 envs) actions are the
    // deterministic policy's: reproduce one from its obs and prev action.
    let late: Vec<_> = frames.iter().filter(|f| f.0.env == 0 && f.0.flags & flags::FINAL_OBS == 0 && f.0.episode == 1).collect();
    let (h, obs, act) = late[10];
    let prev = late[9].2[0];
    let want = (0.3 * obs[0] - 0.2 * obs[1] + 0.1 + 0.5 * prev).clamp(-2.0, 2.0);
    assert_eq!(h.step, 10);
    assert!((act[0] - want).abs() < 1e-6, "{} vs {want}", act[0]);
}

#[test]
fn snapshot_of_another_network_is_refused() {
    let run = format!("t-acting-bad-{}", std::process::id());
    let t = Transport::open(&run, "actor-test", sizing()).unwrap();
    let rx = t.transition_receiver((2, 1)).unwrap();
    let mut policy = Linear { w: vec![0.0; 3], state: vec![0; 1], obs_dim: 2 };
    let publisher = t.params_publisher(3, 12345).unwrap();
    publisher.publish(1, 1, &[0.0; 3]).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    rx.publish_acks().unwrap();
    let mut params = t.params_subscriber(3, policy.layout_hash()).unwrap();
    publisher.maintain().unwrap(); // a late subscriber gets the history
    let mut envs: Vec<Box<dyn actor::Env>> = vec![actor::make_env("pendulum-p", &Default::default()).unwrap()];
    let opts = ActingOptions { actor: 0, seed: 3, start_steps: 0, expl_noise: 0.1, max_steps: 10, eval_every: 0, eval_episodes: 1, episodes_per_snapshot: 0, state_dim: 0, stream: 0, steps_before: 0 };
    let err = acting::run(&opts, &mut envs, None, None, &mut policy, &tx, &mut params, &AtomicBool::new(false), |_| {}).unwrap_err();
    assert!(matches!(err, acting::ActingError::Params(ParamsError::LayoutMismatch { .. })), "{err}");
}

#[test]
fn evaluation_is_deterministic_and_leaves_training_state_alone() {
    let mut env = actor::make_env("pendulum-p", &Default::default()).unwrap();
    let mut p = Linear { w: vec![0.5, 0.1, 0.0], state: vec![0; 1], obs_dim: 2 };
    let a = acting::evaluate(&mut env, &mut p, 3, 42).unwrap();
    let b = acting::evaluate(&mut env, &mut p, 3, 42).unwrap();
    assert_eq!(a, b);
    assert_eq!(a.returns.len(), 3);
    assert_eq!(p.state[0], 0, "state reset after evaluation");
    assert_eq!((a.lengths.clone(), a.time_limit), (vec![200; 3], 3), "the pendulum only ends at its time limit");
    let _ = Evaluator { env: &mut env, policy: &mut p };
    // A lander with its engines off (actions 0) falls and crashes: the task ends it.
    let mut lander = actor::make_env("lunar-lander-p", &Default::default()).unwrap();
    let c = acting::evaluate(&mut lander, &mut Sampler, 2, 7).unwrap();
    assert!(c.time_limit == 0 && c.lengths.iter().all(|l| (20..1000).contains(l)), "{c:?}");
}

#[test]
fn an_evaluation_is_abandoned_at_the_first_step_after_a_stop() {
    // Sets the stop flag once it has acted `after` times.
    struct StopAfter<'a> {
        inner: Linear,
        acts: usize,
        after: usize,
        stop: &'a AtomicBool,
    }
    impl Policy for StopAfter<'_> {
        fn param_len(&self) -> usize {
            self.inner.param_len()
        }
        fn layout_hash(&self) -> u64 {
            self.inner.layout_hash()
        }
        fn load_flat(&mut self, p: &[f32]) {
            self.inner.load_flat(p)
        }
        fn reset(&mut self, e: usize) {
            self.inner.reset(e)
        }
        fn act(&mut self, obs: &[f32], prev: &[f32], out: &mut [f32]) {
            self.acts += 1;
            if self.acts == self.after {
                self.stop.store(true, std::sync::atomic::Ordering::Relaxed);
            }
            self.inner.act(obs, prev, out)
        }
    }
    let mut env = actor::make_env("pendulum-p", &Default::default()).unwrap();
    let stop = AtomicBool::new(false);
    let mut p = StopAfter { inner: Linear { w: vec![0.5, 0.1, 0.0], state: vec![0], obs_dim: 2 }, acts: 0, after: 250, stop: &stop };
    // 3 episodes of 200 steps; the flag rises during the second.
    assert_eq!(acting::evaluate_unless_stopped(&mut env, &mut p, 3, 42, &stop).unwrap(), None);
    assert_eq!(p.acts, 250, "no step after the stop");
    assert_eq!(p.inner.state[0], 0, "state reset after an abandoned evaluation");
    // Not stopped: the same result as `evaluate`.
    let never = AtomicBool::new(false);
    let mut q = StopAfter { inner: Linear { w: vec![0.5, 0.1, 0.0], state: vec![0], obs_dim: 2 }, acts: 0, after: 0, stop: &never };
    let full = acting::evaluate_unless_stopped(&mut env, &mut q, 3, 42, &never).unwrap().expect("not stopped");
    assert_eq!(full, acting::evaluate(&mut env, &mut q.inner, 3, 42).unwrap());
}

#[test]
fn probe_rollouts_pair_each_observation_with_its_own_privileged_state() {
    // The Linear policy's "memory" is its step counter since the reset.
    struct Counting(Linear);
    impl Policy for Counting {
        fn param_len(&self) -> usize {
            self.0.param_len()
        }
        fn layout_hash(&self) -> u64 {
            self.0.layout_hash()
        }
        fn load_flat(&mut self, p: &[f32]) {
            self.0.load_flat(p)
        }
        fn reset(&mut self, e: usize) {
            self.0.reset(e)
        }
        fn act(&mut self, obs: &[f32], prev: &[f32], out: &mut [f32]) {
            self.0.act(obs, prev, out)
        }
        fn memory(&self) -> Option<Vec<f32>> {
            Some(vec![self.0.state[0] as f32])
        }
    }
    let mut env = actor::make_env("pendulum-p", &Default::default()).unwrap();
    let mut policy = Counting(Linear { w: vec![0.4, -0.3, 0.2], state: vec![0], obs_dim: 2 });
    let mut seen = Vec::new();
    let episodes = acting::visit_rollouts(&mut env, &mut policy, 450, 11, 0.1, |v| {
        // pendulum-p shows (cos θ, sin θ); the privileged state is (θ, θ̇).
        let th = v.info.privileged[0];
        assert!((v.obs[0] - th.cos()).abs() < 1e-5 && (v.obs[1] - th.sin()).abs() < 1e-5, "obs {:?} vs θ {th}", v.obs);
        seen.push(v.memory.unwrap()[0] as u64);
    })
    .unwrap();
    assert_eq!(seen.len(), 450);
    assert_eq!(episodes, 3, "200-step episodes");
    // The memory restarts with every episode: 1..=200, 1..=200, 1..=50.
    let want: Vec<u64> = (1..=200).chain(1..=200).chain(1..=50).collect();
    assert_eq!(seen, want);
}

#[test]
fn a_stochastic_policy_explores_by_its_own_samples_and_evaluates_with_its_mode() {
    let mut env = actor::make_env("pendulum-p", &Default::default()).unwrap();
    let mut actions = Vec::new();
    acting::visit_rollouts(&mut env, &mut Sampler, 400, 5, 0.1, |v| actions.push(v.action[0])).unwrap();
    // Unscaled standard normal samples (no extra noise of std 0.1 on top).
    let mean = actions.iter().sum::<f32>() / actions.len() as f32;
    let var = actions.iter().map(|a| (a - mean).powi(2)).sum::<f32>() / actions.len() as f32;
    assert!(mean.abs() < 0.2 && (0.6..1.3).contains(&var), "mean {mean} var {var}");
    // Without exploration it acts with its mode, and evaluation always does.
    actions.clear();
    acting::visit_rollouts(&mut env, &mut Sampler, 50, 5, 0.0, |v| actions.push(v.action[0])).unwrap();
    assert!(actions.iter().all(|a| *a == 0.0));
    let ev = acting::evaluate(&mut env, &mut Sampler, 1, 5).unwrap();
    let mut zero = Linear { w: vec![0.0; 3], state: vec![0], obs_dim: 2 };
    assert_eq!(ev, acting::evaluate(&mut env, &mut zero, 1, 5).unwrap());
}

#[test]
fn a_hardware_actor_safe_stops_its_robot_while_no_replay_takes_its_transitions() {
    // No replay at all: the first frame stalls (stall timeout 200 ms).
    let run = format!("t-acting-safety-{}", std::process::id());
    let t = Transport::open(&run, "actor-test", sizing()).unwrap();
    let mut policy = Linear { w: vec![0.0; 3], state: vec![0; 1], obs_dim: 2 };
    let publisher = t.params_publisher(3, policy.layout_hash()).unwrap();
    publisher.publish(1, 10, &[0.1, 0.0, 0.0]).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    let mut params = t.params_subscriber(3, policy.layout_hash()).unwrap();
    publisher.maintain().unwrap();
    let log = std::env::temp_dir().join(format!("tcl-acting-safety-{}.jsonl", std::process::id()));
    let _ = std::fs::remove_file(&log);
    let python = actor::python::venv_python().map(|p| p.display().to_string()).unwrap_or_else(|| "python3".into());
    let argv = vec![python, "-B".into(), actor::python::script("robot_driver.py").display().to_string(), "--log".into(), log.display().to_string()];
    let exec = actor::exec::ExecEnv::spawn_argv(argv, Default::default()).unwrap();
    let handles = [exec.handle()];
    let mut envs: Vec<Box<dyn actor::Env>> = vec![Box::new(exec)];
    let mut watchdog = actor::exec::Watchdog::new(Duration::from_secs(3600));
    let safety = acting::Safety { watchdog: &mut watchdog, handles: &handles };
    let opts = ActingOptions { actor: 0, seed: 1, start_steps: 0, expl_noise: 0.0, max_steps: 1000, eval_every: 0, eval_episodes: 1, episodes_per_snapshot: 0, state_dim: 0, stream: 0, steps_before: 0 };
    let stop = AtomicBool::new(false);
    let steps = std::thread::scope(|sc| {
        sc.spawn(|| {
            std::thread::sleep(Duration::from_millis(1500));
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
        });
        acting::run(&opts, &mut envs, None, Some(safety), &mut policy, &tx, &mut params, &stop, |_| {}).unwrap().steps
    });
    assert_eq!(steps, 1, "one step, and no other while its frame cannot go out");
    assert_eq!(handles[0].stats().safe_stops, 1, "the robot was told to stop once");
    drop(envs);
    let text = std::fs::read_to_string(&log).unwrap();
    let kinds: Vec<&str> = text.lines().filter_map(|l| l.split("\"type\":").nth(1)).map(|t| t.trim_start_matches([' ', '"']).split('"').next().unwrap()).collect();
    assert!(kinds.contains(&"safe_stop"), "the driver heard the safe-stop: {kinds:?}");
    std::fs::remove_file(&log).ok();
}

/// One hardware actor's rig: a receiver standing in for the replay, one
/// published snapshot of the linear policy, and the reference driver run
/// with `args`. (Fields drop in order: ports before their transport.)
struct Rig {
    rx: proto::transport::TransitionReceiver,
    tx: proto::transport::TransitionSender,
    params: proto::transport::ParamsSubscriber,
    _publisher: proto::transport::ParamsPublisher,
    _t: Transport,
    policy: Linear,
    exec: actor::exec::ExecEnv,
}

fn hardware_rig(tag: &str, args: &[&str]) -> Rig {
    let run = format!("t-acting-{tag}-{}", std::process::id());
    let t = Transport::open(&run, "actor-test", sizing()).unwrap();
    let rx = t.transition_receiver((2, 1)).unwrap();
    let policy = Linear { w: vec![0.0; 3], state: vec![0; 1], obs_dim: 2 };
    let publisher = t.params_publisher(3, policy.layout_hash()).unwrap();
    publisher.publish(1, 10, &[0.1, 0.0, 0.0]).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    rx.publish_acks().unwrap();
    let params = t.params_subscriber(3, policy.layout_hash()).unwrap();
    publisher.maintain().unwrap();
    let python = actor::python::venv_python().map(|p| p.display().to_string()).unwrap_or_else(|| "python3".into());
    let mut argv = vec![python, "-B".into(), actor::python::script("robot_driver.py").display().to_string()];
    argv.extend(args.iter().map(|a| a.to_string()));
    let exec = actor::exec::ExecEnv::spawn_argv(argv, Default::default()).unwrap();
    Rig { rx, tx, params, _publisher: publisher, _t: t, policy, exec }
}

#[test]
fn a_step_the_driver_cut_is_never_stored_and_its_episode_ends_at_the_last_real_step() {
    // The reference driver reports an error on the 6th step: the actor
    // safe-stops, and that step is cut.
    let Rig { rx, mut policy, tx, mut params, exec, _publisher, _t } = hardware_rig("cut", &["--error-after", "5"]);
    let handles = [exec.handle()];
    let mut envs: Vec<Box<dyn actor::Env>> = vec![Box::new(exec)];
    let mut watchdog = actor::exec::Watchdog::new(Duration::from_secs(3600));
    let safety = acting::Safety { watchdog: &mut watchdog, handles: &handles };
    let opts = ActingOptions { actor: 0, seed: 1, start_steps: 0, expl_noise: 0.0, max_steps: 50, eval_every: 0, eval_episodes: 1, episodes_per_snapshot: 0, state_dim: 0, stream: 0, steps_before: 0 };
    let stop = AtomicBool::new(false);
    let mut events = Vec::new();
    let acted = acting::run(&opts, &mut envs, None, Some(safety), &mut policy, &tx, &mut params, &stop, |e| events.push(e.clone())).unwrap();
    assert_eq!(acted.steps, 50);
    assert_eq!((handles[0].stats().cut_steps, handles[0].stats().safe_stops), (1, 1));
    let mut frames = Vec::new();
    rx.drain(usize::MAX, |f| frames.push(*f.header), |e| panic!("{e}")).unwrap();
    acting::finish(&tx, &stop, acted, |_| {}, |e| events.push(e.clone())).unwrap();
    // Episode 0: steps 0..5 stored, then its final observation at step 5;
    // the cut 6th step is no transition. Episode 1: the other 44 steps.
    let ep0: Vec<_> = frames.iter().filter(|h| h.episode == 0).map(|h| (h.step, h.flags & flags::FINAL_OBS != 0)).collect();
    assert_eq!(ep0, [(0, false), (1, false), (2, false), (3, false), (4, false), (5, true)]);
    assert!(frames.iter().filter(|h| h.episode == 0 && h.flags & flags::FINAL_OBS == 0).all(|h| h.flags & flags::TRUNCATED == 0 && h.reward.is_finite()));
    let ep1: Vec<_> = frames.iter().filter(|h| h.episode == 1).collect();
    assert_eq!(ep1.len(), 44);
    assert!(ep1[0].flags & flags::FIRST != 0 && ep1.iter().enumerate().all(|(i, h)| h.step == i as u64));
    assert!(events.iter().any(|e| matches!(e, Report::Episode { length: 5, .. })), "{events:?}");
    // In the store, episode 0 ends truncated at its last real step, which
    // bootstraps from the final observation (episode 1 is still open).
    let mut store = replay::SequenceStore::new(1024, replay::Dims { obs: 2, act: 1 });
    for h in &frames {
        store.insert(h, &[0.0, 0.0], &[0.0]);
    }
    assert_eq!(store.breaks(), 0);
    let eps = store.episodes();
    assert_eq!(eps.len(), 1);
    assert_eq!(eps[0].steps.len(), 5);
    assert!(eps[0].final_obs.is_some() && store.step_at(eps[0].steps[4]).1 & flags::TRUNCATED != 0);
}

#[test]
fn a_hardware_actor_whose_snapshots_stop_safe_stops_within_the_watchdog_bound() {
    // One snapshot, then none (the learner is gone): within the watchdog's
    // 300 ms (plus a step) the robot hears a safe-stop, acting pauses, and
    // the step that was cut is no transition.
    // A 20 ms control period, as a real robot has.
    let Rig { rx, mut policy, tx, mut params, exec, _publisher, _t } = hardware_rig("dog", &["--delay", "0.02"]);
    let handle = exec.handle();
    let handles = [exec.handle()];
    let mut envs: Vec<Box<dyn actor::Env>> = vec![Box::new(exec)];
    let bound = Duration::from_millis(300);
    let mut watchdog = actor::exec::Watchdog::new(bound);
    let safety = acting::Safety { watchdog: &mut watchdog, handles: &handles };
    let opts = ActingOptions { actor: 0, seed: 1, start_steps: 0, expl_noise: 0.0, max_steps: 0, eval_every: 0, eval_episodes: 1, episodes_per_snapshot: 0, state_dim: 0, stream: 0, steps_before: 0 };
    let stop = AtomicBool::new(false);
    // When the snapshot was adopted (the watchdog fed): from the report.
    let fed = std::sync::Mutex::new(None::<std::time::Instant>);
    let mut events = Vec::new();
    let (heard, steps_then) = std::thread::scope(|sc| {
        let watcher = sc.spawn(|| {
            let t0 = std::time::Instant::now();
            while handle.stats().safe_stops == 0 {
                assert!(t0.elapsed() < Duration::from_secs(20), "no safe-stop at all");
                std::thread::sleep(Duration::from_millis(2));
            }
            let heard = fed.lock().unwrap().expect("adopted before the safe-stop").elapsed();
            let steps_then = handle.stats().steps;
            std::thread::sleep(Duration::from_millis(300)); // paused: no more steps
            stop.store(true, std::sync::atomic::Ordering::Relaxed);
            (heard, steps_then)
        });
        acting::run(&opts, &mut envs, None, Some(safety), &mut policy, &tx, &mut params, &stop, |e| {
            if matches!(e, Report::Adopted { .. }) {
                *fed.lock().unwrap() = Some(std::time::Instant::now());
            }
            events.push(e.clone());
        })
        .unwrap();
        watcher.join().unwrap()
    });
    // (Plus one 20 ms step, and slack for a loaded machine.)
    assert!(heard < bound + Duration::from_millis(300), "safe-stop {heard:?} after the snapshot, bound {bound:?}");
    assert_eq!(handle.stats().steps, steps_then, "no step after the safe-stop");
    assert!(events.iter().any(|e| matches!(e, Report::Paused { .. })), "{events:?}");
    let mut frames = Vec::new();
    rx.drain(usize::MAX, |f| frames.push(*f.header), |e| panic!("{e}")).unwrap();
    let st = handle.stats();
    assert_eq!(st.safe_stops, 1);
    assert!(st.cut_steps <= 1);
    // Every step the driver did is a transition, and none came after the
    // pause (the open episode's next step, on resuming, is cut and closes it).
    let real = frames.iter().filter(|h| h.flags & flags::FINAL_OBS == 0).count() as u64;
    assert_eq!(real, st.steps);
}

/// A process that goes on from where earlier ones of its actor stopped
/// evaluates on the run's schedule, not from its own first step.
#[test]
fn evaluations_keep_the_runs_schedule_across_processes() {
    assert_eq!(acting::first_eval(5_000, 0), 5_000);
    assert_eq!(acting::first_eval(5_000, 10_150), 4_850);
    assert_eq!(acting::first_eval(5_000, 10_000), 5_000, "the evaluation at 10,000 was the earlier process's");
    assert_eq!(acting::first_eval(0, 10_150), 0, "no evaluations");
}
