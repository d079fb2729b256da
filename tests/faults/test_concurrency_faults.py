"""Runs beside each other: an interrupted run removes its own temporary files, never those of a
run that is still writing the same outputs (issue 21: partials swept on every signal path)."""

from __future__ import annotations

import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from relattr_viz import atomic
from relattr_viz.atomic import partial_path
from relattr_viz.cluster.plan import SessionJob
from relattr_viz.stages import convert_many as stages

pytestmark = pytest.mark.faults


def _dead_pid() -> int:
    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


@pytest.fixture
def live_pid() -> Iterator[int]:
    p = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    yield p.pid
    p.kill()
    p.wait()


def test_stale_partials_go_and_a_live_writers_stay(tmp_path: Path, live_pid: int) -> None:
    final = tmp_path / "s.mcap"
    dead = final.with_name(f".s.mcap.partial-{_dead_pid()}")
    live = final.with_name(f".s.mcap.partial-{live_pid}")
    mine = partial_path(final)
    for p in (dead, live, mine):
        p.write_bytes(b"x")
    assert atomic.remove_stale_partials(final) == 2
    assert not dead.exists() and live.exists() and mine.exists()


def test_an_interrupted_run_leaves_a_concurrent_runs_partial(tmp_path: Path, live_pid: int) -> None:
    """The sweep after a signal waits briefly for its own killed workers, then leaves a partial
    whose writer is alive: another run converting the same session into the same folder."""
    job = SessionJob(out=tmp_path / "a.mcap", root=tmp_path)
    other = job.out.with_name(f".a.mcap.partial-{live_pid}")
    gone = job.out.with_name(f".a.mcap.partial-{_dead_pid()}")
    other.write_bytes(b"other run")
    gone.write_bytes(b"killed worker")
    t0 = time.monotonic()
    stages._remove_partials([job], wait_s=0.3)
    assert time.monotonic() - t0 < 3
    assert other.read_bytes() == b"other run" and not gone.exists()


def test_partials_of_other_outputs_are_not_touched(tmp_path: Path) -> None:
    """``a.mcap``'s sweep never matches ``ab.mcap``'s or ``a.mcap.json``'s temporary files."""
    dead = _dead_pid()
    near = [tmp_path / f".ab.mcap.partial-{dead}", tmp_path / f".a.mcap.json.partial-{dead}"]
    for p in near:
        p.write_bytes(b"x")
    atomic.remove_stale_partials(tmp_path / "a.mcap")
    assert all(p.exists() for p in near)
