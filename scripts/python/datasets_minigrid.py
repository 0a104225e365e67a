"""Cross-checks headstart datasets against the reference MiniGrid (Farama minigrid 3.2.0).

    replay DATASET              replay every episode in Python MiniGrid, print JSON verdicts
    paper-fixture DATASET OUT   replay DATASET in Python MiniGrid and write the episodes as one
                                of the paper's ranking-buffer .npy files (docs/METHOD.md 4):
                                307 float64 columns, rows shuffled, the last episode cut to a
                                partial one, as the paper's row-level truncation leaves them
    o1dlhb-door-rows DATASET [EVAL_JSON]
                                O1Dlhb only: which row of the room wall the locked door sits
                                in (1-4), counted over the dataset's distinct levels and over
                                training levels 0..9999; with the JSON of `headstart eval
                                --json` on levels 0..N, the success rate per door row
                                (docs/REPRODUCTION.md, "the bottom-row door")

Levels come from the dataset's rng_backend: `numpy` is minigrid 3.2.0's own
reset(seed=...); `gym021` is the paper's gym 0.21 seeding (sha512 of the seed -> MT19937
RandomState, legacy randint; docs/MINIGRID.md 4.8b) driving the same generators. Actions in
the `paper` order are mapped to upstream (3 toggle, 4 pickup, 5 drop -> 5, 3, 4).
Observations and rewards written to the fixture are the ones Python produced.
"""

import hashlib
import json
import sys

import gymnasium as gym
import numpy as np
from minigrid.envs import MultiRoomEnv
from safetensors import safe_open
from safetensors.numpy import load_file

PAPER_TO_UPSTREAM = [0, 1, 2, 5, 3, 4, 6]
# MN7S8 / MN12S10 are not registered by minigrid; the paper (RIDE-style) registers them so.
CUSTOM_MULTIROOM = {
    "MiniGrid-MultiRoom-N7-S8-v0": (7, 8),
    "MiniGrid-MultiRoom-N12-S10-v0": (12, 10),
}


class LegacyRng:
    """gym 0.21's seeding.np_random(seed) as a stand-in for numpy's Generator.integers."""

    def __init__(self, seed: int):
        a = seed % 2**64
        digest = hashlib.sha512(str(a).encode("utf8")).digest()[:8]
        w0 = int.from_bytes(digest[:4], "little")
        w1 = int.from_bytes(digest[4:8], "little")
        key = [0] if w0 + w1 * 2**32 == 0 else ([w0, w1] if w1 else [w0])
        self.state = np.random.RandomState(np.array(key, dtype=np.uint32))

    def integers(self, low, high):
        return self.state.randint(low, high)


def make_env(env_id: str):
    if env_id in CUSTOM_MULTIROOM:
        rooms, size = CUSTOM_MULTIROOM[env_id]
        return MultiRoomEnv(minNumRooms=rooms, maxNumRooms=rooms, maxRoomSize=size)
    return gym.make(env_id).unwrapped


def reset(env, rng_backend: str, seed: int):
    if rng_backend == "numpy":
        obs, _ = env.reset(seed=seed)
    elif rng_backend == "gym021":
        env._np_random = LegacyRng(seed)
        obs, _ = env.reset()
    else:
        raise SystemExit(f"unknown rng_backend {rng_backend!r}")
    return obs


def episodes(path: str):
    columns = load_file(path)
    with safe_open(path, framework="np") as handle:
        meta = handle.metadata()
    starts = np.concatenate([[0], np.cumsum(columns["episode_lengths"].astype(np.int64))])
    for i, seed in enumerate(columns["level_seeds"]):
        a, b = starts[i], starts[i + 1]
        yield meta, i, int(seed), columns["obs"][a:b], columns["actions"][a:b], columns["rewards"][a:b]


def play(env, meta, seed, actions):
    """Replays actions; returns per-step (obs before, reward, done, obs after)."""
    obs = reset(env, meta["rng_backend"], seed)
    steps = []
    for action in actions:
        upstream = PAPER_TO_UPSTREAM[action] if meta["action_order"] == "paper" else int(action)
        before = obs["image"].copy()
        obs, reward, terminated, truncated, _ = env.step(upstream)
        steps.append((before, float(reward), bool(terminated or truncated), obs["image"].copy()))
    return steps


def replay(path: str) -> None:
    verdicts, env = [], None
    for meta, index, seed, obs, actions, rewards in episodes(path):
        env = env or make_env(meta["env_id"])
        steps = play(env, meta, seed, actions)
        mismatch = None
        for t, (before, reward, done, _) in enumerate(steps):
            if not np.array_equal(before, obs[t]):
                mismatch = (t, "observation")
            elif np.float32(reward) != rewards[t]:
                mismatch = (t, f"reward {reward} vs {rewards[t]}")
            elif done != (t == len(steps) - 1):
                mismatch = (t, "episode end")
            if mismatch:
                break
        verdicts.append({"index": index, "level_seed": seed, "length": len(steps),
                         "ok": mismatch is None, "mismatch": mismatch})
    print(json.dumps({"ok": all(v["ok"] for v in verdicts), "episodes": verdicts}))


