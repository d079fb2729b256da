"""The comparison helpers of scripts/check_outputs.py: what they leave out, and what they keep."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path
from types import ModuleType

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "check_outputs.py"


@pytest.fixture(scope="module")
def co() -> ModuleType:
    spec = importlib.util.spec_from_file_location("check_outputs", SCRIPT)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


def test_renamed_flags_spelt_new_only_where_that_cli_lists_them(co: ModuleType, tmp_path: Path) -> None:
    args = ["convert", "root", "--gray", "--max-gap", "1.0", "--undistort", "u.txt", "--every", "2"]
    new = co._Cli(tmp_path)
    new._help["convert"] = "  --grayscale  Keep grayscale.\n  --max-gap-s <float>\n  --undistort-map <path>\n"
    assert new.spell(args) == [
        "convert", "root", "--grayscale", "--max-gap-s", "1.0", "--undistort-map", "u.txt", "--every", "2"
    ]  # fmt: skip
    assert new.renamed == {
        "--gray -> --grayscale",
        "--max-gap -> --max-gap-s",
        "--undistort -> --undistort-map",
    }
    old = co._Cli(tmp_path)
    # the old spellings, and a longer flag that only starts with a new spelling: nothing renamed
    old._help["convert"] = "  --gray  Keep grayscale.\n  --max-gap <float>\n  --undistort-map-dir <path>\n"
    assert old.spell(args) == args and not old.renamed


def test_wall_times_masked_mid_line_and_the_rest_kept(co: ModuleType) -> None:
    line = "2026-06-21: wrote OUT/a.mcap: 10 of 40 frames in 1.0 s (skipped, dropped by subsampling: 30)"
    masked = co._WALL_FIGURE.sub("<t> s", line)
    assert (
        masked
        == "2026-06-21: wrote OUT/a.mcap: 10 of 40 frames in <t> s (skipped, dropped by subsampling: 30)"
    )
    assert co._WALL_FIGURE.sub("<t> s", "10 of 40 frames") == "10 of 40 frames"


def _write(path: Path, data: dict[str, object]) -> Path:
    path.write_text(json.dumps(data))
    return path


def test_results_less_run_time_package_folder_and_output_hashes(co: ModuleType, tmp_path: Path) -> None:
    def matrix(pkg: str, sha: str, seconds: float, value: float) -> dict[str, object]:
        return {
            "kind": co._MATRIX_KIND,
            "seconds": seconds,
            "model": {"path": f"{pkg}/relattr_viz/models/m.safetensors", "sha256": "fixed"},
            "inputs": {"database": {"sha256": sha}},
            "cells": [{"map": value}],
        }

    a = _write(tmp_path / "a.json", matrix("/ref/src", "aaa", 2.2, 0.5))
    b = _write(tmp_path / "b.json", matrix("/wt", "bbb", 2.4, 0.5))
    c = _write(tmp_path / "c.json", matrix("/wt", "bbb", 2.4, 0.6))
    ra = co._results(a, Path("/ref/src"), {"aaa": "sha256 of demo/x.mcap"})
    hashes_b = {"bbb": "sha256 of demo/x.mcap"}
    assert ra == co._results(b, Path("/wt"), hashes_b)
    assert ra != co._results(c, Path("/wt"), hashes_b)  # a number
    assert ra != co._results(b, Path("/wt"), {"bbb": "sha256 of demo/y.mcap"})  # the hash of another file
    assert ra != co._results(b, Path("/w"), hashes_b)  # a path outside the package
    # ``seconds`` is the matrix's wall time only: elsewhere it is compared
    plain = {"seconds": 1.0, "created": "t0", "wall_s": 3.0}
    x = _write(tmp_path / "x.json", plain)
    y = _write(tmp_path / "y.json", {**plain, "created": "t1", "wall_s": 4.0})
    z = _write(tmp_path / "z.json", {**plain, "seconds": 2.0})
    assert co._results(x, Path("/p"), {}) == co._results(y, Path("/p"), {})
    assert co._results(x, Path("/p"), {}) != co._results(z, Path("/p"), {})


def _mcap(path: Path, digest: str, created: str) -> Path:
    from mcap.writer import Writer

    inputs = {"bytes": 10, "files": 2, "sha256": digest}
    with path.open("wb") as fh:
        writer = Writer(fh)
        writer.start(profile="", library="test")
        meta = {"inputs": json.dumps(inputs), "json": json.dumps({"inputs": inputs}), "created_utc": created}
        writer.add_metadata("relattr_viz", meta)
        writer.finish()  # type: ignore[no-untyped-call]
    return path


def test_mcap_inputs_digest_masked_only_for_fresh_inputs(co: ModuleType, tmp_path: Path) -> None:
    a = _mcap(tmp_path / "a.mcap", "d1", "2023-11-14T22:13:20+00:00")
    b = _mcap(tmp_path / "b.mcap", "d2", "2023-11-14T22:13:20+00:00")
    c = _mcap(tmp_path / "c.mcap", "d2", "2023-11-14T22:13:21+00:00")
    assert co._mcap_records(a, True) == co._mcap_records(b, True)
    assert co._mcap_records(a, False) != co._mcap_records(b, False)
    assert co._mcap_records(b, True) != co._mcap_records(c, True)  # the creation time is compared
