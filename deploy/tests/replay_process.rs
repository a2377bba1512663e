//! `tcl replay` as a real process: ingest from this test (acting as an
//! actor over shared memory), serve batches to it (acting as the learner),
//! survive kill -9 through its insert log and checkpoint without losing or
//! doubling a transition, stop cleanly on SIGTERM.

mod common;

use common::{kill, wait_for, Proc, TCL};
use proto::transport::{Sizing, Transport};
use proto::wire::{flags, BatchArray, BatchLayout, TransitionHeader};
use proto::Config;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn scrape(port: u16, name: &str) -> Option<f64> {
    common::metric(&common::scrape(port)?, name)
}

fn config(dir: &Path) -> (PathBuf, Config) {
    // No periodic checkpoint before the kills: what survives is the log's.
    let text = "[env]\ntask = \"pendulum-p\"\nactors = 1\n\
                [replay]\ncapacity = 100000\nmin_size = 50\ncheckpoint_every_s = 1000\nprefetch = 2\n\
                [learner]\nbatch_size = 8\nl1 = 4\nl2 = 4\n";
    let p = dir.join("c.toml");
    std::fs::write(&p, text).unwrap();
    (p.clone(), Config::from_file(&p).unwrap())
}

fn start(cfg: &Path, run: &str, ckpt: &Path, port: u16) -> Proc {
    Proc(
        Command::new(TCL)
            .args(["replay", "--config", cfg.to_str().unwrap(), "--run-id", run, "--checkpoint", ckpt.to_str().unwrap()])
            .args(["--metrics-port", &port.to_string()])
            .spawn()
            .unwrap(),
    )
}

/// Sends `episodes` episodes of `len` steps (plus final observations);
/// obs = [episode, step], action = [step / 10].
fn send_episodes(tx: &proto::transport::TransitionSender, episodes: std::ops::Range<u64>, len: u64) -> u64 {
    let mut n = 0;
    for ep in episodes {
        for step in 0..=len {
            let mut f = if step == 0 { flags::FIRST } else { 0 };
            if step + 1 == len {
                f |= flags::TRUNCATED;
            }
            if step == len {
                f = flags::FINAL_OBS;
            }
            let h = TransitionHeader { episode: ep, step, flags: f, reward: -(step as f32), ..Default::default() };
            // A stall (replay not attached yet, or busy) delivered nothing: retry.
            let end = Instant::now() + Duration::from_secs(60);
            loop {
                match tx.send(h, &[ep as f32, step as f32], &[step as f32 / 10.0]) {
                    Ok(()) => break,
                    Err(proto::transport::TransportError::Stalled { .. }) if Instant::now() < end => continue,
                    Err(e) => panic!("send: {e}"),
                }
            }
            n += 1;
        }
        tx.notify().unwrap();
    }
    n
}

