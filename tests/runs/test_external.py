"""Imported descriptors brought to two converted sessions: matched by frame file name, and every
bad input refused in one line naming the file (issue 30)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.runs.descriptor_files import ExternalSpec
from relattr_viz.runs.external import attach_external, match_rows
from relattr_viz.runs.sessions import LoadedSession, load_session
from tests.conftest import ConvertedSample


def _names(s: LoadedSession) -> list[str]:
    return [s.name(r) for r in range(len(s.descriptors))]


def _save(path: Path, names: list[str], vectors: np.ndarray) -> Path:
    np.savez(path, descriptors=vectors, names=np.array(names))
    return path


@pytest.fixture(scope="module")
def pair(converted_sample: ConvertedSample) -> tuple[LoadedSession, LoadedSession]:
    return load_session(converted_sample.database), load_session(converted_sample.queries)


def test_frames_match_by_name_or_by_a_unique_trailing_path() -> None:
    entries = ["db/x.jpg", "q/y.jpg", "z.jpg", "a/w.jpg", "b/w.jpg"]
    rows = match_rows(["z.jpg", "x.jpg", "q/y.jpg", "w.jpg", "none.jpg"], entries)
    assert rows.tolist() == [2, 0, 1, -1, -1]  # w.jpg is ambiguous: two entries end in it


def test_one_file_for_both_sessions_in_any_order(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, q = pair
    names = _names(db) + _names(q)
    vectors = np.random.default_rng(0).standard_normal((len(names), 8)).astype(np.float32)
    order = np.random.default_rng(1).permutation(len(names))
    path = _save(tmp_path / "all.npz", [names[i] for i in order], vectors[order])
    db2, q2 = attach_external(db, q, [ExternalSpec("mine", (path,))])
    assert db2.descriptors.external is not None and q2.descriptors.external is not None
    assert np.array_equal(db2.descriptors.external["mine"], vectors[: len(db.descriptors)])
    assert np.array_equal(q2.descriptors.external["mine"], vectors[len(db.descriptors) :])
    assert db.descriptors.external is None  # the sessions given are not changed


def test_a_missing_frame_is_refused_naming_it(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, q = pair
    names = _names(db)
    path = _save(tmp_path / "db.npz", names[1:], np.zeros((len(names) - 1, 4), np.float32))
    qpath = _save(tmp_path / "q.npz", _names(q), np.zeros((len(q.descriptors), 4), np.float32))
    with pytest.raises(
        DatasetError, match=f"lacks 1 of the {len(names)} frames.*first missing: '{names[0]}'"
    ) as err:
        attach_external(db, q, [ExternalSpec("mine", (path, qpath))])
    assert str(err.value).startswith(str(path))


def test_a_file_of_another_session_is_refused(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, q = pair
    qpath = _save(tmp_path / "q.npz", _names(q), np.zeros((len(q.descriptors), 4), np.float32))
    with pytest.raises(
        DatasetError, match=r"names none of the .* frames of the database session.*another session"
    ):
        attach_external(db, q, [ExternalSpec("mine", (qpath, qpath))])


def test_dimensions_that_differ_between_the_two_files_are_refused(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, q = pair
    dpath = _save(tmp_path / "db.npz", _names(db), np.zeros((len(db.descriptors), 4), np.float32))
    qpath = _save(tmp_path / "q.npz", _names(q), np.zeros((len(q.descriptors), 5), np.float32))
    with pytest.raises(DatasetError, match=r"has 5-D descriptors, the database's file .* 4-D") as err:
        attach_external(db, q, [ExternalSpec("mine", (dpath, qpath))])
    assert str(err.value).startswith(str(qpath))


def test_one_file_for_sessions_that_share_names_is_refused(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, _q = pair
    path = _save(tmp_path / "db.npz", _names(db), np.zeros((len(db.descriptors), 4), np.float32))
    with pytest.raises(DatasetError, match=r"share .* frame name.*NAME=DB_FILE,QUERY_FILE"):
        attach_external(db, db, [ExternalSpec("mine", (path,))])


def test_a_name_given_twice_is_refused(pair: tuple[LoadedSession, LoadedSession], tmp_path: Path) -> None:
    db, q = pair
    spec = ExternalSpec("mine", (tmp_path / "x.npz",))
    with pytest.raises(ConfigError, match="twice"):
        attach_external(db, q, [spec, spec])
