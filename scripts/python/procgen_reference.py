"""Python reference for the Rust Procgen env: runs procgen's own gym3 env (ProcgenGym3Env)
and prints what it observes, so tests and people can diff it against the Rust side.

Two ways to use it:

  procgen_reference.py replay --game ninja --seed 5 --actions 7,7,5
      One env, the `headstart env replay` settings (start_level=SEED, num_levels=1, easy,
      rand_seed=0, center_agent, backgrounds, num_threads=0); prints the same JSON lines as
      `headstart env replay --task procgen:ninja --seed 5 --actions 7,7,5`.

  procgen_reference.py runs < requests.json
      stdin: a JSON list of runs, each {"game", "num", "num_levels", "start_level",
      "distribution_mode", "rand_seed", "num_threads", "center_agent", "use_backgrounds",
      "actions": [[a_env0, a_env1, ...], ...]}. stdout: one JSON line per run and step t
      (t=0 is the first observation), with per-env frame sha256, reward, first and the info
      fields.
"""

import argparse
import hashlib
import json
import sys
import warnings

import numpy as np

with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    from procgen import ProcgenGym3Env


def frame_hashes(ob):
    rgb = ob["rgb"]
    return [hashlib.sha256(np.ascontiguousarray(rgb[e]).tobytes()).hexdigest() for e in range(rgb.shape[0])]


def make_env(run):
    return ProcgenGym3Env(
        num=run["num"],
        env_name=run["game"],
        num_levels=run["num_levels"],
        start_level=run["start_level"],
        distribution_mode=run["distribution_mode"],
        rand_seed=run["rand_seed"],
        num_threads=run["num_threads"],
        center_agent=run["center_agent"],
        use_backgrounds=run["use_backgrounds"],
    )


def step_record(run_index, t, env):
    rew, ob, first = env.observe()
    info = env.get_info()
    return {
        "run": run_index,
        "t": t,
        "obs_sha256": frame_hashes(ob),
        "reward": [float(r) for r in rew],
        "first": [bool(f) for f in first],
        "prev_level_seed": [int(i["prev_level_seed"]) for i in info],
        "prev_level_complete": [bool(i["prev_level_complete"]) for i in info],
        "level_seed": [int(i["level_seed"]) for i in info],
    }


def runs(requests):
    out = sys.stdout
    for run_index, run in enumerate(requests):
        env = make_env(run)
        out.write(json.dumps(step_record(run_index, 0, env)) + "\n")
        for t, actions in enumerate(run["actions"], start=1):
            env.act(np.asarray(actions, dtype=np.int32))
            out.write(json.dumps(step_record(run_index, t, env)) + "\n")
        del env
    out.flush()


def replay(game, seed, actions):
    env = make_env(
        {
            "num": 1,
            "game": game,
            "num_levels": 1,
            "start_level": seed,
            "distribution_mode": "easy",
            "rand_seed": 0,
            "num_threads": 0,
            "center_agent": True,
            "use_backgrounds": True,
        }
    )
    _, ob, _ = env.observe()
    print(json.dumps({"t": 0, "image_sha256": frame_hashes(ob)[0]}, separators=(",", ":")))
    for t, action in enumerate(actions, start=1):
        env.act(np.asarray([action], dtype=np.int32))
        rew, ob, first = env.observe()
        line = {"t": t, "action": action, "image_sha256": frame_hashes(ob)[0], "reward": float(rew[0]), "first": bool(first[0])}
        print(json.dumps(line, separators=(",", ":")))


def main():
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True)
    rep = sub.add_parser("replay")
    rep.add_argument("--game", required=True)
    rep.add_argument("--seed", type=int, required=True)
    rep.add_argument("--actions", default="")
    sub.add_parser("runs")
    args = parser.parse_args()
    if args.command == "replay":
        actions = [int(a) for a in args.actions.split(",") if a.strip()]
        replay(args.game, args.seed, actions)
    else:
        runs(json.load(sys.stdin))


if __name__ == "__main__":
    main()
