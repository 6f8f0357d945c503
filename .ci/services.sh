# Services for the PostgreSQL and S3 tests: a throwaway PostgreSQL server and an S3 endpoint
# (moto), both on 127.0.0.1 on free ports, in one temporary directory. Source it (bash):
#
#     source .ci/services.sh
#
# It exports RRLAB_TEST_POSTGRES_URL, RRLAB_TEST_S3_ENDPOINT, RRLAB_TEST_S3_BUCKET, the AWS_*
# variables the S3 client reads, and RRLAB_REQUIRE_POSTGRES=1 / RRLAB_REQUIRE_S3=1 (so a test
# that cannot reach them fails instead of skipping), and registers an EXIT trap that stops both
# services and removes the directory when the shell that sourced it exits, success or failure.
# `rrlab_services_stop` stops them earlier. `.ci/run` sources it before `cargo test`.
#
# Needs PostgreSQL's server binaries (Debian: /usr/lib/postgresql/<version>/bin, or set
# RRLAB_PG_BIN), python3 and pip with PyPI reachable (moto[server] is installed into a venv in
# the temporary directory, or with `pip --target` where python3 has no venv module). As root
# the server runs as the `postgres` user; otherwise as the current user.

rrlab_services_log() { echo "== services: $*" >&2; }

# Stops what rrlab_services_start started and removes its directory. Safe to call twice.
rrlab_services_stop() {
  if [ -n "${RRLAB_SERVICES_MOTO_PID:-}" ]; then
    kill "$RRLAB_SERVICES_MOTO_PID" 2>/dev/null || true
    wait "$RRLAB_SERVICES_MOTO_PID" 2>/dev/null || true
    RRLAB_SERVICES_MOTO_PID=
  fi
  if [ -n "${RRLAB_SERVICES_PGDATA:-}" ] && [ -f "$RRLAB_SERVICES_PGDATA/postmaster.pid" ]; then
    rrlab_services_as_pg "$RRLAB_SERVICES_PG_BIN/pg_ctl" -D "$RRLAB_SERVICES_PGDATA" \
      stop -m fast -w >/dev/null 2>&1 || true
  fi
  RRLAB_SERVICES_PGDATA=
  if [ -n "${RRLAB_SERVICES_DIR:-}" ] && [ -d "$RRLAB_SERVICES_DIR" ]; then
    rm -rf "$RRLAB_SERVICES_DIR"
  fi
  RRLAB_SERVICES_DIR=
}

# Runs a command as the user that owns the PostgreSQL data directory.
rrlab_services_as_pg() {
  if [ "$(id -u)" = 0 ]; then
    (cd / && runuser -u postgres -- "$@")
  else
    "$@"
  fi
}

rrlab_services_free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

