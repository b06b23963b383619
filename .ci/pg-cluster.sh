#!/usr/bin/env bash
# A throwaway PostgreSQL cluster for the tests: `initdb` in a temp dir, a free port on
# 127.0.0.1, run as an unprivileged user (initdb refuses root). Nothing must be
# running before, nothing is left after `stop`.
#
#   eval "$(.ci/pg-cluster.sh start)"    # exports CAISSON_WATCH_TEST_PG and PG_CLUSTER_DIR
#   cargo test --test api                # now against PostgreSQL too
#   .ci/pg-cluster.sh stop "$PG_CLUSTER_DIR"
#
# Installs Debian's `postgresql` when its binaries are missing (as root).
set -euo pipefail

bin_dir() {
    local d
    d=$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1 || true)
    if [ -z "$d" ] || [ ! -x "$d/initdb" ]; then
        apt-get update >&2
        DEBIAN_FRONTEND=noninteractive apt-get install -y --no-install-recommends postgresql >&2
        d=$(ls -d /usr/lib/postgresql/*/bin | sort -V | tail -n 1)
    fi
    echo "$d"
}

# Runs "$@" as the cluster's owner: root hands it to `postgres` (Debian's package
# creates that user), anyone else runs it as themselves.
as_owner() {
    if [ "$(id -u)" = 0 ]; then
        id postgres >/dev/null 2>&1 || useradd --system --home-dir /nonexistent postgres
        runuser -u postgres -- "$@"
    else
        "$@"
    fi
}

case "${1:-}" in
start)
    bin=$(bin_dir)
    dir=$(mktemp -d /tmp/caisson-pg.XXXXXX)
    chmod 755 "$dir"
    [ "$(id -u)" = 0 ] && { id postgres >/dev/null 2>&1 || useradd --system --home-dir /nonexistent postgres; chown postgres "$dir"; }
    port=$(python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')
    as_owner "$bin/initdb" -D "$dir/data" -U postgres --auth=trust --encoding=UTF8 --locale=C.UTF-8 >/dev/null
    # Many test apps at once, each with its own database and pool.
    as_owner "$bin/pg_ctl" -D "$dir/data" -l "$dir/log" -w \
        -o "-p $port -k $dir -c listen_addresses=127.0.0.1 -c max_connections=500 -c fsync=off -c shared_buffers=64MB" \
        start >/dev/null
    echo "export PG_CLUSTER_DIR=$dir"
    echo "export CAISSON_WATCH_TEST_PG=postgres://postgres@127.0.0.1:$port/postgres"
    ;;
stop)
    dir=${2:?the cluster dir that start printed}
    bin=$(bin_dir)
    as_owner "$bin/pg_ctl" -D "$dir/data" -m immediate stop >/dev/null || true
    rm -rf "$dir"
    ;;
*)
    echo "usage: $0 start | stop DIR" >&2
    exit 2
    ;;
esac
