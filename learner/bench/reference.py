"""PyTorch reference of one TD3+TCL update, for `tcl bench learner`.

The same networks, sizes and losses as the Rust learner (learner/src), written
the way one writes them in PyTorch: nn.Modules, autograd for everything,
torch.optim.Adam per group, EMA by lerp_. Two ways to run h's LSTM:

- `--lstm-impl fused` (the default): one `nn.LSTM` call over the window, the way
  a user writes it. It cannot reset a row inside a window, and needs not:
  the replay's sampler keeps every window inside one episode (after the
  episode's end the window is zero padding with mask 0), so on real batches
  it computes the same loss; the synthetic batches here are built the same way.
- `--lstm-impl cell`: an `nn.LSTMCell` loop with the state masked at episode
  starts, which also handles windows that cross an episode start.

`--autocast` runs forward and backward under
`torch.autocast("cpu", dtype=torch.bfloat16)` (bf16 matrix products, f32
master weights and optimiser state), the one line a PyTorch user adds.

    python bench/reference.py --obs 51 --act 24 --threads 2 [--batch 256 --l1 16 --l2 16] [--lstm-impl cell] [--autocast] [--device cuda]

prints one JSON line: {"wall_ms": .., "cpu_ms": .. (mean per update), ...}.
"""

import contextlib

import argparse
import json
import time

import torch
import torch.nn as nn
import torch.nn.functional as F


# oneDNN builds no bf16 LSTM on a CPU without bf16 instructions: there the
# autocast reference runs nn.LSTM in f32 (what such a user gets to work),
# and says so in its JSON line.
LSTM_IN_F32 = False


def fused_lstm(lstm, x):
    global LSTM_IN_F32
    if not LSTM_IN_F32:
        try:
            return lstm(x)[0]
        except RuntimeError as e:
            if "primitive descriptor for the LSTM" not in str(e):
                raise
            LSTM_IN_F32 = True
    with torch.autocast(x.device.type, enabled=False):
        return lstm(x.float())[0]


def mlp(dims):
    layers = []
    for i, (a, b) in enumerate(zip(dims[:-1], dims[1:])):
        layers.append(nn.Linear(a, b))
        if i < len(dims) - 2:
            layers.append(nn.ReLU())
    return nn.Sequential(*layers)


class Query(nn.Module):
    """h: LSTM over [z_t, a_{t-1}] then an MLP head to q."""

    def __init__(self, inp, hidden, d_q, fused):
        super().__init__()
        self.fused = fused
        if fused:
            self.lstm = nn.LSTM(inp, hidden, batch_first=True)
        else:
            self.cell = nn.LSTMCell(inp, hidden)
        self.head = mlp([hidden, hidden, d_q])
        self.hidden = hidden

    def forward(self, x, keep):  # x [N, T, in], keep [N, T]
        if self.fused:
            # Windows start at a step and stay in one episode: no reset inside.
            return self.head(fused_lstm(self.lstm, x))
        n, t_len, _ = x.shape
        h = x.new_zeros(n, self.hidden)
        c = x.new_zeros(n, self.hidden)
        outs = []
        for t in range(t_len):
            k = keep[:, t : t + 1]
            h, c = self.cell(x[:, t], (h * k, c * k))
            outs.append(h)
        return self.head(torch.stack(outs, 1))


class Encoders(nn.Module):
    def __init__(self, obs, act, hidden, z, lstm, d_q, d_k, fused):
        super().__init__()
        self.f = mlp([obs, hidden, z])
        self.h = Query(z + act, lstm, d_q, fused)
        self.g = mlp([obs + 1, hidden, d_k])
        self.W = nn.Parameter(torch.empty(d_q, d_k).uniform_(-(d_k**-0.5), d_k**-0.5))


class Critic(nn.Module):
    def __init__(self, feat, act, hidden):
        super().__init__()
        self.net = mlp([feat + act, hidden, hidden, 1])

    def forward(self, feat, a):
        return self.net(torch.cat([feat, a], -1)).squeeze(-1)


class Policy(nn.Module):
    def __init__(self, feat, act, hidden, low, high):
        super().__init__()
        self.net = mlp([feat, hidden, hidden, act])
        self.register_buffer("a_mid", (high + low) / 2)
        self.register_buffer("a_half", (high - low) / 2)

    def forward(self, feat):
        return torch.tanh(self.net(feat)) * self.a_half + self.a_mid


def masked_mean(x, m):
    return (x * m).sum() / m.sum().clamp_min(1.0)


def future(x, l1):
    """out[l-1, t, m] = x[m, t + l] for l in 1..L2, t in 0..L1."""
    u = x[:, 1:].unfold(1, l1, 1)
    return u.permute(1, 3, 0, 2) if u.dim() == 4 else u.permute(1, 2, 0)


