#!/usr/bin/env python3
"""PyTorch side of `headstart bench train`: the paper's MiniGrid training loop in one file.

Our own re-implementation of what docs/METHOD.md says the paper's code does (not a copy of
its repository), written the lean way a careful PyTorch user would write it:

- 1 Python MiniGrid env (minigrid 3.2.0). Paper train-level seeding: level 0 first, then at
  every episode end a new level `randint(0, 10000)` from a seeded numpy generator, used as
  `reset(seed=level)`. Time-outs are terminal (no bootstrapping at t_max).
- Observation: the 7x7x3 image codes as float32, flattened [x][y][c] (147 inputs).
- Separate actor 147-64-64-7 and critic 147-64-64-1, tanh, orthogonal init (hidden gain
  sqrt(2), heads 1, biases 0), one Adam each (lr 1e-4, eps 1e-5).
- PPO (Table A): 2048 steps/update, GAE gamma 0.99 lambda 0.95 bootstrapped from V(s_T),
  4 epochs x 4 minibatches of 512, per-minibatch advantage normalisation, clip 0.2,
  elementwise clipped value loss x 0.5, entropy 0.01, value coef 0.5, grad-norm 0.5 per net.
- RAPID buffer (unless --ppo-only): 10,000 rows; after every update the episodes finished in
  its rollout are inserted, every finished episode's observations are counted (global visit
  counts, never reset), then every row is re-scored w0*ext + w1*local + w2*global
  - 1e-10*longevity (global = the episode's mean 1/sqrt(N(o)) under the current counts),
  sorted and cut to the best 10,000 rows. Then 5 BC batches of 256 rows sampled uniformly
  with replacement, NLL, stepping the actor's Adam, no clipping.
- Optional demos (--demos, a headstart safetensors file): its episodes enter the buffer and
  the counts before training; --pretrain-steps BC steps on them before the first rollout.

Prints one JSON line per update ({"event": "update", frames, wall_s, return_mean100, ...}),
writes the same rows to RUN_DIR/metrics.jsonl (`headstart plot` draws them), and ends with
one summary line in the schema `headstart bench train` uses for its own rows.
torch is pinned to --threads (default 1).

Run:  .venv-bench/bin/python benches/train_torch.py --task O1Dlhb --frames 102400 \
          --demos data/O1Dlhb_bot.safetensors --pretrain-steps 3000 --target-return 0.8
"""
import argparse
import collections
import json
import os
import sys
import time

import numpy as np
import torch
from torch import nn

TASKS = {
    # short name -> gymnasium id (None: built directly from its minigrid class)
    "O1Dlhb": "MiniGrid-ObstructedMaze-1Dlhb-v0",
    "MN12S10": None,  # not registered upstream: MultiRoomEnv(12, 12, 10, max_steps=240)
}


def make_env(task):
    import gymnasium
    import minigrid  # noqa: F401  (registers the MiniGrid ids)

    if task == "O1Dlhb":
        return gymnasium.make(TASKS[task])
    if task == "MN12S10":
        from minigrid.envs import MultiRoomEnv

        return MultiRoomEnv(minNumRooms=12, maxNumRooms=12, maxRoomSize=10, max_steps=240)
    raise SystemExit(f"--task {task!r}: expected one of {sorted(TASKS)}")


def mlp(out, head_gain):
    layers = [nn.Linear(147, 64), nn.Tanh(), nn.Linear(64, 64), nn.Tanh(), nn.Linear(64, out)]
    for layer in layers:
        if isinstance(layer, nn.Linear):
            gain = head_gain if layer.out_features == out else np.sqrt(2)
            nn.init.orthogonal_(layer.weight, gain)
            nn.init.zeros_(layer.bias)
    return nn.Sequential(*layers)


