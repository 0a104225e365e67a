#!/usr/bin/env bash
# End-to-end test of deploy/docker-compose.yml on this machine's Docker engine, no registry
# needed: build the image (deploy/build-images.sh), `up --scale actor=3`, check that the
# trained frames advance, SIGKILL one actor container and check that frames still advance
# and that compose's restart policy brings the actor back, submit the bundled demos, restart
# the buffer server and check that no acknowledged demo was lost, `down -v`.
#
#   scripts/compose-test.sh            # exit 0: every check passed; 1: one failed
#   HEADSTART_BIN=target/debug/headstart scripts/compose-test.sh   # image from that binary
#   TRANSPORT=shm scripts/compose-test.sh                          # with docker-compose.shm.yml
#   TASK=procgen scripts/compose-test.sh                           # Procgen Ninja actors
#
# TASK=procgen runs configs/ppo-ninja.toml (PPO, the IMPALA network) instead of the MiniGrid
# service config: the actors step libenv.so inside their containers (the image carries it,
# deploy/build-images.sh), and the learner trains on their rollouts; the demo submission
# (MiniGrid data) is left out, the rest is the same.
#
# With shm it also checks that the actors send over the server's shared-memory uplink (the
# server's uplink ledger counts all 3 actors); with grpc, that nothing came over shm.
#
# Bounded: each wait has its own limit and the compose part stops after $TEST_LIMIT_S
# (default 420 s; the image build before it is not counted). Always cleans up (trap).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
deploy=$root/deploy
TRANSPORT=${TRANSPORT:-grpc}
TASK=${TASK:-minigrid}
[[ $TASK == minigrid || $TASK == procgen ]] || { echo "TASK must be minigrid or procgen, not '$TASK'" >&2; exit 2; }
TEST_LIMIT_S=${TEST_LIMIT_S:-420}
export COMPOSE_PROJECT_NAME=${COMPOSE_PROJECT_NAME:-hstest$$}
# The service's settings for this test: 3 actors of 1 env, 128 steps each per update, and a
# demos table of 500 rows (a [demos] key that must reach the buffer server: the bot
# dataset alone holds more).
export HEADSTART_ACTORS=3 HEADSTART_ENVS=1 HEADSTART_STEPS_PER_UPDATE=384 \
    HEADSTART_ROLLOUT_TIMEOUT_MS=5000 HEADSTART_BC_BATCHES=1 \
    HEADSTART_OVERRIDES="demos.capacity=500" \
    HEADSTART_GRPC_PUBLISH=127.0.0.1: HEADSTART_METRICS_PUBLISH=127.0.0.1:
# Procgen: 96 frames per update (32 per actor), so that the IMPALA network's updates on
# the CPU (3 epochs x 8 minibatches) take seconds, not minutes.
[[ $TASK == procgen ]] && export HEADSTART_CONFIG_FILE=../configs/ppo-ninja.toml \
    HEADSTART_STEPS_PER_UPDATE=96 HEADSTART_OVERRIDES=
export COMPOSE_FILE=docker-compose.yml
[[ $TRANSPORT == shm ]] && COMPOSE_FILE=docker-compose.yml:docker-compose.shm.yml

if docker compose version >/dev/null 2>&1; then dc=(docker compose); else dc=(docker-compose); fi
compose() { (cd "$deploy" && "${dc[@]}" "$@"); }

step() { echo "[compose-test] $*"; }
fail() {
    echo "[compose-test] FAIL: $*" >&2
    compose ps >&2 || true
    compose logs --no-color --tail 30 >&2 || true
    exit 1
}
cleanup() {
    local rc=$?
    step "cleanup: down -v (project $COMPOSE_PROJECT_NAME)"
    compose down -v --remove-orphans -t 5 >/dev/null 2>&1 || true
    ((rc == 0)) && step "PASS" || echo "[compose-test] exit $rc" >&2
}

# --- image --------------------------------------------------------------------------------
command -v docker >/dev/null || { echo "no docker" >&2; exit 1; }
step "build image (deploy/build-images.sh)"
"$deploy/build-images.sh"

trap cleanup EXIT
trap 'exit 1' INT TERM
source "$root/scripts/lib/bounded-wait.sh"

status_json() { compose exec -T learner headstart status --json 2>/dev/null; }
# Trained frames: `headstart status` in the learner container, or the learner's metrics.jsonl.
frames() {
    local line
    if compose exec -T learner headstart status --help >/dev/null 2>&1; then
        line=$(status_json) || return 1
    else
        line=$(compose exec -T learner sh -c 'tail -n 1 /runs/compose/metrics.jsonl' 2>/dev/null) || return 1
    fi
    sed -nE 's/.*"frames":([0-9]+).*/\1/p' <<<"$line" | grep .
}
frames_above() { local f; f=$(frames) && ((f > $1)); }
# Asked from the buffer server's own container: it is there whatever the other services do.
demo_stats() {
    compose exec -T buffer-server headstart demos stats --json 2>/dev/null \
        | sed -nE 's/.*"episodes":([0-9]+).*"rows":([0-9]+).*/episodes=\1 rows=\2/p' | grep .
}
healthy() { [[ $(docker inspect -f '{{.State.Health.Status}}' "$(compose ps -q buffer-server)") == healthy ]]; }
actor_ids() {
    local c
    for c in $(compose ps -q actor); do
        docker logs "$c" 2>&1 | sed -nE 's/.*"event":"actor_id".*"actor_id":([0-9]+).*/\1/p' | tail -n 1
    done | sort -n | tr '\n' ' '
}