def info_nce(q, W, k, valid, first):  # (5)
    n, l1 = q.shape[:2]
    qw = (q @ W).transpose(0, 1)  # [L1, N, dk]
    logits = qw.unsqueeze(0) @ future(k, l1).transpose(-1, -2)  # [L2, L1, N, N]
    key_valid = future(valid, l1)
    logits = logits.masked_fill(key_valid.unsqueeze(2) == 0, -1e9)
    log_p = F.log_softmax(logits, -1).diagonal(0, -2, -1)
    ep = first.cumsum(1)
    same = (future(ep, l1) == ep[:, :l1].transpose(0, 1).unsqueeze(0)).float()
    pair = key_valid * valid[:, :l1].transpose(0, 1).unsqueeze(0) * same
    loss = -(log_p * pair).sum() / pair.sum().clamp_min(1.0)
    with torch.no_grad():
        acc = ((logits.argmax(-1) == torch.arange(n)).float() * pair).sum() / pair.sum().clamp_min(1.0)
    return loss, acc


class Td3Tcl:
    def __init__(self, a):
        low, high = -torch.ones(a.act), torch.ones(a.act)
        dims = (a.obs, a.act, a.hidden, a.z, a.lstm, a.d_q, a.d_k, a.lstm_impl == "fused")
        feat = a.z + a.d_q
        self.a = a
        self.enc, self.enc_t = Encoders(*dims), Encoders(*dims)
        self.q1, self.q2 = Critic(feat, a.act, a.hidden), Critic(feat, a.act, a.hidden)
        self.q1_t, self.q2_t = Critic(feat, a.act, a.hidden), Critic(feat, a.act, a.hidden)
        self.pi, self.pi_t = Policy(feat, a.act, a.hidden, low, high), Policy(feat, a.act, a.hidden, low, high)
        for o, t in [(self.enc, self.enc_t), (self.q1, self.q1_t), (self.q2, self.q2_t), (self.pi, self.pi_t)]:
            t.load_state_dict(o.state_dict())
            t.requires_grad_(False)
        self.enc_opt = torch.optim.Adam(self.enc.parameters(), lr=3e-4)
        self.critic_opt = torch.optim.Adam(list(self.q1.parameters()) + list(self.q2.parameters()), lr=3e-4)
        self.actor_opt = torch.optim.Adam(self.pi.parameters(), lr=3e-4)
        self.updates = 0

    def encode(self, enc, obs, reward, prev_a, keep):
        z = enc.f(obs)
        q = enc.h(torch.cat([z, prev_a], -1), keep)
        k = enc.g(torch.cat([obs, reward.unsqueeze(-1)], -1))
        return z, q, k

    def update(self, b):
        a = self.a
        keep = 1 - b["first"]
        prev_a = b["prev_action"] * keep.unsqueeze(-1)
        valid = b["mask"]
        ctx = torch.autocast(a.device, dtype=torch.bfloat16) if a.autocast else contextlib.nullcontext()
        with ctx:
            return self._update(b, keep, prev_a, valid)

    def _update(self, b, keep, prev_a, valid):
        a = self.a
        z, q, k = self.encode(self.enc, b["obs"], b["reward"], prev_a, keep)
        with torch.no_grad():
            z_t, q_t, k_t = self.encode(self.enc_t, b["obs"], b["reward"], prev_a, keep)
        # (5)-(7)
        l_c, acc = info_nce(q[:, : a.l1], self.enc.W, k, valid, b["first"])
        reg = ((q - q_t).pow(2).sum(-1) / a.d_q + (k - k_t).pow(2).sum(-1) / a.d_k)
        l_tcl = l_c + a.alpha * masked_mean(reg, valid)
        # (1)-(2)
        feat = torch.cat([z, q], -1)
        cm = valid[:, :-1]
        act = b["action"][:, :-1]
        with torch.no_grad():
            feat_t = torch.cat([z_t, q_t], -1)[:, 1:]
            next_a = self.pi_t(feat_t)
            eps = (torch.randn_like(next_a) * a.target_noise).clamp(-a.noise_clip, a.noise_clip) * self.pi.a_half
            next_a = (next_a + eps).clamp(-1.0, 1.0)
            next_q = torch.min(self.q1_t(feat_t, next_a), self.q2_t(feat_t, next_a))
            y = b["reward"][:, :-1] + a.gamma * (1 - b["terminated"][:, :-1]) * next_q
        q1 = self.q1(feat[:, :-1], act)
        q2 = self.q2(feat[:, :-1], act)
        l_critic = masked_mean((q1.float() - y.float()).pow(2), cm) + masked_mean((q2.float() - y.float()).pow(2), cm)
        delay = self.updates % a.policy_delay == 0
        self.enc_opt.zero_grad()
        self.critic_opt.zero_grad()
        (l_critic + l_tcl).backward()
        if delay:  # (3), on the same forward, critic not changed by it
            fd = feat.detach()
            l_actor = -masked_mean(self.q1(fd, self.pi(fd)), valid)
            self.actor_opt.zero_grad()
            l_actor.backward(inputs=list(self.pi.parameters()))
        self.enc_opt.step()
        self.critic_opt.step()
        if delay:
            self.actor_opt.step()
            with torch.no_grad():
                for o, t, tau in [(self.enc, self.enc_t, a.encoder_tau), (self.q1, self.q1_t, a.tau), (self.q2, self.q2_t, a.tau), (self.pi, self.pi_t, a.tau)]:
                    for p, pt in zip(o.parameters(), t.parameters()):
                        pt.lerp_(p, tau)
        self.updates += 1
        return l_critic.item()


