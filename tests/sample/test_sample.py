"""The built-in sample campus: layout, ground truth, orientation, determinism, place dependence."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest

from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.grid import NO_CLASS, PlaceGrid
from relattr_viz.sample import (
    SUMMER,
    WINTER,
    Block,
    Renderer,
    SampleInfo,
    World,
    Zone,
    build_world,
    generate_sample,
    plan_sessions,
)
from relattr_viz.sample.route import LANE_OFFSET
from relattr_viz.sample.world import SETBACK
from relattr_viz.sources.nclt.groundtruth import load_groundtruth
from relattr_viz.sources.nclt.images import iter_folder
from relattr_viz.sources.nclt.session import locate_session

FRAMES = 6
LANE = SETBACK + LANE_OFFSET
"""How far south of a lot's south edge the eastbound lane of the road there runs."""
SIZE = (48, 64)  # upright width x height


@pytest.fixture(scope="module")
def sample(tmp_path_factory: pytest.TempPathFactory) -> SampleInfo:
    return generate_sample(
        tmp_path_factory.mktemp("sample"), seed=0, frames_per_session=FRAMES, image_size=SIZE
    )


def _load_gt(path: Path) -> np.ndarray:  # type: ignore[type-arg]
    return np.loadtxt(path, delimiter=",", dtype=np.float64)


def _image_files(info: SampleInfo, date: str) -> list[Path]:
    return sorted((info.root / "images" / date / "lb3" / "Cam5").glob("*.tiff"))


def test_layout(sample: SampleInfo) -> None:
    assert sample.dates == ("2026-06-21", "2026-12-21")
    assert sample.frame_counts == (FRAMES, FRAMES)
    for date in sample.dates:
        assert (sample.root / "ground_truth" / f"groundtruth_{date}.csv").is_file()
        files = _image_files(sample, date)
        assert len(files) == FRAMES
        assert all(f.stem.isdigit() for f in files)
    assert (sample.root / "sample_world.json").is_file()
    assert not list(sample.root.rglob(".*partial*"))


def test_ground_truth_parses_and_brackets_images(sample: SampleInfo) -> None:
    for session in sample.sessions:
        gt = _load_gt(session.ground_truth)
        assert gt.shape[1] == 7
        assert np.isfinite(gt[0, 0]) and np.all(np.isnan(gt[0, 1:]))
        body = gt[1:]
        assert np.all(np.isfinite(body))
        assert np.all(np.diff(body[:, 0]) > 0)
        assert gt[0, 0] < body[0, 0]
        utimes = np.array([int(f.stem) for f in _image_files(sample, session.date)], dtype=np.int64)
        assert np.all(np.diff(utimes) > 0)
        assert utimes[0] > body[0, 0] and utimes[-1] < body[-1, 0]
        assert not np.isin(utimes, body[:, 0].astype(np.int64)).any()  # between rows, as in NCLT
        # Realistic speed (about 1 to 1.5 m/s on average) and yaw along the direction of travel.
        dt = np.diff(body[:, 0]) * 1e-6
        step = np.hypot(np.diff(body[:, 1]), np.diff(body[:, 2]))
        speed = step.sum() / dt.sum()
        assert 0.9 < speed < 1.6
        moving = step > 0.01
        heading = np.arctan2(np.diff(body[:, 2]), np.diff(body[:, 1]))[moving]
        err = np.angle(np.exp(1j * (heading - body[1:, 6][moving])))
        assert np.median(np.abs(err)) < 0.02
        assert np.all(np.abs(body[:, 4:6]) < 0.05)  # small roll and pitch


def test_utimes_match_dates(sample: SampleInfo) -> None:
    import datetime as dt

    for session in sample.sessions:
        when = dt.datetime.fromtimestamp(session.first_utime / 1e6, tz=dt.timezone.utc)
        assert when.date().isoformat() == session.date
        assert 17 <= when.hour <= 20  # about 14:00 local in Ann Arbor


