"""Loads a headstart dataset with safetensors.numpy.load_file and prints what it holds as JSON.

Used by proto/tests/dataset_python.rs to show Python reads our files; also handy by hand:
    .venv/bin/python scripts/python/datasets_check_load.py data/O1Dlhb_bot.safetensors
"""

import json
import sys

import numpy as np
from safetensors import safe_open
from safetensors.numpy import load_file


def main(path: str) -> None:
    columns = load_file(path)
    with safe_open(path, framework="np") as handle:
        metadata = handle.metadata()
    lengths = columns["episode_lengths"]
    starts = np.concatenate([[0], np.cumsum(lengths.astype(np.int64))])
    first_len = int(lengths[0]) if len(lengths) else 0
    print(json.dumps({
        "metadata": metadata,
        "dtypes": {name: str(array.dtype) for name, array in columns.items()},
        "shapes": {name: list(array.shape) for name, array in columns.items()},
        "steps": int(lengths.sum()),
        "level_seeds": [int(s) for s in columns["level_seeds"]],
        "returns": [float(r) for r in columns["returns"]],
        "actions": [int(a) for a in columns["actions"]],
        "obs_sum": int(columns["obs"].astype(np.int64).sum()),
        "first_episode_obs0_flat": [int(v) for v in columns["obs"][0].reshape(-1)] if first_len else [],
        "reward_sums_match": bool(all(
            abs(float(columns["rewards"][starts[i]:starts[i + 1]].sum()) - float(columns["returns"][i])) < 1e-5
            for i in range(len(lengths)))),
    }))


if __name__ == "__main__":
    main(sys.argv[1])
