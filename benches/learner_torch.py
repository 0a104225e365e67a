#!/usr/bin/env python3
"""PyTorch CPU side of `headstart bench learner`: the same computations on the same shapes.

- PPO update: 2048 synthetic MiniGrid steps (obs codes 0..10 as float), separate
  147-64-64-7 / 147-64-64-1 tanh actor and critic, one Adam each (lr 1e-4, eps 1e-5),
  4 epochs x 4 minibatches of 512, per-minibatch advantage normalisation, clipped surrogate,
  elementwise clipped value loss, entropy 0.01, value 0.5, clip_grad_norm_(0.5) per network.
- BC step: 256 rows sampled uniformly with replacement from 10,000, NLL, actor Adam step.
- IMPALA (16, 32, 32; 2 res blocks; 3x3/2 max-pool pad 1; fc 256; 15 + 1 heads)
  forward + backward at batch 256 on 64x64x3 u8 input /255.
Prints one JSON line in the schema of the Rust bench. Threads: --threads (default 1).
Run:  .venv-bench/bin/python benches/learner_torch.py --threads 1
"""
import argparse
import json
import time

import numpy as np
import torch
from torch import nn


def mlp(out):
    return nn.Sequential(nn.Linear(147, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, out))


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.c0 = nn.Conv2d(c, c, 3, padding=1)
        self.c1 = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x):
        return x + self.c1(torch.relu(self.c0(torch.relu(x))))


class Impala(nn.Module):
    def __init__(self):
        super().__init__()
        layers, cin = [], 3
        for c in (16, 32, 32):
            layers += [nn.Conv2d(cin, c, 3, padding=1), nn.MaxPool2d(3, 2, padding=1), ResBlock(c), ResBlock(c)]
            cin = c
        self.trunk = nn.Sequential(*layers)
        self.fc = nn.Linear(32 * 8 * 8, 256)
        self.actor = nn.Linear(256, 15)
        self.critic = nn.Linear(256, 1)

    def forward(self, x):
        h = self.trunk(x.permute(0, 3, 1, 2) / 255.0)
        h = torch.relu(self.fc(torch.relu(h.flatten(1))))
        return self.actor(h), self.critic(h).squeeze(-1)


def summary(ms):
    ms = sorted(ms)
    return {"median_ms": ms[len(ms) // 2], "min_ms": ms[0], "max_ms": ms[-1], "iters": len(ms)}


def timed(warmup, iters, f):
    for _ in range(warmup):
        f()
    out = []
    for _ in range(iters):
        t = time.perf_counter()
        f()
        out.append((time.perf_counter() - t) * 1e3)
    return out


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--ppo-iters", type=int, default=15)
    ap.add_argument("--bc-iters", type=int, default=200)
    ap.add_argument("--impala-iters", type=int, default=3)
    ap.add_argument("--impala-batch", type=int, default=256)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)

    actor, critic = mlp(7), mlp(1)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4, eps=1e-5)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-4, eps=1e-5)
    n = 2048
    obs = torch.tensor(rng.integers(0, 11, (n, 147)), dtype=torch.float32)
    actions = torch.tensor(rng.integers(0, 7, n))
    old_logp = torch.full((n,), -float(np.log(7)))
    old_v = torch.tensor(rng.uniform(-0.1, 0.1, n), dtype=torch.float32)
    rewards = np.where(np.arange(n) % 97 == 96, 0.8, 0.0)
    dones = np.arange(n) % 97 == 96

    def ppo_update():
        # GAE on the host, as the Rust side does.
        v = old_v.numpy()
        adv = np.zeros(n, dtype=np.float32)
        last = 0.0
        for t in reversed(range(n)):
            nonterm = 0.0 if dones[t] else 1.0
            nv = 0.0 if t == n - 1 else v[t + 1]
            delta = rewards[t] + 0.99 * nv * nonterm - v[t]
            last = delta + 0.99 * 0.95 * nonterm * last
            adv[t] = last
        adv_t = torch.from_numpy(adv)
        ret = adv_t + old_v
        for _ in range(4):
            perm = torch.randperm(n)
            for mb in perm.split(512):
                logp_all = torch.log_softmax(actor(obs[mb]), -1)
                logp = logp_all.gather(1, actions[mb].unsqueeze(1)).squeeze(1)
                ent = -(logp_all.exp() * logp_all).sum(-1).mean()
                a = adv_t[mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                ratio = (logp - old_logp[mb]).exp()
                pg = torch.max(-a * ratio, -a * ratio.clamp(0.8, 1.2)).mean()
                val = critic(obs[mb]).squeeze(-1)
                vc = old_v[mb] + (val - old_v[mb]).clamp(-0.2, 0.2)
                vl = 0.5 * torch.max((val - ret[mb]) ** 2, (vc - ret[mb]) ** 2).mean()
                with torch.no_grad():
                    _kl = ((ratio - 1) - (logp - old_logp[mb])).mean().item()
                    _cf = ((ratio - 1).abs() > 0.2).float().mean().item()
                loss = pg - 0.01 * ent + 0.5 * vl
                opt_a.zero_grad()
                opt_c.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(actor.parameters(), 0.5)
                nn.utils.clip_grad_norm_(critic.parameters(), 0.5)
                opt_a.step()
                opt_c.step()

    rows = 10_000
    demo_obs = torch.tensor(rng.integers(0, 11, (rows, 147)), dtype=torch.float32)
    demo_act = torch.tensor(rng.integers(0, 7, rows))

    def bc_step():
        idx = torch.from_numpy(rng.integers(0, rows, 256))
        loss = nn.functional.nll_loss(torch.log_softmax(actor(demo_obs[idx]), -1), demo_act[idx])
        opt_a.zero_grad()
        loss.backward()
        opt_a.step()
        return loss.item()

    ppo = timed(2, args.ppo_iters, ppo_update)
    bc = timed(20, args.bc_iters, bc_step)
    impala = None
    if args.impala_iters > 0:
        net = Impala()
        x = torch.tensor(rng.integers(0, 256, (args.impala_batch, 64, 64, 3)), dtype=torch.float32)

        def fwd_bwd():
            net.zero_grad()
            logits, values = net(x)
            (logits.sum() + values.sum()).backward()

        impala = summary(timed(1, args.impala_iters, fwd_bwd))
    print(json.dumps({
        "bench": "learner", "framework": f"torch {torch.__version__}", "device": "cpu",
        "threads": args.threads, "ppo_update_2048x4x4": summary(ppo), "bc_step_256": summary(bc),
        "impala_fwd_bwd": impala, "impala_batch": args.impala_batch,
    }))


if __name__ == "__main__":
    main()
