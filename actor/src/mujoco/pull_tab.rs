//! `hook-pull-tab-touch`: the paper's real-robot "Hook pull-tab" task
//! (Section V-C) in simulation: one finger with a fingernail must hook the
//! pull-tab of a can whose position it does not know, by touch. The model
//! is this project's own (`pull_tab.xml` beside this file): a fixed can
//! with a tab on a spring hinge (0.5 N m/rad, resting 0.3 rad up from the
//! lid, so that the nail can slide under its rolled end), and a finger of a
//! pad capsule, a nail plate, a foot under the nail's tip and a lip at the
//! foot's end, moved by three position-controlled slide joints (gravity
//! compensated). Goes beyond the paper: no public simulation of it exists.
//!
//! **Action**, 3 values in `[-1, 1]` (clipped): the fingertip's relative
//! motion in task space, `ACTION_STEP` (3 mm) per unit per step, added to
//! its position target and kept in the joints' ranges (the paper: "the
//! relative movement of the index finger in the task space"). An env step
//! is 10 physics steps of 2 ms (20 ms).
//!
//! **Reset**: `mj_resetData`; the can moved by U(-0.01, 0.01) m along x,
//! y and z (the paper: "within 1 cm along the x, y, and z axes", drawn in
//! that order); the tab at rest; the finger at its start 3 cm in front of
//! the tab and 1.2-3.2 cm above the lid. [`Env::reset_to`] takes `qpos`
//! (4: tab hinge, finger x, y, z), `qvel` (4) and `can_offset` (3).
//!
//! **Reward** (the paper's): `+300` on the step the finger hooks the tab,
//! which ends the episode (terminated); `-1` on a step whose fingertip
//! force norm exceeds 8.0 N; `-0.1 |a|` every step (|a| the clipped
//! action's norm). A return is positive only if the finger hooks the tab.
//!
//! **Success** (info scalar): the tab pulls on the nail's tip (foot or
//! lip) and the finger lifts it with more than 3.0 N: minus the vertical
//! component of the tab's force on the nail tip exceeds 3.0 N. (The paper:
//! "an upward force on the finger greater than 3.0 N and whether the
//! expected contact point is on the fingernail tip"; its force is the one
//! the finger exerts, read from its fingertip sensor.) 100 steps at most.
//!
//! **Observation, 12 values** (the paper's: "force vectors and contact
//! points for each finger, robot joint angles, and the action from the
//! last step"):
//!
//! | index | field | what |
//! |---|---|---|
//! | 0..3 | `finger_force` | the contact force on the finger in its frame (N; [`super::fingertip`]) |
//! | 3..6 | `finger_contact_point` | where it acts, in the finger's frame (m; 0 without contact) |
//! | 6..9 | `finger_position` | the finger's three slide joints (m) |
//! | 9..12 | `last_action` | the previous step's clipped action (0 at reset) |
//!
//! Privileged (not observed): `can_position` (3), `tab_angle` (1),
//! `nail_tip_position` (3). Info scalars: `success`, `lift_force` (N),
//! `force_norm` (N), `tab_angle` (rad).

use mujoco_rs::prelude::{MjModel, MjtObjBase};
use proto::spec::{EnvSpec, ObsField};

use super::fingertip::{self, FingertipContact};
use super::Sim;
use crate::env::{self, clip_action, Env, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step, TaskOption};
use crate::rng::Rng;

pub const TASK: &str = "hook-pull-tab-touch";
/// The model (MJCF), compiled from this text.
pub const MODEL_XML: &str = include_str!("pull_tab.xml");
/// Physics steps per env step.
pub const FRAME_SKIP: usize = 10;
pub const MAX_EPISODE_STEPS: u32 = 100;
/// Metres of fingertip motion per unit of action per step.
pub const ACTION_STEP: f64 = 0.003;
/// The reward of hooking the tab.
pub const HOOK_REWARD: f64 = 300.0;
/// Success: the finger lifts the tab with more than this (N).
pub const LIFT_FORCE: f64 = 3.0;
/// Above this fingertip force norm (N) a step costs [`FORCE_PENALTY`].
pub const FORCE_LIMIT: f64 = 8.0;
pub const FORCE_PENALTY: f64 = 1.0;
/// Cost per unit of action norm per step.
pub const ACTION_PENALTY: f64 = 0.1;
/// The can moves by U(-this, this) m along each axis at reset.
pub const CAN_SHIFT: f64 = 0.01;
/// The tab's resting angle (rad; negative is up).
pub const TAB_REST: f64 = -0.3;
/// The options the task takes (none besides the episode limit).
pub const OPTIONS: &[TaskOption] = &[];

const ACTIONS: usize = 3;
const NQ: usize = 4;
const TAB_QPOS: usize = 0;
const FINGER_QPOS: usize = 1;

