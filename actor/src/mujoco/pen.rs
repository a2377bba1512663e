//! gymnasium-robotics' `AdroitHandPen-v1` (gymnasium-robotics 1.4.2,
//! `envs/adroit_hand/adroit_pen.py`) on its own MJCF assets
//! (`envs/assets/adroit_hand/adroit_pen.xml` from the venv, or
//! `$TCL_ADROIT_ASSETS`): the 24-actuator Adroit hand reorienting a pen to a
//! random goal orientation. Two tasks:
//!
//! - `pen`: v1's full 45-value observation, the fully observed control.
//! - `pen-touch`: the paper's Pen(touch): hand joint angles, the hand's 21
//!   touch sensors and the goal, **no object pose** (51 values, below).
//!
//! **Exactly v1** (read from its source): the model's actuator gains are
//! changed as v1's constructor does (wrist `gainprm[:3] = (10, 0, 0)`,
//! `biasprm[:3] = (0, -10, 0)`; fingers `(1, 0, 0)` and `(0, -1, 0)`);
//! an action in `[-1, 1]^24` (clipped) maps to `ctrl = mean + a * half_range`
//! of each actuator's `ctrlrange`; one env step is `frame_skip = 5`
//! physics steps of 2 ms (10 ms). With the pen's body position `p`, the
//! goal site `eps_ball` position `g`, the pen's unit axis `u` (top minus
//! bottom site over their distance at reset) and the goal's axis `v`:
//!
//! - `goal_distance = |p - g|`, `orientation_similarity = u . v`;
//! - reward `= -goal_distance + orientation_similarity`, `+10` if
//!   `goal_distance < 0.075` and similarity `> 0.9`, another `+50` if
//!   similarity `> 0.95`, `-5` if the pen's height `p_z < 0.075` (dropped);
//! - **success** (v1's `info["success"]`, `goal_achieved`):
//!   `goal_distance < 0.075 and orientation_similarity > 0.95`. v1 never
//!   terminates (its `step` returns `terminated = False`; the commented-out
//!   rule and the docstring's "terminated when ..." are not what it does),
//!   so neither does this env: success is an info scalar.
//!   [`EnvOptions::end_on_drop`] (`env.end_on_drop`) adds Adroit Pen v0's
//!   rule, which the paper trains on: the episode ends, terminated, at the
//!   first step the pen is dropped (that step's reward keeps its -5).
//!
//! **Episode length: 100 steps.** That is the paper's Pen-v0 (D4RL /
//! mj_envs `pen-v0`, 100 steps) and what this project uses; note that
//! gymnasium-robotics registers `AdroitHandPen-v1` with
//! `max_episode_steps=200` (set [`EnvOptions::max_episode_steps`] to 200 for
//! that).
//!
//! **Reset (v1's `reset_model`)**: `mj_resetData`; the goal orientation is
//! Euler `(roll, pitch, 0)` with roll then pitch drawn from U(-1, 1) (v1
//! uses `self.np_random.uniform` in that order; here the seed's
//! [`Rng::uniform`], same formula) and written to the target body's
//! `body_quat` through v1's `euler2quat`; the hand and pen start at `qpos0`
//! (all joints 0: the pen lying on the palm) with zero velocity;
//! `mj_forward`. [`Env::reset_to`] takes v1's `initial_state_dict` (qpos 30,
//! qvel 30, goal quaternion 4) and applies it after that reset, as v1's
//! `reset(options={"initial_state_dict": ...})` does.
//!
//! **`pen-touch` observation, 51 values** (field by field):
//!
//! | index | field | what |
//! |---|---|---|
//! | 0..24 | `hand_qpos` | the 24 hand joint angles `qpos[0..24]` (WRJ1, WRJ0, FFJ3..0, MFJ3..0, RFJ3..0, LFJ4..0, THJ4..0), as v1's first 24 |
//! | 24..45 | `touch` | the 21 `ST_Tch_*` touch sensors in model order: tips ff, mf, rf, lf, th; middle ff..th; proximal ff..th; metacarpal ff..th; palm (normal contact force, N; any contact counts) |
//! | 45..48 | `goal_position` | the goal site `eps_ball`'s position (v1's `desired_pos`) |
//! | 48..51 | `goal_axis` | the goal's unit axis `v` (v1's `desired_orien`) |
//!
//! Why these 51: the paper's Pen(touch) observes "only joint angles and
//! tactile data" and gives 51 dimensions without listing them; joints and
//! touch are 45, and a goal-conditioned task needs its goal. The goal is the
//! two quantities in the success rule, a position and an orientation, 3 + 3.
//! The goal position is constant in this task (the `eps_ball` site is
//! fixed), so it adds no information; it is included so that the goal is
//! fully specified and the input has the paper's width. Nothing of the
//! object's pose or velocity is observed (the pen's joints `qpos[24..30]`,
//! `qvel[24..30]`, its position, axis, and the pen-minus-goal differences
//! are all left out); they are in [`Info::privileged`] for the latent-state
//! probe: `object_position` (3), `object_axis` (3), `object_quat` (4, body
//! orientation), `object_velocity` (6, the object joints' `qvel`).
//!
//! **`pen` observation, 45 values, v1's**: `qpos[0..24]`, pen position (3),
//! pen joint velocities `qvel[24..30]` (6), pen axis (3), goal axis (3), pen
//! minus goal position (3), pen minus goal axis (3).
//!
//! Info scalars: `success` (0/1), `goal_distance`, `orientation_similarity`,
//! `dropped` (0/1).
//!
//! **Objects** ([`EnvOptions::object`], [`OBJECTS`]), for evaluating on
//! unseen objects without retraining: the pen's geoms are replaced in the
//! MJCF (in memory) by another object with the same body, joints and
//! `object_top`/`object_bottom` sites at its ends, so the goal rule, reward
//! and observation layout are unchanged. See [`object_geometry`].
//!
//! Not reproduced: v1's `mj_rnePostConstraint` after each step (it fills
//! `cacc`, `cfrc_int`, `cfrc_ext`, which nothing here reads; the touch
//! sensors come from `mj_step` itself).

