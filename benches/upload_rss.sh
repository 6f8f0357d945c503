#!/usr/bin/env bash
# Peak memory of the server during a 1,000,000-row (about 20 MB) pendulum CSV upload
# (ROWS=10000000 for the 10⁷-row pathological case).
# Starts the release server on a fresh database, uploads once, prints VmHWM (peak RSS) of the
# server process before and after, and the upload's wall time as curl saw it.
#   bash benches/upload_rss.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
dir=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$dir"' EXIT
port=18080
./target/release/rrlab --database "$dir/rss.sqlite" --bind "127.0.0.1:$port" >"$dir/server.log" 2>&1 &
pid=$!
for _ in $(seq 100); do curl -sf "localhost:$port/api/v1/health" >/dev/null && break; sleep 0.1; done
auth="Authorization: Bearer $(cat "$dir/rss.sqlite.admin-token")"
curl -sf -X POST "localhost:$port/api/v1/tyres" -H "$auth" -H 'content-type: application/json' -d '{"tyre_id":"T1","class":"C3"}' >/dev/null
curl -sf -X POST "localhost:$port/api/v1/rigs" -H "$auth" -H 'content-type: application/json' \
  -d '{"rig_id":"P1","kind":"pendulum","mass_kg":8000,"cg_offset_m":0.25,"inertia_cm_kg_m2":800,"rolling_radius_m":0.52,"test_tyres":2}' >/dev/null
python3 - "$dir/big.csv" "${ROWS:-1000000}" <<'PY'
import math, sys
with open(sys.argv[1], "w") as f:
    f.write("t_s,angle_rad\n")
    for i in range(int(sys.argv[2])):
        t = i * 0.001
        f.write(f"{t:.4f},{0.6 * math.exp(-0.02 * t) * math.cos(2 * math.pi * t / 1.8):.8f}\n")
PY
size=$(stat -c %s "$dir/big.csv")
before=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
time_s=$(curl -s -o "$dir/answer.json" -w '%{time_total}' -X POST -H "$auth" \
  "localhost:$port/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1" -H 'content-type: text/csv' --data-binary @"$dir/big.csv")
after=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
grep -q '"trace_id"' "$dir/answer.json" || { echo "upload failed: $(head -c 300 "$dir/answer.json")"; exit 1; }
echo "upload size: $((size / 1024)) KiB"
echo "server peak RSS before upload: ${before} KiB; after: ${after} KiB ($(awk "BEGIN {printf \"%.2f\", $after * 1024 / $size}") x upload size)"
echo "upload wall time (curl): ${time_s} s"
