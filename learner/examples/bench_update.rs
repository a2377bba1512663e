//! Quick timing while developing (replaced by the full side-by-side bench).
use learner::bench::{box_spec, update_ms};
fn main() {
    let mut cfg = proto::Config::default();
    cfg.learner.batch_size = 256;
    cfg.learner.l1 = 16;
    cfg.learner.l2 = 16;
    let mut args = std::env::args().skip(1);
    cfg.learner.algo = args.next().unwrap_or("td3-tcl".into());
    cfg.learner.threads = args.next().map(|s| s.parse().unwrap()).unwrap_or(1);
    let iters = args.next().map(|s| s.parse().unwrap()).unwrap_or(10);
    for (name, o, a) in [("pen-touch", 51, 24)] {
        let ms = update_ms(&cfg, &box_spec(name, o, a), 2, iters).unwrap();
        println!("{name} threads {}: {ms:.1} ms", cfg.learner.threads);
    }
}
