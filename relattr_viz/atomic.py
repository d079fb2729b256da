"""Outputs that are either whole or absent.

Every file this package writes goes to a temporary sibling first and is renamed onto the final path
only once it is complete, so an interrupted run (an error, Ctrl-C, a kill) never leaves a half-file
at the final path. A SIGKILL can leave the temporary sibling behind; its name says what it is
(``.<name>.partial-<pid>``) and the next run with the same output ignores and replaces it.
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import shutil
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from relattr_viz.errors import OutputError, printable

__all__ = [
    "atomic_folder",
    "atomic_path",
    "atomic_write",
    "check_distinct",
    "check_output_folder",
    "check_output_path",
    "folders_undone_on_failure",
    "partial_path",
    "remove_stale_partials",
]

#: errno values that mean the output's file system cannot take more data
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def _partial_stem(final: Path) -> str:
    # bytes of the name that are not UTF-8 are spelled \xNN, so that the temporary name is text
    return f".{printable(final.name)}.partial-"


def partial_path(final: Path) -> Path:
    """The temporary sibling that ``final`` is written to before it is renamed (``.<name>.partial-<pid>``)."""
    return final.with_name(f"{_partial_stem(final)}{os.getpid()}")


def remove_stale_partials(final: Path) -> int:
    """Delete temporary siblings (files, or a bag's folders) left by runs that were killed (their
    process is gone); returns how many are left (those of live processes, which may still be
    writing)."""
    try:
        found = list(final.parent.glob(f"{glob.escape(_partial_stem(final))}*"))
    except OSError:
        return 0
    left = 0
    for p in found:
        pid_text = p.name.rsplit("-", 1)[-1]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        if pid == os.getpid():
            left += 1
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
            else:
                with contextlib.suppress(OSError):
                    p.unlink()
            continue
        except PermissionError:
            pass  # another user's live process
        left += 1
    return left


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass  # some file systems cannot sync a folder; the file itself is already synced
    finally:
        os.close(fd)


def check_output_path(path: Path, force: bool = False) -> Path:
    """Fail early, before any work, if ``path`` cannot be written or exists without ``force``."""
    path = Path(path)
    try:
        st: os.stat_result | None = path.stat()  # follows a symlink to what it names
    except OSError:
        st = None
    if st is not None and stat.S_ISDIR(st.st_mode):
        raise OutputError("is a directory, not a file path", path)
    if st is not None and not stat.S_ISREG(st.st_mode):
        raise OutputError(
            "is not a regular file (a device, FIFO or socket); it is never replaced, "
            "even when outputs may be",
            path,
        )
    if st is not None and not force:
        raise OutputError("is off, and the output already exists", path, option="force")
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", path) from exc
    if not os.access(parent, os.W_OK):
        raise OutputError("the output folder is not writable", path)
    return path


@contextlib.contextmanager
def folders_undone_on_failure(folder: Path) -> Iterator[None]:
    """The folders up to ``folder`` that do not exist yet and that the block creates (an output
    check makes an output's folder) are removed again, each only if still empty, when the block
    fails or is interrupted: a run that wrote nothing leaves no empty folder behind."""
    missing: list[Path] = []
    here = Path(folder)
    while not (here.exists() or here.is_symlink()) and here != here.parent:
        missing.append(here)
        here = here.parent
    try:
        yield
    except BaseException:
        for made in missing:  # deepest first; a folder that holds anything is kept
            with contextlib.suppress(OSError):
                made.rmdir()
        raise


def _identity(path: Path) -> tuple[str, tuple[int, int] | None]:
    """The resolved path (symlinks and ``..`` followed) and, if it exists, its (device, inode)."""
    real = os.path.realpath(path)
    try:
        st = Path(real).stat()
    except OSError:
        return real, None
    return real, (st.st_dev, st.st_ino)


def check_distinct(outputs: Sequence[tuple[str, Path]], inputs: Sequence[tuple[str, Path]]) -> None:
    """Refuse, before any work, outputs that would overwrite or write into an input, or each other.

    ``outputs`` and ``inputs`` are ``(what, path)`` pairs (``what`` names the role in messages).
    Paths are compared after resolving symlinks and ``..``, and by inode where they exist (hard
    links, bind mounts). An output may not be an input file, lie inside an input folder, hold an
    input (an output folder, a rosbag2, is replaced whole), or be another output. A rosbag2 input
    is given with the files in it (``session_inputs`` of :mod:`relattr_viz.mcapio.ros2.bag`), which
    may be links to files elsewhere. ``--force`` does not change this: it only lets an output
    replace an older output.
    """
    seen: list[tuple[str, Path, str, tuple[int, int] | None]] = []
    ins = []
    for what, p in inputs:
        real, ident = _identity(Path(p))
        ins.append((what, Path(p), real, ident, Path(real).is_dir()))
    for what, p in outputs:
        out = Path(p)
        real, ident = _identity(out)
        for in_what, in_path, in_real, in_ident, is_dir in ins:
            same = real == in_real or (ident is not None and ident == in_ident)
            if same and not is_dir:
                raise OutputError(
                    f"is the {in_what} ({in_path}); an input is never replaced, even when outputs may be", out
                )
            if is_dir and (same or real.startswith(in_real.rstrip(os.sep) + os.sep)):
                raise OutputError(
                    f"lies inside the {in_what} ({in_path}); outputs are never written into an input",
                    out,
                )
            if in_real.startswith(real.rstrip(os.sep) + os.sep):
                raise OutputError(
                    f"holds the {in_what} ({in_path}); an output folder is replaced whole, and an "
                    "input is never replaced",
                    out,
                )
        for o_what, o_path, o_real, o_ident in seen:
            if real == o_real or (ident is not None and ident == o_ident):
                raise OutputError(f"is also the {o_what} ({o_path}); give each output its own path", out)
        seen.append((what, out, real, ident))


def _no_space(exc: OSError, path: Path) -> OutputError:
    return OutputError(
        f"the disk is full ({exc.strerror or exc}); nothing was written (the partial file was removed)",
        path,
    )


@contextlib.contextmanager
def atomic_write(path: Path, force: bool = False, durable: bool = True) -> Iterator[BinaryIO]:
    """Open a temporary sibling of ``path`` for binary writing; rename it onto ``path`` on success.

    ``durable=False`` skips the fsyncs: the file is still whole or absent after an error or a kill,
    but not necessarily after a power loss (for many small files that are cheap to make again).
    """
    path = check_output_path(Path(path), force=force)
    remove_stale_partials(path)
    tmp = partial_path(path)
    try:
        fh = tmp.open("wb")
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
    try:
        try:
            with fh:
                yield fh
                fh.flush()
                if durable:
                    os.fsync(fh.fileno())
        except OSError as exc:
            if exc.errno in _NO_SPACE:
                raise _no_space(exc, path) from exc
            raise
        if path.exists() and not force:
            raise OutputError("appeared while this run was writing it; not replaced", path)
        try:
            tmp.replace(path)
        except OSError as exc:
            raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
        if durable:
            _fsync_dir(path.parent)  # make the rename itself survive a power loss
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


@contextlib.contextmanager
def atomic_path(path: Path, force: bool = False) -> Iterator[Path]:
    """The temporary sibling of ``path`` (:func:`partial_path`) for a writer that opens the file
    itself (the Rerun SDK's file sink); renamed onto ``path`` when the block ends, removed on any
    error. ``path`` is checked already (:func:`check_output_path`, before the work); an output
    that appeared there meanwhile is replaced only with ``force``."""
    tmp = partial_path(path)
    try:
        yield tmp
        if path.exists() and not force:
            raise OutputError("appeared while this run was writing it; not replaced", path)
        tmp.replace(path)
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise


# -- folders (a rosbag2 output) -------------------------------------------------------------------

#: what a folder may hold for ``--force`` to replace it: a rosbag2 (metadata.yaml and its .mcap)
_BAG_FILES = ("metadata.yaml", "*.mcap")


def _is_replaceable_folder(path: Path) -> bool:
    return all(p.is_file() and any(p.match(pattern) for pattern in _BAG_FILES) for p in path.iterdir())


def check_output_folder(path: Path, force: bool = False) -> Path:
    """Like :func:`check_output_path`, for an output that is a folder (a rosbag2): an existing
    folder is replaced only with ``force`` and only when it holds nothing but a rosbag2's files."""
    path = Path(path)
    if path.suffix == ".mcap":
        raise OutputError(
            "ends in .mcap, but this output is a rosbag2 folder (metadata.yaml and the .mcap "
            "inside it): give a folder name, e.g. the session's date",
            path,
        )
    if path.is_dir():
        if not force:
            raise OutputError("is off, and the output already exists", path, option="force")
        if not _is_replaceable_folder(path):
            raise OutputError(
                "is a folder that holds more than a rosbag2 (metadata.yaml and .mcap files); "
                "it is never replaced, even when outputs may be",
                path,
            )
    elif path.exists() or path.is_symlink():
        raise OutputError("exists and is not a folder; this output is a rosbag2 folder", path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", path) from exc
    if not os.access(path.parent, os.W_OK):
        raise OutputError("the output folder is not writable", path)
    return path


@contextlib.contextmanager
def atomic_folder(path: Path, force: bool = False) -> Iterator[Path]:
    """A temporary sibling folder of ``path`` to write into; renamed onto ``path`` on success (an
    older output there, with ``force``, is replaced), removed with everything in it on failure."""
    path = check_output_folder(Path(path), force=force)
    remove_stale_partials(path)
    tmp = partial_path(path)
    try:
        tmp.mkdir()
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
    try:
        try:
            yield tmp
        except OSError as exc:
            if exc.errno in _NO_SPACE:
                raise _no_space(exc, path) from exc
            raise
        old = None
        if path.exists():
            if not force:
                raise OutputError("appeared while this run was writing it; not replaced", path)
            old = path.with_name(f"{_partial_stem(path)}old-{os.getpid()}")
            path.rename(old)
        try:
            tmp.rename(path)
        except OSError as exc:
            if old is not None:
                old.rename(path)
            raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
        if old is not None:
            shutil.rmtree(old, ignore_errors=True)
        _fsync_dir(path.parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
