#!/usr/bin/env bash
# A chaos run against a calm one (issue 18, item 4): the same small sync-mode MiniGrid run
# (O1Dlhb, concurrent BC on the bundled bot dataset, 2 actors x 4 envs and an evaluator,
# UPDATES updates of 256 frames) twice, once as it is and once under
# `headstart train --chaos SEED`, which SIGKILLs a random role (actor, evaluator, learner,
# buffer server) at random moments drawn from SEED; then scripts/python/chaos_check.py
# compares them: weights_sha256 (and the other seed-determined columns) row by row, the
# final demos table, versions never going backwards, the data dir's size (sampled every
# half second) and the number of kills. Prints the check's JSON; exits 1 if one failed.
#
#   scripts/chaos.sh [SEED]      # env: UPDATES (300), PAUSE_MS (1000..4000), MIN_KILLS (20),
#                                #      TRANSPORT (grpc|shm, grpc), OUT (a temp dir),
#                                #      HEADSTART (target/release/headstart)
#
# Takes a few minutes on two loaded cores (each run a minute or two; restarts add to the
# chaos run). Not part of scripts/test.sh; tests/chaos.rs is its short version.
set -euo pipefail

seed=${1:-1}
root=$(cd "$(dirname "$0")/.." && pwd)
exe=${HEADSTART:-$root/target/release/headstart}
updates=${UPDATES:-300}
pause=${PAUSE_MS:-1000..4000}
min_kills=${MIN_KILLS:-20}
transport=${TRANSPORT:-grpc}
python=${HEADSTART_PYTHON:-$root/.venv/bin/python}
out=${OUT:-$(mktemp -d "${TMPDIR:-/tmp}/headstart-chaos.XXXXXX")}
mkdir -p "$out"
[ -x "$exe" ] || { echo "chaos.sh: no headstart binary at $exe (cargo build --release, or set HEADSTART)" >&2; exit 2; }

cat >"$out/chaos.toml" <<EOF
# scripts/chaos.sh: a small sync run with concurrent BC
name = "chaos"
reproduces = "test"
[env]
task = "O1Dlhb"
train_levels = { start = 0, count = 100 }
test_levels = { start = 1000, count = 10 }
[demos]
dataset = "$root/data/O1Dlhb_bot.safetensors"
[learner]
concurrent = true
bc_batches = 1
bc_batch_size = 32
steps_per_update = 256
total_frames = $((updates * 256))
ppo = "minigrid"
epochs = 1
minibatches = 4
[actors]
count = 2
envs = 4
eval_episodes = 1
EOF

echo "[chaos] calm run -> $out/calm" >&2
"$exe" train "$out/chaos.toml" --run-dir "$out/calm" --transport "$transport" >"$out/calm.jsonl"

echo "[chaos] chaos run (seed $seed, a kill every $pause ms) -> $out/chaos" >&2
"$exe" train "$out/chaos.toml" --run-dir "$out/chaos" --transport "$transport" \
    --chaos "$seed" --chaos-pause-ms "$pause" >"$out/chaos.jsonl" &
pid=$!
: >"$out/disk.txt"
while kill -0 "$pid" 2>/dev/null; do
    du -sb "$out/chaos/buffer-data" 2>/dev/null | cut -f1 >>"$out/disk.txt" || true
    sleep 0.5
done
wait "$pid"

"$python" "$root/scripts/python/chaos_check.py" --exe "$exe" --calm "$out/calm" \
    --chaos "$out/chaos" --events "$out/chaos.jsonl" --disk "$out/disk.txt" \
    --min-kills "$min_kills"