/// The task's spec under `options` (checked). Pure.
pub fn spec_with(options: &EnvOptions) -> Result<EnvSpec, EnvError> {
    options.check(TASK, OPTIONS)?;
    env::apply_episode_limit(spec(), options)
}

pub fn spec() -> EnvSpec {
    let inf = f32::INFINITY;
    EnvSpec {
        name: TASK.into(),
        obs: vec![
            ObsField::new("finger_force", 3, -inf, inf),
            ObsField::new("finger_contact_point", 3, -inf, inf),
            ObsField::new("finger_position", 3, -0.06, 0.04),
            ObsField::new("last_action", ACTIONS, -1.0, 1.0),
        ],
        action_dim: ACTIONS,
        action_low: vec![-1.0; ACTIONS],
        action_high: vec![1.0; ACTIONS],
        max_episode_steps: MAX_EPISODE_STEPS,
        control_period_s: 0.002 * FRAME_SKIP as f64,
        info: vec!["success".into(), "lift_force".into(), "force_norm".into(), "tab_angle".into()],
        privileged: vec![ObsField::new("can_position", 3, -inf, inf), ObsField::new("tab_angle", 1, -2.0, 0.0), ObsField::new("nail_tip_position", 3, -inf, inf)],
        init_state: vec![ObsField::new("qpos", NQ, -10.0, 10.0), ObsField::new("qvel", NQ, -1.0e4, 1.0e4), ObsField::new("can_offset", 3, -0.05, 0.05)],
    }
}

/// The per-step reward: hooking, the force limit and the action's cost.
pub fn hook_reward(hooked: bool, force_norm: f64, action: &[f32]) -> f64 {
    let a = action.iter().map(|&v| (v as f64) * (v as f64)).sum::<f64>().sqrt();
    let mut r = -ACTION_PENALTY * a;
    if force_norm > FORCE_LIMIT {
        r -= FORCE_PENALTY;
    }
    if hooked {
        r += HOOK_REWARD;
    }
    r
}

/// The compiled model (cached per process; a copy per call).
pub fn pull_tab_model() -> Result<Box<MjModel>, EnvError> {
    super::cached_model("hook-pull-tab", || {
        MjModel::from_xml_string(MODEL_XML).map_err(|e| EnvError::Backend { task: TASK.into(), message: format!("MuJoCo could not load pull_tab.xml: {e}") })
    })
}

#[derive(Debug, Clone)]
struct Ids {
    can: usize,
    finger: usize,
    nail_tip: Vec<usize>,
    tab: Vec<usize>,
    nail_site: usize,
}

impl Ids {
    fn new(m: &MjModel) -> Result<Self, EnvError> {
        let body = |n| super::id_of(TASK, m, MjtObjBase::mjOBJ_BODY, n);
        let geom = |n| super::id_of(TASK, m, MjtObjBase::mjOBJ_GEOM, n);
        Ok(Ids {
            can: body("can")?,
            finger: body("finger")?,
            nail_tip: vec![geom("nail_foot")?, geom("nail_lip")?],
            tab: vec![geom("tab")?, geom("tab_ring")?],
            nail_site: super::id_of(TASK, m, MjtObjBase::mjOBJ_SITE, "nail_tip")?,
        })
    }
}

/// What the finger feels and does to the tab after a step.
#[derive(Debug, Clone, Copy)]
struct Touch {
    sensor: FingertipContact,
    /// Upward force of the nail's tip on the tab (N).
    lift: f64,
}

pub struct PullTab {
    spec: EnvSpec,
    sim: Sim,
    ids: Ids,
    can_home: [f64; 3],
    can_offset: [f64; 3],
    ctrl_low: [f64; ACTIONS],
    ctrl_high: [f64; ACTIONS],
    last_action: [f32; ACTIONS],
    /// The last observation and info returned (a cut step returns them again).
    last_obs: Vec<f32>,
    last_info: Info,
    initial: Vec<f64>,
    clock: EpisodeClock,
}

impl std::fmt::Debug for PullTab {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("PullTab").field("can_offset", &self.can_offset).finish()
    }
}

impl PullTab {
    pub fn new(options: &EnvOptions) -> Result<Self, EnvError> {
        let spec = spec_with(options)?;
        let model = pull_tab_model()?;
        let ids = Ids::new(&model)?;
        let (mut ctrl_low, mut ctrl_high) = ([0.0; ACTIONS], [0.0; ACTIONS]);
        for (i, r) in model.actuator_ctrlrange().iter().enumerate() {
            (ctrl_low[i], ctrl_high[i]) = (r[0], r[1]);
        }
        let can_home = model.body_pos()[ids.can];
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(PullTab { spec, sim: Sim::new(model), ids, can_home, can_offset: [0.0; 3], ctrl_low, ctrl_high, last_action: [0.0; ACTIONS], last_obs: Vec::new(), last_info: Info::default(), initial: Vec::new(), clock })
    }

