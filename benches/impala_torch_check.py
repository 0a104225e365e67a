"""headstart's Procgen IMPALA network against the PyTorch re-implementation in
benches/train_torch_procgen.py, with the same weights on the same real Ninja frames, and the
initial policy of several learner seeds beside PyTorch's own init of the same layers.

    bash benches/learner_setup.sh        # .venv-bench: torch, procgen
    .venv-bench/bin/python benches/impala_torch_check.py [--seeds 6] [--frames 256]

It runs `cargo run --release -p headstart-learner --example impala_outputs` once per seed
(weights as a learner with that seed initialises them, and the actors' inference outputs),
loads each weights file into the PyTorch module, and prints one JSON object: the largest
|logit| and |value| differences (float noise when the two networks agree), and per seed the
initial policy's mean entropy (at most ln 15 = 2.708) and the spread of its logits over
frames, for headstart's init and for `torch.manual_seed(seed)` with PyTorch's.
"""

import argparse
import importlib.util
import json
import os
import struct
import subprocess
import sys
import tempfile
import warnings

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def torch_loop_module():
    spec = importlib.util.spec_from_file_location(
        "train_torch_procgen", os.path.join(ROOT, "benches", "train_torch_procgen.py"))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def ninja_frames(count):
    """`count` real frames: 16 Ninja games (200 levels, easy) under seeded random actions."""
    warnings.filterwarnings("ignore")
    from procgen import ProcgenGym3Env
    env = ProcgenGym3Env(num=16, env_name="ninja", num_levels=200, start_level=0,
                         distribution_mode="easy", rand_seed=0)
    rng = np.random.default_rng(0)
    frames = []
    while sum(len(f) for f in frames) < count:
        _, obs, _ = env.observe()
        frames.append(obs["rgb"].copy())
        env.act(rng.integers(0, 15, 16).astype(np.int32))
    return np.concatenate(frames)[:count]


def read_safetensors(path):
    with open(path, "rb") as f:
        header_len = struct.unpack("<Q", f.read(8))[0]
        header = json.loads(f.read(header_len))
        data = f.read()
    out = {}
    for name, entry in header.items():
        if name == "__metadata__":
            continue
        if entry["dtype"] != "F32":
            sys.exit(f"{path}: {name} is {entry['dtype']}, expected F32")
        start, end = entry["data_offsets"]
        out[name] = np.frombuffer(data[start:end], np.float32).reshape(entry["shape"])
    return out


def torch_name(name):
    """headstart's parameter names (trunk.seq0.res1.conv0.weight) as the module's."""
    name = name.replace("trunk.fc.", "fc.")
    for s in range(3):
        name = name.replace(f"trunk.seq{s}.", f"seqs.{s}.")
    return name


def policy_stats(logits):
    logits = torch.as_tensor(logits)
    logp = torch.log_softmax(logits, -1)
    return {
        "entropy": round(float(-(logp.exp() * logp).sum(-1).mean()), 4),
        "logit_std_over_frames": round(float(logits.std(0).mean()), 4),
    }


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=6, help="learner seeds 0..N")
    ap.add_argument("--frames", type=int, default=256)
    args = ap.parse_args()
    torch.set_num_threads(2)
    tp = torch_loop_module()
    frames = ninja_frames(args.frames)
    obs = torch.from_numpy(frames)
    worst_logit = worst_value = 0.0
    seeds = []
    with tempfile.TemporaryDirectory() as tmp:
        obs_path = os.path.join(tmp, "obs.u8")
        frames.tofile(obs_path)
        for seed in range(args.seeds):
            out = os.path.join(tmp, f"seed{seed}")
            subprocess.run(
                ["cargo", "run", "-q", "--release", "--locked", "-p", "headstart-learner",
                 "--example", "impala_outputs", "--", obs_path, str(args.frames), out,
                 str(seed)], cwd=ROOT, check=True)
            ours_logits = np.fromfile(f"{out}.logits.f32", np.float32).reshape(args.frames, -1)
            ours_values = np.fromfile(f"{out}.values.f32", np.float32)
            net = tp.Impala()
            weights = {torch_name(k): torch.from_numpy(v.copy())
                       for k, v in read_safetensors(f"{out}.weights.safetensors").items()}
            net.load_state_dict(weights)  # strict: every name must match
            with torch.no_grad():
                logits, values = net(obs)
            worst_logit = max(worst_logit, float(np.abs(ours_logits - logits.numpy()).max()))
            worst_value = max(worst_value, float(np.abs(ours_values - values.numpy()).max()))
            torch.manual_seed(seed)
            with torch.no_grad():
                torch_init_logits, _ = tp.Impala()(obs)
            seeds.append({"seed": seed, "headstart_init": policy_stats(ours_logits),
                          "torch_init": policy_stats(torch_init_logits)})
    print(json.dumps({"check": "impala_vs_torch", "frames": args.frames,
                      "max_abs_logit_diff": worst_logit, "max_abs_value_diff": worst_value,
                      "seeds": seeds}))


if __name__ == "__main__":
    main()
