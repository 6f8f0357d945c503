"""The client against the real server: round trip, idempotent retries, errors, roles."""

from __future__ import annotations

import datetime as dt
import hashlib
import socket
import time
import uuid
from collections.abc import Callable
from typing import Any

import httpx
import pandas as pd
import pytest
from conftest import PENDULUM_CSV, PENDULUM_RIG, RIG_ID, Server
from faultproxy import FaultProxy

from rrlab_client import HISTORY_COLUMNS, Client, RrlabError, parameter

BAD_CSV = b"t_s,angle_rad\n0,0.5\n0.01,0.49\n0.02,0.47\n0.03,0.44\n0.04,0.41\n0.05,oops\n"


def upload_pendulum(lab: Client, tyre_id: str, **kwargs: Any) -> dict[str, Any]:
    return lab.upload_trace(
        PENDULUM_CSV, kind="pendulum", tyre_id=tyre_id, rig_id=RIG_ID,
        contact_patch_m=0.22, pressure_kpa=850, **kwargs,
    )


def test_register_upload_fit_and_history(admin: Client, rig: str) -> None:
    tyre = admin.register_tyre("T1", tyre_class="C3")
    assert (tyre["tyre_id"], tyre["class"]) == ("T1", "C3")

    up = upload_pendulum(admin, "T1", operator="ana")
    trace = up["trace"]
    assert trace["sample_count"] == 9284
    assert trace["raw_sha256"] == hashlib.sha256(PENDULUM_CSV.read_bytes()).hexdigest()
    assert up["fit"] is not None, up.get("fit_problems")
    default_cr1 = parameter(up["fit"], "cr1")
    assert default_cr1["value"] == pytest.approx(0.005, abs=5e-6)

    fit = admin.fit([trace["trace_id"]], model="pendulum", options={"contact_patch_m": 0.22})
    assert fit["fit_id"] != up["fit"]["fit_id"]
    assert fit["trace_ids"] == [trace["trace_id"]]
    cr1, cr2 = parameter(fit, "cr1"), parameter(fit, "cr2")
    assert cr1["value"] == pytest.approx(0.005, abs=5e-6)  # the simulated truth
    assert 0 < cr1["std_error"] < 1e-5
    assert cr2["value"] == pytest.approx(0.004, abs=5e-6)
    assert admin.get_fit(fit["fit_id"])["report"]["parameters"] == fit["report"]["parameters"]
    with pytest.raises(KeyError, match="cr_combined"):
        parameter(fit, "cr_combined")

    history = admin.history("T1")
    assert list(history.columns) == HISTORY_COLUMNS
    assert list(history["fit_id"]) == [fit["fit_id"], up["fit"]["fit_id"]]  # newest first
    assert str(history["measured_at"].dt.tz) == "UTC"
    assert history["measured_at"].iloc[0] == pd.Timestamp(trace["uploaded_at"])
    assert (history["source"] == "fit").all() and not history["external"].any()
    assert (history["method"] == "pendulum").all()
    assert (history["steady_coefficient"] == "cr1").all()
    assert (history["transient_term"] == "cr2").all()
    assert history["cr_steady"].iloc[0] == pytest.approx(cr1["value"], rel=1e-12)
    assert history["cr_steady_se"].iloc[0] == pytest.approx(cr1["std_error"], rel=1e-12)
    assert history["cr_steady_n_per_kn"].iloc[0] == pytest.approx(5.0, abs=0.01)
    assert history["transient"].iloc[0] == pytest.approx(cr2["value"], rel=1e-12)
    assert list(history["pressure_kpa"]) == [850.0, 850.0]
    assert history["trace_ids"].tolist() == [[trace["trace_id"]]] * 2
    assert history["rig_id"].tolist() == [RIG_ID] * 2
    assert history["warnings"].tolist() == [[], []]
    assert history.attrs["total"] == 2
    (summary,) = history.attrs["summaries"]
    assert summary["method"] == "pendulum" and summary["n_runs"] == 1  # one run, fitted twice

    # The CSV form gives the same frame; a page is one page; filters reach the server.
    from_csv = admin.history("T1", format="csv")
    pd.testing.assert_frame_equal(from_csv, history, check_exact=False, rtol=1e-12)
    assert admin.history("T1", limit=1)["fit_id"].tolist() == [fit["fit_id"]]
    assert admin.history("T1", limit=1, offset=1, format="csv")["fit_id"].tolist() == [up["fit"]["fit_id"]]
    tomorrow = dt.datetime.now(dt.timezone.utc) + dt.timedelta(days=1)
    for form in ("json", "csv"):
        empty = admin.history("T1", from_=tomorrow, format=form)
        assert empty.empty and list(empty.columns) == HISTORY_COLUMNS
    assert len(admin.history("T1", model="drum_coastdown")) == 0
    assert len(admin.history("T1", to=dt.date.today() + dt.timedelta(days=1))) == 2