class RapidBuffer:
    """Rows of (obs, action) ranked by the RAPID score; re-sorted once per update."""

    def __init__(self, capacity, w0, w1, w2):
        self.capacity, self.w = capacity, (w0, w1, w2)
        self.obs = np.zeros((0, 147), np.uint8)
        self.actions = np.zeros(0, np.int64)
        self.obs_ids = np.zeros(0, np.int64)  # index into self.counts
        self.episode = np.zeros(0, np.int64)  # global episode number
        self.ext = np.zeros(0)
        self.local = np.zeros(0)
        self.longevity = np.zeros(0)
        self.key_ids = {}  # exact 147-byte observation -> id
        self.counts = np.zeros(1024, np.int64)
        self.episodes = 0

    def _ids(self, obs):
        ids = np.empty(len(obs), np.int64)
        for i, row in enumerate(obs):
            key = row.tobytes()
            ids[i] = self.key_ids.setdefault(key, len(self.key_ids))
        if len(self.key_ids) > len(self.counts):
            self.counts = np.concatenate([self.counts, np.zeros(len(self.counts), np.int64)])
        return ids

    def insert(self, episodes):
        """episodes: list of (obs uint8 (T,147), actions (T,), return)."""
        if not episodes:
            return
        new = {k: [] for k in ("obs", "actions", "ids", "episode", "ext", "local")}
        for obs, actions, ret in episodes:
            ids = self._ids(obs)
            np.add.at(self.counts, ids, 1)  # every step counts, repeats included
            n = len(actions)
            new["obs"].append(obs)
            new["actions"].append(actions)
            new["ids"].append(ids)
            new["episode"].append(np.full(n, self.episodes))
            new["ext"].append(np.full(n, ret))
            new["local"].append(np.full(n, len(np.unique(ids)) / n))
            self.episodes += 1
        # Longevity grows by one per inserted episode for every row already stored.
        self.longevity = self.longevity + len(episodes)
        fresh = sum(len(a) for a in new["actions"])
        self.obs = np.concatenate([self.obs, *new["obs"]])
        self.actions = np.concatenate([self.actions, *new["actions"]])
        self.obs_ids = np.concatenate([self.obs_ids, *new["ids"]])
        self.episode = np.concatenate([self.episode, *new["episode"]])
        self.ext = np.concatenate([self.ext, *new["ext"]])
        self.local = np.concatenate([self.local, *new["local"]])
        self.longevity = np.concatenate([self.longevity, np.zeros(fresh)])
        self._sort_and_drop()

    def _sort_and_drop(self):
        w0, w1, w2 = self.w
        # Global bonus of each stored episode under the current counts: mean of 1/sqrt(N).
        inv = 1.0 / np.sqrt(self.counts[self.obs_ids])
        _, ep_index = np.unique(self.episode, return_inverse=True)
        glob = np.bincount(ep_index, inv) / np.bincount(ep_index)
        score = w0 * self.ext + w1 * self.local + w2 * glob[ep_index] - 1e-10 * self.longevity
        keep = np.argsort(score, kind="stable")[-self.capacity:]
        for name in ("obs", "actions", "obs_ids", "episode", "ext", "local", "longevity"):
            setattr(self, name, getattr(self, name)[keep])
        self.obs_float = torch.from_numpy(self.obs.astype(np.float32))
        self.actions_t = torch.from_numpy(self.actions)

    def __len__(self):
        return len(self.actions)


def gae(rewards, values, dones, last_value, gamma, lam):
    n = len(rewards)
    adv = np.zeros(n, np.float32)
    last = 0.0
    for t in reversed(range(n)):
        nonterm = 1.0 - dones[t]
        next_value = last_value if t == n - 1 else values[t + 1]
        delta = rewards[t] + gamma * next_value * nonterm - values[t]
        last = delta + gamma * lam * nonterm * last
        adv[t] = last
    return adv


def load_demos(path):
    from safetensors import safe_open
    from safetensors.numpy import load_file

    meta = safe_open(path, framework="np").metadata()
    if meta.get("action_order") != "upstream":
        raise SystemExit(f"--demos {path}: actions are in {meta.get('action_order')!r} order; "
                         "Python minigrid uses the upstream order")
    d = load_file(path)
    obs = d["obs"].reshape(len(d["actions"]), 147)
    starts = np.concatenate([[0], np.cumsum(d["episode_lengths"].astype(np.int64))])
    return meta["env_id"], [
        (obs[starts[e]:starts[e + 1]], d["actions"][starts[e]:starts[e + 1]].astype(np.int64),
         float(d["returns"][e]))
        for e in range(len(d["returns"]))
    ]


