"""A TCP proxy in front of the real server that breaks chosen connections, and records them.

Each new connection takes the next fault from the list (none left: it is passed through):

- ``drop_response``: forward the request to the server, wait until the server starts its
  answer (the work is then committed), and close both sides: the client sees a connection
  error after the server stored the work, the case an ``Idempotency-Key`` exists for;
- ``busy``: answer ``503`` with ``Retry-After`` without reaching the server;
- ``key_in_use``: answer ``409`` with type ``urn:rrlab:problem:key-in-use``;
- ``conflict``: answer ``409`` with type ``urn:rrlab:problem:conflict`` (not to be retried).

The first request of every connection is recorded in ``seen`` (method, target, headers,
body, and for ``drop_response`` the head of the answer that was lost).
"""

from __future__ import annotations

import json
import socket
import threading
from collections.abc import Iterable
from dataclasses import dataclass

_PROBLEMS = {
    "busy": (503, "Service Unavailable", "busy", "Every fit worker is busy"),
    "key_in_use": (409, "Conflict", "key-in-use", "The Idempotency-Key is in use"),
    "conflict": (409, "Conflict", "conflict", "The id is taken"),
}


@dataclass
class Seen:
    """One request as it reached the proxy."""

    fault: str | None
    method: str
    target: str
    headers: dict[str, str]
    body: bytes
    lost_response_head: str = ""


def _read_until(sock: socket.socket, marker: bytes, buffer: bytes = b"") -> tuple[bytes, bytes]:
    while marker not in buffer:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError("closed before " + repr(marker))
        buffer += chunk
    head, _, rest = buffer.partition(marker)
    return head + marker, rest


def _read_request(sock: socket.socket) -> tuple[bytes, bytes]:
    head, rest = _read_until(sock, b"\r\n\r\n")
    length = 0
    for line in head.decode("latin-1").split("\r\n")[1:]:
        name, _, value = line.partition(":")
        if name.strip().lower() == "content-length":
            length = int(value.strip())
    while len(rest) < length:
        chunk = sock.recv(65536)
        if not chunk:
            raise ConnectionError("closed in the body")
        rest += chunk
    return head, rest[:length]


def _pipe(source: socket.socket, sink: socket.socket) -> None:
    try:
        while chunk := source.recv(65536):
            sink.sendall(chunk)
    except OSError:
        pass
    finally:
        for sock in (source, sink):
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass


class FaultProxy:
    """Listen on a free local port and pass connections to ``upstream``, breaking some."""

    def __init__(self, upstream: tuple[str, int], faults: Iterable[str], *, retry_after: str = "1") -> None:
        self.upstream = upstream
        self.faults = list(faults)
        self.retry_after = retry_after
        self.seen: list[Seen] = []
        self._lock = threading.Lock()
        self._listener = socket.create_server(("127.0.0.1", 0))
        self.url = f"http://127.0.0.1:{self._listener.getsockname()[1]}"
        threading.Thread(target=self._accept, daemon=True).start()

    def close(self) -> None:
        """Stop accepting connections."""
        self._listener.close()

    def _accept(self) -> None:
        while True:
            try:
                client, _ = self._listener.accept()
            except OSError:
                return
            threading.Thread(target=self._serve, args=(client,), daemon=True).start()

    def _serve(self, client: socket.socket) -> None:
        upstream: socket.socket | None = None
        try:
            head, body = _read_request(client)
            lines = head.decode("latin-1").split("\r\n")
            method, target, _ = lines[0].split(" ", 2)
            headers = {}
            for line in lines[1:]:
                if ":" in line:
                    name, _, value = line.partition(":")
                    headers[name.strip().lower()] = value.strip()
            with self._lock:
                fault = self.faults.pop(0) if self.faults else None
                seen = Seen(fault, method, target, headers, body)
                self.seen.append(seen)
            if fault in _PROBLEMS:
                client.sendall(self._problem(fault))
                return
            upstream = socket.create_connection(self.upstream)
            upstream.sendall(head + body)
            if fault == "drop_response":
                lost, _ = _read_until(upstream, b"\r\n\r\n")
                seen.lost_response_head = lost.decode("latin-1")
                return
            if fault is not None:
                raise ValueError(f"unknown fault {fault!r}")
            back = threading.Thread(target=_pipe, args=(upstream, client), daemon=True)
            back.start()
            _pipe(client, upstream)
            back.join(timeout=60)
        except (OSError, ConnectionError):
            pass
        finally:
            for sock in (client, upstream):
                if sock is not None:
                    sock.close()

    def _problem(self, fault: str) -> bytes:
        status, reason, kind, title = _PROBLEMS[fault]
        body = json.dumps(
            {"type": f"urn:rrlab:problem:{kind}", "title": title, "status": status,
             "detail": f"injected by the test proxy ({fault})"}
        ).encode()
        extra = f"retry-after: {self.retry_after}\r\n" if fault == "busy" else ""
        head = (
            f"HTTP/1.1 {status} {reason}\r\ncontent-type: application/problem+json\r\n"
            f"content-length: {len(body)}\r\n{extra}connection: close\r\n\r\n"
        )
        return head.encode() + body
