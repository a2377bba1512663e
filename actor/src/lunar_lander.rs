//! Gymnasium's continuous Lunar Lander (`LunarLander-v3`,
//! `continuous=True`, no wind) on the real Box2D engine (C++ Box2D 2.3.1
//! through the `wrapped2d` crate, the engine family of Gymnasium's
//! `box2d-py`).
//!
//! Reproduced from Gymnasium 1.x: the terrain (11 chunks of random height,
//! smoothed, with a flat helipad at the centre), the lander polygon, the two
//! legs on motorised revolute joints with limits, the engines' impulses with
//! their dispersion noise and their orientation-dependent application point,
//! the contact rules (lander body touching anything ends the game; legs
//! report ground contact), the shaping reward with fuel costs and the ±100
//! terminal rewards, termination (game over, |x| ≥ 1, lander asleep), the
//! 1000-step limit and the initial random force. The reset performs one
//! zero-action physics step, as Gymnasium's reset does.
//!
//! Omitted: the exhaust particles. Gymnasium 1.x creates them only when
//! rendering ("particles are just a decoration"); even then their fixtures
//! have `categoryBits = 0x0100`, `maskBits = 0x001`, so they collide with
//! the ground only, never with the lander or its legs (category 0x0010 and
//! 0x0020 with mask 0x001), and their impulses are applied to the particles,
//! not the lander. They cannot change the lander's dynamics.
//!
//! Randomness comes from [`crate::rng::Rng`] seeded by the reset seed and is
//! drawn in Gymnasium's order and with numpy's uniform formula: 12 terrain
//! heights, 2 initial-force components, then 2 dispersion values on every
//! physics step (the reset step included).
//!
//! Two tasks: `lunar-lander` observes Gymnasium's 8 values (x, y, vx, vy,
//! angle, angular velocity, leg contacts); `lunar-lander-p` observes
//! (x, y, angle, leg 1 contact, leg 2 contact), velocities removed.
//!
//! Initial state ([`Env::reset_to`]), 20 values: the 12 terrain chunk heights
//! `terrain_h0..terrain_h11` (world units; h3..h7 are always replaced by the
//! helipad height), the lander's initial position `x`, `y`, `angle`,
//! velocity `vx`, `vy`, `omega` (Box2D world units: m, rad, m/s, rad/s),
//! and the force `force_x`, `force_y` applied to its centre on the first
//! step. Gymnasium's reset is the case x = 10, y = 13.333, angle = velocity
//! = 0 with a force drawn from U(-1000, 1000)². The legs start in
//! Gymnasium's starting pose relative to the hull, rotated with it and
//! moving with it rigidly. The dispersion
//! noise still comes from the seed, so `reset_to(seed, initial_state())`
//! replays `reset(seed)` exactly.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use proto::spec::{EnvSpec, ObsField};
use wrapped2d::b2;
use wrapped2d::dynamics::world::callbacks::ContactAccess;
use wrapped2d::user_data::NoUserData;

use crate::env::{self, clip_action, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step};
use crate::rng::Rng;

pub const FPS: f64 = 50.0;
/// Pixels per world unit; positions and forces are in world units.
pub const SCALE: f64 = 30.0;
pub const MAIN_ENGINE_POWER: f64 = 13.0;
pub const SIDE_ENGINE_POWER: f64 = 0.6;
/// Bound of each component of the initial random force.
pub const INITIAL_RANDOM: f64 = 1000.0;
/// The lander's hull, in pixels.
pub const LANDER_POLY: [(f64, f64); 6] = [(-14.0, 17.0), (-17.0, 0.0), (-17.0, -10.0), (17.0, -10.0), (17.0, 0.0), (14.0, 17.0)];
pub const LEG_AWAY: f64 = 20.0;
pub const LEG_DOWN: f64 = 18.0;
pub const LEG_W: f64 = 2.0;
pub const LEG_H: f64 = 8.0;
pub const LEG_SPRING_TORQUE: f64 = 40.0;
pub const SIDE_ENGINE_HEIGHT: f64 = 14.0;
pub const SIDE_ENGINE_AWAY: f64 = 12.0;
pub const MAIN_ENGINE_Y_LOCATION: f64 = 4.0;
pub const VIEWPORT_W: f64 = 600.0;
pub const VIEWPORT_H: f64 = 400.0;
pub const GRAVITY: f64 = -10.0;
/// Number of terrain chunks.
pub const CHUNKS: usize = 11;
/// Episode limit of `LunarLander-v3`.
pub const MAX_EPISODE_STEPS: u32 = 1000;

