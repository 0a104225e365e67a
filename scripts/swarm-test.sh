#!/usr/bin/env bash
# End-to-end test of the Docker Swarm stack (deploy/docker-compose.yml + docker-stack.yml)
# on this machine's engine as a one-node swarm, no registry needed: build the image
# (deploy/build-images.sh), `docker swarm init` (or use the swarm this node is in), label
# the node for the stack's placement constraints, `docker stack deploy` with 3 actors,
# check that frames advance and that the actors took their task slots 1, 2, 3 as ids; scale
# to 6 with `docker service scale` and check ids 1..6 and frames; SIGKILL one actor task's
# process and check that Swarm replaces the task (same slot, new container, same id) and
# frames advance; submit the bundled demos, scale the actors to 0, restart the buffer-server
# service (`docker service update --force`) and check that no acknowledged demo was lost;
# scale the actors back and check that they and the learner reconnect and frames advance.
# Every gRPC link of the stack is TLS (docker-stack.yml): the test makes a CA and a server
# certificate with `headstart certs`, Swarm hands them to the tasks as secrets, and the
# test checks that the server refuses a plain-text client.
#
#   scripts/swarm-test.sh              # exit 0: every check passed; 1: one failed
#   HEADSTART_BIN=target/debug/headstart scripts/swarm-test.sh   # image from that binary
#
# Leaves the node as it found it (trap): removes the stack, its volumes and network, the
# node labels it added, and leaves the swarm only if it created it. Bounded: each wait has
# its own limit and the swarm part stops after $TEST_LIMIT_S (default 480 s; the image
# build before it is not counted).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
deploy=$root/deploy
TEST_LIMIT_S=${TEST_LIMIT_S:-480}
stack=${STACK_NAME:-hsswarm$$}
# An image tag of its own: a Swarm task started later (a replacement, a scale-up) resolves
# the tag again, so another test rebuilding headstart:latest meanwhile must not change it.
export IMAGE=${IMAGE:-headstart:swarm-test} HEADSTART_IMAGE=${IMAGE:-headstart:swarm-test}
# The stack's settings for this test (as compose-test.sh's): 3 actors of 1 env, 128 steps
# each per update; the actors scaled to 6 later keep HEADSTART_ACTORS=3 (in sync mode the
# learner takes 384 steps of each version, the other chunks go stale). Ports are published
# at ports Swarm picks (ingress mode ignores the host address).
export HEADSTART_ACTORS=3 HEADSTART_ENVS=1 HEADSTART_STEPS_PER_UPDATE=384 \
    HEADSTART_ROLLOUT_TIMEOUT_MS=5000 HEADSTART_BC_BATCHES=1 \
    HEADSTART_OVERRIDES="demos.capacity=500" \
    HEADSTART_GRPC_PUBLISH=127.0.0.1: HEADSTART_METRICS_PUBLISH=127.0.0.1:

step() { echo "[swarm-test] $*"; }
service() { echo "${stack}_$1"; }
# Running containers of a service's tasks on this node.
containers() {
    docker ps -q --filter "label=com.docker.swarm.service.name=$(service "$1")" --filter status=running
}
one() { containers "$1" | sed -n 1p | grep .; }
fail() {
    echo "[swarm-test] FAIL: $*" >&2
    docker stack ps --no-trunc "$stack" >&2 2>/dev/null | head -30 || true
    local s
    for s in buffer-server learner actor; do
        docker service logs --no-task-ids --tail 15 "$(service "$s")" >&2 2>/dev/null || true
    done
    exit 1
}

created_swarm=0 had_gwbridge=1 labels_added=() node=
tls_dir=$(mktemp -d /tmp/hsswarm-tls.XXXXXX)
cleanup() {
    local rc=$? t0=$SECONDS
    rm -rf "$tls_dir"
    step "cleanup: stack rm $stack"
    docker stack rm "$stack" >/dev/null 2>&1 || true
    # stack rm returns at once; its containers and network go away after it.
    while [[ -n $(docker ps -aq --filter "label=com.docker.stack.namespace=$stack") ||
        -n $(docker network ls -q --filter "label=com.docker.stack.namespace=$stack") ]] &&
        ((SECONDS - t0 < 60)); do
        sleep 1
    done
    docker volume ls -q --filter "label=com.docker.stack.namespace=$stack" | xargs -r docker volume rm >/dev/null 2>&1 || true
    if ((created_swarm)); then
        step "cleanup: leave the swarm this test created"
        docker swarm leave --force >/dev/null 2>&1 || true
        # `swarm init` made the bridge that connects overlay tasks to the host; leave drops
        # the ingress network but not it.
        ((had_gwbridge)) || docker network rm docker_gwbridge >/dev/null 2>&1 || true
    else
        local label
        for label in "${labels_added[@]}"; do
            docker node update --label-rm "$label" "$node" >/dev/null 2>&1 || true
        done
    fi
    ((rc == 0)) && step "PASS" || echo "[swarm-test] exit $rc" >&2
}