def test_stored_on_its_side_with_sky_on_top_after_rotation(sample: SampleInfo) -> None:
    w, h = SIZE
    for date in sample.dates:
        for f in _image_files(sample, date):
            stored = cv2.imread(str(f), cv2.IMREAD_COLOR)
            assert stored is not None and stored.shape == (w, h, 3)
            upright = cv2.cvtColor(cv2.rotate(stored, cv2.ROTATE_90_CLOCKWISE), cv2.COLOR_BGR2GRAY)
            top, bottom = upright[: h // 6].astype(float), upright[-h // 6 :].astype(float)
            assert top.mean() > bottom.mean()  # the sky is brighter than the road


def test_same_seed_same_bytes(sample: SampleInfo, tmp_path: Path) -> None:
    again = generate_sample(tmp_path / "again", seed=0, frames_per_session=FRAMES, image_size=SIZE)
    for a in sorted(p for p in sample.root.rglob("*") if p.is_file()):
        b = again.root / a.relative_to(sample.root)
        assert b.read_bytes() == a.read_bytes(), a.name


def test_progress_and_force(tmp_path: Path) -> None:
    calls: list[tuple[str, int, int]] = []
    generate_sample(tmp_path, frames_per_session=3, image_size=(16, 16), progress=lambda *a: calls.append(a))
    done = [c[1] for c in calls]
    assert done == sorted(done) and done[-1] == 6 and {c[2] for c in calls} == {6}
    assert {c[0] for c in calls} == {"render 2026-06-21", "render 2026-12-21"}
    # Replacing with fewer frames leaves no stale frames of the first run behind.
    info = generate_sample(tmp_path, frames_per_session=2, image_size=(16, 16), force=True)
    for s in info.sessions:
        assert len(list(s.image_dir.glob("*.tiff"))) == 2
    assert not list(tmp_path.rglob(".*partial*"))


def test_parallel_rendering_writes_the_same_files(sample: SampleInfo, tmp_path: Path) -> None:
    par = generate_sample(tmp_path, seed=0, frames_per_session=FRAMES, image_size=SIZE, workers=2)
    files = sorted(p.relative_to(sample.root) for p in sample.root.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(par.root) for p in par.root.rglob("*") if p.is_file())
    for rel in files:
        assert (par.root / rel).read_bytes() == (sample.root / rel).read_bytes(), rel


def test_refuses_to_overwrite_without_force(sample: SampleInfo) -> None:
    with pytest.raises(OutputError):
        generate_sample(sample.root, seed=0, frames_per_session=FRAMES, image_size=SIZE)


def test_bad_arguments() -> None:
    with pytest.raises(ConfigError):
        generate_sample(Path("/nonexistent-never-written"), frames_per_session=0)
    with pytest.raises(ConfigError):
        generate_sample(Path("/nonexistent-never-written"), image_size=(4, 4))
    with pytest.raises(ConfigError):
        generate_sample(Path("/nonexistent-never-written"), workers=0)
    with pytest.raises(ConfigError):
        generate_sample(Path("/nonexistent-never-written"), frames_per_session=10**6)


def test_sessions_share_enough_cells() -> None:
    world = build_world(0)
    summer, winter = plan_sessions(world, 0)
    grid = PlaceGrid()
    a = set(grid.classify(summer.north, summer.east).tolist()) - {NO_CLASS}
    b = set(grid.classify(winter.north, winter.east).tolist()) - {NO_CLASS}
    assert len(a & b) >= 12
    assert a != b  # different routes


def test_winter_mostly_retraces_summer_in_the_same_direction() -> None:
    """As in NCLT, the second drive mostly follows the first one's streets the same way round,
    but not everywhere (a later start, detours round a block, streets of its own at the end)."""
    world = build_world(0)
    summer, winter = plan_sessions(world, 0)
    s_pos = np.stack([summer.north[::50], summer.east[::50]], axis=1)  # every 1.25 m or so
    s_yaw = summer.yaw[::50]
    w_pos = np.stack([winter.north[::100], winter.east[::100]], axis=1)
    w_yaw = winter.yaw[::100]
    d = np.hypot(*(w_pos[:, None, :] - s_pos[None, :, :]).transpose(2, 0, 1))
    # Near the summer path *and* heading the same way (within 30 degrees) at one of its poses there.
    same_way = np.abs(np.angle(np.exp(1j * (w_yaw[:, None] - s_yaw[None, :])))) < np.deg2rad(30)
    followed = ((d < 3.0) & same_way).any(axis=1)
    assert followed.mean() > 0.6
    assert followed.mean() < 0.98


def test_zones_are_per_grid_cell() -> None:
    """Every lot lies in one grid cell, all lots of a cell share its zone, and a cell's zone differs
    from its west and south neighbours' zones."""
    world = build_world(0)
    grid = world.grid
    zone_of: dict[int, Zone] = {}
    for lot in world.blocks:
        e0, n0, e1, n1 = lot.bounds
        inset = np.array([0.01, 0.01, -0.01, -0.01])
        corners = grid.classify(
            np.array([n0, n0, n1, n1]) + inset, np.array([e0, e1, e0, e1]) + inset[[0, 2, 0, 2]]
        )
        assert len(set(corners.tolist())) == 1
        cell = int(corners[0])
        assert zone_of.setdefault(cell, lot.zone) is lot.zone
    for cell, zone in zone_of.items():
        row, col = divmod(cell, grid.cols)
        for nb in ((row, col - 1), (row - 1, col)):
            other = zone_of.get(nb[0] * grid.cols + nb[1]) if min(nb) >= 0 else None
            assert other is not zone
    assert len(zone_of) > 50


def test_frames_cover_common_cells_and_differ_between_cells(tmp_path: Path) -> None:
    info = generate_sample(tmp_path, seed=0, frames_per_session=120, image_size=(24, 32))
    assert len(info.common_cells) >= 12
    grid = PlaceGrid()
    s = info.sessions[0]
    gt = _load_gt(s.ground_truth)[1:]
    files = _image_files(info, s.date)
    ut = np.array([int(f.stem) for f in files], dtype=np.float64)
    cells = grid.classify(np.interp(ut, gt[:, 0], gt[:, 1]), np.interp(ut, gt[:, 0], gt[:, 2]))
    imgs = np.stack([cv2.imread(str(f), cv2.IMREAD_GRAYSCALE).astype(np.float64) for f in files])
    same = [np.abs(imgs[i] - imgs[i + 1]).mean() for i in range(len(files) - 1) if cells[i] == cells[i + 1]]
    rng = np.random.default_rng(0)
    pairs = [tuple(rng.choice(len(files), 2, replace=False)) for _ in range(300)]
    other = [np.abs(imgs[i] - imgs[j]).mean() for i, j in pairs if cells[i] != cells[j]]
    assert len(same) > 20 and len(other) > 100
    assert np.mean(other) > 1.2 * np.mean(same)


def test_world_has_every_zone_and_is_deterministic() -> None:
    a, b = build_world(3), build_world(3)
    assert {blk.zone for blk in a.blocks} == set(Zone)
    assert a.buildings == b.buildings and a.trees == b.trees
    assert np.array_equal(a.ground, b.ground)
    assert build_world(4).buildings != a.buildings
    heights = [bl.height for bl in a.buildings]
    assert min(heights) < 8 and max(heights) > 30


def _roadside_lot(world: World, zone: Zone) -> Block:
    """The first lot of ``zone`` whose south edge borders an east-west road other than the
    southernmost (so ``LANE`` south of that edge is the eastbound lane, with the same cell's lots on
    both sides)."""
    return next(
        b
        for b in world.blocks
        if b.zone is zone
        and b.bounds[2] - b.bounds[0] > 25
        and any(abs(b.bounds[1] - (rn + SETBACK)) < 1e-6 for rn in world.road_north[1:])
    )


def _view(renderer: Renderer, north: float, east: float, yaw: float) -> np.ndarray:  # type: ignore[type-arg]
    return cv2.cvtColor(renderer.render(north, east, yaw), cv2.COLOR_BGR2GRAY).astype(np.float64)


def test_views_depend_on_place_more_than_on_a_small_step() -> None:
    world = build_world(0)
    r = Renderer(world, SUMMER, width=96, height=128)
    near, far = [], []
    for zone_a, zone_b in (
        (Zone.DOWNTOWN, Zone.FIELD),
        (Zone.WOODS, Zone.PARKING),
        (Zone.LOWRISE, Zone.DOWNTOWN),
    ):
        ba, bb = _roadside_lot(world, zone_a), _roadside_lot(world, zone_b)
        na, ea = ba.bounds[1] - LANE, ba.bounds[0] + 10.0
        nb, eb = bb.bounds[1] - LANE, bb.bounds[0] + 10.0
        va, va2, vb = (
            _view(r, na, ea, np.pi / 2),
            _view(r, na, ea + 1.5, np.pi / 2),
            _view(r, nb, eb, np.pi / 2),
        )
        near.append(np.abs(va - va2).mean())
        far.append(np.abs(va - vb).mean())
    assert min(far) > 2 * max(near)


def test_zones_look_different() -> None:
    """Downtown fills the upper image with walls; a field leaves it to the sky."""
    world = build_world(0)
    r = Renderer(world, SUMMER, width=96, height=128)

    def sky_fraction(zone: Zone) -> float:
        blk = _roadside_lot(world, zone)
        img = r.render(blk.bounds[1] - LANE, blk.bounds[0] + 15.0, np.pi / 2).astype(np.float64)
        upper = img[: 128 // 2 - 4]
        blue = (upper[..., 0] > upper[..., 2] + 25) | (upper.mean(axis=-1) > 200)
        return float(blue.mean())

    assert sky_fraction(Zone.FIELD) > sky_fraction(Zone.DOWNTOWN) + 0.15


def test_seasons_differ() -> None:
    world = build_world(0)
    blk = _roadside_lot(world, Zone.CAMPUS)
    pose = (blk.bounds[1] - LANE, blk.bounds[0] + 10.0, np.pi / 2)
    s = Renderer(world, SUMMER, width=64, height=80).render(*pose).astype(np.float64)
    w = Renderer(world, WINTER, width=64, height=80).render(*pose).astype(np.float64)
    # Winter: snow-covered ground is brighter and greyer than green summer lawn; the sky is less blue.
    assert np.abs(s - w).mean() > 15
    sky_s, sky_w = s[:10].mean(axis=(0, 1)), w[:10].mean(axis=(0, 1))
    assert sky_s[0] - sky_s[2] > sky_w[0] - sky_w[2] + 20


def test_project_reader_reads_the_sample(sample: SampleInfo) -> None:
    """The project's own NCLT reader finds, parses and matches the sample like a real session."""
    grid = PlaceGrid()
    for s in sample.sessions:
        src = locate_session(sample.root, s.date)
        gt = load_groundtruth(src.groundtruth)
        assert gt.nonfinite_dropped == 1
        frames = list(iter_folder(src.images, 5))
        assert [f.utime for f in frames] == sorted(f.utime for f in frames)
        assert len(frames) == s.frames
        look = gt.lookup([f.utime for f in frames])
        assert look.ok.all()
        cells = set(grid.classify(look.xyz[:, 0], look.xyz[:, 1]).tolist()) - {NO_CLASS}
        assert cells == set(s.cells)
