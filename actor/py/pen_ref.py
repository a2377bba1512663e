"""Reference trajectories of gymnasium-robotics' AdroitHandPen-v1.

Reads episodes from the file given as the first argument:
    episode SEED
    qpos Q0 ... Q29
    qvel V0 ... V29
    quat W X Y Z
    a A0 ... A23
    a ...
For each episode it calls env.reset(seed=SEED, options={"initial_state_dict":
{qpos, qvel, desired_orien}}) on gym.make("AdroitHandPen-v1") and applies the
actions (as float32, as an agent would pass them). Prints
    reset OBS(45)
then per step
    step QPOS(30) REWARD SUCCESS OBS(45) TOUCH(21)
(floats in repr form; TOUCH is sensordata of the 21 touch sensors) and "end"
after each episode.
"""

import sys

from episodes import fmt, read_episodes

import gymnasium as gym
import gymnasium_robotics
import mujoco
import numpy as np





def main():
    gym.register_envs(gymnasium_robotics)
    env = gym.make("AdroitHandPen-v1")
    model = env.unwrapped.model
    touch = [
        int(model.sensor_adr[i])
        for i in range(model.nsensor)
        if model.sensor_type[i] == mujoco.mjtSensor.mjSENS_TOUCH
    ]
    out = []
    for rec in read_episodes(sys.argv[1]):
        ep = {k: v[0] for k, v in rec.items() if k not in ("episode", "a")}
        ep["seed"], ep["actions"] = int(rec["episode"][0]), rec.get("a", [])
        state = {
            "qpos": np.array(ep["qpos"], dtype=np.float64),
            "qvel": np.array(ep["qvel"], dtype=np.float64),
            "desired_orien": np.array(ep["quat"], dtype=np.float64),
        }
        obs, _ = env.reset(seed=ep["seed"], options={"initial_state_dict": state})
        out.append("reset " + fmt(obs))
        data = env.unwrapped.data
        for a in ep["actions"]:
            obs, reward, terminated, truncated, info = env.step(np.array(a, dtype=np.float32))
            out.append(
                f"step {fmt(data.qpos)} {float(reward)!r} {int(info['success'])} {fmt(obs)} "
                f"{fmt(data.sensordata[touch])}"
            )
        out.append("end")
    print("\n".join(out))


if __name__ == "__main__":
    main()