# --- image --------------------------------------------------------------------------------
command -v docker >/dev/null || { echo "no docker" >&2; exit 1; }
step "build image (deploy/build-images.sh)"
"$deploy/build-images.sh"

trap cleanup EXIT
trap 'exit 1' INT TERM
source "$root/scripts/lib/bounded-wait.sh"

# --- certificates (the stack's secrets) -----------------------------------------------------
# The name every role dials (tasks.buffer-server) and the probe's 127.0.0.1.
bin=${HEADSTART_BIN:-$root/target/release/headstart}
"$bin" certs --out "$tls_dir" --hosts tasks.buffer-server,127.0.0.1 >/dev/null \
    || fail "headstart certs"
export HEADSTART_TLS_DIR=$tls_dir

# --- swarm and node labels ----------------------------------------------------------------
had_gwbridge=0
docker network inspect docker_gwbridge >/dev/null 2>&1 && had_gwbridge=1
case $(docker info --format '{{.Swarm.LocalNodeState}}') in
inactive)
    step "docker swarm init (one node; left again at the end)"
    docker swarm init >/dev/null 2>&1 || docker swarm init --advertise-addr 127.0.0.1 >/dev/null \
        || fail "docker swarm init"
    created_swarm=1
    ;;
active)
    [[ $(docker info --format '{{.Swarm.ControlAvailable}}') == true ]] \
        || fail "this node is in a swarm but not a manager: cannot deploy a stack"
    step "using the swarm this node is in"
    ;;
*) fail "swarm state $(docker info --format '{{.Swarm.LocalNodeState}}')" ;;
esac
node=$(docker info --format '{{.Swarm.NodeID}}')
for label in headstart.buffer headstart.learner; do
    if [[ -z $(docker node inspect "$node" --format "{{index .Spec.Labels \"$label\"}}") ]]; then
        docker node update --label-add "$label=true" "$node" >/dev/null || fail "label the node $label"
        labels_added+=("$label")
    fi
done

# --- deploy -------------------------------------------------------------------------------
status_json() { docker exec "$(one learner)" headstart status --json 2>/dev/null; }
# The frames the actors reported, from the buffer server's Stats (`headstart status`).
frames() { status_json | sed -nE 's/.*"frames":([0-9]+).*/\1/p' | grep .; }
frames_above() { local f; f=$(frames) && ((f > $1)); }
demo_stats() {
    docker exec "$(one buffer-server)" headstart demos stats --json 2>/dev/null \
        | sed -nE 's/.*"episodes":([0-9]+).*"rows":([0-9]+).*/episodes=\1 rows=\2/p' | grep .
}
healthy() {
    local c
    c=$(one buffer-server) && [[ $(docker inspect -f '{{.State.Health.Status}}' "$c") == healthy ]]
}
# The id each running actor container took (the entrypoint's `actor_id` line), sorted.
actor_ids() {
    local c
    for c in $(containers actor); do
        docker logs "$c" 2>&1 | sed -nE 's/.*"event":"actor_id".*"actor_id":([0-9]+).*/\1/p' | tail -n 1
    done | sort -n | tr '\n' ' '
}
ids_are() { [[ $(actor_ids) == "$1" ]]; }
running() { (($(containers "$1" | wc -l) == $2)); }

step "stack deploy $stack (3 actors)"
(cd "$deploy" && docker stack deploy --detach=true -c docker-compose.yml -c docker-stack.yml "$stack") \
    >/dev/null 2>&1 || fail "docker stack deploy"
