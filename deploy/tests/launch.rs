//! `tcl launch` end to end: real processes (replay, learner, 2 actors), real
//! shared memory, small networks so it runs in seconds on 2 cores.

mod common;

use common::run::*;
use common::{kill, scrape, wait_for, wait_some, TCL};
use std::path::Path;
use std::process::Command;
use std::time::Duration;

#[test]
fn two_launches_at_once_with_free_ports_do_not_collide() {
    let dir = temp_dir("twin");
    let cfg = small_config(&dir, "twin", 800);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[metrics]\nenabled = false\n", "[metrics]\nenabled = true\nbase_port = 0\n");
    std::fs::write(&cfg, text).unwrap();
    // A bad override is refused before anything starts, naming the key.
    let out = Command::new(TCL).args(["launch", cfg.to_str().unwrap(), "--set", "learner.batch_sise=3", "--quiet"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("learner.batch_sise") && err.contains("batch_size"), "{err}");
    assert!(run_dirs(&dir, "twin").is_empty(), "a refused launch made a run directory");
    // So is an env option the task does not take (it would fail every actor).
    let out = Command::new(TCL).args(["launch", cfg.to_str().unwrap(), "--set", "env.end_on_drop=true", "--quiet"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("end_on_drop") && err.contains("pen, pen-touch"), "{err}");
    assert!(run_dirs(&dir, "twin").is_empty(), "a launch with an option its task does not take made a run directory");
    // Or one a hardware actor beside it does not take.
    let pen = small_config_of(&dir, "twin-pen", 800, "pen-touch");
    let out = Command::new(TCL).args(["launch", pen.to_str().unwrap(), "--set", "env.end_on_drop=true", "--set", "env.exec_actors=[\"python3 robot.py\"]", "--quiet"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("env.exec_actors") && err.contains("end_on_drop"), "{err}");
    assert!(run_dirs(&dir, "twin-pen").is_empty(), "a refused launch made a run directory");
    // So is an offline run whose dataset is not there, naming the key and how to make one.
    let offline = ["--set", "env.actors=0", "--set", "learner.algo=\"td3-bc\"", "--set", "learner.max_updates=10", "--set", "replay.dataset=\"no-such.tclr\""];
    let out = Command::new(TCL).args([&["launch", cfg.to_str().unwrap(), "--quiet"][..], &offline].concat()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("replay.dataset = \"no-such.tclr\"") && err.contains("tcl collect"), "{err}");
    assert!(run_dirs(&dir, "twin").is_empty(), "a launch without its dataset made a run directory");
    // Or whose dataset is not one.
    let bad = dir.join("bad.tclr");
    std::fs::write(&bad, b"not a dataset").unwrap();
    let set = format!("replay.dataset={:?}", bad.display().to_string());
    let out = Command::new(TCL).args([&["launch", cfg.to_str().unwrap(), "--quiet"][..], &offline[..6], &["--set", &set]].concat()).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("replay.dataset") && err.contains("truncated"), "{err}");
    assert!(run_dirs(&dir, "twin").is_empty(), "a launch with a corrupt dataset made a run directory");
    // The same config, seed and overrides twice in the same second.
    let c = cfg.to_str().unwrap();
    let mut a = launch(&[c, "--seed", "5", "--set", "learner.hidden=24"]);
    let mut b = launch(&[c, "--seed", "5", "--set", "learner.hidden=24"]);
    assert!(a.0.wait().unwrap().success() && b.0.wait().unwrap().success());
    let runs = run_dirs(&dir, "twin-learner.hidden=24-seed5-");
    assert_eq!(runs.len(), 2, "two run directories: {runs:?}");
    let ids: Vec<String> = runs.iter().map(|r| run_id_of(r)).collect();
    assert_ne!(ids[0], ids[1], "two shared-memory namespaces");
    let mut ports = Vec::new();
    for r in &runs {
        let c = proto::Config::from_file(&r.join("config.toml")).unwrap();
        assert_eq!((c.run.seed, c.learner.hidden), (5, 24), "the overrides are in the resolved config");
        assert!(progress(r).is_some_and(|(s, _)| s >= 800), "{} did not finish", r.display());
        let targets: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(r.join("prometheus-targets.json")).unwrap()).unwrap();
        let groups = targets.as_array().unwrap();
        assert_eq!(groups.len(), 5, "launcher, replay, learner, 2 actors: {targets}");
        for g in groups {
            ports.push(g["targets"][0].as_str().unwrap().to_string());
        }
    }
    ports.sort();
    ports.dedup();
    assert_eq!(ports.len(), 10, "every process of both runs on its own port: {ports:?}");
    // An explicit run id is one live run: a second launch with it while
    // the first lives is refused with the holder's pid, and leaves no
    // run directory behind; a resume of a live run directory too.
    let mut first = launch(&[c, "--set", "run.run_id=twin-fixed-id", "--set", "actor.total_env_steps=4000"]);
    // The run id changes no result, so it stays out of the directory's name.
    let fixed = || run_dirs(&dir, "twin-").into_iter().filter(|r| !r.file_name().unwrap().to_string_lossy().starts_with("twin-learner.hidden=24-")).collect::<Vec<_>>();
    let live = (0..200).find_map(|_| {
        std::thread::sleep(std::time::Duration::from_millis(50));
        fixed().into_iter().find(|r| progress(r).is_some())
    });
    let live = live.expect("the first launch runs");
    assert!(live.file_name().unwrap().to_string_lossy().starts_with("twin-actor.total_env_steps=4000-20"), "{}", live.display());
    let out = Command::new(TCL).args(["launch", c, "--set", "run.run_id=twin-fixed-id", "--quiet"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("already has a live launcher") && err.contains(&first.0.id().to_string()), "{err}");
    assert_eq!(fixed().len(), 1, "the refused launch left its directory");
    let out = Command::new(TCL).args(["launch", "--resume"]).arg(&live).arg("--quiet").output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("in use by a live process"), "{err}");
    assert!(first.0.wait().unwrap().success());
}

#[test]
fn a_live_run_serves_counters_units_and_its_info() {
    let dir = temp_dir("metrics");
    let cfg = small_config(&dir, "metrics", 1200);
    // Ports of our own: the launcher's and the learner's.
    let base = 20_000 + (std::process::id() % 20_000) as u16;
    let text = std::fs::read_to_string(&cfg).unwrap().replace("[metrics]\nenabled = false\n", &format!("[metrics]\nenabled = true\nbase_port = {base}\n"));
    std::fs::write(&cfg, text).unwrap();
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let launcher = wait_some("launcher metrics with env steps", Duration::from_secs(120), || scrape(base).filter(|t| t.contains("tcl_run_env_steps_total{")));
    let learner = wait_some("learner metrics", Duration::from_secs(60), || scrape(base + 2).filter(|t| t.contains("tcl_learner_updates_total{")));
    kill(l.0.id() as i32, libc::SIGINT);
    assert!(l.0.wait().unwrap().success());
    for want in ["# TYPE tcl_run_env_steps counter", "# TYPE tcl_run_episodes counter", "# TYPE tcl_run_updates counter", "# TYPE tcl_run info", "# TYPE tcl_run_eval_return gauge"] {
        assert!(launcher.contains(want), "launcher lacks {want:?}:\n{launcher}");
    }
    let info = launcher.lines().find(|l| l.starts_with("tcl_run_info{")).unwrap_or_else(|| panic!("{launcher}"));
    assert!(info.contains("task=\"pendulum-p\"") && info.contains("algo=\"td3-tcl\"") && info.contains("seed=\"0\"") && info.contains("run_id="), "{info}");
    for want in ["# TYPE tcl_learner_updates counter", "# UNIT tcl_learner_batch_wait_seconds seconds", "run_id="] {
        assert!(learner.contains(want), "learner lacks {want:?}:\n{learner}");
    }
}

#[test]
fn stored_states_travel_from_the_actors_through_the_replay_to_the_learner() {
    let dir = temp_dir("stored");
    let cfg = small_config(&dir, "stored", 1200);
    let c = cfg.to_str().unwrap();
    let mut l = launch(&[c, "--set", "learner.initial_state=stored", "--set", "replay.burn_in=2"]);
    assert!(l.0.wait().unwrap().success());
    let run = run_dir(&dir, "stored").unwrap();
    assert!(progress(&run).is_some_and(|(s, v)| s >= 1200 && v > 0), "{} did not train", run.display());
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    let store = r.store;
    assert_eq!(store.state_dim(), 2 * 16, "(h, c) of the acting LSTM");
    let (mut zero_at_first, mut live) = (0, 0);
    for e in store.episodes() {
        for (i, &slot) in e.steps.iter().enumerate() {
            let s = store.state_at(slot);
            let (_, flags, version) = store.step_at(slot);
            if i == 0 {
                assert!(s.iter().all(|x| *x == 0.0) && flags & proto::wire::flags::FIRST != 0, "an episode starts from zero");
                zero_at_first += 1;
            } else if version > 0 && s.iter().any(|x| *x != 0.0) {
                live += 1;
            }
        }
    }
    assert!(zero_at_first > 0 && live > 100, "{zero_at_first} episode starts, {live} steps with a live state");
    // With memory_deltas the state also carries the change o_t - o_{t-1}
    // the step read: the observations' difference, or zero from a fresh state.
    let mut l = launch(&[c, "--set", "learner.initial_state=stored", "--set", "learner.memory_deltas=true", "--set", "actor.total_env_steps=800"]);
    assert!(l.0.wait().unwrap().success());
    let run = run_dirs(&dir, "stored-").into_iter().find(|r| r.to_string_lossy().contains("memory_deltas")).unwrap();
    let store = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap().store;
    assert_eq!(store.state_dim(), 2 * 16 + 2, "(h, c), then the change of pendulum-p's 2 observation dims");
    let (mut changes, mut fresh) = (0, 0);
    for e in store.episodes() {
        for w in e.steps.windows(2) {
            let change = &store.state_at(w[1])[32..];
            let diff: Vec<f32> = store.obs_at(w[1]).iter().zip(store.obs_at(w[0])).map(|(a, b)| a - b).collect();
            if change.iter().all(|x| *x == 0.0) {
                fresh += 1;
            } else {
                assert_eq!(change, &diff[..], "the stored change is the observations' difference");
                changes += 1;
            }
        }
    }
    assert!(changes > 100, "{changes} steps carry their change, {fresh} a fresh state");
}

#[test]
fn launch_trains_stops_on_sigint_and_resumes() {
    let dir = temp_dir("smoke");
    let cfg = small_config(&dir, "smoke", 3000);
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "smoke"));
    // All processes up, transitions flowing, snapshots adopted with rising versions.
    let cmd_key = run.to_string_lossy().into_owned();
    wait_for("all processes", Duration::from_secs(30), || {
        pids_with(&cmd_key, " replay ").len() == 1 && pids_with(&cmd_key, " learner ").len() == 1 && pids_with(&cmd_key, " actor ").len() == 2
    });
    wait_for("training progress", Duration::from_secs(120), || progress(&run).is_some_and(|(s, v)| s >= 600 && v >= 3));
    wait_for("rising adopted versions", Duration::from_secs(60), || {
        let v = adopted_versions(&run, 0);
        v.len() >= 2 && v.windows(2).all(|w| w[0] < w[1])
    });
    let run_id = run_id_of(&run);
    assert!(proto::transport::Transport::run_nodes(&run_id) >= 2, "run nodes not visible");
    // Raising the budget of the live run is refused, its config.toml as it was.
    let config_live = std::fs::read_to_string(run.join("config.toml")).unwrap();
    let out = Command::new(TCL).args(["launch", "--resume", run.to_str().unwrap(), "--set", "actor.total_env_steps=5000", "--quiet"]).output().unwrap();
    assert!(!out.status.success(), "a second launcher of a live run");
    assert_eq!(std::fs::read_to_string(run.join("config.toml")).unwrap(), config_live, "a refused resume raised the live run's budget");
    // SIGINT: every child gone, checkpoints written, no shared memory left.
    kill(l.0.id() as i32, libc::SIGINT);
    let st = l.0.wait().unwrap();
    assert!(st.success(), "launcher exit {st}");
    assert!(pids_with(&cmd_key, "--run-id").is_empty(), "children left behind");
    assert_eq!(proto::transport::Transport::run_nodes(&run_id), 0, "iceoryx2 nodes of the run left behind");
    for f in ["checkpoints/replay.ckpt", "checkpoints/learner.toml", "checkpoints/acting.bin", "config.toml", "metrics.csv", "eval.csv", "progress.toml", "logs/replay.log"] {
        assert!(run.join(f).exists(), "{f} missing");
    }
    let (steps_at_stop, _) = progress(&run).unwrap();
    // --resume continues to the total and ends with curves and an eval.
    let out = Command::new(TCL).args(["launch", "--resume", run.to_str().unwrap(), "--quiet"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "resume failed: {}", String::from_utf8_lossy(&out.stderr));
    let replay_log = std::fs::read_to_string(run.join("logs/replay.log")).unwrap();
    assert!(replay_log.contains("restored"), "replay did not restore: {replay_log}");
    let learner_log = std::fs::read_to_string(run.join("logs/learner.log")).unwrap();
    assert!(learner_log.contains("learner: restored"), "learner did not restore: {learner_log}");
    let (steps, _) = progress(&run).unwrap();
    assert!(steps >= 3000 && steps > steps_at_stop, "resumed run ended at {steps}");
    assert!(stdout.contains("curves: ") && stdout.contains("eval: return"), "{stdout}");
    assert!(run.join("curves.png").exists());
    // What the run recorded for TensorBoard, the metadata and Python.
    assert!(run.join("checkpoints/acting.safetensors").exists());
    let meta: toml::Value = toml::from_str(&std::fs::read_to_string(run.join("metadata.toml")).unwrap()).unwrap();
    assert_eq!(meta["launch"].as_array().map(Vec::len), Some(2), "one [[launch]] per launch: {meta}");
    assert_eq!(meta["launch"][0]["git_commit"].as_str().map(str::len), Some(40), "{meta}");
    if actor::python::venv_python().is_some() {
        let out = actor::python::run_script("tb_events.py", &[run.join("tb").to_str().unwrap()]).unwrap();
        let tb: serde_json::Value = serde_json::from_str(&out).unwrap();
        for tag in ["run/episode_return", "run/env_steps_per_s", "learner/critic_loss", "learner/info_nce", "learner/grad_norm_critic", "eval/return_mean", "replay/size", "replay/insert_wait_s"] {
            assert!(tb["scalars"][tag].as_array().is_some_and(|p| !p.is_empty()), "TensorBoard has no {tag}: {out}");
        }
        let points = tb["scalars"]["learner/updates"].as_array().unwrap();
        let last_step = points.last().unwrap()[0].as_i64().unwrap();
        assert!(last_step as u64 >= steps - 200, "TensorBoard's last step {last_step}, the run ended at {steps}: {points:?}");
        assert_eq!(tb["hparams"]["learner.algo"], "td3-tcl", "{out}");
        assert_eq!(tb["hparams"]["learner.batch_size"], 8.0, "{out}");
    }

    // A finished run's budget, raised: it goes on from its checkpoints to the
    // new one. A lower budget or another key is refused, changing nothing.
    let config_before = std::fs::read_to_string(run.join("config.toml")).unwrap();
    for (set, says) in [("actor.total_env_steps=2000", "may only be raised"), ("learner.batch_size=4", "changes only its budget")] {
        let out = Command::new(TCL).args(["launch", "--resume", run.to_str().unwrap(), "--set", set, "--quiet"]).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains(set) && err.contains(says), "{set}: {err}");
    }
    assert_eq!(std::fs::read_to_string(run.join("config.toml")).unwrap(), config_before, "a refused raise changed config.toml");
    let evals_before = std::fs::read_to_string(run.join("eval.csv")).unwrap().lines().count();
    let out = Command::new(TCL).args(["launch", "--resume", run.to_str().unwrap(), "--set", "actor.total_env_steps=3800", "--quiet"]).output().unwrap();
    assert!(out.status.success(), "the raised resume failed: {}", String::from_utf8_lossy(&out.stderr));
    let (raised, _) = progress(&run).unwrap();
    assert!(raised >= 3800, "the raised run ended at {raised}");
    assert!(std::fs::read_to_string(run.join("config.toml")).unwrap().contains("total_env_steps = 3800"));
    assert!(std::fs::read_to_string(run.join("eval.csv")).unwrap().lines().count() > evals_before, "no evaluation on the way to the raised budget");

    // The latent probe on the trained run: a row per input, R² per privileged component.
    let csv = dir.join("probe.csv");
    let out = Command::new(TCL)
        .args(["probe", run.to_str().unwrap(), "--train-steps", "400", "--test-steps", "200", "--epochs", "2", "--hidden", "16", "--eval-episodes", "2", "--csv", csv.to_str().unwrap()])
        .arg("--plot")
        .arg(dir.join("probe.png"))
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "probe failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("R² theta_dot") && stdout.contains("memory h_t") && stdout.contains("untrained memory") && stdout.contains("observation o_t"), "{stdout}");
    assert!(std::fs::metadata(dir.join("probe.png")).is_ok_and(|m| m.len() > 1000), "no probe plot");
    let rows: Vec<String> = std::fs::read_to_string(&csv).unwrap().lines().skip(1).map(String::from).collect();
    let inputs: Vec<&str> = rows.iter().map(|r| r.split(',').nth(4).unwrap()).collect();
    assert_eq!(inputs, ["memory", "untrained", "observation"], "{rows:?}");
    for r in &rows {
        // run, algo, the policy's return and success, input; R² of the 2 components, and their mean.
        let success: f64 = r.split(',').nth(3).unwrap().parse().unwrap();
        assert!((0.0..=1.0).contains(&success), "{r}");
        let r2: Vec<f64> = r.split(',').skip(5).map(|v| v.parse().unwrap()).collect();
        assert!(r2.len() == 3 && r2.iter().all(|v| v.is_finite() && *v <= 1.0), "{r}");
    }

    // The trained policy's rollouts as a dataset, both kinds, into
    // directories that do not exist yet.
    for (out, format) in [(dir.join("datasets/collected.tclr"), "tclr"), (dir.join("minari/tcl/collected-v0"), "minari")] {
        let o = Command::new(TCL).args(["collect", run.to_str().unwrap(), "--steps", "500", "--format", format, "--out"]).arg(&out).output().unwrap();
        assert!(o.status.success(), "collect {format}: {}", String::from_utf8_lossy(&o.stderr));
        let info = Command::new(TCL).args(["replay", "info"]).arg(&out).output().unwrap();
        let info = String::from_utf8_lossy(&info.stdout);
        // 500 steps of 200-step episodes: 2 complete episodes and a third begun,
        // each ended one with its final observation.
        assert!(info.contains("complete episodes: 2"), "{format}: {info}");
        if format == "tclr" {
            assert!(info.contains("transitions: 502 stored"), "{format}: {info}");
        }
    }

    // Offline: the run's buffer as a dataset (the project's file and a
    // Minari directory), TD3+BC+TCL with no actors from each.
    let tclr = dir.join("smoke.tclr");
    let minari = dir.join("minari/tcl/smoke-v0");
    for (out, format) in [(&tclr, "tclr"), (&minari, "minari")] {
        let o = Command::new(TCL).args(["replay", "export"]).arg(run.join("checkpoints/replay.ckpt")).arg(out).args(["--format", format]).output().unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let info = Command::new(TCL).args(["replay", "info"]).arg(out).output().unwrap();
        let info = String::from_utf8_lossy(&info.stdout);
        assert!(info.contains("complete episodes"), "{info}");
    }
    for (k, dataset) in [&tclr, &minari].into_iter().enumerate() {
        let text = std::fs::read_to_string(&cfg).unwrap().replace("actors = 2", "actors = 0").replace("name = \"smoke\"", &format!("name = \"offline{k}\""))
            + &format!("\n[replay]\ndataset = \"{}\"\n", dataset.display());
        // 65 updates: snapshot_every (10) does not divide the last one, which
        // the evaluator (every 25 updates) must still see.
        let text = text.replace("[learner]\n", "[learner]\nalgo = \"td3-bc-tcl\"\nmax_updates = 65\n").replace("eval_every = 400\n", "eval_every = 25\n");
        // Sections must stay unique: merge the appended [replay] keys into the first one.
        let text = merge_sections(&text);
        let offline = dir.join(format!("offline{k}.toml"));
        std::fs::write(&offline, text).unwrap();
        let out = Command::new(TCL).args(["launch", offline.to_str().unwrap(), "--quiet"]).output().unwrap();
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(out.status.success(), "offline run from {} failed: {}", dataset.display(), String::from_utf8_lossy(&out.stderr));
        assert!(stdout.contains("eval: return") && stdout.contains("65 updates"), "{stdout}");
        // Offline, evaluations are placed at learner updates: those the
        // evaluator reached, always ending at the budget's last.
        let run = run_dir(&dir, &format!("offline{k}")).unwrap();
        let evals = std::fs::read_to_string(run.join("eval.csv")).unwrap();
        let mut lines = evals.lines();
        assert_eq!(lines.next(), Some("time_s,updates,version,mean_return,std_return,success,episodes"));
        let at: Vec<u64> = lines.map(|l| l.split(',').nth(1).unwrap().parse().unwrap()).collect();
        assert_eq!(at.last(), Some(&65), "{evals}");
        assert!(at.windows(2).all(|w| w[0] < w[1]) && at.iter().all(|u| *u >= 25), "{evals}");
    }
    // A dataset smaller than replay.min_size is refused before anything
    // starts, not a learner that waits forever.
    let small = std::fs::read_to_string(dir.join("offline0.toml")).unwrap().replace("min_size = 100\n", "min_size = 100000\n").replace("name = \"offline0\"", "name = \"too-small\"");
    let small = merge_sections(&small);
    let path = dir.join("too-small.toml");
    std::fs::write(&path, small).unwrap();
    let start = std::time::Instant::now();
    let out = Command::new(TCL).args(["launch", path.to_str().unwrap(), "--quiet"]).output().unwrap();
    let all = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "{all}");
    assert!(all.contains("fewer than replay.min_size = 100000"), "{all}");
    assert!(run_dirs(&dir, "too-small").is_empty(), "a refused launch made a run directory");
    assert!(start.elapsed() < std::time::Duration::from_secs(60), "took {:?}", start.elapsed());
    // So is one whose dataset does not fit in replay.capacity: it would
    // train on part of it.
    let cut = std::fs::read_to_string(dir.join("offline0.toml")).unwrap().replace("min_size = 100\n", "min_size = 10\ncapacity = 64\n").replace("name = \"offline0\"", "name = \"cut\"");
    let path = dir.join("cut.toml");
    std::fs::write(&path, merge_sections(&cut)).unwrap();
    let out = Command::new(TCL).args(["launch", path.to_str().unwrap(), "--quiet"]).output().unwrap();
    let all = format!("{}{}", String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(!out.status.success(), "{all}");
    assert!(all.contains("more than replay.capacity = 64") && all.contains("raise replay.capacity to at least"), "{all}");
    assert!(run_dirs(&dir, "cut").is_empty(), "a refused launch made a run directory");
}

