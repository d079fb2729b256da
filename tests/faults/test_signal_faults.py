"""Signals to many-session runs: every path ends the Ray work the run started, removes the
partial files, and exits 130/143 with one ``error:`` line and no Ray crash dump (issue 21 #2, #3
and the smaller SIGINT item; issue 33).

Where the signal lands is chosen, never left to a sleep: a local run raises it itself at a named
point (``tests/helpers/signal_points.py``: before Ray, inside ``ray.init``, after submitting,
after collecting, inside ``ray.shutdown``); the mid-task cases send it from outside once a
session's temporary file exists (an event). The joined cases use the suite's loopback cluster.
``scripts/repeat_faults.py`` runs this file many times, alone or beside a CPU hog."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.conftest import RayTestCluster
from tests.helpers.faults import no_partials, vpr_folder

pytestmark = [pytest.mark.faults, pytest.mark.slow]
FRAMES = 300  # enough for a session task to run a few seconds on a busy 2-core machine


@dataclass(frozen=True)
class Folders:
    a: Path
    b: Path


@pytest.fixture(scope="module")
def folders(tmp_path_factory: pytest.TempPathFactory) -> Folders:
    base = tmp_path_factory.mktemp("signal-folders")
    for name in ("a", "b"):
        vpr_folder(base / name, FRAMES, size=(180, 240))
    return Folders(base / "a", base / "b")


@pytest.fixture(scope="module")
def small_folder(tmp_path_factory: pytest.TempPathFactory) -> Path:
    folder = tmp_path_factory.mktemp("signal-small") / "s"
    vpr_folder(folder, 12)
    return folder


def _ppid(pid: int) -> int:
    return int(Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[1])


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state not in ("Z", "X")


def _descendants(root: int) -> set[int]:
    found: set[int] = set()
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        pid = int(proc.name)
        try:
            p = pid
            while p > 1:
                p = _ppid(p)
                if p == root:
                    found.add(pid)
                    break
        except (OSError, ValueError, IndexError):
            continue
    return found


def _tasks_of(cluster: RayTestCluster, title: bytes) -> list[int]:
    out = []
    for pid in _descendants(cluster.pid):
        try:
            if Path(f"/proc/{pid}/cmdline").read_bytes().startswith(title) and _alive(pid):
                out.append(pid)
        except OSError:
            continue
    return out


_MAIN = (
    "import signal, sys; signal.signal(signal.SIGINT, signal.default_int_handler); "
    "sys.argv = ['relattr-viz', *sys.argv[1:]]; from relattr_viz.cli import main; main()"
)


def _start(args: list[str], env: dict[str, str]) -> subprocess.Popen[str]:
    # restore the default SIGINT action: a background shell's jobs start with it ignored
    return subprocess.Popen(
        [sys.executable, "-c", _MAIN, *args],
        env={**os.environ, **env}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip


def _signal_when_writing(
    proc: subprocess.Popen[str], out: Path, sig: int, watch: list[int] | None = None
) -> tuple[int, str, str]:
    """Send ``sig`` once a partial file exists under ``out``; the exit status and output."""
    deadline = time.monotonic() + 180
    while not no_partials(out):
        if proc.poll() is not None or time.monotonic() > deadline:
            so, se = proc.communicate(timeout=30)
            pytest.fail(f"no partial file appeared (exit {proc.returncode}): {so}\n{se}")
        if watch is not None:
            watch[:] = sorted(set(watch) | _descendants(proc.pid))
        time.sleep(0.05)
    if watch is not None:
        watch[:] = sorted(set(watch) | _descendants(proc.pid))
    proc.send_signal(sig)
    so, se = proc.communicate(timeout=120)
    return proc.returncode, so, se


def _one_error_line(stderr: str, needle: str) -> None:
    errors = [ln for ln in stderr.splitlines() if ln.startswith("error:")]
    assert len(errors) == 1 and needle in errors[0], stderr
    assert "*** SIGTERM received" not in stderr and "PC: @" not in stderr, stderr
    assert "Traceback" not in stderr, stderr


@pytest.mark.parametrize(
    ("sig", "code", "needle"),
    [(signal.SIGTERM, 143, "terminated by SIGTERM"), (signal.SIGINT, 130, "interrupted")],
)
def test_signal_to_convert_many_on_a_cluster_ends_its_tasks_and_partials(
    folders: Folders, ray_cluster: RayTestCluster, tmp_path: Path, sig: int, code: int, needle: str
) -> None:
    """issue 21 #2: SIGTERM exited 1 with Ray's crash dump and no ``error:`` line, leaving
    ``.<name>.mcap.partial-<pid>`` files; SIGINT left the running sessions' partials."""
    out = tmp_path / "out"
    proc = _start(
        ["convert-many", str(folders.a), str(folders.b), "-o", str(out), "--no-descriptors",
         "--ray-address", ray_cluster.address],
        {},
    )  # fmt: skip
    rc, so, se = _signal_when_writing(proc, out, sig)
    assert rc == code, (rc, so, se)
    _one_error_line(se, needle)
    assert "(raylet)" not in so, so
    assert not no_partials(out), no_partials(out)
    deadline = time.monotonic() + 20
    while _tasks_of(ray_cluster, b"ray::convert_task") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _tasks_of(ray_cluster, b"ray::convert_task")


