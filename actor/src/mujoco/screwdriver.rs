//! `pick-screwdriver-touch`: the paper's real-robot "Pick Screwdriver" task
//! (Section V-C) in simulation, on the 30-actuator Adroit hand and arm of
//! gymnasium-robotics' `AdroitHandRelocate-v1` (its `adroit_relocate.xml`
//! from the venv, or `$TCL_ADROIT_ASSETS`). The hand, palm down above a
//! table, must pick up a screwdriver lying across a rack below it and hold
//! it wrapped against the palm, feeling only touch, fingertip forces and
//! its own joints. No public simulation of the task exists; this one goes
//! beyond the paper.
//!
//! **The scene** (the relocate file edited in memory; the hand, arm,
//! actuators and assets are v1's): the table top at z = 0.10 m; a rack of
//! two posts (tops at z = 0.14 m, at x = ±0.085 m, y = -0.14 m) under the
//! fingers' base; the object on the rack along the world x axis (across
//! the fingers), on a free joint; v1's target site and ball removed; a
//! `side` camera added for pictures. v1's actuator changes are applied (wrist
//! gains 10, fingers 1; the arm keeps the file's 500 / -200), an action in
//! `[-1, 1]^30` (clipped) maps to `ctrl = mean + a * half_range` of each
//! actuator's `ctrlrange`, an env step is 5 physics steps of 2 ms (10 ms).
//! The arm's lift joint `ARTy` (0 at its bottom, 0.2 m up) starts at 0.
//!
//! **Reset**: `mj_resetData`; the object level on the rack (its frame at
//! the rack's top plus the radius of the part that lies there), shifted by
//! U(-0.01, 0.01) m in x and y and turned by U(-0.1, 0.1) rad about z
//! (drawn in that order); then 0.2 s of physics with the arm and hand held
//! in place, in which the object settles as it lies (the drivers tip onto
//! their shaft); velocities zeroed, the clock at 0, `mj_forward`.
//! [`Env::reset_to`] takes `qpos` (37: 30 arm and hand joints, the object's
//! free joint position and quaternion) and `qvel` (36).
//!
//! **Reward** (the paper gives its ends, not its formula: "near the initial
//! pose, the episode return is around 200; picked up at palm level, close
//! to 300"): with the object's position `p`, its long axis `u` and the
//! target pose (position `p*` = [`TARGET_POSITION`], axis the world x),
//! the pose distance `D = |p - p*| + 0.05 m (1 - |u . x|)` and per step
//! `r = 1 + 0.5 exp(-(D / 0.05 m)^2)`. 200 steps: a screwdriver left on the
//! rack (D ≈ 0.17 m) returns ≈ 200, one held at the target from the start
//! 300. The target is the pose of the training driver wrapped against the
//! palm with the arm lifted to the top, as the reference grasp
//! ([`ScrewdriverHeuristic`]) holds it.
//!
//! **Success** (info scalar, checked at an episode's end by evaluation):
//! `D < 0.04 m` (held at palm level). Episodes are never terminated; they
//! are truncated at 200 steps (v1 relocate's limit).
//!
//! **Observation, 111 values** (the paper's list: "force vectors and
//! contact points for each finger, tactile sensor values, the robot's joint
//! angles, and the action from the last step"):
//!
//! | index | field | what |
//! |---|---|---|
//! | 0..15 | `finger_force` | per fingertip (ff, mf, rf, lf, th distal phalanx), the contact force on it in its own frame (N), as a fingertip 6-axis sensor gives it ([`super::fingertip`]) |
//! | 15..30 | `finger_contact_point` | per fingertip, where that force acts, in its frame (m; 0 without contact) |
//! | 30..51 | `touch` | the hand's 21 touch sensors, pen-touch's order |
//! | 51..81 | `joint_qpos` | the 30 arm and hand joint angles (ARTx..ARRz, WRJ1..THJ0) |
//! | 81..111 | `last_action` | the previous step's action after clipping (0 at reset) |
//!
//! Never the object's pose: it is in [`Info::privileged`] for the latent
//! probe and the heuristic (`object_position` 3, `object_quat` 4,
//! `object_velocity` 6, `palm_position` 3: the `S_grasp` site).
//! Info scalars: `success`, `pose_distance` (D), `lift` (the object's
//! height above where it was at the episode's start, m).
//!
//! **Objects** ([`OBJECTS`], `env.object`; Table I's): every one lies on the
//! same rack, centred under the fingers, so the observation layout and
//! reward stay the same. See [`object_geometry`].

