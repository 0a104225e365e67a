#!/usr/bin/env bash
# Actors on other "hosts": private Docker networks of this machine's engine stand in for
# hosts (scripts/lib/multihost.sh draws them). The buffer server and the learner run on a
# `core` network; actors run in their own containers on two `site` networks and reach the
# server only over gRPC by its service name, site-a directly, site-b through a delay proxy
# (`headstart delay-proxy`, $LINK_DELAY_MS each way). No registry: the image is built from a
# host binary (deploy/build-images.sh, its own tag).
#
#   scripts/multihost-test.sh                                       # exit 0: every check passed
#   HEADSTART_BIN=target/debug/headstart scripts/multihost-test.sh  # image from that binary
#
# 1. Same weights: a sync run of 3 actors x 1 env (two on site-a, one on site-b) gives, for
#    each of its first $UPDATES updates, the `weights_sha256` of a single-host
#    `headstart train` of the same config and seed on this machine (README, "Determinism":
#    sync mode, no NextRollout timed out).
# 2. Recovery, training on: one site-a actor cut off its network (`docker network
#    disconnect`) for 10 s and reconnected; the buffer server's container paused (`docker
#    pause`) for 10 s; the site-b actor's whole container killed and a new one started in its
#    place (same name, so it leases the same id). After each, frames advance and the actor
#    (every actor, after the pause) sends rollouts again. Nothing acknowledged is lost: the
#    bot demos, submitted before anything else, and every online episode the server
#    committed are in the demos table at the end (demo_episodes = demos submitted + online
#    episodes committed; its capacity is above anything this run fills, so nothing is
#    evicted).
#
# Bounded: each wait has its own limit and the whole test stops after $TEST_LIMIT_S (default
# 420 s; the image build before it is not counted). Always removes every container and
# network it made (trap; they are named and labelled $prefix).
set -euo pipefail

root=$(cd "$(dirname "$0")/.." && pwd)
TEST_LIMIT_S=${TEST_LIMIT_S:-420}
UPDATES=${UPDATES:-3}
LINK_DELAY_MS=${LINK_DELAY_MS:-10}
# Its own tag: other tests rebuild headstart:latest meanwhile.
export IMAGE=${IMAGE:-headstart:multihost-test}
prefix=${MULTIHOST_PREFIX:-hsmultihost$$}
tmp=$(mktemp -d "/tmp/$prefix.XXXXXX")
bin=${HEADSTART_BIN:-$root/target/release/headstart}
actors_count=3 STEPS_PER_UPDATE=384 # 3 actors x 1 env x 128 steps
# The learner waits this long for a missing actor's chunk. Long enough that no NextRollout
# of the compared updates times out on a loaded machine (that would break check 1), short
# enough that training goes on without an actor that is gone.
ROLLOUT_TIMEOUT_MS=20000

step() { echo "[multihost-test] $*"; }
fail() {
    echo "[multihost-test] FAIL: $*" >&2
    local c
    for c in $(docker ps -a --filter "label=headstart.multihost=$prefix" --format '{{.Names}}'); do
        echo "--- $c ($(docker inspect -f '{{.State.Status}}' "$c"))" >&2
        docker logs --tail 15 "$c" >&2 2>&1 || true
    done
    exit 1
}
cleanup() {
    local rc=$?
    step "cleanup: containers and networks labelled headstart.multihost=$prefix"
    [[ -z ${reference_pid:-} ]] || kill "$reference_pid" 2>/dev/null || true
    multihost_cleanup
    rm -rf "$tmp"
    ((rc == 0)) && step "PASS" || echo "[multihost-test] exit $rc" >&2
}

# The run config, on this machine and in every container: O1Dlhb from the bundled bot
# demos, BC pre-training and concurrent BC on a RAPID table that online episodes are ranked
# into (what the determinism tests cover), sync mode.
run_config=$tmp/run.toml
cat >"$run_config" <<EOF
name = "multihost"
reproduces = "scripts/multihost-test.sh"
[env]
task = "O1Dlhb"
train_levels = { start = 0, count = 10000 }
[demos]
dataset = "data/O1Dlhb_bot.safetensors"
capacity = 1000000
[learner]
pretrain_steps = 20
pretrain_eval_episodes = 0
concurrent = true
bc_batches = 2
bc_batch_size = 128
steps_per_update = $STEPS_PER_UPDATE
total_frames = 100_000_000
ppo = "minigrid"
seed = 7
[actors]
count = $actors_count
envs = 1
mode = "sync"
seed = 7
EOF
source "$root/scripts/lib/multihost.sh"
trap cleanup EXIT
trap 'exit 1' INT TERM

# --- image --------------------------------------------------------------------------------
command -v docker >/dev/null || { echo "no docker" >&2; exit 1; }
[[ -x $bin ]] || { echo "no headstart binary at $bin (set HEADSTART_BIN)" >&2; exit 1; }
step "build image $IMAGE from $bin (deploy/build-images.sh)"
HEADSTART_BIN=$bin "$root/deploy/build-images.sh"
source "$root/scripts/lib/bounded-wait.sh"

# --- the single-host reference, on this machine, meanwhile --------------------------------
step "single-host reference: headstart train (same config, $UPDATES updates) in the background"
(cd "$root" && exec "$bin" train "$run_config" --run-dir "$tmp/single" \
    "learner.total_frames=$((UPDATES * STEPS_PER_UPDATE))") >"$tmp/single.log" 2>&1 &
