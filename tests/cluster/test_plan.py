"""The parts of the cluster commands that need no Ray: planning, checking outputs, the matrix."""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.cluster.engine import is_loopback
from relattr_viz.cluster.plan import plan_jobs
from relattr_viz.cluster.verify import check_output
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session, creation_time
from relattr_viz.errors import ConfigError
from relattr_viz.grid import GridSpec
from relattr_viz.localization import ProtocolConfig
from relattr_viz.runs.matrix import Cell, MatrixRun, SessionEntry, collect_mcaps, resolve_pairs
from relattr_viz.sources.nclt.session import locate_session, nclt_sessions
from relattr_viz.viz.matrix_view import column_key, heatmap_rgb, method_trends
from tests.conftest import FakeSession
from tests.helpers.paths import REPO


def test_loopback_addresses() -> None:
    for a in ("127.0.0.1:6379", "localhost:1", "ray://127.0.0.1:10001", "[::1]:6379", "127.3.2.1"):
        assert is_loopback(a), a
    for a in ("10.0.0.5:6379", "head.example.org:6379", "ray://192.168.1.2:10001", "[fe80::1]:1"):
        assert not is_loopback(a), a


def test_creation_time_honours_source_date_epoch() -> None:
    assert creation_time("1767225600") == "2026-01-01T00:00:00+00:00"
    assert creation_time(None).endswith("+00:00")
    with pytest.raises(ConfigError, match="SOURCE_DATE_EPOCH"):
        creation_time("yesterday")
    with pytest.raises(ConfigError, match="created_utc"):
        ConvertOptions(created_utc="soon").validate()


