"""Run chosen tests N times, alone or beside a CPU hog, and print how often each failed.

A test that fails now and then is a defect (issue 33): this script measures how often. Each repeat
is one ``pytest`` process, so fixtures, Ray clusters and imports start afresh as in CI::

    python scripts/repeat_faults.py tests/faults/test_signal_faults.py -n 50
    python scripts/repeat_faults.py tests/faults/test_signal_faults.py -n 50 --hog 2

``--hog K`` keeps K busy-looping processes running beside every repeat (2 on a 2-core machine keeps
both cores busy). The last line is ``N passed, M failed`` over the repeats, per test id.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import re
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

_RESULT = re.compile(r"^(PASSED|FAILED|ERROR) (\S+)|^(\S+::\S+) (PASSED|FAILED|ERROR)")


def _spin() -> None:  # a CPU hog: one core kept busy until terminated
    while True:
        pass


def _outcomes(output: str) -> dict[str, str]:
    """Each test id's outcome, from ``pytest -rA`` short summary lines."""
    found: dict[str, str] = {}
    for line in output.splitlines():
        m = _RESULT.match(line.strip())
        if m:
            status, node = (m.group(1), m.group(2)) if m.group(1) else (m.group(4), m.group(3))
            found[node] = status
    return found


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("tests", nargs="+", help="pytest node ids or files")
    parser.add_argument("-n", "--repeats", type=int, default=10, help="how many runs (default 10)")
    parser.add_argument("--hog", type=int, default=0, help="busy processes beside each run (default 0)")
    parser.add_argument("--log", type=Path, help="append each failed run's output to this file")
    args = parser.parse_args(argv)
    passed: Counter[str] = Counter()
    failed: Counter[str] = Counter()
    hogs = [mp.Process(target=_spin, daemon=True) for _ in range(args.hog)]
    for h in hogs:
        h.start()
    try:
        for i in range(1, args.repeats + 1):
            t0 = time.monotonic()
            run = subprocess.run(
                [sys.executable, "-m", "pytest", "-q", "-rA", "-p", "no:cacheprovider", *args.tests],
                capture_output=True, text=True, check=False,
            )  # fmt: skip
            outcomes = _outcomes(run.stdout)
            if not outcomes:
                failed["(collection)"] += 1
            bad = [node for node, status in outcomes.items() if status != "PASSED"]
            for node, status in outcomes.items():
                (passed if status == "PASSED" else failed)[node] += 1
            which = f" ({', '.join(bad)})" if bad else ""
            took = time.monotonic() - t0
            ok = len(outcomes) - len(bad)
            line = f"run {i}/{args.repeats}: {ok} passed, {len(bad)} failed in {took:.0f} s{which}"
            print(line, flush=True)
            if (bad or not outcomes) and args.log is not None:
                with args.log.open("a") as fh:
                    fh.write(f"==== run {i}\n{run.stdout}\n{run.stderr}\n")
    finally:
        for h in hogs:
            h.terminate()
    for node in sorted(set(passed) | set(failed)):
        print(f"{node}: {passed[node]} passed, {failed[node]} failed")
    total_failed = sum(failed.values())
    print(f"{sum(passed.values())} passed, {total_failed} failed")
    return 1 if total_failed else 0


if __name__ == "__main__":
    sys.exit(main())
