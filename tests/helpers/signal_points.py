"""Run the relattr-viz CLI with a signal raised at a chosen point of its Ray run (issue 33).

    python -m tests.helpers.signal_points POINT SIGNAL MARK ARGS...

The signal is raised by the process itself (``signal.raise_signal``: delivered to the main thread
before the call returns), exactly at the point, so a test of that point cannot miss it on a slow or
busy machine. ``MARK`` is written just before, so the test can check the point was reached. Points:

- ``before-ray``: as Ray is about to be imported (the CLI's handlers in place, nothing started);
- ``ray-init``: inside ``ray.init``, once the driver has connected (Ray's own handlers in place);
- ``submit``: once every session task was submitted;
- ``collected``: once every task's result was collected, before Ray stops;
- ``ray-shutdown``: as ``ray.shutdown`` begins;
- ``none``: nowhere (the test signals the process from outside).

SIGINT's default action is restored first: a background shell's jobs start with it ignored. The
local instance's session folder (``/tmp/rv-ray-*``) is written to ``MARK.session`` once made, so a
test checks that *its* folder was removed (other runs on the machine have their own).
"""

from __future__ import annotations

import signal
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

POINTS = ("before-ray", "ray-init", "submit", "collected", "ray-shutdown", "none")


def _after(func: Callable[..., Any], fire: Callable[[], None]) -> Callable[..., Any]:
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        out = func(*args, **kwargs)
        fire()
        return out

    return wrapped


def _before(func: Callable[..., Any], fire: Callable[[], None]) -> Callable[..., Any]:
    def wrapped(*args: Any, **kwargs: Any) -> Any:
        fire()
        return func(*args, **kwargs)

    return wrapped


def _record_session_dir(mark: str) -> None:
    from relattr_viz.cluster import engine

    real = engine._session_dir

    def made() -> str:
        path = real()
        Path(f"{mark}.session").write_text(path)
        return path

    engine._session_dir = made  # type: ignore[assignment]


def _install(point: str, fire: Callable[[], None]) -> None:
    from relattr_viz.cluster import engine, runner

    if point == "before-ray":
        engine.import_ray = _before(engine.import_ray, fire)  # type: ignore[method-assign]
    elif point == "submit":
        runner._submit = _after(runner._submit, fire)  # type: ignore[method-assign]
    elif point == "collected":
        runner._collect = _after(runner._collect, fire)  # type: ignore[method-assign]
    else:
        real_init = engine._init

        def init(ray: Any, *args: Any) -> None:
            worker = ray._private.worker
            if point == "ray-init":
                real_connect = worker.connect
                worker.connect = _after(real_connect, fire)
                try:
                    real_init(ray, *args)
                finally:
                    worker.connect = real_connect
            else:
                real_init(ray, *args)
                ray.shutdown = _before(ray.shutdown, fire)

        engine._init = init  # type: ignore[method-assign]


def main(argv: list[str]) -> None:
    point, sig_name, mark, *args = argv
    if point not in POINTS:
        raise SystemExit(f"unknown point {point!r}; one of {', '.join(POINTS)}")
    signal.signal(signal.SIGINT, signal.default_int_handler)
    sig = signal.Signals[sig_name]
    fired: list[bool] = []

    def fire() -> None:
        if not fired:
            fired.append(True)
            Path(mark).write_text(point)
            signal.raise_signal(sig)

    _record_session_dir(mark)
    if point != "none":
        _install(point, fire)
    sys.argv = ["relattr-viz", *args]
    from relattr_viz.cli import main as cli_main

    cli_main()


if __name__ == "__main__":
    main(sys.argv[1:])