/// Joins repeated `[section]` blocks of a TOML text into the first one.
fn merge_sections(text: &str) -> String {
    let mut order: Vec<String> = Vec::new();
    let mut body: std::collections::HashMap<String, String> = Default::default();
    let mut cur = String::new();
    for line in text.lines() {
        if line.starts_with('[') {
            cur = line.to_string();
            if !order.contains(&cur) {
                order.push(cur.clone());
            }
            continue;
        }
        body.entry(cur.clone()).or_default().push_str(&format!("{line}\n"));
    }
    order.iter().map(|s| format!("{s}\n{}", body.get(s).cloned().unwrap_or_default())).collect()
}

#[test]
fn killed_actor_replay_and_learner_are_restarted_and_training_goes_on() {
    let dir = temp_dir("fault");
    let cfg = small_config(&dir, "fault", 100_000);
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "fault"));
    let key = run.to_string_lossy().into_owned();
    wait_for("progress", Duration::from_secs(120), || progress(&run).is_some_and(|(s, v)| s >= 600 && v >= 2));
    // kill -9 an actor: restarted, training continues.
    let victim = pids_with(&key, "--actor 1");
    assert_eq!(victim.len(), 1);
    kill(victim[0], libc::SIGKILL);
    wait_for("actor restart", Duration::from_secs(30), || pids_with(&key, "--actor 1").iter().any(|p| *p != victim[0]));
    let (s0, _) = wait_some("a metrics row", Duration::from_secs(10), || progress(&run));
    wait_for("progress after the actor crash", Duration::from_secs(60), || progress(&run).is_some_and(|(s, _)| s > s0 + 200));
    // kill -9 the replay: restarted from its checkpoint.
    wait_for("a replay checkpoint", Duration::from_secs(30), || run.join("checkpoints/replay.ckpt").exists());
    let replay = pids_with(&key, " replay ");
    assert_eq!(replay.len(), 1);
    kill(replay[0], libc::SIGKILL);
    wait_for("replay restart", Duration::from_secs(30), || pids_with(&key, " replay ").iter().any(|p| *p != replay[0]));
    wait_for("replay restored", Duration::from_secs(30), || std::fs::read_to_string(run.join("logs/replay.log")).unwrap_or_default().contains("restored"));
    let (s1, v1) = wait_some("a metrics row", Duration::from_secs(10), || progress(&run));
    wait_for("progress after the replay crash", Duration::from_secs(90), || progress(&run).is_some_and(|(s, v)| s > s1 + 200 && v > v1));
    // kill -9 the learner: restarted from its checkpoint, and its snapshots
    // (versions above all it published before) are adopted again.
    wait_for("a learner checkpoint", Duration::from_secs(30), || run.join("checkpoints/learner.toml").exists());
    let learner = pids_with(&key, " learner ");
    assert_eq!(learner.len(), 1);
    // Every version the learner published is below the end of the block it
    // reserved (checkpoints/versions); its successor starts there.
    let reserved = |run: &Path| std::fs::read_to_string(run.join("checkpoints/versions")).ok()?.trim().parse::<u64>().ok();
    let end = wait_some("reserved versions", Duration::from_secs(10), || reserved(&run));
    kill(learner[0], libc::SIGKILL);
    wait_for("learner restart", Duration::from_secs(30), || pids_with(&key, " learner ").iter().any(|p| *p != learner[0]));
    wait_for("learner restored", Duration::from_secs(30), || {
        std::fs::read_to_string(run.join("logs/learner.log")).unwrap_or_default().contains("learner: restored")
    });
    wait_for("a snapshot of the restarted learner adopted", Duration::from_secs(90), || {
        adopted_versions(&run, 0).into_iter().max().unwrap_or(0) >= end
    });
    kill(l.0.id() as i32, libc::SIGINT);
    assert!(l.0.wait().unwrap().success());
    assert!(pids_with(&key, "--run-id").is_empty(), "children left behind");
}