def emit(value, out=sys.stdout):
    out.write(json.dumps(value) + "\n")
    out.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", default="O1Dlhb", choices=sorted(TASKS))
    ap.add_argument("--frames", type=int, default=102_400, help="stop after this many frames")
    ap.add_argument("--steps-per-update", type=int, default=2048)
    ap.add_argument("--ppo-only", action="store_true", help="no RAPID buffer, no BC")
    ap.add_argument("--demos", help="headstart safetensors dataset for the buffer")
    ap.add_argument("--pretrain-steps", type=int, default=0)
    ap.add_argument("--target-return", type=float, help="stop at return_mean100 >= this")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--num-train-levels", type=int, default=10_000)
    ap.add_argument("--run-dir", help="write metrics.jsonl here")
    args = ap.parse_args()
    if args.pretrain_steps and not args.demos:
        raise SystemExit("--pretrain-steps needs --demos")
    if args.ppo_only and args.demos:
        raise SystemExit("--ppo-only takes no --demos")
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    level_rng = np.random.RandomState(args.seed)
    bc_rng = np.random.default_rng(args.seed + 1)
    gamma, lam, clip, ent_coef, vf_coef, max_grad = 0.99, 0.95, 0.2, 0.01, 0.5, 0.5
    epochs, minibatches, bc_batches, bc_batch = 4, 4, 5, 256
    n = args.steps_per_update

    metrics = None
    if args.run_dir:
        os.makedirs(args.run_dir, exist_ok=True)
        metrics = open(os.path.join(args.run_dir, "metrics.jsonl"), "w")

    env = make_env(args.task)
    # The clock starts with the training itself (after imports and env construction), like
    # the Rust rows' wall_s (from the learner's spawn, demos already in the server).
    started = time.perf_counter()
    actor, critic = mlp(7, 1.0), mlp(1, 1.0)
    opt_a = torch.optim.Adam(actor.parameters(), lr=1e-4, eps=1e-5)
    opt_c = torch.optim.Adam(critic.parameters(), lr=1e-4, eps=1e-5)
    buffer = None if args.ppo_only else RapidBuffer(10_000, 1.0, 0.1, 0.001)
    phase = collections.Counter()

    def bc_step():
        idx = torch.from_numpy(bc_rng.integers(0, len(buffer), bc_batch))
        logp = torch.log_softmax(actor(buffer.obs_float[idx]), -1)
        loss = nn.functional.nll_loss(logp, buffer.actions_t[idx])
        opt_a.zero_grad()
        loss.backward()
        opt_a.step()
        return loss.item()

    pretrain_loss = None
    if args.demos:
        env_id, demo_episodes = load_demos(args.demos)
        expected = TASKS.get(args.task)
        if expected and env_id != expected:
            raise SystemExit(f"--demos {args.demos}: recorded on {env_id}, training on {expected}")
        buffer.insert(demo_episodes)
        t = time.perf_counter()
        for _ in range(args.pretrain_steps):
            pretrain_loss = bc_step()
        phase["pretrain_s"] += time.perf_counter() - t

    obs_buf = np.zeros((n, 147), np.uint8)
    act_buf = np.zeros(n, np.int64)
    logp_buf = np.zeros(n, np.float32)
    val_buf = np.zeros(n, np.float32)
    rew_buf = np.zeros(n, np.float32)
    done_buf = np.zeros(n, np.float32)
    returns100 = collections.deque(maxlen=100)
    frames = updates = episodes = 0
    # The first level is the run seed (the paper's `env.seed(args.seed)`), then random ones.
    obs, _ = env.reset(seed=args.seed)
    obs = obs["image"].reshape(147)
    ep_obs, ep_act, ep_reward = [], [], 0.0
    time_to_target = None
    last_row = None
    t_online = time.perf_counter()
    while frames < args.frames:
        # Rollout: one env, one forward per step.
        t = time.perf_counter()
        finished = []
        for step in range(n):
            x = torch.from_numpy(obs.astype(np.float32)).unsqueeze(0)
            with torch.no_grad():
                logits = actor(x)[0]
                value = critic(x)[0, 0]
                dist = torch.distributions.Categorical(logits=logits, validate_args=False)
                action = dist.sample()
                logp = dist.log_prob(action)
            a = int(action)
            obs_buf[step], act_buf[step] = obs, a
            logp_buf[step], val_buf[step] = float(logp), float(value)
            ep_obs.append(obs)
            ep_act.append(a)
            nxt, reward, terminated, truncated, _ = env.step(a)
            ep_reward += reward
            rew_buf[step] = reward
            done = terminated or truncated
            done_buf[step] = float(done)
            if done:
                finished.append((np.stack(ep_obs), np.array(ep_act, np.int64), ep_reward))
                returns100.append(ep_reward)
                episodes += 1
                ep_obs, ep_act, ep_reward = [], [], 0.0
                level = level_rng.randint(0, args.num_train_levels)
                nxt, _ = env.reset(seed=int(level))
            obs = nxt["image"].reshape(147)
        frames += n
        with torch.no_grad():
            last_value = float(critic(torch.from_numpy(obs.astype(np.float32)).unsqueeze(0))[0, 0])
        adv = gae(rew_buf, val_buf, done_buf, last_value, gamma, lam)
        ret = adv + val_buf
        phase["rollout_s"] += time.perf_counter() - t

        # PPO.
        t = time.perf_counter()
        obs_t = torch.from_numpy(obs_buf.astype(np.float32))
        act_t, old_logp = torch.from_numpy(act_buf), torch.from_numpy(logp_buf)
        old_v, adv_t, ret_t = torch.from_numpy(val_buf), torch.from_numpy(adv), torch.from_numpy(ret)
        for _ in range(epochs):
            for mb in torch.randperm(n).split(n // minibatches):
                logp_all = torch.log_softmax(actor(obs_t[mb]), -1)
                logp = logp_all.gather(1, act_t[mb].unsqueeze(1)).squeeze(1)
                entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
                a = adv_t[mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                ratio = (logp - old_logp[mb]).exp()
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - clip, 1 + clip)).mean()
                v = critic(obs_t[mb]).squeeze(-1)
                v_clip = old_v[mb] + (v - old_v[mb]).clamp(-clip, clip)
                vl = 0.5 * torch.max((v - ret_t[mb]) ** 2, (v_clip - ret_t[mb]) ** 2).mean()
                loss = pg - ent_coef * entropy + vf_coef * vl
                opt_a.zero_grad()
                opt_c.zero_grad()
                loss.backward()
                nn.utils.clip_grad_norm_(actor.parameters(), max_grad)
                nn.utils.clip_grad_norm_(critic.parameters(), max_grad)
                opt_a.step()
                opt_c.step()
        phase["ppo_s"] += time.perf_counter() - t

        bc_loss = None
        if buffer is not None:
            t = time.perf_counter()
            buffer.insert(finished)
            phase["rapid_s"] += time.perf_counter() - t
            if len(buffer):
                t = time.perf_counter()
                bc_loss = float(np.mean([bc_step() for _ in range(bc_batches)]))
                phase["bc_s"] += time.perf_counter() - t
        updates += 1
        wall = time.perf_counter() - started
        # headstart's rule: a mean only over a full window of 100 finished episodes.
        mean100 = float(np.mean(returns100)) if len(returns100) == 100 else None
        row = {"event": "update", "update": updates, "frames": frames, "wall_s": wall,
               "online_s": time.perf_counter() - t_online, "return_mean100": mean100,
               "episodes": episodes, "bc_loss": bc_loss,
               "buffer_rows": len(buffer) if buffer is not None else None}
        emit(row)
        if metrics:
            emit({k: v for k, v in row.items() if k != "event"}, metrics)
        last_row = row
        if args.target_return is not None and mean100 is not None and mean100 >= args.target_return:
            time_to_target = wall
            break
    online = time.perf_counter() - t_online
    emit({
        "bench": "train", "framework": f"torch {torch.__version__}", "threads": args.threads,
        "task": args.task, "mode": "ppo" if args.ppo_only else "rapid",
        "pretrain_steps": args.pretrain_steps, "pretrain_bc_loss": pretrain_loss,
        "frames": frames, "updates": updates, "episodes": episodes,
        "wall_s": time.perf_counter() - started, "online_s": online,
        "fps": frames / online if online > 0 else None,
        "return_mean100": last_row["return_mean100"] if last_row else None,
        "time_to_target_s": time_to_target,
        "phase_s": {k: round(v, 3) for k, v in phase.items()},
    })


if __name__ == "__main__":
    main()