/// World width and height (world units).
const W: f64 = VIEWPORT_W / SCALE;
const H: f64 = VIEWPORT_H / SCALE;
/// Height of the helipad (world units).
pub const HELIPAD_Y: f64 = H / 4.0;
/// Where Gymnasium creates the lander.
pub const INITIAL_X: f64 = VIEWPORT_W / SCALE / 2.0;
pub const INITIAL_Y: f64 = VIEWPORT_H / SCALE;

/// Collision categories (Gymnasium's `categoryBits` / `maskBits`).
const GROUND_CATEGORY: u16 = 0x0001;
const LANDER_CATEGORY: u16 = 0x0010;
const LEG_CATEGORY: u16 = 0x0020;

/// Components of the full (8-value) state kept by `lunar-lander-p`:
/// x, y, angle, leg contacts.
const PARTIAL: &[usize] = &[0, 1, 4, 6, 7];
const FULL: &[usize] = &[0, 1, 2, 3, 4, 5, 6, 7];
/// Index of the first lander value in the initial state.
const LANDER_STATE: usize = CHUNKS + 1;
/// Length of the initial state.
pub const INIT_STATE_DIM: usize = CHUNKS + 1 + 8;

/// Which of the two registered lander tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// `lunar-lander`: the 8 Gymnasium values.
    Full,
    /// `lunar-lander-p`: x, y, angle, leg contacts.
    Partial,
}

/// Gymnasium v3's observation layout (its observation-space bounds).
fn full_layout() -> Vec<ObsField> {
    let tau = 2.0 * std::f32::consts::PI;
    vec![
        ObsField::scalar("x", -2.5, 2.5),
        ObsField::scalar("y", -2.5, 2.5),
        ObsField::scalar("vx", -10.0, 10.0),
        ObsField::scalar("vy", -10.0, 10.0),
        ObsField::scalar("angle", -tau, tau),
        ObsField::scalar("angular_velocity", -10.0, 10.0),
        ObsField::scalar("leg1_contact", 0.0, 1.0),
        ObsField::scalar("leg2_contact", 0.0, 1.0),
    ]
}

fn init_state_layout() -> Vec<ObsField> {
    let mut fields: Vec<ObsField> =
        (0..=CHUNKS).map(|i| ObsField::scalar(&format!("terrain_h{i}"), 0.0, H as f32)).collect();
    fields.extend([
        ObsField::scalar("x", 0.0, W as f32),
        ObsField::scalar("y", 0.0, 2.0 * H as f32),
        ObsField::scalar("angle", -std::f32::consts::PI, std::f32::consts::PI),
        ObsField::scalar("vx", -20.0, 20.0),
        ObsField::scalar("vy", -20.0, 20.0),
        ObsField::scalar("omega", -20.0, 20.0),
        ObsField::scalar("force_x", -5.0 * INITIAL_RANDOM as f32, 5.0 * INITIAL_RANDOM as f32),
        ObsField::scalar("force_y", -5.0 * INITIAL_RANDOM as f32, 5.0 * INITIAL_RANDOM as f32),
    ]);
    fields
}

/// The spec of a lander variant.
pub fn spec(variant: Variant) -> EnvSpec {
    let full = full_layout();
    let (name, indices) = match variant {
        Variant::Full => ("lunar-lander", FULL),
        Variant::Partial => ("lunar-lander-p", PARTIAL),
    };
    EnvSpec {
        name: name.into(),
        obs: indices.iter().map(|&i| full[i].clone()).collect(),
        action_dim: 2,
        action_low: vec![-1.0, -1.0],
        action_high: vec![1.0, 1.0],
        max_episode_steps: MAX_EPISODE_STEPS,
        control_period_s: 1.0 / FPS,
        info: vec!["success".into(), "crash".into(), "main_power".into(), "side_power".into()],
        privileged: full,
        init_state: init_state_layout(),
    }
}

// ---------------------------------------------------------------------------
// Terrain

/// The terrain: chunk boundaries and their smoothed heights.
#[derive(Debug, Clone, PartialEq)]
pub struct Terrain {
    /// x of each chunk boundary (`CHUNKS` values, 0..W).
    pub chunk_x: [f64; CHUNKS],
    /// Smoothed height at each boundary.
    pub smooth_y: [f64; CHUNKS],
}

