"""Fixtures of the fault suite's layer files (tests/faults/test_*_faults.py); their plain helpers
are in tests/helpers/faults.py and tests/helpers/cli.py.

Every case checks what docs/reliability.md promises: a one-line ``error:`` and exit status 2 (130
or 143 for a signal), or a correct result with the bad part counted; never a whole-looking file
that is not, never a changed input, and no Ray cluster started where none is needed.
"""

from __future__ import annotations

import subprocess
from collections.abc import Callable, Iterable
from pathlib import Path

import pytest


@pytest.fixture
def no_ray_env(monkeypatch: pytest.MonkeyPatch) -> None:
    """No RAY_ADDRESS from the environment in a test that gives its own address."""
    monkeypatch.delenv("RAY_ADDRESS", raising=False)


@pytest.fixture
def small_disk(tmp_path: Path) -> Iterable[Callable[[int], Path]]:
    """``small_disk(kib)``: a fresh tmpfs of that size (skips where mounting is not allowed)."""
    mounts: list[Path] = []

    def make(kib: int) -> Path:
        where = tmp_path / f"disk{len(mounts)}"
        where.mkdir()
        r = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", f"size={kib}k", "tmpfs", str(where)],
            capture_output=True,
            text=True,
            check=False,
        )
        if r.returncode != 0:
            pytest.skip(f"cannot mount a small tmpfs here to fill a disk: {r.stderr.strip()}")
        mounts.append(where)
        return where

    yield make
    for m in mounts:
        subprocess.run(["umount", str(m)], capture_output=True, check=False)
