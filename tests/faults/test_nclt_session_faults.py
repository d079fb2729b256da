"""Faults in an NCLT session's layout (relattr_viz/sources/nclt/session.py): missing inputs, no frame
to write (an error naming the cause, never an empty MCAP), a folder of sessions."""

from __future__ import annotations

import shutil
import tarfile
from pathlib import Path

import pytest

from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import MakeSession, frames_of, gt_lines, no_output, shift_names, snapshot

pytestmark = pytest.mark.faults


@pytest.mark.parametrize("what", ["groundtruth", "images", "tarball", "undistort", "root"])
def test_missing_input_files(make_session: MakeSession, tmp_path: Path, what: str) -> None:
    sess = make_session(n_frames=2)
    gone = tmp_path / "does-not-exist"
    out = tmp_path / "x.mcap"
    base: list[object] = ["convert", "-s", sess.date, "-o", out, "--no-descriptors", "--workers", 1]
    args: dict[str, list[object]] = {
        "groundtruth": [sess.root, "--groundtruth", gone],
        "images": ["--images", gone, "--groundtruth", sess.gt_path],
        "tarball": ["--tarball", gone, "--groundtruth", sess.gt_path],
        "undistort": [sess.root, "--undistort-map", gone],
        "root": [gone],
    }
    sole_error_line(cli(*base, *args[what]), str(gone))
    no_output(out)


@pytest.mark.parametrize(
    "case",
    [
        "empty-cam-folder",
        "camera-not-in-tarball",
        "tarball-of-another-date",
        "gt-in-seconds",
        "gt-in-nanoseconds",
        "every-frame-in-a-gap",
    ],
)
def test_no_frame_written_is_an_error_naming_the_cause(
    make_session: MakeSession, tmp_path: Path, case: str
) -> None:
    """issue 14 #4 (and my case: every frame in a gap longer than --max-gap)."""
    sess = make_session(n_frames=4, tarball=True)
    assert sess.tarball is not None
    src: list[object] = [sess.root]
    extra: list[object] = []
    needle = ""
    if case == "empty-cam-folder":
        for p in (sess.images_dir / "Cam5").iterdir():
            p.unlink()
        needle = "holds no Cam5 frames"
    elif case == "camera-not-in-tarball":
        src, extra, needle = (
            ["--tarball", sess.tarball, "--groundtruth", sess.gt_path],
            ["--camera", 3],
            "no Cam3",
        )
    elif case == "tarball-of-another-date":
        shift_names(sess.images_dir / "Cam5", -200 * 86_400_000_000)
        shift_names(sess.images_dir / "Cam1", -200 * 86_400_000_000)
        other = tmp_path / "2012-01-16_lb3.tar.gz"
        with tarfile.open(other, "w:gz") as tf:
            for p in sorted((sess.images_dir / "Cam5").iterdir()):
                tf.add(p, arcname=f"2012-01-16/lb3/Cam5/{p.name}")
        src, needle = ["--tarball", other, "--groundtruth", sess.gt_path], "same session"
    elif case == "gt-in-seconds":
        rows = [ln.split(",") for ln in gt_lines(sess)]
        sess.gt_path.write_text("\n".join(",".join([f"{int(r[0]) / 1e6:.6f}", *r[1:]]) for r in rows) + "\n")
        needle = "in seconds?"
    elif case == "gt-in-nanoseconds":
        rows = [ln.split(",") for ln in gt_lines(sess)]
        sess.gt_path.write_text("\n".join(",".join([f"{int(r[0]) * 1000}", *r[1:]]) for r in rows) + "\n")
        needle = "nanoseconds?"
    else:  # frames off the ground-truth rows, which are 6.7 ms apart
        shift_names(sess.images_dir / "Cam5", 1234)
        extra, needle = ["--max-gap-s", 0.001], "gap longer than --max-gap-s 0.001 s"
    before = snapshot(sess.root)
    out = tmp_path / "e.mcap"
    r = cli("convert", *src, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors", *extra)
    sole_error_line(r, needle)
    no_output(out)
    assert snapshot(sess.root) == before


def test_images_folder_of_sessions_uses_the_session(make_session: MakeSession, tmp_path: Path) -> None:
    """issue 14 #5: --images ROOT/images took the first date in sort order and wrote 0 frames."""
    sess = make_session(n_frames=3, extra=False)
    shutil.copytree(sess.images_dir.parent, sess.root / "images" / "2012-01-08")  # sorts first
    out = tmp_path / "s.mcap"
    base = [
        "convert",
        "--images",
        sess.root / "images",
        "--groundtruth",
        sess.gt_path,
        "-o",
        out,
        "--workers",
        1,
        "--no-descriptors",
    ]
    r = cli(*base, "-s", sess.date)
    assert r.exit_code == 0, r.output
    assert list(frames_of(out)[0]) == sess.utimes
    sole_error_line(cli(*base, "-s", "2012-05-05", "--force"), "holds sessions 2012-01-08, 2012-08-04")
