"""The paper's ranking buffer, re-implemented faithfully in numpy, timed per PPO update.

What the paper's code does after every PPO update (docs/METHOD.md 1.1-1.2, PCG repo
`pcg:torch_ac/utils/ranking_buffer.py` + `Counter_Global`):
  1. every episode that finished in the rollout is appended as rows of a float64 table with
     the paper's 307 columns (obs, action, reward, next_obs, done, ep_idx, ret, dret,
     step_order, local, global, totalscore, level, regret, longevity); longevity += 1 for
     all rows on each insertion;
  2. the global counter (dict keyed by the observation as a tuple of floats) gets +1 per step;
  3. `sort_and_drop`: the global bonus (mean 1/sqrt(N)) of every tracked episode is
     recomputed with the new counts, written to its rows, the total score
     w0*ret + w1*local + w2*global - 1e-10*longevity computed, rows argsorted ascending and
     the last `size` kept; tracked episodes are pruned to those still in the table;
  4. BC: 5 x 256 rows by `np.random.choice(range(index), 256)`.

Usage: python benches/buffer_sort_and_drop.py FILE.safetensors [--capacity 10000]
       [--updates 200] [--steps-per-update 2048]
Prints one JSON line (same fields as `headstart bench buffer --phase ranking`).
"""

import argparse
import json
import time

import numpy as np
from safetensors.numpy import load_file

OBS, ACT, REW, NEXT, DONE, EP, RET, DRET, STEP, LOCAL, GLOBAL, TOTAL, LEVEL, REGRET, LONG = (
    0, 147, 148, 149, 296, 297, 298, 299, 300, 301, 302, 303, 304, 305, 306,
)
COLUMNS = 307
W0, W1, W2 = 1.0, 0.1, 0.001


class RankingBuffer:
    def __init__(self, size):
        self.size = size
        self.data = np.zeros((0, COLUMNS))
        self.counts = {}
        self.episodes = {}  # ep_idx -> obs rows (float64), as `_episodes_dict`
        self.next_ep = 0

    def add_episode(self, obs, actions, rewards, level):
        t = len(actions)
        obs = obs.reshape(t, -1).astype(np.float64)
        rows = np.zeros((t, COLUMNS))
        rows[:, OBS:ACT] = obs
        rows[:, ACT] = actions
        rows[:, REW] = rewards
        rows[:-1, NEXT:DONE] = obs[1:]
        rows[-1, DONE] = 1.0
        rows[:, EP] = self.next_ep
        rows[:, RET] = rewards.sum()
        dret = np.zeros(t)
        running = 0.0
        for i in range(t - 1, -1, -1):
            running = rewards[i] + 0.99 * running
            dret[i] = running
        rows[:, DRET] = dret
        rows[:, STEP] = np.arange(t)
        rows[:, LOCAL] = len(np.unique(obs, axis=0)) / t
        rows[:, LEVEL] = level
        self.data[:, LONG] += 1
        self.data = np.concatenate([self.data, rows])
        for o in obs:
            key = tuple(o)
            self.counts[key] = self.counts.get(key, 0) + 1
        self.episodes[self.next_ep] = obs
        self.next_ep += 1

    def sort_and_drop(self):
        bonus = {
            ep: np.mean([1.0 / np.sqrt(self.counts[tuple(o)]) for o in obs])
            for ep, obs in self.episodes.items()
        }
        ep_ids = np.array(sorted(bonus))
        values = np.array([bonus[e] for e in ep_ids])
        rows_ep = self.data[:, EP]
        self.data[:, GLOBAL] = values[np.searchsorted(ep_ids, rows_ep)]
        self.data[:, TOTAL] = (
            W0 * self.data[:, RET]
            + W1 * self.data[:, LOCAL]
            + W2 * self.data[:, GLOBAL]
            - 1e-10 * self.data[:, LONG]
        )
        order = np.argsort(self.data[:, TOTAL])
        self.data = self.data[order[-self.size:]]
        kept = set(np.unique(self.data[:, EP]).astype(int).tolist())
        self.episodes = {e: o for e, o in self.episodes.items() if e in kept}

    def sample(self, batch):
        index = len(self.data)
        picks = np.random.choice(range(index), batch)
        return self.data[picks, OBS:ACT], self.data[picks, ACT]


def main():
    parser = argparse.ArgumentParser()
    parser.add_argument("file")
    parser.add_argument("--capacity", type=int, default=10_000)
    parser.add_argument("--updates", type=int, default=200)
    parser.add_argument("--steps-per-update", type=int, default=2048)
    parser.add_argument("--bc-batches", type=int, default=5)
    parser.add_argument("--bc-batch", type=int, default=256)
    args = parser.parse_args()
    tensors = load_file(args.file)
    lengths = tensors["episode_lengths"].astype(np.int64)
    starts = np.concatenate([[0], np.cumsum(lengths)])
    obs, actions, rewards, seeds = (
        tensors["obs"], tensors["actions"], tensors["rewards"], tensors["level_seeds"],
    )
    episodes = [
        (obs[starts[i]:starts[i + 1]], actions[starts[i]:starts[i + 1]],
         rewards[starts[i]:starts[i + 1]].astype(np.float64), int(seeds[i]))
        for i in range(len(lengths))
    ]
    np.random.seed(0)
    buffer = RankingBuffer(args.capacity)
    cursor = 0

    def next_episode():
        nonlocal cursor
        episode = episodes[cursor % len(episodes)]
        cursor += 1
        return episode

    while len(buffer.data) < args.capacity:
        buffer.add_episode(*next_episode())
        buffer.sort_and_drop()
    insert_s, sample_s, inserted = [], [], 0
    for _ in range(args.updates):
        batch, steps = [], 0
        while steps < args.steps_per_update:
            episode = next_episode()
            steps += len(episode[1])
            batch.append(episode)
        start = time.perf_counter()
        for episode in batch:
            buffer.add_episode(*episode)
        buffer.sort_and_drop()
        insert_s.append(time.perf_counter() - start)
        inserted += len(batch)
        start = time.perf_counter()
        for _ in range(args.bc_batches):
            buffer.sample(args.bc_batch)
        sample_s.append(time.perf_counter() - start)
    insert_s.sort()
    total = sum(insert_s)
    print(json.dumps({
        "bench": "buffer-ranking",
        "impl": "numpy-sort-and-drop",
        "capacity": args.capacity,
        "updates": args.updates,
        "episodes_inserted": inserted,
        "update_insert_ms_mean": total / args.updates * 1e3,
        "update_insert_ms_p50": insert_s[len(insert_s) // 2] * 1e3,
        "episode_insert_us_mean": total / inserted * 1e6,
        "bc_sample_ms_mean": sum(sample_s) / args.updates * 1e3,
        "table_rows": len(buffer.data),
        "distinct_observations": len(buffer.counts),
    }))


if __name__ == "__main__":
    main()