rrlab_services_start() {
  local pg_bin dir pgdata pg_port moto_port python i
  pg_bin="${RRLAB_PG_BIN:-}"
  if [ -z "$pg_bin" ]; then
    pg_bin="$(ls -d /usr/lib/postgresql/*/bin 2>/dev/null | sort -V | tail -n 1)"
  fi
  if [ -z "$pg_bin" ] || [ ! -x "$pg_bin/initdb" ]; then
    rrlab_services_log "no PostgreSQL server binaries (set RRLAB_PG_BIN to the directory of initdb)"
    return 1
  fi
  RRLAB_SERVICES_PG_BIN="$pg_bin"

  dir="$(mktemp -d "${TMPDIR:-/tmp}/rrlab-services.XXXXXX")" || return 1
  RRLAB_SERVICES_DIR="$dir"
  trap rrlab_services_stop EXIT
  # The postgres user must reach its data directory inside.
  chmod 0755 "$dir" || return 1

  # PostgreSQL: trust auth (local TCP only), no fsync: a throwaway server.
  # RRLAB_SERVICES_PG_DURABLE=1 keeps PostgreSQL's durable defaults (fsync, synchronous
  # commit), for benchmarks that compare it with SQLite's synchronous=FULL.
  pg_speed="-c fsync=off -c synchronous_commit=off -c full_page_writes=off"
  if [ "${RRLAB_SERVICES_PG_DURABLE:-0}" = 1 ]; then
    pg_speed=""
  fi
  pgdata="$dir/pg/data"
  mkdir -p "$dir/pg" || return 1
  if [ "$(id -u)" = 0 ]; then
    chown postgres:postgres "$dir/pg" || return 1
  fi
  rrlab_services_log "initdb ($pg_bin)"
  rrlab_services_as_pg "$pg_bin/initdb" -D "$pgdata" -U postgres --auth=trust \
    --encoding=UTF8 --no-locale --no-sync >"$dir/initdb.log" 2>&1 || {
    cat "$dir/initdb.log" >&2
    return 1
  }
  RRLAB_SERVICES_PGDATA="$pgdata"
  pg_port="$(rrlab_services_free_port)" || return 1
  rrlab_services_as_pg "$pg_bin/pg_ctl" -D "$pgdata" -l "$dir/pg/server.log" -w -t 60 \
    -o "-c listen_addresses=127.0.0.1 -p $pg_port -c unix_socket_directories=$dir/pg $pg_speed" \
    start >/dev/null || {
    cat "$dir/pg/server.log" >&2
    return 1
  }
  for i in $(seq 1 100); do
    if "$pg_bin/pg_isready" -q -h 127.0.0.1 -p "$pg_port" -U postgres; then
      break
    fi
    if [ "$i" = 100 ]; then
      rrlab_services_log "PostgreSQL did not accept connections on 127.0.0.1:$pg_port"
      cat "$dir/pg/server.log" >&2
      return 1
    fi
    sleep 0.1
  done
  export RRLAB_TEST_POSTGRES_URL="postgres://postgres@127.0.0.1:$pg_port/postgres"
  rrlab_services_log "PostgreSQL $("$pg_bin/postgres" --version | awk '{print $3}') at $RRLAB_TEST_POSTGRES_URL"

  # S3: moto's server, with the bucket the tests share (each test under a prefix of its own).
  rrlab_services_log "installing moto[server] (pip, quietly)"
  local pip_quiet=(-q --disable-pip-version-check --root-user-action=ignore)
  # moto's own path, for moto alone: the shell's PYTHONPATH stays as it was.
  local pypath="${PYTHONPATH:-}"
  if python3 -m venv "$dir/venv" >/dev/null 2>&1; then
    python="$dir/venv/bin/python"
    "$python" -m pip install "${pip_quiet[@]}" 'moto[server]' || return 1
  else
    # No venv module (Debian without python3-venv): --target, which PEP 668 allows.
    python=python3
    python3 -m pip install "${pip_quiet[@]}" --target "$dir/pylib" 'moto[server]' || return 1
    pypath="$dir/pylib${PYTHONPATH:+:$PYTHONPATH}"
  fi
  moto_port="$(rrlab_services_free_port)" || return 1
  PYTHONPATH="$pypath" "$python" -m moto.server -H 127.0.0.1 -p "$moto_port" >"$dir/moto.log" 2>&1 &
  RRLAB_SERVICES_MOTO_PID=$!
  export RRLAB_TEST_S3_ENDPOINT="http://127.0.0.1:$moto_port"
  export RRLAB_TEST_S3_BUCKET=rrlab-test
  export AWS_ACCESS_KEY_ID=test
  export AWS_SECRET_ACCESS_KEY=test
  export AWS_REGION=us-east-1
  export AWS_ALLOW_HTTP=true
  # Waits for the server (60 s at most), then creates the bucket.
  PYTHONPATH="$pypath" "$python" - "$RRLAB_TEST_S3_ENDPOINT" "$RRLAB_TEST_S3_BUCKET" <<'PY' || {
import sys, time
import boto3, botocore.exceptions
endpoint, bucket = sys.argv[1], sys.argv[2]
s3 = boto3.client("s3", endpoint_url=endpoint, region_name="us-east-1",
                  aws_access_key_id="test", aws_secret_access_key="test")
deadline = time.monotonic() + 60
while True:
    try:
        s3.create_bucket(Bucket=bucket)
        break
    except botocore.exceptions.EndpointConnectionError:
        if time.monotonic() > deadline:
            sys.exit(f"moto did not answer at {endpoint} within 60 s")
        time.sleep(0.1)
PY
    cat "$dir/moto.log" >&2
    return 1
  }
  rrlab_services_log "S3 (moto) at $RRLAB_TEST_S3_ENDPOINT, bucket $RRLAB_TEST_S3_BUCKET"

  export RRLAB_REQUIRE_POSTGRES=1
  export RRLAB_REQUIRE_S3=1
}

if ! rrlab_services_start; then
  rrlab_services_log "could not start the services"
  rrlab_services_stop
  # `return` when sourced, `exit` when run as a script.
  return 1 2>/dev/null || exit 1
fi
