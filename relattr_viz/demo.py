"""The whole job on the built-in sample campus (``relattr-viz demo``).

Generates the two sample sessions in NCLT's layout (:mod:`relattr_viz.sample`), converts both with
the very same reader and converter a real session goes through, localizes with the paper's
settings (every method), writes the results file and a Rerun recording. Deterministic for a seed.
The sample is not NCLT: its numbers are not the paper's.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.convert import ConvertOptions, ConvertSummary
from relattr_viz.limits import resolve_workers
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localize import LocalizeRun
from relattr_viz.nclt.session import locate_session
from relattr_viz.progress import StageProgress
from relattr_viz.sample.generate import SampleInfo, generate_sample
from relattr_viz.stages import (
    ConvertRequest,
    LocalizeRequest,
    RecordOptions,
    check_record,
    run_convert,
    run_localize,
)

__all__ = ["DemoResult", "run_demo"]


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
    resolve_workers(workers)
    out_dir = Path(out_dir)
    config = config or ProtocolConfig(seed=seed)
    shown = RecordOptions(recording, trial=0, method="rrs", force=True) if recording is not None else None
    if shown is not None:
        check_record(shown, config)
    sample = generate_sample(
        out_dir / "sample",
        seed=seed,
        frames_per_session=frames_per_session,
        force=True,
        workers=workers or 1,
        progress=progress,
    )
    options = ConvertOptions(scale=1.0, workers=workers)
    summaries = []
    mcaps = [out_dir / f"{sess.date}.mcap" for sess in sample.sessions]
    for sess, mcap in zip(sample.sessions, mcaps, strict=True):
        source = locate_session(sample.root, sess.date)
        summaries.append(
            run_convert(ConvertRequest(source, mcap, options, model=model, force=True), progress)
        )
    request = LocalizeRequest(
        mcaps[0],
        mcaps[1],
        config,
        model=model,
        results=out_dir / "results.json",
        recording=shown,
        workers=workers,
        force=True,
    )
    outcome = run_localize(request, progress)
    assert outcome.results is not None
    return DemoResult(
        sample=sample,
        converted=tuple(summaries),
        run=outcome.run,
        results_path=outcome.results,
        recording=outcome.recording,
        seconds=time.perf_counter() - t0,
    )
