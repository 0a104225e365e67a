#!/usr/bin/env python3
"""Reference episodes from the real Farama minigrid 3.2.0 for the Rust port's conformance tests.

Two RNG backends, as in docs/MINIGRID.md 4.8:
  numpy   env.reset(seed=s): numpy SeedSequence + PCG64 (minigrid 3.x)
  gym021  gym 0.21's seeding.np_random(s): sha512 of the seed's decimal string keys numpy's
          legacy MT19937 RandomState, drawn with randint (the paper's levels); written here
          from the spec and installed as the env's np_random.

Each record is one level seed: reset(seed), an episode, then a plain reset() (the next level of
the same stream) and a second episode. Per episode: the level digest, the reset obs, the
actions (gym021 records use the paper's action order 3 toggle, 4 pickup, 5 drop), one 8-hex
digest per step, full images for the first steps, and the exact final reward.

Usage:
  minigrid_conformance.py fixtures OUT_DIR [--seeds N]
  minigrid_conformance.py live --case TASK,RNG,SEED [--case ...]   (one JSON line per case)
"""

import argparse
import hashlib
import json
import random
import struct
import sys
from collections import deque

import gymnasium as gym
import minigrid
import numpy as np
from minigrid.core.world_object import Ball, Box, Door, Goal, Key

TASKS = [
    "MiniGrid-ObstructedMaze-1Dlhb-v0",
    "MiniGrid-ObstructedMaze-2Dlh-v0",
    "MiniGrid-MultiRoom-N7-S8-v0",
    "MiniGrid-MultiRoom-N12-S10-v0",
    "MiniGrid-Empty-5x5-v0",
    "MiniGrid-Empty-8x8-v0",
    "MiniGrid-DoorKey-5x5-v0",
    "MiniGrid-DoorKey-8x8-v0",
    "MiniGrid-KeyCorridorS3R1-v0",
    "MiniGrid-MultiRoom-N2-S4-v0",
    "MiniGrid-ObstructedMaze-1Dl-v0",
    "MiniGrid-ObstructedMaze-1Dlh-v0",
]
# Paper index -> upstream index (spec 1.3).
PAPER_TO_UPSTREAM = [0, 1, 2, 5, 3, 4, 6]
UPSTREAM_TO_PAPER = [PAPER_TO_UPSTREAM.index(i) for i in range(7)]
LEFT, RIGHT, FORWARD, PICKUP, DROP, TOGGLE, DONE = range(7)
DIRS = [(1, 0), (0, 1), (-1, 0), (0, -1)]
FULL_IMAGE_STEPS = 4


def register_custom():
    """MN7S8 and MN12S10 are not registered by minigrid (spec 2.5); register them as RIDE did."""
    for n, s in [(7, 8), (12, 10)]:
        env_id = f"MiniGrid-MultiRoom-N{n}-S{s}-v0"
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="minigrid.envs:MultiRoomEnv",
                kwargs={"minNumRooms": n, "maxNumRooms": n, "maxRoomSize": s},
            )


class Gym021RandomState:
    """gym 0.21 seeding.np_random(seed) exposing minigrid 3.x's `integers` call."""

    def __init__(self, seed):
        digest = hashlib.sha512(str(seed % 2**64).encode("utf8")).digest()[:8]
        low, high = struct.unpack("<II", digest)
        key = [0] if low == high == 0 else ([low] if high == 0 else [low, high])
        self.state = np.random.RandomState()
        self.state.seed(key)

    def integers(self, low, high):
        return int(self.state.randint(low, high))


def level_digest(env):
    u = env.unwrapped
    h = hashlib.sha256(u.grid.encode().tobytes())
    h.update(bytes([int(u.agent_pos[0]), int(u.agent_pos[1]), int(u.agent_dir)]))
    for x in range(u.grid.width):
        for y in range(u.grid.height):
            cell = u.grid.get(x, y)
            if isinstance(cell, Box):
                inner = cell.contains
                h.update(bytes(inner.encode()) if inner is not None else bytes([1, 0, 0]))
    return h.hexdigest()


def step_digest(obs, reward, terminated, truncated):
    h = hashlib.sha256(obs["image"].tobytes())
    h.update(bytes([int(obs["direction"])]))
    h.update(struct.pack("<d", float(reward)))
    h.update(bytes([int(terminated), int(truncated)]))
    return h.hexdigest()[:8]


