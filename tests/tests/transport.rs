//! Multi-process tests of the iceoryx2 transport: real processes, real
//! shared memory.

use proto::test_pattern;
use proto::transport::{ParamsError, Transport};
use proto::wire::{self, flags};
use std::collections::HashMap;
use std::time::{Duration, Instant};
use tests::{test_sizing, unique_run, Peer};

const PEER: &str = env!("CARGO_BIN_EXE_transport-peer");
const OBS: usize = 51;
const ACT: usize = 24;

fn s(v: impl ToString) -> String {
    v.to_string()
}

fn send_args(run: &str, actor: u32, from: u64, to: u64, pace_us: u64) -> Vec<String> {
    vec![s("send"), s(run), s(actor), s(from), s(to), s(OBS), s(ACT), s(pace_us)]
}

/// Receives until `done(counts)` or the deadline; checks every frame
/// against the pattern and per-actor order. Returns per-actor counts.
fn receive_until(
    rx: &proto::transport::TransitionReceiver,
    next: &mut HashMap<u32, u64>,
    deadline: Duration,
    mut done: impl FnMut(&HashMap<u32, u64>) -> bool,
) {
    let end = Instant::now() + deadline;
    while !done(next) {
        assert!(Instant::now() < end, "timed out; received so far {next:?}");
        let n = rx
            .drain(
                1024,
                |f| {
                    assert!(test_pattern::pattern_matches(&f, test_pattern::PATTERN_EPISODE_LEN), "corrupt frame {:?}", f.header);
                    let want = next.entry(f.header.actor).or_insert(0);
                    assert_eq!(test_pattern::pattern_seq(&f), *want, "actor {} out of order", f.header.actor);
                    *want += 1;
                },
                |e| panic!("unexpected rejection: {e}"),
            )
            .unwrap();
        if n == 0 {
            rx.wait(Duration::from_millis(20)).unwrap();
        }
    }
    // The last drain may have filled `max` exactly: acknowledge it, so the
    // senders' close() sees every frame taken.
    rx.publish_acks().unwrap();
}

/// Starts one sender process per entry of `packs` (transitions per frame),
/// each sending pattern transitions 0..n, and checks that every transition
/// arrives exactly once, in per-actor order, with no gap.
fn every_transition_once_in_order(tag: &str, packs: &[usize], n: u64) {
    let run = unique_run(tag);
    let t = Transport::open(&run, "replay", test_sizing()).unwrap();
    let rx = t.transition_receiver((OBS as u32, ACT as u32)).unwrap();
    let mut peers: Vec<Peer> = packs
        .iter()
        .enumerate()
        .map(|(a, pack)| {
            let mut args = send_args(&run, a as u32, 0, n, 0);
            args.push(s(pack));
            Peer::spawn(PEER, &args)
        })
        .collect();
    let mut next = HashMap::new();
    let total = packs.len() as u64 * n;
    receive_until(&rx, &mut next, Duration::from_secs(120), |c| c.values().sum::<u64>() == total);
    for p in &mut peers {
        p.wait_ok();
    }
    // Nothing more arrives: exactly once.
    std::thread::sleep(Duration::from_millis(50));
    assert_eq!(rx.drain(usize::MAX, |_| {}, |_| {}).unwrap(), 0);
    assert_eq!(next.len(), packs.len());
    assert!(next.values().all(|&c| c == n), "{next:?}");
    assert_eq!(rx.gaps(), 0);
}

#[test]
fn four_publisher_processes_every_transition_once_in_order() {
    every_transition_once_in_order("four", &[1; 4], 20_000);
}

#[test]
fn packed_frames_deliver_every_transition_once_in_order() {
    // Three publishers packing 1, 7 and 64 transitions per frame.
    every_transition_once_in_order("packed", &[1, 7, 64], 10_000);
}

