"""The one exception the client raises for an error answer: an RFC 9457 problem document."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import httpx

__all__ = ["Issue", "RrlabError"]

PROBLEM_PREFIX = "urn:rrlab:problem:"


@dataclass(frozen=True)
class Issue:
    """One problem the server found, with where it is (``field``, or ``line`` and ``column``)."""

    message: str
    field: str | None = None
    line: int | None = None
    column: int | None = None
    code: str | None = None

    @classmethod
    def from_json(cls, item: Mapping[str, Any]) -> Issue:
        """Build an issue from one entry of a problem's ``errors`` list."""
        return cls(
            message=str(item.get("message", "")),
            field=item.get("field"),
            line=item.get("line"),
            column=item.get("column"),
            code=item.get("code"),
        )

    def __str__(self) -> str:
        where = []
        if self.line is not None:
            where.append(f"line {self.line}")
        if self.column is not None:
            where.append(f"column {self.column}")
        location = ", ".join(where)
        parts = []
        if self.field and self.field not in self.message:
            parts.append(f"[{self.field}]")
        if location and location not in self.message:
            parts.append(f"{location}:")
        if self.code:
            parts.append(f"({self.code})")
        parts.append(self.message)
        return " ".join(parts)


class RrlabError(Exception):
    """An error answer from the rrlab server.

    Carries the problem document: ``status``, ``type`` (e.g.
    ``urn:rrlab:problem:validation``), ``title``, ``detail`` and ``errors`` (a list of
    :class:`Issue`, each with its ``field`` or ``line`` and ``column``). ``problem`` is the
    document as received and ``response`` the HTTP answer it came in.
    """

    def __init__(
        self,
        status: int,
        type: str,
        title: str,
        detail: str = "",
        errors: list[Issue] | None = None,
        *,
        problem: Mapping[str, Any] | None = None,
        response: httpx.Response | None = None,
    ) -> None:
        self.status = status
        self.type = type
        self.title = title
        self.detail = detail
        self.errors: list[Issue] = list(errors or [])
        self.problem: dict[str, Any] = dict(problem or {})
        self.response = response
        super().__init__(str(self))

    @property
    def kind(self) -> str:
        """The problem type without the ``urn:rrlab:problem:`` prefix (``validation``, ``forbidden``, …)."""
        return self.type.removeprefix(PROBLEM_PREFIX)

    @classmethod
    def from_response(cls, response: httpx.Response) -> RrlabError:
        """Read the problem document of an error response (or describe a non-problem body)."""
        problem: dict[str, Any] | None = None
        try:
            body = response.json()
            if isinstance(body, dict) and "status" in body and "title" in body:
                problem = body
        except ValueError:
            pass
        if problem is None:
            text = response.text.strip()
            return cls(
                status=response.status_code,
                type="about:blank",
                title=response.reason_phrase or f"HTTP {response.status_code}",
                detail=text[:500],
                response=response,
            )
        errors = [Issue.from_json(e) for e in problem.get("errors") or [] if isinstance(e, dict)]
        return cls(
            status=int(problem.get("status", response.status_code)),
            type=str(problem.get("type", "about:blank")),
            title=str(problem.get("title", "")),
            detail=str(problem.get("detail", "")),
            errors=errors,
            problem=problem,
            response=response,
        )

    def __str__(self) -> str:
        head = f"{self.status} {self.title}"
        if self.type != "about:blank":
            head += f" ({self.kind})"
        if self.detail:
            head += f": {self.detail}"
        return "\n".join([head, *(f"  - {issue}" for issue in self.errors)])

    def __repr__(self) -> str:
        return f"RrlabError(status={self.status!r}, type={self.type!r}, title={self.title!r})"
