"""How a trained lunar-lander(-p) policy's episodes end, in Gymnasium's own
LunarLanderContinuous-v3: the return, the length, whether the lander came
to rest (Gymnasium ends an episode with +100 only once its body sleeps),
crashed, or ran into the time limit, and whether its legs were down then.

    python actor/py/lander_outcomes.py RUN/checkpoints/acting.safetensors [EPISODES] [FIRST_SEED]

One line per episode, then a tally. The policy acts deterministically
(`load_policy.TclPolicy.step`), as `tcl eval` does.
"""

import sys

import gymnasium as gym
import numpy as np
import torch

from load_policy import TclPolicy

# lunar-lander-p observes x, y, angle and the two leg contacts.
PARTIAL = [0, 1, 4, 6, 7]


def episode(policy, env, seed, observed):
    o, _ = env.reset(seed=seed)
    state, prev, first = policy.initial_state(1), torch.zeros(1, policy.act_dim), [True]
    ret, steps, both_legs_at = 0.0, 0, None
    engines_on = [0, 0]  # steps with an engine on: before, after both legs were first down
    while True:
        obs = torch.tensor(o[observed], dtype=torch.float32).unsqueeze(0)
        a, state = policy.step(obs, prev, first=first, state=state)
        prev, first = a, [False]
        o, r, terminated, truncated, _ = env.step(a[0].numpy())
        ret, steps = ret + r, steps + 1
        # The main engine fires above 0, a side engine beyond +-0.5.
        engines_on[both_legs_at is not None] += float(a[0, 0]) > 0.0 or abs(float(a[0, 1])) > 0.5
        if both_legs_at is None and o[6] > 0.5 and o[7] > 0.5:
            both_legs_at = steps
        if terminated or truncated:
            break
    if truncated:
        end = "time limit"
    elif env.unwrapped.game_over or abs(o[0]) >= 1.0:
        end = "crashed or flew off"
    else:
        end = "came to rest"
    legs = "both legs down" if o[6] > 0.5 and o[7] > 0.5 else f"legs {int(o[6] > 0.5)}{int(o[7] > 0.5)}"
    after = steps - (both_legs_at or steps)
    return ret, steps, end, legs, both_legs_at, engines_on[1] / max(after, 1)


def main():
    torch.set_num_threads(1)
    policy = TclPolicy(sys.argv[1])
    episodes = int(sys.argv[2]) if len(sys.argv) > 2 else 10
    first_seed = int(sys.argv[3]) if len(sys.argv) > 3 else 1000
    observed = PARTIAL if policy.obs_dim == len(PARTIAL) else list(range(8))
    env = gym.make("LunarLanderContinuous-v3")
    ends = {}
    for k in range(episodes):
        ret, steps, end, legs, legs_at, on = episode(policy, env, first_seed + k, observed)
        ends[end] = ends.get(end, 0) + 1
        down = f"both first down at step {legs_at}, an engine on in {100 * on:.0f}% of the steps after" if legs_at else "never both legs down"
        print(f"seed {first_seed + k}: return {ret:7.1f}, {steps:4d} steps, {end}, {legs} at the end ({down})")
    print("episodes: " + ", ".join(f"{n} {end}" for end, n in sorted(ends.items())))


if __name__ == "__main__":
    main()
