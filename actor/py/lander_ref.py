"""Reference trajectories of Gymnasium's continuous LunarLander-v3, driven
by a given stream of unit uniforms instead of numpy's generator.

The Rust env draws every random number as `low + (high - low) * u` with u a
unit uniform from its own generator, in Gymnasium's order (12 terrain
heights, 2 initial-force components, then 2 dispersion values per physics
step). Replacing env.unwrapped.np_random by ScriptedRandom, which computes
numpy's `uniform` the same way from the same u values, makes Gymnasium run
the very same episode, so trajectories can be compared step by step.

Reads episodes from the file given as the first argument:
    episode
    u U1 U2 ...          (the unit uniforms, any number of "u" lines)
    a A0 A1              (one line per action)
Prints per step "step <8 observation values> reward terminated truncated"
(the reset observation as "reset <8 values>") and "end" after each episode.
"""

import sys

from episodes import fmt, read_episodes

import gymnasium as gym
import numpy as np


class ScriptedRandom:
    """Stands in for numpy's Generator: uniform() from given unit draws."""

    def __init__(self, units):
        self.units = list(units)
        self.next = 0

    def _unit(self):
        u = self.units[self.next]
        self.next += 1
        return u

    def uniform(self, low=0.0, high=1.0, size=None):
        if size is None:
            return low + (high - low) * self._unit()
        n = int(np.prod(size))
        return np.array([low + (high - low) * self._unit() for _ in range(n)]).reshape(size)





def main():
    env = gym.make("LunarLander-v3", continuous=True)
    out = []
    for ep in read_episodes(sys.argv[1]):
        units = [u for line in ep.get("u", []) for u in line]
        actions = ep.get("a", [])
        env.unwrapped._np_random = ScriptedRandom(units)
        obs, _ = env.reset()
        out.append("reset " + fmt(obs))
        for a in actions:
            obs, reward, terminated, truncated, _ = env.step(np.array(a, dtype=np.float32))
            out.append(f"step {fmt(obs)} {float(reward)!r} {int(terminated)} {int(truncated)}")
            if terminated or truncated:
                break
        out.append("end")
    print("\n".join(out))


if __name__ == "__main__":
    main()