use std::path::PathBuf;

use mujoco_rs::prelude::{MjModel, MjtObjBase, MjtSensor};
use proto::spec::{EnvSpec, ObsField};

use super::fingertip::{self, FingertipContact};
use super::{xml, Sim};
use crate::env::{self, clip_action, Env, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step, TaskOption};
use crate::rng::Rng;

pub const TASK: &str = "pick-screwdriver-touch";
/// Physics steps per env step (v1 relocate's `frame_skip`).
pub const FRAME_SKIP: usize = 5;
/// Episode length (v1 relocate's).
pub const MAX_EPISODE_STEPS: u32 = 200;
/// The target position of the object's frame (m, world).
pub const TARGET_POSITION: [f64; 3] = [-0.008, -0.190, 0.311];
/// Metres of pose distance one unit of axis misalignment `1 - |u . x|` costs.
pub const AXIS_WEIGHT: f64 = 0.05;
/// The width of the reward's bump (m).
pub const REWARD_WIDTH: f64 = 0.05;
/// Success: the pose distance at the end is below this (m).
pub const SUCCESS_DISTANCE: f64 = 0.04;
/// The table top's height (m).
pub const TABLE_TOP: f64 = 0.10;
/// The rack posts' top height (m); the objects lie on it.
pub const RACK_TOP: f64 = 0.14;
/// The rack posts' x positions are ± this (m).
pub const RACK_X: f64 = 0.085;
/// Where the objects lie (x, y of their frame, m).
pub const REST_XY: [f64; 2] = [-0.007, -0.14];
/// The reset's shift of the object in x and y: U(-this, this) m.
pub const SHIFT: f64 = 0.01;
/// The reset's turn about z: U(-this, this) rad.
pub const TURN: f64 = 0.1;
/// Physics steps (2 ms) at reset in which the object settles on the rack.
pub const SETTLE_STEPS: usize = 100;
/// Armature of the object's free joint (kg, kg m²): added inertia that
/// keeps a thin object struck by the hand from spinning the explicit
/// integrator unstable (without it, 4 of 100 random-action episodes
/// diverged); about a tenth of the driver's inertia about its axis.
pub const OBJECT_ARMATURE: f64 = 1e-6;
/// The objects `env.object` accepts; `driver` is trained on.
pub const OBJECTS: &[&str] = proto::config::DRIVER_OBJECTS;
/// The options the task takes.
pub const OPTIONS: &[TaskOption] = &[TaskOption::Object];

const ACTIONS: usize = 30;
const TOUCH_SENSORS: usize = 21;
/// The fingertip bodies, in observation order.
pub const FINGERTIPS: [&str; 5] = ["ffdistal", "mfdistal", "rfdistal", "lfdistal", "thdistal"];
const NQ: usize = 37;
const NV: usize = 36;
const OBJECT_QPOS: usize = 30;

/// One object: its geoms (in the object's frame, long axis along x) and
/// its radius where it rests on the rack.
#[derive(Debug, Clone, PartialEq)]
pub struct ObjectGeometry {
    pub geoms: String,
    /// The radius of the part that lies on the rack (its frame is this
    /// high above the rack top).
    pub rest_radius: f64,
}

