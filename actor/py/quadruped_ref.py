"""Reference trajectories and frames of dm_control's quadruped walk.

Trajectories: reads episodes from the file given as the first argument:
    episode REPEAT
    qpos Q0 ... Q22
    qvel V0 ... V21
    act A0 ... A11
    a U0 ... U11
    a ...
For each episode it resets suite.load("quadruped", "walk"), then sets the
state inside `physics.reset_context()` (dm_control's own way to set an
initial state) and applies each action REPEAT times (the env step of the
Rust task: rewards summed, the observation after the last). Prints
    reset OBS(78)
then per env step
    step QPOS(23) REWARD OBS(78)
(floats in repr form, the observation flattened in dm_control's order) and
"end" after each episode.

Frames: with `--frames CAMERAS SIZE FILE` (CAMERAS comma-separated ids),
reads lines "qpos Q0 ... Q22" instead and prints for each pose and camera
"frame CAMERA HEX": the SIZE x SIZE RGB frame as hex (HWC, top row first),
rendered with dm_control's
physics.render after the same visual edits the Rust renderer uses
(shadowsize 0, offsamples 0, floor reflectance 0). Needs MUJOCO_GL=egl.
"""

import os
import sys

from episodes import fmt, read_episodes

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
from dm_control import suite


def flat(observation):
    return np.concatenate([np.asarray(v).ravel() for v in observation.values()])





def trajectories(path):
    env = suite.load("quadruped", "walk", task_kwargs={"random": 0})
    physics = env.physics
    out = []
    for rec in read_episodes(path):
        ep = {k: v[0] for k, v in rec.items() if k not in ("episode", "a")}
        ep["repeat"], ep["actions"] = int(rec["episode"][0]), rec.get("a", [])
        env.reset()
        with physics.reset_context():
            physics.data.qpos[:] = ep["qpos"]
            physics.data.qvel[:] = ep["qvel"]
            physics.data.act[:] = ep["act"]
        out.append("reset " + fmt(flat(env.task.get_observation(physics))))
        for a in ep["actions"]:
            action = np.array(a, dtype=np.float64)
            reward = 0.0
            for _ in range(ep["repeat"]):
                ts = env.step(action)
                reward += ts.reward
            out.append(f"step {fmt(physics.data.qpos)} {float(reward)!r} {fmt(flat(ts.observation))}")
        out.append("end")
    print("\n".join(out))


def frames(path, cameras, size):
    env = suite.load("quadruped", "walk", task_kwargs={"random": 0})
    physics = env.physics
    model = physics.model
    model.vis.quality.shadowsize = 0
    model.vis.quality.offsamples = 0
    model.mat_reflectance[model.name2id("grid", "material")] = 0.0
    env.reset()
    out = []
    with open(path) as f:
        for line in f:
            parts = line.split()
            if not parts or parts[0] != "qpos":
                continue
            with physics.reset_context():
                physics.data.qpos[:] = [float(v) for v in parts[1:]]
            for camera in cameras:
                img = physics.render(height=size, width=size, camera_id=camera)
                out.append(f"frame {camera} " + img.astype(np.uint8).tobytes().hex())
    print("\n".join(out))


def main():
    if len(sys.argv) > 2 and sys.argv[1] == "--frames":
        frames(sys.argv[4], [int(c) for c in sys.argv[2].split(",")], int(sys.argv[3]))
    else:
        trajectories(sys.argv[1])


if __name__ == "__main__":
    main()