#[test]
fn a_replay_killed_twice_mid_run_loses_and_doubles_no_transition() {
    let dir = temp_dir("nolose");
    // Kills at 900 and 1800 counted steps, well before the end: counts
    // trail the actors by what the replay has not yet made durable.
    let cfg = small_config(&dir, "nolose", 5000);
    // Checkpoints (and new log generations) every 0.2 s: a kill lands
    // anywhere between log appends, fsyncs, checkpoints and rotations.
    let text = std::fs::read_to_string(&cfg).unwrap().replace("checkpoint_every_s = 0.5", "checkpoint_every_s = 0.2");
    std::fs::write(&cfg, text).unwrap();
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "nolose"));
    let key = run.to_string_lossy().into_owned();
    for k in 1..=2u64 {
        wait_for("progress", Duration::from_secs(120), || progress(&run).is_some_and(|(s, _)| s >= 900 * k));
        let replay = pids_with(&key, " replay ");
        assert_eq!(replay.len(), 1);
        kill(replay[0], libc::SIGKILL);
        wait_for("replay restart", Duration::from_secs(30), || pids_with(&key, " replay ").iter().any(|p| *p != replay[0]));
    }
    assert!(l.0.wait().unwrap().success());
    let progress = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    let steps: u64 = progress.lines().find_map(|l| l.strip_prefix("env_steps = ")).unwrap().parse().unwrap();
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    // Every counted env step stored, each episode's final observation too
    // (an actor may store a step more than it counted), and nothing twice:
    // no stream break, no transition stored twice.
    let real: Vec<usize> = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & proto::wire::flags::FINAL_OBS == 0).collect();
    assert!(real.len() as u64 >= steps && real.len() as u64 <= steps + 2, "{} transitions stored for {steps} env steps", real.len());
    assert_eq!(r.store.breaks(), 0, "a lost or doubled step breaks its stream");
    assert_stored_once(&r.store, &real);
    let log = std::fs::read_to_string(run.join("logs/replay.log")).unwrap();
    // (A replay killed before its first fsync restored nothing and says nothing.)
    let restores = log.matches("the insert log restored").count();
    assert!(restores >= 1 && log.matches("; 0 lost;").count() == restores, "{log}");
}

