"""How every command reports: one line per message, package errors as one line and an exit code.

Library errors name the option they are about by its dataclass field (``max_gap_s``); the CLI
shows it as its flag (``--max-gap-s``, :func:`relattr_viz.errors.option_flag`: every flag is the
name of the field it fills), for every command alike.
"""

from __future__ import annotations

import os
import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import typer

from relattr_viz.errors import RelattrError, option_flag, shown

__all__ = ["EXIT_ERROR", "EXIT_FAILED", "EXIT_INTERRUPTED", "err", "reported", "say", "warn"]

EXIT_FAILED = 1  # a many-session run finished, but some sessions or pairs failed
EXIT_ERROR = 2
EXIT_INTERRUPTED = 130
#: SIGTERM (kill, systemd, schedulers) and SIGHUP (a closed terminal) are handled as Ctrl-C is; the
#: exit status is the shell's 128 + signal number: 143 for SIGTERM, 129 for SIGHUP.
_TERMINATING = (signal.SIGTERM, signal.SIGHUP)


def say(text: str, err: bool = False) -> None:
    """Print one line; a file name that is not UTF-8 is written back as the bytes it was, and
    control characters (a line feed, a terminal escape in a name) are spelled ``\\xNN``."""
    text = shown(text)
    try:
        data = text.encode("utf-8", "surrogateescape")
    except UnicodeEncodeError:
        data = text.encode("utf-8", "backslashreplace")
    typer.echo(data, err=err)


def err(message: str) -> None:
    say(f"error: {message}", err=True)


def warn(message: str) -> None:
    say(f"warning: {message}", err=True)


class _Terminated(KeyboardInterrupt):
    """SIGTERM or SIGHUP, raised in the main thread so that everything unwinds as on Ctrl-C."""

    def __init__(self, signum: int) -> None:
        super().__init__(signum)
        self.signum = signum


@contextmanager
def _terminate_like_interrupt() -> Iterator[list[int]]:
    """SIGTERM and SIGHUP raise :class:`_Terminated` for the block, SIGINT KeyboardInterrupt; the
    terminating signals received are listed in what it yields (Ray's C++ code turns an exception
    raised while it waits into a plain KeyboardInterrupt, so the list says which signal it was)."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def terminated(signum: int, _frame: object) -> None:
        received.append(signum)
        raise _Terminated(signum)

    # Ctrl-C raises KeyboardInterrupt; a signal the process was told to ignore (nohup's SIGHUP, a
    # background job's SIGINT) stays ignored
    wanted = {signal.SIGINT: signal.default_int_handler, **dict.fromkeys(_TERMINATING, terminated)}
    previous = {
        sig: signal.signal(sig, handler)
        for sig, handler in wanted.items()
        if signal.getsignal(sig) is not signal.SIG_IGN
    }
    try:
        yield received
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _exit_now(signum: int, _frame: object) -> None:
    """Before a command starts its work (and after it ended) a signal has nothing to unwind."""
    if signum == signal.SIGINT:
        err("interrupted")
        raise SystemExit(EXIT_INTERRUPTED)
    err(f"terminated by {signal.Signals(signum).name}")
    raise SystemExit(128 + signum)


def exit_on_signals() -> None:
    """From here on SIGINT, SIGTERM and SIGHUP end the process with one line and 130, 143 or 129
    (``main`` calls it first; each command's :func:`reported` block handles them inside). Those
    the process was told to ignore (``nohup``, a background job's SIGINT) stay ignored."""
    if threading.current_thread() is not threading.main_thread():
        return
    for sig in (signal.SIGINT, *_TERMINATING):
        if signal.getsignal(sig) is not signal.SIG_IGN:
            signal.signal(sig, _exit_now)


@contextmanager
def reported(out: Path | None = None, interrupted: str | None = None) -> Iterator[None]:
    """Turn package errors, Ctrl-C, SIGTERM and SIGHUP into one line and an exit code.

    ``interrupted`` is what the interruption line adds (default: that nothing was written at ``out``).
    """
    where = f"; nothing was written at {out}" if out is not None else ""
    if interrupted is not None:
        where = f"; {interrupted}"
    received: list[int] = []
    try:
        with _terminate_like_interrupt() as received:
            yield
    except RelattrError as exc:
        err(exc.exact(option_flag))  # a file name that is not UTF-8 goes out as its bytes
        raise typer.Exit(EXIT_ERROR) from None
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, _Terminated) else (received[-1] if received else None)
        if signum is None:
            err(f"interrupted{where}")
            raise typer.Exit(EXIT_INTERRUPTED) from None
        err(f"terminated by {signal.Signals(signum).name}{where}")
        raise typer.Exit(128 + signum) from None
    except OSError as exc:  # a last resort: the stages turn the expected ones into RelattrError
        name = exc.filename if exc.filename is not None else (out or "")
        err(f"{os.fsdecode(name)}: {exc.strerror or exc}")
        raise typer.Exit(EXIT_ERROR) from None
