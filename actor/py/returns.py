"""Episode returns of a task's Gymnasium counterpart under a policy.

--policy random: env.action_space.sample() (seeded); --policy heuristic:
Gymnasium's own lunar_lander.heuristic (lander tasks only, on the full
observation, so only for `lunar-lander`). Episode i is reset with seed
--seed + i. Prints one line "return length" per episode.
"""

import argparse

import tasks


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--task", required=True)
    p.add_argument("--policy", choices=["random", "heuristic"], default="random")
    p.add_argument("--episodes", type=int, default=100)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    env = tasks.make(args.task)
    if args.policy == "heuristic":
        if args.task != "lunar-lander":
            raise SystemExit("the Gymnasium heuristic needs the full lunar-lander observation")
        from gymnasium.envs.box2d.lunar_lander import heuristic
    env.action_space.seed(args.seed)
    for i in range(args.episodes):
        obs, _ = env.reset(seed=args.seed + i)
        total, length = 0.0, 0
        while True:
            if args.policy == "heuristic":
                action = heuristic(env, obs)
            else:
                action = env.action_space.sample()
            obs, reward, terminated, truncated, _ = env.step(action)
            total += float(reward)
            length += 1
            if terminated or truncated:
                break
        print(repr(total), length)


if __name__ == "__main__":
    main()
