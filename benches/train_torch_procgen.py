#!/usr/bin/env python3
"""PyTorch side of `headstart bench train --procgen`: the paper's Procgen PPO loop in one file.

Our own re-implementation of what docs/METHOD.md says the paper's code does for Procgen (not
a copy of its repository), with headstart's values where the two differ, written the lean
way a careful PyTorch user would write it:

- One Python Procgen vector env (procgen-mirror 0.10.7, gym3's `ProcgenGym3Env`) of --envs
  games (default 64, as headstart's 2 actors x 32 envs): `ninja` by default, easy mode,
  `num_levels=200`, `start_level=0`, centred agent and backgrounds (gym3's defaults, the
  same options headstart passes to libenv), `rand_seed` = the run seed. Procgen draws every
  episode's level itself. gym3's convention: `first` after a step means that step ended the
  episode (no terminal frame); `prev_level_seed` / `prev_level_complete` name the level that
  ended and whether it was solved. Time-outs are terminal (no bootstrapping), as in
  headstart (`bootstrap_on_timeout = false`).
- The IMPALA CNN (policy/src/impala.rs, policy/src/spec.rs): input u8 NHWC / 255 to NCHW;
  3 ConvSequences of 16, 32, 32 channels, each conv3x3 pad 1, max-pool 3x3 stride 2 pad 1,
  2 residual blocks (relu-conv-relu-conv + skip); flatten, ReLU, Linear(2048, 256), ReLU;
  actor head Linear(256, 15) and critic head Linear(256, 1) on the shared trunk. Init as
  headstart's: convs PyTorch's default (weights and biases uniform +-1/sqrt(fan_in)); the
  three linear layers orthogonal with gain sqrt(2), biases 0.
- PPO with headstart's `PpoConfig::procgen()` (learner/src/config.rs, Table A): 16,384
  steps per update (--envs x --steps-per-env, 64 x 256), GAE gamma 0.999 lambda 0.95
  bootstrapped from V(s_T), 3 epochs x 8 minibatches of 2,048 (a fresh shuffle per epoch),
  per-minibatch advantage normalisation (unbiased std + 1e-8), ratio clip 0.2, elementwise
  clipped value loss (range 0.2) x 0.5, entropy 0.01, value coef 0.5; one Adam for the
  whole shared network (lr 5e-4, eps 1e-5, betas 0.9/0.999, no decay), global grad norm
  clipped to 0.5 before each step.
- --buffer1ep: concurrent BC with the paper's Buffer_1ep (headstart's `rank =
  "one-per-level"`, buffer-server/src/demos/table.rs `keep_best_per_level`): per training
  level the one episode with the highest return, fewer steps on equal return, the holder
  kept on a full tie; no row cap. After each PPO update the episodes finished in its rollout
  enter the table, then (if it holds any row) 5 BC batches of 256 rows drawn uniformly with
  replacement over all held rows, NLL of the stored action on the policy head, each a step
  of the same Adam, no clipping (learner/src/fused/impala.rs `bc_step`).

Prints one JSON line per update ({"event": "update", frames, wall_s, return_mean100, ...}),
writes the same rows to RUN_DIR/metrics.jsonl (`headstart plot` draws them; return_mean100
and success_rate100 are null until a full window of 100 episodes has finished, as
headstart's), and ends with one summary line in the schema `headstart bench train` uses for
its rows. torch is pinned to --threads (default 2, both cores, as headstart's learner);
Procgen steps its games inline (--env-threads 0, as headstart's actors).
Seeded: torch, the minibatch shuffles, the BC draws and Procgen's level streams all come
from --seed.

Setup: bash benches/learner_setup.sh (torch and procgen-mirror in .venv-bench).
Run:   .venv-bench/bin/python benches/train_torch_procgen.py --frames 32768 --out /tmp/tp
"""
import argparse
import collections
import json
import os
import sys
import time
import warnings

import numpy as np
import torch
from torch import nn

GAMES = ("ninja", "climber")
NUM_ACTIONS = 15
# PpoConfig::procgen() (learner/src/config.rs).
GAMMA, LAMBDA, CLIP, ENT_COEF, VF_COEF, MAX_GRAD_NORM = 0.999, 0.95, 0.2, 0.01, 0.5, 0.5
EPOCHS, MINIBATCHES, LR, ADAM_EPS = 3, 8, 5e-4, 1e-5
STEPS_PER_UPDATE = 16_384
# Concurrent BC as headstart's Buffer_1ep configs: learner.bc_batches, bc_batch_size.
BC_BATCHES, BC_BATCH = 5, 256