/// Table I's objects as MJCF geoms. Densities in kg/m³; friction is the
/// sliding coefficient (MuJoCo's torsional and rolling defaults kept).
///
/// | object | parts (x from .. to, m) | radius (m) | density | friction |
/// |---|---|---|---|---|
/// | `driver` | handle -0.02..0.10; shaft -0.12..-0.02 | 0.015; 0.004 | 900; 7800 | 1.0; 0.6 |
/// | `driver-small` | handle -0.02..0.09; shaft -0.10..-0.02 | 0.011; 0.003 | 900; 7800 | 1.0; 0.6 |
/// | `core-of-wrap` (a wrap film's cardboard core) | -0.15..0.15 | 0.012 | 400 | 0.8 |
/// | `rack-post` (longer, thicker) | -0.20..0.20 | 0.020 | 600 | 0.6 |
/// | `hammer` | handle -0.09..0.17; steel head 0.024 x 0.08 x 0.024 (across, lying on the left post) at x = -0.085 | 0.013 | 700; 7800 | 0.9 |
pub fn object_geometry(object: &str) -> Option<ObjectGeometry> {
    let cyl = |name: &str, r: f64, x0: f64, x1: f64, density: f64, friction: f64, rgba: &str| {
        format!(
            "<geom name=\"{name}\" type=\"cylinder\" size=\"{r} {}\" pos=\"{} 0 0\" euler=\"0 1.5707963267948966 0\" \
             condim=\"4\" density=\"{density}\" friction=\"{friction} 0.005 0.0001\" rgba=\"{rgba}\"/>",
            (x1 - x0) / 2.0,
            (x0 + x1) / 2.0
        )
    };
    let (geoms, rest_radius) = match object {
        "driver" => (cyl("object", 0.015, -0.02, 0.10, 900.0, 1.0, ".8 .3 .1 1") + &cyl("shaft", 0.004, -0.12, -0.02, 7800.0, 0.6, ".7 .7 .75 1"), 0.015),
        "driver-small" => (cyl("object", 0.011, -0.02, 0.09, 900.0, 1.0, ".2 .4 .8 1") + &cyl("shaft", 0.003, -0.10, -0.02, 7800.0, 0.6, ".7 .7 .75 1"), 0.011),
        "core-of-wrap" => (cyl("object", 0.012, -0.15, 0.15, 400.0, 0.8, ".85 .75 .55 1"), 0.012),
        "rack-post" => (cyl("object", 0.020, -0.20, 0.20, 600.0, 0.6, ".6 .6 .65 1"), 0.020),
        "hammer" => (
            cyl("object", 0.013, -0.09, 0.17, 700.0, 0.9, ".6 .4 .2 1")
                + "<geom name=\"head\" type=\"box\" size=\"0.012 0.04 0.012\" pos=\"-0.085 0 0\" condim=\"4\" density=\"7800\" \
                   friction=\"0.9 0.005 0.0001\" rgba=\".4 .4 .45 1\"/>",
            0.013,
        ),
        _ => return None,
    };
    Some(ObjectGeometry { geoms, rest_radius })
}

/// `adroit_relocate.xml` made into the scene: its table replaced by ours
/// (table, rack, a side camera), its ball by `object` on a free joint at
/// its rest pose, its target site removed.
pub fn scene(original: &str, object: &ObjectGeometry) -> Result<String, xml::XmlError> {
    let x = xml::strip_comments(original);
    let z_top = TABLE_TOP;
    let post_half = (RACK_TOP - TABLE_TOP) / 2.0;
    let table = format!(
        "<body name=\"table\">\
         <geom name=\"table_top\" size=\"0.45 0.45 0.025\" pos=\"0 0 {}\" type=\"box\" material=\"tablecube\"/>\
         <geom name=\"rack_left\" size=\"0.012 0.03 {post_half}\" pos=\"-{RACK_X} {y} {zc}\" type=\"box\" rgba=\".5 .5 .55 1\"/>\
         <geom name=\"rack_right\" size=\"0.012 0.03 {post_half}\" pos=\"{RACK_X} {y} {zc}\" type=\"box\" rgba=\".5 .5 .55 1\"/>\
         <camera name=\"side\" pos=\"0.5 -0.05 0.40\" xyaxes=\"-0.23 0.97 0 -0.24 -0.06 0.97\"/>\
         </body>",
        z_top - 0.025,
        y = REST_XY[1],
        zc = (RACK_TOP + TABLE_TOP) / 2.0,
    );
    let body = format!(
        "<body name=\"Object\" pos=\"{} {} {}\"><joint name=\"object_free\" type=\"free\" armature=\"{OBJECT_ARMATURE}\"/>{}</body>",
        REST_XY[0],
        REST_XY[1],
        RACK_TOP + object.rest_radius,
        object.geoms
    );
    let r = xml::find_element(&x, "body", "table")?;
    let x = format!("{}{}{}", &x[..r.start], table, &x[r.end..]);
    let r = xml::find_element(&x, "body", "Object")?;
    let x = format!("{}{}{}", &x[..r.start], body, &x[r.end..]);
    xml::remove_element(&x, "site", "target")
}