/// Puts the helipad into the raw heights: chunks CHUNKS/2-2 ..= CHUNKS/2+2
/// get the helipad height.
pub fn flatten_helipad(height: &mut [f64; CHUNKS + 1]) {
    for h in &mut height[CHUNKS / 2 - 2..=CHUNKS / 2 + 2] {
        *h = HELIPAD_Y;
    }
}

/// Gymnasium's terrain from the (flattened) raw heights:
/// `smooth_y[i] = 0.33 (h[i-1] + h[i] + h[i+1])`. As in the Python code,
/// `h[-1]` is the *last* height (numpy's negative index), so h11 only
/// affects the first chunk; note the helipad itself ends up at 0.99 of
/// `HELIPAD_Y`.
pub fn smooth_terrain(height: &[f64; CHUNKS + 1]) -> Terrain {
    let mut chunk_x = [0.0; CHUNKS];
    let mut smooth_y = [0.0; CHUNKS];
    for i in 0..CHUNKS {
        chunk_x[i] = W / (CHUNKS - 1) as f64 * i as f64;
        let prev = if i == 0 { height[CHUNKS] } else { height[i - 1] };
        smooth_y[i] = 0.33 * (prev + height[i] + height[i + 1]);
    }
    Terrain { chunk_x, smooth_y }
}

// ---------------------------------------------------------------------------
// Engines

/// What the engines do on one step: impulses applied at points (world
/// units) and the power used, for the fuel cost.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct EngineImpulses {
    pub main: Option<([f64; 2], [f64; 2])>,
    pub side: Option<([f64; 2], [f64; 2])>,
    pub main_power: f64,
    pub side_power: f64,
}

/// Main-engine throttle: off for `a0 <= 0`, else 50%..100% affine in a0.
pub fn main_engine_power(a0: f64) -> f64 {
    if a0 > 0.0 {
        (a0.clamp(0.0, 1.0) + 1.0) * 0.5
    } else {
        0.0
    }
}

/// Side-engine throttle and direction: off for |a1| <= 0.5, else
/// 50%..100% in |a1|, firing toward `sign(a1)`.
pub fn side_engine_power(a1: f64) -> (f64, f64) {
    if a1.abs() > 0.5 {
        (a1.abs().clamp(0.5, 1.0), a1.signum())
    } else {
        (0.0, 0.0)
    }
}

/// The engine impulses for a (clipped) action, given the lander's position
/// and angle and the two dispersion values (each U(-1, 1) / SCALE).
/// Expressions are Gymnasium's, term for term; the side engines' point uses
/// 17 where `SIDE_ENGINE_HEIGHT` (14) was presumably meant, which makes their
/// torque depend on the orientation (a Gymnasium quirk kept on purpose).
pub fn engine_impulses(action: [f64; 2], position: [f64; 2], angle: f64, dispersion: [f64; 2]) -> EngineImpulses {
    let tip = (angle.sin(), angle.cos());
    let side = (-tip.1, tip.0);
    let mut out = EngineImpulses::default();

    let m_power = main_engine_power(action[0]);
    if m_power > 0.0 {
        let ox = tip.0 * (MAIN_ENGINE_Y_LOCATION / SCALE + 2.0 * dispersion[0]) + side.0 * dispersion[1];
        let oy = -tip.1 * (MAIN_ENGINE_Y_LOCATION / SCALE + 2.0 * dispersion[0]) - side.1 * dispersion[1];
        let point = [position[0] + ox, position[1] + oy];
        let impulse = [-ox * MAIN_ENGINE_POWER * m_power, -oy * MAIN_ENGINE_POWER * m_power];
        out.main = Some((impulse, point));
        out.main_power = m_power;
    }

    let (s_power, direction) = side_engine_power(action[1]);
    if s_power > 0.0 {
        let ox = tip.0 * dispersion[0] + side.0 * (3.0 * dispersion[1] + direction * SIDE_ENGINE_AWAY / SCALE);
        let oy = -tip.1 * dispersion[0] - side.1 * (3.0 * dispersion[1] + direction * SIDE_ENGINE_AWAY / SCALE);
        let point = [position[0] + ox - tip.0 * 17.0 / SCALE, position[1] + oy + tip.1 * SIDE_ENGINE_HEIGHT / SCALE];
        let impulse = [-ox * SIDE_ENGINE_POWER * s_power, -oy * SIDE_ENGINE_POWER * s_power];
        out.side = Some((impulse, point));
        out.side_power = s_power;
    }
    out
}

// ---------------------------------------------------------------------------
// Observation and reward

