"""The Python counterparts of the Rust MuJoCo tasks (see actor/src/mujoco/),
with Gymnasium's API, for the benchmark (bench_env.py via tasks.make).

- `pen`: gym.make("AdroitHandPen-v1", max_episode_steps=100) from
  gymnasium-robotics (v1's 45-value observation).
- `pen-touch`: the same with an observation wrapper giving the Rust task's
  51 values (24 joint angles, 21 touch sensors, goal position, goal axis).
- `quadruped-walk`: dm_control's suite.load("quadruped", "walk") behind a
  minimal Gymnasium adapter: action repeat 2 (rewards summed), the
  observation flattened, truncated at dm_control's time limit.
- `quadruped-walk-pixels`: the same observing a 64x64 frame of camera 2
  (rendered by dm_control after the Rust renderer's visual edits), blanked
  with probability 0.5 (then not rendered).
- `pick-screwdriver-touch`: gym.make("AdroitHandRelocate-v1") (200 steps):
  the same arm, hand and physics step, with v1's ball and its 39-value
  observation instead of the screwdriver scene (no Python version of that
  exists; the arm and hand are what the two share).
- `hook-pull-tab-touch`: the same model file (actor/src/mujoco/pull_tab.xml)
  stepped the same way (10 physics steps per env step, the action moving the
  finger's position target by 3 mm per unit) behind a minimal Gymnasium env
  with the mujoco bindings.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import gymnasium as gym
import numpy as np

TASKS = ("pen", "pen-touch", "quadruped-walk", "quadruped-walk-pixels", "pick-screwdriver-touch", "hook-pull-tab-touch")


class PenTouch(gym.ObservationWrapper):
    """AdroitHandPen-v1 observing joints, touch and goal (no object pose)."""

    def __init__(self, env):
        import mujoco

        super().__init__(env)
        model = env.unwrapped.model
        self.touch = np.array(
            [model.sensor_adr[i] for i in range(model.nsensor) if model.sensor_type[i] == mujoco.mjtSensor.mjSENS_TOUCH]
        )
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (51,), np.float64)

    def observation(self, observation):
        u = self.env.unwrapped
        data = u.data
        goal_pos = data.site_xpos[u.eps_ball_site_id]
        goal_axis = (data.site_xpos[u.tar_t_site_id] - data.site_xpos[u.tar_b_site_id]) / u.tar_length
        return np.concatenate([data.qpos[:24], data.sensordata[self.touch], goal_pos, goal_axis])


class DmcWalk(gym.Env):
    """dm_control's quadruped walk with action repeat, Gymnasium-style."""

    def __init__(self, pixels, repeat=2):
        from dm_control import suite

        self._suite = suite
        self._env = suite.load("quadruped", "walk", task_kwargs={"random": 0})
        self._pixels = pixels
        self._repeat = repeat
        spec = self._env.action_spec()
        self.action_space = gym.spaces.Box(spec.minimum.astype(np.float32), spec.maximum.astype(np.float32))
        self._rng = np.random.default_rng(0)
        if pixels:
            m = self._env.physics.model
            m.vis.quality.shadowsize = 0
            m.vis.quality.offsamples = 0
            m.mat_reflectance[m.name2id("grid", "material")] = 0.0

    def _obs(self, ts):
        if not self._pixels:
            return np.concatenate([np.asarray(v).ravel() for v in ts.observation.values()])
        if self._rng.random() < 0.5:
            return np.zeros((3, 64, 64), np.float32)
        img = self._env.physics.render(height=64, width=64, camera_id=2)
        return (img.astype(np.float32) / 255.0).transpose(2, 0, 1)

    def reset(self, seed=None, options=None):
        if seed is not None:
            self._env.task._random = np.random.RandomState(seed)
            self._rng = np.random.default_rng(seed)
        return self._obs(self._env.reset()), {}

    def step(self, action):
        reward = 0.0
        for _ in range(self._repeat):
            ts = self._env.step(action)
            reward += ts.reward
            if ts.last():
                break
        return self._obs(ts), reward, False, ts.last(), {}


class PullTab(gym.Env):
    """The pull-tab model stepped as the Rust env steps it."""

    def __init__(self):
        import mujoco

        self._mj = mujoco
        here = os.path.dirname(os.path.abspath(__file__))
        self.model = mujoco.MjModel.from_xml_path(os.path.join(here, "..", "src", "mujoco", "pull_tab.xml"))
        self.data = mujoco.MjData(self.model)
        self.action_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self._lo, self._hi = self.model.actuator_ctrlrange[:, 0], self.model.actuator_ctrlrange[:, 1]
        self._can = self.model.body("can").id
        self._home = self.model.body_pos[self._can].copy()
        self._t = 0

    def _obs(self):
        return np.concatenate([self.data.qpos[1:4], self.data.ctrl])

    def reset(self, seed=None, options=None):
        rng = np.random.default_rng(seed)
        self._mj.mj_resetData(self.model, self.data)
        self.model.body_pos[self._can] = self._home + rng.uniform(-0.01, 0.01, 3)
        self.data.qpos[0] = -0.3
        self._mj.mj_forward(self.model, self.data)
        self._t = 0
        return self._obs(), {}

    def step(self, action):
        a = np.clip(action, -1.0, 1.0)
        self.data.ctrl[:] = np.clip(self.data.ctrl + 0.003 * a, self._lo, self._hi)
        for _ in range(10):
            self._mj.mj_step(self.model, self.data)
        self._t += 1
        return self._obs(), -0.1 * float(np.linalg.norm(a)), False, self._t >= 100, {}


def make(task):
    if task == "pick-screwdriver-touch":
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        return gym.make("AdroitHandRelocate-v1", max_episode_steps=200)
    if task == "hook-pull-tab-touch":
        return PullTab()
    if task in ("pen", "pen-touch"):
        import gymnasium_robotics

        gym.register_envs(gymnasium_robotics)
        env = gym.make("AdroitHandPen-v1", max_episode_steps=100)
        return PenTouch(env) if task == "pen-touch" else env
    if task in ("quadruped-walk", "quadruped-walk-pixels"):
        return DmcWalk(pixels=task.endswith("pixels"))
    raise SystemExit(f"unknown MuJoCo task {task!r}; known: {', '.join(TASKS)}")