/// The Adroit assets directory (the pen tasks' [`super::pen::assets_dir`]).
pub fn model_path() -> PathBuf {
    super::pen::assets_dir().join("adroit_relocate.xml")
}

/// The compiled scene with `object` and v1's actuator changes (cached per
/// process; a copy per call).
pub fn screwdriver_model(object: &str) -> Result<Box<MjModel>, EnvError> {
    let path = model_path();
    let geometry = object_geometry(object).ok_or_else(|| unknown_object(object))?;
    super::cached_model(&format!("screwdriver:{object}:{}", path.display()), || {
        if !path.is_file() {
            return Err(super::missing_asset(TASK, &path, super::pen::ASSETS_ENV));
        }
        let text = std::fs::read_to_string(&path).map_err(|_| super::missing_asset(TASK, &path, super::pen::ASSETS_ENV))?;
        let edited = scene(&text, &geometry).map_err(|e| EnvError::Backend {
            task: TASK.into(),
            message: format!("{} is not the Adroit relocate model this env knows: {e}", path.display()),
        })?;
        let virtual_path = path.with_file_name(format!("adroit_screwdriver_{object}.xml"));
        let mut model = super::compile(TASK, super::ModelSource { path: &virtual_path, text: Some(edited) })?;
        super::pen::v1_actuators(TASK, &mut model)?;
        Ok(model)
    })
}

fn unknown_object(object: &str) -> EnvError {
    EnvError::BadOption { task: TASK.into(), option: "object", reason: format!("unknown object '{object}'; known objects: {}", OBJECTS.join(", ")) }
}

/// The task's spec under `options` (checked). Pure: no model is loaded.
pub fn spec_with(options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    options.check(TASK, OPTIONS)?;
    let object = options.object.as_deref().unwrap_or(OBJECTS[0]);
    if !OBJECTS.contains(&object) {
        return Err(unknown_object(object));
    }
    env::apply_episode_limit(spec(), options)
}

/// The task's spec.
pub fn spec() -> EnvSpec {
    let inf = f32::INFINITY;
    let pi = std::f32::consts::PI;
    EnvSpec {
        name: TASK.into(),
        obs: vec![
            ObsField::new("finger_force", 15, -inf, inf),
            ObsField::new("finger_contact_point", 15, -inf, inf),
            ObsField::new("touch", TOUCH_SENSORS, 0.0, inf),
            ObsField::new("joint_qpos", ACTIONS, -pi, pi),
            ObsField::new("last_action", ACTIONS, -1.0, 1.0),
        ],
        action_dim: ACTIONS,
        action_low: vec![-1.0; ACTIONS],
        action_high: vec![1.0; ACTIONS],
        max_episode_steps: MAX_EPISODE_STEPS,
        control_period_s: 0.002 * FRAME_SKIP as f64,
        info: vec!["success".into(), "pose_distance".into(), "lift".into()],
        privileged: vec![
            ObsField::new("object_position", 3, -inf, inf),
            ObsField::new("object_quat", 4, -1.0, 1.0),
            ObsField::new("object_velocity", 6, -inf, inf),
            ObsField::new("palm_position", 3, -inf, inf),
        ],
        init_state: vec![ObsField::new("qpos", NQ, -1000.0, 1000.0), ObsField::new("qvel", NV, -1.0e4, 1.0e4)],
    }
}

