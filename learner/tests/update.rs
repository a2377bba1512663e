//! Properties of one learner update: which parameters each loss changes,
//! the EMA of the targets, checkpoint round trips, snapshots and the acting
//! network, and input checks.

mod common;

use common::{assert_bit_equal, batch, changed, learner_with, state, tiny_config, ACT, OBS};

use learner::bench::synthetic_batch;
use learner::{ActingNet, Batch, Learner, LearnerError, Losses, SnapshotSource};
use proto::spec::EnvSpec;
use proto::Config;
use tch::{Device, Kind, Tensor};

fn config(algo: &str) -> Config {
    tiny_config(algo, 6, 3, 3)
}

fn learner(algo: &str, seed: u64) -> Learner {
    learner_with(&config(algo), seed)
}


/// Updates a fresh learner once with only `losses` and checks that exactly
/// the parameters whose name starts with one of `expect` changed (each of
/// them, and nothing else).
fn assert_changes(algo: &str, losses: Losses, expect: &[&str]) {
    let mut l = learner(algo, 1);
    let b = batch(&l, 2);
    let before = l.online_params();
    l.update_with(&b, losses).unwrap();
    let after = l.online_params();
    let got = changed(&before, &after);
    let mut want: Vec<String> = before.keys().filter(|k| expect.iter().any(|p| k.starts_with(p))).cloned().collect();
    want.sort();
    assert_eq!(got, want, "{algo} {losses:?}");
}

const CRITIC: Losses = Losses { critic: true, actor: false, tcl: false };
const ACTOR: Losses = Losses { critic: false, actor: true, tcl: false };
const TCL: Losses = Losses { critic: false, actor: false, tcl: true };

#[test]
fn critic_loss_changes_the_critics_and_f_and_h_but_not_g_w_or_the_actor() {
    assert_changes("td3-tcl", CRITIC, &["critic/", "encoder/f.", "encoder/h."]);
}

#[test]
fn tcl_loss_changes_the_encoders_but_not_the_critics_or_the_actor() {
    assert_changes("td3-tcl", TCL, &["encoder/"]);
}

#[test]
fn actor_loss_changes_only_the_actor() {
    assert_changes("td3-tcl", ACTOR, &["actor/"]);
    assert_changes("td3-bc-tcl", ACTOR, &["actor/"]);
    assert_changes("td3-lstm", ACTOR, &["actor/"]);
    assert_changes("td3", ACTOR, &["actor/"]);
}

#[test]
fn baselines_critic_loss_changes_only_the_critic_group() {
    // td3-lstm: the critics' own LSTM is in the critic group.
    assert_changes("td3-lstm", CRITIC, &["critic/"]);
    assert_changes("td3", CRITIC, &["critic/"]);
}

#[test]
fn full_update_changes_everything_on_delay_steps_and_not_the_actor_otherwise() {
    let mut l = learner("td3-tcl", 3);
    let b = batch(&l, 4);
    let p0 = l.online_params();
    let s0 = l.update(&b).unwrap();
    assert!(s0.actor_updated && s0.info_nce.is_finite() && s0.actor_loss.is_finite());
    let p1 = l.online_params();
    assert_eq!(changed(&p0, &p1).len(), p0.len(), "every tensor moves on update 0");
    let s1 = l.update(&b).unwrap();
    assert!(!s1.actor_updated && s1.actor_loss.is_nan());
    let p2 = l.online_params();
    assert!(changed(&p1, &p2).iter().all(|k| !k.starts_with("actor/")));
    assert!(s1.info_nce_accuracy >= 0.0 && s1.info_nce_accuracy <= 1.0);
    assert!(s0.grad_norm_encoder > 0.0 && s0.grad_norm_critic > 0.0 && s0.grad_norm_actor > 0.0);
}