    pub fn model(&self) -> &MjModel {
        self.sim.model()
    }

    fn touch(&self) -> Touch {
        let contacts = fingertip::contacts_on(&self.sim, self.ids.finger);
        let lift = contacts
            .iter()
            .filter(|c| self.ids.nail_tip.contains(&c.own_geom) && self.ids.tab.contains(&c.other_geom))
            .map(|c| -c.force[2])
            .sum::<f64>();
        Touch { sensor: fingertip::fingertip_contact(&self.sim, self.ids.finger), lift }
    }

    fn observation(&self, t: &Touch) -> Vec<f32> {
        let mut o = Vec::with_capacity(12);
        super::push_f32(&mut o, &t.sensor.force);
        super::push_f32(&mut o, &t.sensor.point);
        super::push_f32(&mut o, &self.sim.qpos()[FINGER_QPOS..FINGER_QPOS + 3]);
        o.extend_from_slice(&self.last_action);
        o
    }

    fn info(&self, t: &Touch) -> Info {
        let angle = self.sim.qpos()[TAB_QPOS];
        let mut privileged = Vec::with_capacity(7);
        super::push_f32(&mut privileged, &self.sim.xpos()[self.ids.can]);
        privileged.push(angle as f32);
        super::push_f32(&mut privileged, &self.sim.site_xpos()[self.ids.nail_site]);
        let success = if t.lift > LIFT_FORCE { 1.0 } else { 0.0 };
        Info { scalars: vec![success, t.lift, t.sensor.force_norm, angle], privileged }
    }

    fn place_can(&mut self, offset: [f64; 3]) {
        self.can_offset = offset;
        let home = self.can_home;
        // SAFETY: a body's position offset is a plain value; no size or index changes.
        unsafe { self.sim.model_mut() }.body_pos_mut()[self.ids.can] = [home[0] + offset[0], home[1] + offset[1], home[2] + offset[2]];
    }

    fn reset_model(&mut self, seed: u64) {
        let mut rng = Rng::seed_from(seed);
        let offset = [rng.uniform(-CAN_SHIFT, CAN_SHIFT), rng.uniform(-CAN_SHIFT, CAN_SHIFT), rng.uniform(-CAN_SHIFT, CAN_SHIFT)];
        self.sim.reset();
        self.place_can(offset);
        self.sim.qpos_mut()[TAB_QPOS] = TAB_REST;
        self.sim.forward();
    }

    fn start(&mut self) -> Reset {
        let mut initial = Vec::with_capacity(2 * NQ + 3);
        initial.extend_from_slice(self.sim.qpos());
        initial.extend_from_slice(self.sim.qvel());
        initial.extend_from_slice(&self.can_offset);
        self.initial = initial;
        self.last_action = [0.0; ACTIONS];
        self.clock.start();
        let t = self.touch();
        self.last_obs = self.observation(&t);
        self.last_info = self.info(&t);
        Reset { obs: self.last_obs.clone(), info: self.last_info.clone() }
    }
}

impl Env for PullTab {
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
        for (i, c) in self.sim.ctrl_mut().iter_mut().enumerate() {
            *c = (*c + a[i] as f64 * ACTION_STEP).clamp(self.ctrl_low[i], self.ctrl_high[i]);
        }
        // MuJoCo reset a diverged simulation: not a transition; the episode ends.
        if super::step_physics(&mut self.sim, FRAME_SKIP) {
            self.clock.tick(true);
            // What MuJoCo reset to is not the task's state: the last real one, no reward.
            return Ok(Step { obs: self.last_obs.clone(), reward: 0.0, terminated: false, truncated: true, info: self.last_info.clone(), cut: true });
        }
        self.last_action = a;
        let t = self.touch();
        let hooked = t.lift > LIFT_FORCE;
        let reward = hook_reward(hooked, t.sensor.force_norm, &a);
        let truncated = self.clock.tick(hooked);
        self.last_obs = self.observation(&t);
        self.last_info = self.info(&t);
        Ok(Step { obs: self.last_obs.clone(), reward: reward as f32, terminated: hooked, truncated, info: self.last_info.clone(), cut: false })
    }

    /// `[qpos (4), qvel (4), can_offset (3)]`, applied after the seed's reset.
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        self.reset_model(seed);
        self.place_can([state[8], state[9], state[10]]);
        self.sim.qpos_mut().copy_from_slice(&state[..NQ]);
        self.sim.qvel_mut().copy_from_slice(&state[NQ..2 * NQ]);
        for (i, c) in self.sim.ctrl_mut().iter_mut().enumerate() {
            *c = state[FINGER_QPOS + i];
        }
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

