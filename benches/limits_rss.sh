#!/usr/bin/env bash
# Peak memory of the server under two floods that once exhausted it:
#  1. four parallel 200 MB sign-in posts, sent chunked (no Content-Length to refuse up front);
#  2. FITS (default 24) concurrent fits of one long pendulum trace (ROWS samples, default 1,000,000) on the
#     default two fit workers: the ones waiting for a worker must hold no samples.
# Starts the release server on a fresh database and prints VmHWM (peak RSS) before and after
# each flood, and the statuses the clients got.
#   bash benches/limits_rss.sh
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
dir=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$dir"' EXIT
port=18081
./target/release/rrlab --database "$dir/rss.sqlite" --bind "127.0.0.1:$port" >"$dir/server.log" 2>&1 &
pid=$!
for _ in $(seq 100); do curl -sf "localhost:$port/api/v1/health" >/dev/null && break; sleep 0.1; done
auth="Authorization: Bearer $(cat "$dir/rss.sqlite.admin-token")"
peak() { awk '/VmHWM/ {print $2}' "/proc/$pid/status"; }

head -c $((200 * 1024 * 1024)) /dev/zero | tr '\0' a >"$dir/huge.form"
before=$(peak)
for i in 1 2 3 4; do
  curl -s -o /dev/null -w '%{http_code}\n' -X POST "localhost:$port/signin" \
    -H 'content-type: application/x-www-form-urlencoded' -H 'transfer-encoding: chunked' \
    --data-binary @"$dir/huge.form" >"$dir/signin.$i" 2>/dev/null &
done
wait $(jobs -p | grep -v "^$pid$") 2>/dev/null || true
after=$(peak)
echo "sign-in flood: statuses $(cat "$dir"/signin.* | sort | uniq -c | tr -s ' ' | tr '\n' ';')"
echo "  peak RSS before: ${before} KiB; after: ${after} KiB (+$(((after - before) / 1024)) MiB for 800 MB sent)"

curl -sf -X POST "localhost:$port/api/v1/tyres" -H "$auth" -H 'content-type: application/json' -d '{"tyre_id":"T1","class":"C3"}' >/dev/null
curl -sf -X POST "localhost:$port/api/v1/rigs" -H "$auth" -H 'content-type: application/json' \
  -d '{"rig_id":"P1","kind":"pendulum","mass_kg":8000,"cg_offset_m":0.25,"inertia_cm_kg_m2":800,"rolling_radius_m":0.52,"test_tyres":2}' >/dev/null
rows=${ROWS:-1000000}
python3 - "$dir/big.csv" "$rows" <<'PY'
import math, sys
n = int(sys.argv[2])
dt = 120.0 / n
with open(sys.argv[1], "w") as f:
    f.write("t_s,angle_rad\n")
    for i in range(n):
        t = i * dt
        f.write(f"{t:.7f},{0.6 * math.exp(-0.02 * t) * math.cos(2 * math.pi * t / 1.8):.8f}\n")
PY
trace=$(curl -sf -X POST -H "$auth" "localhost:$port/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1" \
  -H 'content-type: text/csv' --data-binary @"$dir/big.csv" | python3 -c 'import json,sys; print(json.load(sys.stdin)["trace"]["trace_id"])')
before=$(peak)
start=$(date +%s.%N)
for i in $(seq "${FITS:-24}"); do
  curl -s -o /dev/null -w '%{http_code} (%{size_download} B)\n' -X POST "localhost:$port/api/v1/fits" -H "$auth" \
    -H 'content-type: application/json' -d "{\"trace_ids\": [$trace], \"options\": {\"contact_patch_m\": 0.22}}" >"$dir/fit.$i" &
done
wait $(jobs -p | grep -v "^$pid$") 2>/dev/null || true
end=$(date +%s.%N)
after=$(peak)
echo "${FITS:-24} concurrent fits of a ${rows}-sample trace: statuses $(cat "$dir"/fit.* | sort | uniq -c | tr -s ' ' | tr '\n' ';') in $(awk "BEGIN {printf \"%.1f\", $end - $start}") s"
echo "  peak RSS before: ${before} KiB; after: ${after} KiB (+$(((after - before) / 1024)) MiB; the samples are $((rows * 16 / 1024 / 1024)) MiB)"
echo "  resident once the fits are done: $(awk '/VmRSS/ {print $2}' "/proc/$pid/status") KiB"
