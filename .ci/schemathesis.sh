#!/usr/bin/env bash
# Fuzzes the HTTP API from its own OpenAPI document with schemathesis (issue 7):
# no answer is a 5xx, and every answer keeps to the document (status, content type,
# body schema). Installs schemathesis from PyPI into a venv under the target dir,
# starts the debug binary on a temp database, and is bounded to a few minutes.
#
#   bash .ci/schemathesis.sh               # about 2.5 minutes
#   SCHEMATHESIS_MAX_TIME=60 bash .ci/schemathesis.sh
#   bash .ci/schemathesis.sh install       # only the venv (CI does it beside clippy)
set -euo pipefail
cd "$(dirname "$0")/.."

target_dir="${CARGO_TARGET_DIR:-target}"
venv="$target_dir/schemathesis-venv"
max_time="${SCHEMATHESIS_MAX_TIME:-110}"
max_examples="${SCHEMATHESIS_MAX_EXAMPLES:-60}"

if [ ! -x "$venv/bin/schemathesis" ]; then
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet --disable-pip-version-check 'schemathesis>=4.30,<5'
fi
"$venv/bin/schemathesis" --version
if [ "${1:-}" = install ]; then
    exit 0
fi

# The binary as `cargo test` builds it (its dependencies' features unified with
# the tests'): after CI's test passes nothing is built again, where a plain
# `cargo build` would build it anew with other features (2.5 minutes).
cargo test --quiet --no-run --test api
bin="$target_dir/debug/caisson-watch"

work="$(mktemp -d)"
server_pid=""
cleanup() {
    if [ -n "$server_pid" ]; then
        kill "$server_pid" 2>/dev/null || true
        wait "$server_pid" 2>/dev/null || true
    fi
    rm -rf "$work"
}
trap cleanup EXIT

token="schemathesis-$(od -An -N12 -tx1 /dev/urandom | tr -d ' \n')"
port="$(python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])')"
CAISSON_WATCH_ADMIN_TOKEN="$token" RUST_LOG=warn \
    "$bin" serve --addr "127.0.0.1:$port" --db "$work/schemathesis.db" \
    >"$work/server.out" 2>"$work/server.log" &
server_pid=$!

status=0
"$venv/bin/schemathesis" run "http://127.0.0.1:$port/api/v1/openapi.json" \
    --header "Authorization: Bearer $token" \
    --checks not_a_server_error,status_code_conformance,content_type_conformance,response_schema_conformance \
    --max-examples "$max_examples" \
    --max-time "$max_time" \
    --request-timeout 30 \
    --wait-for-schema 60 \
    --seed "${SCHEMATHESIS_SEED:-7}" \
    --generation-database none \
    --no-color \
    || status=$?

if ! kill -0 "$server_pid" 2>/dev/null; then
    echo "schemathesis: the server died during the run; its log:" >&2
    tail -50 "$work/server.log" >&2
    status=1
fi
if grep -q '"level":"ERROR"\|ERROR' "$work/server.log"; then
    echo "schemathesis: the server logged errors:" >&2
    grep 'ERROR' "$work/server.log" | head -20 >&2
    status=1
fi
exit "$status"