/// The lander's physical state as read from Box2D (world units).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LanderState {
    pub position: [f64; 2],
    pub velocity: [f64; 2],
    pub angle: f64,
    pub angular_velocity: f64,
    pub leg_contact: [bool; 2],
}

/// Gymnasium's 8 normalised values: position relative to the helipad in
/// half-viewports, velocities in the same units per frame-ish (its scale
/// factors), angle, angular velocity × 20/FPS, leg contacts as 0/1.
pub fn normalized_state(s: &LanderState) -> [f64; 8] {
    [
        (s.position[0] - VIEWPORT_W / SCALE / 2.0) / (VIEWPORT_W / SCALE / 2.0),
        (s.position[1] - (HELIPAD_Y + LEG_DOWN / SCALE)) / (VIEWPORT_H / SCALE / 2.0),
        s.velocity[0] * (VIEWPORT_W / SCALE / 2.0) / FPS,
        s.velocity[1] * (VIEWPORT_H / SCALE / 2.0) / FPS,
        s.angle,
        20.0 * s.angular_velocity / FPS,
        if s.leg_contact[0] { 1.0 } else { 0.0 },
        if s.leg_contact[1] { 1.0 } else { 0.0 },
    ]
}

/// The shaping potential: closer, slower, more level and legs down is better.
pub fn shaping(s: &[f64; 8]) -> f64 {
    -100.0 * (s[0] * s[0] + s[1] * s[1]).sqrt() - 100.0 * (s[2] * s[2] + s[3] * s[3]).sqrt() - 100.0 * s[4].abs()
        + 10.0 * s[6]
        + 10.0 * s[7]
}

/// Fuel cost of a step: 0.3 per unit of main power, 0.03 per unit of side.
pub fn fuel_cost(main_power: f64, side_power: f64) -> (f64, f64) {
    (main_power * 0.30, side_power * 0.03)
}

/// How a step ends the episode, if it does.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    Flying,
    /// Lander body touched something, or |x| >= 1: reward -100.
    Crashed,
    /// Lander came to rest (Box2D put it to sleep): reward +100.
    Landed,
}

/// Gymnasium's termination rule; "asleep" wins over "crashed" as in its code
/// (the +100 assignment comes last).
pub fn outcome(game_over: bool, x: f64, awake: bool) -> Outcome {
    if !awake {
        Outcome::Landed
    } else if game_over || x.abs() >= 1.0 {
        Outcome::Crashed
    } else {
        Outcome::Flying
    }
}

/// The step reward: shaping difference (0 on the reset step) minus fuel,
/// replaced by ∓100 when the step ends the episode.
pub fn reward(shaping_now: f64, prev_shaping: Option<f64>, main_power: f64, side_power: f64, outcome: Outcome) -> f64 {
    let mut r = match prev_shaping {
        Some(p) => shaping_now - p,
        None => 0.0,
    };
    let (main, side) = fuel_cost(main_power, side_power);
    r -= main;
    r -= side;
    match outcome {
        Outcome::Flying => r,
        Outcome::Crashed => -100.0,
        Outcome::Landed => 100.0,
    }
}

// ---------------------------------------------------------------------------
// Box2D world

/// Contact flags written by the contact listener during `World::step`.
#[derive(Debug, Default)]
struct ContactFlags {
    game_over: AtomicBool,
    leg_contact: [AtomicBool; 2],
}

/// Gymnasium's `ContactDetector`: any contact begun by the lander body is
/// game over; a leg's ground contact is set when one of its contacts begins
/// and cleared when one ends.
struct ContactDetector {
    lander: b2::BodyHandle,
    legs: [b2::BodyHandle; 2],
    flags: Arc<ContactFlags>,
}

impl ContactDetector {
    fn involves(c: &ContactAccess<NoUserData>, body: b2::BodyHandle) -> bool {
        c.body_a.handle() == body || c.body_b.handle() == body
    }
}

impl b2::ContactListener<NoUserData> for ContactDetector {
    fn begin_contact(&mut self, c: ContactAccess<NoUserData>) {
        if Self::involves(&c, self.lander) {
            self.flags.game_over.store(true, Ordering::Relaxed);
        }
        for (leg, flag) in self.legs.iter().zip(&self.flags.leg_contact) {
            if Self::involves(&c, *leg) {
                flag.store(true, Ordering::Relaxed);
            }
        }
    }

    fn end_contact(&mut self, c: ContactAccess<NoUserData>) {
        for (leg, flag) in self.legs.iter().zip(&self.flags.leg_contact) {
            if Self::involves(&c, *leg) {
                flag.store(false, Ordering::Relaxed);
            }
        }
    }
}

