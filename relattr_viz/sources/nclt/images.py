"""Where an NCLT session's Ladybug3 images come from: a folder, or the lb3 tarball as a stream.

Unpacked layout: ``<root>/images/<date>/lb3/Cam<k>/<utime>.tiff``. Packed: ``<date>_lb3.tar.gz``
holding ``<date>/lb3/Cam<k>/<utime>.tiff`` (about 100 GB), read with ``tarfile`` in stream mode so
that nothing is unpacked to disk. Both yield :class:`RawFrame` records for one camera; a frame from
a folder carries its path (a worker reads it), a frame from a tarball carries its bytes.
"""

from __future__ import annotations

import contextlib
import gzip
import re
import stat
import tarfile
import zlib
from collections.abc import Iterator
from pathlib import Path

from relattr_viz.errors import DatasetError
from relattr_viz.limits import MAX_FRAME_BYTES, MAX_UTIME_US
from relattr_viz.sources.types import SKIP_TOO_LARGE, RawFrame

__all__ = ["CAMERAS", "SKIP_BAD_NAME", "iter_folder", "iter_tarball"]

CAMERAS = range(6)
_NAME = re.compile(r"^(\d+)\.tiff?$", re.IGNORECASE)
#: Skip reasons of frames that are never read (``RawFrame.problem``).
SKIP_BAD_NAME = "file name is not a utime in range (microseconds since 1970)"


def _utime_of(digits: str) -> int | None:
    """The utime a file name gives, or None when it cannot be one (too large for ns in int64)."""
    if len(digits) > 19:
        return None
    value = int(digits)
    return value if value <= MAX_UTIME_US else None


def _camera_dir_name(camera: int) -> str:
    if camera not in CAMERAS:
        raise DatasetError(f"camera must be 0..5 (Cam5 faces forward), got {camera}")
    return f"Cam{camera}"


def iter_folder(folder: Path, camera: int) -> Iterator[RawFrame]:
    """Frames of one camera from an unpacked session, in time order.

    ``folder`` may be the session's ``lb3`` folder, its parent (``images/<date>``), or the camera
    folder itself. Files whose names are not ``<utime>.tiff`` are ignored.
    """
    cam_dir = _find_camera_dir(Path(folder), camera)
    frames: list[tuple[int, Path, str | None]] = []
    for p in cam_dir.iterdir():
        m = _NAME.match(p.name)
        if not m:
            continue
        try:
            st = p.stat()
        except OSError:
            continue
        if not stat.S_ISREG(st.st_mode):
            continue
        utime = _utime_of(m.group(1))
        problem = None
        if utime is None:
            problem = SKIP_BAD_NAME
        elif st.st_size > MAX_FRAME_BYTES:
            problem = SKIP_TOO_LARGE
        frames.append((-1 if utime is None else utime, p, problem))
    frames.sort(key=lambda f: (f[0], f[1].name))
    for utime, p, problem in frames:
        name = f"{cam_dir.name}/{p.name}"
        if problem is not None:
            yield RawFrame(utime=utime, source=str(p), problem=problem, name=name)
        else:
            yield RawFrame(utime=utime, source=str(p), path=p, name=name)


def _find_camera_dir(folder: Path, camera: int) -> Path:
    name = _camera_dir_name(camera)
    if not folder.exists():
        raise DatasetError("images folder not found", folder)
    candidates = [folder, folder / name, folder / "lb3" / name]
    for c in candidates:
        if c.is_dir() and c.name.lower() == name.lower():
            return c
    # One more level: images/<date>/lb3/CamK when given images/, if that names one session only
    found = [c for c in sorted(folder.glob(f"*/lb3/{name}")) if c.is_dir()]
    if len(found) > 1:
        dates = ", ".join(c.parent.parent.name for c in found[:5])
        raise DatasetError(
            f"holds several sessions ({dates}); point at one of them (<folder>/<date>/lb3)", folder
        )
    if found:
        return found[0]
    raise DatasetError(f"no {name} folder here (looked for {name}/ and lb3/{name}/)", folder)


def iter_tarball(tarball: Path, camera: int) -> Iterator[RawFrame]:
    """Frames of one camera streamed from an lb3 tarball, in archive order.

    The archive is read once, front to back, without unpacking. A truncated or corrupt archive
    raises DatasetError naming it and how far reading got.
    """
    name = _camera_dir_name(camera)
    tarball = Path(tarball)
    if not tarball.is_file():
        raise DatasetError("tarball not found", tarball)
    seen = 0
    try:
        with contextlib.ExitStack() as stack:
            with tarball.open("rb") as probe:
                is_gzip = probe.read(2) == b"\x1f\x8b"
            gz: gzip.GzipFile | None = None
            if is_gzip:
                # tarfile's own stream mode never checks the gzip CRC, so flipped bytes would pass
                # silently; GzipFile checks CRC and length once the stream is read to its end.
                gz = stack.enter_context(gzip.open(tarball, "rb"))
                tar = stack.enter_context(tarfile.open(fileobj=gz, mode="r|"))
            else:
                tar = stack.enter_context(tarfile.open(tarball, mode="r|*"))
            for member in tar:
                if not member.isfile():
                    continue
                parts = member.name.split("/")
                if len(parts) < 2 or parts[-2].lower() != name.lower():
                    continue
                m = _NAME.match(parts[-1])
                if not m:
                    continue
                source = f"{tarball}:{member.name}"
                frame_name = f"{parts[-2]}/{parts[-1]}"
                utime = _utime_of(m.group(1))
                if utime is None or member.size > MAX_FRAME_BYTES:
                    # never read: a gzip bomb's member would otherwise be held in memory whole
                    seen += 1
                    problem = SKIP_BAD_NAME if utime is None else SKIP_TOO_LARGE
                    yield RawFrame(
                        utime=-1 if utime is None else utime, source=source, problem=problem, name=frame_name
                    )
                    continue
                fh = tar.extractfile(member)
                if fh is None:
                    continue
                data = fh.read()
                if len(data) != member.size:
                    raise EOFError("member shorter than its header says")
                seen += 1
                yield RawFrame(utime=utime, source=source, data=data, name=frame_name)
            if gz is not None:
                while gz.read(1 << 20):  # to the gzip trailer, whose CRC and length are checked
                    pass
    except (tarfile.TarError, EOFError, zlib.error, OSError) as exc:
        raise DatasetError(
            f"truncated or corrupt archive after {seen} {name} frames ({type(exc).__name__}: {exc})",
            tarball,
        ) from exc