/// The pose distance `D` of (position, long axis) to the target.
pub fn pose_distance(position: &[f64; 3], axis: &[f64; 3]) -> f64 {
    let d = [position[0] - TARGET_POSITION[0], position[1] - TARGET_POSITION[1], position[2] - TARGET_POSITION[2]];
    fingertip::norm(&d) + AXIS_WEIGHT * (1.0 - axis[0].abs())
}

/// The per-step reward of a pose distance.
pub fn pick_reward(distance: f64) -> f64 {
    1.0 + 0.5 * (-(distance / REWARD_WIDTH).powi(2)).exp()
}

/// Ids the env reads every step.
#[derive(Debug, Clone)]
struct Ids {
    object: usize,
    palm: usize,
    fingertips: [usize; 5],
    touch: Vec<usize>,
}

impl Ids {
    fn new(m: &MjModel) -> Result<Self, EnvError> {
        let body = |n| super::id_of(TASK, m, MjtObjBase::mjOBJ_BODY, n);
        let touch: Vec<usize> = m
            .sensor_type()
            .iter()
            .enumerate()
            .filter(|(_, t)| **t == MjtSensor::mjSENS_TOUCH)
            .map(|(i, _)| m.sensor_adr()[i] as usize)
            .collect();
        let (nq, nv, nu) = (m.nq() as usize, m.nv() as usize, m.nu() as usize);
        if (nq, nv, nu, touch.len()) != (NQ, NV, ACTIONS, TOUCH_SENSORS) {
            return Err(EnvError::Backend {
                task: TASK.into(),
                message: format!("unexpected Adroit relocate model (nq, nv, nu, touch sensors) = {:?}", (nq, nv, nu, touch.len())),
            });
        }
        let mut fingertips = [0; 5];
        for (f, name) in fingertips.iter_mut().zip(FINGERTIPS) {
            *f = body(name)?;
        }
        Ok(Ids { object: body("Object")?, palm: super::id_of(TASK, m, MjtObjBase::mjOBJ_SITE, "S_grasp")?, fingertips, touch })
    }
}

/// The object's long axis (its frame's x) in world coordinates.
fn long_axis(sim: &Sim, body: usize) -> [f64; 3] {
    let r = sim.xmat()[body];
    [r[0], r[3], r[6]]
}

/// The simulated pick-screwdriver task.
pub struct PickScrewdriver {
    spec: EnvSpec,
    object: String,
    sim: Sim,
    ids: Ids,
    actuators: super::ActuatorMap,
    last_action: [f32; ACTIONS],
    /// The last observation and info returned (a cut step returns them again).
    last_obs: Vec<f32>,
    last_info: Info,
    /// The object's height at the episode's start (its `lift` is from there).
    rest_z: f64,
    initial: Vec<f64>,
    clock: EpisodeClock,
}

impl std::fmt::Debug for PickScrewdriver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PickScrewdriver").field("object", &self.object).finish()
    }
}

impl PickScrewdriver {
    pub fn new(options: &EnvOptions) -> Result<Self, EnvError> {
        let spec = spec_with(options)?;
        let object = options.object.as_deref().unwrap_or(OBJECTS[0]).to_string();
        let model = screwdriver_model(&object)?;
        let ids = Ids::new(&model)?;
        let actuators = super::ActuatorMap::new(&model);
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(PickScrewdriver { spec, object, sim: Sim::new(model), ids, actuators, last_action: [0.0; ACTIONS], last_obs: Vec::new(), last_info: Info::default(), rest_z: 0.0, initial: Vec::new(), clock })
    }

    pub fn object(&self) -> &str {
        &self.object
    }

    /// The compiled model (read-only), e.g. for the object's mass.
    pub fn model(&self) -> &MjModel {
        self.sim.model()
    }

    /// The simulation state `qpos` (37).
    pub fn qpos(&self) -> &[f64] {
        self.sim.qpos()
    }

    /// The fingertip sensor readings, [`FINGERTIPS`] order.
    pub fn fingertips(&self) -> [FingertipContact; 5] {
        self.ids.fingertips.map(|b| fingertip::fingertip_contact(&self.sim, b))
    }

