# Private Docker networks standing in for hosts, for scripts/multihost-test.sh and
# benches/multihost_latency.sh. Sourced after the caller has set `prefix` (every name
# starts with it; it holds "multihost"), `IMAGE`, `run_config` (a run config file on this
# machine), `actors_count` (its actors.count) and defined `step` and `fail`.
#
#   core    the buffer server and the learner (the "head" host)
#   site-a  actors that reach the buffer server directly: it is attached here too
#   site-b  actors that reach it only through a delay proxy (`headstart delay-proxy`, the
#           container $prefix-link-b, attached to core and site-b under the alias
#           buffer-server), the stand-in for a long link
#
# Every network is --internal (no way out of the machine) and every container and network
# carries the label headstart.multihost=$prefix, which multihost_cleanup removes by.

core=$prefix-core site_a=$prefix-site-a site_b=$prefix-site-b
server=$prefix-buffer-server learner=$prefix-learner link_b=$prefix-link-b
label=headstart.multihost=$prefix

multihost_cleanup() {
    docker ps -aq --filter "label=$label" | xargs -r docker rm -fv >/dev/null 2>&1 || true
    docker network ls -q --filter "label=$label" | xargs -r docker network rm >/dev/null 2>&1 || true
}

multihost_networks() {
    local net
    for net in "$core" "$site_a" "$site_b"; do
        docker network create --internal --label "$label" "$net" >/dev/null || fail "network create $net"
    done
}

# run_container NAME NETWORK ROLE [docker run options...] -- [role args...]: a detached
# container of $IMAGE running entrypoint ROLE, with the run config mounted; its host name
# is its container name (an actor's lease holder: a replacement container of the same name
# gets the same actor id back).
run_container() {
    local name=$1 net=$2 role=$3 opts=()
    shift 3
    while (($#)) && [[ $1 != -- ]]; do opts+=("$1"); shift; done
    (($#)) && shift
    docker run -d --init --name "$name" --hostname "$name" --label "$label" --network "$net" \
        -v "$run_config:/etc/headstart/headstart.toml:ro" \
        -e HEADSTART_SERVER=grpc://buffer-server:50051 -e RUST_LOG=info "${opts[@]}" \
        "$IMAGE" "$role" "$@" >/dev/null || fail "docker run $name"
}

# start_server [docker run options]: the buffer server on core (alias buffer-server), also
# attached to site-a under that alias; healthy once it answers over gRPC.
start_server() {
    run_container "$server" "$core" buffer-server --network-alias buffer-server \
        --health-cmd "headstart-entrypoint probe" --health-interval 1s --health-timeout 5s \
        --health-retries 5 "$@"
    docker network connect --alias buffer-server "$site_a" "$server" || fail "connect the server to $site_a"
}
server_healthy() { [[ $(docker inspect -f '{{.State.Health.Status}}' "$server") == healthy ]]; }

# start_link DELAY_MS: the delay proxy between site-b and the buffer server.
start_link() {
    run_container "$link_b" "$core" delay-proxy -- \
        --listen 0.0.0.0:50051 --to "$server:50051" --delay-ms "$1"
    docker network connect --alias buffer-server "$site_b" "$link_b" || fail "connect the link to $site_b"
}

# start_learner [docker run options]: on core, run folder /runs/multihost.
start_learner() {
    run_container "$learner" "$core" learner -e HEADSTART_RUN_NAME=multihost "$@"
}

# start_actor N SITE_NETWORK [docker run options]: actor container $prefix-actor-N; its id
# is leased from the buffer server (no shared volume spans hosts), 0 .. actors.count-1.
start_actor() {
    local n=$1 net=$2
    shift 2
    run_container "$prefix-actor-$n" "$net" actor -e HEADSTART_ACTOR_ID=lease \
        -e HEADSTART_LEASE_MAX="$actors_count" "$@"
}
actor_containers() { docker ps -a --filter "label=$label" --filter "name=$prefix-actor-" --format '{{.Names}}' | sort; }

# In the learner's container: the server's Stats, and the learner's metrics rows.
status_json() { docker exec "$learner" headstart status --json 2>/dev/null; }
json_field() { sed -nE "s/.*\"$1\":([0-9.]+).*/\1/p" | grep .; }
frames() { status_json | json_field frames; }
frames_above() { local f; f=$(frames) && ((f > $1)); }
metrics_rows() { docker exec "$learner" cat /runs/multihost/metrics.jsonl 2>/dev/null; }
updates_done() { metrics_rows | grep -c '"weights_sha256"' || true; }
updates_at_least() { (($(updates_done) >= $1)); }
# An actor container's log: the id it took and how many rollout chunks it sent.
actor_id_of() { docker logs "$1" 2>/dev/null | sed -nE 's/.*"event":"actor_id".*"actor_id":([0-9]+).*/\1/p' | tail -n 1 | grep .; }
rollouts_of() { docker logs "$1" 2>/dev/null | grep -c '"event":"rollout"' || true; }
rollouts_above() { (($(rollouts_of "$1") > $2)); }
