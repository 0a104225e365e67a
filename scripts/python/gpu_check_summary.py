"""Folds the outputs of scripts/gpu-check.sh into the one JSON object it prints.

Inputs: the GPU line of `nvidia-smi --query-gpu=name,compute_cap,driver_version,memory.total
--format=csv,noheader,nounits`, the JSON lines of `headstart bench learner` (GPU, then CPU),
the serial Ninja run's metrics.jsonl and the timings the script measured. Standard library only:
it runs on a GPU host with whatever python3 is there.
"""

import argparse
import json
import statistics
import sys


def gpu_fields(line):
    parts = [p.strip() for p in line.split(",")]
    if len(parts) != 4:
        raise ValueError(f"nvidia-smi line has {len(parts)} fields, expected 4: {line!r}")
    name, cap, driver, mem = parts
    return {
        "name": name,
        "compute_cap": cap,
        "driver": driver,
        "memory_mib": int(float(mem)),
    }


def bench_json(path):
    """The last line of a bench's stdout that is a JSON object (progress goes to stderr)."""
    with open(path) as f:
        lines = [l for l in f.read().splitlines() if l.startswith("{")]
    if not lines:
        raise ValueError(f"{path}: no JSON object in the bench output")
    return json.loads(lines[-1])


def training_summary(path):
    """Per-update medians of the serial run's rows, and what the last row reached."""
    rows = []
    with open(path) as f:
        for line in f:
            row = json.loads(line)
            if "update" in row and "phase_ms" in row:
                rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no update rows")

    def median(key):
        values = [r[key] for r in rows if isinstance(r.get(key), (int, float))]
        return statistics.median(values) if values else None

    def phase_median(key):
        values = [r["phase_ms"][key] for r in rows if isinstance(r["phase_ms"].get(key), (int, float))]
        return statistics.median(values) if values else None

    last = rows[-1]
    return {
        "updates": len(rows),
        "frames": last["frames"],
        "wall_s": last["wall_s"],
        "backend": last.get("backend"),
        "fps_median": median("fps"),
        "rollout_ms_median": phase_median("rollout_wait"),
        "ppo_ms_median": phase_median("ppo"),
        "policy_loss_last": last.get("policy_loss"),
        "value_loss_last": last.get("value_loss"),
        "entropy_last": last.get("entropy"),
        "episodes_total": last.get("episodes_total"),
    }


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--gpu", required=True, help="the nvidia-smi CSV line")
    p.add_argument("--toolkit", required=True, help="system or wheels, and nvcc's version")
    p.add_argument("--compute-cap", required=True)
    p.add_argument("--build-s", type=float, help="wall time of the cuda build (absent: not built)")
    p.add_argument("--bench-gpu", required=True)
    p.add_argument("--bench-cpu", required=True)
    p.add_argument("--metrics", required=True, help="the Ninja run's metrics.jsonl")
    p.add_argument("--train-s", type=float, required=True)
    p.add_argument("--train-command", required=True)
    a = p.parse_args(argv)

    gpu_bench = bench_json(a.bench_gpu)
    cpu_bench = bench_json(a.bench_cpu)
    if not str(gpu_bench.get("device", "")).startswith("cuda"):
        raise ValueError(f"the GPU bench ran on {gpu_bench.get('device')!r}, not a CUDA device")
    gpu_impala = (gpu_bench.get("impala_fwd_bwd") or {}).get("median_ms")
    cpu_impala = (cpu_bench.get("impala_fwd_bwd") or {}).get("median_ms")
    out = {
        "check": "gpu",
        "gpu": gpu_fields(a.gpu),
        "toolkit": a.toolkit,
        "cuda_compute_cap": a.compute_cap,
        "build_release_cuda_s": a.build_s,
        "bench_learner_gpu": gpu_bench,
        "bench_learner_cpu": cpu_bench,
        "impala_fwd_bwd_256_speedup": (cpu_impala / gpu_impala) if gpu_impala and cpu_impala else None,
        "ninja_ppo_serial": dict(
            training_summary(a.metrics), command=a.train_command, process_wall_s=a.train_s
        ),
    }
    json.dump(out, sys.stdout)
    sys.stdout.write("\n")


if __name__ == "__main__":
    main()
