"""The whole job on the built-in sample campus (``relattr-viz demo``).

Generates the two sample sessions in NCLT's layout (:mod:`relattr_viz.sample`), converts both with
the very same reader and converter a real session goes through, localizes with the paper's
settings (every method), writes the results file and a Rerun recording. Deterministic for a seed.
The sample is not NCLT: its numbers are not the paper's.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.convert import ConvertOptions, ConvertSummary, convert_session, load_describer
from relattr_viz.localize import LocalizeRun, localize, write_results
from relattr_viz.nclt.session import locate_session
from relattr_viz.protocol import ProtocolConfig
from relattr_viz.sample.generate import SampleInfo, generate_sample

__all__ = ["DemoResult", "run_demo"]

StageProgress = Callable[[str, int, int | None], None]


@dataclass(frozen=True)
class DemoResult:
    sample: SampleInfo
    converted: tuple[ConvertSummary, ...]
    run: LocalizeRun
    results_path: Path
    recording: Path | None
    seconds: float


def run_demo(
    out_dir: Path = Path("demo-out"),
    *,
    recording: Path | None = Path("recordings/demo.rrd"),
    seed: int = 0,
    frames_per_session: int = 400,
    config: ProtocolConfig | None = None,
    workers: int | None = None,
    model: Path | None = None,
    progress: StageProgress | None = None,
) -> DemoResult:
    """Generate, convert, localize and record; every output under ``out_dir`` is replaced."""
    t0 = time.perf_counter()
    out_dir = Path(out_dir)
    config = config or ProtocolConfig(seed=seed)
    if recording is not None:
        from relattr_viz.visualize import check_request

        check_request(recording, trial=0, method="rrs", config=config, force=True)

    def stage(name: str) -> Callable[[int, int | None], None]:
        def report(done: int, total: int | None) -> None:
            if progress is not None:
                progress(name, done, total)

        return report

    sample = generate_sample(
        out_dir / "sample",
        seed=seed,
        frames_per_session=frames_per_session,
        force=True,
        workers=workers or 1,
        progress=lambda name, done, total: stage(name)(done, total),
    )
    describer = load_describer(model)
    options = ConvertOptions(scale=1.0, workers=workers)
    summaries = []
    mcaps = []
    for sess in sample.sessions:
        source = locate_session(sample.root, sess.date)
        out = out_dir / f"{sess.date}.mcap"
        summaries.append(
            convert_session(
                source, out, options, model=describer, force=True, progress=stage(f"convert {sess.date}")
            )
        )
        mcaps.append(out)
    run = localize(mcaps[0], mcaps[1], config, model=model, progress=stage("localize"), workers=workers)
    results_path = write_results(run, out_dir / "results.json", force=True)
    written = None
    if recording is not None:
        from relattr_viz.record import record_run

        written = record_run(run, recording, trial=0, method="rrs", force=True)
    return DemoResult(
        sample=sample,
        converted=tuple(summaries),
        run=run,
        results_path=results_path,
        recording=written,
        seconds=time.perf_counter() - t0,
    )
