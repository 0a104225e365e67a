"""The checks of `scripts/chaos.sh`: a chaos run (`headstart train --chaos SEED`) against a
calm run of the same config and seed. Prints one JSON object; exits 1 when a check fails.

- the per-update columns that are a function of the seed (`weights_sha256`, `policy_version`,
  `published`, `frames`, `demo_rows`, `episodes_total`, `return_mean100`, `bc_loss`) are
  equal row by row; the first differing update is named, with the kill before it;
- versions never go backwards: `published` grows by one per row, and every version the
  chaos run's learner served again (`resumed`, `republished`) is one it had reached;
- the demos table at the end is the calm run's, episode for episode (each data dir served
  by a buffer server, its ExportDemos stream hashed): nothing acknowledged was lost or
  added twice;
- the buffer server's data dir stayed below `--max-disk-mb` (its size was sampled during
  the run; restarts and periodic snapshots compact the log);
- at least `--min-kills` kills landed.
"""

import argparse
import hashlib
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(HERE, "..", "..", "clients", "python"))

COLUMNS = [
    "weights_sha256",
    "policy_version",
    "published",
    "frames",
    "demo_rows",
    "episodes_total",
    "return_mean100",
    "bc_loss",
]


def rows(run_dir):
    with open(os.path.join(run_dir, "metrics.jsonl")) as f:
        parsed = [json.loads(line) for line in f if line.strip()]
    return [r for r in parsed if r.get("event") == "update"]


def events(path):
    out = []
    with open(path) as f:
        for line in f:
            line = line.strip()
            if line.startswith("{"):
                try:
                    out.append(json.loads(line))
                except json.JSONDecodeError:
                    pass
    return out


def table_digest(exe, run_dir):
    """Serves `run_dir/buffer-data` and hashes its ExportDemos stream (episodes, rows)."""
    import headstart_client as hc

    server = subprocess.Popen(
        [
            exe,
            "buffer-server",
            "--listen",
            "127.0.0.1:0",
            "--data-dir",
            os.path.join(run_dir, "buffer-data"),
            "--config",
            os.path.join(run_dir, "buffer-server.toml"),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        text=True,
    )
    try:
        address = None
        for line in server.stdout:
            if '"ready"' in line:
                address = json.loads(line)["grpc"]
                break
        if address is None:
            raise RuntimeError(f"the buffer server on {run_dir} never became ready")
        stub = hc.connect(address)
        digest = hashlib.sha256()
        episodes = rows_total = 0
        for episode in stub.ExportDemos(hc.pb.ExportDemosRequest()):
            digest.update(episode.SerializeToString(deterministic=True))
            episodes += 1
            rows_total += len(episode.actions)
        return {"sha256": digest.hexdigest(), "episodes": episodes, "rows": rows_total}
    finally:
        server.terminate()
        server.wait(timeout=60)


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--exe", required=True)
    parser.add_argument("--calm", required=True, help="the calm run's run dir")
    parser.add_argument("--chaos", required=True, help="the chaos run's run dir")
    parser.add_argument("--events", required=True, help="the chaos run's stdout lines")
    parser.add_argument("--disk", required=True, help="sampled data dir sizes (bytes per line)")
    parser.add_argument("--min-kills", type=int, default=20)
    parser.add_argument("--max-disk-mb", type=float, default=64.0)
    args = parser.parse_args()

    calm, chaos = rows(args.calm), rows(args.chaos)
    lines = events(args.events)
    kills = [e for e in lines if e.get("event") == "chaos_kill"]
    by_role = {}
    for kill in kills:
        role = "actor" if kill["role"].startswith("actor-") else kill["role"]
        by_role[role] = by_role.get(role, 0) + 1
    failures = []

    first_divergent = None
    for calm_row, chaos_row in zip(calm, chaos):
        differing = [c for c in COLUMNS if calm_row.get(c) != chaos_row.get(c)]
        if differing:
            update = chaos_row["update"]
            before = [k for k in kills if k["after_update"] < update]
            first_divergent = {
                "update": update,
                "columns": differing,
                "last_kill_before": before[-1] if before else None,
            }
            failures.append(f"update {update} differs in {differing}")
            break
    if len(calm) != len(chaos):
        failures.append(f"{len(calm)} calm rows, {len(chaos)} chaos rows")

    published = [r["published"] for r in chaos]
    backwards = [
        (a, b) for a, b in zip(published, published[1:]) if b != a + 1
    ]
    if backwards:
        failures.append(f"published versions do not grow by one: {backwards[:5]}")
    reached = 0
    served_again = []
    for e in lines:
        if e.get("event") == "update":
            reached = max(reached, e["row"]["published"])
        if e.get("event") in ("resumed", "republished") and e.get("role") == "learner":
            served_again.append(e["version"])
            if e["version"] < reached:
                failures.append(
                    f"the learner served version {e['version']} after {reached}"
                )

    disk = []
    with open(args.disk) as f:
        disk = [int(line.split()[0]) for line in f if line.strip()]
    max_disk = max(disk) if disk else 0
    if max_disk > args.max_disk_mb * 2**20:
        failures.append(f"the data dir reached {max_disk} bytes")
    if len(kills) < args.min_kills:
        failures.append(f"{len(kills)} kills, fewer than {args.min_kills}")

    tables = {
        "calm": table_digest(args.exe, args.calm),
        "chaos": table_digest(args.exe, args.chaos),
    }
    if tables["calm"] != tables["chaos"]:
        failures.append(f"the demos tables differ: {tables}")

    identical = first_divergent is None and len(calm) == len(chaos)
    report = {
        "updates": len(chaos),
        "calm_updates": len(calm),
        "kills": len(kills),
        "kills_by_role": by_role,
        "restarts": sum(1 for e in lines if e.get("event") == "restarted"),
        "weights_identical": identical,
        "final_weights_sha256": chaos[-1]["weights_sha256"] if chaos else None,
        "first_divergent": first_divergent,
        "versions_served_again": len(served_again),
        "demos_table": tables,
        "data_dir_max_bytes": max_disk,
        "data_dir_samples": len(disk),
        "ok": not failures,
        "failures": failures,
    }
    print(json.dumps(report))
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(main())
