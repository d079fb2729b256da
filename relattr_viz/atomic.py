"""Outputs that are either whole or absent.

Every file this package writes goes to a temporary sibling first and is renamed onto the final path
only once it is complete, so an interrupted run (an error, Ctrl-C, a kill) never leaves a half-file
at the final path. A SIGKILL can leave the temporary sibling behind; its name says what it is
(``.<name>.partial-<pid>``) and the next run with the same output ignores and replaces it.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from relattr_viz.errors import OutputError

__all__ = ["atomic_write", "check_output_path", "partial_path"]


def partial_path(final: Path) -> Path:
    return final.with_name(f".{final.name}.partial-{os.getpid()}")


def _remove_stale_partials(final: Path) -> None:
    """Delete temporary siblings left by runs that were killed (their process is gone)."""
    for p in final.parent.glob(f".{final.name}.partial-*"):
        pid_text = p.name.rsplit("-", 1)[-1]
        if not pid_text.isdigit():
            continue
        pid = int(pid_text)
        if pid == os.getpid():
            continue
        try:
            os.kill(pid, 0)
        except ProcessLookupError:
            with contextlib.suppress(OSError):
                p.unlink()
        except PermissionError:
            pass  # another user's live process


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
    if path.exists() and path.is_dir():
        raise OutputError("is a directory, not a file path", path)
    if path.exists() and not force:
        raise OutputError("already exists (use --force to replace it)", path)
    parent = path.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"cannot create the output folder: {exc.strerror or exc}", path) from exc
    if not os.access(parent, os.W_OK):
        raise OutputError("the output folder is not writable", path)
    return path


@contextlib.contextmanager
def atomic_write(path: Path, force: bool = False, durable: bool = True) -> Iterator[BinaryIO]:
    """Open a temporary sibling of ``path`` for binary writing; rename it onto ``path`` on success.

    ``durable=False`` skips the fsyncs: the file is still whole or absent after an error or a kill,
    but not necessarily after a power loss (for many small files that are cheap to make again).
    """
    path = check_output_path(Path(path), force=force)
    _remove_stale_partials(path)
    tmp = partial_path(path)
    try:
        fh = tmp.open("wb")
    except OSError as exc:
        raise OutputError(f"cannot write: {exc.strerror or exc}", path) from exc
    try:
        with fh:
            yield fh
            fh.flush()
            if durable:
                os.fsync(fh.fileno())
        if path.exists() and not force:
            raise OutputError("appeared while this run was writing it; not replaced", path)
        tmp.replace(path)
        if durable:
            _fsync_dir(path.parent)  # make the rename itself survive a power loss
    except BaseException:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise
