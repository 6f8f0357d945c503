"""The repository README's Python example, run as written: only the server's address and the
token file's folder differ. If the README's example stops working, this fails."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

import pytest
from conftest import REPO, Server

from rrlab_client import Client, RrlabError


def test_the_readme_python_example_runs_as_written(
    server: Server, admin: Client, rig: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    readme = (REPO / "README.md").read_text(encoding="utf-8")
    blocks = re.findall(r"```python\n(.*?)```", readme, re.S)
    assert len(blocks) == 1, "the README has one Python example"
    code = blocks[0].replace("http://127.0.0.1:8080", server.url)
    # Where the README's relative paths work: the token file beside, the examples below.
    (tmp_path / "rrlab.sqlite.admin-token").write_text(server.admin_token + "\n")
    (tmp_path / "examples").symlink_to(REPO / "examples")
    monkeypatch.chdir(tmp_path)
    with contextlib.suppress(RrlabError):  # registered already by another test
        admin.register_tyre("TRK-0042", tyre_class="C3")
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(code, "README.md", "exec"), {})  # noqa: S102 - the README's own code
    out = printed.getvalue()
    match = re.search(r"Cr1 = (\d\.\d+) ± ", out)
    assert match, out
    assert abs(float(match.group(1)) - 0.005) < 1e-4, "the simulated truth, recovered"
    assert "cr_steady" in out and "measured_at" in out, "the history table is printed"
