//! Image observations (`quadruped-walk-pixels`: one 3x64x64 CHW frame,
//! field `pixels`): TD3+TCL's f and g's observation part, and every
//! baseline's encoders (`a_f`, `c_f`), are the CNN of `learner::conv`.
//! Tiny batches (N = 2, T = 4) keep these fast.

mod common;

use common::{assert_bit_equal, changed, state, tiny_config};

use learner::bench::synthetic_batch;
use learner::{ActingNet, Batch, Learner, Losses, SnapshotSource};
use proto::spec::EnvSpec;
use proto::Config;
use tch::{Device, Tensor};

const OBS: usize = 3 * 64 * 64;
const ACT: usize = 12;
const N: i64 = 2;

fn spec() -> EnvSpec {
    let mut s = EnvSpec::boxed("quadruped-walk-pixels", OBS, ACT);
    s.obs[0].name = "pixels".into();
    s.obs[0].low = 0.0;
    s.obs[0].high = 1.0;
    s
}

fn config() -> Config {
    config_of("td3-tcl")
}

fn config_of(algo: &str) -> Config {
    tiny_config(algo, N as usize, 2, 2)
}

fn learner(seed: u64) -> Learner {
    Learner::new(&config(), &spec(), Device::Cpu, seed).unwrap()
}

/// Windows of T = 4 frames with pixels in [0, 1], some frames blanked (zeros)
/// as the env does, and episode starts inside some windows.
fn batch(l: &Learner, seed: u64) -> Batch {
    let mut b = synthetic_batch(N, l.window(), OBS as i64, ACT as i64, 6, seed);
    b.obs = b.obs.sigmoid();
    let _ = b.obs.get(0).get(1).fill_(0.0);
    b
}

fn assert_changes(losses: Losses, expect: &[&str]) -> Vec<String> {
    let mut l = learner(1);
    let b = batch(&l, 2);
    let before = l.online_params();
    l.update_with(&b, losses).unwrap();
    let got = changed(&before, &l.online_params());
    let mut want: Vec<String> = before.keys().filter(|k| expect.iter().any(|p| k.starts_with(p))).cloned().collect();
    want.sort();
    assert_eq!(got, want, "{losses:?}");
    got
}

#[test]
fn image_spec_gets_the_cnn_and_updates_with_finite_losses() {
    let mut l = learner(3);
    assert_eq!(l.window(), 4);
    let p = l.online_params();
    assert_eq!(p["encoder/f.conv0.w"].size(), [32, 3, 3, 3]);
    assert_eq!(p["encoder/f.conv1.w"].size(), [32, 32, 3, 3]);
    assert_eq!(p["encoder/f.l0.w"].size(), [32 * 29 * 29, 5]);
    assert_eq!(p["encoder/g.conv0.w"].size(), [32, 3, 3, 3]);
    assert_eq!(p["encoder/g.l0.w"].size(), [32 * 29 * 29 + 1, 16]);
    // A vector spec of the same size keeps the MLP.
    let vec_l = Learner::new(&config(), &EnvSpec::boxed("o", OBS, ACT), Device::Cpu, 3).unwrap();
    assert!(!vec_l.online_params().contains_key("encoder/f.conv0.w"));
    for i in 0..3 {
        let s = l.update(&batch(&l, 10 + i)).unwrap();
        for (name, v) in [
            ("critic", s.critic_loss),
            ("tcl", s.tcl_loss),
            ("info_nce", s.info_nce),
            ("regularizer", s.regularizer),
            ("q1", s.q1_mean),
            ("grad_norm_encoder", s.grad_norm_encoder),
            ("grad_norm_critic", s.grad_norm_critic),
        ] {
            assert!(v.is_finite(), "update {i}: {name} = {v} ({s:?})");
        }
        assert_eq!(s.actor_updated, i % 2 == 0);
        if s.actor_updated {
            assert!(s.actor_loss.is_finite() && s.grad_norm_actor.is_finite(), "{s:?}");
        }
    }
}