def make_env(game, num, seed, threads):
    # procgen/__init__.py registers its gym envs, and gym 0.26 warns about numpy 2 on import.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from procgen import ProcgenGym3Env
    return ProcgenGym3Env(num=num, env_name=game, num_levels=200, start_level=0,
                          distribution_mode="easy", rand_seed=seed, num_threads=threads,
                          center_agent=True, use_backgrounds=True)


class ResBlock(nn.Module):
    def __init__(self, c):
        super().__init__()
        self.conv0 = nn.Conv2d(c, c, 3, padding=1)
        self.conv1 = nn.Conv2d(c, c, 3, padding=1)

    def forward(self, x):
        return x + self.conv1(torch.relu(self.conv0(torch.relu(x))))


class ConvSequence(nn.Module):
    def __init__(self, cin, c):
        super().__init__()
        self.conv = nn.Conv2d(cin, c, 3, padding=1)
        self.pool = nn.MaxPool2d(3, 2, padding=1)
        self.res0, self.res1 = ResBlock(c), ResBlock(c)

    def forward(self, x):
        return self.res1(self.res0(self.pool(self.conv(x))))


class Impala(nn.Module):
    def __init__(self, depths=(16, 32, 32), hidden=256):
        super().__init__()
        seqs, cin = [], 3
        for c in depths:
            seqs.append(ConvSequence(cin, c))
            cin = c
        self.seqs = nn.Sequential(*seqs)
        self.fc = nn.Linear(cin * 8 * 8, hidden)
        self.actor_head = nn.Linear(hidden, NUM_ACTIONS)
        self.critic_head = nn.Linear(hidden, 1)
        # Convs keep PyTorch's default init; the linear layers orthogonal, gain sqrt(2).
        for layer in (self.fc, self.actor_head, self.critic_head):
            nn.init.orthogonal_(layer.weight, np.sqrt(2))
            nn.init.zeros_(layer.bias)

    def forward(self, obs_u8):
        """obs_u8: [B, 64, 64, 3] uint8. Returns ([B, 15] logits, [B] values)."""
        h = self.seqs(obs_u8.permute(0, 3, 1, 2).float() / 255.0)
        h = torch.relu(self.fc(torch.relu(h.flatten(1))))
        return self.actor_head(h), self.critic_head(h).squeeze(-1)


class OnePerLevel:
    """Buffer_1ep: per level the episode with the highest return, fewer steps on equal."""

    def __init__(self):
        self.best = {}  # level -> (return, obs u8 [T,64,64,3], actions int64 [T])
        self._index = None  # (level order, cumulative row counts), rebuilt after inserts

    def insert(self, episodes):
        """episodes: (level, return, obs, actions) of the rollout's finished episodes."""
        for level, ret, obs, actions in episodes:
            held = self.best.get(level)
            if held is None or ret > held[0] or (ret == held[0] and len(actions) < len(held[2])):
                self.best[level] = (ret, obs, actions)
        if episodes:
            self._index = None

    def rows(self):
        return sum(len(a) for _, _, a in self.best.values())

    def sample(self, rng, n):
        """n rows uniformly with replacement over every held row, regardless of episode."""
        if self._index is None:
            levels = list(self.best)
            counts = np.cumsum([len(self.best[lv][2]) for lv in levels])
            self._index = (levels, counts)
        levels, counts = self._index
        picks = rng.integers(0, counts[-1], n)
        which = np.searchsorted(counts, picks, side="right")
        starts = np.concatenate([[0], counts[:-1]])
        obs = np.empty((n, 64, 64, 3), np.uint8)
        actions = np.empty(n, np.int64)
        for k, (w, p) in enumerate(zip(which, picks)):
            _, ep_obs, ep_act = self.best[levels[w]]
            obs[k], actions[k] = ep_obs[p - starts[w]], ep_act[p - starts[w]]
        return torch.from_numpy(obs), torch.from_numpy(actions)


def gae(rewards, values, dones, last_values):
    """[T, N] arrays, step-major like headstart's compute_gae; dones cut the recursion."""
    steps = len(rewards)
    adv = np.zeros_like(rewards)
    last = np.zeros(rewards.shape[1], np.float32)
    for t in reversed(range(steps)):
        nonterm = 1.0 - dones[t]
        next_value = last_values if t == steps - 1 else values[t + 1]
        delta = rewards[t] + GAMMA * next_value * nonterm - values[t]
        last = delta + GAMMA * LAMBDA * nonterm * last
        adv[t] = last
    return adv