def synthetic_batch(n, t, obs, act, episode_len, seed, within_episode):
    """N windows of T steps starting at random steps of episodes of
    `episode_len` steps. `within_episode`: as the replay samples them (a
    window ends with its episode: the final observation, then zero padding,
    all mask 0); otherwise windows run on into the next episode (first = 1)."""
    g = torch.Generator().manual_seed(seed)
    offsets = torch.randint(episode_len, (n, 1), generator=g)
    if within_episode:
        pos = torch.arange(t).unsqueeze(0) + offsets
        past = pos > episode_len
        b = {
            "obs": torch.randn(n, t, obs, generator=g) * (~past).unsqueeze(-1),
            "action": (torch.rand(n, t, act, generator=g) * 2 - 1) * (pos < episode_len).unsqueeze(-1),
            "prev_action": (torch.rand(n, t, act, generator=g) * 2 - 1) * (pos <= episode_len).unsqueeze(-1),
            "reward": torch.randn(n, t, generator=g) * (pos < episode_len),
            "terminated": torch.zeros(n, t),
            "mask": (pos < episode_len).float(),
            "first": (pos == 0).float(),
        }
        return b
    pos = (torch.arange(t).unsqueeze(0) + offsets) % (episode_len + 1)
    return {
        "obs": torch.randn(n, t, obs, generator=g),
        "action": torch.rand(n, t, act, generator=g) * 2 - 1,
        "prev_action": torch.rand(n, t, act, generator=g) * 2 - 1,
        "reward": torch.randn(n, t, generator=g),
        "terminated": torch.zeros(n, t),
        "mask": (pos != episode_len).float(),
        "first": (pos == 0).float(),
    }


def main():
    p = argparse.ArgumentParser()
    for name, default in [("obs", 2), ("act", 1), ("threads", 2), ("batch", 256), ("l1", 16), ("l2", 16),
                          ("hidden", 256), ("z", 64), ("lstm", 128), ("d_q", 64), ("d_k", 64),
                          ("policy_delay", 2), ("warmup", 3), ("iters", 10)]:
        p.add_argument("--" + name, type=int, default=default)
    for name, default in [("gamma", 0.99), ("tau", 0.005), ("encoder_tau", 0.005), ("alpha", 1.0),
                          ("target_noise", 0.2), ("noise_clip", 0.5)]:
        p.add_argument("--" + name, type=float, default=default)
    p.add_argument("--lstm-impl", dest="lstm_impl", choices=["fused", "cell"], default="fused")
    p.add_argument("--autocast", action="store_true")
    p.add_argument("--device", choices=["cpu", "cuda"], default="cpu")
    a = p.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    batches = [synthetic_batch(a.batch, a.l1 + a.l2, a.obs, a.act, 200, i, a.lstm_impl == "fused") for i in range(4)]
    batches = [{k: v.to(a.device) for k, v in b.items()} for b in batches]
    torch.set_default_device(a.device)
    algo = Td3Tcl(a)
    sync = torch.cuda.synchronize if a.device == "cuda" else (lambda: None)
    for i in range(a.warmup):
        algo.update(batches[i % 4])
    sync()
    start, cpu = time.perf_counter(), time.process_time()
    for i in range(a.iters):
        algo.update(batches[i % 4])
    sync()
    wall_ms = (time.perf_counter() - start) * 1e3 / a.iters
    cpu_ms = (time.process_time() - cpu) * 1e3 / a.iters
    print(json.dumps({"wall_ms": wall_ms, "cpu_ms": cpu_ms, "threads": a.threads, "obs": a.obs, "act": a.act, "lstm": a.lstm_impl, "autocast": a.autocast, "device": a.device, "torch": torch.__version__, "lstm_in_f32": LSTM_IN_F32}))


if __name__ == "__main__":
    main()
