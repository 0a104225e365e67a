#!/bin/bash
# /usr/local/bin/headstart in the image: the real binary, with `--server $HEADSTART_SERVER`
# added to client commands (status, demos stats/submit) that were given no --server, so
# `docker compose exec learner headstart status --json` reaches the service's buffer server.
real=/usr/local/lib/headstart/headstart
needs_server=0
case "${1:-} ${2:-}" in
status\ * | "demos stats" | "demos submit") needs_server=1 ;;
esac
if ((needs_server)) && [[ -n ${HEADSTART_SERVER:-} ]]; then
    for a in "$@"; do [[ $a == --server || $a == --server=* ]] && exec "$real" "$@"; done
    exec "$real" "$@" --server "$HEADSTART_SERVER"
fi
exec "$real" "$@"
