"""Before a ``convert-many`` run starts Ray: the sessions whose output exists and verifies are
skipped here, so that a rerun that has nothing left to do starts neither Ray nor the describers.
An output that exists and does not verify is a failure (``--force`` replaces it), as in the task."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path

from relattr_viz.cluster.plan import SessionJob
from relattr_viz.cluster.runner import SessionOutcome
from relattr_viz.cluster.verify import check_output
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import RelattrError, option_flag, printable
from relattr_viz.mcapio.channels import DescriptorChannelInfo

__all__ = ["check_existing", "model_channel"]


def model_channel(model: Path | None) -> DescriptorChannelInfo:
    """What the descriptor channel of ``model`` (None: the shipped default) says of it."""
    from relattr_viz.conversion.describer import load_describer

    return load_describer(model).channel_info()


def check_existing(
    jobs: Sequence[SessionJob],
    options: ConvertOptions,
    channel: DescriptorChannelInfo | None,
) -> dict[int, SessionOutcome]:
    """The outcome of each job whose output exists: skipped when it verifies, failed when not
    (or when its input cannot be read); jobs without an output are left to the run."""
    from relattr_viz.sources.registry import open_source

    done: dict[int, SessionOutcome] = {}
    for i, job in enumerate(jobs):
        if not job.out.exists():
            continue
        opts = options if job.grid_from is None else replace(options, grid_from=job.grid_from)
        try:
            source = open_source(job.root, job.fmt, session=job.session)
            problem = check_output(job.out, source, opts, channel)
        except RelattrError as exc:
            done[i] = SessionOutcome(job=job, status="failed", error=printable(str(exc)))
            continue
        if problem is None:
            done[i] = SessionOutcome(job=job, status="skipped", reason="output exists and verifies")
        else:
            msg = f"{printable(str(job.out))}: exists but {problem}; use {option_flag('force')} to replace it"
            done[i] = SessionOutcome(job=job, status="failed", error=msg)
    return done