/// The reference hook, reading the privileged can and nail-tip positions:
/// bring the nail's tip over the lid 0.6 mm above it, in line with the tab
/// (the can's x, the start's y relative to the can); slide 7 mm toward the
/// rivet, under the tab's end; then lift 3 cm while following the tab's
/// arc toward the rivet (12.5 mm). Each phase a straight path in 10, 10
/// and 40 steps; the action moves the finger's target along it (the
/// heuristic integrates its own targets as the env does); then it holds
/// (zero actions). It restarts at an observation with the finger at its
/// start and no last action (an episode's first, after `reset`).
#[derive(Debug, Clone, Default)]
pub struct PullTabHeuristic {
    t: usize,
    target: [f64; 3],
    path: Vec<[f64; 3]>,
}

/// The nail tip's height above the finger's frame origin at the start,
/// and the start's y offset from the can (the model's numbers).
const START_TIP_Z: f64 = 0.144;
const LID_ABOVE_CAN: f64 = 0.062;

impl PullTabHeuristic {
    /// The waypoints (finger joint targets) for a can at `can` (world).
    pub fn plan(can: [f64; 3]) -> Vec<[f64; 3]> {
        let home = [0.0, 0.0, 0.06];
        let (dx, dy) = (can[0] - home[0], can[1] - home[1]);
        let down = can[2] + LID_ABOVE_CAN + 0.0006 - START_TIP_Z;
        let mut path = Vec::new();
        let mut go = |from: [f64; 3], to: [f64; 3], steps: usize| {
            for k in 1..=steps {
                let f = k as f64 / steps as f64;
                path.push([from[0] + (to[0] - from[0]) * f, from[1] + (to[1] - from[1]) * f, from[2] + (to[2] - from[2]) * f]);
            }
            to
        };
        let over = go([0.0; 3], [dx, dy, down], 10);
        let under = go(over, [dx, dy + 0.007, down], 10);
        go(under, [dx, dy + 0.007 + 0.0125, down + 0.03], 40);
        path
    }
}

impl crate::policy::Policy for PullTabHeuristic {
    fn act(&mut self, obs: &[f32], info: &Info) -> Vec<f32> {
        // An episode's first observation: the finger at its start (exactly
        // 0 after MuJoCo's reset) and no last action. (The heuristic itself
        // sends zero actions once its plan is done, away from the start.)
        if obs[6..12].iter().all(|&v| v == 0.0) || self.path.is_empty() {
            let p = &info.privileged;
            self.path = Self::plan([p[0] as f64, p[1] as f64, p[2] as f64]);
            self.target = [obs[6] as f64, obs[7] as f64, obs[8] as f64];
            self.t = 0;
        }
        let want = self.path[self.t.min(self.path.len() - 1)];
        self.t += 1;
        let mut a = vec![0.0f32; ACTIONS];
        for i in 0..ACTIONS {
            let v = ((want[i] - self.target[i]) / ACTION_STEP).clamp(-1.0, 1.0);
            self.target[i] += v * ACTION_STEP;
            a[i] = v as f32;
        }
        a
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reward_is_the_papers() {
        let none = [0.0f32; 3];
        assert_eq!(hook_reward(false, 0.0, &none), 0.0);
        assert!((hook_reward(true, 5.0, &none) - 300.0).abs() < 1e-12);
        assert!((hook_reward(false, 8.5, &none) + 1.0).abs() < 1e-12, "over 8 N costs 1");
        assert_eq!(hook_reward(false, 8.0, &none), 0.0, "8 N itself is allowed");
        let a = [0.6f32, 0.8, 0.0];
        assert!((hook_reward(false, 0.0, &a) + 0.1).abs() < 1e-6, "0.1 per unit of action norm");
        // A whole episode of full actions costs at most 100 * 0.1 * sqrt(3) < 300.
        assert!(100.0 * ACTION_PENALTY * 3f64.sqrt() < HOOK_REWARD);
    }

    #[test]
    fn the_plan_starts_at_the_start_and_ends_lifted() {
        let p = PullTabHeuristic::plan([0.0, 0.0, 0.06]);
        assert_eq!(p.len(), 60);
        let last = p[59];
        assert!((last[2] - p[19][2] - 0.03).abs() < 1e-12 && last[1] > p[19][1]);
        let q = PullTabHeuristic::plan([0.005, -0.003, 0.07]);
        assert!((q[9][0] - 0.005).abs() < 1e-12 && (q[9][1] + 0.003).abs() < 1e-12 && (q[9][2] - p[9][2] - 0.01).abs() < 1e-12);
    }
}