# --- up -----------------------------------------------------------------------------------
step "up --scale actor=3 (task $TASK, transport $TRANSPORT)"
compose up -d --scale actor=3 >/dev/null 2>&1 || fail "compose up"
wait_for 60 "buffer-server healthy (gRPC probe)" healthy
ids=$(actor_ids)
step "actor ids: $ids"
[[ $ids == "0 1 2 " ]] || fail "actor ids not unique 0..2: '$ids'"

if [[ $TRANSPORT == shm ]]; then
    # The server's shm endpoint is up, and an actor container sees the same /dev/shm and
    # iceoryx2 directory (that the actors really send over it is checked below).
    compose logs --no-color buffer-server | grep '"shm":"shm://' >/dev/null || fail "buffer server has no shm endpoint"
    a=$(compose ps -q actor | sed -n 1p) b=$(compose ps -q buffer-server)
    listing() { docker exec "$1" sh -c 'ls /dev/shm; ls /tmp/iceoryx2/services' | sort; }
    [[ -n $(listing "$b") && $(listing "$a") == "$(listing "$b")" ]] \
        || fail "actor and buffer server do not share /dev/shm and /tmp/iceoryx2"
    step "ok: shm endpoint up; actor shares /dev/shm ($(docker exec "$b" ls /dev/shm | wc -l) entries) and /tmp/iceoryx2"
fi
if [[ $TASK == minigrid ]]; then
    step "submit data/O1Dlhb_bot.safetensors"
    compose exec -T buffer-server headstart demos submit /work/data/O1Dlhb_bot.safetensors >/dev/null \
        || fail "demos submit"
    submitted=$(demo_stats) || fail "demos stats after the submit"
    rows=${submitted##*rows=}
    ((rows > 0 && rows <= 500)) || fail "demos.capacity = 500 not honoured by the buffer server: $submitted"
    step "ok: the table holds $submitted (demos.capacity = 500 from the run config)"
fi
wait_for 240 "frames advance (first PPO update)" frames_above 0
f0=$(frames)
wait_for 120 "frames advance again (> $f0)" frames_above "$f0"
if compose exec -T learner headstart status --help >/dev/null 2>&1; then
    step "status in the learner container: $(status_json)"
fi
# shm: every actor's messages arrived over the uplink, whose ledger (next to the write-ahead
# log) counts what the server applied per actor; over gRPC there is none.
ledger_actors() { compose exec -T buffer-server sh -c 'cat /data/shm-uplink.ledger 2>/dev/null || true' | awk '$3 > 0 { print $1 }' | sort -n | tr '\n' ' '; }
ledger_has() { (($(ledger_actors | wc -w) >= $1)); }
if [[ $TRANSPORT == shm ]]; then
    wait_for 60 "all 3 actors send over the shm uplink (server ledger)" ledger_has 3
    step "ok: actors on the shm uplink: $(ledger_actors)"
else
    [[ -z $(ledger_actors) ]] || fail "gRPC transport, but the server applied shm uplink messages"
fi

# --- kill an actor ------------------------------------------------------------------------
victim=$(compose ps -q actor | sed -n 1p)
restarts=$(docker inspect -f '{{.RestartCount}}' "$victim")
# Simulate a crash: SIGKILL exactly the actor process (its pid file, checked to name a
# `headstart` process), never a broad kill: with the shm override the containers share the
# host's pid namespace.
pid=$(docker exec "$victim" cat /run/headstart/actor.pid) || fail "no actor pid file"
[[ $pid =~ ^[0-9]+$ ]] && ((pid > 1)) || fail "bad actor pid '$pid'"
[[ $(docker exec "$victim" cat "/proc/$pid/comm") == headstart ]] || fail "pid $pid is not headstart"
step "SIGKILL the actor process (pid $pid) of container ${victim:0:12}"
# -d: the exec must not wait on a container that is going down under it
docker exec -d "$victim" bash -c 'kill -KILL "$1"' _ "$pid" || fail "kill $pid"
f1=$(frames)
restarted() {
    [[ $(docker inspect -f '{{.RestartCount}} {{.State.Running}}' "$victim") == "$((restarts + 1)) true" ]]
}
wait_for 60 "killed actor restarted by the restart policy" restarted
wait_for 120 "frames advance after the kill (> $f1)" frames_above "$f1"
ids=$(actor_ids)
[[ $ids == "0 1 2 " ]] || fail "actor ids after the restart not 0..2: '$ids'"
step "actor ids after the restart: $ids"

# --- restart the buffer server ------------------------------------------------------------
# Stop the actors first so that no new episode lands between the two counts.
compose stop -t 5 actor >/dev/null 2>&1 || fail "stop actors"
before=$(demo_stats) || fail "demos stats before the restart"
step "demos before the buffer-server restart: $before"
compose restart -t 10 buffer-server >/dev/null 2>&1 || fail "restart buffer-server"
wait_for 60 "buffer-server healthy after restart" healthy
wait_for 30 "demos stats answer after restart" demo_stats
after=$(demo_stats) || fail "demos stats after the restart"
step "demos after the buffer-server restart: $after"
[[ $before == "$after" ]] || fail "demos changed across the restart: $before -> $after"
compose start actor >/dev/null 2>&1 || fail "start actors"
wait_for 60 "actors running again" bash -c "[[ \$(cd '$deploy' && ${dc[*]} ps -q actor | xargs docker inspect -f '{{.State.Running}}' | grep -c true) == 3 ]]"
learner_up() { [[ $(docker inspect -f '{{.State.Running}}' "$(compose ps -q learner)") == true ]]; }
wait_for 60 "learner running after the buffer-server restart" learner_up
f2=$(frames) || f2=-1
wait_for 120 "frames advance after the buffer-server restart (> $f2)" frames_above "$f2"
step "compose part took $((SECONDS - start))s"
