"""Load a TCL-RL policy in PyTorch and act with it.

A run's learner writes `runs/<run>/checkpoints/acting.safetensors`: the
acting networks' tensors by name and a metadata block (format
`tcl-acting-v1`: task, algo, sizes, action bounds, observation
normalisation). This module rebuilds the network kind of every algorithm:

- td3-tcl, td3-bc-tcl: z = f(o) (an MLP `f.l*`, or for 64x64 RGB the CNN
  `f.conv0`, `f.conv1`, `f.l0`, LayerNorm `f.ln`, tanh), the LSTM `h.lstm`
  over [z, a_{t-1}] and its head `h.head.l*` giving q; pi([z, q]).
- td3-lstm, td3-bc-lstm: the actor's encoder `a_f` (f's shape: an MLP, or
  the CNN for images) and its LSTM `a_rnn` over [a_f(o), a_{t-1}]; pi(h).
  (Files written before the actor had an encoder have no `a_f`: the LSTM
  reads o itself.)
- td3, td3-bc: pi on the stack of the last 3 frames (zeros before an
  episode's start): the observations, or for images their codes `a_f(o)`.
- sac, sac-bc and sac-lstm, sac-bc-lstm: the same trunks; pi's last layer
  gives 2 act_dim outputs, the mean and log std of a Gaussian over the
  pre-tanh action. ppo, ppo-lstm: pi gives the mean, and the log std is the
  learned vector `pi.log_std`. `step` acts with the mode tanh(mean) (as
  evaluation does); `step(..., sample=True)` draws from it.

Conventions of the tensors: linear weights are `[in, out]` (y = x W + b);
MLPs put ReLU between layers; LSTM weights are `w_ih [in, 4H]`,
`w_hh [H, 4H]`, one bias `b [4H]`, gates in the order [i, f, o, g]; pi is
tanh(MLP) scaled onto [action_low, action_high]. Observations are raw
(`obs_normalisation = none`), or for the offline algorithms normalised by
the dataset's statistics (`obs_normalisation = dataset`: (o - obs_norm.mean)
/ obs_norm.std, both tensors in the file). With `memory_deltas = true` the
memory LSTM (h.lstm, a_rnn) also reads d_t = clip((o_t - o_{t-1}) /
delta_norm.scale, +-10) after [z_t, a_{t-1}], zero at an episode's first
step and on the first step from `initial_state` (the state then carries
the last observation as its third element).

Use:

    from load_policy import TclPolicy
    policy = TclPolicy("runs/<run>/checkpoints/acting.safetensors")
    state = policy.initial_state(1)
    prev = torch.zeros(1, policy.act_dim)
    action, state = policy.step(obs, prev, first=[True], state=state)

`python load_policy.py --check POLICY.safetensors EPISODE.json` replays a
recorded episode (JSON: `obs` [T][E][obs_dim], `first` [T][E], `actions`
[T][E][act_dim] of the Rust policy) and prints `max_abs_diff=<x>`.
"""

import json
import sys

import torch
import torch.nn.functional as F
from safetensors import safe_open

FORMAT = "tcl-acting-v1"
CONV_STRIDES = (2, 1)
LN_EPS = 1e-5