    fn distance(&self) -> f64 {
        pose_distance(&self.sim.xpos()[self.ids.object], &long_axis(&self.sim, self.ids.object))
    }

    fn observation(&self) -> Vec<f32> {
        let mut o = Vec::with_capacity(self.spec.obs_dim());
        let tips = self.fingertips();
        for t in &tips {
            super::push_f32(&mut o, &t.force);
        }
        for t in &tips {
            super::push_f32(&mut o, &t.point);
        }
        let s = self.sim.sensordata();
        o.extend(self.ids.touch.iter().map(|&a| s[a] as f32));
        super::push_f32(&mut o, &self.sim.qpos()[..ACTIONS]);
        o.extend_from_slice(&self.last_action);
        o
    }

    /// The step's info, `d` its pose distance.
    fn info(&self, d: f64) -> Info {
        let p = self.sim.xpos()[self.ids.object];
        let mut privileged = Vec::with_capacity(16);
        super::push_f32(&mut privileged, &p);
        super::push_f32(&mut privileged, &self.sim.xquat()[self.ids.object]);
        super::push_f32(&mut privileged, &self.sim.qvel()[ACTIONS..]);
        super::push_f32(&mut privileged, &self.sim.site_xpos()[self.ids.palm]);
        let success = if d < SUCCESS_DISTANCE { 1.0 } else { 0.0 };
        Info { scalars: vec![success, d, p[2] - self.rest_z], privileged }
    }

    fn reset_model(&mut self, seed: u64) {
        let mut rng = Rng::seed_from(seed);
        let dx = rng.uniform(-SHIFT, SHIFT);
        let dy = rng.uniform(-SHIFT, SHIFT);
        let yaw = rng.uniform(-TURN, TURN);
        self.sim.reset();
        let q = self.sim.qpos_mut();
        q[OBJECT_QPOS] += dx;
        q[OBJECT_QPOS + 1] += dy;
        q[OBJECT_QPOS + 3..OBJECT_QPOS + 7].copy_from_slice(&[(yaw / 2.0).cos(), 0.0, 0.0, (yaw / 2.0).sin()]);
        self.settle();
    }

    /// [`SETTLE_STEPS`] of physics with the arm and hand held where they
    /// are: the object comes to rest on the rack as it lies (the drivers on
    /// handle and shaft), so that an episode starts at rest. The clock is
    /// set back to 0.
    fn settle(&mut self) {
        let hand: Vec<f64> = self.sim.qpos()[..ACTIONS].to_vec();
        for _ in 0..SETTLE_STEPS {
            self.sim.step();
            self.sim.qpos_mut()[..ACTIONS].copy_from_slice(&hand);
            self.sim.qvel_mut()[..ACTIONS].fill(0.0);
        }
        self.sim.qvel_mut()[ACTIONS..].fill(0.0);
        self.sim.set_time(0.0);
        self.sim.forward();
    }

    fn start(&mut self) -> Reset {
        let mut initial = Vec::with_capacity(NQ + NV);
        initial.extend_from_slice(self.sim.qpos());
        initial.extend_from_slice(self.sim.qvel());
        self.initial = initial;
        self.rest_z = self.sim.xpos()[self.ids.object][2];
        self.last_action = [0.0; ACTIONS];
        self.clock.start();
        self.last_obs = self.observation();
        self.last_info = self.info(self.distance());
        Reset { obs: self.last_obs.clone(), info: self.last_info.clone() }
    }
}