#[test]
fn sigkilled_publisher_blocks_no_one_and_is_cleaned_up() {
    let run = unique_run("kill");
    let t = Transport::open(&run, "replay", test_sizing()).unwrap();
    let rx = t.transition_receiver((OBS as u32, ACT as u32)).unwrap();
    let mut victim = Peer::spawn(PEER, &send_args(&run, 7, 0, u64::MAX, 200));
    assert_eq!(victim.line(), "ready");
    let mut next = HashMap::new();
    receive_until(&rx, &mut next, Duration::from_secs(30), |c| c.get(&7).copied().unwrap_or(0) >= 50);
    // SIGKILL mid-stream.
    unsafe { libc::kill(victim.0.id() as i32, libc::SIGKILL) };
    victim.0.wait().unwrap();
    // Others start and finish while the dead node is still registered.
    const N: u64 = 5_000;
    let mut peers: Vec<Peer> = (0..2).map(|a| Peer::spawn(PEER, &send_args(&run, a, 0, N, 0))).collect();
    receive_until(&rx, &mut next, Duration::from_secs(60), |c| {
        c.get(&0).copied().unwrap_or(0) == N && c.get(&1).copied().unwrap_or(0) == N
    });
    for p in &mut peers {
        p.wait_ok();
    }
    // Drain what the victim had delivered before it died; all in order.
    let _ = rx.drain(usize::MAX, |f| assert!(test_pattern::pattern_matches(&f, test_pattern::PATTERN_EPISODE_LEN)), |e| panic!("{e}"));
    // iceoryx2 may already have removed the dead node when the new peers
    // opened the service; either way nothing of it may remain.
    t.cleanup_dead_nodes();
    assert_eq!(t.dead_nodes(), 0, "a dead node's resources are left");
    assert_eq!(rx.publishers(), 0, "the dead publisher still holds its port");
    assert_eq!(rx.gaps(), 0);
}

#[test]
fn late_params_subscriber_gets_the_newest_snapshot_while_learner_idles() {
    let run = unique_run("late");
    let (len, hash) = (1000usize, 0xabcdu64);
    let mut learner = Peer::spawn(PEER, &[s("params-pub"), s(&run), s(len), s(hash), s(5), s(60_000)]);
    assert_eq!(learner.line(), "published 5");
    // The learner is now idle (only maintaining); a late actor joins.
    let t = Transport::open(&run, "actor", test_sizing()).unwrap();
    let mut sub = t.params_subscriber(len, hash).unwrap();
    let mut buf = vec![0.0; len];
    let start = Instant::now();
    let got = loop {
        if let Some(h) = sub.poll(&mut buf).unwrap() {
            break h;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "late subscriber got nothing");
        sub.wait(Duration::from_millis(20)).unwrap();
    };
    assert_eq!(got.version, 5, "must be the newest, not an older snapshot");
    assert_eq!(got.updates, 50);
    assert_eq!(buf[0], 5000.0);
    assert_eq!(buf[len - 1], (5000 + len - 1) as f32);
    // Nothing older follows.
    assert!(sub.poll(&mut buf).unwrap().is_none());
    learner.release();
    learner.wait_ok();
}

#[test]
fn snapshot_for_another_network_is_refused() {
    let run = unique_run("layout");
    let len = 64usize;
    let right = wire::layout_hash([("pi.w", &[4i64, 16][..])]);
    let wrong = wire::layout_hash([("pi.w", &[16i64, 4][..])]);
    let mut learner = Peer::spawn(PEER, &[s("params-pub"), s(&run), s(len), s(wrong), s(1), s(60_000)]);
    assert_eq!(learner.line(), "published 1");
    let t = Transport::open(&run, "actor", test_sizing()).unwrap();
    let mut sub = t.params_subscriber(len, right).unwrap();
    let mut buf = vec![7.0; len];
    let start = Instant::now();
    let err = loop {
        match sub.poll(&mut buf) {
            Err(e) => break e,
            Ok(Some(h)) => panic!("adopted a snapshot of another layout: {h:?}"),
            Ok(None) => {
                assert!(start.elapsed() < Duration::from_secs(30), "no snapshot arrived");
                sub.wait(Duration::from_millis(20)).unwrap();
            }
        }
    };
    assert!(matches!(err, ParamsError::LayoutMismatch { got, want, .. } if got == wrong && want == right));
    assert!(err.to_string().contains("another network"), "{err}");
    assert!(buf.iter().all(|&x| x == 7.0), "refused snapshot touched the buffer");
    assert_eq!(sub.version(), 0);
    learner.release();
    learner.wait_ok();
}