class TclPolicy:
    def __init__(self, path, device="cpu"):
        with safe_open(path, framework="pt", device=device) as f:
            self.meta = f.metadata() or {}
            self.t = {k: f.get_tensor(k) for k in f.keys()}
        if self.meta.get("format") != FORMAT:
            raise ValueError(f"{path}: not a {FORMAT} file (metadata format {self.meta.get('format')!r})")
        self.norm = self.meta.get("obs_normalisation", "none")
        self.deltas = self.meta.get("memory_deltas", "false") == "true"
        if self.norm not in ("none", "dataset"):
            raise ValueError(f"{path}: observation normalisation {self.norm!r} is not known to this loader")
        if self.norm == "dataset" and "obs_norm.mean" not in self.t:
            raise ValueError(f"{path}: obs_normalisation = dataset but no obs_norm.mean / obs_norm.std tensors")
        m = self.meta
        self.algo = m["algo"]
        self.obs_dim, self.act_dim = int(m["obs_dim"]), int(m["act_dim"])
        self.lstm_hidden, self.frame_stack = int(m["lstm_hidden"]), int(m["frame_stack"])
        self.image = m["image"] == "true"
        low = torch.tensor(json.loads(m["action_low"]), dtype=torch.float32, device=device)
        high = torch.tensor(json.loads(m["action_high"]), dtype=torch.float32, device=device)
        self.mid, self.half = (high + low) * 0.5, (high - low) * 0.5
        self.stochastic = self.algo.startswith(("sac", "ppo"))
        if self.algo.endswith("tcl"):
            self.kind = "tcl"
        elif self.algo.endswith("lstm"):
            self.kind = "lstm"
        else:
            self.kind = "fc"

    # Building blocks, as the Rust networks compute them.
    def linear(self, x, name):
        return torch.addmm(self.t[name + ".b"], x, self.t[name + ".w"])

    def mlp(self, x, name):
        n = 0
        while f"{name}.l{n}.w" in self.t:
            n += 1
        for i in range(n):
            x = self.linear(x, f"{name}.l{i}")
            if i < n - 1:
                x = torch.relu(x)
        return x

    def lstm_step(self, x, h, c, name):
        hd = h.shape[1]
        g = torch.addmm(torch.addmm(self.t[name + ".b"], x, self.t[name + ".w_ih"]), h, self.t[name + ".w_hh"])
        sig = torch.sigmoid(g[:, : 3 * hd])
        gg = torch.tanh(g[:, 3 * hd :])
        c = sig[:, hd : 2 * hd] * c + sig[:, :hd] * gg
        h = sig[:, 2 * hd : 3 * hd] * torch.tanh(c)
        return h, c

    def encode(self, obs, name="f"):
        if not self.image:
            return self.mlp(obs, name)
        x = obs.reshape(-1, 3, 64, 64)
        for i, s in enumerate(CONV_STRIDES):
            x = torch.relu(F.conv2d(x, self.t[f"{name}.conv{i}.w"], self.t[f"{name}.conv{i}.b"], stride=s))
        y = self.linear(x.reshape(x.shape[0], -1), f"{name}.l0")
        y = F.layer_norm(y, (y.shape[1],), self.t[f"{name}.ln.g"], self.t[f"{name}.ln.b"], LN_EPS)
        return torch.tanh(y)

    def pi(self, feat, sample=False):
        u = self.mlp(feat, "pi")
        if self.stochastic:
            if "pi.log_std" in self.t:
                mean, log_std = u, self.t["pi.log_std"].clamp(-20.0, 2.0).expand_as(u)
            else:
                mean, log_std = u[:, : self.act_dim], u[:, self.act_dim :].clamp(-20.0, 2.0)
            u = mean + log_std.exp() * torch.randn_like(mean) if sample else mean
        return torch.tanh(u) * self.half + self.mid

    # Acting.
    def actor_encode(self, obs):
        """The baselines' frames: a_f(o) where the file has the encoder."""
        has = "a_f.l0.w" in self.t
        return self.encode(obs, "a_f") if has else obs

    def frame_dim(self):
        return self.t["a_f.l0.w"].shape[1] if "a_f.l0.w" in self.t else self.obs_dim

    def initial_state(self, envs):
        if self.kind == "fc":
            return (torch.zeros(envs, (self.frame_stack - 1) * self.frame_dim()), torch.zeros(envs, 0))
        hc = (torch.zeros(envs, self.lstm_hidden), torch.zeros(envs, self.lstm_hidden))
        return hc + (None,) if self.deltas else hc

    @torch.no_grad()
    def step(self, obs, prev_action, first, state, sample=False):
        """One step for E envs: obs [E, obs_dim], prev_action [E, act_dim]
        (a_{t-1}), first[e] = env e starts an episode now (its state and
        a_{t-1} are zeroed). Returns (action [E, act_dim], new state).
        A SAC policy acts with its mode unless `sample`."""
        if self.norm == "dataset":
            obs = (obs - self.t["obs_norm.mean"]) / self.t["obs_norm.std"]
        keep = torch.tensor([0.0 if f else 1.0 for f in first], dtype=torch.float32).unsqueeze(1)
        prev_a = prev_action * keep
        h0, c0 = state[0] * keep, state[1] * keep
        more = ()
        if self.deltas:
            last = state[2]
            if last is None:
                d = torch.zeros_like(obs)
            else:
                d = ((obs - last) * keep / self.t["delta_norm.scale"]).clamp(-10.0, 10.0)
            prev_a = torch.cat([prev_a, d], 1)
            more = (obs,)
        if self.kind == "tcl":
            z = self.encode(obs)
            h, c = self.lstm_step(torch.cat([z, prev_a], 1), h0, c0, "h.lstm")
            q = self.mlp(h, "h.head")
            return self.pi(torch.cat([z, q], 1), sample), (h, c) + more
        if self.kind == "lstm":
            h, c = self.lstm_step(torch.cat([self.actor_encode(obs), prev_a], 1), h0, c0, "a_rnn")
            return self.pi(h, sample), (h, c) + more
        w = self.frame_dim()
        feat = torch.cat([h0, self.actor_encode(obs)], 1)
        hist = feat[:, w : self.frame_stack * w]
        return self.pi(feat, sample), (hist, c0)


def check(policy_path, episode_path):
    policy = TclPolicy(policy_path)
    with open(episode_path) as f:
        ep = json.load(f)
    obs = torch.tensor(ep["obs"], dtype=torch.float32)
    want = torch.tensor(ep["actions"], dtype=torch.float32)
    steps, envs = obs.shape[0], obs.shape[1]
    state = policy.initial_state(envs)
    prev = torch.zeros(envs, policy.act_dim)
    worst = 0.0
    for t in range(steps):
        a, state = policy.step(obs[t], prev, ep["first"][t], state)
        worst = max(worst, (a - want[t]).abs().max().item())
        prev = want[t]
    print(f"kind={policy.kind} steps={steps} envs={envs} max_abs_diff={worst:.3e}")


if __name__ == "__main__":
    if len(sys.argv) == 4 and sys.argv[1] == "--check":
        check(sys.argv[2], sys.argv[3])
    else:
        sys.exit(__doc__)
