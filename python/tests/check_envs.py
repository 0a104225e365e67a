#!/usr/bin/env python3
"""headstart_envs against the real minigrid 3.2.0, side by side (run by tests/python_envs.rs):

  check_env   gymnasium's env checker passes on every registered task, warnings as errors;
  single      gymnasium.make("headstart/<task>-v0") gives minigrid's obs (image bytes,
              direction, mission), reward (value and type), terminated, truncated and info at
              every step of two episodes per seed (reset(seed), then reset() onto the next
              level of the stream), uniform-random actions; rng numpy with upstream actions,
              rng gym021 with the paper's action order;
  vector      VectorEnv equals SyncVectorEnv over minigrid envs and SyncVectorEnv over
              headstart single envs (NEXT_STEP auto-reset), both RNG paths;
  errors      bad task, action dtype, shape and range are refused with named errors.

Usage: check_envs.py [--seed N] (random seeds are drawn from N; printed when not given)
"""

import argparse
import json
import random
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import minigrid  # noqa: F401  (registers the MiniGrid envs)
import numpy as np
from gymnasium.utils.env_checker import check_env
from gymnasium.vector import SyncVectorEnv

import headstart_envs
from headstart_envs._native import tasks

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts" / "python"))
from minigrid_conformance import PAPER_TO_UPSTREAM, Gym021RandomState, register_custom  # noqa: E402

SEEDS_PER_TASK = 3
VECTOR_ENVS = 3
VECTOR_STEPS = 120
VECTOR_MAX_STEPS = 30  # short episodes, so every env auto-resets several times
# Single-env episodes stop here (the small tasks still truncate by their own max_steps; the
# vector comparison truncates every task).
EPISODE_STEPS = 250


def task_ids():
    return [(name, gym_id, f"headstart/{name}-v0") for name, gym_id, _ in tasks()]


def reference_env(gym_id, rng, seed):
    """The minigrid env, reset onto `seed` through the given RNG path."""
    env = gym.make(gym_id)
    if rng == "numpy":
        obs, info = env.reset(seed=seed)
    else:
        env.unwrapped._np_random = Gym021RandomState(seed)
        obs, info = env.reset()
    return env, obs, info


def assert_same_obs(ours, theirs, where):
    assert set(ours) == set(theirs), (where, set(ours), set(theirs))
    a, b = ours["image"], theirs["image"]
    assert a.dtype == b.dtype and a.shape == b.shape and a.flags.writeable, (where, a.dtype, a.shape)
    assert np.array_equal(a, b), f"{where}: images differ"
    # minigrid's direction is an int or a numpy int64 depending on how the level placed the
    # agent; ours is always an int
    assert type(ours["direction"]) is int, (where, type(ours["direction"]))
    assert ours["direction"] == theirs["direction"], (where, ours["direction"], theirs["direction"])
    assert ours["mission"] == theirs["mission"], (where, ours["mission"], theirs["mission"])


def assert_same_step(ours, theirs, where):
    assert_same_obs(ours[0], theirs[0], where)
    for k, name in [(1, "reward"), (2, "terminated"), (3, "truncated"), (4, "info")]:
        assert type(ours[k]) is type(theirs[k]), (where, name, ours[k], theirs[k])
        assert ours[k] == theirs[k], (where, name, ours[k], theirs[k])


def check_envs():
    for _, _, env_id in task_ids():
        env = gym.make(env_id)
        with warnings.catch_warnings():
            warnings.simplefilter("error")
            check_env(env.unwrapped)
        env.close()
    # the module-prefixed id imports the package itself
    gym.make("headstart_envs:headstart/O1Dlhb-v0").close()
    return len(task_ids())


def single(rng_seed):
    rng = random.Random(rng_seed)
    steps = 0
    for name, gym_id, env_id in task_ids():
        for k in range(SEEDS_PER_TASK):
            seed = rng.randrange(10_000) if k == 0 else rng.randrange(2**32 if k == 1 else 2**64)
            for rng_kind, order in [("numpy", "upstream"), ("gym021", "paper")]:
                where = f"{name} rng={rng_kind} seed={seed}"
                theirs_env, theirs_obs, theirs_info = reference_env(gym_id, rng_kind, seed)
                ours_env = gym.make(env_id, rng=rng_kind, action_order=order)
                ours_obs, ours_info = ours_env.reset(seed=seed)
                assert_same_obs(ours_obs, theirs_obs, f"{where} reset")
                assert ours_info == theirs_info == {}, (where, ours_info, theirs_info)
                for episode in range(2):
                    if episode == 1:  # the next level of the same stream
                        assert_same_obs(ours_env.reset()[0], theirs_env.reset()[0], f"{where} reset 2")
                    for t in range(EPISODE_STEPS):
                        action = rng.randrange(7)
                        upstream = PAPER_TO_UPSTREAM[action] if order == "paper" else action
                        ours = ours_env.step(action)
                        theirs = theirs_env.step(upstream)
                        assert_same_step(ours, theirs, f"{where} episode {episode} step {t}")
                        steps += 1
                        if ours[2] or ours[3]:
                            break
                ours_env.close()
                theirs_env.close()
    return steps


