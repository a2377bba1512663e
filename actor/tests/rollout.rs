//! `actor::rollout`: what `tcl env rollout` runs — CSV output, the actions
//! and initial-state file formats, and replaying an episode from its saved
//! initial state.

mod common;

use actor::rollout::{format_state, parse_actions, parse_state, rollout, rollout_files, ActionSource, RolloutError, RolloutFiles, RolloutRequest};
use actor::{make_env, EnvOptions};

#[test]
fn csv_has_one_row_per_step_with_named_columns() {
    let mut env = make_env("pendulum-p", &EnvOptions::default()).unwrap();
    let r = rollout(env.as_mut(), &RolloutRequest { seed: 1, init_state: None, actions: ActionSource::Random, max_steps: Some(7) }).unwrap();
    assert_eq!(r.steps.len(), 7);
    let mut csv = Vec::new();
    r.write_csv(&mut csv).unwrap();
    let text = String::from_utf8(csv).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 8);
    assert_eq!(
        lines[0],
        "t,obs_cos_theta,obs_sin_theta,action_0,reward,terminated,truncated,next_obs_cos_theta,next_obs_sin_theta,info_torque,priv_theta,priv_theta_dot"
    );
    let row: Vec<f64> = lines[3].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(row.len(), 12);
    assert_eq!(row[0], 2.0);
    assert_eq!(row[3] as f32, r.steps[2].action[0]);
    assert_eq!(row[4] as f32, r.steps[2].reward);
    // next_obs of a row is the obs of the next row.
    let next: Vec<f64> = lines[4].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(&row[7..9], &next[1..3]);
    // Random actions stay in bounds.
    assert!(r.steps.iter().all(|s| s.action[0].abs() <= 2.0));
}

#[test]
fn actions_file_drives_the_episode_and_ends_it_when_it_runs_out() {
    let spec = make_env("lunar-lander", &EnvOptions::default()).unwrap().spec().clone();
    let actions = parse_actions("# main, lateral\n1, 0\n\n0.5,-0.9  # comment\n-1,1\n", &spec, "a.csv").unwrap();
    assert_eq!(actions, vec![vec![1.0, 0.0], vec![0.5, -0.9], vec![-1.0, 1.0]]);
    let mut env = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    let r = rollout(env.as_mut(), &RolloutRequest { seed: 0, init_state: None, actions: ActionSource::Actions(actions.clone()), max_steps: None }).unwrap();
    assert_eq!(r.steps.len(), 3);
    assert_eq!(r.steps.iter().map(|s| s.action.clone()).collect::<Vec<_>>(), actions);
}

#[test]
fn malformed_files_name_the_line() {
    let spec = make_env("lunar-lander", &EnvOptions::default()).unwrap().spec().clone();
    match parse_actions("1,0\n1\n", &spec, "a.csv") {
        Err(e @ RolloutError::Parse { line: 2, .. }) => assert!(e.to_string().starts_with("a.csv:2: action has length 1, expected 2"), "{e}"),
        other => panic!("{other:?}"),
    }
    assert!(matches!(parse_actions("1,x\n", &spec, "a.csv"), Err(RolloutError::Parse { line: 1, .. })));
    assert!(matches!(parse_actions("1,nan\n", &spec, "a.csv"), Err(RolloutError::Parse { line: 1, .. })));
    let p = make_env("pendulum", &EnvOptions::default()).unwrap().spec().clone();
    let e = parse_state("theta = 1\nomega = 2\n", &p, "s").unwrap_err();
    assert!(e.to_string().contains("unknown state component 'omega'") && e.to_string().contains("theta_dot"), "{e}");
    let e = parse_state("theta = 1\n", &p, "s").unwrap_err();
    assert!(e.to_string().contains("missing state component 'theta_dot'"), "{e}");
    assert_eq!(parse_state("1.5, -0.25\n", &p, "s").unwrap(), vec![1.5, -0.25]);
}

#[test]
fn state_format_round_trips() {
    let mut env = make_env("lunar-lander", &EnvOptions::default()).unwrap();
    env.reset(42).unwrap();
    let state = env.initial_state().unwrap();
    let text = format_state(env.spec(), &state);
    assert!(text.contains("force_x = "));
    assert_eq!(parse_state(&text, env.spec(), "s").unwrap(), state);
}

#[test]
fn files_rollout_replays_from_a_saved_state() {
    let dir = common::temp_dir("rollout");
    let files = |out: &str, state: Option<&str>, save: Option<&str>| RolloutFiles {
        task: "pendulum".into(),
        seed: 9,
        state: state.map(|s| dir.join(s)),
        actions: None,
        heuristic: true,
        max_steps: None,
        out: dir.join(out),
        save_state: save.map(|s| dir.join(s)),
    };
    let first = rollout_files(&files("a.csv", None, Some("a.state"))).unwrap();
    assert_eq!(first.steps, 200);
    assert!(first.truncated && !first.terminated);
    let second = rollout_files(&files("b.csv", Some("a.state"), None)).unwrap();
    assert_eq!(first, second);
    let a = std::fs::read_to_string(dir.join("a.csv")).unwrap();
    assert_eq!(a, std::fs::read_to_string(dir.join("b.csv")).unwrap());
    assert_eq!(a.lines().count(), 201);

    // Set a state by hand: hanging at rest.
    std::fs::write(dir.join("down.state"), "theta = 3.141592653589793\ntheta_dot = 0\n").unwrap();
    rollout_files(&files("c.csv", Some("down.state"), None)).unwrap();
    let c = std::fs::read_to_string(dir.join("c.csv")).unwrap();
    let row1: Vec<f64> = c.lines().nth(1).unwrap().split(',').map(|v| v.parse().unwrap()).collect();
    assert!((row1[1] + 1.0).abs() < 1e-6 && row1[3] == 0.0, "starts hanging at rest: {row1:?}");
    std::fs::remove_dir_all(&dir).ok();

    let missing = RolloutFiles { state: Some("/nonexistent/s".into()), ..files("d.csv", None, None) };
    assert!(matches!(rollout_files(&missing), Err(RolloutError::Io { .. })));
    let unknown = RolloutFiles { task: "nope".into(), ..files("d.csv", None, None) };
    assert!(matches!(rollout_files(&unknown), Err(RolloutError::Env(actor::EnvError::UnknownTask { .. }))));
}
