#!/usr/bin/env bash
# CI (sourced by .ci/run): a Python with the lab's reference tools, so the tests can write
# MDF4 files with asammdf and TDMS files with npTDMS and compare rrlab's readers with what those
# tools read back. A venv under target/fixture-venv, pinned versions; nothing they ship is
# committed (npTDMS's own test files, LGPL, are copied from its installed wheel at test time).
# Exports RRLAB_FIXTURE_PYTHON and RRLAB_REQUIRE_FIXTURES=1 (a missing Python fails the tests).
venv="${CARGO_TARGET_DIR:-target}/fixture-venv"
if [ ! -x "$venv/bin/python" ]; then
  echo "== python venv for the reference tools in $venv"
  if ! python3 -m venv "$venv"; then
    rm -rf "$venv"
    apt-get update -qq
    apt-get install -y -qq python3-venv >/dev/null
    python3 -m venv "$venv"
  fi
fi
"$venv/bin/python" -m pip install -q "asammdf==8.8.28" "npTDMS==1.13.0" "numpy==2.4.6"
export RRLAB_FIXTURE_PYTHON="$PWD/$venv/bin/python"
case "$venv" in /*) export RRLAB_FIXTURE_PYTHON="$venv/bin/python" ;; esac
export RRLAB_REQUIRE_FIXTURES=1
