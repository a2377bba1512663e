//! proto's decoders against arbitrary bytes: `transitions` frames through
//! the replay's ingest rules, and configs; a seeded sweep of random and
//! mutated frames, then the fuzz corpus (`fuzz/corpus/{frame,config}`).

use proto::rng::Rng;
use proto::wire::FrameHeader;
use std::path::Path;


/// A valid frame of `count` records of obs 3 + action 1 (as bytes).
fn frame_bytes(count: u32, seq: u64) -> Vec<u8> {
    let h = FrameHeader { run: 99, sender: 5, seq, actor: 1, count, obs_dim: 3, act_dim: 1, state_dim: 0, replay: 3, ..Default::default() };
    // SAFETY: FrameHeader is repr(C) of integers.
    let head = unsafe { std::slice::from_raw_parts((&h as *const FrameHeader).cast::<u8>(), std::mem::size_of::<FrameHeader>()) };
    let mut b = head.to_vec();
    for i in 0..count as usize * proto::wire::record_len(3, 1, 0) {
        b.extend((i as f32 * 0.25).to_le_bytes());
    }
    b
}

#[test]
fn random_and_mutated_frames_are_checked_without_a_panic() {
    let mut rng = Rng::seed_from(17);
    let good = frame_bytes(2, 4);
    proto::fuzz::frame(&good);
    for _ in 0..20_000 {
        let mut b = good.clone();
        for _ in 0..1 + (rng.next_u64() % 4) {
            let i = (rng.next_u64() as usize) % b.len();
            b[i] = rng.next_u64() as u8;
        }
        let cut = (rng.next_u64() as usize) % (b.len() + 1);
        proto::fuzz::frame(&b[..cut.max(b.len() * (rng.next_u64() % 2) as usize)]);
    }
    // Extreme header values: sequence numbers at the end of the range, huge counts and dims.
    for (seq, count, dim) in [(u64::MAX, 1, 3), (u64::MAX - 1, u32::MAX, u32::MAX), (0, u32::MAX / 14, 3)] {
        let mut b = frame_bytes(1, seq);
        b[36..40].copy_from_slice(&count.to_le_bytes());
        b[40..44].copy_from_slice(&dim.to_le_bytes());
        proto::fuzz::frame(&b);
    }
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        std::fs::write(Path::new(&out).join("frame-seed"), &good).unwrap();
    }
    proto::fuzz::each_corpus_input("frame", proto::fuzz::frame);
}

#[test]
fn mutated_configs_are_refused_or_accepted_without_a_panic() {
    let good = std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/configs/pen-touch/td3-tcl.toml")).unwrap();
    proto::fuzz::config(good.as_bytes());
    let mut rng = Rng::seed_from(3);
    let bytes = good.as_bytes();
    for _ in 0..300 {
        let mut b = bytes.to_vec();
        let i = (rng.next_u64() as usize) % b.len();
        b[i] = b"=[]\"'0.9e-+x\n#"[(rng.next_u64() % 14) as usize];
        proto::fuzz::config(&b);
    }
    proto::fuzz::each_corpus_input("config", proto::fuzz::config);
}