#[test]
fn malformed_frames_are_rejected_and_counted_good_ones_pass() {
    let run = unique_run("bad");
    let t = Transport::open(&run, "replay", test_sizing()).unwrap();
    let rx = t.transition_receiver((OBS as u32, ACT as u32)).unwrap();
    let mut peer = Peer::spawn(PEER, &[s("send-bad"), s(&run), s(3), s(OBS), s(ACT)]);
    let mut rejected: HashMap<&'static str, u32> = HashMap::new();
    let mut messages = Vec::new();
    let mut good = Vec::new();
    let end = Instant::now() + Duration::from_secs(20);
    while good.len() < 7 || rejected.values().sum::<u32>() < 7 {
        assert!(Instant::now() < end, "got {good:?} good, {rejected:?} rejected");
        let n = rx
            .drain(
                64,
                |f| good.push((f.header.step, f.header.flags & flags::FIRST)),
                |e| {
                    *rejected.entry(e.reason()).or_insert(0) += 1;
                    messages.push(e.to_string());
                },
            )
            .unwrap();
        if n == 0 {
            rx.wait(Duration::from_millis(20)).unwrap();
        }
    }
    peer.wait_ok();
    assert_eq!(good.iter().map(|g| g.0).collect::<Vec<_>>(), (0..7).collect::<Vec<_>>());
    let want: HashMap<&str, u32> = [("length", 1), ("dims", 1), ("non_finite", 3), ("flags", 1), ("wrong_run", 1)].into();
    assert_eq!(rejected, want);
    // Each names the actor; a bad transition also says which one it is.
    assert!(messages.iter().all(|m| m.starts_with("actor 3")), "{messages:?}");
    assert!(messages.iter().any(|m| m.starts_with("actor 3 env 0 episode 0 step 0 (frame 4): action[0]")), "{messages:?}");
    assert!(messages.iter().any(|m| m.contains("action[0] is not finite")), "{messages:?}");
}

/// Sends transitions `steps` (one per frame; obs = [step, 0], action = [0]).
fn send_steps(tx: &proto::transport::TransitionSender, steps: std::ops::Range<u64>) {
    for step in steps {
        let h = wire::TransitionHeader { step, ..Default::default() };
        let end = Instant::now() + Duration::from_secs(10);
        loop {
            match tx.send(h, &[step as f32, 0.0], &[0.0]) {
                Ok(()) => break,
                Err(proto::transport::TransportError::Stalled { .. }) if Instant::now() < end => tx.notify().unwrap(),
                Err(e) => panic!("send {step}: {e}"),
            }
        }
    }
    tx.notify().unwrap();
}

/// Drains until `n` transitions came: their steps, and the mark of the last.
fn take(rx: &proto::transport::TransitionReceiver, n: usize) -> (Vec<u64>, proto::transport::Mark) {
    let (mut got, mut mark) = (Vec::new(), Default::default());
    let end = Instant::now() + Duration::from_secs(10);
    while got.len() < n {
        assert!(Instant::now() < end, "got {got:?}");
        let k = rx
            .drain(
                64,
                |f| {
                    got.push(f.obs[0] as u64);
                    mark = f.mark;
                },
                |e| panic!("{e}"),
            )
            .unwrap();
        if k == 0 {
            rx.wait(Duration::from_millis(5)).unwrap();
        }
    }
    (got, mark)
}