class Planner:
    """A full-state scripted policy (BFS to the next subgoal) so episodes also end by success:
    move blocking balls, open boxes, fetch keys, unlock doors, reach goals and targets."""

    def __init__(self, env):
        self.u = env.unwrapped

    def cells(self, kind):
        g = self.u.grid
        return [(x, y) for x in range(g.width) for y in range(g.height) if isinstance(g.get(x, y), kind)]

    def passable(self, x, y):
        cell = self.u.grid.get(x, y)
        return cell is None or isinstance(cell, Goal) or (isinstance(cell, Door) and not cell.is_locked)

    def route(self, target):
        """First action of a shortest path to facing `target`, or None if unreachable."""
        u = self.u
        start = (int(u.agent_pos[0]), int(u.agent_pos[1]), int(u.agent_dir))
        first = {start: None}
        queue = deque([start])
        while queue:
            state = queue.popleft()
            x, y, d = state
            if state != start and (x + DIRS[d][0], y + DIRS[d][1]) == target:
                return first[state]
            moves = [((x, y, (d + 3) % 4), LEFT), ((x, y, (d + 1) % 4), RIGHT)]
            nx, ny = x + DIRS[d][0], y + DIRS[d][1]
            if 0 <= nx < u.grid.width and 0 <= ny < u.grid.height and self.passable(nx, ny):
                cell = u.grid.get(nx, ny)
                # A closed door is opened first, then walked through.
                closed = isinstance(cell, Door) and not cell.is_open
                moves.append(((nx, ny, d), TOGGLE if closed else FORWARD))
            for nxt, action in moves:
                if nxt not in first:
                    first[nxt] = action if state == start else first[state]
                    queue.append(nxt)
        return None

    def front(self):
        return tuple(int(v) for v in self.u.front_pos)

    def go(self, target, action):
        """`action` if facing `target`, else the next step towards it (None: unreachable)."""
        return action if self.front() == target else self.route(target)

    def drop_somewhere(self):
        fx, fy = self.front()
        near_door = any(abs(fx - x) + abs(fy - y) <= 1 for x, y in self.cells(Door))
        if self.u.grid.get(fx, fy) is None and not near_door:
            return DROP
        return random.choice([LEFT, RIGHT, FORWARD, FORWARD])

    def act(self):
        u = self.u
        carrying = u.carrying
        wander = random.choice([LEFT, RIGHT, FORWARD, FORWARD, FORWARD])
        for goal in self.cells(Goal):
            step = self.go(goal, FORWARD)
            if step is not None:
                return step
        target = getattr(u, "obj", None)
        target_pos = next((p for p in self.cells(Ball) if u.grid.get(*p) is target), None)
        if target_pos is not None and self.go(target_pos, PICKUP) is not None:
            return self.drop_somewhere() if carrying is not None else self.go(target_pos, PICKUP)
        for door in [p for p in self.cells(Door) if u.grid.get(*p).is_locked]:
            color = u.grid.get(*door).color
            if isinstance(carrying, Key) and carrying.color == color:
                step = self.go(door, TOGGLE)
                if step is not None:
                    return step
                continue
            # The door may be blocked by a ball: move it away first.
            for ball in self.cells(Ball):
                if u.grid.get(*ball) is not target and abs(ball[0] - door[0]) + abs(ball[1] - door[1]) == 1:
                    step = self.go(ball, PICKUP)
                    if step is not None:
                        return self.drop_somewhere() if carrying is not None else step
            keys = [(p, PICKUP) for p in self.cells(Key) if u.grid.get(*p).color == color]
            boxes = [
                (p, TOGGLE)
                for p in self.cells(Box)
                if isinstance(u.grid.get(*p).contains, Key) and u.grid.get(*p).contains.color == color
            ]
            for obj, action in keys + boxes:
                step = self.go(obj, action)
                if step is not None:
                    if carrying is not None and step == PICKUP:
                        return self.drop_somewhere()
                    return step
        if carrying is not None and not isinstance(carrying, Key):
            return self.drop_somewhere()
        return wander


