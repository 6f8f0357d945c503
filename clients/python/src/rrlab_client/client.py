"""The rrlab HTTP client: a thin layer over ``httpx.Client`` with safe retries."""

from __future__ import annotations

import datetime as dt
import email.utils
import os
import random
import time
import uuid
from collections.abc import Mapping, Sequence
from types import TracebackType
from typing import IO, Any, Union
from urllib.parse import quote

import httpx
import pandas as pd

from .errors import PROBLEM_PREFIX, RrlabError
from .history import csv_frame, entries_frame

__all__ = ["Client", "TraceSource", "parameter"]

#: What :meth:`Client.upload_trace` reads: a path, the bytes themselves, or a binary file.
TraceSource = Union[str, "os.PathLike[str]", bytes, bytearray, memoryview, IO[bytes]]

#: Failures on the way where the request may or may not have reached the server.
_TRANSIENT_ERRORS = (httpx.TimeoutException, httpx.NetworkError, httpx.RemoteProtocolError)

_HISTORY_PAGE = 500
_TRACE_PAGE = 500


def parameter(fit: Mapping[str, Any], name: str) -> dict[str, Any]:
    """One fitted parameter (``value``, ``std_error``, ``ci95``, ``unit``) of a fit by name.

    ``fit`` is a fit as :meth:`Client.fit` or :meth:`Client.get_fit` return it, or the
    ``fit`` member of an upload's answer. Raises ``KeyError`` when the fit has no such
    parameter (e.g. ``cr2`` of a fit that could not separate the transient).
    """
    for item in fit["report"]["parameters"]:
        if item["name"] == name:
            return dict(item)
    names = ", ".join(p["name"] for p in fit["report"]["parameters"])
    raise KeyError(f"the fit has no parameter {name!r} (it has: {names})")


