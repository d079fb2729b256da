"""The command line: one-line errors with a non-zero exit, and the commands end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app
from tests.conftest import ConvertedSample

runner = CliRunner()


def _one_line_error(result, *needles: str) -> None:  # type: ignore[no-untyped-def]
    assert result.exit_code == 2, result.output
    lines = [ln for ln in result.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for n in needles:
        assert n in lines[0], lines[0]
    assert "Traceback" not in result.output


def test_convert_reports_a_summary(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=6)
    out = tmp_path / "o.mcap"
    args = ["convert", str(sess.root), "--session", sess.date, "--out", str(out), "--workers", "1"]
    r = runner.invoke(app, [*args, "--no-descriptors", "--scale", "1"])
    assert r.exit_code == 0, r.output
    assert f"wrote {out}: 6 frames" in r.stdout
    assert "skipped, no pose: outside the ground-truth time span: 1" in r.stdout
    assert "skipped, no pose: ground-truth gap longer than the tolerance: 1" in r.stdout
    again = runner.invoke(app, [*args, "--no-descriptors"])
    _one_line_error(again, str(out), "already exists")


def test_convert_bad_inputs_are_one_line_errors(make_session, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    sess = make_session(n_frames=3)
    sess.gt_path.write_text("1,2,3\n")
    r = runner.invoke(
        app, ["convert", str(sess.root), "-s", sess.date, "-o", str(tmp_path / "x.mcap"), "--no-descriptors"]
    )
    _one_line_error(r, str(sess.gt_path), "line 1")
    assert not (tmp_path / "x.mcap").exists()
    r = runner.invoke(app, ["convert", str(tmp_path), "-s", "2012-01-08", "-o", str(tmp_path / "y.mcap")])
    _one_line_error(r, "no images for session 2012-01-08")
    r = runner.invoke(app, ["convert", str(sess.root), "-o", str(tmp_path / "y.mcap")])
    _one_line_error(r, "--session")
    r = runner.invoke(app, ["convert", str(sess.root), "-s", sess.date, "-o", "z.mcap", "--every", "0"])
    _one_line_error(r, "--every")


def test_localize_writes_table_results_and_recording(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    res, rrd = tmp_path / "res.json", tmp_path / "run.rrd"
    args = [
        "localize",
        str(converted_sample.database),
        str(converted_sample.queries),
        "--trials",
        "3",
        "--classes",
        "4",
        "--prototypes",
        "4",
        "--out",
        str(res),
        "--rrd",
        str(rrd),
        "--methods",
        "brs,rrs,nn-feature,chance",
    ]
    r = runner.invoke(app, args)
    assert r.exit_code == 0, r.output
    for col in ("method", "mAP", "chance", "R@1", "R@5", "brs", "rrs", "nn-feature"):
        assert col in r.stdout
    data = json.loads(res.read_text())
    assert set(data["summary"]) == {"brs", "rrs", "nn-feature", "chance"}
    assert rrd.stat().st_size > 1000
    again = runner.invoke(app, args)
    _one_line_error(again, "already exists")


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        (["--show-method", "nope"], "nope"),
        (["--show-trial", "7"], "trial 7"),
        (["--methods", "brs,bogus"], "bogus"),
        (["--prototypes", "16"], "4-bit"),
    ],
)
def test_localize_bad_options_fail_before_work(
    converted_sample: ConvertedSample, tmp_path: Path, extra: list[str], needle: str
) -> None:
    rrd = tmp_path / "x.rrd"
    base = ["localize", str(converted_sample.database), str(converted_sample.queries), "--trials", "2"]
    r = runner.invoke(app, [*base, "--rrd", str(rrd), *extra])
    _one_line_error(r, needle)
    assert not rrd.exists()


def test_localize_rejects_a_file_that_is_not_a_converted_session(tmp_path: Path) -> None:
    bogus = tmp_path / "x.mcap"
    bogus.write_bytes(b"\x89MCAP0\r\n" + b"\x00" * 40)
    r = runner.invoke(app, ["localize", str(bogus), str(bogus)])
    _one_line_error(r, str(bogus))


def test_train_attributes_writes_model_and_card(tmp_path: Path) -> None:
    import cv2
    import numpy as np

    from relattr_viz.attributes.osr import OSR_CATEGORIES

    data = tmp_path / "osr"
    data.mkdir()
    rng = np.random.default_rng(0)
    for k, cat in enumerate(OSR_CATEGORIES):
        for i in range(3):
            img = np.clip(rng.normal(20 * k + 40, 20, (64, 64)), 0, 255).astype(np.uint8)
            cv2.imwrite(str(data / f"{cat}_{i}.jpg"), img)
    (data / "coast_broken.jpg").write_bytes(b"\xff\xd8 broken")
    out = tmp_path / "m.safetensors"
    args = ["train-attributes", "--osr", str(data), "--out", str(out), "--features", "gist"]
    r = runner.invoke(app, [*args, "--ranker", "linear", "--train-per-category", "2"])
    assert r.exit_code == 0, r.output
    assert out.is_file() and out.with_suffix(".card.json").is_file()
    assert "held-out mean pairwise accuracy, linear:" in r.stdout
    again = runner.invoke(app, [*args, "--ranker", "linear"])
    _one_line_error(again, "already exists")
    bad = runner.invoke(app, [*args, "--ranker", "fancy", "--force"])
    _one_line_error(bad, "fancy")


def test_convert_vpr_folders_and_their_one_line_errors(tmp_path: Path) -> None:
    from tests.helpers.vpr import E0, N0, Place, grid_places, name_with, write_folder

    base = tmp_path / "ds" / "images" / "test"
    write_folder(base / "database", grid_places(3, 2))
    write_folder(base / "queries", [Place(E0 + 10, N0 + 5), Place(E0 + 190, N0 + 90)])
    db, q = tmp_path / "db.mcap", tmp_path / "q.mcap"
    common = ["--no-descriptors", "--workers", "1"]
    r = runner.invoke(
        app, ["convert", str(base / "database"), "--out", str(db), "--grid-cells", "3x2", *common]
    )
    assert r.exit_code == 0, r.output
    assert f"wrote {db}: 6 frames" in r.stdout and "images seen: 6" in r.stdout
    assert "local frame: UTM zone 31N, origin 500100.00 E 5700050.00 N" in r.stdout
    assert "time: synthetic" in r.stdout and "orientation: identity" in r.stdout
    r = runner.invoke(app, ["convert", str(base / "queries"), "-o", str(q), "--grid-from", str(db), *common])
    assert r.exit_code == 0, r.output
    assert f"wrote {q}: 2 frames" in r.stdout and f"(from {db})" in r.stdout
    # a dataset root lists its session folders
    r = runner.invoke(app, ["convert", str(tmp_path / "ds"), "-o", str(tmp_path / "x.mcap"), *common])
    _one_line_error(r, "dataset root", str(base / "database"), str(base / "queries"))
    # --grid-from with a --grid-* option; a bad --grid-cells; NCLT options on a VPR folder
    for extra, needle in [
        (["--grid-from", str(db), "--grid-cells", "2x2"], "not both"),
        (["--grid-cells", "3"], "COLSxROWS"),
        (["--grid-bounds", "0,1,2"], "four numbers"),
        (["--groundtruth", str(db)], "--groundtruth applies to NCLT"),
        (["--format", "vpr", "--undistort-map", str(db)], "--undistort-map applies to NCLT"),
        (["--format", "mp4"], "--format"),
    ]:
        r = runner.invoke(
            app, ["convert", str(base / "queries"), "-o", str(tmp_path / "x.mcap"), *extra, *common]
        )
        _one_line_error(r, needle)
    # a name that does not parse names the file and the field
    bad = base / "queries" / name_with(heading="north")
    bad.write_bytes(b"")
    r = runner.invoke(app, ["convert", str(base / "queries"), "-o", str(tmp_path / "x.mcap"), *common])
    _one_line_error(r, str(bad), "heading 'north' is not a number")
    assert not (tmp_path / "x.mcap").exists()


def test_vpr_sessions_convert_localize_and_record_through_the_cli(tmp_path: Path) -> None:
    import numpy as np
    from rerun.chunk import RrdReader

    from tests.helpers.vpr import GIST, grid_places, write_folder

    base = tmp_path / "city" / "images" / "test"
    write_folder(base / "database", grid_places(3, 3), size=(40, 48))
    write_folder(base / "queries", grid_places(3, 3), size=(40, 48), noise=6.0)
    db, q, rrd = tmp_path / "db.mcap", tmp_path / "q.mcap", tmp_path / "run.rrd"
    common = ["--model", str(GIST), "--workers", "1"]
    r = runner.invoke(app, ["convert", str(base / "database"), "-o", str(db), "--grid-cells", "3x3", *common])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, ["convert", str(base / "queries"), "-o", str(q), "--grid-from", str(db), *common])
    assert r.exit_code == 0, r.output
    args = ["localize", str(db), str(q), "--model", str(GIST), "--trials", "2", "--classes", "4"]
    r = runner.invoke(app, [*args, "--prototypes", "2", "--top-k", "2", "--rrd", str(rrd), "--workers", "1"])
    assert r.exit_code == 0, r.output
    assert "city/test/database (database) vs city/test/queries (queries)" in r.stdout.replace("\n", " ")
    chunks = RrdReader(rrd).store().stream().to_chunks()
    geo = [c for c in chunks if c.entity_path == "/geo/database"]
    assert geo, "the map view has the database trajectory"
    lat_lon = np.asarray(geo[0].to_record_batch().column("GeoPoints:positions").to_pylist()[0])
    # the real place: UTM 31U 500000 E 5700000 N and its neighbours, 100 m apart
    assert lat_lon.shape == (9, 2)
    np.testing.assert_allclose(lat_lon.min(axis=0), [51.45118, 3.0], atol=1e-5)
    np.testing.assert_allclose(lat_lon.max(axis=0), [51.45298, 3.00288], atol=1e-5)
