#!/usr/bin/env python3
"""Independent float64 numpy reference values for the learner's unit tests.

Computes, from inputs it draws itself (numpy default_rng, fixed seed):
  - the PPO minibatch loss of a small separate actor/critic tanh MLP, and its gradient with
    respect to every parameter by central finite differences (no autograd involved) (CleanRL formulas:
    per-minibatch advantage normalisation with unbiased std + 1e-8, clipped surrogate,
    elementwise clipped value loss 0.5*mean(max(.,.)), entropy, approx-KL k3, clip fraction);
  - GAE with terminated vs truncated steps, with and without time-out bootstrapping;
  - clip_grad_norm_ and two PyTorch Adam steps;
  - behaviour-cloning NLL.
Writes JSON to the path given as the first argument (default: the committed fixture).
Regenerate with:  .venv/bin/python scripts/python/learner_reference.py
"""
import json
import os
import sys

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
DEFAULT_OUT = os.path.join(ROOT, "learner", "tests", "fixtures", "learner_reference.json")

rng = np.random.default_rng(20261213)
OBS, HID, ACT, B = 6, 5, 4, 8
CLIP, ENT, VF = 0.2, 0.01, 0.5


def f32(x):
    """Values exactly representable as float32 (the Rust side holds f32)."""
    return np.asarray(x, dtype=np.float32).astype(np.float64)


def layer(din, dout, scale):
    return f32(rng.normal(0, scale, (dout, din))), f32(rng.normal(0, 0.1, dout))


params = {}
for net, out in (("actor", ACT), ("critic", 1)):
    for name, din, dout in (("fc1", OBS, HID), ("fc2", HID, HID), ("head", HID, out)):
        w, b = layer(din, dout, 0.5)
        params[f"{net}.{name}.weight"] = w
        params[f"{net}.{name}.bias"] = b


def mlp(net, x):
    h = np.tanh(x @ params[f"{net}.fc1.weight"].T + params[f"{net}.fc1.bias"])
    h = np.tanh(h @ params[f"{net}.fc2.weight"].T + params[f"{net}.fc2.bias"])
    return h @ params[f"{net}.head.weight"].T + params[f"{net}.head.bias"]


def log_softmax(z):
    m = z.max(axis=1, keepdims=True)
    return z - m - np.log(np.exp(z - m).sum(axis=1, keepdims=True))


obs = rng.integers(0, 11, (B, OBS)).astype(np.uint8)
x = obs.astype(np.float64)
actions = rng.integers(0, ACT, B)
logp_all = log_softmax(mlp("actor", x))
new_logp = logp_all[np.arange(B), actions]
values = mlp("critic", x)[:, 0]
# Old quantities perturbed enough that some ratios and some values get clipped.
old_logp = f32(new_logp + rng.normal(0, 0.3, B))
old_values = f32(values + rng.normal(0, 0.3, B))
advantages = f32(rng.normal(0.5, 1.0, B))
returns = f32(values + rng.normal(0, 0.5, B))

adv = (advantages - advantages.mean()) / (advantages.std(ddof=1) + 1e-8)
logratio = new_logp - old_logp
ratio = np.exp(logratio)
pg = np.maximum(-adv * ratio, -adv * np.clip(ratio, 1 - CLIP, 1 + CLIP)).mean()
v_clip = old_values + np.clip(values - old_values, -CLIP, CLIP)
vl = 0.5 * np.maximum((values - returns) ** 2, (v_clip - returns) ** 2).mean()
entropy = -(np.exp(logp_all) * logp_all).sum(axis=1).mean()


def total_loss(p):
    """The PPO total loss as a function of all parameters (for finite differences)."""
    saved = dict(params)
    params.update(p)
    try:
        lp_all = log_softmax(mlp("actor", x))
        lp = lp_all[np.arange(B), actions]
        v = mlp("critic", x)[:, 0]
        r = np.exp(lp - old_logp)
        pg_ = np.maximum(-adv * r, -adv * np.clip(r, 1 - CLIP, 1 + CLIP)).mean()
        vc = old_values + np.clip(v - old_values, -CLIP, CLIP)
        vl_ = 0.5 * np.maximum((v - returns) ** 2, (vc - returns) ** 2).mean()
        ent_ = -(np.exp(lp_all) * lp_all).sum(axis=1).mean()
        return pg_ - ENT * ent_ + VF * vl_
    finally:
        params.clear()
        params.update(saved)


# Central finite differences in float64: an autograd-free reference for the gradients.
grads = {}
for name, value in params.items():
    g = np.zeros_like(value)
    for idx in np.ndindex(value.shape):
        h = 1e-6
        plus, minus = value.copy(), value.copy()
        plus[idx] += h
        minus[idx] -= h
        g[idx] = (total_loss({name: plus}) - total_loss({name: minus})) / (2 * h)
    grads[name] = g

