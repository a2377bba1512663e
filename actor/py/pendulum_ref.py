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

from episodes import fmt, read_episodes

import gymnasium as gym
import numpy as np





def main():
    env = gym.make("Pendulum-v1")
    out = []
    for ep in read_episodes(sys.argv[1]):
        state, actions = ep["episode"], [a[0] for a in ep.get("a", [])]
        env.reset(seed=0)
        env.unwrapped.state = np.array(state, dtype=np.float64)
        for u in actions:
            obs, reward, terminated, truncated, _ = env.step(np.array([u], dtype=np.float32))
            out.append(f"step {fmt(obs)} {float(reward)!r} {int(terminated)} {int(truncated)}")
            if terminated or truncated:
                break
        out.append("end")
    print("\n".join(out))


if __name__ == "__main__":
    main()