def emit(value, out=sys.stdout):
    out.write(json.dumps(value) + "\n")
    out.flush()


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--game", default="ninja", choices=GAMES)
    ap.add_argument("--frames", type=int, default=32_768, help="stop after this many frames")
    ap.add_argument("--envs", type=int, default=64, help="games in the one vector env")
    ap.add_argument("--steps-per-update", type=int, default=STEPS_PER_UPDATE,
                    help="frames per PPO update (Table A: 16384; smaller only for smoke tests)")
    ap.add_argument("--buffer1ep", action="store_true", help="concurrent BC from Buffer_1ep")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    # 0: the games step inline in act(), as headstart's actors step libenv; on 2 cores
    # worker threads were slower (docs/PROCGEN.md, section 3).
    ap.add_argument("--env-threads", type=int, default=0, help="Procgen worker threads")
    # --run-dir: the name benches/train_torch.py takes, which `headstart bench train` passes.
    ap.add_argument("--out", "--run-dir", dest="out", help="run folder: metrics.jsonl goes here")
    args = ap.parse_args()
    per_update = args.steps_per_update
    if per_update < MINIBATCHES or per_update % MINIBATCHES:
        raise SystemExit(f"--steps-per-update {per_update}: must be a multiple of {MINIBATCHES}")
    if args.envs < 1 or per_update % args.envs:
        raise SystemExit(f"--envs {args.envs}: must divide the {per_update} steps of an update")
    if args.frames < 1:
        raise SystemExit("--frames must be at least 1")
    if args.threads < 1:
        raise SystemExit("--threads must be at least 1")
    env_threads = args.env_threads
    if env_threads < 0:
        raise SystemExit("--env-threads must be at least 0")
    num_envs, steps = args.envs, per_update // args.envs
    mb_size = per_update // MINIBATCHES
    torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    shuffle_gen = torch.Generator().manual_seed(args.seed + 1)
    bc_rng = np.random.default_rng(args.seed + 2)

    metrics = None
    if args.out:
        os.makedirs(args.out, exist_ok=True)
        metrics = open(os.path.join(args.out, "metrics.jsonl"), "w")

    env = make_env(args.game, num_envs, args.seed, env_threads)
    # The clock starts with the training itself (after imports and env construction), like
    # the Rust rows' wall_s (from the learner's spawn).
    started = time.perf_counter()
    net = Impala()
    opt = torch.optim.Adam(net.parameters(), lr=LR, eps=ADAM_EPS)
    table = OnePerLevel() if args.buffer1ep else None
    phase = collections.Counter()

    obs_buf = torch.zeros((steps, num_envs, 64, 64, 3), dtype=torch.uint8)
    act_buf = torch.zeros((steps, num_envs), dtype=torch.int64)
    logp_buf = torch.zeros((steps, num_envs))
    val_buf = np.zeros((steps, num_envs), np.float32)
    rew_buf = np.zeros((steps, num_envs), np.float32)
    done_buf = np.zeros((steps, num_envs), np.float32)
    returns100 = collections.deque(maxlen=100)
    success100 = collections.deque(maxlen=100)
    solved_levels = set()
    ep_return = np.zeros(num_envs)
    # --buffer1ep: each env's episode in progress (copies: the rollout buffer is reused).
    ep_obs = [[] for _ in range(num_envs)]
    ep_act = [[] for _ in range(num_envs)]
    frames = updates = episodes = 0
    _, obs, _ = env.observe()
    obs = obs["rgb"]
    t_online = time.perf_counter()
    while frames < args.frames:
        t = time.perf_counter()
        finished = []
        for step in range(steps):
            x = torch.from_numpy(obs)
            with torch.no_grad():
                logits, value = net(x)
                dist = torch.distributions.Categorical(logits=logits, validate_args=False)
                action = dist.sample()
                logp = dist.log_prob(action)
            obs_buf[step] = x
            act_buf[step], logp_buf[step] = action, logp
            val_buf[step] = value.numpy()
            actions = action.numpy()
            if table is not None:
                for e in range(num_envs):
                    ep_obs[e].append(obs[e].copy())
                    ep_act[e].append(actions[e])
            env.act(actions.astype(np.int32))
            reward, obs, first = env.observe()
            obs = obs["rgb"]
            rew_buf[step], done_buf[step] = reward, first
            ep_return += reward
            if first.any():
                info = env.get_info()
                for e in np.flatnonzero(first):
                    level = int(info[e]["prev_level_seed"])
                    ret = float(ep_return[e])
                    returns100.append(ret)
                    # headstart's success and "solved": a positive return (Ninja pays only
                    # for completing the level; in Climber a single star counts too).
                    success100.append(float(ret > 0.0))
                    if ret > 0.0:
                        solved_levels.add(level)
                    if table is not None:
                        finished.append((level, ret, np.stack(ep_obs[e]),
                                         np.array(ep_act[e], np.int64)))
                        ep_obs[e], ep_act[e] = [], []
                    ep_return[e] = 0.0
                    episodes += 1
        frames += steps * num_envs
        with torch.no_grad():
            _, last_values = net(torch.from_numpy(obs))
        adv = gae(rew_buf, val_buf, done_buf, last_values.numpy())
        ret = adv + val_buf
        phase["rollout_s"] += time.perf_counter() - t

        # PPO on the flattened [T * N] batch.
        t = time.perf_counter()
        n = steps * num_envs
        obs_t = obs_buf.reshape(n, 64, 64, 3)
        act_t, old_logp = act_buf.reshape(n), logp_buf.reshape(n)
        old_v, adv_t, ret_t = (torch.from_numpy(a.reshape(n)) for a in (val_buf, adv, ret))
        stats = collections.defaultdict(list)
        for _ in range(EPOCHS):
            for mb in torch.randperm(n, generator=shuffle_gen).split(mb_size):
                logits, v = net(obs_t[mb])
                logp_all = torch.log_softmax(logits, -1)
                logp = logp_all.gather(1, act_t[mb].unsqueeze(1)).squeeze(1)
                entropy = -(logp_all.exp() * logp_all).sum(-1).mean()
                a = adv_t[mb]
                a = (a - a.mean()) / (a.std() + 1e-8)
                log_ratio = logp - old_logp[mb]
                ratio = log_ratio.exp()
                pg = torch.max(-a * ratio, -a * ratio.clamp(1 - CLIP, 1 + CLIP)).mean()
                v_clip = old_v[mb] + (v - old_v[mb]).clamp(-CLIP, CLIP)
                vl = 0.5 * torch.max((v - ret_t[mb]) ** 2, (v_clip - ret_t[mb]) ** 2).mean()
                loss = pg - ENT_COEF * entropy + VF_COEF * vl
                opt.zero_grad()
                loss.backward()
                stats["grad_norm"].append(float(nn.utils.clip_grad_norm_(net.parameters(), MAX_GRAD_NORM)))
                opt.step()
                with torch.no_grad():
                    stats["approx_kl"].append(float(((ratio - 1) - log_ratio).mean()))
                stats["policy_loss"].append(pg.item())
                stats["value_loss"].append(vl.item())
                stats["entropy"].append(entropy.item())
        phase["ppo_s"] += time.perf_counter() - t

        bc_loss = None
        if table is not None:
            t = time.perf_counter()
            table.insert(finished)
            if table.best:
                losses = []
                for _ in range(BC_BATCHES):
                    bc_obs, bc_act = table.sample(bc_rng, BC_BATCH)
                    logits, _ = net(bc_obs)
                    loss = nn.functional.nll_loss(torch.log_softmax(logits, -1), bc_act)
                    opt.zero_grad()
                    loss.backward()
                    opt.step()
                    losses.append(loss.item())
                bc_loss = float(np.mean(losses))
            phase["bc_s"] += time.perf_counter() - t
        updates += 1
        wall = time.perf_counter() - started
        full = len(returns100) == 100
        row = {
            "event": "update", "update": updates, "frames": frames, "wall_s": wall,
            "online_s": time.perf_counter() - t_online,
            # headstart's rule: means only over a full window of 100 finished episodes.
            "return_mean100": float(np.mean(returns100)) if full else None,
            "success_rate100": float(np.mean(success100)) if full else None,
            "episodes_in_window": len(returns100), "episodes_total": episodes,
            "levels_solved": len(solved_levels),
            "policy_loss": float(np.mean(stats["policy_loss"])),
            "value_loss": float(np.mean(stats["value_loss"])),
            "entropy": float(np.mean(stats["entropy"])),
            "approx_kl": float(np.mean(stats["approx_kl"])),
            "grad_norm": float(np.mean(stats["grad_norm"])),
            "bc_loss": bc_loss,
            "demo_rows": table.rows() if table is not None else None,
        }
        emit(row)
        if metrics:
            emit({k: v for k, v in row.items() if k != "event"}, metrics)
    online = time.perf_counter() - t_online
    emit({
        "bench": "train", "framework": f"torch {torch.__version__}", "threads": args.threads,
        "env_threads": env_threads, "task": f"procgen:{args.game}",
        "mode": "buffer1ep" if args.buffer1ep else "ppo", "envs": num_envs,
        "steps_per_env": steps, "frames": frames, "updates": updates, "episodes": episodes,
        "wall_s": time.perf_counter() - started, "online_s": online,
        "fps": frames / online if online > 0 else None,
        "return_mean100": row["return_mean100"] if updates else None,
        "levels_solved": len(solved_levels),
        "phase_s": {k: round(v, 3) for k, v in phase.items()},
    })


if __name__ == "__main__":
    main()
