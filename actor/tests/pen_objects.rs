//! Unseen objects for the generalisation study: every object of
//! `EnvOptions::object` loads with the same spec (so a trained policy runs
//! on it unchanged), has the documented size and mass, rests in the hand
//! (the touch sensors feel it), and behaves differently from the pen; bad
//! options are typed errors.

mod common;

use actor::mujoco::pen::OBJECTS;
use actor::rng::Rng;
use actor::{make_env, Env, EnvError, EnvOptions};
use mujoco_rs::prelude::MjtObjBase;

fn with_object(task: &str, object: &str) -> Option<Box<dyn Env>> {
    common::or_skip(object, make_env(task, &EnvOptions { object: Some(object.into()), ..Default::default() }))
}

/// The object's mass as compiled (concrete env for model access).
fn mass(object: &str) -> f64 {
    let env =
        actor::mujoco::pen::Pen::new(actor::mujoco::pen::Variant::Touch, &EnvOptions { object: Some(object.into()), ..Default::default() })
            .unwrap();
    let m = env.model();
    m.body_mass()[m.name_to_id(MjtObjBase::mjOBJ_BODY, "Object").unwrap()]
}

#[test]
fn every_object_keeps_the_observation_layout_and_rests_in_the_hand() {
    let Some(default) = with_object("pen-touch", "pen") else { return };
    let mut finals = Vec::new();
    for object in OBJECTS {
        let mut env = with_object("pen-touch", object).unwrap();
        assert_eq!(env.spec(), default.spec(), "{object}: same spec, same observation layout");
        let r = env.reset(0).unwrap();
        assert!(r.info.scalars[1] < 1e-9, "{object}: starts at the goal position");
        // Zero action for a while: the object settles on the hand.
        let mut felt = 0.0f32;
        for _ in 0..20 {
            let s = env.step(&[0.0; 24]).unwrap();
            felt = felt.max(s.obs[24..45].iter().copied().fold(0.0, f32::max));
        }
        assert!(felt > 0.0, "{object}: the touch sensors feel the object");
        let mut rng = Rng::seed_from(1);
        let mut last = None;
        for _ in 0..60 {
            let a: Vec<f32> = (0..24).map(|_| rng.uniform(-1.0, 1.0) as f32).collect();
            let s = env.step(&a).unwrap();
            assert!(s.obs.iter().all(|x| x.is_finite()) && s.reward.is_finite(), "{object}");
            last = Some(s.info.privileged.clone());
        }
        finals.push(last.unwrap());
    }
    for (k, object) in OBJECTS.iter().enumerate().skip(1) {
        assert_ne!(finals[k], finals[0], "{object} moves differently from the pen under the same actions");
    }
}

#[test]
fn objects_have_the_documented_sizes_and_masses() {
    if with_object("pen", "pen").is_none() {
        return;
    }
    let pi = std::f64::consts::PI;
    let cylinder = |density: f64, r: f64, half: f64| density * pi * r * r * 2.0 * half;
    let expected = [
        ("cylinder-small", cylinder(1500.0, 0.010, 0.065)),
        ("cylinder-long", cylinder(1500.0, 0.015, 0.100)),
        ("cylinder-heavy", cylinder(4500.0, 0.015, 0.065)),
        ("hammer", cylinder(1500.0, 0.012, 0.065) + 1500.0 * 0.070 * 0.028 * 0.028),
    ];
    let pen = mass("pen");
    eprintln!("object masses (kg): pen {pen:.4}");
    for (object, m) in expected {
        let got = mass(object);
        eprintln!("  {object} {got:.4}");
        assert!((got - m).abs() < 1e-9 * m.max(1.0), "{object}: mass {got} vs {m}");
    }
    assert!(mass("cylinder-small") < pen && mass("cylinder-heavy") > 2.0 * pen);
    // `object = "pen"` is the default env exactly.
    let mut a = make_env("pen-touch", &EnvOptions::default()).unwrap();
    let mut b = with_object("pen-touch", "pen").unwrap();
    assert_eq!(a.reset(5).unwrap(), b.reset(5).unwrap());
    for t in 0..20 {
        let act: Vec<f32> = (0..24).map(|i| ((t * 3 + i) as f32 * 0.4).sin()).collect();
        assert_eq!(a.step(&act).unwrap(), b.step(&act).unwrap());
    }
}

#[test]
fn bad_options_are_typed_errors() {
    let opts = |object: Option<&str>, repeat: Option<u32>| EnvOptions {
        object: object.map(String::from),
        action_repeat: repeat,
        ..Default::default()
    };
    let err = make_env("pen-touch", &opts(Some("teapot"), None)).err().unwrap();
    match &err {
        EnvError::BadOption { option: "object", reason, .. } => {
            for o in OBJECTS {
                assert!(reason.contains(o), "{reason}");
            }
        }
        other => panic!("{other:?}"),
    }
    assert!(err.to_string().contains("teapot"));
    for (task, o) in [("pen", opts(None, Some(2))), ("quadruped-walk", opts(Some("hammer"), None)), ("pendulum", opts(Some("pen"), None))] {
        assert!(matches!(make_env(task, &o), Err(EnvError::BadOption { .. })), "{task}: {o:?}");
    }
    for bad in [0, 3, 7] {
        let err = make_env("quadruped-walk", &opts(None, Some(bad))).err().unwrap();
        assert!(matches!(err, EnvError::BadOption { option: "action_repeat", .. }), "{bad}: {err:?}");
    }
}