fn vec2(x: f64, y: f64) -> b2::Vec2 {
    b2::Vec2 { x: x as f32, y: y as f32 }
}

fn filter(category: u16, mask: u16) -> b2::Filter {
    b2::Filter { category_bits: category, mask_bits: mask, group_index: 0 }
}

/// One episode's Box2D world and the handles of its bodies.
struct Sim {
    world: b2::World<NoUserData>,
    lander: b2::BodyHandle,
    flags: Arc<ContactFlags>,
}

// SAFETY: a `Sim` owns its Box2D world exclusively (nothing else holds its
// pointers; bodies are only reached through `world`), and Box2D 2.3.1 keeps
// no thread-affine state, so moving a `Sim` to another thread is sound. The
// only process-wide mutable state in Box2D is a set of profiling counters
// (`b2_gjkCalls`, `b2_toiCalls`, ... in b2Distance.cpp / b2TimeOfImpact.cpp)
// that the simulation increments but never reads; worlds stepped on
// different threads at once may race on those counters only, which cannot
// change any simulated value. `Sim` is not `Sync`.
unsafe impl Send for Sim {}

/// Creates the ground: a bottom edge and one edge per chunk (friction 0.1).
fn create_moon(world: &mut b2::World<NoUserData>, terrain: &Terrain) -> b2::BodyHandle {
    let moon = world.create_body(&b2::BodyDef::new());
    let mut body = world.body_mut(moon);
    // Gymnasium's `shapes=edgeShape(...)` uses a default fixture (friction 0.2).
    body.create_fixture(&b2::EdgeShape::new_with(&vec2(0.0, 0.0), &vec2(W, 0.0)), &mut b2::FixtureDef::new());
    for i in 0..CHUNKS - 1 {
        let p1 = vec2(terrain.chunk_x[i], terrain.smooth_y[i]);
        let p2 = vec2(terrain.chunk_x[i + 1], terrain.smooth_y[i + 1]);
        let mut def = b2::FixtureDef { density: 0.0, friction: 0.1, ..b2::FixtureDef::new() };
        body.create_fixture(&b2::EdgeShape::new_with(&p1, &p2), &mut def);
    }
    moon
}

/// Creates the lander hull (density 5, friction 0.1, collides with ground).
fn create_lander(world: &mut b2::World<NoUserData>, s: &LanderInit) -> b2::BodyHandle {
    let def = b2::BodyDef {
        body_type: b2::BodyType::Dynamic,
        position: vec2(s.x, s.y),
        angle: s.angle as f32,
        linear_velocity: vec2(s.vx, s.vy),
        angular_velocity: s.omega as f32,
        ..b2::BodyDef::new()
    };
    let lander = world.create_body(&def);
    let points: Vec<b2::Vec2> = LANDER_POLY.iter().map(|&(x, y)| vec2(x / SCALE, y / SCALE)).collect();
    let mut fixture = b2::FixtureDef {
        density: 5.0,
        friction: 0.1,
        restitution: 0.0,
        filter: filter(LANDER_CATEGORY, GROUND_CATEGORY),
        ..b2::FixtureDef::new()
    };
    world.body_mut(lander).create_fixture(&b2::PolygonShape::new_with(&points), &mut fixture);
    lander
}

