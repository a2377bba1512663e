//! Gymnasium's `Pendulum-v1`, exactly: the swing-up of a torque-limited
//! pendulum (g = 10, m = 1, l = 1, dt = 0.05 s, speed clipped to ±8 rad/s,
//! torque clipped to ±2, 200-step episodes, reset θ ~ U(-π, π),
//! θ̇ ~ U(-1, 1); θ = 0 is upright).
//!
//! Two tasks: `pendulum` observes (cos θ, sin θ, θ̇); `pendulum-p` observes
//! (cos θ, sin θ) only.
//!
//! Why `pendulum-p` keeps cos/sin (2 dims) although the paper's figure lists
//! one dimension: it is the "-P" (position-only) variant of pomdp-baselines,
//! which removes the velocity from Gymnasium's observation and keeps the
//! rest. The angle is observed through (cos θ, sin θ) so that the
//! observation is continuous across θ = ±π; a single raw angle would jump
//! by 2π there and would also need normalising. The information content is
//! the same as "the angle": only θ̇ is hidden, and must be inferred from
//! the history, which is what makes the task partially observed.
//!
//! Arithmetic follows Gymnasium's numpy code including its precision: the
//! state is f64; the torque stays f32 (numpy 2 keeps `0.001 * u**2` and
//! `3.0 * u` in float32 when `u` is a float32 action), the rest is f64.

use proto::spec::{EnvSpec, ObsField};

use crate::env::{self, clip_action, EnvError, EnvOptions, EpisodeClock, Info, Reset, Step};
use crate::rng::Rng;

/// Gravity (m/s²), Gymnasium's default `g`.
pub const G: f64 = 10.0;
/// Mass (kg).
pub const M: f64 = 1.0;
/// Length (m).
pub const L: f64 = 1.0;
/// Integration step and control period (s).
pub const DT: f64 = 0.05;
/// Angular speed limit (rad/s).
pub const MAX_SPEED: f64 = 8.0;
/// Torque limit (N m).
pub const MAX_TORQUE: f32 = 2.0;
/// Episode limit of `Pendulum-v1`.
pub const MAX_EPISODE_STEPS: u32 = 200;