impl Env for PickScrewdriver {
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
        // MuJoCo reset a diverged simulation: not a transition; the episode ends.
        let cut = super::step_physics(&mut self.sim, FRAME_SKIP);
        let truncated = self.clock.tick(cut) || cut;
        if cut {
            // What MuJoCo reset to is not the task's state: the last real one, no reward.
            return Ok(Step { obs: self.last_obs.clone(), reward: 0.0, terminated: false, truncated, info: self.last_info.clone(), cut });
        }
        self.last_action = a;
        let d = self.distance();
        let reward = pick_reward(d);
        self.last_obs = self.observation();
        self.last_info = self.info(d);
        Ok(Step { obs: self.last_obs.clone(), reward: reward as f32, terminated: false, truncated, info: self.last_info.clone(), cut })
    }

    /// `[qpos (37), qvel (36)]`, applied after the seed's reset.
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        self.reset_model(seed);
        self.sim.qpos_mut().copy_from_slice(&state[..NQ]);
        self.sim.qvel_mut().copy_from_slice(&state[NQ..]);
        self.sim.forward();
        Ok(self.start())
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        (!self.initial.is_empty()).then(|| self.initial.clone())
    }

    /// A frame from the model's `side` camera.
    fn render(&self, width: usize, height: usize) -> Result<Vec<u8>, EnvError> {
        super::render::side_view(&self.spec.name, self.sim.model(), self.sim.qpos(), width, height)
    }
}

/// The reference grasp: an open-loop script on the actuators, blind like
/// the policy (it reads nothing but the step count): hold every joint at
/// 0 with the arm down; from step 20 over 40 steps flex the four fingers
/// fully and bring the thumb across (`THJ4..THJ0` actions 1, 0.8, 0, 0.3,
/// -0.5); from step 80 over 60 steps raise the arm to the top. The count
/// restarts at an observation whose `last_action` is all zero (a reset).
#[derive(Debug, Clone, Default)]
pub struct ScrewdriverHeuristic {
    t: usize,
}

/// Actuator indices of the script (the model's order).
const ART_Y: usize = 1;
const FLEX: [usize; 12] = [9, 10, 11, 13, 14, 15, 17, 18, 19, 22, 23, 24];
const THUMB: [usize; 5] = [25, 26, 27, 28, 29];
const THUMB_CLOSED: [f32; 5] = [1.0, 0.8, 0.0, 0.3, -0.5];

impl ScrewdriverHeuristic {
    /// The action at step `t`, given each actuator's action for control 0.
    pub fn action(t: usize, zero: &[f32]) -> Vec<f32> {
        let mut a = zero.to_vec();
        a[ART_Y] = -1.0;
        let close = ((t as f32 - 20.0) / 40.0).clamp(0.0, 1.0);
        for i in FLEX {
            a[i] = -1.0 + 2.0 * close;
        }
        for (k, i) in THUMB.into_iter().enumerate() {
            a[i] = THUMB_CLOSED[k] * close + (1.0 - close) * zero[i];
        }
        if t > 80 {
            a[ART_Y] = -1.0 + 2.0 * ((t as f32 - 80.0) / 60.0).min(1.0);
        }
        a.iter().map(|v| v.clamp(-1.0, 1.0)).collect()
    }
}

/// Each actuator's action for control 0 (`-mean / half_range`), from the
/// v1 relocate control ranges.
pub fn zero_control_action(model: &MjModel) -> Vec<f32> {
    model.actuator_ctrlrange().iter().map(|r| (-(r[0] + r[1]) / (r[1] - r[0])) as f32).collect()
}

impl crate::policy::Policy for ScrewdriverHeuristic {
    fn act(&mut self, obs: &[f32], _info: &Info) -> Vec<f32> {
        if obs[81..111].iter().all(|&v| v == 0.0) {
            self.t = 0;
        }
        let zero = zero_actions();
        let a = Self::action(self.t, &zero);
        self.t += 1;
        a
    }
}

