"""Faults in rosbag2 folders (relattr_viz/mcapio/ros2/, issue 28): a metadata.yaml that is an alias
bomb, a FIFO, a device, huge, empty or of an unknown version; bag members that are links to an
output, folders or FIFOs; message definitions inside the bag that keep a type's name and change its
fields, or make the decoder loop; poses beyond the positions' bound. Each is one ``error:`` line
naming the file, exit status 2, nothing written and no input changed, in bounded time and memory
(the cases that hung or grew run in a process of their own, with a memory limit and a timeout)."""

from __future__ import annotations

import os
import resource
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest
import yaml

from relattr_viz.errors import McapFormatError
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.mcapio.ros2.msgdefs import schema_text
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.faults import snapshot
from tests.helpers.ros2_bags import (
    append_sequence_count,
    copy_bag,
    edit_metadata,
    keep,
    rewrite_mcap,
    rewrite_topic,
)

pytestmark = pytest.mark.faults

SEP = "=" * 80
PLACE_CLASS = schema_text("relattr_viz_msgs/msg/PlaceClass")
POSE = schema_text("geometry_msgs/msg/PoseStamped")
DESCRIPTOR = schema_text("relattr_viz_msgs/msg/FrameDescriptor")
IMAGE = schema_text("sensor_msgs/msg/CompressedImage")
#: what a command may use before it is stopped: a run that loops or grows is a failure, not a hang
MEMORY = 3 << 30
TIMEOUT = 90


@dataclass(frozen=True)
class Bags:
    root: Path  # the NCLT-layout sample the bags were converted from
    dates: tuple[str, str]
    database: Path
    queries: Path
    mcap: Path  # the database session in the default profile


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> Bags:
    """A small sample's two sessions as rosbag2 folders (with descriptors), and the first one in
    the default profile."""
    from relattr_viz.conversion.describer import load_describer
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.sample import generate_sample
    from relattr_viz.sources.nclt.session import locate_session

    base = tmp_path_factory.mktemp("ros2-faults")
    info = generate_sample(base / "sample", seed=0, frames_per_session=40, image_size=(96, 128))
    describer = load_describer()
    dates = (info.sessions[0].date, info.sessions[1].date)
    for d in dates:
        convert_session(
            locate_session(info.root, d),
            base / d,
            ConvertOptions(scale=1.0, workers=1, profile="ros2"),
            model=describer,
        )
    mcap = base / f"{dates[0]}.mcap"
    convert_session(
        locate_session(info.root, dates[0]), mcap, ConvertOptions(scale=1.0, workers=1), model=describer
    )
    return Bags(info.root, dates, base / dates[0], base / dates[1], mcap)


def _bag(bags: Bags, tmp_path: Path) -> Path:
    return copy_bag(bags.database, tmp_path / "bag")


def _localize(bag: Path, bags: Bags, out: Path, *extra: object) -> Any:
    return cli("localize", bag, bags.queries, "--trials", 1, "--out", out, *extra)


def _refused(bag: Path, bags: Bags, tmp_path: Path, *needles: str) -> str:
    """localize on ``bag`` is one line naming the bag's file and ``needles``; nothing written, the
    bag unchanged."""
    before = snapshot(bag)
    out = tmp_path / "results.json"
    line = sole_error_line(_localize(bag, bags, out), str(bag), *needles)
    assert not out.exists() and snapshot(bag) == before
    return line


def _limit_memory() -> None:
    resource.setrlimit(resource.RLIMIT_AS, (MEMORY, MEMORY))


def bounded_cli(*args: object) -> subprocess.CompletedProcess[str]:
    """``relattr-viz ARGS`` in its own process, under a memory limit and a timeout."""
    return subprocess.run(
        [sys.executable, "-m", "relattr_viz.cli", *(str(a) for a in args)],
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
        preexec_fn=_limit_memory,
        env={**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[2])},
    )


def one_line(r: subprocess.CompletedProcess[str], *needles: str) -> str:
    """The process failed with status 2 and one ``error:`` line holding every needle."""
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert r.returncode == 2 and len(lines) == 1, (r.returncode, r.stderr[-2000:])
    assert lines[0].startswith("error: ") and "Traceback" not in r.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def _localize_bounded(bag: Path, bags: Bags, tmp_path: Path, *needles: str) -> str:
    before = snapshot(bag) if bag.is_dir() else {}
    out = tmp_path / "results.json"
    line = one_line(bounded_cli("localize", bag, bags.queries, "--trials", 1, "--out", out), *needles)
    assert not out.exists()
    if before:
        assert snapshot(bag) == before
    return line


