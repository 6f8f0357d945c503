#!/usr/bin/env bash
# Contract test: schemathesis (PyPI) generates requests from api/openapi.json against a running
# server and checks there is no server error and every response matches its schema. The fresh
# database is first given a pendulum, a drum and a vehicle rig with traces and fits of each, so
# the generated requests reach real objects. Used by .ci/run; by hand: bash .ci/schemathesis.sh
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
# Wait until the server answers (bounded: 60 s), or stop with its log.
up=
for _ in $(seq 600); do
  if curl -sf "127.0.0.1:$port/api/v1/health" >/dev/null; then up=1; break; fi
  kill -0 "$pid" 2>/dev/null || break
  sleep 0.1
done
if [ -z "$up" ] || [ ! -s "$dir/contract.sqlite.admin-token" ]; then
  echo "the server did not start; its log:"; cat "$dir/server.log"; exit 1
fi
token=$(cat "$dir/contract.sqlite.admin-token")
auth=(-H "Authorization: Bearer $token")
api="127.0.0.1:$port/api/v1"

# POST a body to the API; print the answer, or stop with it when the status is not 2xx.
post() { # path content-type body-file
  local status
  status=$(curl -s -o "$dir/answer.json" -w '%{http_code}' "${auth[@]}" -X POST "$api$1" \
    -H "content-type: $2" --data-binary "@$3")
  if [ "${status:0:1}" != 2 ]; then
    echo "setup: POST $1 answered $status:"; cat "$dir/answer.json"; echo; exit 1
  fi
  cat "$dir/answer.json"
}
json() { printf '%s' "$2" >"$dir/$1.json"; echo "$dir/$1.json"; }
# The first number after "key": in JSON text.
field() { grep -o "\"$1\":[0-9]*" | head -n1 | cut -d: -f2; }

# Every kind of object, so the generated requests find real ids and every response schema
# (pendulum and coast-down fit reports, calibrations, histories) is exercised: a pendulum
# trace with its fit, the four-run drum design with its joint fit and the skim calibration,
# a vehicle's runs in both directions with their fit, and an external result.
post /tyres application/json "$(json tyre-t1 '{"tyre_id":"T1","class":"C3","load_index":156}')" >/dev/null
post /tyres application/json "$(json tyre-trk '{"tyre_id":"TRK-0042","class":"C3","load_index":156}')" >/dev/null
post /tyres application/json "$(json tyre-car '{"tyre_id":"CAR-1","class":"C1"}')" >/dev/null
post /rigs application/json "$(json rig-p1 '{"rig_id":"P1","kind":"pendulum","mass_kg":8000,"cg_offset_m":0.25,"inertia_cm_kg_m2":800,"rolling_radius_m":0.52,"test_tyres":2}')" >/dev/null
post /rigs application/json "$(json rig-drum '{"rig_id":"drum-2m","kind":"drum","drum_radius_m":1.0,"drum_inertia_kg_m2":1000}')" >/dev/null
post /rigs application/json "$(json rig-car '{"rig_id":"car","kind":"vehicle","mass_kg":1600,"rotating_mass_kg":48}')" >/dev/null

# Pendulum: the simulator's reference run; with the contact patch it gets its default fit.
"$bin" simulate-pendulum --seed 1 >"$dir/pendulum.csv"
fit=$(post "/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22" text/csv "$dir/pendulum.csv" | field fit_id)
[ -n "$fit" ] || { echo "setup: the pendulum upload got no default fit"; exit 1; }

# Drum: the four-run design (for TRK-0042 on drum-2m), fitted jointly; the skim run calibrates.
"$bin" simulate-drum-set --dir "$dir/drum" --seed 1 >/dev/null
drum_ids=()
for run in "$dir"/drum/run-*.json; do
  drum_ids+=("$(post /traces application/json "$run" | field trace_id)")
done
ids=$(IFS=,; echo "${drum_ids[*]}")
post /fits application/json "$(json drum-fit "{\"trace_ids\":[$ids],\"model\":\"drum_coastdown\",\"options\":{\"transient\":true}}")" >/dev/null
post /rigs/drum-2m/parasitic-calibration application/json "$(json skim "{\"trace_ids\":[${drum_ids[3]}]}")" >/dev/null

# Vehicle: 80 → 15 mph under F = 130 + 1.5 v + 0.4 v² N on 1648 kg, sampled at 10 Hz with a
# little (seeded) speed noise, two runs each way, then their joint fit.
vehicle_ids=()
for run in 1 2 3 4; do
  awk -v seed="$run" 'BEGIN {
    srand(seed); m = 1648; v = 80 * 0.44704; t = 0; print "t_s,speed_m_s"
    while (v > 15 * 0.44704) {
      printf "%.1f,%.6f\n", t, v + 0.02 * (rand() - 0.5)
      for (k = 0; k < 100; k++) v -= 0.001 * (130 + 1.5 * v + 0.4 * v * v) / m
      t += 0.1
    }
  }' >"$dir/vehicle-$run.csv"
  direction=$([ $((run % 2)) = 1 ] && echo east || echo west)
  vehicle_ids+=("$(post "/traces?kind=coastdown&tyre_id=CAR-1&rig_id=car&direction=$direction" text/csv "$dir/vehicle-$run.csv" | field trace_id)")
done
ids=$(IFS=,; echo "${vehicle_ids[*]}")
post /fits application/json "$(json vehicle-fit "{\"trace_ids\":[$ids]}")" >/dev/null

# An external result beside the fits in T1's history.
post /results application/json "$(json result '{"tyre_id":"T1","method":"drum_coastdown","cr":0.0053,"cr_std_error":0.00005,"source_system":"drum 2","measured_at":"2026-03-01"}')" >/dev/null

st run api/openapi.json --url "http://127.0.0.1:$port" "${auth[@]}" \
  --checks not_a_server_error,response_schema_conformance,status_code_conformance,content_type_conformance \
  --max-examples "${RRLAB_CONTRACT_EXAMPLES:-25}" --request-timeout 30 --generation-deterministic
