"""A single-machine command killed or signalled mid-run (SIGINT, SIGKILL, SIGTERM, SIGHUP): no
partial left, one line and the shell's status, and a rerun that succeeds."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.conftest import ConvertedSample, FakeSession
from tests.helpers.faults import MakeSession, convert_cli, frames_of, no_output, snapshot

pytestmark = pytest.mark.faults

# -- a converter killed mid-run ---------------------------------------------------------------


#: runs the CLI with Python's own Ctrl-C handler and SIGHUP at its default even when this test runs
#: as a background job (whose shell starts it with SIGINT ignored) or under nohup (SIGHUP ignored,
#: which the CLI leaves so: a SIGHUP case then ran to the end, rc 0)
_WITH_CTRL_C = (
    "import runpy, signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "signal.signal(signal.SIGHUP, signal.SIG_DFL); "
    "sys.argv[0] = 'relattr-viz'; runpy.run_module('relattr_viz.cli', run_name='__main__')"
)


def _start_convert(sess: FakeSession, out: Path) -> subprocess.Popen[bytes]:
    cmd = [sys.executable, "-c", _WITH_CTRL_C, "convert", str(sess.root), "-s", sess.date,
           "-o", str(out), "--workers", "1", "--scale", "1"]  # fmt: skip
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True)


def _wait_for_partial(proc: subprocess.Popen[bytes], out: Path, timeout: float = 90.0) -> Path:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        found = list(out.parent.glob(f".{out.name}.partial-{proc.pid}"))
        if found:
            return found[0]
        if proc.poll() is not None:
            _, err = proc.communicate()
            raise AssertionError(f"convert ended (rc {proc.returncode}) before writing: {err.decode()}")
        time.sleep(0.02)
    raise AssertionError("no partial file appeared")


def _reap(proc: subprocess.Popen[bytes]) -> None:
    """Stop what this test started: the converter's process group (its pool workers)."""
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)


@pytest.mark.parametrize("sig", ["SIGINT", "SIGKILL"])
def test_killed_converter_leaves_nothing_and_the_rerun_succeeds(
    make_session: MakeSession, tmp_path: Path, sig: str
) -> None:
    sess = make_session(n_frames=160, extra=False)
    before = snapshot(sess.root)
    out = tmp_path / "k.mcap"
    proc = _start_convert(sess, out)
    try:
        partial = _wait_for_partial(proc, out)
        time.sleep(0.3)  # into the frame loop (model loaded, first batches described)
        os.kill(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    # the exit status and stderr say how the run ended if it wrote its output after all
    assert not out.exists(), (proc.returncode, err.decode()[-2000:])
    if sig == "SIGINT":
        assert proc.returncode == 130, err.decode()
        lines = [ln for ln in err.decode().splitlines() if ln.strip()]
        assert lines == [f"error: interrupted; nothing was written at {out}"], lines
        assert not partial.exists()
    else:
        assert proc.returncode == -signal.SIGKILL
        assert partial.exists()  # what a SIGKILL leaves: only the marked temporary sibling
    r = convert_cli(sess, out, "--scale", 1)
    assert r.exit_code == 0, r.output
    assert not partial.exists()  # the stale partial of the dead run is gone
    no_partials = not list(out.parent.glob(f".{out.name}.partial-*"))
    assert no_partials
    assert len(frames_of(out)[0]) == 160
    assert snapshot(sess.root) == before


# -- 11. SIGTERM and SIGHUP ------------------------------------------------------------------------


@pytest.mark.parametrize("sig", ["SIGTERM", "SIGHUP"])
def test_terminated_converter_cleans_up_like_ctrl_c(
    make_session: MakeSession, tmp_path: Path, sig: str
) -> None:
    """issue 14 #12 (SIGTERM left the partial behind with no message) and mine (SIGHUP)."""
    sess = make_session(n_frames=160, extra=False)
    out = tmp_path / "k.mcap"
    proc = _start_convert(sess, out)
    try:
        partial = _wait_for_partial(proc, out)
        time.sleep(0.3)
        os.kill(proc.pid, getattr(signal, sig))
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    signum = int(getattr(signal, sig))
    assert proc.returncode == 128 + signum, err.decode()
    lines = [ln for ln in err.decode().splitlines() if ln.strip()]
    assert lines == [f"error: terminated by {sig}; nothing was written at {out}"], lines
    assert not partial.exists()
    no_output(out)


def test_terminated_localize_writes_no_results(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """SIGTERM during a long localize: one line, status 143, no results file."""
    res = tmp_path / "r.json"
    cmd = [
        sys.executable,
        "-m",
        "relattr_viz.cli",
        "localize",
        str(converted_sample.database),
        str(converted_sample.queries),
        "--trials",
        "100000",
        "--out",
        str(res),
        "--workers",
        "1",
    ]
    env = {**os.environ, "RELATTR_VIZ_PROGRESS_SECONDS": "0"}
    proc = subprocess.Popen(
        cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, start_new_session=True, env=env
    )
    try:
        assert proc.stderr is not None
        for raw in proc.stderr:  # wait until trials are being scored
            if raw.startswith(b"localize: "):
                break
        os.kill(proc.pid, signal.SIGTERM)
        _, err = proc.communicate(timeout=60)
    finally:
        _reap(proc)
    assert proc.returncode == 143, err.decode()
    assert (
        err.decode().strip().splitlines()[-1] == f"error: terminated by SIGTERM; nothing was written at {res}"
    )
    no_output(res)
