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
from typing import TYPE_CHECKING

from relattr_viz.atomic import check_output_path
from relattr_viz.conversion.options import ConvertOptions, ConvertSummary
from relattr_viz.limits import resolve_workers
from relattr_viz.localization import ALL_METHODS, ProtocolConfig
from relattr_viz.progress import StageProgress
from relattr_viz.sample.generate import SAMPLE_DATES, SampleInfo, generate_sample
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.stages.convert import ConvertRequest, run_convert
from relattr_viz.stages.localize import LocalizeRequest, run_localize
from relattr_viz.stages.record import RecordOptions, check_record

if TYPE_CHECKING:  # the localize stage loads its kernels when it runs, not when the CLI starts
    from relattr_viz.runs.localize import LocalizeRun

__all__ = [
    "DEFAULT_FRAMES",
    "DEFAULT_OUT_DIR",
    "DEFAULT_RECORDING",
    "SHOWN_METHOD",
    "DemoResult",
    "check_demo_outputs",
    "run_demo",
]

DEFAULT_OUT_DIR = Path("demo-out")
DEFAULT_RECORDING = Path("recordings/demo.rrd")
DEFAULT_FRAMES = 400
#: the method the demo's recording shows: the paper's RRS
SHOWN_METHOD = "rrs"


@dataclass(frozen=True)
class DemoResult:
    sample: SampleInfo
    converted: tuple[ConvertSummary, ...]
    run: LocalizeRun
    results_path: Path
    recording: Path | None
    seconds: float


def check_demo_outputs(out_dir: Path, recording: Path | None, force: bool = False) -> None:
    """Refuse, before any work, outputs that exist (without ``force``) or cannot be written: the
    MCAPs and results file under ``out_dir`` and the recording (the sample checks its own files)."""
    paths = [out_dir / f"{date}.mcap" for date in SAMPLE_DATES] + [out_dir / "results.json"]
    for path in paths:
        check_output_path(path, force=force)
    if recording is not None:
        check_output_path(recording, force=force)


def run_demo(
    out_dir: Path = DEFAULT_OUT_DIR,
    *,
    recording: Path | None = DEFAULT_RECORDING,
    seed: int = 0,
    frames_per_session: int = DEFAULT_FRAMES,
    config: ProtocolConfig | None = None,
    workers: int | None = None,
    model: Path | None = None,
    progress: StageProgress | None = None,
    force: bool = False,
    command: tuple[str, ...] | None = None,
) -> DemoResult:
    """Generate, convert, localize and record; outputs that exist are replaced only with ``force``.

    ``command`` is the command line the results file records."""
    t0 = time.perf_counter()
    resolve_workers(workers)
    out_dir = Path(out_dir)
    config = config or ProtocolConfig(seed=seed, methods=ALL_METHODS)
    check_demo_outputs(out_dir, recording, force)
    shown = (
        RecordOptions(recording, trial=0, method=SHOWN_METHOD, force=force) if recording is not None else None
    )
    if shown is not None:
        check_record(shown, config)
    sample = generate_sample(
        out_dir / "sample",
        seed=seed,
        frames_per_session=frames_per_session,
        force=force,
        workers=workers or 1,
        progress=progress,
    )
    mcaps = [out_dir / f"{sess.date}.mcap" for sess in sample.sessions]
    summaries = _convert_sample(sample, mcaps, workers=workers, model=model, force=force, progress=progress)
    request = LocalizeRequest(
        mcaps[0],
        mcaps[1],
        config,
        model=model,
        results=out_dir / "results.json",
        recording=shown,
        workers=workers,
        force=force,
        command=command,
    )
    outcome = run_localize(request, progress)
    assert outcome.results is not None
    return DemoResult(
        sample=sample,
        converted=summaries,
        run=outcome.run,
        results_path=outcome.results,
        recording=outcome.recording,
        seconds=time.perf_counter() - t0,
    )


def _convert_sample(
    sample: SampleInfo,
    mcaps: list[Path],
    *,
    workers: int | None,
    model: Path | None,
    force: bool,
    progress: StageProgress | None,
) -> tuple[ConvertSummary, ...]:
    """Convert each sample session to its MCAP with the convert stage, as a real session is."""
    options = ConvertOptions(scale=1.0, workers=workers)
    summaries = []
    for sess, mcap in zip(sample.sessions, mcaps, strict=True):
        source = locate_session(sample.root, sess.date)
        summaries.append(
            run_convert(ConvertRequest(source, mcap, options, model=model, force=force), progress)
        )
    return tuple(summaries)