wait_for 90 "buffer-server healthy (gRPC probe)" healthy
roles_up() { running actor 3 && running learner 1; }
wait_for 60 "3 actors and the learner running" roles_up
wait_for 30 "actor ids are their task slots 1 2 3" ids_are "1 2 3 "
# The other tasks reach it by its service name over the overlay network, once Swarm routes
# the service's address to the healthy task.
wait_for 60 "buffer server reachable from the learner's task (buffer-server:50051)" status_json
# TLS only: a plain-text client (no CA, a grpc:// address) is refused on its first call,
# with a transport error (the TLS server drops the plain HTTP/2 connection), not a usage
# error of the command line.
if plain=$(docker exec "$(one learner)" env -u HEADSTART_TLS_CA headstart status \
    --server grpc://tasks.buffer-server:50051 --json 2>&1); then
    fail "the buffer server answered a plain-text client: $plain"
fi
grep -Eq "transport error|broken pipe|connection (error|reset|refused)" <<<"$plain" \
    || fail "plain-text client: not a transport error: $plain"
step "ok: TLS on every link (a plain-text client is refused)"
step "submit data/O1Dlhb_bot.safetensors"
docker exec "$(one buffer-server)" headstart demos submit /work/data/O1Dlhb_bot.safetensors >/dev/null \
    || fail "demos submit"
submitted=$(demo_stats) || fail "demos stats after the submit"
step "ok: the table holds $submitted"
wait_for 240 "frames advance (first PPO update)" frames_above 0
f0=$(frames)
wait_for 120 "frames advance again (> $f0)" frames_above "$f0"

# --- scale ----------------------------------------------------------------------------------
step "service scale actor=6"
docker service scale --detach=true "$(service actor)=6" >/dev/null 2>&1 || fail "scale to 6"
wait_for 90 "6 actors running" running actor 6
wait_for 30 "actor ids unique: 1..6" ids_are "1 2 3 4 5 6 "
f1=$(frames)
wait_for 120 "frames advance with 6 actors (> $f1)" frames_above "$f1"

# --- kill an actor task's process -----------------------------------------------------------
victim=$(one actor) || fail "no actor container"
slot=$(docker inspect -f '{{index .Config.Labels "com.docker.swarm.task.name"}}' "$victim" | cut -d. -f2)
pid=$(docker exec "$victim" cat /run/headstart/actor.pid) || fail "no actor pid file"
[[ $pid =~ ^[0-9]+$ ]] && ((pid > 1)) || fail "bad actor pid '$pid'"
[[ $(docker exec "$victim" cat "/proc/$pid/comm") == headstart ]] || fail "pid $pid is not headstart"
step "SIGKILL the actor process (pid $pid) of task slot $slot (container ${victim:0:12})"
docker exec -d "$victim" bash -c 'kill -KILL "$1"' _ "$pid" || fail "kill $pid"
# Swarm runs a new task for that slot: a new running container whose task name has the slot.
replaced() {
    local c
    for c in $(containers actor); do
        [[ $c != "$victim" ]] || continue
        [[ $(docker inspect -f '{{index .Config.Labels "com.docker.swarm.task.name"}}' "$c" | cut -d. -f2) == "$slot" ]] && return 0
    done
    return 1
}
wait_for 60 "Swarm replaced the killed task (slot $slot, new container)" replaced
wait_for 60 "6 actors running after the kill" running actor 6
wait_for 30 "actor ids after the replacement: 1..6" ids_are "1 2 3 4 5 6 "
f2=$(frames)
wait_for 120 "frames advance after the kill (> $f2)" frames_above "$f2"

# --- restart the buffer server --------------------------------------------------------------
# Actors at 0 first, so that no new episode lands between the two counts.
docker service scale --detach=true "$(service actor)=0" >/dev/null 2>&1 || fail "scale actors to 0"
wait_for 60 "actors stopped" running actor 0
before=$(demo_stats) || fail "demos stats before the restart"
old_server=$(one buffer-server)
step "demos before the buffer-server restart: $before"
docker service update --detach=true --force "$(service buffer-server)" >/dev/null 2>&1 \
    || fail "service update --force buffer-server"
new_server() { local c; c=$(one buffer-server) && [[ $c != "$old_server" ]]; }
wait_for 90 "a new buffer-server task" new_server
wait_for 90 "buffer-server healthy after the restart" healthy
wait_for 60 "buffer server reachable from the learner's task again" status_json
wait_for 30 "demos stats answer after the restart" demo_stats
after=$(demo_stats) || fail "demos stats after the restart"
step "demos after the buffer-server restart: $after"
[[ $before == "$after" ]] || fail "demos changed across the restart: $before -> $after"
docker service scale --detach=true "$(service actor)=6" >/dev/null 2>&1 || fail "scale actors to 6 again"
wait_for 90 "6 actors running again" running actor 6
wait_for 60 "learner running after the buffer-server restart" running learner 1
# The restarted server serves no weights until the learner has reconnected and published
# its current version again (status then reads that version, not 0).
version() { status_json | sed -nE 's/.*"version":([0-9]+).*/\1/p' | grep .; }
republished() { local v; v=$(version) && ((v > 0)); }
wait_for 60 "the learner reconnected and published its weights again (version > 0)" republished
f3=$(frames) || f3=-1
wait_for 120 "frames advance after the buffer-server restart (> $f3)" frames_above "$f3"
wait_for 30 "actor ids after the restart: 1..6" ids_are "1 2 3 4 5 6 "
step "swarm part took $((SECONDS - start))s"
