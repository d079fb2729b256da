"""Inputs the fault suite (tests/faults/) builds and breaks, the CLI calls it makes, and the checks
that every case shares: no output left, inputs unchanged (``snapshot``)."""

from __future__ import annotations

import dataclasses
import hashlib
import os
import shutil
import struct
import tarfile
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from typer.testing import Result

from relattr_viz.attributes.model import default_model_path
from relattr_viz.attributes.osr import OSR_CATEGORIES
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.sources.vpr import format_name
from tests.conftest import FakeSession
from tests.helpers.cli import cli
from tests.helpers.vpr import E0, N0

MakeSession = Callable[..., FakeSession]
OPTS = ConvertOptions(scale=1.0, workers=1)
GIST = default_model_path().with_name("gist.safetensors")


def no_output(out: Path) -> None:
    """Nothing at ``out`` and no temporary sibling left beside it."""
    assert not out.exists()
    assert not list(out.parent.glob(f".{out.name}.partial-*"))


def tar_session(sess: FakeSession, dest: Path) -> Path:
    """(Re)pack the session's current Cam1 and Cam5 files as an lb3 tarball."""
    with tarfile.open(dest, "w:gz") as tf:
        for cam in ("Cam1", "Cam5"):
            for u in sess.utimes:
                tf.add(sess.images_dir / cam / f"{u}.tiff", arcname=f"{sess.date}/lb3/{cam}/{u}.tiff")
    return dest


def convert_cli(sess: FakeSession, out: Path, *extra: object) -> Result:
    return cli("convert", sess.root, "-s", sess.date, "-o", out, "--workers", 1, "--no-descriptors", *extra)