#[test]
fn replay_process_serves_batches_and_survives_kill_9() {
    let dir = std::env::temp_dir().join(format!("tcl-replay-proc-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let (cfg_path, cfg) = config(&dir);
    let run = format!("t-replay-{}", std::process::id());
    let ckpt = dir.join("replay.ckpt");
    let port = free_port();
    let mut replay = start(&cfg_path, &run, &ckpt, port);
    let t = Transport::open(&run, "test-actor", Sizing::from_config(&cfg)).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    let sent = send_episodes(&tx, 0..10, 50);
    tx.close(Duration::from_secs(20)).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();

    // The learner side: batches of 8 windows of 8 steps.
    let layout = BatchLayout { n: 8, t: 8, obs_dim: 2, act_dim: 1, state_dim: 0 };
    let mut rx = t.batch_receiver(layout, 2).unwrap();
    let mut got = 0;
    let end = Instant::now() + Duration::from_secs(20);
    while got < 5 {
        assert!(Instant::now() < end, "no batches");
        let ok = rx
            .recv_with(Duration::from_millis(200), |h, p| {
                assert_eq!(h.n, 8);
                let obs = &p[layout.range(BatchArray::Obs)];
                let mask = &p[layout.range(BatchArray::Mask)];
                for row in 0..8 {
                    let (ep, s0) = (obs[row * 16], obs[row * 16 + 1]);
                    for j in 0..8 {
                        let k = row * 8 + j;
                        if mask[k] == 1.0 {
                            assert_eq!((obs[2 * k], obs[2 * k + 1]), (ep, s0 + j as f32), "window broke its episode");
                        }
                    }
                }
            })
            .unwrap();
        got += ok.is_some() as usize;
    }
    wait_for("size metric", Duration::from_secs(10), || scrape(port, "tcl_replay_size") == Some(sent as f64));
    // kill -9 with no checkpoint written: the acknowledged transitions are in the log.
    assert!(!ckpt.exists());
    kill(replay.0.id() as i32, libc::SIGKILL);
    replay.0.wait().unwrap();
    let port2 = free_port();
    let mut replay = start(&cfg_path, &run, &ckpt, port2);
    wait_for("restored size", Duration::from_secs(20), || scrape(port2, "tcl_replay_size") == Some(sent as f64));
    // kill -9 right after a burst nobody waited on (some of it in shared
    // memory, some staged, some logged but not yet fsynced): the sender
    // resends exactly what the next replay lacks.
    let mut more = send_episodes(&tx, 10..11, 50);
    std::thread::sleep(Duration::from_millis(400));
    more += send_episodes(&tx, 11..12, 50);
    kill(replay.0.id() as i32, libc::SIGKILL);
    replay.0.wait().unwrap();
    let port3 = free_port();
    let mut replay = start(&cfg_path, &run, &ckpt, port3);
    tx.flush(Duration::from_secs(30)).unwrap();
    wait_for("every transition", Duration::from_secs(20), || scrape(port3, "tcl_replay_size") == Some((sent + more) as f64));
    // It keeps serving (the limiter is not stuck).
    let mut after = 0;
    let end = Instant::now() + Duration::from_secs(20);
    while after < 3 {
        assert!(Instant::now() < end, "no batches after restore");
        after += rx.recv_with(Duration::from_millis(200), |_, _| ()).unwrap().is_some() as usize;
    }
    // SIGTERM: clean exit with a final checkpoint holding every transition once.
    kill(replay.0.id() as i32, libc::SIGTERM);
    let st = replay.0.wait().unwrap();
    assert!(st.success(), "replay exit {st}");
    let r = replay::checkpoint::load(&ckpt, None, None).unwrap();
    let mut seen: Vec<(u64, u64)> = (0..r.store.len()).map(|slot| (r.store.obs_at(slot)[0] as u64, r.store.obs_at(slot)[1] as u64)).collect();
    seen.sort();
    let want: Vec<(u64, u64)> = (0..12).flat_map(|ep| (0..=50).map(move |step| (ep, step))).collect();
    assert_eq!(seen, want, "every (episode, step) exactly once");
}

#[test]
fn corrupt_checkpoint_is_reported_and_not_loaded() {
    let dir = std::env::temp_dir().join(format!("tcl-replay-bad-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cfg_path, _) = config(&dir);
    let ckpt = dir.join("replay.ckpt");
    std::fs::write(&ckpt, b"TCLRPLY1\x05\0\0\0\0\0\0\0garbage-garbage").unwrap();
    let out = Command::new(TCL)
        .args(["replay", "--config", cfg_path.to_str().unwrap(), "--run-id", "t-bad-ckpt", "--checkpoint", ckpt.to_str().unwrap(), "--metrics-port", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("replay.ckpt") && (err.contains("corrupt") || err.contains("truncated") || err.contains("metadata")), "{err}");
    // The file is left as it was for inspection.
    assert_eq!(std::fs::read(&ckpt).unwrap(), b"TCLRPLY1\x05\0\0\0\0\0\0\0garbage-garbage");
}
