"""The command line: one-line errors with a non-zero exit, and the commands end to end."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app

from .conftest import ConvertedSample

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
        "--results",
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