def frames_of(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    with SessionReader(path) as r:
        f = r.frames()
        return f.utime, f.xyz, f.class_id


def u2d_text(width: int, height: int) -> str:
    lines = [f"{width},{height}"]
    lines += [f"{r} {c} {r + 0.25} {c + 0.25}" for r in range(height) for c in range(width)]
    return "\n".join(lines) + "\n"


def gt_lines(sess: FakeSession) -> list[str]:
    return sess.gt_path.read_text().splitlines()


def non_utf8(stem: str) -> str:
    """A file name holding bytes that are not UTF-8 (as Python sees such a name: surrogates)."""
    return stem + os.fsdecode(b"-\xff\xfe")


def move_session(sess: FakeSession, root: Path) -> FakeSession:
    """The same session under another root folder (e.g. one whose name is not UTF-8)."""
    shutil.copytree(sess.root, root)
    rel = sess.images_dir.relative_to(sess.root)
    tar = root / sess.tarball.relative_to(sess.root) if sess.tarball is not None else None
    return dataclasses.replace(
        sess,
        root=root,
        gt_path=root / sess.gt_path.relative_to(sess.root),
        images_dir=root / rel,
        tarball=tar,
    )


def osr_folder(root: Path, counts: dict[str, int] | None = None) -> Path:
    """A tiny OSR folder of coast_0.jpg-style files (written through Python: any file name)."""
    root.mkdir(parents=True)
    rng = np.random.default_rng(0)
    for k, (cat, n) in enumerate((counts or dict.fromkeys(OSR_CATEGORIES, 3)).items()):
        for i in range(n):
            img = np.clip(rng.normal(20 * k + 40, 20, (48, 48)), 0, 255).astype(np.uint8)
            (root / f"{cat}_{i}.jpg").write_bytes(cv2.imencode(".jpg", img)[1].tobytes())
    return root


def train_cli(osr: Path, out: Path, *extra: object) -> Result:
    return cli(
        "train-attributes",
        "--osr",
        osr,
        "--out",
        out,
        "--features",
        "gist",
        "--ranker",
        "linear",
        "--train-per-category",
        2,
        *extra,
    )


def tiff_header(width: int, height: int) -> bytes:
    """A TIFF whose header claims ``width`` x ``height`` 8-bit pixels, with almost no data."""
    entries = [
        (256, 4, 1, width),
        (257, 4, 1, height),
        (258, 3, 1, 8),
        (259, 3, 1, 1),
        (262, 3, 1, 1),
        (273, 4, 1, 8 + 2 + 12 * 9 + 4),
        (277, 3, 1, 1),
        (278, 4, 1, height),
        (279, 4, 1, min(width * height, 2**32 - 1)),
    ]
    ifd = struct.pack("<H", len(entries)) + b"".join(struct.pack("<HHII", *e) for e in entries)
    return b"II*\x00" + struct.pack("<I", 8) + ifd + b"\x00\x00\x00\x00" + b"\x00" * 64


def shift_names(folder: Path, by: int) -> None:
    for p in sorted(folder.iterdir()):
        p.rename(p.with_name(f"{int(p.stem) + by}.tiff"))


def mcap_with_grid(src: Path, dest: Path, grid: dict[str, Any], session: str | None = None) -> Path:
    """A copy of a converted session whose metadata record says ``grid`` (and ``session``)."""
    from relattr_viz.grid import PlaceGrid
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    with SessionReader(src) as r:
        info, frames, desc = r.descriptor_info(), r.frames(), r.descriptors()
        jpegs = dict(r.images())
        md = dict(r.info.metadata)
    if session is not None:
        md["session"] = session
    with dest.open("wb") as fh:
        w = SessionWriter(stream=fh, grid=PlaceGrid(), camera=5, metadata=md, descriptors=info)
        for i, u in enumerate(frames.utime):
            w.add(
                FrameRecord(
                    utime=int(u),
                    jpeg=jpegs[int(u)],
                    xyz=frames.xyz[i],
                    quat_xyzw=frames.quat_xyzw[i],
                    class_id=int(frames.class_id[i]),
                    scores=desc.scores[i],
                    absolute=desc.absolute[i],
                    feature=desc.features[i],
                )
            )
        w.grid = RawGrid(grid)  # type: ignore[assignment]
        w.finish()
    return dest


class RawGrid:
    """Stands in for a PlaceGrid when writing a crafted metadata record."""

    def __init__(self, d: dict[str, Any]) -> None:
        self.d = d

    def to_dict(self) -> dict[str, Any]:
        return self.d


def snapshot(*roots: Path) -> dict[str, tuple[int, int, str]]:
    """Size, mtime and sha256 of every file under ``roots``."""
    out: dict[str, tuple[int, int, str]] = {}
    for root in roots:
        files: Iterable[Path] = [root] if root.is_file() else sorted(root.rglob("*"))
        for p in files:
            if p.is_file():
                st = p.stat()
                out[str(p)] = (st.st_size, st.st_mtime_ns, hashlib.sha256(p.read_bytes()).hexdigest())
    return out


def vpr_name(k: int, east: float | None = None, ext: str = ".png") -> str:
    return format_name(
        E0 + 40.0 * (k % 8) if east is None else east,
        N0 + 40.0 * (k // 8),
        31,
        "U",
        None,
        None,
        pano_id=f"p{k:04d}",
        note=f"p{k:04d}",
        extension=ext,
    )


def place_image(k: int, h: int = 24, w: int = 32) -> np.ndarray:
    rng = np.random.default_rng(k)
    img = np.full((h, w, 3), 40, dtype=np.uint8)
    img[h // 2 :, :] = (k * 37) % 200 + 30
    img[: h // 4, : w // 4] = rng.integers(80, 255, 3, dtype=np.uint8)
    return img


def vpr_folder(folder: Path, n: int = 16, size: tuple[int, int] = (24, 32)) -> list[Path]:
    """``n`` small PNGs named as the VPR downloader names them, on an 8-wide 40 m grid."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for k in range(n):
        ok, buf = cv2.imencode(".png", place_image(k, *size))
        assert ok
        p = folder / vpr_name(k)
        p.write_bytes(buf.tobytes())
        paths.append(p)
    return paths


def no_partials(folder: Path) -> list[Path]:
    """Temporary siblings left under ``folder`` (none expected)."""
    return sorted(folder.rglob(".*.partial-*")) if folder.exists() else []