reference_pid=$!

# --- the hosts ----------------------------------------------------------------------------
step "networks $core, $site_a, $site_b (internal)"
multihost_networks
start_server
wait_for 60 "buffer server healthy (gRPC probe)" server_healthy
step "submit data/O1Dlhb_bot.safetensors (before the learner and any fault)"
docker exec "$server" headstart demos submit /work/data/O1Dlhb_bot.safetensors >/dev/null || fail "demos submit"
server_stats() { docker exec "$server" headstart status --json 2>/dev/null; }
submitted=$(server_stats | json_field demo_episodes) || fail "no demo_episodes in the server's Stats"
step "ok: the table holds $submitted demo episodes"
start_learner -e HEADSTART_ROLLOUT_TIMEOUT_MS=$ROLLOUT_TIMEOUT_MS
start_link "$LINK_DELAY_MS"
start_actor 0 "$site_a"
start_actor 1 "$site_a"
start_actor 2 "$site_b"
ids() { local c; for c in $(actor_containers); do actor_id_of "$c"; done | sort -n | tr '\n' ' '; }
ids_are() { [[ $(ids) == "$1" ]]; }
wait_for 90 "actors leased ids 0 1 2" ids_are "0 1 2 "
for c in $(actor_containers); do
    docker exec "$c" getent hosts buffer-server >/dev/null || fail "$c cannot resolve buffer-server"
done
step "ok: site-a resolves buffer-server to the server, site-b to the link ($LINK_DELAY_MS ms each way)"

# --- check 1: the same weights as on one host ---------------------------------------------
wait_for 240 "the learner made $UPDATES updates" updates_at_least "$UPDATES"
shas() { grep -o '"weights_sha256":"[0-9a-f]*"' | head -n "$UPDATES" | cut -d'"' -f4; }
multihost=$(metrics_rows | shas)
reference_done() { ! kill -0 "$reference_pid" 2>/dev/null; }
wait_for 240 "single-host reference finished" reference_done
wait "$reference_pid" || { tail -20 "$tmp/single.log" >&2; fail "the single-host reference run failed"; }
reference_pid=
single=$(shas <"$tmp/single/metrics.jsonl")
(($(wc -l <<<"$single") == UPDATES)) || fail "the reference made $(wc -l <<<"$single") updates, not $UPDATES"
[[ $multihost == "$single" ]] || fail "weights differ: multi-host
$multihost
single host
$single"
step "ok: the $UPDATES updates' weights_sha256 equal the single-host run's ($(tr '\n' ' ' <<<"$multihost" | cut -c1-40)...)"

# --- check 2: a cut link, a paused server, a killed actor container -----------------------
# Each "after" is counted from the moment the fault ends: until then, chunks acknowledged
# before it (and, in sync mode, the updates they complete) may still come in.
victim=$prefix-actor-0
step "cut $victim off $site_a for 10 s (docker network disconnect)"
docker network disconnect "$site_a" "$victim" || fail "network disconnect"
! docker exec "$victim" getent hosts buffer-server >/dev/null 2>&1 || fail "$victim still reaches buffer-server"
sleep 10
r=$(rollouts_of "$victim") f=$(frames) || fail "no frames in Stats"
docker network connect "$site_a" "$victim" || fail "network connect"
wait_for 120 "the cut-off actor sends rollouts again (> $r)" rollouts_above "$victim" "$r"
wait_for 120 "frames advance after the cut (> $f)" frames_above "$f"

step "pause the buffer server's container for 10 s (docker pause)"
docker pause "$server" >/dev/null || fail "docker pause"
sleep 10
declare -A before
for c in $(actor_containers); do before[$c]=$(rollouts_of "$c"); done
docker unpause "$server" >/dev/null || fail "docker unpause"
f=$(frames) || fail "no frames in Stats"
for c in $(actor_containers); do
    wait_for 120 "$c sends rollouts after the pause (> ${before[$c]})" rollouts_above "$c" "${before[$c]}"
done
wait_for 120 "frames advance after the pause (> $f)" frames_above "$f"

victim=$prefix-actor-2
id=$(actor_id_of "$victim")
step "kill the whole container $victim (id $id, on $site_b) and start a new one in its place"
docker kill "$victim" >/dev/null || fail "docker kill"
docker rm -v "$victim" >/dev/null || fail "docker rm"
f=$(frames) || fail "no frames in Stats"
start_actor 2 "$site_b"
leased_again() { [[ $(actor_id_of "$victim") == "$id" ]]; }
wait_for 60 "the new container leased id $id again" leased_again
wait_for 120 "the new actor sends rollouts" rollouts_above "$victim" 0
wait_for 120 "frames advance after the kill (> $f)" frames_above "$f"

# --- nothing acknowledged lost --------------------------------------------------------------
# Stopped first, so that nothing changes between the reads below.
docker stop -t 10 $(actor_containers) "$learner" >/dev/null || fail "stop actors and learner"
stats=$(server_stats) || fail "no Stats at the end"
table=$(json_field demo_episodes <<<"$stats") online=$(json_field episodes_total <<<"$stats")
step "at the end: $table demo episodes in the table; $submitted submitted + $online online episodes committed"
((online > 0)) || fail "no online episode was committed"
((table == submitted + online)) || fail "demos table lost episodes: $table != $submitted + $online"
step "whole test took $((SECONDS - start))s"
