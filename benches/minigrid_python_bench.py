#!/usr/bin/env python3
"""MiniGrid baselines for benches/minigrid_bench.sh, one JSON line per run, uniform-random
actions over 0..6 with the resets that finished episodes need (creation not timed).

  python-minigrid  Farama minigrid 3.2.0, one gymnasium env, reset(seed=level) per episode
  envpool          EnvPool 1.2.5 (16 envs, 1 thread, auto-reset); MultiRoom sizes via kwargs

Usage: minigrid_python_bench.py {python-minigrid|envpool} TASK STEPS
"""

import json
import sys
import time

import numpy as np

# Paper alias -> (gym id, EnvPool id, EnvPool kwargs)
TASKS = {
    "O1Dlhb": ("MiniGrid-ObstructedMaze-1Dlhb-v0", "MiniGrid-ObstructedMaze-1Dlhb-v0", {}),
    "O2Dlh": ("MiniGrid-ObstructedMaze-2Dlh-v0", "MiniGrid-ObstructedMaze-2Dlh-v0", {}),
    "MN7S8": (
        "MiniGrid-MultiRoom-N7-S8-v0",
        "MiniGrid-MultiRoom-N6-v0",
        dict(min_num_rooms=7, max_num_rooms=7, max_room_size=8, max_episode_steps=140),
    ),
    "MN12S10": (
        "MiniGrid-MultiRoom-N12-S10-v0",
        "MiniGrid-MultiRoom-N6-v0",
        dict(min_num_rooms=12, max_num_rooms=12, max_room_size=10, max_episode_steps=240),
    ),
}
NUM_LEVELS = 10_000


def python_minigrid(task, steps):
    import gymnasium as gym
    import minigrid  # noqa: F401  (registers the MiniGrid envs)

    for n, s in [(7, 8), (12, 10)]:
        env_id = f"MiniGrid-MultiRoom-N{n}-S{s}-v0"
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="minigrid.envs:MultiRoomEnv",
                kwargs={"minNumRooms": n, "maxNumRooms": n, "maxRoomSize": s},
            )
    env = gym.make(TASKS[task][0])
    rng = np.random.default_rng(0)
    levels = rng.integers(0, NUM_LEVELS, size=steps + 1)
    actions = rng.integers(0, 7, size=steps)
    resets = 0
    start = time.perf_counter()
    env.reset(seed=int(levels[0]))
    for i in range(steps):
        _, _, terminated, truncated, _ = env.step(int(actions[i]))
        if terminated or truncated:
            resets += 1
            env.reset(seed=int(levels[resets]))
    return 1, steps, resets, time.perf_counter() - start


def envpool_minigrid(task, steps):
    import envpool

    num_envs = 16
    _, envpool_id, kwargs = TASKS[task]
    env = envpool.make_gymnasium(envpool_id, num_envs=num_envs, num_threads=1, seed=0, **kwargs)
    rng = np.random.default_rng(0)
    batches = steps // num_envs
    actions = rng.integers(0, 7, size=(batches, num_envs)).astype(np.int32)
    env.reset()
    resets = 0
    start = time.perf_counter()
    for i in range(batches):
        _, _, terminated, truncated, _ = env.step(actions[i])
        resets += int(np.count_nonzero(terminated | truncated))
    return num_envs, batches * num_envs, resets, time.perf_counter() - start


def main():
    impl, task, steps = sys.argv[1], sys.argv[2], int(sys.argv[3])
    run = {"python-minigrid": python_minigrid, "envpool": envpool_minigrid}[impl]
    envs, done_steps, resets, seconds = run(task, steps)
    print(json.dumps({
        "impl": impl,
        "task": TASKS[task][0],
        "envs": envs,
        "threads": 1,
        "steps": done_steps,
        "episodes": resets,
        "seconds": seconds,
        "steps_per_sec": done_steps / seconds,
        "resets_per_sec": resets / seconds,
    }))


if __name__ == "__main__":
    main()