use std::path::PathBuf;

use mujoco_rs::prelude::{MjModel, MjtObjBase, MjtSensor};
use proto::spec::{EnvSpec, ObsField};

use super::{xml, Sim};
use crate::env::{self, clip_action, Env, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step, TaskOption};
use crate::rng::Rng;

/// Physics steps per env step (v1's `frame_skip`).
pub const FRAME_SKIP: usize = 5;
/// Episode length (the paper's Pen-v0; v1 registers 200).
pub const MAX_EPISODE_STEPS: u32 = 100;
/// Success and bonus need the pen's body within this distance of the goal (m).
pub const GOAL_DISTANCE: f64 = 0.075;
/// Success (and the +50 bonus) needs the axes' dot product above this.
pub const SUCCESS_SIMILARITY: f64 = 0.95;
/// The +10 bonus needs the axes' dot product above this.
pub const BONUS_SIMILARITY: f64 = 0.9;
/// Below this height (m) the pen counts as dropped (-5).
pub const DROP_HEIGHT: f64 = 0.075;
/// Environment variable naming the Adroit assets directory.
pub const ASSETS_ENV: &str = "TCL_ADROIT_ASSETS";
/// The objects [`EnvOptions::object`] accepts; `pen` is v1's.
pub const OBJECTS: &[&str] = proto::config::PEN_OBJECTS;

const ACTIONS: usize = 24;
const HAND_JOINTS: usize = 24;
const TOUCH_SENSORS: usize = 21;

/// Which pen task.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// `pen`: v1's 45 values (object pose observed).
    Full,
    /// `pen-touch`: joints, touch, goal (51 values; no object pose).
    Touch,
}

