"""Reference trajectories of gymnasium-robotics' AdroitHandRelocate-v1, the
arm and hand that pick-screwdriver-touch shares with it.

Reads episodes from the file given as the first argument:
    episode SEED
    qpos Q0 ... Q29      (the 30 arm and hand joints)
    a A0 ... A29
    a ...
For each episode it calls env.reset(seed=SEED, options={"initial_state_dict":
{qpos, qvel, obj_pos, target_pos}}) on gym.make("AdroitHandRelocate-v1")
with the hand at the given joints, at rest, the ball at (0.3, 0.3, 0.035)
(out of the hand's reach) and the target beside it, and applies the
actions (as float32). Prints per step
    step QPOS(30) TOUCH(21) NCON_BALL
(QPOS: the arm and hand joints; TOUCH: the 21 touch sensors; NCON_BALL:
contacts between the hand and the ball, table or ground) and "end" after each episode.
"""

import sys

from episodes import fmt, read_episodes

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np


def main():
    gym.register_envs(gymnasium_robotics)
    env = gym.make("AdroitHandRelocate-v1")
    u = env.unwrapped
    model = u.model
    touch = [int(model.sensor_adr[i]) for i in range(model.nsensor) if model.sensor_type[i] == mujoco.mjtSensor.mjSENS_TOUCH]
    scene = {0, u.obj_body_id, mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "table")}
    out = []
    for rec in read_episodes(sys.argv[1]):
        qpos = np.zeros(36)
        qpos[:30] = rec["qpos"][0]
        state = {"qpos": qpos, "qvel": np.zeros(36), "obj_pos": np.array([0.3, 0.3, 0.035]), "target_pos": np.array([0.3, 0.4, 0.2])}
        env.reset(seed=int(rec["episode"][0]), options={"initial_state_dict": state})
        data = u.data
        for a in rec.get("a", []):
            env.step(np.array(a, dtype=np.float32))
            outside = sum(
                1
                for c in data.contact[: data.ncon]
                if (model.geom_bodyid[c.geom1] in scene) != (model.geom_bodyid[c.geom2] in scene)
            )
            out.append(f"step {fmt(data.qpos[:30])} {fmt(data.sensordata[touch])} {outside}")
        out.append("end")
    print("\n".join(out))


if __name__ == "__main__":
    main()
