#!/usr/bin/env bash
# CI: the Python client's tests (clients/python) against the real server binary.
# A venv under target/python-venv, the package with its test extra, then pytest.
# RRLAB_BIN names the server binary (default target/debug/rrlab, which `cargo test` builds).
set -euo pipefail
cd "$(dirname "$0")/.."

export RRLAB_BIN="${RRLAB_BIN:-${CARGO_TARGET_DIR:-target}/debug/rrlab}"
PYTHON="${PYTHON:-python3}"
venv=target/python-venv

if [ ! -x "$RRLAB_BIN" ]; then
  echo "python-client: no server binary at $RRLAB_BIN (run cargo build, or set RRLAB_BIN)" >&2
  exit 1
fi

if [ ! -x "$venv/bin/python" ]; then
  echo "== python venv in $venv"
  if ! "$PYTHON" -m venv "$venv"; then
    # Debian's python3 ships venv separately; install it the way .ci/run installs Chromium.
    if command -v apt-get >/dev/null 2>&1; then
      rm -rf "$venv"
      apt-get update -qq
      apt-get install -y -qq python3-venv >/dev/null
      "$PYTHON" -m venv "$venv"
    else
      echo "python-client: '$PYTHON -m venv' failed and there is no apt-get to install it" >&2
      exit 1
    fi
  fi
fi

echo "== pip install ./clients/python[test]"
"$venv/bin/python" -m pip install -q "./clients/python[test]"

echo "== pytest clients/python/tests (server: $RRLAB_BIN)"
"$venv/bin/python" -m pytest -q clients/python/tests