/// Creates a leg and its motorised, limited revolute joint. `side` is
/// Gymnasium's loop variable `i`: -1 makes `legs[0]` (placed on the +x side
/// of the hull), +1 makes `legs[1]` (on the -x side). The leg starts in
/// Gymnasium's starting pose relative to the hull, rotated with it and
/// moving rigidly with it.
fn create_leg(world: &mut b2::World<NoUserData>, lander: b2::BodyHandle, s: &LanderInit, side: f64) -> b2::BodyHandle {
    let (sin, cos) = s.angle.sin_cos();
    let (dx, dy) = (-(side * LEG_AWAY / SCALE), 0.0);
    let offset = (cos * dx - sin * dy, sin * dx + cos * dy);
    let def = b2::BodyDef {
        body_type: b2::BodyType::Dynamic,
        position: vec2(s.x + offset.0, s.y + offset.1),
        angle: (s.angle + side * 0.05) as f32,
        linear_velocity: vec2(s.vx - s.omega * offset.1, s.vy + s.omega * offset.0),
        angular_velocity: s.omega as f32,
        ..b2::BodyDef::new()
    };
    let leg = world.create_body(&def);
    let mut fixture =
        b2::FixtureDef { density: 1.0, restitution: 0.0, filter: filter(LEG_CATEGORY, GROUND_CATEGORY), ..b2::FixtureDef::new() };
    world.body_mut(leg).create_fixture(&b2::PolygonShape::new_box((LEG_W / SCALE) as f32, (LEG_H / SCALE) as f32), &mut fixture);

    // pybox2d's revoluteJointDef sets referenceAngle = bodyB.angle - bodyA.angle.
    let reference_angle = world.body(leg).angle() - world.body(lander).angle();
    let (lower, upper) = if side < 0.0 { (0.9 - 0.5, 0.9) } else { (-0.9, -0.9 + 0.5) };
    let mut joint = b2::RevoluteJointDef::new(lander, leg);
    joint.local_anchor_a = vec2(0.0, 0.0);
    joint.local_anchor_b = vec2(side * LEG_AWAY / SCALE, LEG_DOWN / SCALE);
    joint.reference_angle = reference_angle;
    joint.enable_motor = true;
    joint.enable_limit = true;
    joint.max_motor_torque = LEG_SPRING_TORQUE as f32;
    joint.motor_speed = (0.3 * side) as f32;
    joint.lower_angle = lower as f32;
    joint.upper_angle = upper as f32;
    world.create_joint(&joint);
    leg
}

/// The lander part of the initial state.
#[derive(Debug, Clone, Copy, PartialEq)]
struct LanderInit {
    x: f64,
    y: f64,
    angle: f64,
    vx: f64,
    vy: f64,
    omega: f64,
    force: [f64; 2],
}

impl Sim {
    /// A new world in Gymnasium's creation order: ground, lander (and its
    /// initial force), left leg, right leg.
    fn build(terrain: &Terrain, init: &LanderInit) -> Sim {
        let mut world = b2::World::<NoUserData>::new(&vec2(0.0, GRAVITY));
        create_moon(&mut world, terrain);
        let lander = create_lander(&mut world, init);
        world.body_mut(lander).apply_force_to_center(&vec2(init.force[0], init.force[1]), true);
        let legs = [create_leg(&mut world, lander, init, -1.0), create_leg(&mut world, lander, init, 1.0)];
        let flags = Arc::new(ContactFlags::default());
        world.set_contact_listener(Box::new(ContactDetector { lander, legs, flags: flags.clone() }));
        Sim { world, lander, flags }
    }

    fn apply(&mut self, imp: &EngineImpulses) {
        let mut body = self.world.body_mut(self.lander);
        for (impulse, point) in [imp.main, imp.side].into_iter().flatten() {
            body.apply_linear_impulse(&vec2(impulse[0], impulse[1]), &vec2(point[0], point[1]), true);
        }
    }

    fn lander_state(&self) -> LanderState {
        let body = self.world.body(self.lander);
        let (p, v) = (*body.position(), *body.linear_velocity());
        LanderState {
            position: [p.x as f64, p.y as f64],
            velocity: [v.x as f64, v.y as f64],
            angle: body.angle() as f64,
            angular_velocity: body.angular_velocity() as f64,
            leg_contact: [0, 1].map(|i| self.flags.leg_contact[i].load(Ordering::Relaxed)),
        }
    }

    fn awake(&self) -> bool {
        self.world.body(self.lander).is_awake()
    }

    fn game_over(&self) -> bool {
        self.flags.game_over.load(Ordering::Relaxed)
    }
}

// ---------------------------------------------------------------------------
// The environment

/// A lunar lander environment (either variant).
pub struct LunarLander {
    spec: EnvSpec,
    observed: &'static [usize],
    clock: EpisodeClock,
    sim: Option<Sim>,
    rng: Rng,
    prev_shaping: Option<f64>,
    initial: Vec<f64>,
}

/// The result of one physics step, before episode bookkeeping.
struct PhysicsStep {
    state: [f64; 8],
    reward: f64,
    outcome: Outcome,
    main_power: f64,
    side_power: f64,
}

impl LunarLander {
    pub fn new(variant: Variant, options: &EnvOptions) -> Result<Self, EnvError> {
        let spec = env::apply_options(spec(variant), options)?;
        let observed = match variant {
            Variant::Full => FULL,
            Variant::Partial => PARTIAL,
        };
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(Self { spec, observed, clock, sim: None, rng: Rng::seed_from(0), prev_shaping: None, initial: Vec::new() })
    }