#[test]
fn gradient_flow_holds_with_the_cnn() {
    let crit =
        assert_changes(Losses { critic: true, actor: false, tcl: false }, &["critic/", "encoder/f.", "encoder/h."]);
    for w in ["encoder/f.conv0.w", "encoder/f.conv1.w", "encoder/f.conv0.b"] {
        assert!(crit.iter().any(|k| k == w), "critic loss moves {w}");
    }
    // The actor loss changes no encoder tensor (conv weights included).
    assert_changes(Losses { critic: false, actor: true, tcl: false }, &["actor/"]);
    let tcl = assert_changes(Losses { critic: false, actor: false, tcl: true }, &["encoder/"]);
    assert!(tcl.iter().any(|k| k == "encoder/g.conv0.w"));
}

#[test]
fn acting_net_matches_the_learner_snapshot_for_images() {
    let mut l = learner(7);
    let b = batch(&l, 8);
    l.update(&b).unwrap();
    let mut net = ActingNet::new(&config().learner, &spec(), Device::Cpu).unwrap();
    assert_eq!(net.layout(), l.acting_layout());
    assert_eq!(net.layout_hash(), l.acting_layout_hash());
    assert!(net.layout().iter().any(|(n, _)| n == "f.conv1.w"));
    let snap = l.acting_snapshot(SnapshotSource::Ema);
    net.load_flat(&snap).unwrap();
    let want = l.window_actions(&b, SnapshotSource::Ema).unwrap();
    let mut st = net.initial_state(N);
    for t in 0..b.t() {
        let first: Vec<bool> = Vec::<f32>::try_from(b.first.select(1, t)).unwrap().iter().map(|f| *f > 0.5).collect();
        let (a, next) = net.act_step(&b.obs.select(1, t), &b.prev_action.select(1, t), &first, &st).unwrap();
        assert_eq!(a.size(), [N, ACT as i64]);
        let v = Vec::<f32>::try_from(a.reshape([-1])).unwrap();
        assert!(v.iter().all(|x| x.is_finite() && (-1.0..=1.0).contains(x)), "{v:?}");
        let d = (a - want.select(1, t)).abs().max().double_value(&[]);
        assert!(d < 1e-4, "step {t}: {d}");
        st = next;
    }
}

