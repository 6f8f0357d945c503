"""A tyre's history as a pandas DataFrame, from either of the server's forms (JSON or CSV).

Both forms give the same columns, named after the server's CSV header with the unit moved
into the name (``load [N]`` becomes ``load_n``):

``source, fit_id, result_id, method, measured_at, load_n, pressure_kpa, ambient_c,
speed_kmh, steady_coefficient, cr_steady, cr_steady_se, cr_steady_ci95_lo,
cr_steady_ci95_hi, cr_steady_n_per_kn, transient_term, transient, transient_se, warnings,
source_system, trace_ids, external, rig_id, duplicate_of_fit_id``

``measured_at`` is a timezone-aware UTC datetime, ``trace_ids`` a list of ints and
``warnings`` a list of warning codes; ids are nullable integers (``Int64``).
"""

from __future__ import annotations

import io
from collections.abc import Iterable, Mapping
from typing import Any

import pandas as pd

__all__ = ["COLUMNS", "csv_frame", "entries_frame"]

#: The server's CSV header → the DataFrame's column name.
CSV_COLUMNS: dict[str, str] = {
    "source": "source",
    "fit_id": "fit_id",
    "result_id": "result_id",
    "method": "method",
    "measured_at [UTC]": "measured_at",
    "load [N]": "load_n",
    "pressure [kPa]": "pressure_kpa",
    "ambient [°C]": "ambient_c",
    "speed [km/h]": "speed_kmh",
    "steady_coefficient": "steady_coefficient",
    "cr_steady [1]": "cr_steady",
    "cr_steady_se [1]": "cr_steady_se",
    "cr_steady_ci95_lo [1]": "cr_steady_ci95_lo",
    "cr_steady_ci95_hi [1]": "cr_steady_ci95_hi",
    "cr_steady [N/kN]": "cr_steady_n_per_kn",
    "transient_term": "transient_term",
    "transient [1]": "transient",
    "transient_se [1]": "transient_se",
    "warnings": "warnings",
    "source_system": "source_system",
    "trace_ids": "trace_ids",
    "external": "external",
    "rig_id": "rig_id",
    "duplicate_of_fit_id": "duplicate_of_fit_id",
}

#: The columns of every history DataFrame, in order.
COLUMNS: list[str] = list(CSV_COLUMNS.values())

_INT_COLUMNS = ["fit_id", "result_id", "duplicate_of_fit_id"]
_FLOAT_COLUMNS = [
    "load_n",
    "pressure_kpa",
    "ambient_c",
    "speed_kmh",
    "cr_steady",
    "cr_steady_se",
    "cr_steady_ci95_lo",
    "cr_steady_ci95_hi",
    "cr_steady_n_per_kn",
    "transient",
    "transient_se",
]
_TEXT_COLUMNS = ["source", "method", "steady_coefficient", "transient_term", "source_system", "rig_id"]


def _row(entry: Mapping[str, Any]) -> dict[str, Any]:
    steady = entry.get("steady") or {}
    transient = entry.get("transient") or {}
    ci95 = steady.get("ci95") or [None, None]
    value = steady.get("value")
    return {
        "source": entry.get("source"),
        "fit_id": entry.get("fit_id"),
        "result_id": entry.get("result_id"),
        "method": entry.get("method"),
        "measured_at": entry.get("measured_at"),
        "load_n": entry.get("load_n"),
        "pressure_kpa": entry.get("pressure_kpa"),
        "ambient_c": entry.get("ambient_c"),
        "speed_kmh": entry.get("speed_kmh"),
        "steady_coefficient": steady.get("name"),
        "cr_steady": value,
        "cr_steady_se": steady.get("std_error"),
        "cr_steady_ci95_lo": ci95[0],
        "cr_steady_ci95_hi": ci95[1],
        # Dimensionless Cr in N/kN, as the server's CSV gives it.
        "cr_steady_n_per_kn": None if value is None else value * 1000.0,
        "transient_term": transient.get("name"),
        "transient": transient.get("value"),
        "transient_se": transient.get("std_error"),
        "warnings": [w.get("code") for w in entry.get("warnings") or []],
        "source_system": entry.get("source_system"),
        "trace_ids": [int(t) for t in entry.get("trace_ids") or []],
        "external": entry.get("source") == "external",
        "rig_id": entry.get("rig_id"),
        "duplicate_of_fit_id": entry.get("duplicate_of_fit_id"),
    }


def _typed(frame: pd.DataFrame) -> pd.DataFrame:
    frame = frame.reindex(columns=COLUMNS)
    frame["measured_at"] = pd.to_datetime(frame["measured_at"], utc=True, format="ISO8601")
    for column in _INT_COLUMNS:
        frame[column] = pd.to_numeric(frame[column]).astype("Int64")
    for column in _FLOAT_COLUMNS:
        frame[column] = pd.to_numeric(frame[column]).astype("float64")
    for column in _TEXT_COLUMNS:
        frame[column] = frame[column].astype(object).where(frame[column].notna(), None)
    frame["external"] = frame["external"].astype(bool)
    return frame.reset_index(drop=True)


def entries_frame(entries: Iterable[Mapping[str, Any]]) -> pd.DataFrame:
    """The DataFrame of history entries as the JSON form gives them (``History.entries``)."""
    return _typed(pd.DataFrame([_row(e) for e in entries], columns=COLUMNS))


def _split_words(cell: Any, convert: type = str) -> list[Any]:
    if not isinstance(cell, str) or not cell.strip():
        return []
    return [convert(word) for word in cell.split()]


def csv_frame(text: str) -> pd.DataFrame:
    """The DataFrame of the server's history CSV (``?format=csv``)."""
    raw = pd.read_csv(
        io.StringIO(text),
        dtype={"warnings": str, "trace_ids": str, "source_system": str, "external": str},
        keep_default_na=False,
        na_values=[""],
    )
    raw = raw.rename(columns=CSV_COLUMNS)
    raw["warnings"] = raw["warnings"].map(_split_words)
    raw["trace_ids"] = raw["trace_ids"].map(lambda cell: _split_words(cell, int))
    raw["external"] = raw["external"].map(lambda cell: str(cell).strip().lower() == "true")
    return _typed(raw)