    /// Gymnasium's `step` without the time limit: draw dispersion, fire the
    /// engines, step Box2D (1/FPS, 180 velocity and 60 position iterations),
    /// read the state, compute reward and outcome.
    fn physics_step(&mut self, action: [f64; 2]) -> PhysicsStep {
        let dispersion = [self.rng.uniform(-1.0, 1.0) / SCALE, self.rng.uniform(-1.0, 1.0) / SCALE];
        let sim = self.sim.as_mut().expect("physics_step runs inside an episode");
        let before = sim.lander_state();
        let impulses = engine_impulses(action, before.position, before.angle, dispersion);
        sim.apply(&impulses);
        sim.world.step((1.0 / FPS) as f32, 6 * 30, 2 * 30);

        let state = normalized_state(&sim.lander_state());
        let shaping_now = shaping(&state);
        let outcome = outcome(sim.game_over(), state[0], sim.awake());
        let reward = reward(shaping_now, self.prev_shaping, impulses.main_power, impulses.side_power, outcome);
        self.prev_shaping = Some(shaping_now);
        PhysicsStep { state, reward, outcome, main_power: impulses.main_power, side_power: impulses.side_power }
    }

    fn info(&self, p: &PhysicsStep) -> Info {
        Info {
            scalars: vec![
                (p.outcome == Outcome::Landed) as u8 as f64,
                (p.outcome == Outcome::Crashed) as u8 as f64,
                p.main_power,
                p.side_power,
            ],
            privileged: p.state.iter().map(|&v| v as f32).collect(),
        }
    }

    fn observation(&self, state: &[f64; 8]) -> Vec<f32> {
        let full = state.map(|v| v as f32);
        env::select(&full, self.observed)
    }

    /// Builds the world from raw heights and the lander's initial state,
    /// then takes Gymnasium's zero-action reset step.
    fn start(&mut self, mut height: [f64; CHUNKS + 1], init: LanderInit) -> Reset {
        flatten_helipad(&mut height);
        let terrain = smooth_terrain(&height);
        self.sim = None; // drop the previous world first
        self.sim = Some(Sim::build(&terrain, &init));
        self.prev_shaping = None;
        self.initial = height.to_vec();
        self.initial.extend([init.x, init.y, init.angle, init.vx, init.vy, init.omega, init.force[0], init.force[1]]);
        self.clock.start();
        let p = self.physics_step([0.0, 0.0]);
        Reset { obs: self.observation(&p.state), info: self.info(&p) }
    }
}

