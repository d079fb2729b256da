"""``localize --pairs-out``: hloc's retrieval pairs, read back as hloc's ``parse_retrieval`` reads
them, and the CLI's refusals of bad imports with nothing written (issue 30)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from relattr_viz.runs.export import export_session
from relattr_viz.runs.sessions import load_session
from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, sole_error_line
from tests.helpers.hloc import get_descriptors, list_h5_names, parse_retrieval

FAST = ("--trials", "3", "--classes", "4", "--prototypes", "4", "--draws", "1")


def test_pairs_are_hlocs_retrieval_of_the_exported_features(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    pytest.importorskip("h5py", reason="hloc's HDF5 layout needs h5py (the hloc extra)")
    db, q = load_session(converted_sample.database), load_session(converted_sample.queries)
    files = [tmp_path / "db.h5", tmp_path / "q.h5"]
    export_session(db, files[0])
    export_session(q, files[1])
    pairs = tmp_path / "pairs-netvlad.txt"
    k = 5
    result = cli(
        "localize", converted_sample.database, converted_sample.queries, *FAST,
        "--methods", "brs,nn-feature", "--ext", f"backbone={files[0]},{files[1]}",
        "--pairs-out", pairs, "--pairs-method", "ext-backbone", "--pairs-k", k,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    retrieval = parse_retrieval(pairs)
    q_names, db_names = list_h5_names(files[1]), list_h5_names(files[0])
    assert sorted(retrieval) == sorted(q_names)  # every query, once
    assert all(len(v) == k and set(v) <= set(db_names) for v in retrieval.values())
    # the same top K as an exact L2 retrieval on the descriptors hloc reads from the files
    qd, dd = get_descriptors(q_names, files[1]), get_descriptors(db_names, files[0])
    d2 = (qd * qd).sum(1)[:, None] - 2 * qd @ dd.T + (dd * dd).sum(1)[None, :]
    for i, name in enumerate(q_names):
        want = [db_names[j] for j in np.argsort(d2[i], kind="stable")[:k]]
        assert retrieval[name][0] == want[0] and set(retrieval[name]) == set(want)
    brs = tmp_path / "pairs-brs.txt"
    result = cli(
        "localize", converted_sample.database, converted_sample.queries, *FAST, "--methods", "brs",
        "--pairs-out", brs, "--pairs-k", 3,
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert len(brs.read_text().splitlines()) == 3 * len(q_names)  # BRS as hloc's retrieval stage


def test_a_bad_import_is_one_line_and_nothing_is_written(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    db = load_session(converted_sample.database)
    out, pairs = tmp_path / "res.json", tmp_path / "pairs.txt"
    other = tmp_path / "other.npz"  # the database's descriptors offered for the queries
    export_session(db, other)
    result = cli(
        "localize", converted_sample.database, converted_sample.queries, *FAST, "--methods", "brs",
        "--ext", f"mine={other},{other}", "-o", out, "--pairs-out", pairs,
    )  # fmt: skip
    sole_error_line(result, str(other), "names none of the", "query session")
    assert not out.exists() and not pairs.exists()
    result = cli(
        "localize", converted_sample.database, converted_sample.queries, *FAST, "--methods", "brs",
        "--pairs-out", pairs, "--pairs-method", "nn-feature", "-o", out,
    )  # fmt: skip
    sole_error_line(result, "--pairs-method", "not a method of this run")
    assert not out.exists() and not pairs.exists()


def test_the_frontier_draws_an_imported_descriptor_as_its_own_series(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    db, q = load_session(converted_sample.database), load_session(converted_sample.queries)
    scores = [tmp_path / "db.npz", tmp_path / "q.npz"]
    export_session(db, scores[0], "scores")  # 6-D: no code of 1 byte (8 components) fits it
    export_session(q, scores[1], "scores")
    feats = (
        [tmp_path / "db.h5", tmp_path / "q.h5"] if _has_h5py() else [tmp_path / "db.npy", tmp_path / "q.npy"]
    )
    export_session(db, feats[0])
    export_session(q, feats[1])
    from relattr_viz.localization import ProtocolConfig
    from relattr_viz.localization.frontier_types import FrontierConfig
    from relattr_viz.runs.descriptor_files import ExternalSpec
    from relattr_viz.runs.frontier import frontier

    config = FrontierConfig(
        protocol=ProtocolConfig(trials=3, classes=4, prototypes=4),
        whole=None,
        prototype_range=(4,),
        code_bytes=(1,),
        osr=False,
    )
    specs = [ExternalSpec("attr", tuple(scores)), ExternalSpec("feat", tuple(feats))]
    run = frontier(db, q, config, external=specs)
    points = {p.method: p for p in run.results.points}
    assert points["ext-attr"].series == "ext-attr" and points["ext-attr"].nbytes == 6 * 4
    assert points["ext-attr"].class_map > run.results.chance_map
    assert not [m for m in points if m.startswith("ext-attr-")]  # left out, and said so:
    assert any(s.startswith("ext-attr-pq-1B-map: needs 8 components") for s in run.results.skipped)
    assert {p.series for p in run.results.points if p.method.startswith("ext-feat-")} == {
        "ext-feat pca-sign (map)",
        "ext-feat itq (map)",
        "ext-feat pq (map)",
    }
    # the imported features' 1-byte PQ code is the backbone's own, fit on the same vectors
    assert points["ext-feat-pq-1B-map"].class_map == points["pq-1B-map"].class_map
    assert points["ext-feat"].class_map == points["nn-feature"].class_map
    assert run.to_dict()["inputs"]["external"][1]["name"] == "feat"


def _has_h5py() -> bool:
    try:
        import h5py  # noqa: F401
    except ImportError:
        return False
    return True