def vector(rng_seed):
    rng = np.random.default_rng(rng_seed)
    compared = 0
    for name, gym_id, env_id in task_ids():
        for rng_kind in ["numpy", "gym021"]:
            seed = int(rng.integers(2**32))
            where = f"{name} rng={rng_kind} seed={seed}"
            n = VECTOR_ENVS

            def minigrid_env(i):
                env = gym.make(gym_id)
                env.unwrapped.max_steps = VECTOR_MAX_STEPS
                if rng_kind == "gym021":
                    env.unwrapped._np_random = Gym021RandomState(seed + i)
                return env

            reference = SyncVectorEnv([lambda i=i: minigrid_env(i) for i in range(n)])
            singles = SyncVectorEnv([
                lambda: gym.make(env_id, rng=rng_kind, max_steps=VECTOR_MAX_STEPS) for _ in range(n)
            ])
            batched = headstart_envs.VectorEnv(gym_id, n, seed=seed, rng=rng_kind, max_steps=VECTOR_MAX_STEPS)
            assert batched.observation_space == singles.observation_space, where
            assert batched.action_space == reference.action_space, where
            # numpy: reset(seed=s) seeds env i with s+i; gym021: the RNGs were installed above
            expected = reference.reset(seed=seed if rng_kind == "numpy" else None)
            for got in [singles.reset(seed=seed), batched.reset()]:
                assert gym.utils.env_checker.data_equivalence(got, expected, exact=True), f"{where} reset"
            autoresets = 0
            for t in range(VECTOR_STEPS):
                actions = rng.integers(0, 7, size=n)
                expected = reference.step(actions)
                for label, env in [("singles", singles), ("VectorEnv", batched)]:
                    got = env.step(actions)
                    assert gym.utils.env_checker.data_equivalence(got, expected, exact=True), (
                        f"{where} {label} step {t}: {got} != {expected}"
                    )
                    assert got[0] in batched.observation_space, f"{where} {label} step {t}"
                autoresets += int(np.count_nonzero(expected[2] | expected[3]))
                compared += n
            assert autoresets > 0, f"{where}: no episode ended, auto-reset untested"
            for env in [reference, singles, batched]:
                env.close()
    # gymnasium.make_vec finds the vector entry point
    env = gym.make_vec("headstart/DoorKey-5x5-v0", num_envs=2)
    assert isinstance(env, headstart_envs.VectorEnv), type(env)
    env.close()
    return compared


def expect_error(kind, text, fn):
    try:
        fn()
    except kind as e:
        assert text in str(e), (kind, text, str(e))
        return
    raise AssertionError(f"expected {kind.__name__} containing {text!r}")


def errors():
    expect_error(ValueError, "unknown task id", lambda: headstart_envs.VectorEnv("Nope", 2))
    expect_error(ValueError, "rng", lambda: headstart_envs.VectorEnv("O1Dlhb", 2, rng="mt"))
    env = headstart_envs.VectorEnv("O1Dlhb", 2, seed=0)
    env.reset()
    expect_error(TypeError, "integer dtype", lambda: env.step(np.array([0.0, 1.0])))
    expect_error(ValueError, "shape (2,)", lambda: env.step(np.array([0, 1, 2])))
    expect_error(ValueError, "action 7 for env 1", lambda: env.step(np.array([0, 7])))
    expect_error(ValueError, "action -1 for env 0", lambda: env.step([-1, 0]))
    env.step(np.array([1, 2], dtype=np.uint8))  # any integer dtype, list or array
    env.step([1, 2])
    single_env = gym.make("headstart/O1Dlhb-v0").unwrapped
    single_env.reset(seed=1)
    expect_error(TypeError, "must be an integer", lambda: single_env.step(1.5))
    expect_error(ValueError, "out of range", lambda: single_env.step(9))
    return 8


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seed", type=int)
    args = parser.parse_args()
    seed = args.seed if args.seed is not None else random.SystemRandom().randrange(2**32)
    print(f"check_envs.py --seed {seed}", file=sys.stderr, flush=True)
    register_custom()
    report = {"seed": seed, "check_env": check_envs(), "errors": errors()}
    report["single_steps"] = single(seed)
    report["vector_env_steps"] = vector(seed)
    print(json.dumps(report))


if __name__ == "__main__":
    main()
