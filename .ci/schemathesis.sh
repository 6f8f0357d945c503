#!/usr/bin/env bash
# Contract test: schemathesis (PyPI) generates requests from api/openapi.json against a running
# server on a fresh database and checks there is no server error and every response matches its
# schema. Used by .ci/run; also runnable by hand: bash .ci/schemathesis.sh
set -euo pipefail
cd "$(dirname "$0")/.."
command -v st >/dev/null 2>&1 || python3 -m pip install -q schemathesis
cargo build --quiet
bin="${CARGO_TARGET_DIR:-target}/debug/rrlab"
dir=$(mktemp -d)
port=18181
"$bin" --database "$dir/contract.sqlite" --bind "127.0.0.1:$port" >"$dir/server.log" 2>&1 &
pid=$!
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$dir"' EXIT
for _ in $(seq 300); do curl -sf "127.0.0.1:$port/api/v1/health" >/dev/null && break; sleep 0.1; done
if [ ! -s "$dir/contract.sqlite.admin-token" ]; then
  echo "the server did not start; its log:"; cat "$dir/server.log"; exit 1
fi
token=$(cat "$dir/contract.sqlite.admin-token")
auth=(-H "Authorization: Bearer $token")
curl -sf "${auth[@]}" -X POST "127.0.0.1:$port/api/v1/tyres" -H 'content-type: application/json' -d '{"tyre_id":"T1","class":"C3"}' >/dev/null
curl -sf "${auth[@]}" -X POST "127.0.0.1:$port/api/v1/rigs" -H 'content-type: application/json' \
  -d '{"rig_id":"P1","kind":"pendulum","mass_kg":8000,"cg_offset_m":0.25,"inertia_cm_kg_m2":800,"rolling_radius_m":0.52,"test_tyres":2}' >/dev/null
st run api/openapi.json --url "http://127.0.0.1:$port" "${auth[@]}" \
  --checks not_a_server_error,response_schema_conformance,status_code_conformance,content_type_conformance \
  --max-examples "${RRLAB_CONTRACT_EXAMPLES:-25}" --request-timeout 30 --generation-deterministic