def test_same_key_twice_stores_one_trace(admin: Client, new_tyre: Callable[[], str]) -> None:
    tyre_id = new_tyre()
    key = f"bench-B-{uuid.uuid4()}"
    first = upload_pendulum(admin, tyre_id, idempotency_key=key)
    again = upload_pendulum(admin, tyre_id, idempotency_key=key)
    assert again["trace"]["trace_id"] == first["trace"]["trace_id"]
    assert again["fit"]["fit_id"] == first["fit"]["fit_id"]
    assert [t["trace_id"] for t in admin.traces(tyre_id=tyre_id)] == [first["trace"]["trace_id"]]

    # The same for a fit; and without a shared key, each call is new work.
    fit_key = str(uuid.uuid4())
    fit = admin.fit(first["trace"]["trace_id"], idempotency_key=fit_key)
    assert admin.fit(first["trace"]["trace_id"], idempotency_key=fit_key)["fit_id"] == fit["fit_id"]
    other = upload_pendulum(admin, tyre_id)
    assert other["trace"]["trace_id"] != first["trace"]["trace_id"]
    assert len(admin.traces(tyre_id=tyre_id)) == 2
    history = admin.history(tyre_id)  # two default fits and the refit
    assert history["fit_id"].tolist() == [other["fit"]["fit_id"], fit["fit_id"], first["fit"]["fit_id"]]
    # The same bytes again are not a new run: the server names the earlier fit.
    assert not pd.isna(history["duplicate_of_fit_id"].iloc[0])
    assert history["duplicate_of_fit_id"].iloc[0] in (fit["fit_id"], first["fit"]["fit_id"])

    # The same key for a different request is refused, naming the header.
    with pytest.raises(RrlabError) as refused:
        upload_pendulum(admin, tyre_id, idempotency_key=key, ambient_c=21)
    assert refused.value.status == 422
    assert refused.value.errors[0].field == "Idempotency-Key"


def test_lost_answer_is_retried_with_the_same_key_and_stored_once(
    server: Server, admin: Client, new_tyre: Callable[[], str], proxy: Callable[..., FaultProxy]
) -> None:
    tyre_id = new_tyre()
    broken = proxy("drop_response")
    with server.client(url=broken.url) as lab:
        up = upload_pendulum(lab, tyre_id)
    lost, retry = broken.seen
    assert lost.fault == "drop_response" and retry.fault is None
    assert lost.lost_response_head.startswith("HTTP/1.1 201")  # the server had stored it
    assert f"location: /api/v1/traces/{up['trace']['trace_id']}" in lost.lost_response_head.lower()
    assert uuid.UUID(lost.headers["idempotency-key"])
    assert retry.headers["idempotency-key"] == lost.headers["idempotency-key"]
    assert (retry.method, retry.target, retry.body) == (lost.method, lost.target, lost.body)
    assert retry.body == PENDULUM_CSV.read_bytes()
    assert len(admin.traces(tyre_id=tyre_id)) == 1  # never stored twice
    assert len(admin.history(tyre_id)) == 1


def test_busy_and_key_in_use_are_retried_after_retry_after(
    server: Server, admin: Client, new_tyre: Callable[[], str], proxy: Callable[..., FaultProxy]
) -> None:
    tyre_id = new_tyre()
    trace_id = upload_pendulum(admin, tyre_id)["trace"]["trace_id"]
    flaky = proxy("busy", "key_in_use", retry_after="1")
    started = time.monotonic()
    with server.client(url=flaky.url) as lab:
        fit = lab.fit([trace_id], options={"viscous": True})
    assert time.monotonic() - started >= 1.0  # Retry-After: 1 was honoured
    assert [s.fault for s in flaky.seen] == ["busy", "key_in_use", None]
    assert len({s.headers["idempotency-key"] for s in flaky.seen}) == 1
    assert len({s.body for s in flaky.seen}) == 1
    assert fit["options"]["viscous"] is True
    assert len(admin.history(tyre_id)) == 2  # the default fit and this one, once