#[test]
fn a_restarted_replay_gets_exactly_what_it_lacks_resent_in_order() {
    let run = unique_run("resend");
    let t = Transport::open(&run, "replay", test_sizing()).unwrap();
    let shape = (2, 1, 0);
    // Replay 1 takes 10 frames but makes only the first 4 durable.
    let rx = t.transition_receiver_durable(shape, &[]).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    // What the replay's loop does: hand its board to senders that attached.
    rx.publish_acks().unwrap();
    send_steps(&tx, 0..10);
    let (got, last) = take(&rx, 10);
    assert_eq!(got, (0..10).collect::<Vec<_>>());
    assert_eq!(last.next, 10);
    let sender = last.sender;
    rx.acknowledge(&[proto::transport::Mark { sender, next: 4 }]);
    rx.publish_acks().unwrap();
    assert_eq!(tx.acknowledged().unwrap(), 4);
    assert_eq!(tx.unacknowledged().0, 6, "the sender keeps what is not durable");
    drop(rx);
    // Replay 2 restored frames 0..6 (say, from its log): its board says so,
    // the sender forgets 4 and 5 and sends 6.. again, then the new ones.
    let rx = t.transition_receiver_durable(shape, &[proto::transport::Mark { sender, next: 6 }]).unwrap();
    send_steps(&tx, 10..12);
    // A sender reads the board every few frames: frames it sent before it
    // noticed the new replay are dropped there as stale, and its next send
    // (here, a send of nothing queued) sends everything again in order.
    tx.send_queued().unwrap();
    let (got, last) = take(&rx, 6);
    assert_eq!(got, (6..12).collect::<Vec<_>>(), "exactly what replay 2 lacked, in order");
    assert_eq!((rx.duplicates(), rx.gaps()), (0, 0));
    assert!(rx.stale() <= 2, "{}", rx.stale());
    assert_eq!(tx.resent() as usize, 4 + rx.stale() as usize);
    rx.acknowledge(&[last]);
    rx.publish_acks().unwrap();
    tx.flush(Duration::from_secs(5)).unwrap();
    assert_eq!(tx.unacknowledged(), (0, 0));
    drop(rx);
    // Replay 3 lost more than the sender kept (restored only 0..2): the
    // frames nobody holds are counted lost, not silently skipped, and the
    // stream goes on from the oldest frame the sender keeps.
    let rx3 = t.transition_receiver_durable(shape, &[proto::transport::Mark { sender, next: 2 }]).unwrap();
    send_steps(&tx, 12..14);
    tx.send_queued().unwrap();
    let (got, _) = take(&rx3, 2);
    assert_eq!(got, [12, 13]);
    assert_eq!((rx3.lost(), rx3.gaps()), (10, 0));
}

#[test]
fn a_full_outbox_applies_backpressure_and_drops_nothing() {
    let run = unique_run("outbox");
    let mut sizing = test_sizing();
    // Room for about 4 frames of 2 + 1 + 10 floats.
    sizing.resend_bytes = 4 * (std::mem::size_of::<wire::FrameHeader>() + 4 * 13);
    let t = Transport::open(&run, "replay", sizing).unwrap();
    let rx = t.transition_receiver_durable((2, 1, 0), &[]).unwrap();
    let tx = t.transition_sender(0, 3).unwrap();
    rx.publish_acks().unwrap();
    send_steps(&tx, 0..4);
    let h = wire::TransitionHeader { step: 4, ..Default::default() };
    match tx.send(h, &[4.0, 0.0], &[0.0]) {
        Err(proto::transport::TransportError::Stalled { .. }) => {}
        r => panic!("a full outbox must stall the sender, got {r:?}"),
    }
    let (got, last) = take(&rx, 4);
    assert_eq!(got, [0, 1, 2, 3]);
    rx.acknowledge(&[last]);
    rx.publish_acks().unwrap();
    send_steps(&tx, 4..5);
    assert_eq!(take(&rx, 1).0, [4]);
}