def _grid_from_bounded(bag: Path, bags: Bags, tmp_path: Path, *needles: str) -> str:
    out = tmp_path / "q.mcap"
    r = bounded_cli(
        "convert", bags.root, "-s", bags.dates[1], "--grid-from", bag, "-o", out, "--no-descriptors",
        "--workers", 1,
    )  # fmt: skip
    line = one_line(r, *needles)
    assert not out.exists()
    return line


# -- metadata.yaml (defects 1, 3, 4 and the minor ones) ---------------------------------------------


def _bomb(bag: Path, where: str) -> None:
    """metadata.yaml with nine levels of anchors, each a list of nine of the one before, the last
    one put at ``where`` (9**9 strings when expanded)."""
    meta = bag / "metadata.yaml"
    doc = yaml.safe_load(meta.read_text())
    info = doc["rosbag2_bagfile_information"]
    if where == "relative_file_paths":
        info["relative_file_paths"] = "BOMB"
    elif where == "storage_identifier":
        info["storage_identifier"] = "BOMB"
    else:
        info["topics_with_message_count"][0]["topic_metadata"]["name"] = "BOMB"
    anchors = ["x_anchors:", "  - &a0 [" + ", ".join(["lol"] * 9) + "]"]
    anchors += [f"  - &a{k} [" + ", ".join([f"*a{k - 1}"] * 9) + "]" for k in range(1, 9)]
    text = yaml.safe_dump(doc, sort_keys=False).replace("BOMB", "*a8")
    meta.write_text("\n".join(anchors) + "\n" + text)


@pytest.mark.slow
@pytest.mark.parametrize("where", ["relative_file_paths", "storage_identifier", "topic name"])
def test_an_alias_bomb_in_metadata_yaml_is_refused(bags: Bags, tmp_path: Path, where: str) -> None:
    """issue 28 #1: killed at the time limit with 1-1.5 GB: the message was built from 9**9 strings."""
    bag = _bag(bags, tmp_path)
    _bomb(bag, where)
    line = _localize_bounded(bag, bags, tmp_path, str(bag / "metadata.yaml"), "alias")
    assert len(line) < 400


@pytest.mark.slow
def test_an_alias_bomb_is_refused_by_grid_from(bags: Bags, tmp_path: Path) -> None:
    bag = _bag(bags, tmp_path)
    _bomb(bag, "relative_file_paths")
    _grid_from_bounded(bag, bags, tmp_path, str(bag / "metadata.yaml"), "alias")


@pytest.mark.slow
@pytest.mark.parametrize("command", ["localize", "grid-from"])
def test_a_metadata_yaml_that_is_a_fifo_is_refused(bags: Bags, tmp_path: Path, command: str) -> None:
    """issue 28 #3: the open blocked for ever, waiting for a writer."""
    bag = _bag(bags, tmp_path)
    (bag / "metadata.yaml").unlink()
    os.mkfifo(bag / "metadata.yaml")
    run = _localize_bounded if command == "localize" else _grid_from_bounded
    run(bag, bags, tmp_path, str(bag / "metadata.yaml"), "not a regular file")


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["dev-zero", "sparse-3GB"])
def test_a_huge_metadata_yaml_is_refused_unread(bags: Bags, tmp_path: Path, kind: str) -> None:
    """issue 28 #4: /dev/zero grew to 11.4 GB; a 3 GB sparse file was read whole (6.3 GB)."""
    bag = _bag(bags, tmp_path)
    meta = bag / "metadata.yaml"
    meta.unlink()
    if kind == "dev-zero":
        meta.symlink_to("/dev/zero")
        needle = "not a regular file"
    else:
        with meta.open("wb") as fh:
            fh.truncate(3 << 30)
        needle = "at most"
    _localize_bounded(bag, bags, tmp_path, str(meta), needle)


@pytest.mark.slow
def test_an_empty_metadata_yaml_is_one_line(bags: Bags, tmp_path: Path) -> None:
    """issue 28, minor: TypeError: 'NoneType' object is not subscriptable."""
    bag = _bag(bags, tmp_path)
    (bag / "metadata.yaml").write_text("")
    _refused(bag, bags, tmp_path, "metadata.yaml", "is empty")


@pytest.mark.slow
@pytest.mark.parametrize("version", [99, 0, "8", None])
def test_an_unknown_metadata_version_is_refused(bags: Bags, tmp_path: Path, version: object) -> None:
    """issue 28, minor: version 99 was read as if it were 8 (99; and, of my own: 0, "8", no version)."""
    bag = _bag(bags, tmp_path)

    def edit(info: dict[str, Any]) -> None:
        if version is None:
            del info["version"]
        else:
            info["version"] = version

    edit_metadata(bag, edit)
    line = _refused(bag, bags, tmp_path, "metadata.yaml", "version")
    assert "1 to 9" in line


