"""Shared test fixtures: NCLT-layout sessions generated in tmp_path, the converted built-in sample,
one loopback Ray cluster and Rerun's strict mode (plain helpers are in tests/helpers/)."""

from __future__ import annotations

import tarfile
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from tests.helpers.nclt import stored_frame


@dataclass(frozen=True)
class FakeSession:
    root: Path
    date: str
    utimes: list[int]  # image times written, in order
    gt_path: Path
    images_dir: Path
    tarball: Path | None
    stored_size: tuple[int, int]  # (width, height) as stored, on its side


def _write_gt(path: Path, t0: int, t1: int, hz: float, gap: tuple[int, int] | None) -> None:
    n = int((t1 - t0) / 1e6 * hz) + 1
    ut = np.linspace(t0, t1, n).astype(np.int64)
    if gap is not None:
        ut = ut[(ut < gap[0]) | (ut > gap[1])]
    s = (ut - t0) / 1e6
    x = 20.0 + 0.0 * s  # north
    y = -700.0 + 1.0 * s  # east, 1 m/s
    z = np.full_like(s, -3.0)
    yaw = np.full_like(s, np.pi / 2)
    lines = [f"{t0 - 1000},nan,nan,nan,nan,nan,nan"]
    lines += [
        f"{u},{a:.6f},{b:.6f},{c:.6f},0.010000,-0.020000,{d:.6f}"
        for u, a, b, c, d in zip(ut, x, y, z, yaw, strict=True)
    ]
    path.write_text("\n".join(lines) + "\n")


@pytest.fixture
def make_session(tmp_path: Path) -> Callable[..., FakeSession]:
    def make(
        n_frames: int = 12,
        width: int = 160,
        height: int = 120,
        tarball: bool = False,
        date: str = "2012-08-04",
        extra: bool = True,
        ext: str = "tiff",
    ) -> FakeSession:
        root = tmp_path / f"nclt-{date}-{n_frames}-{width}"
        cam = root / "images" / date / "lb3" / "Cam5"
        cam.mkdir(parents=True)
        (root / "ground_truth").mkdir()
        t0 = 1_344_081_600_000_000
        utimes = [t0 + 1_000_000 + 200_000 * i for i in range(n_frames)]
        gap = None
        if extra:
            # one frame before the ground truth starts, one inside a 3 s gap
            gap = (utimes[-1] + 500_000, utimes[-1] + 3_500_000)
            utimes = [t0 - 500_000, *utimes, utimes[-1] + 2_000_000]
        for i, u in enumerate(utimes):
            ok, buf = cv2.imencode(f".{ext}", stored_frame(i, width, height))
            assert ok
            (cam / f"{u}.tiff").write_bytes(buf.tobytes())
            # a distractor from another camera
            (root / "images" / date / "lb3" / "Cam1").mkdir(exist_ok=True)
            (root / "images" / date / "lb3" / "Cam1" / f"{u}.tiff").write_bytes(buf.tobytes())
        t_end = utimes[-1] + 5_000_000
        gt = root / "ground_truth" / f"groundtruth_{date}.csv"
        _write_gt(gt, t0, t_end, 150.0, gap)
        tar_path = None
        if tarball:
            tar_path = root / "images" / f"{date}_lb3.tar.gz"
            with tarfile.open(tar_path, "w:gz") as tf:
                for cam_name in ("Cam1", "Cam5"):
                    for u in utimes:
                        p = root / "images" / date / "lb3" / cam_name / f"{u}.tiff"
                        tf.add(p, arcname=f"{date}/lb3/{cam_name}/{u}.tiff")
        return FakeSession(
            root=root,
            date=date,
            utimes=utimes,
            gt_path=gt,
            images_dir=root / "images" / date / "lb3",
            tarball=tar_path,
            stored_size=(width, height),
        )

    return make


@dataclass(frozen=True)
class ConvertedSample:
    """The built-in sample at a small size, converted with the shipped model (shared by tests)."""

    root: Path
    dates: tuple[str, str]
    database: Path
    queries: Path


