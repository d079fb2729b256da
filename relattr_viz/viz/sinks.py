"""Where a Rerun recording goes, and how it gets there whole: the one publish path of every
recording this package writes (a trial's, the frontier's, the long-term matrix's).

:func:`check_sinks` refuses, before any work, a request with no output or with both viewer
options, and a viewer URL that nothing answers at (:func:`check_viewer`); :func:`check_rrd_path`
an output file that cannot be written or is not a ``.rrd``. :func:`publish` opens the
recording's sinks (a file, a new viewer, a running one, or a file and a viewer together), lets
the caller log, then flushes and closes the recording. The file is written to a temporary sibling
(:func:`~relattr_viz.atomic.atomic_path`) and renamed onto the output only once it is complete; on
any error the recording is disconnected and the partial file removed.
"""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from relattr_viz.atomic import atomic_path, check_output_path
from relattr_viz.errors import ConfigError, OutputError

__all__ = [
    "VIEWER_FLUSH_S",
    "VIEWER_TIMEOUT_S",
    "check_rrd_path",
    "check_sinks",
    "check_viewer",
    "new_recording",
    "publish",
]

#: seconds the end of a recording may wait for a viewer to take the rest of it
VIEWER_FLUSH_S = 30.0
#: how long a viewer given by URL may take to accept a connection
VIEWER_TIMEOUT_S = 5.0


def check_sinks(out: Path | None, spawn: bool, connect: str | None) -> None:
    """Refuse a request that names no output, or both a new viewer and a running one."""
    if out is None and not spawn and connect is None:
        raise ConfigError("give an output path, spawn=True or connect=URL (or a path and one of them)")
    if spawn and connect is not None:
        raise ConfigError("give spawn=True or connect=URL, not both")
    if connect is not None:
        check_viewer(connect)


def check_viewer(url: str, timeout_s: float = VIEWER_TIMEOUT_S) -> None:
    """OutputError naming ``url`` unless something accepts a connection at its host and port
    within ``timeout_s`` (Rerun's own client retries for most of a minute, printing errors)."""
    import socket
    from urllib.parse import urlsplit

    try:
        parts = urlsplit(url)
        host, port = parts.hostname, parts.port
    except ValueError as exc:
        raise ConfigError(f"{url!r} is not a URL ({exc})", option="connect") from None
    if not host:
        raise ConfigError(f"{url!r} names no host (e.g. rerun+http://127.0.0.1:9876/proxy)", option="connect")
    port = port or (443 if parts.scheme.endswith("https") else 80)
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except OSError as exc:
        reason = "no answer" if isinstance(exc, TimeoutError) else (exc.strerror or str(exc))
        raise OutputError(
            f"{url}: no Rerun viewer answers there ({reason}); start one with: rerun", option="connect"
        ) from None


def check_rrd_path(out: Path, force: bool = False) -> Path:
    """``out`` checked as an output file (:func:`~relattr_viz.atomic.check_output_path`) that is a
    ``.rrd``; returns it."""
    final = check_output_path(Path(out), force=force)
    if final.suffix != ".rrd":
        raise OutputError("a Rerun recording must end in .rrd", final)
    return final


def new_recording(application_id: str) -> Any:
    """A fresh recording stream (a new random id) that logs only our own timelines, not the clock."""
    import rerun as rr  # heavy: imported where used, so the CLI stays fast

    rec = rr.RecordingStream(application_id, recording_id=uuid.uuid4())
    rec.set_log_time_enabled(False)
    return rec


@contextlib.contextmanager
def _sink_path(path: Path | None) -> Iterator[str | None]:
    """``path`` as text the Rerun SDK can take (it wants UTF-8).

    A folder whose name is not UTF-8 is reached through this process's open descriptor of it
    (``/proc/self/fd/N``, Linux), held open until the recording is closed; the file name itself
    is text already (see :func:`~relattr_viz.atomic.partial_path`).
    """
    if path is None:
        yield None
        return
    text = str(path)
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        if not Path("/proc/self/fd").is_dir():
            raise OutputError(
                "the Rerun SDK cannot write into a folder whose name is not UTF-8", path
            ) from None
        fd = os.open(path.parent, os.O_RDONLY | os.O_DIRECTORY)
        try:
            yield f"/proc/self/fd/{fd}/{path.name}"
        finally:
            os.close(fd)
        return
    yield text


def _open_sinks(rec: Any, blueprint: Any, target: str | None, spawn: bool, connect: str | None) -> None:
    """A file at ``target`` (``rec.save``), a new viewer (``rec.spawn``), a running one
    (``rec.connect_grpc``), or a file and a viewer together (``rec.set_sinks``)."""
    import rerun as rr

    if target is not None and not spawn and connect is None:
        rec.save(target, default_blueprint=blueprint)
    elif target is None and spawn:
        rec.spawn(default_blueprint=blueprint)
    elif target is None:
        rec.connect_grpc(connect, default_blueprint=blueprint)
    else:
        if spawn:
            rec.spawn(connect=False)
        grpc = rr.GrpcSink() if connect is None else rr.GrpcSink(connect)
        rec.set_sinks(rr.FileSink(target), grpc, default_blueprint=blueprint)


def _close(rec: Any, streaming: bool) -> None:
    """Flush ``rec`` and disconnect it, which closes its file sink: the ``.rrd`` is complete."""
    try:
        # a viewer that cannot be reached can leave the SDK waiting for ever once enough was
        # logged for it: the wait is bounded while streaming (the data has mostly gone out
        # while logging; this waits only for the rest), unbounded for a file alone
        rec.flush(timeout_sec=VIEWER_FLUSH_S if streaming else 1e38)
    except RuntimeError as exc:  # a viewer that cannot be reached
        raise OutputError(f"could not stream the recording to the Rerun viewer: {exc}") from exc
    rec.disconnect()


@contextlib.contextmanager
def publish(
    rec: Any,
    blueprint: Any,
    out: Path | None,
    *,
    spawn: bool = False,
    connect: str | None = None,
    force: bool = False,
) -> Iterator[None]:
    """Open ``rec``'s sinks with ``blueprint`` for the block to log into, then close it (module doc).

    ``out`` (checked already: :func:`check_rrd_path`) is written whole or not at all; ``spawn``
    opens a new viewer, ``connect`` streams to a running one (checked: :func:`check_sinks`).
    """
    with contextlib.ExitStack() as files:
        tmp = files.enter_context(atomic_path(out, force=force)) if out is not None else None
        target = files.enter_context(_sink_path(tmp))
        try:
            try:
                _open_sinks(rec, blueprint, target, spawn, connect)
            except (RuntimeError, OSError, ValueError) as exc:
                raise OutputError(f"cannot open the recording's output: {exc}", tmp) from exc
            yield
            _close(rec, streaming=spawn or connect is not None)
        except BaseException:
            with contextlib.suppress(Exception):
                rec.disconnect()
            raise
