//! `quadruped-walk-pixels`: 64x64 RGB in CHW order from camera 2, blanked
//! with probability 0.5 per frame (seeded), the same physics and rewards as
//! `quadruped-walk`, and frames that match dm_control's own render of the
//! same pose from the same camera (and not from another camera).

mod common;

use actor::mujoco::quadruped::{Quadruped, Variant, IMAGE_SIZE};
use actor::rng::Rng;
use actor::{Env, EnvOptions};

const PIXELS: usize = 3 * IMAGE_SIZE * IMAGE_SIZE;

fn make(variant: Variant) -> Option<Quadruped> {
    common::or_skip(variant.task(), Quadruped::new(variant, &EnvOptions::default()))
}

fn random_actions(env: &dyn Env, n: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = Rng::seed_from(seed);
    let s = env.spec();
    (0..n).map(|_| (0..12).map(|i| rng.uniform(s.action_low[i] as f64, s.action_high[i] as f64) as f32).collect()).collect()
}

/// CHW floats back to HWC bytes.
fn hwc(obs: &[f32]) -> Vec<u8> {
    let n = IMAGE_SIZE * IMAGE_SIZE;
    (0..n).flat_map(|i| (0..3).map(move |c| (obs[c * n + i] * 255.0).round() as u8)).collect()
}

#[test]
fn frames_are_blanked_half_the_time_by_seed_and_physics_is_the_state_tasks() {
    let (Some(mut pix), Some(mut state)) = (make(Variant::Pixels), make(Variant::State)) else { return };
    let spec = pix.spec().clone();
    assert_eq!((spec.obs_dim(), spec.action_dim, spec.max_episode_steps), (PIXELS, 12, 500));
    assert_eq!((spec.obs[0].low, spec.obs[0].high), (0.0, 1.0));
    let blanked_of = |s: &actor::Info| s.scalar(&spec, "blanked").unwrap() != 0.0;
    let actions = random_actions(&pix, 200, 5);
    let mut pattern = Vec::new();
    let r = pix.reset(9).unwrap();
    state.reset(9).unwrap();
    pattern.push(blanked_of(&r.info));
    for a in &actions {
        let (p, s) = (pix.step(a).unwrap(), state.step(a).unwrap());
        assert_eq!(p.reward, s.reward, "same physics and reward as the state task");
        assert_eq!(pix.qpos(), state.qpos());
        let blank = blanked_of(&p.info);
        if blank {
            assert!(p.obs.iter().all(|x| *x == 0.0), "a blanked frame is all zeros");
        } else {
            assert!(p.obs.iter().any(|x| *x > 0.0), "an unblanked frame shows the scene");
            assert!(p.obs.iter().all(|x| (0.0..=1.0).contains(x)));
        }
        pattern.push(blank);
    }
    let rate = pattern.iter().filter(|b| **b).count() as f64 / pattern.len() as f64;
    // Binomial(201, 0.5): 4 standard deviations are 0.14.
    assert!((rate - 0.5).abs() < 0.14, "blank rate {rate}");
    // The same seed blanks the same frames; another seed others.
    let replay: Vec<bool> = std::iter::once(blanked_of(&pix.reset(9).unwrap().info))
        .chain(actions.iter().map(|a| blanked_of(&pix.step(a).unwrap().info)))
        .collect();
    assert_eq!(replay, pattern);
    let other: Vec<bool> = std::iter::once(blanked_of(&pix.reset(10).unwrap().info))
        .chain(actions.iter().map(|a| blanked_of(&pix.step(a).unwrap().info)))
        .collect();
    assert_ne!(other, pattern);
}

#[test]
fn frames_match_dm_control_renders_from_camera_2() {
    let Some(mut pix) = make(Variant::Pixels) else { return };
    // Unblanked frames at three poses along a random rollout.
    let actions = random_actions(&pix, 120, 6);
    let mut poses: Vec<(Vec<f64>, Vec<u8>)> = Vec::new();
    let r = pix.reset(3).unwrap();
    if r.info.scalars[3] == 0.0 {
        poses.push((pix.qpos().to_vec(), hwc(&r.obs)));
    }
    for (t, a) in actions.iter().enumerate() {
        let s = pix.step(a).unwrap();
        if s.info.scalars[3] == 0.0 && (t > 40 && poses.len() < 2 || t > 100 && poses.len() < 3) {
            poses.push((pix.qpos().to_vec(), hwc(&s.obs)));
        }
    }
    assert!(poses.len() >= 2);
    let path = common::temp_dir("frames").join("poses.txt");
    let text: String =
        poses.iter().map(|(q, _)| format!("qpos {}\n", q.iter().map(|x| format!("{x:?}")).collect::<Vec<_>>().join(" "))).collect();
    std::fs::write(&path, text).unwrap();
    let size = IMAGE_SIZE.to_string();
    let Some(out) = common::python_run("quadruped_ref.py", &["--frames", "2,0", &size, path.to_str().unwrap()]) else { return };
    let frames: Vec<(u32, Vec<u8>)> = out
        .lines()
        .filter_map(|l| l.strip_prefix("frame "))
        .map(|l| {
            let (cam, hex) = l.split_once(' ').unwrap();
            let bytes = (0..hex.len()).step_by(2).map(|i| u8::from_str_radix(&hex[i..i + 2], 16).unwrap()).collect();
            (cam.parse().unwrap(), bytes)
        })
        .collect();
    assert_eq!(frames.len(), 2 * poses.len());
    let mad = |a: &[u8], b: &[u8]| a.iter().zip(b).map(|(x, y)| (*x as f64 - *y as f64).abs()).sum::<f64>() / a.len() as f64;
    for (k, (_, ours)) in poses.iter().enumerate() {
        let (same, other) = (&frames[2 * k], &frames[2 * k + 1]);
        assert_eq!((same.0, other.0), (2, 0));
        assert_eq!(same.1.len(), ours.len());
        let (d_same, d_other) = (mad(ours, &same.1), mad(ours, &other.1));
        eprintln!("pose {k}: mean |pixel difference| vs dm_control camera 2: {d_same:.3}, vs camera 0: {d_other:.3} (of 255)");
        assert!(d_same < 2.0, "pose {k}: frame differs from dm_control's camera-2 render by {d_same} per value");
        assert!(d_other > 5.0 * d_same.max(1.0), "pose {k}: the comparison tells cameras apart ({d_other})");
    }
    std::fs::remove_file(&path).ok();
}