ppo = {
    "obs_len": OBS, "hidden": HID, "num_actions": ACT,
    "params": {k: v.ravel().tolist() for k, v in params.items()},
    "obs": obs.ravel().tolist(), "actions": actions.tolist(),
    "old_log_probs": old_logp.tolist(), "old_values": old_values.tolist(),
    "advantages": advantages.tolist(), "returns": returns.tolist(),
    "expected": {
        "normalized_advantages": adv.tolist(),
        "policy_loss": pg, "value_loss": vl, "entropy": entropy,
        "approx_kl": ((ratio - 1) - logratio).mean(),
        "clipfrac": float((np.abs(ratio - 1) > CLIP).mean()),
        "total": pg - ENT * entropy + VF * vl,
        "values_clipped": int((np.abs(values - old_values) > CLIP).sum()),
        "bc_loss": -new_logp.mean(),
        "grads": {k: v.ravel().tolist() for k, v in grads.items()},
    },
}


def gae(rewards, vals, term, trunc, trunc_vals, last_vals, gamma, lam, bootstrap):
    T, N = rewards.shape
    adv = np.zeros((T, N))
    for e in range(N):
        running = 0.0
        for t in reversed(range(T)):
            done = term[t, e] or trunc[t, e]
            nxt = last_vals[e] if t == T - 1 else vals[t + 1, e]
            target = rewards[t, e] + (0.0 if done else gamma * nxt)
            if trunc[t, e] and not term[t, e] and bootstrap:
                target += gamma * trunc_vals[t, e]
            delta = target - vals[t, e]
            running = delta + (0.0 if done else gamma * lam * running)
            adv[t, e] = running
    return adv, adv + vals


T, N = 7, 3
rewards = f32(rng.normal(0, 1, (T, N)))
vals = f32(rng.normal(0, 1, (T, N)))
term = np.zeros((T, N), dtype=bool)
trunc = np.zeros((T, N), dtype=bool)
term[2, 0] = term[5, 1] = True
trunc[4, 0] = trunc[1, 2] = trunc[6, 2] = True
trunc_vals = f32(np.where(trunc, rng.normal(0, 1, (T, N)), 0.0))
last_vals = f32(rng.normal(0, 1, N))
gae_case = {
    "num_envs": N, "gamma": 0.99, "lambda": 0.95,
    "rewards": rewards.ravel().tolist(), "values": vals.ravel().tolist(),
    "terminated": term.ravel().tolist(), "truncated": trunc.ravel().tolist(),
    "truncation_values": trunc_vals.ravel().tolist(), "last_values": last_vals.tolist(),
}
for flag in (False, True):
    a, r = gae(rewards, vals, term, trunc, trunc_vals, last_vals, np.float64(np.float32(0.99)),
               np.float64(np.float32(0.95)), flag)
    gae_case[f"advantages_bootstrap_{str(flag).lower()}"] = a.ravel().tolist()
    gae_case[f"returns_bootstrap_{str(flag).lower()}"] = r.ravel().tolist()

# clip_grad_norm_ (PyTorch: coef = max / (norm + 1e-6), applied when < 1) and Adam.
p0 = [f32(rng.normal(0, 1, 5)), f32(rng.normal(0, 1, (2, 3)))]
g1 = [f32(rng.normal(0, 1, 5)), f32(rng.normal(0, 1, (2, 3)))]
g2 = [f32(rng.normal(0, 0.1, 5)), f32(rng.normal(0, 0.1, (2, 3)))]
norm = np.sqrt(sum((g ** 2).sum() for g in g1))
coef = 0.5 / (norm + 1e-6)
clipped = [g * min(coef, 1.0) for g in g1]
lr, eps, b1, b2 = 1e-2, 1e-5, 0.9, 0.999
m = [np.zeros_like(p) for p in p0]
v = [np.zeros_like(p) for p in p0]
p = [q.copy() for q in p0]
for t, grads in ((1, clipped), (2, g2)):
    for i, g in enumerate(grads):
        m[i] = b1 * m[i] + (1 - b1) * g
        v[i] = b2 * v[i] + (1 - b2) * g * g
        denom = np.sqrt(v[i]) / np.sqrt(1 - b2 ** t) + eps
        p[i] = p[i] - (lr / (1 - b1 ** t)) * m[i] / denom
optim = {
    "p0": [q.ravel().tolist() for q in p0], "g1": [g.ravel().tolist() for g in g1],
    "g2": [g.ravel().tolist() for g in g2], "max_norm": 0.5, "lr": lr, "eps": eps,
    "norm_before": norm, "clipped_g1": [g.ravel().tolist() for g in clipped],
    "p2": [q.ravel().tolist() for q in p],
}

out = sys.argv[1] if len(sys.argv) > 1 else DEFAULT_OUT
with open(out, "w") as f:
    json.dump({"ppo": ppo, "gae": gae_case, "optim": optim}, f, indent=1, sort_keys=True)
    f.write("\n")