@pytest.mark.slow
def test_a_deeply_nested_metadata_yaml_is_one_line(bags: Bags, tmp_path: Path) -> None:
    """Of my own: 100,000 nested lists ended in a RecursionError traceback."""
    bag = _bag(bags, tmp_path)
    (bag / "metadata.yaml").write_text("[" * 100_000)
    _refused(bag, bags, tmp_path, "metadata.yaml", "not valid YAML")


@pytest.mark.slow
def test_a_topic_name_that_is_not_text_is_refused(bags: Bags, tmp_path: Path) -> None:
    """Of my own: a mapping as a topic's name was turned into text and compared."""
    bag = _bag(bags, tmp_path)
    edit_metadata(bag, lambda i: i["topics_with_message_count"][0]["topic_metadata"].update(name={"a": 1}))
    _refused(bag, bags, tmp_path, "metadata.yaml", "name", "a mapping")


@pytest.mark.slow
def test_thousands_of_unknown_topics_give_a_short_line(bags: Bags, tmp_path: Path) -> None:
    """Of my own: 5,000 topics that the .mcap lacks were all listed in the one line (100 KB)."""
    bag = _bag(bags, tmp_path)

    def edit(info: dict[str, Any]) -> None:
        extra = [
            {"topic_metadata": {"name": f"/extra/topic/number/{k:05d}", "type": "x"}, "message_count": 0}
            for k in range(5000)
        ]
        info["topics_with_message_count"] += extra

    edit_metadata(bag, edit)
    line = _refused(bag, bags, tmp_path, "metadata.yaml", "/extra/topic/number/00000", "4,995 more")
    assert len(line) < 600


# -- the files the metadata names ------------------------------------------------------------------


@pytest.mark.slow
def test_a_huge_file_name_is_shown_short(bags: Bags, tmp_path: Path) -> None:
    """Of my own: a 100,000-character name in relative_file_paths was printed whole."""
    bag = _bag(bags, tmp_path)
    edit_metadata(bag, lambda i: i.update(relative_file_paths=["x" * 100_000 + ".mcap"]))
    line = _refused(bag, bags, tmp_path, "metadata.yaml", "not in the folder")
    assert len(line) < 600


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["folder", "fifo"])
def test_a_member_that_is_not_a_file_is_named_for_what_it_is(bags: Bags, tmp_path: Path, kind: str) -> None:
    """Of my own: a folder or a FIFO where the .mcap should be was "not in the folder"."""
    bag = _bag(bags, tmp_path)
    mcap = bag / "bag_0.mcap"
    mcap.unlink()
    if kind == "folder":
        mcap.mkdir()
        needle = "is a folder"
    else:
        os.mkfifo(mcap)
        needle = "not a regular file"
    _refused(bag, bags, tmp_path, "bag_0.mcap", needle)


def _linked_member(bags: Bags, tmp_path: Path, member: str) -> tuple[Path, Path]:
    """A bag whose ``member`` (its .mcap or metadata.yaml) is a symlink to a file F outside it."""
    bag = _bag(bags, tmp_path)
    name = "bag_0.mcap" if member == "mcap" else "metadata.yaml"
    target = tmp_path / f"F-{name}"
    (bag / name).rename(target)
    (bag / name).symlink_to(target)
    return bag, target


@pytest.mark.slow
@pytest.mark.parametrize("member", ["mcap", "metadata"])
def test_localize_never_replaces_a_bag_member_through_a_link(bags: Bags, tmp_path: Path, member: str) -> None:
    """issue 28 #2 (the .mcap); of my own, the same through a linked metadata.yaml: ``-o F --force``
    replaced F with the results."""
    bag, target = _linked_member(bags, tmp_path, member)
    before = snapshot(target)
    r = _localize(bag, bags, target, "--force")
    sole_error_line(r, str(target), "is the database MCAP", "never replaced")
    assert snapshot(target) == before


@pytest.mark.slow
def test_convert_never_replaces_the_grid_from_bag_member_through_a_link(bags: Bags, tmp_path: Path) -> None:
    """issue 28 #2: ``convert --grid-from BAG -o F --force`` replaced F with the new MCAP."""
    bag, target = _linked_member(bags, tmp_path, "mcap")
    before = snapshot(target)
    r = cli(
        "convert", bags.root, "-s", bags.dates[1], "--grid-from", bag, "-o", target, "--force",
        "--no-descriptors", "--workers", 1,
    )  # fmt: skip
    sole_error_line(r, str(target), "--grid-from session", "never replaced")
    assert snapshot(target) == before


