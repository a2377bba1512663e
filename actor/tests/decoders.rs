//! The hardware-driver protocol against arbitrary bytes: a seeded sweep of
//! mutated driver output streams, then the fuzz corpus
//! (`fuzz/corpus/driver`); errors, never a panic.

use actor::exec::protocol::frame_bytes;
use actor::rng::Rng;
use std::path::Path;


#[test]
fn mutated_driver_streams_are_refused_or_read_without_a_panic() {
    let mut good = Vec::new();
    for body in [
        r#"{"type":"hello","protocol":1,"spec":{"name":"pendulum-p"}}"#,
        r#"{"type":"reset","id":1,"obs":[1.0,0.0],"info":{}}"#,
        r#"{"type":"step","id":2,"obs":[0.9,0.1],"reward":-1.5,"terminated":false,"truncated":false,"info":{"x":[1,2,{"y":null}]}}"#,
        r#"{"type":"error","id":3,"message":"motor fault"}"#,
    ] {
        good.extend(frame_bytes(body));
    }
    actor::exec::fuzz::driver(&good);
    let mut rng = Rng::seed_from(11);
    for _ in 0..5000 {
        let mut b = good.clone();
        for _ in 0..1 + rng.next_u64() % 3 {
            let i = (rng.next_u64() as usize) % b.len();
            let alphabet = b"{}[]\",:0123456789.e-+tfn \\";
            b[i] = alphabet[(rng.next_u64() as usize) % alphabet.len()];
        }
        actor::exec::fuzz::driver(&b);
    }
    // Deep nesting and a huge declared length.
    actor::exec::fuzz::driver(&frame_bytes(&"[".repeat(100_000)));
    let mut huge = u32::MAX.to_be_bytes().to_vec();
    huge.extend(b"{}");
    actor::exec::fuzz::driver(&huge);
    if let Some(out) = std::env::var_os("TCL_WRITE_SEEDS") {
        std::fs::write(Path::new(&out).join("driver-seed"), &good).unwrap();
    }
    proto::fuzz::each_corpus_input("driver", actor::exec::fuzz::driver);
}
