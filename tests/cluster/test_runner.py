"""convert-many and localize-many on a real local Ray cluster (the session's ``ray_cluster``).

Three generated NCLT sessions (one streamed from a tarball, two unpacked, at a few kB a frame) and a
fourth whose tarball is corrupt; the cheap GIST model where the descriptors' values are not the
point, EfficientNet-Lite0 where they are (its floats depend on torch's thread count).
"""

from __future__ import annotations

import json
import os
import signal
import tarfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app
from relattr_viz.stages.convert import GridOptions
from tests.conftest import RayTestCluster
from tests.helpers.nclt import stored_frame
from tests.helpers.paths import REPO

MODELS = REPO / "relattr_viz" / "models"
GIST = MODELS / "gist.safetensors"
LITE0 = MODELS / "efficientnet-lite0.safetensors"
EPOCH = "1767225600"  # SOURCE_DATE_EPOCH of every conversion here: 2026-01-01
GRID = ["--grid-cells", "6x1", "--grid-bounds", "-700,-694,15,25"]
STAGE_GRID = GridOptions(cells="6x1", bounds="-700,-694,15,25")  # GRID, as the stages take it
PROTOCOL = ["--trials", "10", "--classes", "3", "--prototypes", "2"]
DAY_US = 86_400_000_000


def _write_session(root: Path, date: str, frames: int, day: int, tarball: bool) -> None:
    """An NCLT-layout session: Cam5 frames at 5 Hz driving east at 1 m/s, ground truth at 100 Hz,
    starting ``day`` days after the first session."""
    cam = root / "images" / date / "lb3" / "Cam5"
    cam.mkdir(parents=True)
    (root / "ground_truth").mkdir(exist_ok=True)
    t0 = 1_325_980_800_000_000 + day * DAY_US
    utimes = [t0 + 1_000_000 + 200_000 * i for i in range(frames)]
    for i, u in enumerate(utimes):
        ok, buf = cv2.imencode(".tiff", stored_frame(i + 3 * day, 80, 64))
        assert ok
        (cam / f"{u}.tiff").write_bytes(buf.tobytes())
    ut = np.arange(t0, utimes[-1] + 2_000_000, 10_000)
    s = (ut - t0) / 1e6
    rows = [f"{t0 - 1000},nan,nan,nan,nan,nan,nan"]
    rows += [f"{u},20.0,{-701.0 + si:.6f},-3.0,0.0,0.0,1.570796" for u, si in zip(ut, s, strict=True)]
    (root / "ground_truth" / f"groundtruth_{date}.csv").write_text("\n".join(rows) + "\n")
    if tarball:
        with tarfile.open(root / "images" / f"{date}_lb3.tar.gz", "w:gz") as tf:
            for u in utimes:
                tf.add(cam / f"{u}.tiff", arcname=f"{date}/lb3/Cam5/{u}.tiff")
        for f in cam.iterdir():
            f.unlink()
        for d in (cam, cam.parent, cam.parent.parent):
            d.rmdir()


