"""Resume: an existing output counts as done only while its inputs are what it was made from
(issue 21 #5). :func:`check_output` is what a ``convert-many`` rerun asks of every existing output;
these cases call it on outputs of the convert stage, with no Ray, and one case runs the rerun on
the suite's shared cluster."""

from __future__ import annotations

import os
import shutil
from collections.abc import Callable
from pathlib import Path

import pytest

from relattr_viz.cluster.verify import check_output
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.vpr import open_vpr_folder
from tests.conftest import FakeSession, RayTestCluster
from tests.helpers.cli import cli
from tests.helpers.faults import vpr_folder, vpr_name

pytestmark = pytest.mark.faults
OPTS = ConvertOptions(workers=1, created_utc="2026-01-01T00:00:00+00:00")


def _converted(tmp_path: Path, n: int = 12) -> tuple[Path, list[Path], Path]:
    folder = tmp_path / "db"
    paths = vpr_folder(folder, n)
    out = tmp_path / "out" / "db.mcap"
    out.parent.mkdir()
    convert_session(open_vpr_folder(folder), out, OPTS)
    return folder, paths, out


def _problem(folder: Path, out: Path, options: ConvertOptions = OPTS) -> str | None:
    return check_output(out, open_source(folder, "vpr"), options, None)


def test_an_unchanged_folder_verifies(tmp_path: Path) -> None:
    folder, _, out = _converted(tmp_path)
    assert _problem(folder, out) is None


def _add(folder: Path, paths: list[Path]) -> None:
    shutil.copy(paths[0], folder / vpr_name(40))


def _overwrite(folder: Path, paths: list[Path]) -> None:
    st = paths[3].stat()
    data = bytearray(paths[3].read_bytes())
    data[-20] ^= 0xFF  # same size
    paths[3].write_bytes(bytes(data))
    os.utime(paths[3], ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000_000))


def _delete_two(folder: Path, paths: list[Path]) -> None:
    paths[1].unlink()
    paths[5].unlink()


def _touch(folder: Path, paths: list[Path]) -> None:
    st = paths[2].stat()
    os.utime(paths[2], ns=(st.st_atime_ns, st.st_mtime_ns + 5_000_000_000))


def _rename(folder: Path, paths: list[Path]) -> None:
    paths[4].rename(folder / vpr_name(41))


@pytest.mark.parametrize(
    "change",
    [_add, _overwrite, _delete_two, _touch, _rename],
    ids=["add", "overwrite", "delete-two", "touch", "rename"],
)
def test_a_changed_vpr_folder_no_longer_verifies(
    tmp_path: Path, change: Callable[[Path, list[Path]], None]
) -> None:
    """issue 21 #5: after adding an image, overwriting one's bytes or deleting two, the rerun
    printed ``skipped (output exists and verifies)`` and kept the old file."""
    folder, paths, out = _converted(tmp_path)
    change(folder, paths)
    problem = _problem(folder, out)
    assert problem is not None and "was made from other inputs" in problem, problem


def test_a_changed_ground_truth_no_longer_verifies(
    make_session: Callable[..., FakeSession], tmp_path: Path
) -> None:
    s = make_session(n_frames=4)
    src = locate_session(s.root, s.date)
    out = tmp_path / "s.mcap"
    options = ConvertOptions(workers=1, created_utc=OPTS.created_utc)
    convert_session(src, out, options)
    assert check_output(out, src, options, None) is None
    with s.gt_path.open("a") as fh:
        fh.write("\n")  # one byte more: the poses are the same, the file is not
    problem = check_output(out, locate_session(s.root, s.date), options, None)
    assert problem is not None and "other inputs" in problem, problem


def test_another_grid_from_session_no_longer_verifies(tmp_path: Path) -> None:
    """The --grid-from session is an input too: replaced by a re-made one, the output is stale."""
    db = tmp_path / "db"
    vpr_folder(db, 6)
    ref = tmp_path / "ref.mcap"
    convert_session(open_vpr_folder(db), ref, OPTS)
    q = tmp_path / "q"
    vpr_folder(q, 4)
    options = ConvertOptions(workers=1, created_utc=OPTS.created_utc, grid_from=ref)
    out = tmp_path / "q.mcap"
    convert_session(open_vpr_folder(q), out, options)
    assert _problem(q, out, options) is None
    st = ref.stat()
    os.utime(ref, ns=(st.st_atime_ns, st.st_mtime_ns + 3_000_000_000))
    problem = _problem(q, out, options)
    assert problem is not None and "other inputs" in problem, problem


@pytest.mark.slow
def test_convert_many_rerun_refuses_an_output_whose_folder_changed(
    tmp_path: Path, ray_cluster: RayTestCluster, monkeypatch: pytest.MonkeyPatch
) -> None:
    """issue 21 #5 end to end: the rerun on the shared cluster lists the session as failed
    (exists but was made from other inputs) and keeps the file; --force converts it again."""
    monkeypatch.setenv("SOURCE_DATE_EPOCH", "1767225600")
    folder, paths, out = _converted(tmp_path, n=8)
    out.unlink()
    args = [
        "convert-many",
        folder,
        "-o",
        out.parent,
        "--no-descriptors",
        "--ray-address",
        ray_cluster.address,
    ]
    first = cli(*args)
    assert first.exit_code == 0, first.output
    again = cli(*args)
    assert again.exit_code == 0 and "skipped" in again.stdout, again.output
    paths[0].unlink()
    stale = cli(*args)
    assert stale.exit_code == 1, stale.output
    assert "was made from other inputs" in stale.stdout, stale.output
    forced = cli(*args, "--force")
    assert forced.exit_code == 0, forced.output
    assert "wrote" in forced.stdout and "7 of 7 frames" in forced.stdout, forced.output