impl Variant {
    pub fn task(self) -> &'static str {
        match self {
            Variant::Full => "pen",
            Variant::Touch => "pen-touch",
        }
    }
}

/// The Adroit assets directory: `$TCL_ADROIT_ASSETS`, else the venv's
/// `gymnasium_robotics/envs/assets/adroit_hand`.
pub fn assets_dir() -> PathBuf {
    super::dir_from_env(ASSETS_ENV, || {
        super::site_packages().join("gymnasium_robotics").join("envs").join("assets").join("adroit_hand")
    })
}

/// The object's geoms and end sites, replacing the pen's in the `Object`
/// body (`None` for `pen`: v1's file as it is). Every object lies along the
/// body's z axis like the pen, with `object_top` / `object_bottom` at its
/// ends (its axis is the goal rule's orientation):
///
/// | object | shape | size (m) | density (kg/m³) |
/// |---|---|---|---|
/// | `pen` | v1's pen: cylinder + cap, tip, clip | r 0.015, half-length 0.065 | 1500 (cap etc. 1000) |
/// | `cylinder-small` | plain cylinder, thinner | r 0.010, half-length 0.065 | 1500 |
/// | `cylinder-long` | plain cylinder, longer | r 0.015, half-length 0.100 | 1500 |
/// | `cylinder-heavy` | plain cylinder, pen-sized, 3x denser | r 0.015, half-length 0.065 | 4500 |
/// | `hammer` | handle + box head across one end | handle r 0.012, half-length 0.065; head 0.07 x 0.028 x 0.028 | 1500 |
pub fn object_geometry(object: &str) -> Option<String> {
    let sites = |half: f64| {
        format!(
            "<site name=\"object_top\" type=\"sphere\" size=\"0.005\" rgba=\"0.8 0.2 0.2 0\" pos=\"0 0 {half}\"/>\
             <site name=\"object_bottom\" type=\"sphere\" size=\"0.005\" rgba=\"0.2 0.8 0.2 0\" pos=\"0 0 -{half}\"/>"
        )
    };
    let cylinder = |radius: f64, half: f64, density: f64, rgba: &str| {
        format!(
            "<geom name=\"object\" type=\"cylinder\" size=\"{radius} {half}\" condim=\"4\" rgba=\"{rgba}\" density=\"{density}\"/>{}",
            sites(half)
        )
    };
    match object {
        "cylinder-small" => Some(cylinder(0.010, 0.065, 1500.0, ".9 .5 .2 1")),
        "cylinder-long" => Some(cylinder(0.015, 0.100, 1500.0, ".2 .7 .3 1")),
        "cylinder-heavy" => Some(cylinder(0.015, 0.065, 4500.0, ".3 .3 .3 1")),
        "hammer" => Some(format!(
            "<geom name=\"object\" type=\"cylinder\" size=\"0.012 0.065\" condim=\"4\" rgba=\".6 .4 .2 1\" density=\"1500\"/>\
             <geom name=\"head\" type=\"box\" size=\"0.035 0.014 0.014\" pos=\"0 0 0.051\" condim=\"4\" rgba=\".4 .4 .45 1\" density=\"1500\"/>{}",
            sites(0.065)
        )),
        _ => None,
    }
}

/// `adroit_pen.xml` with the pen's geoms and sites replaced by `geometry`.
pub fn swap_object(original: &str, geometry: &str) -> Result<String, xml::XmlError> {
    let mut x = xml::strip_comments(original);
    for geom in ["pen", "top", "bot", "cli"] {
        let body = xml::find_element(&x, "body", "Object")?;
        let g = xml::find_element(&x[body.clone()], "geom", geom)?;
        x.replace_range(body.start + g.start..body.start + g.end, "");
    }
    for site in ["object_top", "object_bottom"] {
        x = xml::remove_element(&x, "site", site)?;
    }
    xml::append_children(&x, "body", "Object", geometry)
}