def test_retries_are_bounded_and_only_for_transient_problems(
    server: Server, admin: Client, proxy: Callable[..., FaultProxy]
) -> None:
    always_busy = proxy(*["busy"] * 10, retry_after="0")
    with server.client(url=always_busy.url, retries=2) as lab, pytest.raises(RrlabError) as busy:
        lab.register_tyre(f"T-{uuid.uuid4().hex[:8]}", tyre_class="C3")
    assert busy.value.status == 503 and busy.value.kind == "busy"
    assert len(always_busy.seen) == 3  # the first attempt and two retries

    taken = proxy("conflict")
    tyre_id = f"T-{uuid.uuid4().hex[:8]}"
    with server.client(url=taken.url) as lab, pytest.raises(RrlabError) as conflict:
        lab.register_tyre(tyre_id, tyre_class="C3")
    assert conflict.value.status == 409 and conflict.value.kind == "conflict"
    assert len(taken.seen) == 1  # not retried: a retry would have reached the server
    with pytest.raises(RrlabError) as missing:
        admin.get_tyre(tyre_id)
    assert missing.value.status == 404


def test_connection_errors_are_retried_then_raised(server: Server) -> None:
    with socket.socket() as probe:  # a port where nothing listens
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    started = time.monotonic()
    with server.client(url=f"http://127.0.0.1:{port}", retries=2, backoff=0.2) as lab:
        with pytest.raises(httpx.ConnectError):
            lab.fit([1])
    assert time.monotonic() - started >= 0.1 + 0.2  # two back-offs (jitter: at least half of 0.2, 0.4)


def test_bad_csv_names_line_and_column(admin: Client, new_tyre: Callable[[], str]) -> None:
    tyre_id = new_tyre()
    with pytest.raises(RrlabError) as caught:
        admin.upload_trace(BAD_CSV, kind="pendulum", tyre_id=tyre_id, rig_id=RIG_ID)
    err = caught.value
    assert err.status == 422
    assert err.type == "urn:rrlab:problem:validation"
    assert err.title and "not stored" in err.detail
    (issue,) = err.errors
    assert (issue.line, issue.column) == (7, 2)
    assert "oops" in issue.message
    text = str(err)
    assert text.startswith("422 ") and "line 7, column 2" in text and "oops" in text
    assert admin.traces(tyre_id=tyre_id) == []  # a refused upload stores nothing


def test_unknown_metadata_is_a_field_error(admin: Client, new_tyre: Callable[[], str]) -> None:
    with pytest.raises(RrlabError) as caught:
        upload_pendulum(admin, new_tyre(), presure_kpa=850)
    assert caught.value.status == 422
    assert "presure_kpa" in [issue.field for issue in caught.value.errors]
    assert "presure_kpa" in str(caught.value)


def test_reader_token_gets_403_on_upload(server: Server, admin: Client, new_tyre: Callable[[], str]) -> None:
    tyre_id = new_tyre()
    reader_token = server.create_token("reader", f"designer {uuid.uuid4().hex[:6]}")
    with server.client(reader_token) as reader:
        assert reader.history(tyre_id).empty  # the token is valid: it may read
        with pytest.raises(RrlabError) as caught:
            upload_pendulum(reader, tyre_id)
        assert caught.value.status == 403
        assert caught.value.kind == "forbidden"
        with pytest.raises(RrlabError) as rig_refused:
            reader.register_rig("rig-by-reader", kind="pendulum", **PENDULUM_RIG)
        assert rig_refused.value.status == 403
    assert admin.traces(tyre_id=tyre_id) == []
    with server.client("rrlab_" + "0" * 64) as stranger, pytest.raises(RrlabError) as unknown:
        stranger.history(tyre_id)
    assert unknown.value.status == 401 and unknown.value.kind == "unauthorized"


def test_a_queued_batch_fits_every_trace_of_the_tyre(
    admin: Client, new_tyre: Callable[[], str]
) -> None:
    tyre_id = new_tyre()
    traces = [upload_pendulum(admin, tyre_id)["trace"]["trace_id"] for _ in range(2)]
    key = str(uuid.uuid4())
    job = admin.queue_fits(tyre_id=tyre_id, options={"viscous": True}, idempotency_key=key)
    assert job["total"] == 2
    again = admin.queue_fits(tyre_id=tyre_id, options={"viscous": True}, idempotency_key=key)
    assert again["job_id"] == job["job_id"], "the same key queues one job"
    done = admin.wait_for_job(job["job_id"], timeout_s=120)
    assert done["state"] == "done", done
    fitted = [admin.get_fit(item["fit_id"])["trace_ids"] for item in done["items"]]
    assert fitted == [[t] for t in traces]
    with pytest.raises(ValueError):
        admin.queue_fits()
