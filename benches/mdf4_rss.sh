#!/usr/bin/env bash
# Peak memory and wall time of a 200 MB MDF4 upload with its default fit, the file written by
# asammdf (a pendulum run at ~110 kHz: time, angle and ten more f64 channels in one group).
# Starts the release server on a fresh database, uploads once, prints VmHWM (peak RSS) of the
# server before and after and the upload's wall time as curl saw it.
#   RRLAB_FIXTURE_PYTHON=target/fixture-venv/bin/python bash benches/mdf4_rss.sh
# (`source .ci/fixtures.sh` makes that Python.)
set -euo pipefail
cd "$(dirname "$0")/.."
python="${RRLAB_FIXTURE_PYTHON:?set RRLAB_FIXTURE_PYTHON to a Python with asammdf (source .ci/fixtures.sh)}"
cargo build --release --quiet
dir=$(mktemp -d)
trap 'kill "$pid" 2>/dev/null || true; rm -rf "$dir"' EXIT
"$python" - "$dir/big.mf4" <<'PY'
import sys
import numpy as np
from asammdf import MDF, Signal
n = 200_000_000 // 96
t = np.arange(n) / 110_000.0
angle = 0.6 * np.exp(-0.02 * t) * np.cos(2 * np.pi * t / 1.8)
mdf = MDF(version="4.10")
mdf.append([Signal(angle, t, name="Angle", unit="rad")] +
           [Signal(t * k, t, name=f"c{k}", unit="") for k in range(10)], acq_name="Pendulum")
mdf.save(sys.argv[1], overwrite=True)
PY
port=18081
./target/release/rrlab --database "$dir/rss.sqlite" --bind "127.0.0.1:$port" >"$dir/server.log" 2>&1 &
pid=$!
for _ in $(seq 100); do curl -sf "localhost:$port/api/v1/health" >/dev/null && break; sleep 0.1; done
auth="Authorization: Bearer $(cat "$dir/rss.sqlite.admin-token")"
curl -sf -X POST "localhost:$port/api/v1/tyres" -H "$auth" -H 'content-type: application/json' -d '{"tyre_id":"T1","class":"C3"}' >/dev/null
curl -sf -X POST "localhost:$port/api/v1/rigs" -H "$auth" -H 'content-type: application/json' \
  -d '{"rig_id":"P1","kind":"pendulum","mass_kg":8000,"cg_offset_m":0.25,"inertia_cm_kg_m2":800,"rolling_radius_m":0.52,"test_tyres":2}' >/dev/null
size=$(stat -c %s "$dir/big.mf4")
before=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
time_s=$(curl -s -o "$dir/answer.json" -w '%{time_total}' -X POST -H "$auth" \
  "localhost:$port/api/v1/traces?kind=pendulum&tyre_id=T1&rig_id=P1&contact_patch_m=0.22" \
  -H 'content-type: application/octet-stream' --data-binary @"$dir/big.mf4")
after=$(awk '/VmHWM/ {print $2}' "/proc/$pid/status")
grep -q '"fit_id"' "$dir/answer.json" || { echo "upload or fit failed: $(head -c 400 "$dir/answer.json")"; exit 1; }
echo "upload size: $((size / 1024)) KiB"
echo "server peak RSS before upload: ${before} KiB; after: ${after} KiB ($(awk "BEGIN {printf \"%.2f\", $after * 1024 / $size}") x upload size)"
echo "upload with default fit, wall time (curl): ${time_s} s"