/// The compiled pen model with `object` and v1's actuator changes (cached
/// per process; a copy per call).
pub fn pen_model(task: &str, object: &str) -> Result<Box<MjModel>, EnvError> {
    let dir = assets_dir();
    let path = dir.join("adroit_pen.xml");
    super::cached_model(&format!("adroit-pen:{object}:{}", dir.display()), || {
        if !path.is_file() {
            return Err(super::missing_asset(task, &path, ASSETS_ENV));
        }
        let mut model = match object_geometry(object) {
            None => super::compile(task, super::ModelSource { path: &path, text: None })?,
            Some(geometry) => {
                let text = std::fs::read_to_string(&path).map_err(|_| super::missing_asset(task, &path, ASSETS_ENV))?;
                let edited = swap_object(&text, &geometry).map_err(|e| EnvError::Backend {
                    task: task.into(),
                    message: format!("{} is not the Adroit pen model this env knows: {e}", path.display()),
                })?;
                let virtual_path = dir.join(format!("adroit_pen_{object}.xml"));
                super::compile(task, super::ModelSource { path: &virtual_path, text: Some(edited) })?
            }
        };
        v1_actuators(task, &mut model)?;
        Ok(model)
    })
}

/// v1's constructor: "change actuator sensitivity" (the pen's and the
/// relocate model's, whose hands are the same).
pub(crate) fn v1_actuators(task: &str, m: &mut MjModel) -> Result<(), EnvError> {
    let id = |m: &MjModel, name: &str| super::id_of(task, m, MjtObjBase::mjOBJ_ACTUATOR, name);
    let wrist = id(m, "A_WRJ1")?..=id(m, "A_WRJ0")?;
    let fingers = id(m, "A_FFJ3")?..=id(m, "A_THJ0")?;
    for (range, gain, bias) in [(wrist, 10.0, -10.0), (fingers, 1.0, -1.0)] {
        for a in range {
            // SAFETY: gain parameters are plain values; no size or index changes.
            let gains = unsafe { m.actuator_gainprm_mut() };
            gains[a][..3].copy_from_slice(&[gain, 0.0, 0.0]);
            m.actuator_biasprm_mut()[a][..3].copy_from_slice(&[0.0, bias, 0.0]);
        }
    }
    Ok(())
}

/// gymnasium-robotics' `rotations.euler2quat` (w, x, y, z), term for term.
pub fn euler2quat(euler: [f64; 3]) -> [f64; 4] {
    let (ai, aj, ak) = (euler[2] / 2.0, -euler[1] / 2.0, euler[0] / 2.0);
    let (si, sj, sk) = (ai.sin(), aj.sin(), ak.sin());
    let (ci, cj, ck) = (ai.cos(), aj.cos(), ak.cos());
    let (cc, cs) = (ci * ck, ci * sk);
    let (sc, ss) = (si * ck, si * sk);
    [cj * cc + sj * ss, cj * cs - sj * sc, -(cj * ss + sj * cc), cj * sc - sj * cs]
}

/// Ids and addresses the env reads every step.
#[derive(Debug, Clone)]
struct Ids {
    target: usize,
    object: usize,
    eps_ball: usize,
    object_top: usize,
    object_bottom: usize,
    target_top: usize,
    target_bottom: usize,
    touch: Vec<usize>,
}