def paper_fixture(path: str, out: str) -> None:
    rows, env = [], None
    shuffle = np.random.default_rng(0)
    all_episodes = list(episodes(path))
    for meta, index, seed, _, actions, _ in all_episodes:
        env = env or make_env(meta["env_id"])
        steps = play(env, meta, seed, actions)
        assert steps[-1][2], f"episode {index} does not end where the dataset says"
        ret = sum(r for _, r, _, _ in steps)
        local = len({s[0].tobytes() for s in steps}) / len(steps)
        to_go, dret = 0.0, []
        for _, reward, _, _ in reversed(steps):
            to_go = reward + 0.99 * to_go
            dret.append(to_go)
        dret.reverse()
        episode_idx = 63000 + 17 * index
        for t, (before, reward, done, after) in enumerate(steps):
            row = np.zeros(307)
            row[0:147] = before.reshape(-1)
            row[147] = actions[t]
            row[148] = reward
            row[149:296] = after.reshape(-1)
            row[296] = 1.0 if done else 0.0
            row[297] = episode_idx
            row[298] = ret
            row[299] = dret[t]
            row[300] = t
            row[301] = local
            row[302] = 0.05
            row[303] = ret + 0.1 * local + 0.001 * 0.05
            row[304] = seed
            row[306] = shuffle.integers(0, 50)
            rows.append(row)
    # The buffer's row-level cut-off keeps only part of the last episode (its first 3 steps
    # are gone), which the importer must drop.
    last_len = len(all_episodes[-1][4])
    rows = rows[:len(rows) - last_len] + rows[len(rows) - last_len + 3:]
    matrix = np.stack(rows)
    matrix = matrix[shuffle.permutation(len(matrix))]
    np.save(out, matrix)
    print(json.dumps({"out": out, "rows": len(matrix), "complete_episodes": len(all_episodes) - 1}))


def door_row(env, rng_backend: str, seed: int) -> int:
    reset(env, rng_backend, seed)
    for x in range(env.grid.width):
        for y in range(env.grid.height):
            cell = env.grid.get(x, y)
            if cell is not None and cell.type == "door":
                return y
    raise SystemExit(f"level {seed} has no door: not an O1Dlhb level")


def o1dlhb_door_rows(path: str, eval_path: str | None) -> None:
    levels, meta = [], None
    for meta, _, seed, _, _, _ in episodes(path):
        if seed not in levels:
            levels.append(seed)
    if meta is None or meta["env_id"] != "MiniGrid-ObstructedMaze-1Dlhb-v0":
        raise SystemExit(f"{path}: not an O1Dlhb dataset")
    env, backend = make_env(meta["env_id"]), meta["rng_backend"]
    report = {
        "dataset": path,
        "dataset_levels": len(levels),
        "dataset_levels_by_door_row": {},
        "training_levels_by_door_row": {},
    }
    for seed in levels:
        row = str(door_row(env, backend, seed))
        report["dataset_levels_by_door_row"][row] = report["dataset_levels_by_door_row"].get(row, 0) + 1
    rows_of_training_levels = [door_row(env, backend, seed) for seed in range(10_000)]
    for row in rows_of_training_levels:
        key = str(row)
        report["training_levels_by_door_row"][key] = report["training_levels_by_door_row"].get(key, 0) + 1
    if eval_path:
        with open(eval_path) as handle:
            per_level = json.load(handle)["per_level"]
        success = {}
        for level in per_level:
            if not 0 <= level["level"] < 10_000:
                raise SystemExit(f"{eval_path}: level {level['level']} is outside 0..9999")
            row = str(rows_of_training_levels[level["level"]])
            solved, total = success.get(row, (0.0, 0))
            success[row] = (solved + level["success_rate"], total + 1)
        report["eval_success_by_door_row"] = {
            row: {"levels": total, "success_rate": solved / total} for row, (solved, total) in sorted(success.items())
        }
    print(json.dumps(report, sort_keys=True))


if __name__ == "__main__":
    command = sys.argv[1] if len(sys.argv) > 1 else ""
    if command == "replay" and len(sys.argv) == 3:
        replay(sys.argv[2])
    elif command == "paper-fixture" and len(sys.argv) == 4:
        paper_fixture(sys.argv[2], sys.argv[3])
    elif command == "o1dlhb-door-rows" and len(sys.argv) in (3, 4):
        o1dlhb_door_rows(sys.argv[2], sys.argv[3] if len(sys.argv) == 4 else None)
    else:
        raise SystemExit(__doc__)
