#!/usr/bin/env bash
# Training throughput against added link latency, actors on other "hosts": the Docker
# networks of scripts/lib/multihost.sh, with every actor on site-b, so each reaches the
# buffer server only through the delay proxy (`headstart delay-proxy`, D ms added each way,
# so 2 D per round trip). For each mode (sync; async with max_policy_lag) and each delay, a
# fresh deployment trains O1Dlhb (PPO only) and the learner's metrics give the frames/s
# over updates WARMUP+1 .. WARMUP+UPDATES (and their mean policy lag, the machine's load
# average at the end). Prints one JSON line per point.
#
#   benches/multihost_latency.sh                          # release binary, delays 0 20 50
#   HEADSTART_BIN=target/debug/headstart DELAYS="0 50" MODES=async benches/multihost_latency.sh
#
# Environment: HEADSTART_BIN (target/release/headstart), DELAYS ("0 20 50"), MODES
# ("sync async"), MAX_POLICY_LAG (2), ACTORS (2), ENVS (4), STEPS_PER_UPDATE (1024),
# WARMUP (2), UPDATES (6). Removes everything it made (trap).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
DELAYS=${DELAYS:-0 20 50}
MODES=${MODES:-sync async}
MAX_POLICY_LAG=${MAX_POLICY_LAG:-2}
ACTORS=${ACTORS:-2} actors_count=${ACTORS:-2} ENVS=${ENVS:-4} STEPS_PER_UPDATE=${STEPS_PER_UPDATE:-1024}
WARMUP=${WARMUP:-2} UPDATES=${UPDATES:-6}
TEST_LIMIT_S=${TEST_LIMIT_S:-1800}
export IMAGE=${IMAGE:-headstart:multihost-bench}
prefix=${MULTIHOST_PREFIX:-hsmultihostbench$$}
tmp=$(mktemp -d "/tmp/$prefix.XXXXXX")
bin=${HEADSTART_BIN:-$root/target/release/headstart}
run_config=$tmp/run.toml server_config=$tmp/server.toml

step() { echo "[multihost-bench] $*" >&2; }
fail() {
    echo "[multihost-bench] FAIL: $*" >&2
    docker logs --tail 20 "$learner" >&2 2>&1 || true
    exit 1
}
source "$root/scripts/lib/multihost.sh"
trap 'multihost_cleanup; rm -rf "$tmp"' EXIT
trap 'exit 1' INT TERM

[[ -x $bin ]] || { echo "no headstart binary at $bin (set HEADSTART_BIN)" >&2; exit 1; }
step "build image $IMAGE from $bin"
HEADSTART_BIN=$bin "$root/deploy/build-images.sh" 2>/dev/null
source "$root/scripts/lib/bounded-wait.sh"

# field NAME ROW: a number of one metrics row
field() { sed -nE "s/.*\"$1\":([0-9.eE+-]+).*/\1/p" <<<"$2" | grep .; }

for mode in $MODES; do
    cat >"$run_config" <<EOF
name = "multihost-bench"
reproduces = "benches/multihost_latency.sh"
[env]
task = "O1Dlhb"
train_levels = { start = 0, count = 10000 }
[learner]
concurrent = false
steps_per_update = $STEPS_PER_UPDATE
total_frames = 100_000_000
ppo = "minigrid"
[actors]
count = $ACTORS
envs = $ENVS
mode = "$mode"
EOF
    # The server's config as the entrypoint plans it, plus the async lag bound.
    "$bin" plan "$run_config" --role server-config >"$server_config" || fail "plan server-config"
    if [[ $mode == async ]]; then
        grep -q '^max_policy_lag = ' "$server_config" || fail "no max_policy_lag in the planned server config"
        sed -i "s/^max_policy_lag = .*/max_policy_lag = $MAX_POLICY_LAG/" "$server_config"
    fi
    for delay in $DELAYS; do
        multihost_cleanup
        multihost_networks
        start_server -v "$server_config:/etc/headstart/server.toml:ro" \
            -e HEADSTART_SERVER_CONFIG=/etc/headstart/server.toml
        wait_for 60 "buffer server healthy" server_healthy
        start_link "$delay"
        start_learner
        for ((i = 0; i < ACTORS; i++)); do start_actor "$i" "$site_b"; done
        wait_for 600 "$mode, $delay ms: $((WARMUP + UPDATES)) updates" updates_at_least $((WARMUP + UPDATES))
        rows=$(metrics_rows | grep '"weights_sha256"')
        first=$(sed -n "${WARMUP}p" <<<"$rows") last=$(sed -n "$((WARMUP + UPDATES))p" <<<"$rows")
        lag=$(sed -n "$((WARMUP + 1)),$((WARMUP + UPDATES))p" <<<"$rows" \
            | sed -nE 's/.*"policy_lag_avg":([0-9.eE+-]+).*/\1/p' \
            | awk '{ s += $1; n++ } END { if (n) printf "%.3f", s / n; else print "null" }')
        load=$(cut -d' ' -f1 /proc/loadavg)
        python3 - "$mode" "$delay" "$(field frames "$first")" "$(field frames "$last")" \
            "$(field wall_s "$first")" "$(field wall_s "$last")" "$lag" "$load" <<EOF
import json, sys
mode, delay, f0, f1, w0, w1, lag, load = sys.argv[1:]
frames, wall = int(f1) - int(f0), float(w1) - float(w0)
print(json.dumps({
    "bench": "multihost_latency", "mode": mode, "delay_ms_each_way": int(delay),
    "max_policy_lag": $MAX_POLICY_LAG if mode == "async" else None,
    "actors": $ACTORS, "envs": $ENVS, "steps_per_update": $STEPS_PER_UPDATE,
    "updates": $UPDATES, "frames": frames, "wall_s": round(wall, 3),
    "frames_per_s": round(frames / wall, 1), "s_per_update": round(wall / $UPDATES, 3),
    "policy_lag_avg": None if lag == "null" else float(lag), "load_avg_1m": float(load),
}))
EOF
    done
done