impl Ids {
    fn new(task: &str, m: &MjModel) -> Result<Self, EnvError> {
        let body = |n| super::id_of(task, m, MjtObjBase::mjOBJ_BODY, n);
        let site = |n| super::id_of(task, m, MjtObjBase::mjOBJ_SITE, n);
        let touch: Vec<usize> = m
            .sensor_type()
            .iter()
            .enumerate()
            .filter(|(_, t)| **t == MjtSensor::mjSENS_TOUCH)
            .map(|(i, _)| m.sensor_adr()[i] as usize)
            .collect();
        let (nq, nv, nu) = (m.nq() as usize, m.nv() as usize, m.nu() as usize);
        if (nq, nv, nu, touch.len()) != (30, 30, ACTIONS, TOUCH_SENSORS) {
            return Err(EnvError::Backend {
                task: task.into(),
                message: format!("unexpected Adroit pen model (nq, nv, nu, touch sensors) = {:?}", (nq, nv, nu, touch.len())),
            });
        }
        Ok(Ids {
            target: body("target")?,
            object: body("Object")?,
            eps_ball: site("eps_ball")?,
            object_top: site("object_top")?,
            object_bottom: site("object_bottom")?,
            target_top: site("target_top")?,
            target_bottom: site("target_bottom")?,
            touch,
        })
    }
}

fn v1_layout() -> Vec<ObsField> {
    let inf = f32::INFINITY;
    vec![
        hand_field(),
        ObsField::new("object_position", 3, -inf, inf),
        ObsField::new("object_velocity", 6, -inf, inf),
        ObsField::new("object_axis", 3, -1.0, 1.0),
        ObsField::new("goal_axis", 3, -1.0, 1.0),
        ObsField::new("object_minus_goal_position", 3, -inf, inf),
        ObsField::new("object_minus_goal_axis", 3, -2.0, 2.0),
    ]
}

fn hand_field() -> ObsField {
    let pi = std::f32::consts::PI;
    ObsField::new("hand_qpos", HAND_JOINTS, -pi, pi)
}

/// The options the pen tasks take.
pub const OPTIONS: &[TaskOption] = &[TaskOption::Object, TaskOption::EndOnDrop];

/// The spec of a pen task with `options` (checked: a known object, no
/// option the pen tasks do not take). Pure: no model is loaded.
pub fn spec_with(variant: Variant, options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    let task = variant.task();
    options.check(task, OPTIONS)?;
    let object = options.object.as_deref().unwrap_or("pen");
    if !OBJECTS.contains(&object) {
        return Err(EnvError::BadOption {
            task: task.into(),
            option: "object",
            reason: format!("unknown object '{object}'; known objects: {}", OBJECTS.join(", ")),
        });
    }
    env::apply_episode_limit(spec(variant), options)
}

/// The spec of a pen task.
pub fn spec(variant: Variant) -> EnvSpec {
    let inf = f32::INFINITY;
    let obs = match variant {
        Variant::Full => v1_layout(),
        Variant::Touch => vec![
            hand_field(),
            ObsField::new("touch", TOUCH_SENSORS, 0.0, inf),
            ObsField::new("goal_position", 3, -inf, inf),
            ObsField::new("goal_axis", 3, -1.0, 1.0),
        ],
    };
    EnvSpec {
        name: variant.task().into(),
        obs,
        action_dim: ACTIONS,
        action_low: vec![-1.0; ACTIONS],
        action_high: vec![1.0; ACTIONS],
        max_episode_steps: MAX_EPISODE_STEPS,
        control_period_s: 0.002 * FRAME_SKIP as f64,
        info: vec!["success".into(), "goal_distance".into(), "orientation_similarity".into(), "dropped".into()],
        privileged: vec![
            ObsField::new("object_position", 3, -inf, inf),
            ObsField::new("object_axis", 3, -1.0, 1.0),
            ObsField::new("object_quat", 4, -1.0, 1.0),
            ObsField::new("object_velocity", 6, -inf, inf),
        ],
        init_state: vec![
            ObsField::new("qpos", 30, -1000.0, 1000.0),
            ObsField::new("qvel", 30, -1.0e4, 1.0e4),
            ObsField::new("goal_quat", 4, -1.0, 1.0),
        ],
    }
}