#[test]
fn a_run_stopped_while_the_replay_paces_its_actors_counts_and_stores_every_step() {
    // A learner slower than the actors and a rate limit one insert wide:
    // the actors run a replay buffer's depth ahead of what is stored. At
    // the stop the replay takes that backlog limiter aside; paced to the
    // learner, the actors' flush outlived their grace, and the run stored
    // steps it never counted (200 counted, 1,520 stored, before).
    let dir = temp_dir("paced");
    let cfg = small_config(&dir, "paced", 100_000);
    let text = std::fs::read_to_string(&cfg).unwrap().replace("spi_tolerance = 2000", "spi_tolerance = 2048").replace("batch_size = 8\nl1 = 4\nl2 = 4\nhidden = 32", "batch_size = 64\nl1 = 16\nl2 = 16\nhidden = 256").replace("updates_per_step = 0.25", "updates_per_step = 1.0");
    assert!(text.contains("hidden = 256") && text.contains("spi_tolerance = 2048"), "{text}");
    std::fs::write(&cfg, text).unwrap();
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "paced"));
    let key = run.to_string_lossy().into_owned();
    wait_for("the learner training", Duration::from_secs(120), || updates(&run).is_some_and(|u| u >= 20));
    kill(l.0.id() as i32, libc::SIGINT);
    assert!(l.0.wait().unwrap().success());
    assert!(pids_with(&key, "--run-id").is_empty(), "children left behind");
    for a in 0..2 {
        let log = std::fs::read_to_string(run.join(format!("logs/actor-{a}.log"))).unwrap();
        assert!(log.contains(" env steps, ") && !log.contains("error"), "actor {a} did not finish its flush: {log}");
    }
    let progress = std::fs::read_to_string(run.join("progress.toml")).unwrap();
    let steps: u64 = progress.lines().find_map(|l| l.strip_prefix("env_steps = ")).unwrap().parse().unwrap();
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    let finals = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & proto::wire::flags::FINAL_OBS != 0).count() as u64;
    assert!(steps > 400, "{steps} env steps");
    assert_eq!(r.store.len() as u64, steps + finals, "{steps} env steps counted, {finals} final observations");
    assert_eq!(r.store.breaks(), 0);
}

