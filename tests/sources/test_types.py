"""The readers' own options (relattr_viz/sources/types.py): ``ReadOptions`` is what a reader is
opened with, checked by the same rules (and messages) as the convert options that carry it."""

from __future__ import annotations

import dataclasses
import math
from collections import Counter
from collections.abc import Callable
from pathlib import Path

import pytest

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.errors import ConfigError
from relattr_viz.limits import MAX_GAP_S
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.types import SKIP_GAP, SKIP_OUTSIDE, UNUSED_BY_IMAGE_FOLDERS, ReadOptions
from relattr_viz.sources.vpr.layouts.session import PlaceImage, PlaceLayoutSource
from tests.conftest import FakeSession

READER_FIELDS = {f.name for f in dataclasses.fields(ReadOptions)}


def test_convert_options_hand_the_reader_its_fields_under_their_names() -> None:
    """The reader's fields keep their names (and defaults) in ConvertOptions: the metadata stores them."""
    assert {f.name for f in dataclasses.fields(ConvertOptions)} >= READER_FIELDS
    assert ConvertOptions().read_options() == ReadOptions()
    given = ConvertOptions(camera=2, undistort_map=Path("u2d.txt"), max_gap_s=0.25, every=3)
    assert given.read_options() == ReadOptions(camera=2, undistort_map=Path("u2d.txt"), max_gap_s=0.25)
    assert UNUSED_BY_IMAGE_FOLDERS == READER_FIELDS  # every reader option is NCLT's today


@pytest.mark.parametrize(
    ("field", "value"),
    [
        ("camera", 6),
        ("camera", -1),
        ("max_gap_s", 0.0),
        ("max_gap_s", math.nan),
        ("max_gap_s", MAX_GAP_S * 2),
    ],
)
def test_a_bad_reader_option_is_refused_alike_by_both(field: str, value: float) -> None:
    with pytest.raises(ConfigError) as read_err:
        ReadOptions(**{field: value}).validate()
    with pytest.raises(ConfigError) as convert_err:
        ConvertOptions(**{field: value}).validate()
    assert read_err.value.option == convert_err.value.option == field
    assert str(read_err.value) == str(convert_err.value)
    assert str(value) in str(read_err.value)


def test_good_reader_options_pass() -> None:
    ReadOptions(camera=0, max_gap_s=MAX_GAP_S).validate()
    ReadOptions(camera=5, max_gap_s=1e-3, undistort_map=Path("any")).validate()


def test_the_nclt_reader_reads_by_its_options(make_session: Callable[..., FakeSession]) -> None:
    """camera picks the frames, max_gap_s decides which are posed, and the explanation of an
    empty output names the option as its flag (``--max-gap-s``)."""
    sess = make_session(n_frames=4)  # one frame before the ground truth, one in a 3 s gap
    source = locate_session(sess.root, sess.date)

    def skips(options: ReadOptions) -> Counter[str | None]:
        return Counter(f.skip for f in source.open(options).frames)

    assert skips(ReadOptions()) == Counter({None: 4, SKIP_OUTSIDE: 1, SKIP_GAP: 1})
    assert skips(ReadOptions(max_gap_s=4.0)) == Counter({None: 5, SKIP_OUTSIDE: 1})
    assert source.open(ReadOptions(camera=1)).camera == 1
    opened = source.open(ReadOptions(max_gap_s=0.5))
    why = opened.why_empty
    assert why is not None
    assert "gap longer than --max-gap-s 0.5 s gets no pose" in why(6, {SKIP_GAP: 6})


def test_an_image_folder_refuses_an_undistortion_map(tmp_path: Path) -> None:
    layout = PlaceLayoutSource(
        folder=tmp_path,
        root=tmp_path,
        session="s",
        layout="place-folders",
        files=(
            PlaceImage(tmp_path / "a" / "1.jpg", 0, "a/1.jpg"),
            PlaceImage(tmp_path / "b" / "1.jpg", 1, "b/1.jpg"),
        ),
        places=("a", "b"),
    )
    with pytest.raises(ConfigError) as err:
        layout.open(ReadOptions(undistort_map=tmp_path / "u2d.txt"))
    assert err.value.option == "undistort_map"
    opened = layout.open(ReadOptions())
    assert opened.unused_options == UNUSED_BY_IMAGE_FOLDERS
    assert [f.xyz is not None for f in opened.frames] == [True, True]
