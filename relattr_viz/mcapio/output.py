"""Where a converted session is written, by profile: one MCAP file (``foxglove``), or a rosbag2
folder holding ``metadata.yaml`` and ``<folder>_0.mcap`` (``ros2``). Either way the output is whole
or absent (:mod:`relattr_viz.atomic`)."""

from __future__ import annotations

import contextlib
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from relattr_viz.atomic import atomic_folder, atomic_write, check_output_folder, check_output_path
from relattr_viz.mcapio.encoding import FOXGLOVE, ROS2, MessageEncoder, check_profile
from relattr_viz.mcapio.protobuf import ProtobufEncoder
from relattr_viz.mcapio.writer import SessionWriter

__all__ = ["SessionOutput", "check_session_output", "output_name", "session_output"]


def output_name(name: str, profile: str) -> str:
    """The output of session ``name`` in a folder of outputs (convert-many)."""
    check_profile(profile)
    return name if profile == ROS2 else f"{name}.mcap"


def check_session_output(out: Path, profile: str, force: bool = False) -> Path:
    """Refuse, before any work, an output of ``profile`` that cannot be written."""
    check_profile(profile)
    if profile == ROS2:
        return check_output_folder(Path(out), force=force)
    return check_output_path(Path(out), force=force)


@dataclass
class SessionOutput:
    """The open output: the MCAP stream, the profile's encoder, and what completes it."""

    stream: BinaryIO
    encoder: MessageEncoder
    folder: Path | None = None  # the bag's temporary folder (ros2)
    file_name: str = ""

    def finish(self, writer: SessionWriter) -> None:
        """Finish the MCAP and, for a rosbag2, write its metadata.yaml."""
        writer.finish()
        if self.folder is None:
            return
        from relattr_viz.mcapio.ros2.bag import METADATA_FILE, metadata_yaml

        stats = writer.stats
        text = metadata_yaml(
            self.file_name, writer.channels, stats.counts, stats.start_ns or 0, stats.end_ns or 0
        )
        (self.folder / METADATA_FILE).write_text(text, encoding="utf-8")


@contextlib.contextmanager
def session_output(
    out: Path, profile: str, *, camera: int | None, force: bool = False
) -> Iterator[SessionOutput]:
    """Open the output of one session; it appears at ``out`` only if the block completes."""
    check_profile(profile)
    if profile == FOXGLOVE:
        with atomic_write(Path(out), force=force) as fh:
            yield SessionOutput(stream=fh, encoder=ProtobufEncoder())
        return
    from relattr_viz.mcapio.ros2.bag import bag_file_name
    from relattr_viz.mcapio.ros2.encoder import Ros2Encoder

    name = bag_file_name(Path(out))
    with atomic_folder(Path(out), force=force) as folder, (folder / name).open("wb") as fh:
        yield SessionOutput(stream=fh, encoder=Ros2Encoder(camera), folder=folder, file_name=name)