/// What one step computes from the state (v1's step, after the physics).
#[derive(Debug, Clone, Copy)]
struct Goal {
    object_position: [f64; 3],
    goal_position: [f64; 3],
    object_axis: [f64; 3],
    goal_axis: [f64; 3],
    distance: f64,
    similarity: f64,
}

impl Goal {
    fn success(&self) -> bool {
        self.distance < GOAL_DISTANCE && self.similarity > SUCCESS_SIMILARITY
    }

    fn dropped(&self) -> bool {
        self.object_position[2] < DROP_HEIGHT
    }

    /// v1's dense reward.
    fn reward(&self) -> f64 {
        let mut r = -self.distance + self.similarity;
        if self.distance < GOAL_DISTANCE && self.similarity > BONUS_SIMILARITY {
            r += 10.0;
        }
        if self.distance < GOAL_DISTANCE && self.similarity > SUCCESS_SIMILARITY {
            r += 50.0;
        }
        if self.dropped() {
            r -= 5.0;
        }
        r
    }
}

fn sub(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}

fn dot(a: &[f64; 3], b: &[f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}

/// An Adroit pen environment (either variant, any object).
pub struct Pen {
    spec: EnvSpec,
    variant: Variant,
    object: String,
    sim: Sim,
    ids: Ids,
    actuators: super::ActuatorMap,
    object_length: f64,
    target_length: f64,
    initial: Vec<f64>,
    clock: EpisodeClock,
    /// [`EnvOptions::end_on_drop`].
    end_on_drop: bool,
}

impl std::fmt::Debug for Pen {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pen").field("task", &self.spec.name).field("object", &self.object).finish()
    }
}

impl Pen {
    pub fn new(variant: Variant, options: &EnvOptions) -> Result<Self, EnvError> {
        let task = variant.task();
        let spec = spec_with(variant, options)?;
        let object = options.object.as_deref().unwrap_or("pen");
        let model = pen_model(task, object)?;
        let ids = Ids::new(task, &model)?;
        let actuators = super::ActuatorMap::new(&model);
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(Pen {
            spec,
            variant,
            object: object.into(),
            sim: Sim::new(model),
            ids,
            actuators,
            object_length: 1.0,
            target_length: 1.0,
            initial: Vec::new(),
            clock,
            end_on_drop: options.end_on_drop,
        })
    }

    /// The object in the hand.
    pub fn object(&self) -> &str {
        &self.object
    }

    /// The compiled model (read-only), e.g. for the object's mass.
    pub fn model(&self) -> &MjModel {
        self.sim.model()
    }