#[test]
fn image_checkpoint_round_trip_is_bit_exact() {
    let dir = std::env::temp_dir().join(format!("learner-ckpt-pixels-{}", std::process::id()));
    let mut a = learner(11);
    let batches: Vec<Batch> = (0..4).map(|i| batch(&a, 20 + i)).collect();
    for b in &batches[..2] {
        a.update(b).unwrap();
    }
    a.save_checkpoint(&dir).unwrap();
    let mut b = learner(99);
    b.load_checkpoint(&dir).unwrap();
    assert_eq!(b.updates(), 2);
    assert_bit_equal(&state(&a), &state(&b));
    for batch in &batches[2..] {
        let sa = a.update(batch).unwrap();
        let sb = b.update(batch).unwrap();
        assert_eq!(format!("{sa:?}"), format!("{sb:?}"));
        assert_bit_equal(&state(&a), &state(&b));
    }
    // A vector-obs learner of the same obs_dim cannot load it.
    let mut v = Learner::new(&config(), &EnvSpec::boxed("o", OBS, ACT), Device::Cpu, 1).unwrap();
    let e = v.load_checkpoint(&dir).unwrap_err().to_string();
    assert!(e.contains("layout"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Timing at N = 64, T = 16 with the default widths (not a test):
/// `cargo test --release -p learner --test pixels -- --ignored --nocapture`
/// (`THREADS=n` sets the torch threads, default 2). The pixels are uniform
/// in [0, 1] (`bench::update_ms` draws normal observations, and at
/// 64 x 16 x 12288 of them its f32 erfinv sampler hits an infinity).
#[test]
#[ignore]
fn time_update_at_n64_t16() {
    let mut c = Config::default();
    c.learner.algo = proto::config::Algo::Td3Tcl;
    c.learner.batch_size = 64;
    c.learner.l1 = 8;
    c.learner.l2 = 8;
    c.learner.threads = std::env::var("THREADS").ok().and_then(|t| t.parse().ok()).unwrap_or(2);
    let mut l = Learner::new(&c, &spec(), Device::Cpu, 0).unwrap();
    let batches: Vec<Batch> = (0..2)
        .map(|i| {
            let mut b = synthetic_batch(64, l.window(), 1, ACT as i64, 200, i);
            b.obs = Tensor::rand([64, l.window(), OBS as i64], (tch::Kind::Float, Device::Cpu));
            b
        })
        .collect();
    l.update(&batches[0]).unwrap();
    let iters = 3;
    let start = std::time::Instant::now();
    for i in 0..iters {
        l.update(&batches[i % 2]).unwrap();
    }
    let ms = start.elapsed().as_secs_f64() * 1e3 / iters as f64;
    println!("pixels td3-tcl N=64 T=16 threads={}: {ms:.0} ms/update", c.learner.threads);
}

const BASELINES: [&str; 6] = ["td3", "td3-lstm", "sac", "sac-lstm", "ppo", "ppo-lstm"];

/// Every baseline encodes pixels with the CNN on both sides (no MLP on 12288
/// raw floats): the actor's `a_f` and the critics' (value net's) own `c_f`.
#[test]
fn baselines_encode_images_with_their_own_cnns_and_act_as_the_learner() {
    for algo in BASELINES {
        let cfg = config_of(algo);
        let mut l = Learner::new(&cfg, &spec(), Device::Cpu, 3).unwrap();
        let p = l.online_params();
        for side in ["actor/a_f", "critic/c_f"] {
            assert_eq!(p[&format!("{side}.conv0.w")].size(), [32, 3, 3, 3], "{algo} {side}");
            assert_eq!(p[&format!("{side}.l0.w")].size(), [32 * 29 * 29, 5], "{algo} {side}");
        }
        let widest = p.values().map(|t| t.size()[0]).filter(|&r| r == OBS as i64).count();
        assert_eq!(widest, 0, "{algo}: no layer takes the raw pixels");
        let b = batch(&l, 4);
        for i in 0..2 {
            let s = l.update(&b).unwrap();
            assert!(s.critic_loss.is_finite() && s.grad_norm_critic.is_finite(), "{algo} update {i}: {s:?}");
        }
        let mut net = ActingNet::new(&cfg.learner, &spec(), Device::Cpu).unwrap();
        assert_eq!(net.layout(), l.acting_layout(), "{algo}");
        net.load_flat(&l.acting_snapshot(SnapshotSource::Online)).unwrap();
        let want = l.window_actions(&b, SnapshotSource::Online).unwrap();
        let mut st = net.initial_state(N);
        for t in 0..b.t() {
            let first: Vec<bool> = Vec::<f32>::try_from(b.first.select(1, t)).unwrap().iter().map(|f| *f > 0.5).collect();
            let (a, next) = net.act_step(&b.obs.select(1, t), &b.prev_action.select(1, t), &first, &st).unwrap();
            let d = (a - want.select(1, t)).abs().max().double_value(&[]);
            assert!(d < 1e-4, "{algo} step {t}: {d}");
            st = next;
        }
    }
}

/// The critic (value) loss moves the critics' CNN and never the actor's;
/// the actor loss moves the actor's CNN and never the critics'.
#[test]
fn baselines_gradient_flow_with_the_cnn() {
    for algo in BASELINES {
        for (losses, own, other) in [
            (Losses { critic: true, actor: false, tcl: false }, "critic/", "actor/"),
            (Losses { critic: false, actor: true, tcl: false }, "actor/", "critic/"),
        ] {
            let mut c = config_of(algo);
            c.learner.policy_delay = 1;
            let mut l = Learner::new(&c, &spec(), Device::Cpu, 5).unwrap();
            let b = batch(&l, 6);
            let before = l.online_params();
            l.update_with(&b, losses).unwrap();
            let got = changed(&before, &l.online_params());
            let side = if own == "actor/" { "a_f" } else { "c_f" };
            assert!(got.iter().any(|k| *k == format!("{own}{side}.conv0.w")), "{algo} {losses:?}: {got:?}");
            assert!(!got.iter().any(|k| k.starts_with(other)), "{algo} {losses:?}: {got:?}");
        }
    }
}
