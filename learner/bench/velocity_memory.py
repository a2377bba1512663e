"""Can an LSTM of the shipped lunar-lander-p size recover the hidden
velocities from the observed positions, by supervised regression?

Rolls Gymnasium's LunarLanderContinuous (its heuristic pilot mixed with
random actions, 200k steps), keeps what lunar-lander-p observes (x, y,
angle, the two leg contacts) and trains MLP(128) -> LSTM(64) -> MLP(128)
to predict (vx, vy, angular velocity), standardised, with Adam at 1e-3,
batch 64 windows from a zero state, as the learner's windows start. The
input is [o_t, a_{t-1}] (`raw`) or also d_t = (o_t - o_{t-1}) / s with s
the per-dimension RMS of the changes (`deltas`, `learner.memory_deltas`).
R^2 on 99 held-out episodes, run from their first step with the state
carried, as an actor runs. Usage:

    python learner/bench/velocity_memory.py [--window 16] [--steps 4000]
"""
import argparse
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
from gymnasium.envs.box2d.lunar_lander import heuristic

SEEN, HIDDEN = [0, 1, 4, 6, 7], [2, 3, 5]


def episodes(steps, seed):
    env = gym.make("LunarLander-v3", continuous=True)
    rng = np.random.default_rng(seed)
    out, n = [], 0
    while n < steps:
        o, _ = env.reset(seed=int(rng.integers(1 << 30)))
        random_share = rng.uniform(0.0, 0.5)
        obs, acts, done = [], [], False
        while not done:
            a = rng.uniform(-1, 1, 2) if rng.uniform() < random_share else heuristic(env.unwrapped, o)
            a = np.clip(np.asarray(a) + rng.normal(0, 0.3, 2), -1, 1)
            obs.append(o.copy())
            acts.append(a)
            o, _, term, trunc, _ = env.step(a)
            done = term or trunc
        out.append((np.array(obs, np.float32), np.array(acts, np.float32)))
        n += len(obs)
    return out


def features(ep, deltas, scale):
    o = ep[0][:, SEEN]
    prev_a = np.vstack([np.zeros((1, 2), np.float32), ep[1][:-1]])
    cols = [o, prev_a]
    if deltas:
        cols.append(np.vstack([np.zeros((1, o.shape[1])), np.diff(o, axis=0)]) / scale)
    return np.concatenate(cols, 1).astype(np.float32)


def run(window, steps, deltas, data):
    torch.manual_seed(0)
    train, test = data[:480], data[480:]
    v = np.concatenate([e[0][:, HIDDEN] for e in train])
    mu, sd = v.mean(0), v.std(0)
    scale = np.sqrt(np.concatenate([np.diff(e[0][:, SEEN], axis=0) ** 2 for e in train]).mean(0))
    prep = lambda eps: [(features(e, deltas, scale), ((e[0][:, HIDDEN] - mu) / sd).astype(np.float32)) for e in eps]
    tr, te = prep(train), prep(test)
    d_in = tr[0][0].shape[1]
    f = nn.Sequential(nn.Linear(d_in, 128), nn.ReLU(), nn.Linear(128, 32))
    lstm = nn.LSTM(32, 64, batch_first=True)
    head = nn.Sequential(nn.Linear(64, 128), nn.ReLU(), nn.Linear(128, 3))
    params = [*f.parameters(), *lstm.parameters(), *head.parameters()]
    opt = torch.optim.Adam(params, lr=1e-3)
    rng = np.random.default_rng(1)

    def predict(x):
        return head(lstm(f(x))[0])

    def r2():
        with torch.no_grad():
            p = np.concatenate([predict(torch.tensor(x)[None])[0].numpy() for x, _ in te])
            y = np.concatenate([y for _, y in te])
            return 1 - ((p - y) ** 2).mean(0) / y.var(0)

    t0 = time.time()
    for it in range(1, steps + 1):
        xs, ys = [], []
        for _ in range(64):
            x, y = tr[rng.integers(len(tr))]
            s = rng.integers(0, max(1, len(x) - window))
            xs.append(x[s : s + window])
            ys.append(y[s : s + window])
        w = min(len(x) for x in xs)
        x = torch.tensor(np.array([x[:w] for x in xs]))
        y = torch.tensor(np.array([y[:w] for y in ys]))
        loss = ((predict(x) - y) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        if it in (250, 1000, steps):
            r = r2()
            name = "deltas" if deltas else "raw"
            print(f"input {name:6} window {window} step {it:5}: R2 vx {r[0]:.3f} vy {r[1]:.3f} angular {r[2]:.3f} ({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    ap = argparse.ArgumentParser()
    ap.add_argument("--window", type=int, default=16)
    ap.add_argument("--steps", type=int, default=4000)
    args = ap.parse_args()
    torch.set_num_threads(1)
    data = episodes(200_000, 0)
    for deltas in (False, True):
        run(args.window, args.steps, deltas, data)
