//! Policies that need no learning: uniform random actions, and heuristic
//! controllers that read the *privileged* state from the step info (so they
//! work on the partially observed variants too — they cheat by design; they
//! are for tests, demos and reference returns, not baselines).
//!
//! [`lander_heuristic`] is a port of Gymnasium's `heuristic` for the
//! continuous LunarLander; [`pendulum_heuristic`] is an energy-pumping
//! swing-up with a PD catch near the top.

use proto::spec::EnvSpec;

use crate::env::Info;
use crate::pendulum;
use crate::rng::Rng;

/// Chooses an action from the last observation and info.
pub trait Policy {
    fn act(&mut self, obs: &[f32], info: &Info) -> Vec<f32>;
}

/// Stream id that keeps the random policy's draws apart from the env's.
const RANDOM_POLICY_STREAM: u64 = 0x9017_C1E5;

/// Uniform random actions within the spec's bounds, seeded.
#[derive(Debug, Clone)]
pub struct RandomPolicy {
    rng: Rng,
    low: Vec<f32>,
    high: Vec<f32>,
}

impl RandomPolicy {
    pub fn new(spec: &EnvSpec, seed: u64) -> Self {
        Self { rng: Rng::seed_stream(seed, RANDOM_POLICY_STREAM), low: spec.action_low.clone(), high: spec.action_high.clone() }
    }
}

impl Policy for RandomPolicy {
    fn act(&mut self, _obs: &[f32], _info: &Info) -> Vec<f32> {
        self.low.iter().zip(&self.high).map(|(&lo, &hi)| self.rng.uniform(lo as f64, hi as f64) as f32).collect()
    }
}

/// Gymnasium's LunarLander heuristic (continuous branch) on the 8-value
/// state (x, y, vx, vy, angle, angular velocity, leg contacts): aim the
/// angle toward the pad, hover at a height proportional to the horizontal
/// offset, and after touchdown only brake the fall.
pub fn lander_heuristic(s: &[f32]) -> [f32; 2] {
    let s: Vec<f64> = s.iter().map(|&v| v as f64).collect();
    let angle_targ = (s[0] * 0.5 + s[2] * 1.0).clamp(-0.4, 0.4);
    let hover_targ = 0.55 * s[0].abs();
    let mut angle_todo = (angle_targ - s[4]) * 0.5 - s[5] * 1.0;
    let mut hover_todo = (hover_targ - s[1]) * 0.5 - s[3] * 0.5;
    if s[6] != 0.0 || s[7] != 0.0 {
        angle_todo = 0.0;
        hover_todo = -s[3] * 0.5;
    }
    [(hover_todo * 20.0 - 1.0).clamp(-1.0, 1.0) as f32, (-angle_todo * 20.0).clamp(-1.0, 1.0) as f32]
}

/// Pendulum swing-up from (θ, θ̇), θ = 0 upright: within 0.5 rad of the
/// top a PD law `u = -(10 θ + 2 θ̇)` (which stabilises the linearised
/// `θ̈ = 15 θ + 3 u`), elsewhere full torque along θ̇ while the energy
/// `½ θ̇² + 15 cos θ` is below the upright value 15 (since dE/dt = 3 u θ̇).
pub fn pendulum_heuristic(theta: f64, theta_dot: f64) -> f32 {
    let theta = pendulum::angle_normalize(theta);
    let max = pendulum::MAX_TORQUE as f64;
    let u = if theta.abs() < 0.5 {
        -(10.0 * theta + 2.0 * theta_dot)
    } else {
        let energy = 0.5 * theta_dot * theta_dot + 1.5 * pendulum::G / pendulum::L * theta.cos();
        let pump = if energy < 1.5 * pendulum::G / pendulum::L { 1.0 } else { -1.0 };
        // From rest (θ̇ = 0) push in any direction to start swinging.
        let direction = if theta_dot == 0.0 { 1.0 } else { theta_dot.signum() };
        pump * direction * max
    };
    u.clamp(-max, max) as f32
}

/// A heuristic controller reading the privileged state from the info.
struct Heuristic {
    control: fn(&[f32]) -> Vec<f32>,
}

impl Policy for Heuristic {
    fn act(&mut self, _obs: &[f32], info: &Info) -> Vec<f32> {
        (self.control)(&info.privileged)
    }
}

/// The heuristic controller for a task, if there is one (a fresh one per
/// rollout; the stateful ones also restart at an episode's first step).
pub fn heuristic_for(task: &str) -> Option<Box<dyn Policy>> {
    match task {
        "pick-screwdriver-touch" => return Some(Box::new(crate::mujoco::screwdriver::ScrewdriverHeuristic::default())),
        "hook-pull-tab-touch" => return Some(Box::new(crate::mujoco::pull_tab::PullTabHeuristic::default())),
        _ => {}
    }
    let control: fn(&[f32]) -> Vec<f32> = match task {
        "lunar-lander" | "lunar-lander-p" => |p| lander_heuristic(p).to_vec(),
        "pendulum" | "pendulum-p" => |p| vec![pendulum_heuristic(p[0] as f64, p[1] as f64)],
        _ => return None,
    };
    Some(Box::new(Heuristic { control }))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lander_heuristic_fires_main_engine_when_falling() {
        let a = lander_heuristic(&[0.0, 0.5, 0.0, -1.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(a[0] > 0.0, "{a:?}");
        // Drifting right: the angle target (0.3) exceeds the angle -> a1 < -0.5 (left engine).
        let a = lander_heuristic(&[0.0, 1.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0]);
        assert!(a[1] < -0.5, "{a:?}");
    }

    #[test]
    fn pendulum_heuristic_holds_the_top_and_pumps_at_the_bottom() {
        assert!(pendulum_heuristic(0.1, 0.0) < 0.0);
        assert_eq!(pendulum_heuristic(std::f64::consts::PI, 1.0), pendulum::MAX_TORQUE);
        assert_eq!(pendulum_heuristic(std::f64::consts::PI, -1.0), -pendulum::MAX_TORQUE);
    }
}
