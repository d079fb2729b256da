"""Hold the terminating signals over a block that must not be cut in two, and deliver them after.

Ray's ``ray.init`` installs handlers of its own for SIGTERM (a Python one that calls
``sys.exit(15)`` and, in the C++ core worker, absl's failure handler that prints a crash dump and
exits 1), and ``ray.shutdown`` leaves SIGTERM at its default action. A signal that lands inside
either used to end a run with exit 1 or 15, a crash dump and Ray processes left behind (issue 33).

:class:`SignalHold` makes that window empty: while it holds, SIGTERM, SIGHUP and SIGINT are only
recorded, and a ``signal.signal`` call for one of them made inside the block (Ray's) is ignored.
:meth:`SignalHold.release` puts back the handlers that were in place before and then delivers each
recorded signal once, to those handlers, at a point the caller chose (inside its ``try``, so that
its cleanup runs). Signals are not blocked with ``pthread_sigmask``: processes started inside the
block (Ray's GCS, raylet and workers) would inherit the blocked mask, ignore SIGTERM and be
SIGKILLed after a timeout (measured: ``ray.shutdown`` 5.3 s instead of 1.4 s).

Only the main thread can own signal handlers; elsewhere a hold does nothing. A signal whose
handler is ``SIG_IGN`` (``nohup``, a background job's SIGINT) stays ignored, and one whose handler
was not set from Python is left alone.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable
from types import FrameType
from typing import Any

__all__ = ["HELD_SIGNALS", "SignalHold"]

#: the signals a hold records instead of acting on
HELD_SIGNALS = (signal.SIGTERM, signal.SIGHUP, signal.SIGINT)

_Handler = Callable[[int, FrameType | None], Any] | int | signal.Handlers | None


class SignalHold:
    """Records SIGTERM, SIGHUP and SIGINT from :meth:`hold` (called on creation) until
    :meth:`release`, which restores the handlers and delivers what was recorded."""

    def __init__(self) -> None:
        self._before: dict[int, _Handler] = {}
        self._pending: list[int] = []
        self._real_signal: Callable[..., Any] | None = None
        self.hold()

    @property
    def holding(self) -> bool:
        return self._real_signal is not None

    @property
    def pending(self) -> tuple[int, ...]:
        """The signals recorded and not yet delivered, in the order they came (each once)."""
        return tuple(dict.fromkeys(self._pending))

    def _record(self, signum: int, _frame: FrameType | None) -> None:
        self._pending.append(signum)

    def _ignore_change(self, signum: int, handler: _Handler) -> _Handler:
        """``signal.signal`` while holding: a held signal keeps the recorder (the handler asked
        for is dropped, and the recorder is returned as the previous one)."""
        real = self._real_signal
        assert real is not None
        if signum in self._before and threading.current_thread() is threading.main_thread():
            return self._record
        return real(signum, handler)  # type: ignore[no-any-return]

    def hold(self) -> None:
        """Start recording (on the main thread; a no-op elsewhere or when already holding)."""
        if self.holding or threading.current_thread() is not threading.main_thread():
            return
        self._before = {}
        for sig in HELD_SIGNALS:
            current = signal.getsignal(sig)
            if current is signal.SIG_IGN or current is None:  # None: not set from Python
                continue
            self._before[sig] = current
            signal.signal(sig, self._record)
        self._real_signal = signal.signal
        signal.signal = self._ignore_change  # type: ignore[assignment]

    def release(self) -> None:
        """Put back the handlers in place before :meth:`hold`, then deliver each recorded signal
        once (its handler may raise, as Ctrl-C's does: the exception comes out of this call)."""
        real = self._real_signal
        if real is None:
            return
        signal.signal = real
        self._real_signal = None
        for sig, handler in self._before.items():
            real(sig, handler)
        pending, self._pending = self.pending, []
        for sig in pending:
            signal.raise_signal(sig)