#[test]
fn a_launcher_killed_9_leaves_every_sent_transition_stored_once() {
    // Its children all get SIGTERM at once (PDEATHSIG): the replay keeps
    // taking the stopping actors' frames until they have left.
    let dir = temp_dir("orphan");
    let cfg = small_config(&dir, "orphan", 100_000);
    let mut l = launch(&[cfg.to_str().unwrap()]);
    let run = wait_some("the run directory", Duration::from_secs(60), || run_dir(&dir, "orphan"));
    let key = run.to_string_lossy().into_owned();
    wait_for("progress", Duration::from_secs(120), || progress(&run).is_some_and(|(s, _)| s >= 700));
    kill(l.0.id() as i32, libc::SIGKILL);
    l.0.wait().unwrap();
    wait_for("every child gone", Duration::from_secs(60), || pids_with(&key, "--run-id").is_empty());
    let mut steps = 0u64;
    for a in 0..2 {
        let log = std::fs::read_to_string(run.join(format!("logs/actor-{a}.log"))).unwrap();
        let line = log.lines().rfind(|l| l.contains(" env steps, ")).unwrap_or_else(|| panic!("actor {a} did not finish: {log}"));
        steps += line.split_whitespace().nth(2).unwrap().parse::<u64>().unwrap();
    }
    let r = replay::checkpoint::load(&run.join("checkpoints/replay.ckpt"), None, None).unwrap();
    let finals = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & proto::wire::flags::FINAL_OBS != 0).count() as u64;
    assert_eq!(r.store.len() as u64, steps + finals, "{steps} env steps, {finals} finals");
    assert_eq!(r.store.breaks(), 0);
}

#[test]
fn a_hardware_actor_trains_beside_a_native_one() {
    let dir = temp_dir("exec");
    let cfg = small_config(&dir, "exec", 1200);
    let driver = Path::new(env!("CARGO_MANIFEST_DIR")).join("../actor/py/robot_driver.py");
    let text = std::fs::read_to_string(&cfg)
        .unwrap()
        .replace("actors = 2\n", &format!("actors = 1\nexec_actors = [\"python3 {}\"]\n", driver.display()));
    std::fs::write(&cfg, text).unwrap();
    let out = Command::new(TCL).args(["launch", cfg.to_str().unwrap(), "--quiet"]).output().unwrap();
    assert!(out.status.success(), "launch failed: {}", String::from_utf8_lossy(&out.stderr));
    let run = run_dir(&dir, "exec").unwrap();
    let exec_out = std::fs::read_to_string(run.join("logs/actor-1.out")).unwrap();
    assert!(exec_out.lines().filter(|l| l.starts_with("episode")).count() >= 2, "{exec_out}");
    assert!(!adopted_versions(&run, 1).is_empty(), "the hardware actor did not adopt a snapshot");
    let log = std::fs::read_to_string(run.join("logs/actor-1.log")).unwrap();
    assert!(log.contains("exec:python3"), "{log}");
    // Transitions of both actors reached the replay: two streams in its final checkpoint.
    let info = Command::new(TCL).args(["replay", "info"]).arg(run.join("checkpoints/replay.ckpt")).output().unwrap();
    let info = String::from_utf8_lossy(&info.stdout);
    assert!(info.contains("streams: 2"), "{info}");
}

