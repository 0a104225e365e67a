#!/bin/bash
# Entrypoint of the headstart image: `headstart-entrypoint ROLE [extra headstart args]`.
# ROLE: buffer-server | learner | actor | evaluator | probe | any other headstart subcommand.
#
# Settings come from one TOML (a run config in the format of configs/*.toml, mounted at
# $HEADSTART_CONFIG, default /etc/headstart/headstart.toml); an environment variable
# HEADSTART_<NAME> overrides the key it names (table below).
set -euo pipefail

CONFIG=${HEADSTART_CONFIG:-/etc/headstart/headstart.toml}
BIN=${HEADSTART_REAL_BIN:-/usr/local/lib/headstart/headstart}

# toml SECTION KEY: the scalar `KEY = value` of `[SECTION]` (quotes and comments stripped);
# an inline table `{ start = A, count = N }` prints "A..A+N".
toml() {
    [[ -f $CONFIG ]] || return 0
    awk -v sec="$1" -v key="$2" '
        /^[ \t]*\[/ { gsub(/[][ \t]/, ""); cur=$0; next }
        cur == sec {
            line=$0; sub(/^[ \t]+/, "", line)
            if (index(line, key) != 1) next
            rest=substr(line, length(key) + 1)
            if (rest !~ /^[ \t]*=/) next
            sub(/^[ \t]*=[ \t]*/, "", rest)
            if (rest ~ /^\{/) {
                s=rest; c=rest
                sub(/.*start[ \t]*=[ \t]*/, "", s); sub(/[^0-9_].*/, "", s); gsub(/_/, "", s)
                sub(/.*count[ \t]*=[ \t]*/, "", c); sub(/[^0-9_].*/, "", c); gsub(/_/, "", c)
                print s ".." s + c; exit
            }
            if (rest ~ /^"/) { sub(/^"/, "", rest); sub(/".*/, "", rest) }
            else { sub(/[ \t]*#.*/, "", rest); gsub(/_/, "", rest); sub(/[ \t]+$/, "", rest) }
            print rest; exit
        }' "$CONFIG"
}

# setting NAME SECTION KEY DEFAULT: $HEADSTART_NAME, else the TOML key, else DEFAULT.
setting() {
    local var="HEADSTART_$1" value
    value=${!var:-}
    [[ -n $value ]] || value=$(toml "$2" "$3")
    echo "${value:-$4}"
}

SERVER=${HEADSTART_SERVER:-grpc://buffer-server:50051}
TASK=$(setting TASK env task O1Dlhb)
RNG=$(setting RNG env rng numpy)
ACTION_ORDER=$(setting ACTION_ORDER env action_order upstream)
TRAIN_LEVELS=$(setting TRAIN_LEVELS env train_levels 0..10000)
TEST_LEVELS=$(setting TEST_LEVELS env test_levels 1000000..1000100)
SEED=$(setting SEED actors seed 0)
ENVS=$(setting ENVS actors envs 1)
MODE=$(setting MODE actors mode sync)
ACTORS=$(setting ACTORS actors count 1)
STEPS_PER_UPDATE=$(setting STEPS_PER_UPDATE learner steps_per_update 2048)
MAX_FRAMES=$(setting MAX_FRAMES learner total_frames 10000000)
PRETRAIN_STEPS=$(setting PRETRAIN_STEPS learner pretrain_steps 0)
BC_BATCHES=$(setting BC_BATCHES learner bc_batches 5)
BC_BATCH_SIZE=$(setting BC_BATCH_SIZE learner bc_batch_size 256)
ROLLOUT_TIMEOUT_MS=${HEADSTART_ROLLOUT_TIMEOUT_MS:-30000}
# Steps per env in one rollout chunk: the learner's frames per update shared by the
# expected actors (HEADSTART_ACTORS = the --scale count) and their envs.
STEPS=${HEADSTART_STEPS:-$((STEPS_PER_UPDATE / (ACTORS * ENVS)))}
(( STEPS > 0 )) || STEPS=1

# Claim the lowest free actor id: an exclusive flock on $IDS/<id>.lock, held by the actor
# process itself (fd 9 survives `exec`), so it is released when the actor dies, whether it
# exits, crashes or its container is killed. Containers of one host share $IDS (a volume).
# HEADSTART_ACTOR_ID, when numeric (e.g. Swarm's {{.Task.Slot}}), wins.
claim_actor_id() {
    local want=${HEADSTART_ACTOR_ID:-} ids=${HEADSTART_ID_DIR:-/run/headstart/ids} id
    if [[ $want =~ ^[0-9]+$ ]]; then
        echo "$want"
        return
    fi
    mkdir -p "$ids"
    for ((id = 0; id < ${HEADSTART_MAX_ACTORS:-4096}; id++)); do
        exec 9>"$ids/$id.lock"
        if flock -n 9; then
            CLAIMED=$id
            return
        fi
        exec 9>&-
    done
    echo "no free actor id under $ids" >&2
    exit 1
}

role=${1:-help}
shift || true
# The pid of the role's process (this shell's pid survives `exec`), for tools that must
# signal exactly that process, e.g. scripts/compose-test.sh simulating a crash.
echo $$ > "/run/headstart/$role.pid" 2>/dev/null || true
case $role in
buffer-server)
    args=(--listen "${HEADSTART_LISTEN:-0.0.0.0:50051}" --data-dir "${HEADSTART_DATA_DIR:-/data}")
    [[ -n ${HEADSTART_SHM:-} ]] && args+=(--shm "$HEADSTART_SHM")
    [[ -n ${HEADSTART_SERVER_CONFIG:-} ]] && args+=(--config "$HEADSTART_SERVER_CONFIG")
    [[ -n ${HEADSTART_METRICS:-} ]] && args+=(--metrics "$HEADSTART_METRICS")
    exec "$BIN" buffer-server "${args[@]}" "$@"
    ;;
learner)
    exec "$BIN" learner --server "$SERVER" --task "$TASK" --steps-per-update "$STEPS_PER_UPDATE" \
        --max-frames "$MAX_FRAMES" --seed "$SEED" --pretrain-steps "$PRETRAIN_STEPS" \
        --bc-batches "$BC_BATCHES" --bc-batch-size "$BC_BATCH_SIZE" \
        --rollout-timeout-ms "$ROLLOUT_TIMEOUT_MS" \
        --run-dir "${HEADSTART_RUN_DIR:-/runs/${HEADSTART_RUN_NAME:-compose}}" "$@"
    ;;
actor | evaluator)
    CLAIMED=
    if [[ ${HEADSTART_ACTOR_ID:-} =~ ^[0-9]+$ ]]; then CLAIMED=$HEADSTART_ACTOR_ID; else claim_actor_id; fi
    id=$CLAIMED
    extra=()
    if [[ $role == evaluator ]]; then
        # Evaluators take ids (and so slots) after every actor's: the two never collide.
        id=$((${HEADSTART_MAX_ACTORS:-4096} + CLAIMED))
        extra=(--evaluator --test-levels "$TEST_LEVELS")
    fi
    first_slot=$((id * ENVS))
    # The shm overlay sets HEADSTART_SHM: rollout actors then send episodes and chunks over
    # the buffer server's shared-memory uplink (heartbeats acknowledge them; weights and
    # control stay on gRPC). An evaluator sends no bulk data.
    [[ $role == actor && -n ${HEADSTART_SHM:-} ]] && extra+=(--shm "$HEADSTART_SHM")
    echo "{\"event\":\"actor_id\",\"role\":\"$role\",\"actor_id\":$id,\"first_slot\":$first_slot,\"host\":\"$HOSTNAME\"}"
    exec "$BIN" actor --server "$SERVER" --task "$TASK" --envs "$ENVS" --actor-id "$id" \
        --first-slot "$first_slot" --seed "$SEED" --steps "$STEPS" --mode "$MODE" \
        --train-levels "$TRAIN_LEVELS" --rng "$RNG" --action-order "$ACTION_ORDER" \
        "${extra[@]}" "$@"
    ;;
probe)
    # Healthcheck: exit 0 when the buffer server answers.
    if "$BIN" status --help >/dev/null 2>&1; then
        exec "$BIN" status --server "${HEADSTART_PROBE_SERVER:-grpc://127.0.0.1:50051}" --json "$@"
    fi
    exec "$BIN" demos stats --server "${HEADSTART_PROBE_SERVER:-grpc://127.0.0.1:50051}" --json "$@"
    ;;
*)
    exec "$BIN" "$role" "$@"
    ;;
esac
