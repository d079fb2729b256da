"""Write the built-in sample: two sessions of the sample campus in NCLT's on-disk layout.

Layout under ``out_dir`` (the same as an unpacked NCLT download, Cam5 only)::

    images/<date>/lb3/Cam5/<utime>.tiff       forward camera, stored on its side
    ground_truth/groundtruth_<date>.csv      no header; a NaN first row, then utime,x,y,z,roll,pitch,yaw
    sample_world.json                        the campus (roads, blocks, buildings, trees) for drawing

The summer session (2026-06-21) and the winter session (2026-12-21) drive through the same campus:
the winter drive mostly retraces the summer one in the same direction, as NCLT's sessions do, but
starts later along it, goes round a block here and there and ends on streets of its own. Both
start at 14:00 local time (Ann Arbor: UTC-4 in June, UTC-5 in December).
Ground truth is sampled at 50 Hz; camera frames sit on a 5 Hz clock that never coincides with a
ground-truth row, and are subsampled by distance to ``frames_per_session`` frames.
"""

from __future__ import annotations

import json
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from datetime import datetime, timedelta, timezone
from io import BytesIO
from pathlib import Path

import cv2
import numpy as np
import numpy.typing as npt

from relattr_viz.atomic import atomic_write
from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.limits import resolve_workers
from relattr_viz.progress import StageProgress
from relattr_viz.sample.campus import build_world
from relattr_viz.sample.render import Renderer
from relattr_viz.sample.route import Trajectory, drive, follow_route, plan_route
from relattr_viz.sample.season import SUMMER, WINTER, Season
from relattr_viz.sample.world import World

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "SAMPLE_DATES",
    "SampleInfo",
    "SessionInfo",
    "generate_sample",
    "plan_sessions",
]

DEFAULT_IMAGE_SIZE = (308, 404)
"""Upright (width, height): a quarter-size Ladybug3 frame (stored on its side as 404 x 308)."""
GT_RATE_HZ = 50.0
CAMERA_RATE_HZ = 5.0
CAMERA_PHASE_S = 0.0093
"""Offset of the camera clock from the ground-truth clock, so no image time equals a row time."""
MIN_COMMON_CELLS = 15
ROUTE_LENGTHS = (2400.0, 2100.0)


@dataclass(frozen=True)
class _Day:
    date: str
    season: Season
    utc_offset_h: int


_DAYS = (_Day("2026-06-21", SUMMER, -4), _Day("2026-12-21", WINTER, -5))
#: the dates of the sample's sessions, database first
SAMPLE_DATES: tuple[str, ...] = tuple(day.date for day in _DAYS)


@dataclass(frozen=True)
class SessionInfo:
    """One written session."""

    date: str
    season: str
    frames: int
    image_dir: Path
    ground_truth: Path
    first_utime: int
    last_utime: int
    route_length_m: float
    duration_s: float
    cells: tuple[int, ...]
    """Grid cells that hold at least one of this session's frames."""


@dataclass(frozen=True, eq=False)
class SampleInfo:
    """What :func:`generate_sample` wrote."""

    root: Path
    sessions: tuple[SessionInfo, ...]
    world: World
    common_cells: tuple[int, ...]
    """Grid cells with frames from every session."""
    image_size: tuple[int, int]
    """Upright (width, height)."""
    seconds: float

    @property
    def dates(self) -> tuple[str, ...]:
        return tuple(s.date for s in self.sessions)

    @property
    def frame_counts(self) -> tuple[int, ...]:
        return tuple(s.frames for s in self.sessions)


def _cells(grid: PlaceGrid, north: np.ndarray, east: np.ndarray) -> set[int]:  # type: ignore[type-arg]
    c = grid.classify(north, east)
    return {int(v) for v in np.unique(c) if v != NO_CLASS}


def plan_sessions(world: World, seed: int) -> tuple[Trajectory, Trajectory]:
    """The summer and winter drives: a seeded random summer route, and a winter route that mostly
    retraces it in the same direction with detours (:func:`~relattr_viz.sample.route.follow_route`);
    the first seeded pair that shares at least ``MIN_COMMON_CELLS`` grid cells and differs in at
    least one (independent of the frame count)."""
    for attempt in range(200):
        rng = np.random.default_rng([seed, 2, attempt])
        summer = plan_route(world, rng, ROUTE_LENGTHS[0])
        winter = follow_route(world, rng, summer, ROUTE_LENGTHS[1])
        trajs = (drive(summer, rng, rate_hz=GT_RATE_HZ), drive(winter, rng, rate_hz=GT_RATE_HZ))
        a, b = (_cells(world.grid, t.north, t.east) for t in trajs)
        if len(a & b) >= MIN_COMMON_CELLS and a != b:
            return trajs[0], trajs[1]
    raise ConfigError(f"no pair of routes shares {MIN_COMMON_CELLS} grid cells for seed {seed}")


