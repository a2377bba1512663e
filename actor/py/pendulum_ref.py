"""Reference trajectories of Gymnasium's Pendulum-v1 from given states.

Reads episodes from the file given as the first argument:
    episode THETA THETA_DOT
    a U
    a U
    ...
For each episode it resets gym.make("Pendulum-v1"), sets
env.unwrapped.state = [THETA, THETA_DOT], and applies the actions. Prints
per step "step cos sin theta_dot reward terminated truncated" (floats in
repr form) and "end" after each episode.
"""

import sys

import gymnasium as gym
import numpy as np


def episodes(path):
    current = None
    with open(path) as f:
        for line in f:
            parts = line.split()
            if not parts:
                continue
            if parts[0] == "episode":
                if current is not None:
                    yield current
                current = ([float(parts[1]), float(parts[2])], [])
            elif parts[0] == "a":
                current[1].append(float(parts[1]))
    if current is not None:
        yield current


def main():
    env = gym.make("Pendulum-v1")
    out = []
    for state, actions in episodes(sys.argv[1]):
        env.reset(seed=0)
        env.unwrapped.state = np.array(state, dtype=np.float64)
        for u in actions:
            obs, reward, terminated, truncated, _ = env.step(np.array([u], dtype=np.float32))
            out.append(
                "step "
                + " ".join(repr(float(v)) for v in obs)
                + f" {float(reward)!r} {int(terminated)} {int(truncated)}"
            )
            if terminated or truncated:
                break
        out.append("end")
    print("\n".join(out))


if __name__ == "__main__":
    main()
