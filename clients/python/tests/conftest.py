"""Fixtures: the real rrlab server binary on a free port with a fresh SQLite database."""

from __future__ import annotations

import os
import socket
import subprocess
import time
import uuid
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import httpx
import pytest
from faultproxy import FaultProxy

from rrlab_client import Client

REPO = Path(__file__).resolve().parents[3]
PENDULUM_CSV = REPO / "examples" / "pendulum.csv"

#: The rig of the README's curl examples (the simulated trace's rig).
PENDULUM_RIG: dict[str, Any] = {
    "name": "Pendulum hall B",
    "mass_kg": 8000,
    "cg_offset_m": 0.25,
    "inertia_cm_kg_m2": 800,
    "rolling_radius_m": 0.52,
    "test_tyres": 2,
}
RIG_ID = "pendulum-B"


@dataclass
class Server:
    """A running server: where it listens, its database and its first-start admin token."""

    binary: Path
    database: Path
    host: str
    port: int
    admin_token: str
    log: Path

    @property
    def url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def create_token(self, role: str, name: str) -> str:
        """A new token made with the binary's own `token create` (the server keeps running)."""
        done = subprocess.run(
            [str(self.binary), "token", "create", "--role", role, "--name", name,
             "--database", str(self.database)],
            capture_output=True, text=True, timeout=30, check=True,
        )
        return done.stdout.strip().splitlines()[-1]

    def client(self, token: str | None = None, *, url: str | None = None, **kwargs: object) -> Client:
        """A client of this server (short back-off so that retried tests stay quick)."""
        kwargs.setdefault("backoff", 0.05)
        return Client(url or self.url, token or self.admin_token, timeout=30.0, **kwargs)  # type: ignore[arg-type]


def _binary() -> Path:
    given = os.environ.get("RRLAB_BIN")
    path = Path(given) if given else REPO / "target" / "debug" / "rrlab"
    path = path.resolve()
    if not path.is_file() or not os.access(path, os.X_OK):
        pytest.fail(
            f"no rrlab server binary at {path}: build it (cargo build) or set RRLAB_BIN",
            pytrace=False,
        )
    return path


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


@pytest.fixture(scope="session")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    """Start the server binary, wait for /api/v1/health to answer 200, stop it at the end."""
    binary = _binary()
    folder = tmp_path_factory.mktemp("rrlab")
    database = folder / "t.sqlite"
    log = folder / "server.log"
    port = _free_port()
    with open(log, "wb") as out:
        process = subprocess.Popen(
            [str(binary), "--database", str(database), "--bind", f"127.0.0.1:{port}"],
            stdout=out, stderr=subprocess.STDOUT, cwd=folder,
            env={**os.environ, "RUST_LOG": os.environ.get("RUST_LOG", "warn")},
        )
    try:
        deadline = time.monotonic() + 60
        while True:
            if process.poll() is not None:
                pytest.fail(f"the server exited with {process.returncode}:\n{log.read_text()}", pytrace=False)
            try:
                if httpx.get(f"http://127.0.0.1:{port}/api/v1/health", timeout=2).status_code == 200:
                    break
            except httpx.TransportError:
                pass
            if time.monotonic() > deadline:
                pytest.fail(f"the server did not answer /api/v1/health:\n{log.read_text()}", pytrace=False)
            time.sleep(0.1)
        token = (folder / "t.sqlite.admin-token").read_text().strip()
        yield Server(binary, database, "127.0.0.1", port, token, log)
    finally:
        process.terminate()
        try:
            process.wait(timeout=15)
        except subprocess.TimeoutExpired:
            process.kill()
            process.wait()


@pytest.fixture()
def admin(server: Server) -> Iterator[Client]:
    """A client with the admin token, straight to the server."""
    with server.client() as lab:
        yield lab


@pytest.fixture(scope="session")
def rig(server: Server) -> str:
    """The pendulum rig of the README, registered once."""
    with server.client() as lab:
        stored = lab.register_rig(RIG_ID, kind="pendulum", **PENDULUM_RIG)
    assert stored["rig_id"] == RIG_ID and stored["kind"] == "pendulum"
    return RIG_ID


@pytest.fixture()
def new_tyre(admin: Client, rig: str) -> Callable[[], str]:
    """Register a fresh C3 tyre per call (tests that count what is stored own their tyre)."""

    def make() -> str:
        tyre_id = f"T-{uuid.uuid4().hex[:10]}"
        admin.register_tyre(tyre_id, tyre_class="C3")
        return tyre_id

    return make


@pytest.fixture()
def proxy(server: Server) -> Iterator[Callable[..., FaultProxy]]:
    """Fault-injecting TCP proxies in front of the real server, closed after the test."""
    made: list[FaultProxy] = []

    def make(*faults: str, retry_after: str = "1") -> FaultProxy:
        fault_proxy = FaultProxy((server.host, server.port), faults, retry_after=retry_after)
        made.append(fault_proxy)
        return fault_proxy

    yield make
    for fault_proxy in made:
        fault_proxy.close()