def _query_value(value: Any) -> str:
    """A query-string value as the server reads it (UTC instants, plain numbers)."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, dt.datetime):
        moment: dt.datetime = value if value.tzinfo else value.replace(tzinfo=dt.timezone.utc)
        return moment.astimezone(dt.timezone.utc).isoformat().replace("+00:00", "Z")
    if isinstance(value, dt.date):
        day: dt.date = value
        return day.isoformat()
    return str(value)


def _params(values: Mapping[str, Any]) -> dict[str, str]:
    """Query parameters without the ``None`` ones; ``from_`` is sent as ``from``."""
    out: dict[str, str] = {}
    for key, value in values.items():
        if value is None:
            continue
        out["from" if key == "from_" else key] = _query_value(value)
    return out


def _retry_after(response: httpx.Response) -> float | None:
    """Seconds the server asks us to wait (``Retry-After`` as seconds or an HTTP date)."""
    header = response.headers.get("retry-after")
    if header is None:
        return None
    header = header.strip()
    try:
        return max(0.0, float(header))
    except ValueError:
        pass
    try:
        when = email.utils.parsedate_to_datetime(header)
    except (TypeError, ValueError):
        return None
    if when.tzinfo is None:
        when = when.replace(tzinfo=dt.timezone.utc)
    return max(0.0, (when - dt.datetime.now(dt.timezone.utc)).total_seconds())


def _problem_type(response: httpx.Response) -> str | None:
    try:
        body = response.json()
    except ValueError:
        return None
    return body.get("type") if isinstance(body, dict) else None


def _read_source(source: TraceSource) -> bytes:
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source)
    if isinstance(source, (str, os.PathLike)):
        with open(source, "rb") as handle:
            return handle.read()
    data = source.read()
    if not isinstance(data, bytes):
        raise TypeError("upload_trace reads a path, bytes or a file opened in binary mode")
    return data


class Client:
    """A client of one rrlab server.

    ``base_url`` is the server's address (``http://127.0.0.1:8080``; a trailing ``/api/v1``
    is fine) and ``token`` a bearer token (``rrlab_…``). ``timeout`` is in seconds per
    attempt (make it longer than your longest fit: an attempt that times out is abandoned
    and sent again). ``retries`` is how many times a failed request is sent again: on connection
    errors and timeouts, ``503`` (after its ``Retry-After``), ``409 key-in-use`` and other
    ``5xx``, with exponential back-off from ``backoff`` seconds up to ``max_backoff``.
    Requests that create something carry an ``Idempotency-Key`` that every retry repeats,
    so the server stores the work once however often it is sent.

    Use it as a context manager, or call :meth:`close`::

        with Client("http://127.0.0.1:8080", token) as lab:
            print(lab.health())
    """

    def __init__(
        self,
        base_url: str,
        token: str,
        timeout: float | httpx.Timeout = 60.0,
        retries: int = 3,
        *,
        backoff: float = 0.5,
        max_backoff: float = 10.0,
        max_retry_after: float = 120.0,
        transport: httpx.BaseTransport | None = None,
    ) -> None:
        if retries < 0:
            raise ValueError("retries must be 0 or more")
        root = base_url.rstrip("/")
        if not root.endswith("/api/v1"):
            root += "/api/v1"
        self.base_url = root
        self.retries = retries
        self.backoff = backoff
        self.max_backoff = max_backoff
        self.max_retry_after = max_retry_after
        self._http = httpx.Client(
            base_url=root + "/",
            headers={"Authorization": f"Bearer {token}", "User-Agent": "rrlab-client/0.1"},
            timeout=timeout,
            transport=transport,
        )

    # -- lifecycle ---------------------------------------------------------------------

    def close(self) -> None:
        """Close the connections."""
        self._http.close()

    def __enter__(self) -> Client:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # -- the one way a request is sent -------------------------------------------------

    def _delay(self, attempt: int) -> float:
        """Back-off before retry ``attempt`` (0-based): exponential, bounded, with jitter."""
        ceiling = min(self.max_backoff, self.backoff * (2.0**attempt))
        return ceiling * (0.5 + random.random() / 2)

    def _retryable(self, response: httpx.Response) -> bool:
        if response.status_code >= 500:
            return True
        return response.status_code == 409 and _problem_type(response) == PROBLEM_PREFIX + "key-in-use"

    def _request(
        self,
        method: str,
        path: str,
        *,
        params: Mapping[str, str] | None = None,
        json: Any = None,
        content: bytes | None = None,
        headers: Mapping[str, str] | None = None,
    ) -> httpx.Response:
        """Send one request, retrying the very same request (headers, key, body) when safe."""
        request = self._http.build_request(
            method, path, params=params, json=json, content=content, headers=headers
        )
        attempt = 0
        while True:
            try:
                response = self._http.send(request)
            except _TRANSIENT_ERRORS:
                if attempt >= self.retries:
                    raise
                time.sleep(self._delay(attempt))
                attempt += 1
                continue
            if response.is_success:
                return response
            if attempt >= self.retries or not self._retryable(response):
                raise RrlabError.from_response(response)
            wait = _retry_after(response)
            delay = self._delay(attempt) if wait is None else min(wait, self.max_retry_after)
            response.close()
            time.sleep(delay)
            attempt += 1

    def _create(
        self,
        path: str,
        *,
        idempotency_key: str | None,
        params: Mapping[str, str] | None = None,
        json: Any = None,
        content: bytes | None = None,
        content_type: str | None = None,
    ) -> Any:
        """POST something new with an ``Idempotency-Key`` (made here unless given)."""
        headers = {"Idempotency-Key": idempotency_key or str(uuid.uuid4())}
        if content_type is not None:
            headers["Content-Type"] = content_type
        response = self._request(
            "POST", path, params=params, json=json, content=content, headers=headers
        )
        return response.json()

    def _get(self, path: str, params: Mapping[str, str] | None = None) -> Any:
        return self._request("GET", path, params=params).json()

    # -- routes --------------------------------------------------------------------------

    def health(self) -> dict[str, Any]:
        """The server's health: ``status``, ``version``, ``database`` (``sqlite`` or
        ``postgresql``), ``database_version``, and ``sqlite_version`` on SQLite."""
        result: dict[str, Any] = self._get("health")
        return result

    def register_tyre(
        self, tyre_id: str, *, tyre_class: str, idempotency_key: str | None = None, **fields: Any
    ) -> dict[str, Any]:
        """Register a tyre; ``fields`` are ``designation``, ``load_index``, ``manufacturer``, ``model``.

        Answers the stored tyre. A ``tyre_id`` that is taken raises ``RrlabError`` (409
        ``conflict``), also when a retry finds the tyre its own lost first attempt made.
        """
        body = {"tyre_id": tyre_id, "class": tyre_class, **fields}
        result: dict[str, Any] = self._create("tyres", idempotency_key=idempotency_key, json=body)
        return result

    def get_tyre(self, tyre_id: str) -> dict[str, Any]:
        """A registered tyre by id (``RrlabError`` 404 when there is none)."""
        result: dict[str, Any] = self._get(f"tyres/{quote(tyre_id, safe='')}")
        return result

    def register_rig(
        self, rig_id: str, *, kind: str, idempotency_key: str | None = None, **fields: Any
    ) -> dict[str, Any]:
        """Register a rig (admin): ``kind`` is ``pendulum``, ``drum`` or ``vehicle``.

        ``fields`` are the kind's calibration values and an optional ``name``, e.g. a
        pendulum's ``mass_kg``, ``cg_offset_m``, ``inertia_cm_kg_m2``, ``rolling_radius_m``,
        ``test_tyres``, or a drum's ``drum_radius_m`` and ``drum_inertia_kg_m2``.
        """
        body = {"rig_id": rig_id, "kind": kind, **fields}
        result: dict[str, Any] = self._create("rigs", idempotency_key=idempotency_key, json=body)
        return result

    def upload_trace(
        self,
        path_or_bytes: TraceSource,
        *,
        kind: str,
        tyre_id: str,
        rig_id: str,
        idempotency_key: str | None = None,
        **metadata: Any,
    ) -> dict[str, Any]:
        """Upload a CSV trace, its metadata as query parameters.

        ``kind`` is ``pendulum`` or ``coastdown``; ``metadata`` are the trace's conditions
        (``contact_patch_m``, ``load_n``, ``pressure_kpa``, ``ambient_c``,
        ``tyre_inertia_kg_m2``, ``tyre_rolling_radius_m``, ``t_since_warmup_s``,
        ``direction``, ``operator``, ``notes``; ``None`` values are left out).

        Answers ``{"trace": …, "fit": … or None, "fit_problems": […]}``: a pendulum trace
        with ``contact_patch_m`` gets its default fit at once. The upload is sent with one
        ``Idempotency-Key`` (``idempotency_key``, or a new UUID) on every attempt, so a
        retried upload is stored once. A refused upload raises :class:`RrlabError` whose
        ``errors`` name each bad line and column.
        """
        params = _params({"kind": kind, "tyre_id": tyre_id, "rig_id": rig_id, **metadata})
        result: dict[str, Any] = self._create(
            "traces",
            idempotency_key=idempotency_key,
            params=params,
            content=_read_source(path_or_bytes),
            content_type="text/csv",
        )
        return result

    def fit(
        self,
        trace_ids: int | Sequence[int],
        *,
        model: str | None = None,
        options: Mapping[str, Any] | None = None,
        idempotency_key: str | None = None,
    ) -> dict[str, Any]:
        """Fit stored traces (all of one tyre on one rig) and answer the stored fit.

        ``model`` is ``pendulum``, ``drum_coastdown`` or ``vehicle_coastdown`` (default:
        the one the traces call for); ``options`` the model's options. Sent with one
        ``Idempotency-Key`` on every attempt, so a retry never makes a second fit. A fit
        the data cannot support raises :class:`RrlabError` (422 ``fit-refused``).
        """
        ids = [trace_ids] if isinstance(trace_ids, int) else [int(t) for t in trace_ids]
        body: dict[str, Any] = {"trace_ids": ids}
        if model is not None:
            body["model"] = model
        if options is not None:
            body["options"] = dict(options)
        result: dict[str, Any] = self._create("fits", idempotency_key=idempotency_key, json=body)
        return result

    def queue_fits(
        self,
        *,
        tyre_id: str | None = None,
        fits: Sequence[Mapping[str, Any]] | None = None,
        model: str | None = None,
        options: Mapping[str, Any] | None = None,
        idempotency_key: str | None = None,
    ) -> dict[str, Any]:
        """Queue a batch of fits as a job and answer the job at once (``202``).

        Give either ``tyre_id`` (every stored trace of the tyre, each fitted on its own with
        ``model`` and ``options``) or ``fits`` (fit requests, each ``{"trace_ids": […],
        "model": …, "options": {…}}``). Follow it with :meth:`get_job` or
        :meth:`wait_for_job`. Sent with one ``Idempotency-Key`` on every attempt, so a retry
        never queues a second job.
        """
        if (tyre_id is None) == (fits is None):
            raise ValueError("give either tyre_id or fits")
        body: dict[str, Any]
        if fits is not None:
            body = {"fits": [dict(f) for f in fits]}
        else:
            body = {"tyre_id": tyre_id}
            if model is not None:
                body["model"] = model
            if options is not None:
                body["options"] = dict(options)
        result: dict[str, Any] = self._create("jobs", idempotency_key=idempotency_key, json=body)
        return result

    def get_job(self, job_id: int) -> dict[str, Any]:
        """A queued job: ``state``, ``done`` of ``total``, ``eta_s``, and each fit request's
        outcome in ``items`` (its ``fit_id``, or the ``problem`` that refused it)."""
        result: dict[str, Any] = self._get(f"jobs/{int(job_id)}")
        return result

    def wait_for_job(
        self, job_id: int, *, timeout_s: float = 600.0, poll_s: float = 0.5
    ) -> dict[str, Any]:
        """Poll a job until it is ``done`` or ``failed`` and answer it; ``TimeoutError``
        after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            job = self.get_job(job_id)
            if job["state"] in ("done", "failed"):
                return job
            if time.monotonic() >= deadline:
                raise TimeoutError(f"job {job_id} is {job['state']} after {timeout_s} s")
            time.sleep(poll_s)

    def get_fit(self, fit_id: int) -> dict[str, Any]:
        """A stored fit by id: parameters with SE and intervals, diagnostics, warnings, standards."""
        result: dict[str, Any] = self._get(f"fits/{int(fit_id)}")
        return result

    def get_trace(self, trace_id: int) -> dict[str, Any]:
        """A stored trace's summary and conditions."""
        result: dict[str, Any] = self._get(f"traces/{int(trace_id)}")
        return result

    def traces(
        self, *, tyre_id: str | None = None, kind: str | None = None, limit: int | None = None
    ) -> list[dict[str, Any]]:
        """Trace summaries, newest first, optionally of one tyre and/or kind.

        Follows the pages until every trace is read, or ``limit`` of them.
        """
        items: list[dict[str, Any]] = []
        after: int | None = None
        while limit is None or len(items) < limit:
            page_size = _TRACE_PAGE if limit is None else min(_TRACE_PAGE, limit - len(items))
            params = _params({"tyre_id": tyre_id, "kind": kind, "limit": page_size, "after": after})
            page = self._get("traces", params)
            items.extend(page["items"])
            after = page.get("next_after")
            if after is None or not page["items"]:
                break
        return items

    def history(
        self, tyre_id: str, *, format: str = "json", **filters: Any
    ) -> pd.DataFrame:
        """A tyre's history (every fit and external result, newest first) as a DataFrame.

        ``filters`` are the server's: ``model``, ``rig_id``, ``from_`` (or ``**{"from": …}``),
        ``to`` (dates, datetimes or ISO strings; UTC), ``load_min_n``, ``load_max_n``,
        ``pressure_min_kpa``, ``pressure_max_kpa``. Every page is read unless ``limit`` or
        ``offset`` is given. ``format`` picks the form read, ``"json"`` or ``"csv"``; both
        give the same columns (see :mod:`rrlab_client.history`), with ``measured_at`` as UTC
        datetimes. From JSON, ``frame.attrs`` also holds the ``tyre``, the per-method
        ``summaries`` and the ``total``.
        """
        if format not in ("json", "csv"):
            raise ValueError("format is 'json' or 'csv'")
        path = f"tyres/{quote(tyre_id, safe='')}/history"
        one_page = "limit" in filters or "offset" in filters
        offset = int(filters.pop("offset", 0) or 0)
        limit = filters.pop("limit", None)
        page_size = int(limit) if limit is not None else _HISTORY_PAGE
        frames: list[pd.DataFrame] = []
        attrs: dict[str, Any] = {}
        while True:
            params = _params({**filters, "format": format, "limit": page_size, "offset": offset})
            if format == "csv":
                frame = csv_frame(self._request("GET", path, params=params).text)
                frames.append(frame)
                more = len(frame) == page_size
            else:
                page = self._get(path, params)
                frames.append(entries_frame(page["entries"]))
                attrs = {"tyre": page["tyre"], "summaries": page["summaries"], "total": page["total"]}
                more = page.get("next_offset") is not None
                if more:
                    offset = int(page["next_offset"])
            if one_page or not more:
                break
            if format == "csv":
                offset += page_size
        filled = [f for f in frames if len(f)] or frames[:1]
        frame = filled[0] if len(filled) == 1 else pd.concat(filled, ignore_index=True)
        frame.attrs.update(attrs)
        return frame
