"""docs/api.md's worked example runs as written, and prints what the page says (issue 30)."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

DOC = Path(__file__).resolve().parents[1] / "docs" / "api.md"


def _blocks(kind: str) -> list[str]:
    return re.findall(rf"```{kind}\n(.*?)```", DOC.read_text(), flags=re.DOTALL)


def test_the_worked_example_runs_and_prints_what_the_page_shows() -> None:
    (code,) = _blocks("python")
    (shown,) = _blocks("text")
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(code, str(DOC), "exec"), {"__name__": "api_example"})
    assert out.getvalue() == shown


def test_the_api_names_what_the_page_lists() -> None:
    from relattr_viz import api

    for name in re.findall(r"^\| `(\w+)\(", DOC.read_text(), flags=re.MULTILINE):
        assert name in api.__all__ and callable(getattr(api, name)), name
    assert all(getattr(api, n).__doc__ for n in api.__all__ if callable(getattr(api, n)))