def _session_alive(sid: int) -> list[str]:
    """The live processes of session ``sid`` (the CLI's and every Ray process it started)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            fields = (proc / "stat").read_text().rsplit(")", 1)[1].split()
            if int(fields[3]) == sid and fields[0] not in ("Z", "X"):
                found.append(f"{proc.name} {(proc / 'comm').read_text().strip()}")
        except (OSError, ValueError, IndexError):
            continue
    return found


@dataclass(frozen=True)
class LocalRun:
    rc: int
    stdout: str
    stderr: str
    out: Path
    home: Path


def _local_run(
    folder: Path, tmp_path: Path, sig: int, point: str | None = None, watch: list[int] | None = None
) -> LocalRun:
    """``convert-many`` of ``folder`` on a local instance, signalled at ``point`` (by the process
    itself), or with ``point`` None from outside once a partial file exists; every process of the
    run is gone when this returns (or the test fails)."""
    home = tmp_path / "home"
    home.mkdir()
    out = tmp_path / "out"
    env = {"HOME": str(home), "RAY_ADDRESS": "local", "RAY_USAGE_STATS_ENABLED": "0"}
    env.update({k: "" for k in os.environ if k.startswith("RAY_AUTH")})
    args = ["convert-many", str(folder), "-o", str(out), "--no-descriptors", "--num-cpus", "1"]
    mark = tmp_path / "mark"
    proc = subprocess.Popen(
        [sys.executable, "-m", "tests.helpers.signal_points", point or "none", signal.Signals(sig).name,
         str(mark), *args],
        env={**os.environ, **env}, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        start_new_session=True,
    )  # fmt: skip
    if point is None:
        rc, so, se = _signal_when_writing(proc, out, sig, watch)
    else:
        so, se = proc.communicate(timeout=180)
        rc = proc.returncode
        assert mark.read_text() == point, (rc, so, se)  # the point was reached, and signalled there
    deadline = time.monotonic() + 30
    while _session_alive(proc.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _session_alive(proc.pid), (_session_alive(proc.pid), se)
    return LocalRun(rc, so, se, out, home)


_EXIT = {signal.SIGTERM: (143, "terminated by SIGTERM"), signal.SIGINT: (130, "interrupted")}


@pytest.mark.parametrize(
    ("point", "sig"),
    [
        ("before-ray", signal.SIGTERM),
        ("ray-init", signal.SIGTERM),
        ("submit", signal.SIGTERM),
        ("collected", signal.SIGTERM),
        ("ray-shutdown", signal.SIGTERM),
        ("ray-init", signal.SIGINT),
        ("ray-shutdown", signal.SIGINT),
    ],
)
def test_a_signal_at_each_point_of_a_local_run_ends_it_in_one_line(
    small_folder: Path, tmp_path: Path, point: str, sig: int
) -> None:
    """issue 33: a SIGTERM inside ``ray.init`` met Ray's handler (exit 15, or absl's crash dump and
    exit 1), one inside ``ray.shutdown`` met the default action (killed, no line). Wherever it
    lands: 143/130, one line, no partial, no process left, nothing under ~/.ray, and the run's own
    /tmp/rv-ray-* folder removed (other test runs on the machine make theirs: a glob of /tmp would
    see them)."""
    run = _local_run(small_folder, tmp_path, sig, point)
    code, needle = _EXIT[signal.Signals(sig)]
    assert run.rc == code, (run.rc, run.stdout, run.stderr)
    _one_error_line(run.stderr, needle)
    assert not no_partials(run.out)
    finished = sorted(run.out.glob("*.mcap")) if run.out.exists() else []
    # the session had ended at the late points, and is kept whole; at the early ones none started
    assert bool(finished) == (point in ("collected", "ray-shutdown")), finished
    assert not (run.home / ".ray").exists(), list((run.home / ".ray").rglob("*"))
    made = tmp_path / "mark.session"
    assert made.exists() == (point != "before-ray")  # Ray's folder is made only once Ray starts
    if made.exists():
        assert not Path(made.read_text()).exists(), made.read_text()


def test_sigterm_mid_task_to_a_local_instance_ends_every_ray_process_and_saves_no_token(
    folders: Folders, tmp_path: Path
) -> None:
    """issue 21 #2 and #3 with ``RAY_ADDRESS=local``, signalled from outside while a session is
    written: the run's Ray processes end with it, no partial is left, nothing is saved under
    ~/.ray, and its session folder is removed. Issue 33: a force-cancelled task made Ray's driver
    abort ("Tried to complete task that was not pending", exit 1) in about one run in ten."""
    watched: list[int] = []
    run = _local_run(folders.a, tmp_path, signal.SIGTERM, watch=watched)
    assert run.rc == 143, (run.rc, run.stdout, run.stderr)
    _one_error_line(run.stderr, "terminated by SIGTERM")
    assert not no_partials(run.out)
    assert watched, "the run started no process"
    assert not [p for p in watched if _alive(p)]
    assert not (run.home / ".ray").exists(), list((run.home / ".ray").rglob("*"))
    made = (tmp_path / "mark.session").read_text()  # the run's own folder, not another run's
    assert made.startswith("/tmp/rv-ray-") and not Path(made).exists(), made


def test_sigterm_to_localize_many_on_a_cluster_leaves_no_results(
    ray_cluster: RayTestCluster, tmp_path: Path
) -> None:
    """issue 21 #2 for localize-many: 143, one line, no results file and no partial."""
    from relattr_viz.attributes.model import default_model_path
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.sources.vpr import open_vpr_folder

    gist = default_model_path().with_name("gist.safetensors")
    describer = load_describer(gist)
    mcaps = []
    for name in ("a", "b"):
        vpr_folder(tmp_path / name, 40)
        mcaps.append(tmp_path / f"{name}.mcap")
        convert_session(
            open_vpr_folder(tmp_path / name), mcaps[-1], ConvertOptions(workers=1), model=describer
        )
    res = tmp_path / "res" / "m.json"
    proc = _start(
        ["localize-many", *map(str, mcaps), "-o", str(res), "--trials", "100000", "--classes", "2",
         "--prototypes", "2", "--model", str(gist), "--ray-address", ray_cluster.address],
        {},
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while not _tasks_of(ray_cluster, b"ray::pair_task") and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.send_signal(signal.SIGTERM)
    so, se = proc.communicate(timeout=120)
    assert proc.returncode == 143, (proc.returncode, so, se)
    _one_error_line(se, "terminated by SIGTERM")
    assert not res.exists() and not no_partials(res.parent)
    deadline = time.monotonic() + 20
    while _tasks_of(ray_cluster, b"ray::pair_task") and time.monotonic() < deadline:
        time.sleep(0.2)
    assert not _tasks_of(ray_cluster, b"ray::pair_task")
