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
import stat
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import BinaryIO

from relattr_viz.errors import OutputError
from relattr_viz.limits import printable

__all__ = ["atomic_write", "check_distinct", "check_output_path", "partial_path", "remove_stale_partials"]

#: errno values that mean the output's file system cannot take more data
_NO_SPACE = {errno.ENOSPC, errno.EDQUOT, errno.EFBIG}


def _partial_stem(final: Path) -> str:
    # bytes of the name that are not UTF-8 are spelled \xNN, so that the temporary name is text
    return f".{printable(final.name)}.partial-"


def partial_path(final: Path) -> Path:
    return final.with_name(f"{_partial_stem(final)}{os.getpid()}")


def remove_stale_partials(final: Path) -> int:
    """Delete temporary siblings left by runs that were killed (their process is gone); returns
    how many are left (those of live processes, which may still be writing)."""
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
    links, bind mounts). An output may not be an input file, lie inside an input folder, or be
    another output. ``--force`` does not change this: it only lets an output replace an older output.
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