#[test]
fn critic_and_actor_targets_step_on_delay_steps_and_encoder_targets_every_update() {
    let mut l = learner("td3-tcl", 5);
    let b = batch(&l, 6);
    // Update 0 is a delay step (policy_delay 2): target <- lerp(target, online, tau).
    let t0 = l.target_params();
    l.update(&b).unwrap();
    let (o1, t1) = (l.online_params(), l.target_params());
    for (k, t) in &t1 {
        let tau = if k.starts_with("encoder/") { 0.3 } else { 0.1 };
        if k == "encoder/W" {
            assert!(t.equal(&t0[k]), "W has no target");
            continue;
        }
        let want = &t0[k] + (&o1[k] - &t0[k]) * tau;
        let d = (t - want).abs().max().double_value(&[]);
        assert!(d < 1e-6, "{k}: {d}");
        assert!(!t.equal(&t0[k]), "{k} moved");
    }
    // Update 1 is not: the critic and actor targets stay, the encoder
    // targets of (6) step again (they follow the encoders, which step every
    // update).
    l.update(&b).unwrap();
    let (o2, t2) = (l.online_params(), l.target_params());
    for k in changed(&t1, &t2) {
        assert!(k.starts_with("encoder/") && k != "encoder/W", "{k} moved off a delay step");
    }
    for (k, t) in t2.iter().filter(|(k, _)| k.starts_with("encoder/") && *k != "encoder/W") {
        let want = &t1[k] + (&o2[k] - &t1[k]) * 0.3;
        let d = (t - want).abs().max().double_value(&[]);
        assert!(d < 1e-6, "{k}: {d}");
    }
}

