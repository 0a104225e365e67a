# Bounded waiting for the deployment tests (compose-test.sh, swarm-test.sh), sourced after
# the caller has set TEST_LIMIT_S (the whole test's limit, seconds) and defined `step` and
# `fail` (its own log prefix). The clock starts when this file is sourced.
start=$SECONDS
# left: seconds left of the whole test's limit
left() { echo $((TEST_LIMIT_S - (SECONDS - start))); }
# wait_for LIMIT_S WHAT CMD...: poll CMD each second until it succeeds; fail after LIMIT_S
# or when the whole test's limit runs out, whichever comes first
wait_for() {
    local limit=$1 what=$2 t0=$SECONDS
    shift 2
    until "$@" >/dev/null 2>&1; do
        (((SECONDS - t0) < limit && $(left) > 0)) || fail "timed out: $what (limit ${limit}s; whole test ${TEST_LIMIT_S}s)"
        sleep 1
    done
    step "ok ($((SECONDS - t0))s): $what"
}
