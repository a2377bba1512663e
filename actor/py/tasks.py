"""The Gymnasium counterparts of the Rust tasks (see actor/src/lib.rs).

`pendulum` is Pendulum-v1 and `lunar-lander` is LunarLander-v3 with
continuous=True, both from gym.make (with its standard wrappers: TimeLimit,
OrderEnforcing, PassiveEnvChecker). The "-p" variants add an observation
wrapper that keeps the same components as the Rust env: cos/sin for the
pendulum; x, y, angle and the leg contacts for the lander. The MuJoCo tasks
(pen, pen-touch, quadruped-walk, quadruped-walk-pixels,
pick-screwdriver-touch, hook-pull-tab-touch) come from mujoco_tasks.py.
"""

import gymnasium as gym
import numpy as np

GYM_IDS = {
    "pendulum": ("Pendulum-v1", {}),
    "pendulum-p": ("Pendulum-v1", {}),
    "lunar-lander": ("LunarLander-v3", {"continuous": True}),
    "lunar-lander-p": ("LunarLander-v3", {"continuous": True}),
}

KEPT = {
    "pendulum-p": [0, 1],
    "lunar-lander-p": [0, 1, 4, 6, 7],
}


class KeepComponents(gym.ObservationWrapper):
    """Keeps the observation components `indices` (velocities removed)."""

    def __init__(self, env, indices):
        super().__init__(env)
        self.indices = np.asarray(indices)
        space = env.observation_space
        self.observation_space = gym.spaces.Box(
            space.low[self.indices], space.high[self.indices], dtype=np.float32
        )

    def observation(self, observation):
        return observation[self.indices]


def make(task):
    import mujoco_tasks

    if task in mujoco_tasks.TASKS:
        return mujoco_tasks.make(task)
    if task not in GYM_IDS:
        raise SystemExit(f"unknown task {task!r}; known: {', '.join(GYM_IDS)}")
    gym_id, kwargs = GYM_IDS[task]
    env = gym.make(gym_id, **kwargs)
    if task in KEPT:
        env = KeepComponents(env, KEPT[task])
    return env
