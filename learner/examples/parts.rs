//! Temporary: time the parts of an update.
use learner::losses::info_nce_loss;
use learner::lstm::{reset_steps, Lstm};
use learner::params::GroupBuilder;
use std::time::Instant;
use tch::{Device, Kind, Tensor};
fn cpu() -> f64 {
    let mut ts = libc::timespec { tv_sec: 0, tv_nsec: 0 };
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}
fn time<F: FnMut()>(name: &str, n: usize, mut f: F) {
    f();
    let s = Instant::now();
    let c = cpu();
    for _ in 0..n { f(); }
    println!("{name}: {:.2} ms wall, {:.2} ms cpu", s.elapsed().as_secs_f64() * 1e3 / n as f64, (cpu() - c) * 1e3 / n as f64);
}
fn main() {
    let threads: i32 = std::env::args().nth(1).map(|s| s.parse().unwrap()).unwrap_or(1);
    tch::set_num_threads(threads);
    let o = (Kind::Float, Device::Cpu);
    let (n, t, l1) = (256, 32, 16);
    let q = (Tensor::randn([n, l1, 64], o) * 0.1).set_requires_grad(true);
    let k = (Tensor::randn([n, t, 64], o) * 0.1).set_requires_grad(true);
    let w = Tensor::randn([64, 64], o).set_requires_grad(true) ;
    let valid = Tensor::ones([n, t], o);
    let _ = valid.narrow(1, 20, 1).fill_(0.0);
    let first = Tensor::zeros([n, t], o);
    time("noise 7936x24", 10, || { let _ = learner::rng::SplitMix64::new(1, 2).normal(&[7936, 24], Device::Cpu); });
    time("uniform only", 10, || { let _ = learner::rng::SplitMix64::new(1, 2).uniform(7936 * 24, -1.0, 1.0); });
    if std::env::var("ONLY_NCE").is_ok() { for _ in 0..10 { let _ = info_nce_loss(&q, &w, &k, &valid, &first); } return; }
    time("info_nce fwd", 5, || { let _ = info_nce_loss(&q, &w, &k, &valid, &first); });
    time("info_nce fwd+bwd", 5, || { let l = info_nce_loss(&q, &w, &k, &valid, &first); let _ = Tensor::run_backward(&[l.loss], &[&q, &k, &w], false, false); });
    let mut b = GroupBuilder::new("x", Device::Cpu, 0);
    let lstm = Lstm::new(&mut b, "l", 88, 128);
    let _g = b.finish();
    let x = Tensor::randn([n, t, 88], o);
    let keep = Tensor::ones([n, t], o);
    let _ = keep.narrow(1, 10, 1).narrow(0, 0, 3).fill_(0.0);
    let r = reset_steps(&keep);
    time("lstm fwd", 5, || { let _ = lstm.forward(&x, &keep, &r); });
    let d = Tensor::randn([n, t, 128], o);
    time("lstm fwd+bwd", 5, || { let (_, tr) = lstm.forward(&x, &keep, &r); let _ = lstm.backward(&tr, &d, 0, true); });
    let wa = Tensor::randn([152, 256], o).set_requires_grad(true);
    let wb = Tensor::randn([256, 256], o).set_requires_grad(true);
    let xin = Tensor::randn([n * 31, 152], o);
    time("critic-like mlp fwd+bwd", 5, || { let h = xin.mm(&wa).relu().mm(&wb).relu().sum(Kind::Float); let _ = Tensor::run_backward(&[h], &[&wa, &wb], false, false); });
    let a = Tensor::randn([8192, 256], o); let bm = Tensor::randn([256, 256], o);
    time("gemm 8192x256x256", 10, || { let _ = a.mm(&bm); });
}
#[allow(dead_code)]
fn noise_cost() {}