@dataclass(frozen=True)
class Dataset:
    root: Path
    good: tuple[str, ...]
    corrupt: str
    slow: str  # the longest session: the one whose worker is killed


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory) -> Dataset:
    root = tmp_path_factory.mktemp("nclt")
    _write_session(root, "2012-01-08", 24, 0, tarball=True)
    _write_session(root, "2012-02-04", 80, 27, tarball=False)
    _write_session(root, "2012-03-31", 24, 83, tarball=False)
    _write_session(root, "2012-04-29", 24, 112, tarball=True)
    bad = root / "images" / "2012-04-29_lb3.tar.gz"
    data = bytearray(bad.read_bytes())
    data[len(data) // 2] ^= 0xFF  # a flipped byte: the gzip CRC catches it while streaming
    bad.write_bytes(bytes(data))
    return Dataset(root, ("2012-01-08", "2012-02-04", "2012-03-31"), "2012-04-29", "2012-02-04")


def _cli(*args: str | Path) -> tuple[int, str]:
    """Exit code and standard output (the closing summary) of one in-process command; its standard
    error (progress lines, errors) is kept in ``ERRORS`` for assertion messages."""
    result = CliRunner().invoke(app, [str(a) for a in args])
    if result.exception is not None and not isinstance(result.exception, SystemExit):
        raise result.exception
    ERRORS[:] = [result.stderr]
    return result.exit_code, result.stdout


ERRORS: list[str] = []


@dataclass(frozen=True)
class Converted:
    out: Path
    exit_code: int
    output: str
    errors: str


@pytest.fixture(scope="module")
def converted(
    dataset: Dataset, ray_cluster: RayTestCluster, tmp_path_factory: pytest.TempPathFactory
) -> Converted:
    """A clean many-session run over all four sessions (one of them corrupt)."""
    out = tmp_path_factory.mktemp("many")
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        code, output = _cli(
            "convert-many", dataset.root, "--all", "--out", out, "--model", GIST,
            "--ray-address", ray_cluster.address, *GRID,
        )  # fmt: skip
    return Converted(out, code, output, ERRORS[0])


def test_convert_many_converts_the_good_sessions_and_lists_the_corrupt_one(
    dataset: Dataset, converted: Converted
) -> None:
    assert converted.exit_code == 1, (converted.output, converted.errors)
    for date in dataset.good:
        assert (converted.out / f"{date}.mcap").is_file()
        assert f"{date}: wrote" in converted.output
    assert not (converted.out / f"{dataset.corrupt}.mcap").exists()
    failed = [ln for ln in converted.output.splitlines() if ln.startswith(f"{dataset.corrupt}: FAILED")]
    assert len(failed) == 1
    assert "truncated or corrupt archive" in failed[0]
    assert "3 converted, 0 skipped, 1 failed" in converted.output
    assert not [p for p in converted.out.iterdir() if ".partial-" in p.name]


def test_each_file_is_byte_identical_to_a_single_convert(
    dataset: Dataset, converted: Converted, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    for date in dataset.good:
        single = tmp_path / f"{date}.mcap"
        code, output = _cli(
            "convert", dataset.root, "--session", date, "--out", single, "--model", GIST, *GRID
        )
        assert code == 0, (output, ERRORS)
        assert single.read_bytes() == (converted.out / f"{date}.mcap").read_bytes(), date


def test_thread_sensitive_model_is_byte_identical_too(
    dataset: Dataset, ray_cluster: RayTestCluster, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """EfficientNet's floats change with torch's thread count: the actor must use a single
    convert's count (torch's own default), and the same batches."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    date = dataset.good[2]
    code, output = _cli(
        "convert-many", dataset.root, "--session", date, "--out", tmp_path / "many", "--model", LITE0,
        "--ray-address", ray_cluster.address,
    )  # fmt: skip
    assert code == 0, (output, ERRORS)
    assert "torch threads" in output
    single = tmp_path / "single.mcap"
    code, output = _cli(
        "convert", dataset.root, "--session", date, "--out", single, "--model", LITE0, "--workers", "1"
    )
    assert code == 0, (output, ERRORS)
    assert single.read_bytes() == (tmp_path / "many" / f"{date}.mcap").read_bytes()


def test_rerun_skips_verified_outputs_and_refuses_mismatched_ones(
    dataset: Dataset, converted: Converted, ray_cluster: RayTestCluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = {p.name: p.stat().st_mtime_ns for p in converted.out.iterdir()}
    code, output = _cli(
        "convert-many", dataset.root, "--session", dataset.good[0], "--session", dataset.good[2],
        "--out", converted.out, "--model", GIST, "--ray-address", ray_cluster.address, *GRID,
    )  # fmt: skip
    assert code == 0, (output, ERRORS)
    assert "0 converted, 2 skipped, 0 failed" in output
    code, output = _cli(
        "convert-many", dataset.root, "--session", dataset.good[0], "--out", converted.out,
        "--model", GIST, "--ray-address", ray_cluster.address, "--jpeg-quality", "80", *GRID,
    )  # fmt: skip
    assert code == 1
    assert "exists but was made with other options (jpeg_quality 90, now 80)" in output
    assert "use --force to replace it" in output
    assert {p.name: p.stat().st_mtime_ns for p in converted.out.iterdir()} == before


def _descends_from(pid: int, ancestor: int) -> bool:
    while pid > 1:
        if pid == ancestor:
            return True
        stat = Path(f"/proc/{pid}/stat").read_text()
        pid = int(stat.rsplit(")", 1)[1].split()[1])
    return False


def _processes(prefix: bytes, ancestor: int) -> list[int]:
    """Processes of the test cluster whose title starts with ``prefix`` (Ray names its workers
    ``ray::<task or actor>``)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            if (proc / "cmdline").read_bytes().startswith(prefix) and _descends_from(
                int(proc.name), ancestor
            ):
                found.append(int(proc.name))
        except (OSError, ValueError, IndexError):
            continue
    return found


def test_killed_workers_are_recovered_and_the_file_is_identical(
    dataset: Dataset,
    converted: Converted,
    ray_cluster: RayTestCluster,
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """SIGKILL the worker process that is writing a session (its pid is in the temporary file's
    name), then the describer actor's process, both mid-conversion: Ray runs the session task
    again and restarts the actor, and the file is the clean run's, byte for byte."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    out = tmp_path / "killed"
    date = dataset.slow
    result: dict[str, tuple[int, str]] = {}

    def run() -> None:
        result["run"] = _cli(
            "convert-many", dataset.root, "--session", date, "--out", out, "--model", GIST,
            "--ray-address", ray_cluster.address, *GRID,
        )  # fmt: skip

    thread = threading.Thread(target=run)
    thread.start()
    killed: list[int] = []
    deadline = time.monotonic() + 120
    while len(killed) < 2 and thread.is_alive() and time.monotonic() < deadline:
        partials = [
            p for p in out.glob(f".{date}.mcap.partial-*") if int(p.name.rsplit("-", 1)[1]) not in killed
        ]
        if not killed and partials:
            pid = int(partials[0].name.rsplit("-", 1)[1])
            assert Path(f"/proc/{pid}/cmdline").read_bytes().startswith(b"ray::")  # a Ray worker
            assert _descends_from(pid, ray_cluster.pid)  # of this test's cluster, nothing else
            assert not (out / f"{date}.mcap").exists()  # mid-conversion
            os.kill(pid, signal.SIGKILL)
            killed.append(pid)
        elif len(killed) == 1 and partials:  # the session's second attempt is writing
            actors = _processes(b"ray::DescriberActor", ray_cluster.pid)
            if actors:
                assert not (out / f"{date}.mcap").exists()
                os.kill(actors[0], signal.SIGKILL)
                killed.append(actors[0])
        time.sleep(0.02)
    thread.join(timeout=240)
    assert len(killed) == 2, f"the session finished before both could be killed ({killed})"
    code, output = result["run"]
    assert code == 0, (output, ERRORS)
    assert "1 converted, 0 skipped, 0 failed" in output
    assert (out / f"{date}.mcap").read_bytes() == (converted.out / f"{date}.mcap").read_bytes()
    assert not list(out.glob(f".{date}.mcap.partial-{killed[0]}"))


# -- one code path: the Ray tasks are the single-session stages ----------------------------------------


@pytest.fixture(scope="module")
def stage_mcaps(dataset: Dataset, tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Two of the sessions converted in this process by the convert stage, with the GIST model."""
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.stages.convert import ConvertRequest, SourceOptions, run_convert

    out = tmp_path_factory.mktemp("stage")
    mcaps = []
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SOURCE_DATE_EPOCH", EPOCH)
        for date in dataset.good[::2]:
            source = SourceOptions(dataset.root, session=date)
            mcaps.append(out / f"{date}.mcap")
            run_convert(ConvertRequest(source, mcaps[-1], ConvertOptions(workers=1), STAGE_GRID, model=GIST))
    return mcaps


@pytest.mark.slow
def test_convert_stage_with_an_injected_describer_writes_the_loaded_models_file(
    dataset: Dataset, stage_mcaps: list[Path], tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The describer a session task injects (the actors' in a many-session run) stands in for the
    model the stage would load: the same file, and the stage's checks still apply (here: the
    output may not replace the model file the describer came from)."""
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.errors import OutputError
    from relattr_viz.stages.convert import ConvertRequest, SourceOptions, run_convert

    monkeypatch.setenv("SOURCE_DATE_EPOCH", EPOCH)
    source, options = SourceOptions(dataset.root, session=dataset.good[0]), ConvertOptions(workers=1)
    describer = load_describer(GIST)
    injected = tmp_path / "injected.mcap"
    run_convert(ConvertRequest(source, injected, options, STAGE_GRID, model=GIST), describer=describer)
    assert injected.read_bytes() == stage_mcaps[0].read_bytes()
    model_copy = tmp_path / "gist.mcap"  # the describer's model file, by the name of an MCAP
    model_copy.write_bytes(GIST.read_bytes())
    request = ConvertRequest(source, model_copy, options, STAGE_GRID, model=model_copy, force=True)
    with pytest.raises(OutputError, match="is the model file"):
        run_convert(request, describer=describer)
    assert model_copy.read_bytes() == GIST.read_bytes()


@pytest.mark.slow
def test_pair_task_is_the_localize_stage(stage_mcaps: list[Path], tmp_path: Path) -> None:
    """A pair task (run in process here) returns the localize stage's results of the two loaded
    sessions, and a side that could not be loaded, or an error of the stage, as one line."""
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.stages.localize import LocalizeRequest, run_localize
    from relattr_viz.stages.localize_many import load_task, pair_task

    config = ProtocolConfig(trials=4, classes=3, prototypes=2, seed=1, methods=("brs", "rrs"))
    db, q = load_task(str(stage_mcaps[0])), load_task(str(stage_mcaps[1]))
    assert not isinstance(db, str) and not isinstance(q, str)
    cell = pair_task(db, q, config, str(GIST))
    assert isinstance(cell, dict)
    single = run_localize(
        LocalizeRequest(stage_mcaps[0], stage_mcaps[1], config, model=GIST, workers=1, whole_database=None)
    )
    fresh = ("created", "wall_s")  # when the run happened, and how long it took
    assert {k: v for k, v in cell.items() if k not in fresh} == {
        k: v for k, v in single.run.to_dict().items() if k not in fresh
    }
    unreadable = load_task(str(tmp_path / "missing.mcap"))
    assert isinstance(unreadable, str) and "missing.mcap" in unreadable
    assert pair_task(db, unreadable, config, None) == unreadable
    error = pair_task(db, q, config, str(tmp_path / "no-model.safetensors"))  # the stage's model check
    assert isinstance(error, str) and "no-model.safetensors" in error and "\n" not in error


# -- localize-many ------------------------------------------------------------------------------------


def test_localize_many_cells_equal_single_localize(
    dataset: Dataset, converted: Converted, ray_cluster: RayTestCluster, tmp_path: Path
) -> None:
    from relattr_viz.cluster.engine import ray_cluster as connect
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.localize import localize
    from relattr_viz.runs.matrix import collect_mcaps, read_entries, resolve_pairs
    from relattr_viz.stages.localize_many import localize_many

    config = ProtocolConfig(trials=10, classes=3, prototypes=2, seed=3)
    entries = read_entries(collect_mcaps([converted.out]))
    assert [e.session for e in entries] == list(dataset.good)  # in time order
    pairs = resolve_pairs(entries, [])
    assert len(pairs) == 6
    with connect(ray_cluster.address):
        run = localize_many(entries, pairs, config, model=GIST)
    assert not run.failed
    for cell in run.cells:
        single = localize(entries[cell.database].path, entries[cell.queries].path, config, model=GIST)
        assert cell.result is not None
        fresh = ("created", "wall_s")  # when each run happened, and how long it took
        assert {k: v for k, v in cell.result.items() if k not in fresh} == {
            k: v for k, v in single.to_dict().items() if k not in fresh
        }
    gaps = {(entries[c.database].session, entries[c.queries].session): run.gap_days(c) for c in run.cells}
    assert gaps[("2012-01-08", "2012-03-31")] == pytest.approx(83.0)
    assert gaps[("2012-03-31", "2012-02-04")] == pytest.approx(-56.0)


def test_localize_many_fits_the_session_codes_on_the_fit_session(
    converted: Converted, ray_cluster: RayTestCluster
) -> None:
    """``--fit-session`` in localize-many: each pair's -session codes are fit on the third session,
    and the cell is what a single localize with the same fit session gives."""
    from relattr_viz.cluster.engine import ray_cluster as connect
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.runs.localize import localize
    from relattr_viz.runs.matrix import collect_mcaps, read_entries
    from relattr_viz.stages.localize_many import localize_many

    config = ProtocolConfig(trials=5, classes=3, prototypes=2, seed=3, methods=("brs", "pq-brs-session"))
    entries = read_entries(collect_mcaps([converted.out]))
    fit = entries[2].path
    with connect(ray_cluster.address):
        run = localize_many(entries, [(0, 1), (1, 0)], config, model=GIST, fit_session=fit)
    assert not run.failed
    for cell in run.cells:
        single = localize(
            entries[cell.database].path, entries[cell.queries].path, config, model=GIST, fit_session=fit
        )
        assert cell.result is not None
        assert cell.result["summary"] == single.to_dict()["summary"]
        assert cell.result["codes"]["pq-brs-session"] == single.to_dict()["codes"]["pq-brs-session"]
    with connect(ray_cluster.address):  # the fit session as a pair's database: that pair fails alone
        again = localize_many(entries, [(2, 0), (0, 1)], config, model=GIST, fit_session=fit)
    assert again.cells[0].error is not None and "fit" in again.cells[0].error
    assert again.cells[1].result is not None


def test_localize_many_cli_matrix_json_and_recording(
    dataset: Dataset, converted: Converted, ray_cluster: RayTestCluster, tmp_path: Path
) -> None:
    results, rrd = tmp_path / "matrix.json", tmp_path / "matrix.rrd"
    code, output = _cli(
        "localize-many", converted.out, "--out", results, "--rrd", rrd, *PROTOCOL,
        "--methods", "brs,rrs,chance", "--ray-address", ray_cluster.address,
    )  # fmt: skip
    assert code == 0, (output, ERRORS)
    data = json.loads(results.read_text())
    assert data["kind"] == "relattr-viz localize matrix"
    schema = json.loads((REPO / "schemas" / "localize-matrix.schema.json").read_text())
    jsonschema.validate(data, schema)  # a real run's file, as documented
    assert [s["times"] for s in data["sessions"]] == ["real"] * len(dataset.good)
    assert data["matrix"]["sessions"] == list(dataset.good)
    assert data["methods"] == ["brs", "rrs", "chance"]
    brs = data["matrix"]["methods"]["brs"]
    assert brs["map_mean"][0][0] is None and isinstance(brs["map_mean"][0][1], float)
    assert all(len(row) == 3 for row in brs["map_std"] + brs["chance_mean"])
    assert len(data["cells"]) == 6 and not data["failed"]
    cell = next(c for c in data["cells"] if (c["database"], c["queries"]) == ("2012-02-04", "2012-01-08"))
    assert cell["gap_days"] == pytest.approx(-27.0)
    assert cell["summary"]["brs"]["map_mean"] == brs["map_mean"][1][0]

    from rerun.chunk import RrdReader

    entities = {str(p) for p in RrdReader(rrd).store().schema().entity_paths()}
    for m in ("brs", "rrs", "chance"):
        assert {f"/matrix/{m}/heatmap", f"/matrix/{m}/values", f"/gap/{m}"} <= entities
    assert "/summary" in entities


def test_localize_many_one_pair_is_the_single_pair_json(
    converted: Converted, ray_cluster: RayTestCluster, tmp_path: Path
) -> None:
    db, q = converted.out / "2012-01-08.mcap", converted.out / "2012-03-31.mcap"
    many, single = tmp_path / "many.json", tmp_path / "single.json"
    code, output = _cli(
        "localize-many", db, q, "--pair", "2012-01-08:2012-03-31", "--out", many,
        "--model", GIST, *PROTOCOL, "--ray-address", ray_cluster.address,
    )  # fmt: skip
    assert code == 0, (output, ERRORS)
    # localize-many runs the class protocol of every pair; the whole-database one is localize's
    code, output = _cli("localize", db, q, "--out", single, "--model", GIST, *PROTOCOL, "--no-whole-database")
    assert code == 0, (output, ERRORS)
    fresh = ("created", "wall_s", "command")  # when and how long each ran, and its command line
    a, b = json.loads(many.read_text()), json.loads(single.read_text())
    assert {k: v for k, v in a.items() if k not in fresh} == {k: v for k, v in b.items() if k not in fresh}
    assert a["command"] is not None and a["command"][0] == "relattr-viz"  # localize-many records it too


def test_localize_many_failed_pair_does_not_stop_the_others(
    converted: Converted, ray_cluster: RayTestCluster, tmp_path: Path
) -> None:
    broken = tmp_path / "2099-01-01.mcap"
    broken.write_bytes((converted.out / "2012-01-08.mcap").read_bytes()[:5000])
    results = tmp_path / "m.json"
    code, output = _cli(
        "localize-many", converted.out / "2012-01-08.mcap", converted.out / "2012-03-31.mcap", broken,
        "--out", results, *PROTOCOL, "--methods", "brs", "--ray-address", ray_cluster.address,
    )  # fmt: skip
    assert code == 1
    data = json.loads(results.read_text())
    assert len(data["cells"]) == 6 and len(data["failed"]) == 4
    assert all("2099-01-01" in (f["database"], f["queries"]) for f in data["failed"])
    assert "FAILED" in output and "truncated" in output


def test_embedded_local_instance_by_default(dataset: Dataset, tmp_path: Path) -> None:
    """Without --ray-address (and RAY_ADDRESS) the command starts its own local Ray instance."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if not k.startswith("RAY_")}
    out = tmp_path / "local"
    proc = subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", "convert-many", str(dataset.root), "--session",
         dataset.good[2], "--out", str(out), "--no-descriptors", *GRID],
        env=env, capture_output=True, text=True, timeout=300,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "on the local Ray instance: 1 node(s)" in proc.stdout
    from relattr_viz.mcapio.reader import SessionReader

    with SessionReader(out / f"{dataset.good[2]}.mcap") as reader:
        assert reader.descriptor_info() is None
        assert reader.info.metadata["frames"] > 0