#[test]
fn pen_touch_trains_end_to_end_and_its_memory_is_probed_for_the_pose() {
    // The tactile hand in actor processes (MuJoCo), obs 51 / action 24
    // through replay and learner, then the latent probe on the object pose.
    let dir = temp_dir("pen");
    let cfg = small_config_of(&dir, "pen", 600, "pen-touch");
    let out = Command::new(TCL).args(["launch", cfg.to_str().unwrap(), "--quiet"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "pen-touch run failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("eval: return"), "{stdout}");
    let run = run_dir(&dir, "pen").unwrap();
    assert!(progress(&run).is_some_and(|(s, v)| s >= 600 && v >= 1), "{:?}", progress(&run));
    let csv = dir.join("probe.csv");
    let out = Command::new(TCL)
        .args(["probe", run.to_str().unwrap(), "--train-steps", "300", "--test-steps", "200", "--epochs", "2", "--hidden", "16", "--eval-episodes", "2", "--csv", csv.to_str().unwrap()])
        .output()
        .unwrap();
    assert!(out.status.success(), "probe failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&csv).unwrap();
    let head = text.lines().next().unwrap();
    assert!(head.contains("r2_object_position") && head.contains("r2_object_quat"), "{head}");
    // Three rows (memory, untrained memory, observation) of 16 pose and
    // velocity components each, and the mean.
    assert_eq!(text.lines().count(), 1 + 3, "{text}");
    assert!(text.lines().skip(1).all(|r| r.split(',').count() == 5 + 16 + 1), "{text}");
    // The unseen-object table: the trained pen first, then each object once.
    let out = Command::new(TCL).args(["eval", run.to_str().unwrap(), "--objects", "hammer,pen,cylinder-small", "--episodes", "2"]).output().unwrap();
    assert!(out.status.success(), "eval --objects failed: {}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(run.join("objects.csv")).unwrap();
    let objects: Vec<&str> = csv.lines().skip(1).map(|l| l.split(',').next().unwrap()).collect();
    assert_eq!(objects, ["pen", "hammer", "cylinder-small"], "{csv}");
    assert!(csv.lines().nth(1).unwrap().starts_with("pen,true,2,"), "{csv}");
    assert!(std::fs::read_to_string(run.join("objects.md")).unwrap().contains("| hammer | no | 2 |"));
}

#[test]
fn a_sweep_runs_its_grid_writes_results_and_skips_finished_runs() {
    let dir = temp_dir("sweep");
    let cfg = small_config(&dir, "base", 600);
    let spec = |algos: &str| {
        let p = dir.join("spec.toml");
        std::fs::write(&p, format!("name = \"grid\"\nalgos = [{algos}]\nseeds = [3]\nset = [\"learner.hidden=24\"]\n[configs]\npendulum-p = \"{}\"\n", cfg.display())).unwrap();
        p
    };
    let out_dir = dir.join("grid");
    let sweep = |spec: &Path| Command::new(TCL).args(["sweep", spec.to_str().unwrap(), "--jobs", "2", "--out", out_dir.to_str().unwrap()]).output().unwrap();
    // An unknown algorithm is refused before anything starts, naming the key.
    let out = sweep(&spec("\"td3\", \"sac9\""));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("learner.algo") && err.contains("td3-tcl"), "{err}");
    assert!(!out_dir.exists(), "a refused sweep made its directory");
    // So is one whose offline cells lack their dataset: each such cell is named.
    let p = dir.join("offline.toml");
    let sets = r#"set = ["env.actors=0", "learner.max_updates=10", "replay.dataset=\"no-such.tclr\""]"#;
    std::fs::write(&p, format!("name = \"grid\"\nalgos = [\"td3-bc\", \"sac-bc\"]\nseeds = [3]\n{sets}\n[configs]\npendulum-p = \"{}\"\n", cfg.display())).unwrap();
    let out = sweep(&p);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("pendulum-p-td3-bc-seed3") && err.contains("pendulum-p-sac-bc-seed3") && err.contains("replay.dataset"), "{err}");
    assert!(!out_dir.exists(), "a sweep refused for a missing dataset made its directory");
    // Two cells side by side.
    let spec = spec("\"td3-tcl\", \"td3\"");
    let out = sweep(&spec);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "sweep failed: {stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(out_dir.join("results.csv")).unwrap();
    let rows: Vec<&str> = csv.lines().skip(1).collect();
    assert_eq!(rows.len(), 2, "{csv}");
    for (row, algo) in rows.iter().zip(["td3-tcl", "td3"]) {
        assert!(row.starts_with(&format!("pendulum-p,{algo},,3,\"learner.hidden=24\",")), "{row}");
        let steps: u64 = row.split(',').nth(5).unwrap().parse().unwrap();
        assert!(steps >= 600, "{row}");
        assert!(row.contains("return>=-200:"), "{row}");
    }
    let md = std::fs::read_to_string(out_dir.join("results.md")).unwrap();
    assert!(md.contains("| pendulum-p | td3 | - | 1 |") && md.contains("| pendulum-p | td3-tcl | - | 1 |"), "{md}");
    // Run again: nothing is redone.
    let t = std::time::Instant::now();
    let out = sweep(&spec);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.matches("finished, skipped").count() == 2 && stdout.contains("0 to do"), "{stdout}");
    assert!(t.elapsed() < Duration::from_secs(10), "a finished sweep took {:?}", t.elapsed());
    // One panel for the task, a curve per algorithm.
    let svg = dir.join("grid.svg");
    let out = Command::new(TCL).args(["plot", out_dir.to_str().unwrap(), "--out", svg.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "plot failed: {}", String::from_utf8_lossy(&out.stderr));
    let text = std::fs::read_to_string(&svg).unwrap();
    let lines: Vec<&str> = text.lines().map(str::trim).collect();
    assert!(lines.contains(&"pendulum-p: evaluation return, 600 env steps") && lines.contains(&"td3") && lines.contains(&"td3-tcl"), "{}", &text[..text.len().min(2000)]);
    // Each cell's curve is kept beside the results (what git holds), the
    // same as its run's; a clone without runs/ draws the same figure.
    for algo in ["td3-tcl", "td3"] {
        let kept = out_dir.join(format!("curves/pendulum-p-{algo}-seed3"));
        let run = run_dir(&out_dir.join("runs"), &format!("pendulum-p-{algo}-seed3")).unwrap();
        for f in ["config.toml", "eval.csv", "progress.toml", "final_eval.toml"] {
            assert_eq!(std::fs::read(kept.join(f)).unwrap(), std::fs::read(run.join(f)).unwrap(), "{algo}: {f}");
        }
        // And its policy, the run's last acting snapshot.
        assert_eq!(std::fs::read(kept.join("acting.bin")).unwrap(), std::fs::read(run.join("checkpoints/acting.bin")).unwrap(), "{algo}: acting.bin");
    }
    let evaluated = |target: &Path| {
        let out = Command::new(TCL).args(["eval", target.to_str().unwrap(), "--episodes", "2"]).output().unwrap();
        assert!(out.status.success(), "eval {} failed: {}", target.display(), String::from_utf8_lossy(&out.stderr));
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let from_run = evaluated(&run_dir(&out_dir.join("runs"), "pendulum-p-td3-tcl-seed3").unwrap());
    std::fs::remove_dir_all(out_dir.join("runs")).unwrap();
    let out = Command::new(TCL).args(["plot", out_dir.to_str().unwrap(), "--out", svg.to_str().unwrap()]).output().unwrap();
    assert!(out.status.success(), "plot without runs failed: {}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read_to_string(&svg).unwrap(), text, "the kept curves draw the same figure");
    // The kept policy evaluates as its run did.
    assert_eq!(evaluated(&out_dir.join("curves/pendulum-p-td3-tcl-seed3")), from_run, "the kept policy is not the run's");
    // A cell without its policy (kept before policies were) is refused, saying so.
    let bare = dir.join("bare-cell");
    std::fs::create_dir_all(&bare).unwrap();
    for f in ["config.toml", "progress.toml"] {
        std::fs::copy(out_dir.join("curves/pendulum-p-td3-seed3").join(f), bare.join(f)).unwrap();
    }
    let out = Command::new(TCL).args(["eval", bare.to_str().unwrap()]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("sweep cell with its policy"), "{err}");
    // An offline sweep from a dataset the kept policy collects; collected
    // again under the same name, its finished cell runs again.
    let data = dir.join("collected.tclr");
    let collect = |noise: &str| {
        let o = Command::new(TCL).args(["collect", out_dir.join("curves/pendulum-p-td3-tcl-seed3").to_str().unwrap(), "--steps", "300", "--noise", noise, "--out", data.to_str().unwrap()]).output().unwrap();
        assert!(o.status.success(), "collect from the kept policy: {}", String::from_utf8_lossy(&o.stderr));
    };
    collect("0.1");
    let offline = dir.join("offline-data.toml");
    let sets = format!(r#"set = ["env.actors=0", "learner.max_updates=10", "replay.dataset=\"{}\""]"#, data.display());
    std::fs::write(&offline, format!("name = \"offline\"\nalgos = [\"td3-bc\"]\nseeds = [3]\n{sets}\n[configs]\npendulum-p = \"{}\"\n", cfg.display())).unwrap();
    let offline_sweep = || {
        let o = Command::new(TCL).args(["sweep", offline.to_str().unwrap(), "--jobs", "1", "--out", dir.join("offline").to_str().unwrap()]).output().unwrap();
        let text = format!("{}{}", String::from_utf8_lossy(&o.stdout), String::from_utf8_lossy(&o.stderr));
        assert!(o.status.success(), "offline sweep failed: {text}");
        text
    };
    let first = offline_sweep();
    assert!(first.contains("1 to do"), "{first}");
    let same = offline_sweep();
    assert!(same.contains("finished, skipped") && same.contains("0 to do"), "{same}");
    collect("0.6");
    let other = offline_sweep();
    assert!(other.contains("contents of replay.dataset") && other.contains("runs again") && other.contains("1 to do"), "{other}");
    // The base config changes (both cells would run again) to one whose
    // dataset is not there: refused, with the results and curves kept.
    let base = std::fs::read_to_string(&cfg).unwrap();
    std::fs::write(&cfg, base.replace("[replay]\n", "[replay]\ndataset = \"no-such.tclr\"\n")).unwrap();
    let (csv_before, kept_before) = (std::fs::read(out_dir.join("results.csv")).unwrap(), std::fs::read(out_dir.join("curves/pendulum-p-td3-seed3/eval.csv")).unwrap());
    let out = sweep(&spec);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success() && err.contains("nothing started") && err.contains("no-such.tclr"), "{err}");
    assert_eq!(std::fs::read(out_dir.join("results.csv")).unwrap(), csv_before, "a refused sweep changed results.csv");
    assert_eq!(std::fs::read(out_dir.join("curves/pendulum-p-td3-seed3/eval.csv")).unwrap(), kept_before, "a refused sweep lost a kept curve");
}

#[test]
fn two_sweeps_at_once_do_not_collide_and_a_stopped_sweep_finishes_what_it_left() {
    let dir = temp_dir("two-sweeps");
    let cfg = small_config(&dir, "base", 2500);
    let spec = |name: &str, algo: &str, seeds: &str| {
        let p = dir.join(format!("{name}.toml"));
        std::fs::write(&p, format!("name = \"{name}\"\nalgos = [\"{algo}\"]\nseeds = [{seeds}]\n[configs]\npendulum-p = \"{}\"\n", cfg.display())).unwrap();
        p
    };
    let (spec_a, spec_b) = (spec("a", "td3-tcl", "1, 2"), spec("b", "td3", "1"));
    let sweep = |spec: &Path, name: &str| {
        let mut c = Command::new(TCL);
        c.args(["sweep", spec.to_str().unwrap(), "--jobs", "1", "--out", dir.join(name).to_str().unwrap()]);
        c
    };
    let a = sweep(&spec_a, "a").stdout(std::process::Stdio::piped()).spawn().unwrap();
    // Sweep b's stdout is closed at once (a terminal gone): it goes on.
    let mut b = sweep(&spec_b, "b").stdout(std::process::Stdio::piped()).spawn().unwrap();
    drop(b.stdout.take());
    // Stop sweep a while its second cell runs.
    let runs_a = dir.join("a/runs");
    let second = wait_some("sweep a's second cell to run", Duration::from_secs(120), || {
        let runs = if runs_a.is_dir() { run_dirs(&runs_a, "pendulum-p-td3-tcl-seed2") } else { vec![] };
        runs.into_iter().find(|r| progress(r).is_some_and(|(s, _)| s > 0))
    });
    kill(a.id() as i32, libc::SIGTERM);
    let out = a.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.contains("tcl sweep: stopped; run it again to resume"), "{stdout}");
    let done_b = b.wait().unwrap();
    assert!(done_b.success(), "sweep b, without its stdout, beside sweep a: {done_b}");
    assert_eq!(std::fs::read_to_string(dir.join("b/results.csv")).unwrap().lines().count(), 2);
    // A second sweep of a directory another holds is refused before it
    // touches anything.
    {
        let _held = proto::transport::RoleLock::at(&dir.join("a/.sweep.lock"), "a test").unwrap();
        let csv_before = std::fs::read(dir.join("a/results.csv")).unwrap();
        let out = sweep(&spec_a, "a").output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success() && err.contains("sweep directory"), "{err}");
        assert_eq!(std::fs::read(dir.join("a/results.csv")).unwrap(), csv_before);
        assert_eq!(run_dirs(&runs_a, "pendulum-p-td3-tcl-seed2"), vec![second.clone()], "nothing started");
    }
    // The stopped cell kept its run beside its curve (what git holds); its
    // run directory gone, as on a fresh clone, the sweep puts it back.
    let kept_run = dir.join("a/curves/pendulum-p-td3-tcl-seed2/run").join(second.file_name().unwrap());
    assert!(kept_run.join("checkpoints/replay.ckpt").is_file() && kept_run.join("checkpoints/learner.toml").is_file(), "no kept run in {}", kept_run.display());
    assert!(!kept_run.join("logs").exists(), "logs are not kept");
    let (steps_at_stop, _) = progress(&second).unwrap();
    let eval_at_stop = std::fs::read_to_string(second.join("eval.csv")).unwrap();
    std::fs::remove_dir_all(&second).unwrap();
    // Run again: the finished cell is skipped, the stopped one resumed in
    // its own run directory, and both end recorded with their curves.
    let out = sweep(&spec_a, "a").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("[1/2] pendulum-p-td3-tcl-seed1: finished, skipped") && stdout.contains("[2/2] pendulum-p-td3-tcl-seed2: resumed"), "{stdout}");
    assert!(stdout.contains("pendulum-p-td3-tcl-seed2: its stopped run is back from its kept copy"), "{stdout}");
    assert_eq!(run_dirs(&runs_a, "pendulum-p-td3-tcl-seed2"), vec![second.clone()], "resumed, not started again");
    assert!(progress(&second).is_some_and(|(s, _)| s >= 2500), "the resumed cell reached its budget");
    // Its curve goes on from where it stopped, and, finished, it keeps no run.
    assert!(std::fs::read_to_string(second.join("eval.csv")).unwrap().starts_with(&eval_at_stop), "the resumed curve does not begin with the stopped one");
    assert!(steps_at_stop > 0, "stopped before it stepped");
    assert!(!dir.join("a/curves/pendulum-p-td3-tcl-seed2/run").exists(), "a finished cell's kept run stays");
    // From the kept checkpoints, not from zero: the replay and the learner say so
    // (the restored run has fresh logs).
    let log = |p: &str| std::fs::read_to_string(second.join("logs").join(p)).unwrap_or_default();
    assert!(log("replay.log").contains("replay: restored") && !log("replay.log").contains("restored 0 transitions"), "{}", log("replay.log"));
    let learner = log("learner.log") + &log("learner.out");
    assert!(learner.contains("restored at"), "{learner}");
    let rows = std::fs::read_to_string(dir.join("a/results.csv")).unwrap();
    assert_eq!(rows.lines().count(), 3, "{rows}");
    for cell in ["pendulum-p-td3-tcl-seed1", "pendulum-p-td3-tcl-seed2"] {
        let kept = std::fs::read_to_string(dir.join("a/curves").join(cell).join("progress.toml")).unwrap();
        assert!(kept.contains("finished = true"), "{cell}: {kept}");
    }
    // Sweep b with its budget raised: its finished cell goes on from its run
    // to the new budget, in the same run directory, and its row follows.
    let raised = dir.join("b-raised.toml");
    std::fs::write(&raised, std::fs::read_to_string(&spec_b).unwrap().replace("seeds = [1]\n", "seeds = [1]\nset = [\"actor.total_env_steps=3000\"]\n")).unwrap();
    let out = sweep(&raised, "b").output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("its budget was raised (actor.total_env_steps 2500 -> 3000); goes on from its run") && stdout.contains("resumed"), "{stdout}");
    let runs_b = run_dirs(&dir.join("b/runs"), "pendulum-p");
    assert_eq!(runs_b.len(), 1, "went on in its run, not a new one: {runs_b:?}");
    assert!(progress(&runs_b[0]).is_some_and(|(s, _)| s >= 3000), "the raised cell reached its new budget");
    let row = std::fs::read_to_string(dir.join("b/results.csv")).unwrap().lines().nth(1).unwrap().to_string();
    let steps: u64 = row.split(',').nth(5).unwrap().parse().unwrap();
    assert!(steps >= 3000 && row.contains("actor.total_env_steps=3000"), "{row}");
    // The two sweeps' runs: each its own directory and shared-memory namespace.
    let mut ids: Vec<String> = run_dirs(&runs_a, "pendulum-p").iter().chain(&run_dirs(&dir.join("b/runs"), "pendulum-p")).map(|r| run_id_of(r)).collect();
    assert_eq!(ids.len(), 3);
    ids.sort();
    ids.dedup();
    assert_eq!(ids.len(), 3, "three runs, three namespaces");
}

