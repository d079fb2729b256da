"""convert's progress follows the real work: a frame counts once it is written, after its
descriptor, so the bar does not reach its end while descriptors are still being computed."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import numpy.typing as npt

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.mcapio.channels import DescriptorChannelInfo
from relattr_viz.sources.registry import open_source
from tests.helpers.vpr import grid_places, write_folder


class _Recording:
    """A describer that notes the last progress reported when each batch is described."""

    def __init__(self, reports: list[tuple[int, int | None]]) -> None:
        self.reports = reports
        self.seen_at_batch: list[int] = []

    @property
    def input_size(self) -> int:
        return 16

    @property
    def input_fit(self) -> str:
        return "crop"

    def channel_info(self) -> DescriptorChannelInfo:
        return DescriptorChannelInfo("fake", "0" * 64, "none", 2, ("a", "b"), ("x",))

    def describe_prepared(
        self, images: Sequence[npt.NDArray[np.uint8]]
    ) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]:
        self.seen_at_batch.append(self.reports[-1][0] if self.reports else 0)
        n = len(images)
        return np.zeros((n, 2), np.float32), np.zeros((n, 1), np.float32), np.zeros((n, 2), np.float16)


def test_the_bar_counts_a_frame_once_it_is_described_and_written(tmp_path: Path) -> None:
    write_folder(tmp_path / "db", grid_places(4, 3))
    reports: list[tuple[int, int | None]] = []
    model = _Recording(reports)
    opts = ConvertOptions(workers=1, batch_size=4)
    s = convert_session(
        open_source(tmp_path / "db"),
        tmp_path / "o.mcap",
        opts,
        model=model,
        progress=lambda d, t: reports.append((d, t)),
    )
    assert s.frames_written == 12 and len(model.seen_at_batch) == 3
    done = [d for d, _ in reports]
    assert done == sorted(done) and reports[-1] == (12, 12)
    # before each batch is described its frames are not yet counted as done
    assert all(at <= 4 * k for k, at in enumerate(model.seen_at_batch))