def test_created_utc_is_not_an_option_and_fixes_the_bytes(
    make_session: Callable[..., FakeSession], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    s = make_session(n_frames=4)
    src = locate_session(s.root, s.date)
    a, b, c = tmp_path / "a.mcap", tmp_path / "b.mcap", tmp_path / "c.mcap"
    convert_session(src, a, ConvertOptions(workers=1, created_utc="2026-01-01T00:00:00+00:00"))
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")
    convert_session(src, b, ConvertOptions(workers=1))
    assert a.read_bytes() == b.read_bytes()
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225601")
    convert_session(src, c, ConvertOptions(workers=1))
    assert a.read_bytes() != c.read_bytes()
    from relattr_viz.mcapio.reader import SessionReader

    with SessionReader(a) as r:
        assert r.info.metadata["created_utc"] == "2026-01-01T00:00:00+00:00"
        assert "created_utc" not in r.info.metadata["options"]


def test_plan_jobs_for_an_nclt_root(make_session: Callable[..., FakeSession], tmp_path: Path) -> None:
    a = make_session(date="2012-01-08", tarball=True)
    root = a.root
    (root / "images" / "2012-02-04" / "lb3").mkdir(parents=True)
    (root / "images" / "notes").mkdir()
    assert nclt_sessions(root) == ["2012-01-08", "2012-02-04"]
    jobs = plan_jobs([root], [], True, tmp_path / "out")
    assert [(j.session, j.out.name, j.fmt) for j in jobs] == [
        ("2012-01-08", "2012-01-08.mcap", "nclt"),
        ("2012-02-04", "2012-02-04.mcap", "nclt"),
    ]
    assert [j.session for j in plan_jobs([root], ["2012-02-04", "2012-02-04"], False, tmp_path)] == [
        "2012-02-04"
    ]
    with pytest.raises(ConfigError, match="session is needed") as no_date:
        plan_jobs([root], [], False, tmp_path)
    assert no_date.value.option == "session" and no_date.value.path == root
    with pytest.raises(ConfigError, match="not both") as both:
        plan_jobs([root], ["2012-01-08"], True, tmp_path)
    assert both.value.option == "session" and "--" not in str(both.value)
    with pytest.raises(ConfigError, match="both be written"):
        plan_jobs([root, root], ["2012-01-08"], False, tmp_path)


def test_plan_jobs_for_vpr_folders(tmp_path: Path) -> None:
    import cv2

    folders = []
    for role in ("database", "queries"):
        d = tmp_path / "ds" / "images" / "test" / role
        d.mkdir(parents=True)
        ok, buf = cv2.imencode(".jpg", np.zeros((8, 8, 3), np.uint8))
        assert ok
        (d / "@0543256.96@4178906.46@10@S@@@@@@@@@@@.jpg").write_bytes(buf.tobytes())
        folders.append(d)
    jobs = plan_jobs(folders, [], False, tmp_path / "out")
    assert [(j.fmt, j.out.name) for j in jobs] == [
        ("vpr", "ds_test_database.mcap"),
        ("vpr", "ds_test_queries.mcap"),
    ]


def test_check_output_finds_what_differs(make_session: Callable[..., FakeSession], tmp_path: Path) -> None:
    s = make_session(n_frames=6)
    src = locate_session(s.root, s.date)
    options = ConvertOptions(workers=1)
    out = tmp_path / "s.mcap"
    convert_session(src, out, options)
    assert check_output(out, src, options, None) is None
    assert check_output(out, src, replace(options, scale=0.5), None) is None  # the NCLT default, resolved
    assert "other options (jpeg_quality 90, now 80)" in str(
        check_output(out, src, replace(options, jpeg_quality=80), None)
    )
    assert "other options (every 1, now 2)" in str(check_output(out, src, replace(options, every=2), None))
    assert "another place grid" in str(
        check_output(out, src, replace(options, grid=GridSpec(cols=5, rows=5)), None)
    )
    from relattr_viz.conversion.describer import load_describer

    channel = load_describer(REPO / "relattr_viz/models/gist.safetensors")
    assert "this run writes those of gist" in str(check_output(out, src, options, channel.channel_info()))
    data = bytearray(out.read_bytes())
    damaged = tmp_path / "d.mcap"
    data[len(data) // 3] ^= 0xFF
    damaged.write_bytes(bytes(data))
    assert "not a complete converted session" in str(check_output(damaged, src, options, None))
    damaged.write_bytes(out.read_bytes()[:-100])
    assert "not a complete converted session" in str(check_output(damaged, src, options, None))


def test_collect_and_pairs(tmp_path: Path) -> None:
    for n in ("b.mcap", "a.mcap", ".a.mcap.partial-1", "notes.txt"):
        (tmp_path / n).write_bytes(b"")
    assert [p.name for p in collect_mcaps([tmp_path, tmp_path / "a.mcap"])] == ["a.mcap", "b.mcap"]
    with pytest.raises(ConfigError, match="at least two"):
        collect_mcaps([tmp_path / "a.mcap"])
    entries = [SessionEntry(tmp_path / f"{d}.mcap", d, 0) for d in ("2012-01-08", "2012-02-04", "2012-03-31")]
    assert resolve_pairs(entries, []) == [(0, 1), (0, 2), (1, 0), (1, 2), (2, 0), (2, 1)]
    assert resolve_pairs(entries, ["2012-03-31:2012-01-08", "2012-02-04.mcap:2012-01-08"]) == [(2, 0), (1, 0)]
    with pytest.raises(ConfigError, match="not one of the sessions"):
        resolve_pairs(entries, ["2012-01-09:2012-01-08"])
    with pytest.raises(ConfigError, match="DATABASE:QUERIES"):
        resolve_pairs(entries, ["2012-01-08"])


def _summary(value: float) -> dict[str, dict[str, float]]:
    return {"brs": {"map_mean": value, "map_std": 0.01, "chance_mean": 0.2}}


def test_matrix_dict_and_trend() -> None:
    day = 86_400_000_000
    t0 = 15_340 * day  # 2012-01-01: real times (a start before 1971 is made up, see test_matrix_view)
    sessions = tuple(SessionEntry(Path(f"{i}.mcap"), f"s{i}", t0 + i * 100 * day) for i in range(3))
    cells = (
        Cell(0, 1, {"summary": _summary(0.6), "inputs": {"model": {"name": "m"}, "grid": {}}}),
        Cell(0, 2, {"summary": _summary(0.4)}),
        Cell(1, 0, {"summary": _summary(0.6)}),
        Cell(2, 1, error="boom"),
    )
    run = MatrixRun(sessions, cells, ProtocolConfig(methods=("brs",)), 1.0)
    d = json.loads(json.dumps(run.to_dict()))
    assert d["matrix"]["methods"]["brs"]["map_mean"] == [
        [None, 0.6, 0.4],
        [0.6, None, None],
        [None, None, None],
    ]
    assert [c["gap_days"] for c in d["cells"]] == [100.0, 200.0, -100.0, -100.0]
    assert d["failed"] == [{"database": "s2", "queries": "s1", "error": "boom"}]
    assert d["model"] == {"name": "m"}
    (trend,) = method_trends(run)
    assert trend.cells == 3 and trend.mean == pytest.approx(1.6 / 3)
    assert trend.slope_per_100_days == pytest.approx(-0.2)
    single = MatrixRun(sessions, cells[:1], ProtocolConfig(methods=("brs",)), 1.0)
    assert single.to_dict() == cells[0].result


def test_heatmap_colours_and_column_keys() -> None:
    rgb = heatmap_rgb(np.array([[0.0, 1.0], [np.nan, 0.5]]))
    assert rgb.shape == (2, 2, 3) and rgb.dtype == np.uint8
    assert tuple(rgb[0, 0]) == (68, 1, 84) and tuple(rgb[0, 1]) == (253, 231, 37)
    assert tuple(rgb[1, 0]) == (70, 70, 76)
    assert [column_key(i) for i in (0, 25, 26, 27, 51, 52)] == ["A", "Z", "AA", "AB", "AZ", "BA"]
