"""convert-many on VPR datasets: dataset roots stand for their folders, each queries folder is
converted on its database's grid, and a rerun with nothing to do checks before Ray starts."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app
from relattr_viz.cluster.plan import plan_jobs
from relattr_viz.mcapio.reader import SessionReader
from tests.conftest import RayTestCluster
from tests.helpers.vpr import GIST, grid_places, write_folder


def _datasets(root: Path) -> list[Path]:
    out = []
    for k, name in enumerate(("essexlike", "spedlike")):
        base = root / name / "images" / "test"
        places = grid_places(3, 2, spacing=40.0 + 10 * k)
        write_folder(base / "database", places)
        write_folder(base / "queries", places[:4], noise=5.0)
        out.append(root / name)
    return out


def test_plan_pairs_each_queries_folder_with_its_database(tmp_path: Path) -> None:
    roots = _datasets(tmp_path)
    jobs = plan_jobs(roots, (), False, tmp_path / "out")
    names = [j.out.name for j in jobs]
    assert names == [
        "essexlike_test_database.mcap",
        "spedlike_test_database.mcap",
        "essexlike_test_queries.mcap",
        "spedlike_test_queries.mcap",
    ]  # databases first: their queries wait for them
    grid_from = {j.out.name: j.grid_from.name if j.grid_from else None for j in jobs}
    assert grid_from["essexlike_test_queries.mcap"] == "essexlike_test_database.mcap"
    assert grid_from["spedlike_test_queries.mcap"] == "spedlike_test_database.mcap"
    assert grid_from["essexlike_test_database.mcap"] is None
    # a queries folder given alone has no database in the run: converted on its own grid
    alone = plan_jobs([roots[0] / "images" / "test" / "queries"], (), False, tmp_path / "out")
    assert [j.grid_from for j in alone] == [None]


def _cli(*args: str | Path) -> tuple[int, str, str]:
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    return result.exit_code, result.stdout, result.stderr


@pytest.mark.slow
def test_convert_many_two_vpr_datasets_then_rerun_without_ray(
    tmp_path: Path, ray_cluster: RayTestCluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")
    roots = _datasets(tmp_path)
    out = tmp_path / "out"
    args = ["convert-many", *roots, "-o", out, "--model", GIST, "--ray-address", ray_cluster.address]
    code, stdout, stderr = _cli(*args)
    assert code == 0, (stdout, stderr)
    assert "4 converted, 0 skipped, 0 failed" in stdout
    for name in ("essexlike", "spedlike"):
        db, q = out / f"{name}_test_database.mcap", out / f"{name}_test_queries.mcap"
        with SessionReader(db) as r:
            db_info = r.info
        with SessionReader(q) as r:
            q_info = r.info
        assert q_info.grid == db_info.grid and q_info.geo == db_info.geo
        assert json.loads(json.dumps(q_info.metadata))["grid_from"] == str(db)
    # a rerun with nothing to do: checked here, Ray never started (a wrong address would fail)
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    rerun = ["convert-many", *roots, "-o", out, "--model", GIST, "--ray-address", "127.0.0.1:1"]
    code, stdout, stderr = _cli(*rerun)
    assert code == 0, (stdout, stderr)
    assert "0 converted, 4 skipped, 0 failed" in stdout and "Ray not started" in stdout
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before
    # an output made with other options fails once, with its reason, still without Ray
    code, stdout, stderr = _cli(*rerun, "--jpeg-quality", "80")
    assert code == 1
    line = "exists but was made with other options (jpeg_quality 90, now 80)"
    assert (stdout + stderr).count(line) == 4  # one line per session, none repeated
