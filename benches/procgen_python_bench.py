"""Procgen stepping speed from Python, for side-by-side numbers with
`headstart env bench --task procgen:<game>` (run by benches/procgen_bench.sh).

  --impl gym3     procgen's own ProcgenGym3Env (needs procgen-mirror: the project .venv)
  --impl envpool  EnvPool's Procgen (needs envpool 1.2.5: .venv-bench)

Same settings as the Rust bench: easy, centred agent, backgrounds, levels 0..num_levels,
one thread stepping every env, uniform-random actions; env creation is not timed.
Prints one JSON line.
"""

import argparse
import json
import time
import warnings

import numpy as np


def bench_gym3(game, envs, vector_steps, num_levels, rng):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        from procgen import ProcgenGym3Env
    env = ProcgenGym3Env(
        num=envs, env_name=game, num_levels=num_levels, start_level=0, distribution_mode="easy",
        rand_seed=0, num_threads=0, center_agent=True, use_backgrounds=True,
    )
    env.observe()
    actions = rng.integers(0, 15, size=(vector_steps, envs), dtype=np.int32)
    episodes = 0
    start, cpu_start = time.perf_counter(), time.thread_time()
    for t in range(vector_steps):
        env.act(actions[t])
        _, _, first = env.observe()
        episodes += int(first.sum())
    # num_threads=0: libenv steps inline, so this thread's CPU time is all the work.
    return time.perf_counter() - start, time.thread_time() - cpu_start, episodes


def bench_envpool(game, envs, vector_steps, num_levels, rng):
    import envpool

    # num_threads=1 / batch = envs: one worker thread steps every env, as in the Rust bench.
    env = envpool.make_gymnasium(
        f"{game.capitalize()}Easy-v0", num_envs=envs, batch_size=envs, num_threads=1,
        thread_affinity_offset=-1, num_levels=num_levels, start_level=0, seed=0,
    )
    env.reset()
    actions = rng.integers(0, 15, size=(vector_steps, envs), dtype=np.int32)
    episodes = 0
    start, cpu_start = time.perf_counter(), time.process_time()
    for t in range(vector_steps):
        _, _, terminated, truncated, _ = env.step(actions[t])
        episodes += int(np.logical_or(terminated, truncated).sum())
    # EnvPool steps in its own worker thread: count the whole process's CPU time.
    return time.perf_counter() - start, time.process_time() - cpu_start, episodes


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--impl", choices=["gym3", "envpool"], required=True)
    parser.add_argument("--game", default="ninja")
    parser.add_argument("--envs", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100_000, help="env steps in total")
    parser.add_argument("--num-levels", type=int, default=200)
    args = parser.parse_args()
    vector_steps = -(-args.steps // args.envs)
    run = bench_gym3 if args.impl == "gym3" else bench_envpool
    seconds, cpu_seconds, episodes = run(args.game, args.envs, vector_steps, args.num_levels, np.random.default_rng(0))
    steps = vector_steps * args.envs
    print(json.dumps({
        "task": f"procgen:{args.game}", "impl": args.impl, "envs": args.envs, "threads": 1,
        "steps": steps, "episodes": episodes, "seconds": seconds, "steps_per_sec": steps / seconds,
        "cpu_seconds": cpu_seconds, "steps_per_cpu_sec": steps / cpu_seconds,
    }))


if __name__ == "__main__":
    main()