#[test]
fn checkpoint_round_trip_continues_bit_exactly() {
    for algo in ["td3-tcl", "td3-lstm", "td3", "sac", "sac-lstm"] {
        let dir = std::env::temp_dir().join(format!("learner-ckpt-{}-{algo}", std::process::id()));
        let mut a = learner(algo, 11);
        let batches: Vec<Batch> = (0..6).map(|i| batch(&a, 20 + i)).collect();
        for b in &batches[..3] {
            a.update(b).unwrap();
        }
        a.save_checkpoint(&dir).unwrap();
        // A fresh learner with other weights and seed takes everything from the checkpoint.
        let mut b = learner(algo, 99);
        b.load_checkpoint(&dir).unwrap();
        assert_eq!(b.updates(), 3);
        assert_bit_equal(&state(&a), &state(&b));
        for batch in &batches[3..] {
            let sa = a.update(batch).unwrap();
            let sb = b.update(batch).unwrap();
            assert_eq!(format!("{sa:?}"), format!("{sb:?}"), "{algo}");
            assert_bit_equal(&state(&a), &state(&b));
        }
        // And the parameters did move (the comparison is not vacuous).
        let fresh = learner(algo, 11);
        assert!(state(&fresh).iter().zip(state(&a)).any(|(x, y)| !x.1.equal(&y.1)));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn checkpoint_of_another_network_or_corrupt_file_is_rejected_without_changes() {
    let dir = std::env::temp_dir().join(format!("learner-ckpt-bad-{}", std::process::id()));
    let a = learner("td3-tcl", 1);
    a.save_checkpoint(&dir).unwrap();
    let mut other = learner("td3-lstm", 1);
    let e = other.load_checkpoint(&dir).unwrap_err().to_string();
    assert!(e.contains("algo") && e.contains("td3-tcl") && e.contains("td3-lstm"), "{e}");
    let mut c = config("td3-tcl");
    c.learner.hidden = 32;
    let mut wider = Learner::new(&c, &EnvSpec::boxed("t", OBS, ACT), Device::Cpu, 1).unwrap();
    let before = state(&wider);
    let e = wider.load_checkpoint(&dir).unwrap_err().to_string();
    assert!(e.contains("layout"), "{e}");
    assert_bit_equal(&before, &state(&wider));
    // A refused generation is not skipped for an older one.
    a.save_checkpoint(&dir).unwrap();
    let e = other.load_checkpoint(&dir).unwrap_err().to_string();
    assert!(e.contains("algo"), "{e}");
    // Both generations damaged: an error naming the directory and both causes.
    for m in ["learner.toml", "learner.prev.toml"] {
        let t = Learner::read_manifest_file(&dir.join(m)).unwrap().tensors;
        std::fs::write(dir.join(t), b"not a safetensors file").unwrap();
    }
    let mut same = learner("td3-tcl", 2);
    let before = state(&same);
    let e = same.load_checkpoint(&dir).unwrap_err();
    assert!(matches!(e, LearnerError::Checkpoint { .. }), "{e}");
    assert!(e.to_string().contains("no usable generation") && e.to_string().contains("CRC-32"), "{e}");
    assert_bit_equal(&before, &state(&same));
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Generations: a save keeps the previous one; a damaged newest generation
/// (tensors torn, missing, or a manifest that does not parse) falls back to
/// the previous one and says why; old tensors files are deleted; a format-1
/// checkpoint (one `learner.safetensors`, no CRC) still loads.
#[test]
fn a_damaged_newest_checkpoint_falls_back_to_the_previous_generation() {
    let dir = std::env::temp_dir().join(format!("learner-ckpt-gen-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let mut a = learner("td3-lstm", 3);
    let b1 = batch(&a, 1);
    a.update(&b1).unwrap();
    a.save_checkpoint(&dir).unwrap();
    let gen1 = state(&a);
    a.update(&b1).unwrap();
    a.save_checkpoint(&dir).unwrap();
    a.update(&b1).unwrap();
    a.save_checkpoint(&dir).unwrap();
    let mut files: Vec<String> = std::fs::read_dir(&dir).unwrap().map(|e| e.unwrap().file_name().to_string_lossy().into_owned()).collect();
    files.sort();
    assert_eq!(files, ["learner-g00000002.safetensors", "learner-g00000003.safetensors", "learner.prev.toml", "learner.toml"]);
    let newest = dir.join("learner-g00000003.safetensors");
    let good = std::fs::read(&newest).unwrap();
    let mut torn = good.clone();
    torn.truncate(good.len() / 2);
    for (what, damage) in [("torn", Some(torn)), ("missing", None)] {
        match damage {
            Some(bytes) => std::fs::write(&newest, bytes).unwrap(),
            None => std::fs::remove_file(&newest).unwrap(),
        }
        let mut b = learner("td3-lstm", 9);
        let r = b.load_checkpoint(&dir).unwrap();
        assert_eq!((r.updates, r.manifest.file_name().unwrap().to_str().unwrap()), (2, "learner.prev.toml"), "{what}");
        assert!(r.skipped.as_deref().is_some_and(|w| w.contains("learner-g00000003")), "{what}: {r:?}");
    }
    std::fs::write(&newest, &good).unwrap();
    let mut b = learner("td3-lstm", 9);
    assert_eq!(b.load_checkpoint(&dir).unwrap().skipped, None);
    assert_eq!(b.updates(), 3);
    std::fs::write(dir.join("learner.toml"), b"format = [").unwrap();
    let mut c = learner("td3-lstm", 9);
    let r = c.load_checkpoint(&dir).unwrap();
    assert!(r.skipped.as_deref().is_some_and(|w| w.contains("does not parse")), "{r:?}");
    // Saving over a damaged newest generation keeps the whole fallback.
    c.update(&b1).unwrap();
    c.save_checkpoint(&dir).unwrap();
    let prev = Learner::read_manifest_file(&dir.join("learner.prev.toml")).unwrap();
    assert_eq!((prev.updates, prev.tensors.as_str()), (2, "learner-g00000002.safetensors"));
    assert_eq!(Learner::read_manifest(&dir).unwrap().updates, 3);
    assert!(dir.join("learner-g00000002.safetensors").exists());
    // Format 1: the tensors in learner.safetensors, a manifest without CRC.
    std::fs::remove_dir_all(&dir).unwrap();
    let mut one = learner("td3-lstm", 3);
    one.update(&b1).unwrap();
    one.save_checkpoint(&dir).unwrap();
    assert_bit_equal(&gen1, &state(&one));
    std::fs::rename(dir.join("learner-g00000001.safetensors"), dir.join("learner.safetensors")).unwrap();
    let text = std::fs::read_to_string(dir.join("learner.toml")).unwrap();
    let v1: String = text
        .lines()
        .filter(|l| !l.starts_with("tensors_crc32") && !l.starts_with("generation"))
        .map(|l| match l {
            "format = 2" => "format = 1".to_string(),
            l if l.starts_with("tensors = ") => "tensors = \"learner.safetensors\"".to_string(),
            l => l.to_string(),
        })
        .collect::<Vec<_>>()
        .join("\n");
    std::fs::write(dir.join("learner.toml"), v1).unwrap();
    let mut b = learner("td3-lstm", 9);
    assert_eq!(b.load_checkpoint(&dir).unwrap().updates, 1);
    assert_bit_equal(&gen1, &state(&b));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn acting_net_reproduces_the_learner_policy_step_by_step() {
    for algo in ["td3-tcl", "td3-lstm", "td3", "sac", "sac-lstm"] {
        let mut l = learner(algo, 7);
        let b = batch(&l, 8);
        l.update(&b).unwrap();
        let cfg = config(algo);
        let spec = EnvSpec::boxed("t", OBS, ACT);
        let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
        assert_eq!(net.layout(), l.acting_layout(), "{algo}");
        assert_eq!(net.layout_hash(), l.acting_layout_hash());
        for source in [SnapshotSource::Online, SnapshotSource::Ema] {
            let snap = l.acting_snapshot(source);
            net.load_flat(&snap).unwrap();
            assert_eq!(net.flat_params(), snap);
            let want = l.window_actions(&b, source).unwrap();
            let mut st = net.initial_state(b.n());
            for t in 0..b.t() {
                let first: Vec<bool> =
                    Vec::<f32>::try_from(b.first.select(1, t)).unwrap().iter().map(|f| *f > 0.5).collect();
                // a_{t-1} as recorded in the batch (the acting loop passes its own).
                let prev = b.prev_action.select(1, t);
                let (a, next) = net.act_step(&b.obs.select(1, t), &prev, &first, &st).unwrap();
                let d = (a - want.select(1, t)).abs().max().double_value(&[]);
                assert!(d < 1e-5, "{algo} {source:?} step {t}: {d}");
                st = next;
            }
        }
        // The two sources differ after an update (EMA lags).
        assert_ne!(l.acting_snapshot(SnapshotSource::Online), l.acting_snapshot(SnapshotSource::Ema));
    }
}

#[test]
fn memory_deltas_are_scaled_by_the_first_batch_and_acting_reads_them_as_training_does() {
    for algo in ["td3-tcl", "td3-lstm", "sac-lstm", "ppo-lstm", "td3-bc-tcl"] {
        let mut cfg = config(algo);
        cfg.learner.memory_deltas = true;
        let mut l = learner_with(&cfg, 7);
        let b = batch(&l, 8);
        assert_eq!(l.delta_scale().unwrap(), vec![1.0; OBS], "{algo}: identity before the first update");
        // A batch without two consecutive steps of one episode says nothing
        // of the changes: the scale waits for the next batch.
        let mut lonely = batch(&l, 6);
        lonely.first = Tensor::ones_like(&lonely.first);
        l.update(&lonely).unwrap();
        assert_eq!((l.delta_scale().unwrap(), l.fitted_delta_scale()), (vec![1.0; OBS], None), "{algo}");
        l.update(&b).unwrap();
        // The scale is the RMS of o_t - o_{t-1} over steps that follow a
        // step of their own episode, computed here from the batch itself.
        let (obs, first, mask) = (&b.obs, &b.first, &b.mask);
        let t = b.t();
        let (mut sum, mut count) = (vec![0.0f64; OBS], 0.0f64);
        for n in 0..b.n() {
            for s in 1..t {
                if first.double_value(&[n, s]) > 0.5 || mask.double_value(&[n, s]) < 0.5 {
                    continue;
                }
                count += 1.0;
                for (k, acc) in sum.iter_mut().enumerate() {
                    let d = obs.double_value(&[n, s, k as i64]) - obs.double_value(&[n, s - 1, k as i64]);
                    *acc += d * d;
                }
            }
        }
        let got = l.fitted_delta_scale().unwrap();
        for k in 0..OBS {
            let want = (sum[k] / count).sqrt().max(1e-4);
            assert!((got[k] as f64 - want).abs() < 1e-4 * want.max(1.0), "{algo} dim {k}: {} vs {want}", got[k]);
        }
        // Set once: later updates keep it, and so does a learner restored
        // from its checkpoint; snapshots, the target and the acting layout
        // carry it.
        l.update(&batch(&l, 9)).unwrap();
        assert_eq!(l.delta_scale().unwrap(), got, "{algo}");
        let dir = std::env::temp_dir().join(format!("tcl-deltas-{algo}-{}", std::process::id()));
        l.save_checkpoint(&dir).unwrap();
        let mut back = learner_with(&cfg, 7);
        back.load_checkpoint(&dir).unwrap();
        back.update(&batch(&back, 10)).unwrap();
        assert_eq!(back.fitted_delta_scale(), Some(got.clone()), "{algo}: restored, not refitted");
        // A checkpoint written before any fit (a run stopped during its
        // random start) leaves the scale to the next batch.
        let early = learner_with(&cfg, 7);
        early.save_checkpoint(&dir).unwrap();
        let mut back = learner_with(&cfg, 7);
        back.load_checkpoint(&dir).unwrap();
        assert_eq!(back.fitted_delta_scale(), None, "{algo}");
        back.update(&b).unwrap();
        assert!(back.fitted_delta_scale().is_some_and(|s| s != vec![1.0; OBS]), "{algo}: fitted after the restore");
        std::fs::remove_dir_all(&dir).unwrap();
        let mut net = ActingNet::new(&cfg.learner, &EnvSpec::boxed("t", OBS, ACT), Device::Cpu).unwrap();
        assert_eq!(net.layout(), l.acting_layout(), "{algo}");
        assert!(net.layout().iter().any(|(n, _)| n == "delta_norm.scale"), "{algo}");
        for source in [SnapshotSource::Online, SnapshotSource::Ema] {
            net.load_flat(&l.acting_snapshot(source)).unwrap();
            let want = l.window_actions(&b, source).unwrap();
            let mut st = net.initial_state(b.n());
            for s in 0..t {
                let first: Vec<bool> = Vec::<f32>::try_from(b.first.select(1, s)).unwrap().iter().map(|f| *f > 0.5).collect();
                let (a, next) = net.act_step(&b.obs.select(1, s), &b.prev_action.select(1, s), &first, &st).unwrap();
                let d = (a - want.select(1, s)).abs().max().double_value(&[]);
                assert!(d < 1e-5, "{algo} {source:?} step {s}: {d}");
                st = next;
            }
        }
        // The deltas are read: forgetting o_{t-1} (d_t = 0) changes the actions.
        let (mut st, mut most) = (net.initial_state(b.n()), 0.0f64);
        let want = l.window_actions(&b, SnapshotSource::Ema).unwrap();
        for s in 0..t {
            let first: Vec<bool> = Vec::<f32>::try_from(b.first.select(1, s)).unwrap().iter().map(|f| *f > 0.5).collect();
            let (a, mut next) = net.act_step(&b.obs.select(1, s), &b.prev_action.select(1, s), &first, &st).unwrap();
            most = most.max((a - want.select(1, s)).abs().max().double_value(&[]));
            next.prev = None;
            st = next;
        }
        assert!(most > 1e-4, "{algo}: actions without d_t differ by only {most}");
    }
    // Refused on an image observation, naming the key.
    let mut cfg = config("td3-tcl");
    cfg.learner.memory_deltas = true;
    let mut spec = EnvSpec::boxed("pix", 1, ACT);
    spec.obs = vec![proto::spec::ObsField::new("pixels", 3 * 64 * 64, 0.0, 1.0)];
    let e = ActingNet::new(&cfg.learner, &spec, Device::Cpu).err().expect("refused").to_string();
    assert!(e.contains("learner.memory_deltas"), "{e}");
}

#[test]
fn bad_snapshots_and_inputs_are_rejected() {
    let cfg = config("td3-tcl");
    let spec = EnvSpec::boxed("t", OBS, ACT);
    let mut net = ActingNet::new(&cfg.learner, &spec, Device::Cpu).unwrap();
    let good = net.flat_params();
    let e = net.load_flat(&good[1..]).unwrap_err();
    assert!(matches!(e, LearnerError::SnapshotLength { .. }), "{e}");
    let mut nan = good.clone();
    nan[5] = f32::NAN;
    assert!(matches!(net.load_flat(&nan).unwrap_err(), LearnerError::SnapshotNotFinite { index: 5, .. }));
    assert_eq!(net.flat_params(), good, "a rejected snapshot changes nothing");
    let st = net.initial_state(2);
    let obs = Tensor::zeros([2, OBS as i64 + 1], (Kind::Float, Device::Cpu));
    let prev = Tensor::zeros([2, ACT as i64], (Kind::Float, Device::Cpu));
    let e = net.act_step(&obs, &prev, &[true, false], &st).unwrap_err().to_string();
    assert!(e.contains("obs") && e.contains("[2, 4]"), "{e}");

    let mut l = learner("td3-tcl", 1);
    let mut short = synthetic_batch(6, l.window() - 1, OBS as i64, ACT as i64, 4, 0);
    let e = l.update(&short).unwrap_err().to_string();
    assert!(e.contains("obs") && e.contains("shape"), "{e}");
    short = batch(&l, 0);
    let _ = short.reward.get(2).get(3).fill_(f64::INFINITY);
    let e = l.update(&short).unwrap_err().to_string();
    assert!(e.contains("reward") && e.contains("[2, 3]"), "{e}");
    assert_eq!(l.updates(), 0);
}

#[test]
fn cuda_without_a_gpu_is_a_clear_error() {
    if tch::Cuda::is_available() {
        return;
    }
    let mut c = config("td3-tcl");
    c.learner.device = proto::config::Device::Cuda;
    let e = learner::device_from_config(&c.learner).unwrap_err();
    assert!(matches!(e, LearnerError::CudaUnavailable));
    assert!(e.to_string().contains("learner.device = \"cpu\""));
}

#[test]
fn an_update_that_overflows_is_rejected_without_changes() {
    let mut l = learner("td3-tcl", 1);
    let mut b = batch(&l, 3);
    // Finite input, but its square (the critic loss) overflows f32.
    let _ = b.reward.fill_(3e38);
    let before = state(&l);
    let e = l.update(&b).unwrap_err();
    assert!(matches!(e, LearnerError::NonFinite { update: 0, .. }), "{e}");
    assert_bit_equal(&before, &state(&l));
    assert_eq!(l.updates(), 0);
    b = batch(&l, 3);
    l.update(&b).unwrap();
}

#[test]
fn burn_in_frames_lengthen_the_window_and_train() {
    let mut c = config("td3-tcl");
    c.replay.burn_in = 2;
    let mut l = Learner::new(&c, &EnvSpec::boxed("t", OBS, ACT), Device::Cpu, 1).unwrap();
    assert_eq!(l.window(), 2 + 3 + 3);
    let b = batch(&l, 5);
    let s = l.update(&b).unwrap();
    assert!(s.critic_loss.is_finite() && s.info_nce.is_finite() && s.actor_loss.is_finite(), "{s:?}");
    // Burn-in frames only warm the LSTM state: a batch that differs there
    // changes the update (through the state), and one that differs only in
    // the burn-in rewards and actions (never trained on) does not.
    let mut a = learner_with(&c, 9);
    let mut b2 = learner_with(&c, 9);
    let x = batch(&a, 6);
    let y = batch(&a, 6);
    let _ = y.reward.narrow(1, 0, 2).fill_(5.0);
    let _ = y.action.narrow(1, 0, 2).fill_(0.5);
    let (sx, sy) = (a.update(&x).unwrap(), b2.update(&y).unwrap());
    assert_eq!(format!("{sx:?}"), format!("{sy:?}"));
    let mut c2 = learner_with(&c, 9);
    let z = batch(&c2, 6);
    let _ = z.obs.narrow(1, 0, 2).fill_(3.0);
    let sz = c2.update(&z).unwrap();
    assert_ne!(sx.critic_loss, sz.critic_loss);
}


#[test]
fn offline_learners_normalise_observations_by_the_dataset_and_actors_do_the_same() {
    let (mean, std) = ([0.5f32, -1.0, 2.0], [2.0f32, 0.5, 4.0]);
    for algo in ["td3-bc", "td3-bc-tcl", "sac-bc-lstm"] {
        let mut l = learner(algo, 3);
        l.set_obs_normalisation(&mean, &std).unwrap();
        let b = batch(&l, 4);
        for _ in 0..3 {
            l.update(&b).unwrap();
        }
        // Never trained: the statistics are as set, online and target.
        let lookup = |m: &std::collections::HashMap<String, Tensor>, name: &str| {
            let (_, t) = m.iter().find(|(k, _)| k.ends_with(name)).unwrap_or_else(|| panic!("{algo}: no {name}"));
            Vec::<f32>::try_from(t).unwrap()
        };
        for m in [l.online_params(), l.target_params()] {
            assert_eq!(lookup(&m, "obs_norm.mean"), mean, "{algo}");
            assert_eq!(lookup(&m, "obs_norm.std"), std, "{algo}");
        }
        // The acting net applies them: it reproduces the learner's actions.
        let cfg = config(algo);
        let mut net = ActingNet::new(&cfg.learner, &EnvSpec::boxed("t", OBS, ACT), Device::Cpu).unwrap();
        assert_eq!(net.layout(), l.acting_layout(), "{algo}");
        assert_eq!(net.layout()[0].0, "obs_norm.mean", "{algo}: the statistics head the acting layout");
        net.load_flat(&l.acting_snapshot(SnapshotSource::Online)).unwrap();
        let want = l.window_actions(&b, SnapshotSource::Online).unwrap();
        let mut st = net.initial_state(b.n());
        for t in 0..b.t() {
            let first: Vec<bool> = Vec::<f32>::try_from(b.first.select(1, t)).unwrap().iter().map(|f| *f > 0.5).collect();
            let (a, next) = net.act_step(&b.obs.select(1, t), &b.prev_action.select(1, t), &first, &st).unwrap();
            assert!((a - want.select(1, t)).abs().max().double_value(&[]) < 1e-5, "{algo} step {t}");
            st = next;
        }
        // And they change what the policy does (they are not ignored).
        let mut plain = learner(algo, 3);
        plain.update(&b).unwrap();
        let mut other = learner(algo, 3);
        other.set_obs_normalisation(&mean, &std).unwrap();
        assert_ne!(format!("{:?}", plain.update(&b).unwrap()), format!("{:?}", other.update(&b).unwrap()), "{algo}");
    }
    let e = learner("td3", 1).set_obs_normalisation(&mean, &std).unwrap_err().to_string();
    assert!(e.contains("does not normalise"), "{e}");
    let e = learner("td3-bc", 1).set_obs_normalisation(&mean[..2], &std[..2]).unwrap_err().to_string();
    assert!(e.contains("3 observation dims"), "{e}");
    let e = learner("td3-bc", 1).set_obs_normalisation(&mean, &[1.0, 0.0, 1.0]).unwrap_err().to_string();
    assert!(e.contains("std > 0"), "{e}");
}