def frame_times(traj: Trajectory, count: int) -> np.ndarray:  # type: ignore[type-arg]
    """``count`` strictly increasing camera times, evenly spaced by distance, on the 5 Hz clock."""
    period = 1.0 / CAMERA_RATE_HZ
    ticks_total = int((traj.duration - 2 * period) // period)
    if count < 1 or count > ticks_total // 2:
        raise ConfigError(f"frames_per_session must be in 1..{ticks_total // 2} for this route, got {count}")
    s_target = (np.arange(count) + 0.5) * traj.length / count
    t = traj.time_at_distance(s_target)
    k = np.clip(np.round((t - CAMERA_PHASE_S) / period).astype(np.int64), 1, ticks_total)
    for i in range(1, count):  # a tick may repeat where the robot is slow: push it on
        k[i] = max(k[i], k[i - 1] + 1)
    if k[-1] > ticks_total:
        raise ConfigError(f"frames_per_session {count} is too many for a {traj.duration:.0f} s drive")
    return np.asarray(k * period + CAMERA_PHASE_S, dtype=np.float64)


def _epoch_us(day: _Day) -> int:
    start = datetime.fromisoformat(day.date).replace(
        hour=14, tzinfo=timezone(timedelta(hours=day.utc_offset_h))
    )
    return round(start.timestamp() * 1e6)


def _ground_truth_csv(traj: Trajectory, t0_us: int) -> bytes:
    utime = t0_us + np.round(traj.t * 1e6).astype(np.int64)
    buf = BytesIO()
    buf.write(f"{int(utime[0]) - 7000},nan,nan,nan,nan,nan,nan\n".encode())
    cols = [
        traj.north.tolist(),
        traj.east.tolist(),
        traj.z.tolist(),
        traj.roll.tolist(),
        traj.pitch.tolist(),
        traj.yaw.tolist(),
    ]
    fmt = "%d,%.9f,%.9f,%.9f,%.9f,%.9f,%.9f"
    buf.write(("\n".join(fmt % row for row in zip(utime.tolist(), *cols, strict=True)) + "\n").encode())
    return buf.getvalue()


def _write_bytes(path: Path, data: bytes, force: bool) -> None:
    with atomic_write(path, force=force) as fh:
        fh.write(data)


def _write_frame(path: Path, data: bytes, force: bool) -> None:
    """Write one frame whole or not at all, without fsync: hundreds of fsyncs would dominate the
    run, and a sample frame lost to a power cut is regenerated by running again."""
    with atomic_write(path, force=force, durable=False) as fh:
        fh.write(data)


_FrameJob = tuple[int, float, float, float, float, float]
"""(utime, north, east, roll, pitch, yaw) of one frame to render."""
_CHUNK = 25


def _render_chunk(renderer: Renderer, img_dir: Path, frames: list[_FrameJob], force: bool) -> int:
    """Render and write ``frames`` (runs in a worker process when ``workers > 1``)."""
    for ut, north, east, roll, pitch, yaw in frames:
        upright = renderer.render(north, east, yaw, pitch=pitch, roll=roll)
        ok, enc = cv2.imencode(".tiff", cv2.rotate(upright, cv2.ROTATE_90_COUNTERCLOCKWISE))
        if not ok:
            raise OutputError("OpenCV could not encode a TIFF", img_dir / f"{ut}.tiff")
        _write_frame(img_dir / f"{ut}.tiff", enc.tobytes(), force)
    return len(frames)


def _run_jobs(
    jobs: list[tuple[str, Renderer, Path, list[_FrameJob]]],
    workers: int,
    force: bool,
    progress: StageProgress | None,
    total: int,
) -> None:
    """Render all chunks, in this process or in ``workers`` processes; report progress per chunk."""
    done = 0
    if workers == 1:
        for stage, renderer, img_dir, frames in jobs:
            done += _render_chunk(renderer, img_dir, frames, force)
            if progress is not None:
                progress(stage, done, total)
        return
    with ProcessPoolExecutor(max_workers=workers) as pool:
        futures = {pool.submit(_render_chunk, r, d, f, force): stage for stage, r, d, f in jobs}
        for fut in as_completed(futures):
            done += fut.result()
            if progress is not None:
                progress(futures[fut], done, total)


def generate_sample(
    out_dir: Path,
    seed: int = 0,
    frames_per_session: int = 400,
    image_size: tuple[int, int] = DEFAULT_IMAGE_SIZE,
    progress: StageProgress | None = None,
    force: bool = False,
    workers: int = 1,
) -> SampleInfo:
    """Build the campus for ``seed`` and write both sessions under ``out_dir``.

    ``image_size`` is the upright (width, height); files are stored rotated 90 degrees
    counter-clockwise, so ``cv2.ROTATE_90_CLOCKWISE`` makes them upright, as with NCLT. Existing
    sample files are replaced only with ``force``. ``workers > 1`` renders in that many processes
    (the files are the same). Same arguments, byte-identical files.
    ``progress(stage, done, total)`` is called after every chunk of frames.
    """
    started = time.perf_counter()
    out_dir = Path(out_dir)
    width, height = _check_request(out_dir, image_size, frames_per_session, workers, force)
    world = build_world(seed)
    trajs = plan_sessions(world, seed)
    times = [frame_times(t, frames_per_session) for t in trajs]
    jobs: list[tuple[str, Renderer, Path, list[_FrameJob]]] = []
    prepared: list[_Prepared] = []
    for day, traj, t_img in zip(_DAYS, trajs, times, strict=True):
        session, renderer, frames = _prepare(out_dir, world, (day, traj, t_img), (width, height), force)
        # Each chunk ships its renderer to a worker: fewer, larger chunks when rendering in parallel.
        chunk = _CHUNK if workers == 1 else max(_CHUNK, -(-len(frames) // 8))
        for k in range(0, len(frames), chunk):
            jobs.append((f"render {day.date}", renderer, session.img_dir, frames[k : k + chunk]))
        prepared.append(session)
    _run_jobs(jobs, workers, force, progress, total=sum(len(j[3]) for j in jobs))
    sessions = [_finish(session, world) for session in prepared]
    _write_bytes(
        out_dir / "sample_world.json", (json.dumps(world.to_dict(), indent=1) + "\n").encode(), force=True
    )
    common = set(sessions[0].cells).intersection(*(s.cells for s in sessions[1:]))
    return SampleInfo(
        root=out_dir,
        sessions=tuple(sessions),
        world=world,
        common_cells=tuple(sorted(common)),
        image_size=(width, height),
        seconds=time.perf_counter() - started,
    )


def _check_request(
    out_dir: Path, image_size: tuple[int, int], frames_per_session: int, workers: int, force: bool
) -> tuple[int, int]:
    """The upright (width, height); ConfigError or OutputError, before any work, for what cannot be."""
    width, height = (int(v) for v in image_size)
    if width < 8 or height < 8:
        raise ConfigError(f"image_size {image_size} is too small (at least 8 x 8)")
    resolve_workers(workers)
    if frames_per_session < 1:
        raise ConfigError(f"frames_per_session must be at least 1, got {frames_per_session}")
    if not force:
        for day in _DAYS:
            for p in (
                out_dir / "ground_truth" / f"groundtruth_{day.date}.csv",
                out_dir / "images" / day.date,
            ):
                if p.exists():
                    raise OutputError("is off, and the output already exists", p, option="force")
    return width, height


@dataclass(frozen=True)
class _Prepared:
    """One session on its way: its drive and frame times, where it is written, and its frames'
    poses and times."""

    day: _Day
    traj: Trajectory
    t_img: npt.NDArray[np.float64]
    gt_path: Path
    img_dir: Path
    poses: npt.NDArray[np.float64]
    utimes: npt.NDArray[np.int64]


def _prepare(
    out_dir: Path,
    world: World,
    plan: tuple[_Day, Trajectory, npt.NDArray[np.float64]],
    size: tuple[int, int],
    force: bool,
) -> tuple[_Prepared, Renderer, list[_FrameJob]]:
    """Write the session's ground truth and make its image folder; its renderer and frames."""
    day, traj, t_img = plan
    t0 = _epoch_us(day)
    gt_path = out_dir / "ground_truth" / f"groundtruth_{day.date}.csv"
    _write_bytes(gt_path, _ground_truth_csv(traj, t0), force)
    img_dir = out_dir / "images" / day.date / "lb3" / "Cam5"
    try:
        img_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the image folder: {exc.strerror or exc}", img_dir) from exc
    renderer = Renderer(world, day.season, width=size[0], height=size[1])
    poses = traj.at(t_img)
    utimes = t0 + np.round(t_img * 1e6).astype(np.int64)
    frames = [
        (int(ut), float(p[0]), float(p[1]), float(p[3]), float(p[4]), float(p[5]))
        for ut, p in zip(utimes.tolist(), poses, strict=True)
    ]
    return _Prepared(day, traj, t_img, gt_path, img_dir, poses, utimes), renderer, frames


def _finish(session: _Prepared, world: World) -> SessionInfo:
    """Remove the frames of an earlier run (replaced with ``force``) that this one did not write;
    what was written."""
    keep = {f"{ut}.tiff" for ut in session.utimes.tolist()}
    for stale in sorted(session.img_dir.glob("*.tiff")):
        if stale.name not in keep:
            stale.unlink()
    utimes, poses = session.utimes, session.poses
    return SessionInfo(
        date=session.day.date,
        season=session.day.season.name,
        frames=len(session.t_img),
        image_dir=session.img_dir,
        ground_truth=session.gt_path,
        first_utime=int(utimes[0]),
        last_utime=int(utimes[-1]),
        route_length_m=session.traj.length,
        duration_s=session.traj.duration,
        cells=tuple(sorted(_cells(world.grid, poses[:, 0], poses[:, 1]))),
    )