impl env::Env for LunarLander {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError> {
        self.rng = Rng::seed_from(seed);
        let mut height = [0.0; CHUNKS + 1];
        for h in &mut height {
            *h = self.rng.uniform(0.0, H / 2.0);
        }
        let force = [self.rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM), self.rng.uniform(-INITIAL_RANDOM, INITIAL_RANDOM)];
        let init = LanderInit { x: INITIAL_X, y: INITIAL_Y, angle: 0.0, vx: 0.0, vy: 0.0, omega: 0.0, force };
        Ok(self.start(height, init))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check_running(&self.spec.name)?;
        let a = clip_action::<2>(&self.spec, action)?;
        let p = self.physics_step([a[0] as f64, a[1] as f64]);
        let terminated = p.outcome != Outcome::Flying;
        let truncated = self.clock.tick(terminated);
        Ok(Step { obs: self.observation(&p.state), reward: p.reward as f32, terminated, truncated, info: self.info(&p), cut: false })
    }

    /// See the module docs for the 20 values. The seed drives the dispersion
    /// noise; the 14 draws that `reset` spends on terrain and force are
    /// skipped so that the noise lines up with `reset(seed)`.
    fn reset_to(&mut self, seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        self.rng = Rng::seed_from(seed);
        for _ in 0..CHUNKS + 1 + 2 {
            self.rng.unit();
        }
        let mut height = [0.0; CHUNKS + 1];
        height.copy_from_slice(&state[..=CHUNKS]);
        let l = &state[LANDER_STATE..];
        let init = LanderInit { x: l[0], y: l[1], angle: l[2], vx: l[3], vy: l[4], omega: l[5], force: [l[6], l[7]] };
        Ok(self.start(height, init))
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        (!self.initial.is_empty()).then(|| self.initial.clone())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn terrain_wraps_first_chunk_and_flattens_helipad() {
        let mut h = [0.0; CHUNKS + 1];
        h[CHUNKS] = 3.0;
        flatten_helipad(&mut h);
        let t = smooth_terrain(&h);
        assert!((t.smooth_y[0] - 0.33 * 3.0).abs() < 1e-12, "h[-1] is the last height");
        assert!((t.smooth_y[5] - 0.99 * HELIPAD_Y).abs() < 1e-12);
        assert_eq!(t.chunk_x[CHUNKS - 1], W);
    }

    #[test]
    fn engines_follow_throttle_rules() {
        assert_eq!(main_engine_power(-0.3), 0.0);
        assert_eq!(main_engine_power(0.0), 0.0);
        assert_eq!(main_engine_power(1.0), 1.0);
        assert!((main_engine_power(0.5) - 0.75).abs() < 1e-12);
        assert_eq!(side_engine_power(0.5), (0.0, 0.0));
        assert_eq!(side_engine_power(-0.75), (0.75, -1.0));
        // Upright, no dispersion: the main engine pushes straight up.
        let imp = engine_impulses([1.0, 0.0], [10.0, 5.0], 0.0, [0.0, 0.0]);
        let (impulse, point) = imp.main.unwrap();
        assert!(impulse[0].abs() < 1e-12 && (impulse[1] - 13.0 * 4.0 / 30.0).abs() < 1e-12, "{impulse:?}");
        assert!((point[1] - (5.0 - 4.0 / 30.0)).abs() < 1e-12);
        assert!(imp.side.is_none());
        // a1 > 0.5 (Gymnasium's "right" booster), upright: an impulse toward
        // +x applied 12 px left of and 14 px above the centre, so it also
        // turns the lander clockwise.
        let imp = engine_impulses([0.0, 1.0], [10.0, 5.0], 0.0, [0.0, 0.0]);
        let (impulse, point) = imp.side.unwrap();
        assert!((impulse[0] - 0.6 * 12.0 / 30.0).abs() < 1e-12 && impulse[1].abs() < 1e-12, "{impulse:?}");
        assert!((point[0] - (10.0 - 12.0 / 30.0)).abs() < 1e-12 && (point[1] - (5.0 + 14.0 / 30.0)).abs() < 1e-12, "{point:?}");
    }

    /// On a tilted, moving hull the legs start where Gymnasium puts them
    /// relative to an upright resting one (±LEG_AWAY beside the centre,
    /// tilted by ±0.05; note that Gymnasium's joints start stretched by
    /// LEG_DOWN and Box2D pulls them together on the first step), rotated
    /// with the hull and moving rigidly with it.
    #[test]
    fn legs_start_in_gymnasiums_pose_relative_to_the_hull() {
        let init = LanderInit { x: 9.0, y: 11.0, angle: 0.4, vx: 1.0, vy: -2.0, omega: 0.7, force: [0.0, 0.0] };
        let sim = Sim::build(&smooth_terrain(&[1.0; CHUNKS + 1]), &init);
        let lander = sim.world.body(sim.lander);
        let mut sides = Vec::new();
        for (handle, body) in sim.world.bodies() {
            if handle == sim.lander || body.borrow().body_type() != b2::BodyType::Dynamic {
                continue;
            }
            let leg = body.borrow();
            let local = lander.local_point(leg.position());
            let side = if local.x > 0.0 { -1.0 } else { 1.0 };
            assert!((local.x as f64 + side * LEG_AWAY / SCALE).abs() < 1e-5 && local.y.abs() < 1e-5, "{local:?}");
            assert!((leg.angle() as f64 - (0.4 + side * 0.05)).abs() < 1e-6);
            let rigid = lander.linear_velocity_from_world_point(leg.world_center());
            let v = leg.linear_velocity();
            assert!((v.x - rigid.x).abs() < 1e-5 && (v.y - rigid.y).abs() < 1e-5, "{v:?} vs {rigid:?}");
            assert!((leg.angular_velocity() - 0.7).abs() < 1e-6);
            sides.push(side);
        }
        sides.sort_by(f64::total_cmp);
        assert_eq!(sides, [-1.0, 1.0]);
    }

    #[test]
    fn reward_rules() {
        assert_eq!(reward(5.0, None, 1.0, 0.0, Outcome::Flying), -0.3);
        assert!((reward(5.0, Some(4.0), 0.0, 1.0, Outcome::Flying) - 0.97).abs() < 1e-12);
        assert_eq!(reward(5.0, Some(4.0), 1.0, 1.0, Outcome::Crashed), -100.0);
        assert_eq!(outcome(true, 0.0, false), Outcome::Landed, "asleep wins, as in Gymnasium");
        assert_eq!(outcome(false, -1.0, true), Outcome::Crashed);
        let s = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 1.0];
        assert_eq!(shaping(&s), 20.0);
    }
}