#[test]
fn a_sweep_whose_binary_is_replaced_while_it_runs_goes_on_with_its_own_build() {
    let dir = temp_dir("rebuilt");
    let cfg = small_config(&dir, "base", 400);
    let spec = dir.join("spec.toml");
    std::fs::write(&spec, format!("name = \"rebuilt\"\nalgos = [\"td3\"]\nseeds = [1, 2]\n[configs]\npendulum-p = \"{}\"\n", cfg.display())).unwrap();
    // A copy of the binary, whose file the test replaces as a rebuild does.
    let exe = dir.join("tcl");
    std::fs::copy(TCL, &exe).unwrap();
    let out_dir = dir.join("out");
    let sweep = Command::new(&exe)
        .args(["sweep", spec.to_str().unwrap(), "--jobs", "1", "--out", out_dir.to_str().unwrap()])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    wait_some("the first cell's run", Duration::from_secs(60), || run_dir(&out_dir.join("runs"), "pendulum-p-td3-seed1"));
    // The rebuild: another file at the path (the old one unlinked), here one
    // that fails. The second cell, and any process started after, must not run it.
    let next = dir.join("tcl.next");
    std::fs::write(&next, "#!/bin/sh\nexit 3\n").unwrap();
    std::fs::set_permissions(&next, std::os::unix::fs::PermissionsExt::from_mode(0o755)).unwrap();
    std::fs::rename(&next, &exe).unwrap();
    let out = sweep.wait_with_output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success() && stdout.contains("2 of 2 runs finished"), "{stdout}\n{}", String::from_utf8_lossy(&out.stderr));
    assert_eq!(std::fs::read_to_string(out_dir.join("results.csv")).unwrap().lines().count(), 3);
}

