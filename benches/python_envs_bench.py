#!/usr/bin/env python3
"""MiniGrid stepping speed seen from Python, all implementations in ONE process and run,
interleaved REPEATS times (best kept), one JSON object printed at the end:

  headstart-vector  headstart_envs.VectorEnv(task, n), stepped in Rust (1 and 16 envs)
  headstart-env     gymnasium.make("headstart/<task>-v0"), one env (1)
  minigrid          Farama minigrid 3.2.0: gymnasium.make (1), SyncVectorEnv via make_vec (16)
  envpool           EnvPool 1.2.5 make_gymnasium, num_threads=1 (1 and 16)

Uniform-random actions over 0..6 drawn before timing; vector envs auto-reset, single envs call
reset() when an episode ends; creation and the first reset are not timed. Everything steps in
the calling thread except EnvPool (its one worker thread), so pin the process to one core
(taskset) for a like-for-like comparison; CPU seconds are the process's (all threads).

Usage: python_envs_bench.py [--task O1Dlhb] [--steps 200000] [--slow-steps 20000] [--repeats 3]
(--slow-steps: for the Python minigrid runs). EnvPool is optional (reported as missing).
"""

import argparse
import json
import time

import gymnasium as gym
import numpy as np

import headstart_envs

GYM_IDS = {
    "O1Dlhb": "MiniGrid-ObstructedMaze-1Dlhb-v0",
    "O2Dlh": "MiniGrid-ObstructedMaze-2Dlh-v0",
}


def timed(step, steps_per_call, calls):
    wall, cpu = time.perf_counter(), time.process_time()
    for i in range(calls):
        step(i)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    steps = steps_per_call * calls
    return {"steps": steps, "seconds": wall, "steps_per_sec": steps / wall, "steps_per_cpu_sec": steps / cpu}


def run_vector(env, num_envs, steps, rng):
    calls = steps // num_envs
    actions = rng.integers(0, 7, size=(calls, num_envs)).astype(np.int64)
    env.reset(seed=0)
    return timed(lambda i: env.step(actions[i]), num_envs, calls)


def run_single(env, steps, rng):
    actions = [int(a) for a in rng.integers(0, 7, size=steps)]
    env.reset(seed=0)

    def step(i):
        _, _, terminated, truncated, _ = env.step(actions[i])
        if terminated or truncated:
            env.reset()

    return timed(step, 1, steps)


def cases(task, steps, slow_steps):
    gym_id = GYM_IDS.get(task, task)

    def headstart_vector(n):
        return lambda rng: run_vector(headstart_envs.VectorEnv(task, n), n, steps, rng)

    def headstart_env(rng):
        return run_single(gym.make(f"headstart/{task}-v0"), steps, rng)

    def minigrid_single(rng):
        import minigrid  # noqa: F401

        return run_single(gym.make(gym_id), slow_steps, rng)

    def minigrid_sync(rng):
        import minigrid  # noqa: F401

        env = gym.make_vec(gym_id, num_envs=16, vectorization_mode="sync")
        return run_vector(env, 16, slow_steps, rng)

    def envpool_vector(n):
        def run(rng):
            import envpool

            env = envpool.make_gymnasium(gym_id, num_envs=n, num_threads=1, seed=0)
            calls = steps // n
            actions = rng.integers(0, 7, size=(calls, n)).astype(np.int32)
            env.reset()
            return timed(lambda i: env.step(actions[i]), n, calls)

        return run

    return [
        ("headstart-vector", 1, headstart_vector(1)),
        ("headstart-vector", 16, headstart_vector(16)),
        ("headstart-env", 1, headstart_env),
        ("minigrid", 1, minigrid_single),
        ("minigrid", 16, minigrid_sync),
        ("envpool", 1, envpool_vector(1)),
        ("envpool", 16, envpool_vector(16)),
    ]


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--task", default="O1Dlhb")
    parser.add_argument("--steps", type=int, default=200_000)
    parser.add_argument("--slow-steps", type=int, default=20_000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    best, missing = {}, {}
    for _ in range(args.repeats):
        for impl, n, run in cases(args.task, args.steps, args.slow_steps):
            key = f"{impl}/{n}"
            if key in missing:
                continue
            try:
                result = run(np.random.default_rng(0))
            except ImportError as e:
                missing[key] = str(e)
                continue
            if key not in best or result["steps_per_sec"] > best[key]["steps_per_sec"]:
                best[key] = {"impl": impl, "envs": n, **result}
    ratios = {}
    for n in (1, 16):
        ours = best.get(f"headstart-vector/{n}")
        for other in ("envpool", "minigrid"):
            theirs = best.get(f"{other}/{n}")
            if ours and theirs:
                ratios[f"headstart_vs_{other}_{n}_envs"] = ours["steps_per_sec"] / theirs["steps_per_sec"]
    versions = {"gymnasium": gym.__version__, "numpy": np.__version__}
    for name in ("minigrid", "envpool"):
        try:
            versions[name] = __import__(name).__version__
        except ImportError:
            pass
    print(json.dumps({
        "task": GYM_IDS.get(args.task, args.task), "threads": 1, "repeats": args.repeats,
        "versions": versions, "runs": list(best.values()), "ratios": ratios, "missing": missing,
    }, indent=1))


if __name__ == "__main__":
    main()