@pytest.fixture(scope="session")
def converted_sample(tmp_path_factory: pytest.TempPathFactory) -> ConvertedSample:
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.sample import generate_sample
    from relattr_viz.sources.nclt.session import locate_session

    base = tmp_path_factory.mktemp("converted-sample")
    info = generate_sample(base / "sample", seed=0, frames_per_session=120, image_size=(96, 128))
    describer = load_describer()
    outs = []
    for s in info.sessions:
        out = base / f"{s.date}.mcap"
        convert_session(
            locate_session(info.root, s.date), out, ConvertOptions(scale=1.0, workers=1), model=describer
        )
        outs.append(out)
    return ConvertedSample(
        root=info.root,
        dates=(info.sessions[0].date, info.sessions[1].date),
        database=outs[0],
        queries=outs[1],
    )


# -- a real local Ray cluster for the cluster tests (tests/cluster/, tests/faults/) ---------------


@dataclass(frozen=True)
class RayTestCluster:
    """A ``ray start --head --block`` of this test session, on 127.0.0.1 only."""

    address: str
    pid: int  # the `ray start --block` process: every process of the cluster descends from it
    temp_dir: Path


def _free_port() -> int:
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.fixture(scope="session")
def ray_cluster() -> Iterator[RayTestCluster]:
    """One cluster for the whole test session: 2 CPUs, token authentication with a private token,
    Ray's local-only mode (every socket on loopback), stopped by SIGTERM to its own process only."""
    import os
    import secrets
    import shutil
    import signal
    import subprocess
    import sys
    import tempfile
    import time

    if "ray" in sys.modules:
        pytest.fail("Ray was imported before the cluster fixture could set its local-only mode")
    temp = Path(tempfile.mkdtemp(prefix="rt", dir="/tmp"))  # short: Ray keeps unix sockets under it
    token = temp / "token"
    token.write_text(secrets.token_hex(32) + "\n")
    token.chmod(0o600)
    env = {
        "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
        "RAY_USAGE_STATS_ENABLED": "0",
        "RAY_AUTH_TOKEN_PATH": str(token),
    }
    mp = pytest.MonkeyPatch()
    for k, v in env.items():
        mp.setenv(k, v)
    mp.delenv("RAY_ADDRESS", raising=False)
    mp.delenv("RAY_AUTH_TOKEN", raising=False)
    port = _free_port()
    log = temp / "ray-start.log"
    cmd = [
        str(Path(sys.executable).parent / "ray"),
        "start",
        "--head",
        "--block",
        f"--port={port}",
        "--num-cpus=2",
        f"--temp-dir={temp / 'r'}",
        "--include-dashboard=false",
        "--node-ip-address=127.0.0.1",
    ]
    # no drain on SIGTERM: nothing serves traffic, and the 30 s wait would only slow the suite
    proc_env = {**os.environ, "RAY_GRACEFUL_SHUTDOWN_DRAIN_TIMEOUT_S": "0"}
    with log.open("wb") as out:
        proc = subprocess.Popen(cmd, env=proc_env, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 90
        while b"Ray runtime started" not in log.read_bytes():
            if proc.poll() is not None or time.monotonic() > deadline:
                pytest.fail(f"ray start did not come up: {log.read_text(errors='replace')[-2000:]}")
            time.sleep(0.2)
        yield RayTestCluster(address=f"127.0.0.1:{port}", pid=proc.pid, temp_dir=temp)
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
            try:
                proc.wait(timeout=60)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait(timeout=10)
        mp.undo()
        shutil.rmtree(temp, ignore_errors=True)


# -- the Rerun recording tests (tests/viz/, tests/stages/test_record.py) -------------------------


@pytest.fixture
def strict() -> Iterator[None]:
    """Rerun's strict mode while logging: a malformed archetype raises instead of being dropped."""
    import rerun as rr

    before = rr.strict_mode()
    rr.set_strict_mode(True)
    try:
        yield
    finally:
        rr.set_strict_mode(before)