/// [`zero_control_action`] of the task's model, computed once.
fn zero_actions() -> Vec<f32> {
    static ZERO: std::sync::OnceLock<Vec<f32>> = std::sync::OnceLock::new();
    ZERO.get_or_init(|| {
        // The control ranges are the relocate file's; the model loads in
        // any env that reached here (the heuristic acts on its observations).
        screwdriver_model(OBJECTS[0]).map(|m| zero_control_action(&m)).unwrap_or_else(|_| vec![0.0; ACTIONS])
    })
    .clone()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_runs_from_one_to_one_and_a_half_per_step() {
        assert!((pick_reward(0.0) - 1.5).abs() < 1e-12);
        assert!(pick_reward(0.17) < 1.0 + 1e-4, "a driver on the rack earns ~1 a step");
        let at = |d: f64| pick_reward(d);
        assert!(at(0.01) > at(0.03) && at(0.03) > at(0.06), "closer is better");
        let still = 200.0 * pick_reward(0.17);
        assert!((still - 200.0).abs() < 0.1, "{still}");
    }

    #[test]
    fn pose_distance_counts_position_and_axis() {
        assert!(pose_distance(&TARGET_POSITION, &[1.0, 0.0, 0.0]).abs() < 1e-12);
        assert!(pose_distance(&TARGET_POSITION, &[-1.0, 0.0, 0.0]).abs() < 1e-12, "the axis has no direction");
        let across = pose_distance(&TARGET_POSITION, &[0.0, 1.0, 0.0]);
        assert!((across - AXIS_WEIGHT).abs() < 1e-12);
        let moved = [TARGET_POSITION[0], TARGET_POSITION[1], TARGET_POSITION[2] - 0.1];
        assert!((pose_distance(&moved, &[1.0, 0.0, 0.0]) - 0.1).abs() < 1e-12);
    }

    #[test]
    fn the_scene_replaces_table_ball_and_target() {
        let original = r#"<mujoco><worldbody>
            <body name="table"><geom size="0.45 0.45 0.025" type="box"/></body>
            <site name="target" pos="0 0 0.2" size="0.07"/>
            <body name="Object" pos="0 0 0.035"><joint name="OBJTx" type="slide"/><geom name="sphere" size="0.035"/></body>
          </worldbody></mujoco>"#;
        let x = scene(original, &object_geometry("rack-post").unwrap()).unwrap();
        assert!(!x.contains("sphere") && !x.contains("OBJTx") && !x.contains("name=\"target\""), "{x}");
        assert!(x.contains("type=\"free\"") && x.contains("rack_left") && x.contains("name=\"side\""), "{x}");
        assert!(x.contains(&format!("pos=\"{} {} {}\"", REST_XY[0], REST_XY[1], RACK_TOP + 0.02)), "{x}");
        for o in OBJECTS {
            assert!(object_geometry(o).is_some(), "{o}");
        }
        assert!(object_geometry("pen").is_none());
    }

    #[test]
    fn a_diverged_simulation_is_a_cut_step_not_a_transition() {
        let Ok(mut e) = PickScrewdriver::new(&EnvOptions::default()) else {
            eprintln!("SKIPPED: no Adroit assets (run scripts/setup.sh)");
            return;
        };
        let first = e.reset(0).unwrap().obs;
        e.sim.qvel_mut()[33] = f64::NAN;
        let s = e.step(&[0.0; ACTIONS]).unwrap();
        assert!(s.cut && s.truncated && !s.terminated, "MuJoCo's reset of a diverged state ends the episode as a cut step");
        assert_eq!(s.obs, first, "a cut step returns the last real observation");
        assert!(matches!(e.step(&[0.0; ACTIONS]), Err(EnvError::NeedsReset { .. })));
        e.reset(1).unwrap();
        assert!(!e.step(&[0.0; ACTIONS]).unwrap().cut, "a fresh episode steps normally");
    }

    #[test]
    fn the_script_closes_then_lifts() {
        let zero = vec![0.25f32; ACTIONS];
        let a0 = ScrewdriverHeuristic::action(0, &zero);
        assert_eq!(a0[ART_Y], -1.0);
        assert!(FLEX.iter().all(|&i| a0[i] == -1.0));
        let a60 = ScrewdriverHeuristic::action(60, &zero);
        assert!(FLEX.iter().all(|&i| a60[i] == 1.0) && a60[ART_Y] == -1.0);
        let a140 = ScrewdriverHeuristic::action(140, &zero);
        assert_eq!(a140[ART_Y], 1.0);
        assert_eq!(&a140[THUMB[0]..], &THUMB_CLOSED);
    }
}
