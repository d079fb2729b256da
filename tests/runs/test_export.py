"""``relattr-viz export``: a session in hloc's global-features HDF5, .npz and .npy + names, read
back as hloc reads them; and the round trip: exported, imported as ``ext-backbone``, it scores
exactly ``nn-feature`` in both protocols (issue 30)."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.runs.descriptor_files import ExternalSpec, read_descriptor_file
from relattr_viz.runs.export import export_session
from relattr_viz.runs.localize import localize
from relattr_viz.runs.sessions import LoadedSession, load_session
from relattr_viz.stages.export import ExportRequest, run_export
from tests.conftest import ConvertedSample
from tests.helpers.hloc import get_descriptors, list_h5_names


@pytest.fixture(scope="module")
def pair(converted_sample: ConvertedSample) -> tuple[LoadedSession, LoadedSession]:
    return load_session(converted_sample.database), load_session(converted_sample.queries)


def _names(s: LoadedSession) -> list[str]:
    return [s.name(r) for r in range(len(s.descriptors))]


def test_the_hdf5_reads_as_hloc_reads_it(pair: tuple[LoadedSession, LoadedSession], tmp_path: Path) -> None:
    pytest.importorskip("h5py", reason="hloc's HDF5 layout needs h5py (the hloc extra)")
    db, _q = pair
    out = tmp_path / "global-feats.h5"
    assert export_session(db, out) == [out]
    names = _names(db)
    assert sorted(list_h5_names(out)) == sorted(names)  # one group per image name
    got = get_descriptors(names, out)
    assert db.descriptors.features is not None
    assert np.array_equal(got, np.asarray(db.descriptors.features, dtype=np.float32))
    scores = get_descriptors(names, out, key="attribute_scores")
    assert np.array_equal(scores, np.asarray(db.descriptors.scores, dtype=np.float32))
    position = get_descriptors(names[:3], out, key="position")
    assert np.allclose(position[:, 0], db.descriptors.x[:3]) and np.allclose(position[:, 2], db.z_down[:3])
    classes = get_descriptors(names, out, key="place_class")
    assert np.array_equal(classes.astype(np.int32), db.descriptors.classes)


def test_npz_and_npy_hold_the_chosen_descriptor_and_the_frames(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path
) -> None:
    db, _q = pair
    npz = tmp_path / "s.npz"
    export_session(db, npz, "scores")
    with np.load(npz, allow_pickle=False) as data:
        assert np.array_equal(data["descriptors"], np.asarray(db.descriptors.scores))
        assert data["names"].tolist() == _names(db)
        assert data["position"].shape == (len(db.descriptors), 3)
        assert data["place_ids_offsets"].shape == (len(db.descriptors) + 1,)
    npy = tmp_path / "s.npy"
    written = export_session(db, npy)
    assert [p.name for p in written] == ["s.npy", "s.names.txt", "s.frames.csv"]
    back = read_descriptor_file(npy)
    assert back.names == tuple(_names(db)) and back.vectors.dtype == np.float16
    with (tmp_path / "s.frames.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert rows[0]["name"] == _names(db)[0] and int(rows[0]["utime"]) == int(db.descriptors.utime[0])


def test_export_never_replaces_its_input_or_an_output_without_force(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    link = tmp_path / "same.npz"
    link.symlink_to(converted_sample.database)
    with pytest.raises(OutputError):  # the input itself, under another name
        run_export(ExportRequest(converted_sample.database, link))
    out = tmp_path / "s.npz"
    out.write_bytes(b"old")
    with pytest.raises(OutputError):
        run_export(ExportRequest(converted_sample.database, out))
    assert out.read_bytes() == b"old"
    with pytest.raises(ConfigError, match=r"\.h5 or \.hdf5"):
        run_export(ExportRequest(converted_sample.database, tmp_path / "s.txt"))


@pytest.mark.parametrize("suffix", [".h5", ".npz", ".npy"])
def test_the_round_trip_scores_exactly_nn_feature_in_both_protocols(
    pair: tuple[LoadedSession, LoadedSession], tmp_path: Path, suffix: str
) -> None:
    if suffix == ".h5":
        pytest.importorskip("h5py", reason="hloc's HDF5 layout needs h5py (the hloc extra)")
    db, q = pair
    files = (tmp_path / f"db{suffix}", tmp_path / f"q{suffix}")
    export_session(db, files[0])
    export_session(q, files[1])
    config = ProtocolConfig(trials=6, classes=4, prototypes=4, methods=("nn-feature", "brs", "chance"))
    run = localize(
        db, q, config, whole_database=WholeDatabaseConfig(draws=2), external=[ExternalSpec("backbone", files)]
    )
    assert "ext-backbone" in run.results.config.methods
    for trial in run.results.trials:  # trial by trial, exactly
        assert trial.metrics["ext-backbone"] == trial.metrics["nn-feature"]
    s = run.results.summary
    assert s["ext-backbone"]["bytes_per_descriptor"] == s["nn-feature"]["bytes_per_descriptor"]
    whole = run.whole_database
    assert whole is not None
    assert whole.once["ext-backbone"] == whole.once["nn-feature"]
    assert np.array_equal(whole.query_recall_at_1["ext-backbone"], whole.query_recall_at_1["nn-feature"])
    # its codes are the backbone's -map codes, fit on the same vectors
    assert s["ext-backbone-pq-brs-map"]["map_mean"] > s["chance"]["map_mean"]
    assert run.to_dict()["inputs"]["external"][0]["dim"] == np.asarray(db.descriptors.features).shape[1]