@pytest.mark.slow
def test_a_bag_output_never_replaces_a_folder_holding_an_input(bags: Bags, tmp_path: Path) -> None:
    """Of my own: ``convert --profile ros2 -o BAG --force --grid-from BAG/BAG_0.mcap`` replaced the
    bag that held its own --grid-from session."""
    bag = _bag(bags, tmp_path)
    before = snapshot(bag)
    r = cli(
        "convert", bags.root, "-s", bags.dates[1], "--profile", "ros2", "--grid-from", bag / "bag_0.mcap",
        "-o", bag, "--force", "--no-descriptors", "--workers", 1,
    )  # fmt: skip
    sole_error_line(r, str(bag), "holds the --grid-from session")
    assert snapshot(bag) == before


# -- message definitions inside the bag (defects 5 and 6) ------------------------------------------


def _set(field: str, value: object, old: str = "class_id") -> Callable[[dict[str, Any]], None]:
    def edit(m: dict[str, Any]) -> None:
        m.pop(old, None)
        m[field] = value

    return edit


#: case -> (topic, definition, edit of each message, the field the line must name)
DEFINITIONS: dict[str, tuple[str, str, Callable[[dict[str, Any]], None], str]] = {
    # issue 28 #5
    "string-class-id": (
        "/place_class",
        PLACE_CLASS.replace("int32 class_id", "string class_id"),
        _set("class_id", "3"),
        "class_id",
    ),
    "renamed-class-id": (
        "/place_class",
        PLACE_CLASS.replace("int32 class_id", "int32 klass"),
        _set("klass", 3),
        "klass",
    ),
    "pose-without-pose": (
        "/pose",
        POSE.replace("std_msgs/Header header\nPose pose\n", "std_msgs/Header header\n", 1),
        _set("x", None, "pose"),
        "pose",
    ),
    "int64-class-2**40": (
        "/place_class",
        PLACE_CLASS.replace("int32 class_id", "int64 class_id"),
        _set("class_id", 2**40),
        "int64 class_id",
    ),
    # issue 28, minor
    "float-class-3.7": (
        "/place_class",
        PLACE_CLASS.replace("int32 class_id", "float64 class_id"),
        _set("class_id", 3.7),
        "float64 class_id",
    ),
    "uint64-class-2**64-1": (
        "/place_class",
        PLACE_CLASS.replace("int32 class_id", "uint64 class_id"),
        _set("class_id", 2**64 - 1),
        "uint64 class_id",
    ),
    # of my own
    "extra-field": (
        "/place_class",
        PLACE_CLASS.replace("string source\n", "string source\nstring note\n"),
        _set("note", "x", "none"),
        "note",
    ),
    "float64-scores": (
        "/descriptors",
        DESCRIPTOR.replace("float32[] attribute_scores", "float64[] attribute_scores"),
        lambda m: None,
        "attribute_scores",
    ),
    "redefined-header": (
        "/pose",
        POSE.replace(
            "MSG: std_msgs/Header\nbuiltin_interfaces/Time stamp", "MSG: std_msgs/Header\nfloat64 stamp"
        ),
        _set("header", {"stamp": 1.5, "frame_id": "map"}, "header"),
        "header.stamp",
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(DEFINITIONS))
def test_a_changed_message_definition_is_refused(bags: Bags, tmp_path: Path, case: str) -> None:
    """issue 28 #5: the type's name kept, its fields changed: a traceback (ValueError, AttributeError,
    OverflowError), or a run on values the tool never wrote."""
    topic, definition, edit, field = DEFINITIONS[case]
    bag = _bag(bags, tmp_path)
    rewrite_topic(bag, topic, definition, edit)
    line = _refused(bag, bags, tmp_path, "bag_0.mcap", topic, field, "definition")
    assert "-1" not in line.split("definition", 1)[1]


@pytest.mark.slow
def test_an_image_definition_with_text_data_is_refused(bags: Bags, tmp_path: Path) -> None:
    """Of my own: a CompressedImage whose data is a string ended in a TypeError when read."""
    bag = _bag(bags, tmp_path)
    rewrite_topic(
        bag,
        "/camera/image/compressed",
        IMAGE.replace("uint8[] data", "string data"),
        _set("data", "jpeg", "data"),
    )
    with pytest.raises(McapFormatError, match="data") as ei, SessionReader(bag) as r:
        list(r.images())
    assert "/camera/image/compressed" in str(ei.value)


AMPLIFIED = {
    # issue 28 #6: a fixed array of 4294967295 one-byte elements, the message bytes unchanged
    "fixed-array": (
        PLACE_CLASS.replace("string source\n", "string source\nrelattr_viz_msgs/Inner[4294967295] pad\n")
        + f"{SEP}\nMSG: relattr_viz_msgs/Inner\nuint8[1] z\n",
        keep,
    ),
    # of my own: a sequence of them, its count (2**32 - 1) appended to the message's bytes
    "sequence": (
        PLACE_CLASS.replace("string source\n", "string source\nrelattr_viz_msgs/Inner[] pad\n")
        + f"{SEP}\nMSG: relattr_viz_msgs/Inner\nuint8[1] z\n",
        append_sequence_count(2**32 - 1),
    ),
}


@pytest.mark.slow
@pytest.mark.parametrize("case", sorted(AMPLIFIED))
def test_a_definition_that_amplifies_the_message_is_refused(bags: Bags, tmp_path: Path, case: str) -> None:
    """issue 28 #6: 800 MB and growing, the decoder looping over 2**32 elements past the bytes' end."""
    definition, raw = AMPLIFIED[case]
    bag = _bag(bags, tmp_path)
    rewrite_topic(bag, "/place_class", definition, raw=raw)
    _localize_bounded(bag, bags, tmp_path, str(bag / "bag_0.mcap"), "/place_class", "pad")


# -- values --------------------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("profile", ["ros2", "foxglove"])
def test_a_pose_beyond_the_positions_bound_is_refused(bags: Bags, tmp_path: Path, profile: str) -> None:
    """issue 28, minor: x of 1e300 "succeeded" with 0 of 68 queries scored."""
    if profile == "ros2":
        bag = _bag(bags, tmp_path)
        rewrite_topic(bag, "/pose", None, lambda m: m["pose"]["position"].update(x=1e300), only_first=True)
        _refused(bag, bags, tmp_path, "bag_0.mcap", "pose", "1e+300", "1000 km")
        return

    def far(m: Any) -> None:
        m.pose.position.x = 1e300

    bad = rewrite_mcap(bags.mcap, tmp_path / "bad.mcap", "/pose", edit=far, only_first=True)
    out = tmp_path / "results.json"
    sole_error_line(
        cli("localize", bad, bags.queries, "--trials", 1, "--out", out), str(bad), "1e+300", "1000 km"
    )
    assert not out.exists()


@pytest.mark.slow
@pytest.mark.parametrize("camera", [1e400, 3.7, "5", 9, True])
def test_a_metadata_record_camera_that_is_not_one_of_six_is_refused(
    bags: Bags, tmp_path: Path, camera: object
) -> None:
    """Of my own: the metadata record's camera went through int(): 1e400 (inf) an OverflowError
    traceback, 3.7 read as 3, "5" as 5, 9 and true accepted."""
    bad = rewrite_mcap(bags.mcap, tmp_path / "bad.mcap", metadata=lambda md: md.update(camera=camera))
    out = tmp_path / "results.json"
    sole_error_line(cli("localize", bad, bags.queries, "--trials", 1, "--out", out), str(bad), "camera")
    assert not out.exists()


#: definition, message bytes (after the 4-byte header): each asks for more than the bytes hold
BOUNDED = {
    "fixed-array": ("pkg/Inner[4294967295] pad\n" + f"{SEP}\nMSG: pkg/Inner\nuint8[1] z\n", b""),
    "sequence": ("pkg/Inner[] pad\n" + f"{SEP}\nMSG: pkg/Inner\nuint8[1] z\n", b"\xff\xff\xff\xff"),
    "string": ("string s\n", b"\xff\xff\xff\x7f" + b"abc"),
    "float64-sequence": ("float64[] d\n", b"\x00\x00\x00\x40"),
}


@pytest.mark.parametrize("case", sorted(BOUNDED))
def test_the_decoder_bounds_every_array_by_the_bytes_left(case: str) -> None:
    """issue 28 #6, the decoder's own bound (the definition check comes first in the reader): an
    array is refused before it is allocated when its elements cannot fit in the bytes left."""
    from relattr_viz.mcapio.ros2.cdr_reader import CdrError, message_reader
    from relattr_viz.mcapio.ros2.definitions import parse_definitions

    definition, body = BOUNDED[case]
    read = message_reader(parse_definitions("pkg/msg/Top", definition), "pkg/msg/Top")
    with pytest.raises(CdrError, match="left"):
        read(b"\x00\x01\x00\x00" + body)
