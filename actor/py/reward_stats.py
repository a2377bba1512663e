"""What a run's replay holds, reward by reward: the scale a critic must fit.

Reads a Minari dataset directory written by `tcl replay export CKPT DIR
--format minari` (h5py only) and prints the per-step reward distribution,
the fraction of steps above each --above threshold, episode returns
(mean, median, first and last --window episodes in stored order) and the
discounted return-to-go within each episode (gamma --gamma): the values a
critic trained on these data could justify, to set beside its mean Q.
"""

import argparse

import h5py
import numpy as np


def returns_to_go(r, gamma):
    g = np.zeros_like(r)
    acc = 0.0
    for t in range(len(r) - 1, -1, -1):
        acc = r[t] + gamma * acc
        g[t] = acc
    return g


def main():
    p = argparse.ArgumentParser()
    p.add_argument("dataset", help="Minari dataset directory (holds data/main_data.hdf5)")
    p.add_argument("--gamma", type=float, default=0.99)
    p.add_argument("--above", type=float, nargs="*", default=[9.0, 40.0])
    p.add_argument("--window", type=int, default=100)
    args = p.parse_args()
    f = h5py.File(f"{args.dataset}/data/main_data.hdf5", "r")
    eps = sorted(f.keys(), key=lambda k: int(k.split("_")[1]))
    rewards = [f[k]["rewards"][:].astype(np.float64) for k in eps]
    if not rewards:
        raise SystemExit(f"{args.dataset}: no episodes")
    r = np.concatenate(rewards)
    g = np.concatenate([returns_to_go(x, args.gamma) for x in rewards])
    ret = np.array([x.sum() for x in rewards])
    w = min(args.window, len(ret))
    print(f"episodes {len(eps)} steps {len(r)}")
    print(f"reward mean {r.mean():.3f} std {r.std():.3f} min {r.min():.2f} max {r.max():.2f}")
    for th in args.above:
        print(f"steps with reward > {th:g}: {(r > th).mean():.4f}")
    print(f"episode return mean {ret.mean():.1f} median {np.median(ret):.1f} std {ret.std():.1f}")
    print(f"first {w} episodes mean {ret[:w].mean():.1f}, last {w} mean {ret[-w:].mean():.1f} median {np.median(ret[-w:]):.1f}")
    print(f"return-to-go (gamma {args.gamma:g}) mean {g.mean():.1f} median {np.median(g):.1f} p99 {np.percentile(g, 99):.1f} max {g.max():.1f}")


if __name__ == "__main__":
    main()
