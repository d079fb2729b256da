"""Shared helpers of the fault suite's layer files (tests/faults/test_*_faults.py).

Every case checks what docs/reliability.md promises: a one-line ``error:`` and exit status 2 (130
or 143 for a signal), or a correct result with the bad part counted; never a whole-looking file
that is not, never a changed input, and no Ray cluster started where none is needed.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner, Result

from relattr_viz.cli import app
from relattr_viz.sources.vpr import format_name

E0, N0 = 500_000.0, 5_700_000.0  # UTM 31U
runner = CliRunner()


def cli(*args: object) -> Result:
    return runner.invoke(app, [str(a) for a in args])


def one_line_error(result: Result, *needles: str, code: int = 2) -> str:
    """The one ``error:`` line of a failed command (exit status ``code``, no traceback)."""
    assert result.exit_code == code, (result.exit_code, result.output)
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    errors = [ln for ln in lines if ln.startswith("error: ")]
    assert len(errors) == 1, result.stderr
    assert "Traceback" not in result.output
    for n in needles:
        assert n in errors[0], (n, errors[0])
    return errors[0]


def snapshot(*roots: Path) -> dict[str, tuple[int, int, str]]:
    """Size, mtime and sha256 of every file under ``roots``."""
    out: dict[str, tuple[int, int, str]] = {}
    for root in roots:
        files: Iterable[Path] = [root] if root.is_file() else sorted(root.rglob("*"))
        for p in files:
            if p.is_file():
                st = p.stat()
                out[str(p)] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def vpr_name(k: int, east: float | None = None, ext: str = ".png") -> str:
    return format_name(
        E0 + 40.0 * (k % 8) if east is None else east,
        N0 + 40.0 * (k // 8),
        31,
        "U",
        None,
        None,
        pano_id=f"p{k:04d}",
        note=f"p{k:04d}",
        extension=ext,
    )


def place_image(k: int, h: int = 24, w: int = 32) -> np.ndarray:
    rng = np.random.default_rng(k)
    img = np.full((h, w, 3), 40, dtype=np.uint8)
    img[h // 2 :, :] = (k * 37) % 200 + 30
    img[: h // 4, : w // 4] = rng.integers(80, 255, 3, dtype=np.uint8)
    return img


def vpr_folder(folder: Path, n: int = 16, size: tuple[int, int] = (24, 32)) -> list[Path]:
    """``n`` small PNGs named as the VPR downloader names them, on an 8-wide 40 m grid."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(n):
        ok, buf = cv2.imencode(".png", place_image(k, *size))
        assert ok
        p = folder / vpr_name(k)
        p.write_bytes(buf.tobytes())
        paths.append(p)
    return paths


def no_partials(folder: Path) -> list[Path]:
    """Temporary siblings left under ``folder`` (none expected)."""
    return sorted(folder.rglob(".*.partial-*")) if folder.exists() else []


def run_cli(
    args: list[str], *, env: dict[str, str] | None = None, timeout: float = 60
) -> subprocess.CompletedProcess[str]:
    """``relattr-viz ARGS`` in its own process (a command that may block or needs its own signals)."""
    return subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *args],
        env={**os.environ, **(env or {})},
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.fixture
def no_ray_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """No RAY_ADDRESS from the environment in a test that gives its own address."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)