def choose_action(env, rng, style):
    """`uniform`: any action; `planner`: the planner with 25% random actions mixed in."""
    if style == "uniform" or rng.random() < 0.25:
        # Biased towards moving and interacting so pickup/drop/toggle all happen.
        return rng.choices(range(7), weights=[2, 2, 4, 2, 2, 2, 1])[0]
    random.seed(rng.random())
    return Planner(env).act()


def run_episode(env, rng, style, order, obs):
    u = env.unwrapped
    record = {
        "level": level_digest(env),
        "agent": [int(u.agent_pos[0]), int(u.agent_pos[1]), int(u.agent_dir)],
        "image": obs["image"].tobytes().hex(),
        "direction": int(obs["direction"]),
        "style": style,
    }
    actions, digests, full = [], [], []
    while True:
        action = choose_action(env, rng, style)
        stored = UPSTREAM_TO_PAPER[action] if order == "paper" else action
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(str(stored))
        digests.append(step_digest(obs, reward, terminated, truncated))
        if len(full) < FULL_IMAGE_STEPS:
            full.append(obs["image"].tobytes().hex())
        if terminated or truncated:
            break
    record.update(
        actions="".join(actions),
        steps="".join(digests),
        full_images=full,
        final={
            "reward": float(reward),
            "reward_bits": struct.pack("<d", float(reward)).hex(),
            "terminated": bool(terminated),
            "truncated": bool(truncated),
            "length": len(actions),
            "image": obs["image"].tobytes().hex(),
        },
    )
    return record


def make_env(task):
    return gym.make(task).unwrapped


def level_record(env, task, rng_kind, seed, policy_seed):
    order = "paper" if rng_kind == "gym021" else "upstream"
    rng = random.Random(policy_seed)
    if rng_kind == "numpy":
        obs, _ = env.reset(seed=seed)
    else:
        env._np_random = Gym021RandomState(seed)
        obs, _ = env.reset()
    styles = ["planner", "uniform"] if seed % 2 == 0 else ["uniform", "planner"]
    episodes = [run_episode(env, rng, styles[0], order, obs)]
    obs, _ = env.reset()  # the next level of the same stream
    episodes.append(run_episode(env, rng, styles[1], order, obs))
    return {
        "task": task,
        "rng": rng_kind,
        "action_order": order,
        "seed": seed,
        "max_steps": env.max_steps,
        "episodes": episodes,
    }


def versions():
    return {"minigrid": minigrid.__version__, "gymnasium": gym.__version__, "numpy": np.__version__}


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="mode", required=True)
    fixtures = sub.add_parser("fixtures")
    fixtures.add_argument("out_dir")
    fixtures.add_argument("--seeds", type=int, default=10)
    live = sub.add_parser("live")
    live.add_argument("--case", action="append", required=True, help="TASK,RNG,SEED (repeatable)")
    args = parser.parse_args()
    register_custom()

    if args.mode == "live":
        envs = {}
        for case in args.case:
            task, rng_kind, seed = case.split(",")
            if rng_kind not in ("numpy", "gym021"):
                parser.error(f"unknown rng {rng_kind!r} in --case {case}")
            if task not in envs:
                envs[task] = make_env(task)
            env = envs[task]
            seed = int(seed)
            print(json.dumps(level_record(env, task, rng_kind, seed, seed % 100003)), flush=True)
        return

    import os

    os.makedirs(args.out_dir, exist_ok=True)
    for task in TASKS:
        env = make_env(task)
        for rng_kind in ["numpy", "gym021"]:
            name = f"{task.removeprefix('MiniGrid-').removesuffix('-v0')}.{rng_kind}.jsonl"
            # Small seeds, a few large ones (two entropy words, > 2^32), spread for variety.
            seeds = list(range(args.seeds - 3)) + [9999, 2**32 + 5, 2**63 + 12345]
            with open(os.path.join(args.out_dir, name), "w") as out:
                out.write(json.dumps({"header": versions(), "task": task, "rng": rng_kind}) + "\n")
                for seed in seeds:
                    out.write(json.dumps(level_record(env, task, rng_kind, seed, seed % 100003)) + "\n")
            print(f"wrote {name}", file=sys.stderr)


if __name__ == "__main__":
    main()
