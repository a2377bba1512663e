"""Env steps per second of a task's Gymnasium counterpart (see tasks.py).

Steps one env with uniform random actions drawn in advance (a pool of 4096,
cycled) and resets with the next seed when an episode ends, for about
--seconds; prints "steps episodes seconds cpu_seconds" (cpu_seconds: the
process's CPU time meanwhile, all threads). The Rust side is
actor::bench::env_steps, which does the same.
"""

import argparse
import time

import numpy as np

import tasks


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--task", required=True)
    p.add_argument("--seconds", type=float, default=3.0)
    args = p.parse_args()
    env = tasks.make(args.task)
    space = env.action_space
    rng = np.random.default_rng(12345)
    pool = rng.uniform(space.low, space.high, size=(4096,) + space.shape).astype(np.float32)
    seed = 0
    env.reset(seed=seed)
    steps = episodes = 0
    start = time.perf_counter()
    cpu = time.process_time()
    while True:
        for _ in range(256):
            _, _, terminated, truncated, _ = env.step(pool[steps % 4096])
            steps += 1
            if terminated or truncated:
                episodes += 1
                seed += 1
                env.reset(seed=seed)
        elapsed = time.perf_counter() - start
        if elapsed >= args.seconds:
            break
    print(steps, episodes, elapsed, time.process_time() - cpu)


if __name__ == "__main__":
    main()