#[test]
fn a_robot_log_exports_without_its_cut_steps_and_trains_offline() {
    // A simulated hook-pull-tab robot behind the plug-in boundary whose
    // driver faults on every 37th step: the actor cuts each episode there
    // (the step never happened) and safe-stops. The buffer, exported, is
    // the robot's log with no cut step in it, and an offline learner trains
    // from it.
    let dir = temp_dir("robot-log");
    let cfg = small_config_of(&dir, "robot", 1500, "hook-pull-tab-touch");
    let driver = format!("{TCL} env driver --task hook-pull-tab-touch --error-every 37");
    let text = std::fs::read_to_string(&cfg).unwrap().replace("actors = 2\n", &format!("actors = 0\nexec_actors = [\"{driver}\"]\n")).replace("eval_every = 400", "eval_every = 0");
    std::fs::write(&cfg, text).unwrap();
    let out = Command::new(TCL).args(["launch", cfg.to_str().unwrap(), "--quiet"]).output().unwrap();
    assert!(out.status.success(), "robot run failed: {}", String::from_utf8_lossy(&out.stderr));
    let run = run_dir(&dir, "robot").unwrap();
    // The driver's stderr is in its actor's log.
    let driver_log = std::fs::read_to_string(run.join("logs/actor-0.log")).unwrap();
    let tally = driver_log.lines().rfind(|l| l.contains("tcl env driver:")).unwrap_or_else(|| panic!("{driver_log}"));
    let n = |word: &str| -> u64 {
        let words: Vec<&str> = tally.split([' ', ',']).filter(|w| !w.is_empty()).collect();
        words.iter().position(|w| *w == word).map(|i| words[i - 1].parse().unwrap()).unwrap_or_else(|| panic!("{tally}"))
    };
    let (steps, faults, stops) = (n("steps"), n("faults"), n("safe"));
    assert!(faults >= 30 && stops >= faults, "every fault is followed by a safe stop: {tally}");
    let ckpt = run.join("checkpoints/replay.ckpt");
    let dataset = dir.join("robot.tclr");
    let o = Command::new(TCL).args(["replay", "export"]).arg(&ckpt).arg(&dataset).output().unwrap();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r = replay::checkpoint::load(&dataset, None, None).unwrap();
    let finals = (0..r.store.len()).filter(|&s| r.store.step_at(s).1 & proto::wire::flags::FINAL_OBS != 0).count() as u64;
    assert_eq!(r.store.len() as u64 - finals, steps, "every step the driver completed, and none it refused ({tally})");
    assert!(finals >= faults, "each cut episode closes with its last real observation");
    // Offline TD3+BC+TCL from the robot's log.
    let offline = std::fs::read_to_string(&cfg).unwrap().replace(&format!("actors = 0\nexec_actors = [\"{driver}\"]\n"), "actors = 0\n").replace("name = \"robot\"", "name = \"from-log\"")
        + &format!("\n[replay]\ndataset = \"{}\"\n", dataset.display());
    let offline = merge_sections(&offline.replace("[learner]\n", "[learner]\nalgo = \"td3-bc-tcl\"\nmax_updates = 40\n"));
    let path = dir.join("from-log.toml");
    std::fs::write(&path, offline).unwrap();
    let out = Command::new(TCL).args(["launch", path.to_str().unwrap(), "--quiet"]).output().unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "offline run failed: {}", String::from_utf8_lossy(&out.stderr));
    assert!(stdout.contains("40 updates"), "{stdout}");
}