    /// The simulation state `qpos` (30: hand joints, then the object's
    /// 3 slide and 3 hinge joints), for comparisons with v1.
    pub fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }

    /// Touch sensor readings (21, the `touch` field's order).
    pub fn touch(&self) -> Vec<f64> {
        let s = self.sim.sensordata();
        self.ids.touch.iter().map(|&a| s[a]).collect()
    }

    fn site(&self, id: usize) -> [f64; 3] {
        self.sim.site_xpos()[id]
    }

    fn goal(&self) -> Goal {
        let object_position = self.sim.xpos()[self.ids.object];
        let goal_position = self.site(self.ids.eps_ball);
        let ou = sub(&self.site(self.ids.object_top), &self.site(self.ids.object_bottom));
        let gu = sub(&self.site(self.ids.target_top), &self.site(self.ids.target_bottom));
        let object_axis = ou.map(|x| x / self.object_length);
        let goal_axis = gu.map(|x| x / self.target_length);
        let d = sub(&object_position, &goal_position);
        Goal { object_position, goal_position, object_axis, goal_axis, distance: dot(&d, &d).sqrt(), similarity: dot(&object_axis, &goal_axis) }
    }

    fn observation(&self, g: &Goal) -> Vec<f32> {
        let q = self.sim.qpos();
        let mut o = Vec::with_capacity(self.spec.obs_dim());
        super::push_f32(&mut o, &q[..HAND_JOINTS]);
        match self.variant {
            Variant::Full => {
                super::push_f32(&mut o, &g.object_position);
                super::push_f32(&mut o, &self.sim.qvel()[HAND_JOINTS..]);
                super::push_f32(&mut o, &g.object_axis);
                super::push_f32(&mut o, &g.goal_axis);
                super::push_f32(&mut o, &sub(&g.object_position, &g.goal_position));
                super::push_f32(&mut o, &sub(&g.object_axis, &g.goal_axis));
            }
            Variant::Touch => {
                let s = self.sim.sensordata();
                o.extend(self.ids.touch.iter().map(|&a| s[a] as f32));
                super::push_f32(&mut o, &g.goal_position);
                super::push_f32(&mut o, &g.goal_axis);
            }
        }
        o
    }

    fn info(&self, g: &Goal) -> Info {
        let flag = |b: bool| if b { 1.0 } else { 0.0 };
        let mut privileged = Vec::with_capacity(16);
        super::push_f32(&mut privileged, &g.object_position);
        super::push_f32(&mut privileged, &g.object_axis);
        super::push_f32(&mut privileged, &self.sim.xquat()[self.ids.object]);
        super::push_f32(&mut privileged, &self.sim.qvel()[HAND_JOINTS..]);
        Info { scalars: vec![flag(g.success()), g.distance, g.similarity, flag(g.dropped())], privileged }
    }

    fn set_goal_quat(&mut self, quat: [f64; 4]) {
        // SAFETY: a body's orientation offset is a plain value; no size or index changes.
        unsafe { self.sim.model_mut() }.body_quat_mut()[self.ids.target] = quat;
    }

    /// v1's `reset` + `reset_model`.
    fn reset_model(&mut self, seed: u64) {
        let mut rng = Rng::seed_from(seed);
        let roll = rng.uniform(-1.0, 1.0);
        let pitch = rng.uniform(-1.0, 1.0);
        self.sim.reset();
        self.set_goal_quat(euler2quat([roll, pitch, 0.0]));
        // set_state(init_qpos, init_qvel): qpos0 and zeros, as mj_resetData left them.
        self.sim.forward();
        let length = |s: &Self, top, bottom| {
            let d = sub(&s.site(top), &s.site(bottom));
            dot(&d, &d).sqrt()
        };
        self.object_length = length(self, self.ids.object_top, self.ids.object_bottom);
        self.target_length = length(self, self.ids.target_top, self.ids.target_bottom);
    }

    fn start(&mut self) -> Reset {
        let mut initial = Vec::with_capacity(64);
        initial.extend_from_slice(self.sim.qpos());
        initial.extend_from_slice(self.sim.qvel());
        initial.extend_from_slice(&self.sim.model().body_quat()[self.ids.target]);
        self.initial = initial;
        self.clock.start();
        let g = self.goal();
        Reset { obs: self.observation(&g), info: self.info(&g) }
    }
}

impl Env for Pen {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError> {
        self.reset_model(seed);
        Ok(self.start())
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check_running(&self.spec.name)?;
        let a = clip_action::<ACTIONS>(&self.spec, action)?;
        self.actuators.apply(&mut self.sim, &a);
        // (v1 runs on after a divergence; so does this conformant env.)
        let _ = super::step_physics(&mut self.sim, FRAME_SKIP);
        let g = self.goal();
        let terminated = self.end_on_drop && g.dropped();
        let truncated = self.clock.tick(terminated);
        Ok(Step { obs: self.observation(&g), reward: g.reward() as f32, terminated, truncated, info: self.info(&g), cut: false })
    }

    /// v1's `initial_state_dict`: `[qpos (30), qvel (30), goal quaternion
    /// (w, x, y, z)]`, applied after the seed's reset (which only fixes
    /// the goal the state's goal then replaces).
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        self.reset_model(seed);
        self.set_goal_quat([state[60], state[61], state[62], state[63]]);
        self.sim.qpos_mut().copy_from_slice(&state[..30]);
        self.sim.qvel_mut().copy_from_slice(&state[30..60]);
        self.sim.forward();
        Ok(self.start())
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        (!self.initial.is_empty()).then(|| self.initial.clone())
    }
}

