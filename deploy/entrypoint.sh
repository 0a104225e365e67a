#!/bin/bash
# Entrypoint of the headstart image: `headstart-entrypoint ROLE [extra headstart args]`.
# ROLE: buffer-server | learner | actor | evaluator | probe | any other headstart subcommand.
#
# Settings come from one run config (the format of configs/*.toml, mounted at
# $HEADSTART_CONFIG, default /etc/headstart/headstart.toml) plus overrides from the
# environment (HEADSTART_<NAME>, table below, and any `section.key=value` items in
# HEADSTART_OVERRIDES). Each role's config file or command line is planned from them by
# `headstart plan`, the same planner `headstart train` starts its roles with, so every key
# reaches its role here as it does there, and a key no role can take is refused.
#
# TLS (deploy/README.md): HEADSTART_TLS_CERT + HEADSTART_TLS_KEY (+ HEADSTART_TLS_CLIENT_CA
# for mutual TLS) become the buffer server's --tls-* flags; HEADSTART_TLS_CA,
# HEADSTART_TLS_DOMAIN, HEADSTART_TLS_CLIENT_CERT and HEADSTART_TLS_CLIENT_KEY reach every
# client role's line through `headstart plan`, which reads them.
set -euo pipefail

CONFIG=${HEADSTART_CONFIG:-/etc/headstart/headstart.toml}
BIN=${HEADSTART_REAL_BIN:-/usr/local/lib/headstart/headstart}
SERVER=${HEADSTART_SERVER:-grpc://buffer-server:50051}

# The overrides, as `headstart train` takes them; a range `A..B` becomes a level table.
overrides=()
override() { # override NAME KEY: HEADSTART_NAME, when set, overrides KEY
    local var="HEADSTART_$1" value
    value=${!var:-}
    [[ -n $value ]] || return 0
    if [[ $value =~ ^([0-9]+)\.\.([0-9]+)$ ]]; then
        value="{ start = ${BASH_REMATCH[1]}, count = $((BASH_REMATCH[2] - BASH_REMATCH[1])) }"
    fi
    overrides+=("$2=$value")
}
override TASK env.task
override RNG env.rng
override ACTION_ORDER env.action_order
override TRAIN_LEVELS env.train_levels
override TEST_LEVELS env.test_levels
override SEED actors.seed
override SEED learner.seed
override ENVS actors.envs
override MODE actors.mode
override ACTORS actors.count
override STEPS_PER_UPDATE learner.steps_per_update
override MAX_FRAMES learner.total_frames
override PRETRAIN_STEPS learner.pretrain_steps
override BC_BATCHES learner.bc_batches
override BC_BATCH_SIZE learner.bc_batch_size
read -r -a more <<<"${HEADSTART_OVERRIDES:-}"
overrides+=("${more[@]}")
inputs=()
[[ -f $CONFIG ]] && inputs+=("$CONFIG")
inputs+=("${overrides[@]}")

# The bearer token as a file (a Kubernetes or Docker secret): every role that talks to the
# buffer server (and the server itself) gets `--token-file`; HEADSTART_TOKEN works as well.
token=()
[[ -n ${HEADSTART_TOKEN_FILE:-} ]] && token=(--token-file "$HEADSTART_TOKEN_FILE")

# plan ROLE [FLAGS]: sets `planned` to what `headstart plan` plans for ROLE (one line each).
plan() {
    local role=$1 out
    shift
    out=$("$BIN" plan "${inputs[@]}" --role "$role" --server "$SERVER" "$@") || {
        echo "headstart-entrypoint: cannot plan the $role from $CONFIG ${overrides[*]}" >&2
        exit 2
    }
    mapfile -t planned <<<"$out"
}

# HEADSTART_ACTOR_ID=lease: lease the lowest free id from the buffer server instead (for
# actors with no ordinal and no shared volume, e.g. a Kubernetes Deployment's pods). The
# holder is this host's name (the pod name), so a restarted container of the same pod gets
# its id back; the actor's heartbeats keep the lease, and the server gives the id of a
# holder silent past its lease timeout to the next one. Ids come from 0 .. max-1, max =
# HEADSTART_LEASE_MAX, else HEADSTART_ACTORS (dense ids: a sync learner waits for 0..count-1).
lease_actor_id() {
    local max=${HEADSTART_LEASE_MAX:-${HEADSTART_ACTORS:-${HEADSTART_MAX_ACTORS:-4096}}}
    CLAIMED=$("$BIN" lease-id --server "$SERVER" --holder "${HEADSTART_LEASE_HOLDER:-$HOSTNAME}" \
        --max "$max" --wait-s "${HEADSTART_LEASE_WAIT_S:-300}" "${token[@]}") || {
        echo "headstart-entrypoint: no actor id leased from $SERVER" >&2
        exit 1
    }
}

# Claim the lowest free actor id: an exclusive flock on $IDS/<id>.lock, held by the actor
# process itself (fd 9 survives `exec`), so it is released when the actor dies, whether it
# exits, crashes or its container is killed. Containers of one host share $IDS (a volume).
# HEADSTART_ACTOR_ID, when numeric (e.g. Swarm's {{.Task.Slot}}) or `lease`, wins.
claim_actor_id() {
    local ids=${HEADSTART_ID_DIR:-/run/headstart/ids} id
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
    server_config=${HEADSTART_SERVER_CONFIG:-}
    if [[ -z $server_config ]]; then
        # The run config's [demos] table and rollout mode, as the server's config file.
        server_config=/run/headstart/buffer-server.toml
        plan server-config
        printf '%s\n' "${planned[@]}" > "$server_config"
    fi
    args=(--listen "${HEADSTART_LISTEN:-0.0.0.0:50051}" --data-dir "${HEADSTART_DATA_DIR:-/data}"
        --config "$server_config" "${token[@]}")
    [[ -n ${HEADSTART_SHM:-} ]] && args+=(--shm "$HEADSTART_SHM")
    [[ -n ${HEADSTART_METRICS:-} ]] && args+=(--metrics "$HEADSTART_METRICS")
    [[ -n ${HEADSTART_TLS_CERT:-} ]] && args+=(--tls-cert "$HEADSTART_TLS_CERT")
    [[ -n ${HEADSTART_TLS_KEY:-} ]] && args+=(--tls-key "$HEADSTART_TLS_KEY")
    [[ -n ${HEADSTART_TLS_CLIENT_CA:-} ]] && args+=(--tls-client-ca "$HEADSTART_TLS_CLIENT_CA")
    exec "$BIN" buffer-server "${args[@]}" "$@"
    ;;
learner)
    plan learner
    exec "$BIN" "${planned[@]}" --rollout-timeout-ms "${HEADSTART_ROLLOUT_TIMEOUT_MS:-30000}" \
        --run-dir "${HEADSTART_RUN_DIR:-/runs/${HEADSTART_RUN_NAME:-compose}}" "${token[@]}" "$@"
    ;;
actor | evaluator)
    CLAIMED=
    if [[ ${HEADSTART_ACTOR_ID:-} =~ ^[0-9]+$ ]]; then
        CLAIMED=$HEADSTART_ACTOR_ID
    elif [[ ${HEADSTART_ACTOR_ID:-} == lease ]]; then
        lease_actor_id
    else
        claim_actor_id
    fi
    if [[ $role == evaluator ]]; then
        # Evaluators take ids (and so slots) after every actor's: the two never collide.
        id=$((${HEADSTART_MAX_ACTORS:-4096} + CLAIMED))
        plan evaluator --actor-id "$id"
    else
        # The shm overlay sets HEADSTART_SHM: rollout actors then send episodes and chunks
        # over the buffer server's shared-memory uplink (heartbeats acknowledge them;
        # weights and control stay on gRPC). An evaluator sends no bulk data.
        id=$CLAIMED
        shm=()
        [[ -n ${HEADSTART_SHM:-} ]] && shm=(--shm "$HEADSTART_SHM")
        plan actor --actor-id "$id" "${shm[@]}"
    fi
    first_slot=
    for ((i = 0; i < ${#planned[@]}; i++)); do
        [[ ${planned[i]} == --first-slot ]] && first_slot=${planned[i + 1]}
    done
    echo "{\"event\":\"actor_id\",\"role\":\"$role\",\"actor_id\":$id,\"first_slot\":$first_slot,\"host\":\"$HOSTNAME\"}"
    exec "$BIN" "${planned[@]}" "${token[@]}" "$@"
    ;;
probe)
    # Healthcheck: exit 0 when the buffer server answers. A server with a certificate serves
    # only TLS: the probe then checks it against HEADSTART_TLS_CA (read by `status` itself),
    # so the certificate must hold 127.0.0.1 or HEADSTART_TLS_DOMAIN one of its names.
    scheme=grpc
    [[ -n ${HEADSTART_TLS_CERT:-} ]] && scheme=grpcs
    exec "$BIN" status --server "${HEADSTART_PROBE_SERVER:-$scheme://127.0.0.1:50051}" --json "$@"
    ;;
*)
    exec "$BIN" "$role" "$@"
    ;;
esac