/// Wraps an angle into `[-π, π)` (Gymnasium's `angle_normalize`:
/// `((x + π) mod 2π) - π` with a floored modulo).
pub fn angle_normalize(x: f64) -> f64 {
    (x + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

/// The step cost `θ² + 0.1 θ̇² + 0.001 u²` (θ normalised; the reward is its
/// negative), evaluated on the state *before* the step.
pub fn cost(theta: f64, theta_dot: f64, u: f32) -> f64 {
    angle_normalize(theta).powi(2) + 0.1 * theta_dot.powi(2) + (0.001f32 * (u * u)) as f64
}

/// Semi-implicit Euler for the angular velocity:
/// `θ̇' = clip(θ̇ + (3g/(2l) sin θ + 3/(m l²) u) dt, ±MAX_SPEED)`.
pub fn angular_velocity_update(theta: f64, theta_dot: f64, u: f32) -> f64 {
    let gravity_term = 3.0 * G / (2.0 * L) * theta.sin();
    let torque_term = ((3.0 / (M * L * L)) as f32 * u) as f64;
    (theta_dot + (gravity_term + torque_term) * DT).clamp(-MAX_SPEED, MAX_SPEED)
}

/// The angle advances with the *new* angular velocity: `θ' = θ + θ̇' dt`.
pub fn angle_update(theta: f64, new_theta_dot: f64) -> f64 {
    theta + new_theta_dot * DT
}

/// The full observation `(cos θ, sin θ, θ̇)` as f32.
pub fn full_observation(theta: f64, theta_dot: f64) -> [f32; 3] {
    [theta.cos() as f32, theta.sin() as f32, theta_dot as f32]
}

/// Indices of the full observation that `pendulum-p` keeps: cos θ, sin θ.
const PARTIAL: &[usize] = &[0, 1];
const FULL: &[usize] = &[0, 1, 2];

/// Which of the two registered pendulum tasks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Variant {
    /// `pendulum`: (cos θ, sin θ, θ̇).
    Full,
    /// `pendulum-p`: (cos θ, sin θ).
    Partial,
}

/// The spec of a pendulum variant.
pub fn spec(variant: Variant) -> EnvSpec {
    let mut obs = vec![ObsField::scalar("cos_theta", -1.0, 1.0), ObsField::scalar("sin_theta", -1.0, 1.0)];
    let name = match variant {
        Variant::Full => {
            obs.push(ObsField::scalar("theta_dot", -MAX_SPEED as f32, MAX_SPEED as f32));
            "pendulum"
        }
        Variant::Partial => "pendulum-p",
    };
    EnvSpec {
        name: name.into(),
        obs,
        action_dim: 1,
        action_low: vec![-MAX_TORQUE],
        action_high: vec![MAX_TORQUE],
        max_episode_steps: MAX_EPISODE_STEPS,
        control_period_s: DT,
        info: vec!["torque".into()],
        privileged: vec![
            ObsField::scalar("theta", -std::f32::consts::PI, std::f32::consts::PI),
            ObsField::scalar("theta_dot", -MAX_SPEED as f32, MAX_SPEED as f32),
        ],
        init_state: vec![ObsField::scalar("theta", -100.0, 100.0), ObsField::scalar("theta_dot", -MAX_SPEED as f32, MAX_SPEED as f32)],
    }
}

/// A pendulum environment (either variant).
#[derive(Debug, Clone)]
pub struct Pendulum {
    spec: EnvSpec,
    observed: &'static [usize],
    theta: f64,
    theta_dot: f64,
    initial: [f64; 2],
    clock: EpisodeClock,
}

impl Pendulum {
    pub fn new(variant: Variant, options: &EnvOptions) -> Result<Self, EnvError> {
        let spec = env::apply_options(spec(variant), options)?;
        let observed = match variant {
            Variant::Full => FULL,
            Variant::Partial => PARTIAL,
        };
        let clock = EpisodeClock::new(spec.max_episode_steps);
        Ok(Self { spec, observed, theta: 0.0, theta_dot: 0.0, initial: [0.0; 2], clock })
    }

    fn observation(&self) -> Vec<f32> {
        env::select(&full_observation(self.theta, self.theta_dot), self.observed)
    }

    fn info(&self, torque: f32) -> Info {
        Info {
            scalars: vec![torque as f64],
            privileged: vec![angle_normalize(self.theta) as f32, self.theta_dot as f32],
        }
    }

    fn start(&mut self, theta: f64, theta_dot: f64) -> Reset {
        self.theta = theta;
        self.theta_dot = theta_dot;
        self.initial = [theta, theta_dot];
        self.clock.start();
        Reset { obs: self.observation(), info: self.info(0.0) }
    }
}

impl env::Env for Pendulum {
    fn spec(&self) -> &EnvSpec {
        &self.spec
    }

    /// θ ~ U(-π, π) then θ̇ ~ U(-1, 1), drawn in Gymnasium's order.
    fn reset(&mut self, seed: u64) -> Result<Reset, EnvError> {
        let mut rng = Rng::seed_from(seed);
        let theta = rng.uniform(-std::f64::consts::PI, std::f64::consts::PI);
        let theta_dot = rng.uniform(-1.0, 1.0);
        Ok(self.start(theta, theta_dot))
    }

    fn step(&mut self, action: &[f32]) -> Result<Step, EnvError> {
        self.clock.check_running(&self.spec.name)?;
        let [u] = clip_action::<1>(&self.spec, action)?;
        let reward = -cost(self.theta, self.theta_dot, u);
        let new_theta_dot = angular_velocity_update(self.theta, self.theta_dot, u);
        self.theta = angle_update(self.theta, new_theta_dot);
        self.theta_dot = new_theta_dot;
        let truncated = self.clock.tick(false);
        Ok(Step { obs: self.observation(), reward: reward as f32, terminated: false, truncated, info: self.info(u), cut: false })
    }

    /// State `[θ, θ̇]` (rad, rad/s), as setting `env.unwrapped.state` in
    /// Gymnasium after a reset. The seed is unused (no other randomness).
    fn reset_to(&mut self, _seed: u64, state: &[f64]) -> Result<Reset, EnvError> {
        env::check_init_state(&self.spec, state)?;
        Ok(self.start(state[0], state[1]))
    }

    fn initial_state(&self) -> Option<Vec<f64>> {
        Some(self.initial.to_vec())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn angle_normalize_wraps_into_half_open_interval() {
        use std::f64::consts::PI;
        assert!((angle_normalize(3.0 * PI / 2.0) + PI / 2.0).abs() < 1e-12);
        assert!((angle_normalize(-3.0 * PI / 2.0) - PI / 2.0).abs() < 1e-12);
        assert_eq!(angle_normalize(0.25), 0.25);
        assert!((angle_normalize(PI) + PI).abs() < 1e-12, "π maps to -π");
    }

    #[test]
    fn dynamics_match_hand_computation() {
        // From rest at θ = π/2 with u = 1: θ̇' = (15 sin(π/2) + 3) 0.05 = 0.9.
        let w = angular_velocity_update(std::f64::consts::FRAC_PI_2, 0.0, 1.0);
        assert!((w - 0.9).abs() < 1e-12, "{w}");
        assert!((angle_update(1.0, 0.9) - 1.045).abs() < 1e-12);
        assert_eq!(angular_velocity_update(1.0, 7.9, 2.0), MAX_SPEED, "speed is clipped");
        let c = cost(0.5, 2.0, 2.0);
        assert!((c - (0.25 + 0.4 + 0.004)).abs() < 1e-7, "{c}");
    }
}