/// Path of the v1 model file (for messages and tests).
pub fn model_path() -> PathBuf {
    assets_dir().join("adroit_pen.xml")
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler2quat_matches_hand_values() {
        let q = euler2quat([0.0, 0.0, 0.0]);
        assert_eq!(q, [1.0, 0.0, 0.0, 0.0]);
        // roll 90 degrees about x: (cos 45, sin 45, 0, 0).
        let q = euler2quat([std::f64::consts::FRAC_PI_2, 0.0, 0.0]);
        let h = std::f64::consts::FRAC_1_SQRT_2;
        assert!((q[0] - h).abs() < 1e-15 && (q[1] - h).abs() < 1e-15 && q[2].abs() < 1e-15 && q[3].abs() < 1e-15, "{q:?}");
        // pitch 90 degrees about y: (cos 45, 0, sin 45, 0).
        let q = euler2quat([0.0, std::f64::consts::FRAC_PI_2, 0.0]);
        assert!((q[0] - h).abs() < 1e-15 && (q[2] - h).abs() < 1e-15 && q[1].abs() < 1e-15, "{q:?}");
    }

    #[test]
    fn reward_and_success_follow_v1_thresholds() {
        let g = |distance: f64, similarity: f64, z: f64| Goal {
            object_position: [0.0, 0.0, z],
            goal_position: [0.0; 3],
            object_axis: [0.0; 3],
            goal_axis: [0.0; 3],
            distance,
            similarity,
        };
        let far = g(0.2, 0.99, 0.2);
        assert!(!far.success() && (far.reward() - (-0.2 + 0.99)).abs() < 1e-12);
        let near = g(0.05, 0.92, 0.2);
        assert!(!near.success() && (near.reward() - (-0.05 + 0.92 + 10.0)).abs() < 1e-12);
        let done = g(0.05, 0.96, 0.2);
        assert!(done.success() && (done.reward() - (-0.05 + 0.96 + 60.0)).abs() < 1e-12);
        let edge = g(0.075, 0.99, 0.2);
        assert!(!edge.success(), "distance must be strictly below 0.075");
        let dropped = g(0.3, 0.1, 0.05);
        assert!(dropped.dropped() && (dropped.reward() - (-0.3 + 0.1 - 5.0)).abs() < 1e-12);
    }

    #[test]
    fn object_swap_replaces_the_pen_geoms_only() {
        let original = r#"<mujoco><worldbody>
            <body name="Object" pos="0 -0.2 0.25"><joint name="OBJTx" type="slide"/>
              <geom name="pen" type="cylinder" size="0.015 0.065"/>
              <geom name="top" type="cylinder"/><geom name="bot" type="cylinder"/><geom name="cli" type="box"/>
              <site name="object_top" pos="0 0 0.065"/><site name="object_bottom" pos="0 0 -0.065"/>
            </body>
            <body name="target"><site name="target_top"/><geom name="t_top"/></body>
          </worldbody></mujoco>"#;
        let x = swap_object(original, &object_geometry("cylinder-long").unwrap()).unwrap();
        let body = &x[xml::find_element(&x, "body", "Object").unwrap()];
        assert!(body.contains("OBJTx") && body.contains("size=\"0.015 0.1\"") && !body.contains("name=\"cli\""), "{body}");
        assert!(body.contains("pos=\"0 0 0.1\"") && body.contains("pos=\"0 0 -0.1\""), "{body}");
        assert!(x.contains("name=\"t_top\""), "the target is untouched");
        for o in OBJECTS {
            assert_eq!(object_geometry(o).is_none(), *o == "pen");
        }
    }
}
