"""Descriptor channel round trip and localization end to end on the converted built-in sample."""

from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.attributes.model import default_model_path, load_model, shipped_models
from relattr_viz.conversion.describer import load_describer
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.descriptors import brs_distance, pointwise_strengths, rank_matrix, rrs_distance
from relattr_viz.errors import ConfigError, McapFormatError, ModelError
from relattr_viz.features.preprocess import preprocess
from relattr_viz.localization import PAPER_METHODS, ProtocolConfig
from relattr_viz.localization.results import METRIC_KEYS
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.runs.localize import localize, write_results
from relattr_viz.runs.sessions import load_session
from relattr_viz.sources.nclt.frames import FrameOptions, process_image
from relattr_viz.sources.nclt.session import locate_session
from tests.conftest import ConvertedSample
from tests.helpers.localization import SMALL


def test_descriptor_channel_round_trip(converted_sample: ConvertedSample) -> None:
    model = load_model()
    with SessionReader(converted_sample.database) as r:
        info = r.descriptor_info()
        assert info is not None
        assert info.model_sha256 == model.sha256 and info.feature_dim == model.feature_dim
        assert info.attribute_names == tuple(model.attribute_names)
        desc = r.descriptors()
        frames = r.frames()
        assert np.array_equal(desc.utime, frames.utime)
        picks = [0, len(desc.utime) // 2, len(desc.utime) - 1]
    # recompute from the source TIFFs through the same processing: the channel holds exactly
    # what the model says of each kept frame, in the frame's own row
    cam = converted_sample.root / "images" / converted_sample.dates[0] / "lb3" / "Cam5"
    inputs = []
    for i in picks:
        frame = process_image((cam / f"{int(desc.utime[i])}.tiff").read_bytes(), FrameOptions(scale=1.0))
        inputs.append(preprocess(frame.image, model.extractor.input_size, model.extractor.input_fit))
    again = model.describe(inputs)
    np.testing.assert_array_equal(again.features, desc.features[picks])
    np.testing.assert_allclose(again.scores, desc.scores[picks], rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(again.absolute, desc.absolute[picks], rtol=1e-5, atol=1e-6)
    assert desc.features.dtype == np.float16 and desc.features.shape[1] == model.feature_dim


def test_localize_end_to_end_results_file(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    # the paper's methods (the old default): every family, the -pointwise twins among them
    paper = replace(SMALL, methods=PAPER_METHODS)
    run = localize(converted_sample.database, converted_sample.queries, paper)
    res = run.results
    assert len(res.trials) == SMALL.trials
    for name, s in res.summary.items():
        assert set(s) == {
            "map_mean",
            "map_std",
            "chance_mean",
            "recall_at_1",
            "recall_at_5",
            "bytes_per_descriptor",
            *METRIC_KEYS,
        }
        assert 0.0 <= s["map_mean"] <= 1.0, name
    assert res.summary["brs"]["bytes_per_descriptor"] == 3
    assert res.summary["rrs"]["bytes_per_descriptor"] == (6 * (4 + 1) + 1) // 2  # M x (N+1) nibbles
    out = write_results(run, tmp_path / "r.json")
    data = json.loads(out.read_text())
    assert data["protocol"]["trials"] == SMALL.trials and len(data["trials"]) == SMALL.trials
    assert data["inputs"]["model"]["sha256"] == run.model.sha256
    # the default model has no context-aware ranker: the -pointwise twins share their twins' rows
    assert data["folded"] == {
        "brs-pointwise": "brs",
        "rrs-pointwise": "rrs",
        "rrs-strength-pointwise": "rrs-strength",
    }
    assert set(data["summary"]) == set(paper.methods) - set(data["folded"])
    # same seed, same trials and numbers
    again = localize(converted_sample.database, converted_sample.queries, paper)
    assert again.results.to_dict() == res.to_dict()


def test_context_ranker_breaks_the_pointwise_collapse(converted_sample: ConvertedSample) -> None:
    """On real frames: per-image scores give RRS = 2 x BRS exactly; the context ranker does not.

    The default model has no context ranker, so the shipped model that has one describes a few of
    the sample's frames (read back from the converted sessions)."""
    import cv2

    model = load_model(shipped_models()["efficientnet-lite0-layout"])
    assert model.has_context

    def described(path: Path, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        with SessionReader(path) as r:
            utimes = r.frames().utime[rows]
            jpegs = dict(r.images([int(u) for u in utimes]))
        gray = [cv2.imdecode(np.frombuffer(jpegs[int(u)], np.uint8), cv2.IMREAD_GRAYSCALE) for u in utimes]
        d = model.describe(gray)
        return d.scores, d.features

    n_db = len(load_session(converted_sample.database).descriptors)
    rng = np.random.default_rng(0)
    picked = rng.choice(n_db, size=8 + 30, replace=False)  # 8 prototypes, then 30 others
    db_scores, db_feats = described(converted_sample.database, np.sort(picked))
    order = np.argsort(np.argsort(picked))  # rows of picked within the sorted read
    protos, others = order[:8], order[8:]  # a prototype ties with its own column: kept apart
    q_scores, q_feats = described(converted_sample.queries, np.arange(20))

    def ranks(scores: np.ndarray) -> np.ndarray:
        return rank_matrix(pointwise_strengths(scores, db_scores[protos]))

    rq, rd = ranks(q_scores), ranks(db_scores[others])
    assert np.array_equal(rrs_distance(rq, rd), 2 * brs_distance(rq, rd))
    cq = rank_matrix(model.context_strengths(q_feats, db_feats[protos]))
    cd = rank_matrix(model.context_strengths(db_feats[others], db_feats[protos]))
    rrs, brs = rrs_distance(cq, cd), brs_distance(cq, cd)
    assert not np.array_equal(rrs, 2 * brs)
    assert np.mean(rrs != 2 * brs) > 0.2  # not a rare exception: the set model changes the ranking


def test_missing_descriptor_channel_says_how_to_make_it(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    out = tmp_path / "nodesc.mcap"
    convert_session(
        locate_session(converted_sample.root, converted_sample.dates[0]),
        out,
        ConvertOptions(scale=1.0, workers=1),
    )
    with pytest.raises(McapFormatError, match="has no /descriptors channel") as ei:
        load_session(out)
    assert "relattr-viz convert" in str(ei.value)


def test_descriptors_of_different_models_are_refused(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    others = [p for n, p in shipped_models().items() if p != default_model_path()]
    if not others:
        pytest.skip("only one shipped model")
    out = tmp_path / "other.mcap"
    convert_session(
        locate_session(converted_sample.root, converted_sample.dates[1]),
        out,
        ConvertOptions(scale=1.0, workers=1),
        model=load_describer(others[0]),
    )
    with pytest.raises(ModelError, match="different models"):
        localize(converted_sample.database, out, SMALL)
    with pytest.raises(ModelError, match="not the model that made the descriptors"):
        localize(converted_sample.database, converted_sample.queries, SMALL, model=others[0])


def test_too_few_cells_is_a_clear_error(converted_sample: ConvertedSample) -> None:
    with pytest.raises(ConfigError, match="cells"):
        localize(converted_sample.database, converted_sample.queries, ProtocolConfig(trials=1, classes=90))


def test_an_earlier_file_of_a_shipped_model_resolves_to_it_by_its_card() -> None:
    """MCAPs described before the code fits were added to the shipped models still localize: the
    card lists the earlier file's sha256, and only a listed one is accepted."""
    import json

    from relattr_viz.attributes.model import shipped_models
    from relattr_viz.errors import ModelError
    from relattr_viz.mcapio.channels import DescriptorChannelInfo
    from relattr_viz.runs.sessions import resolve_model

    path = shipped_models()["efficientnet-lite0-bands"]
    listed = json.loads(path.with_name("efficientnet-lite0-bands.card.json").read_text())
    old = listed["same_descriptors_as_sha256"][0]

    def channel(sha: str) -> DescriptorChannelInfo:
        return DescriptorChannelInfo(
            "efficientnet-lite0-bands", sha, "efficientnet-lite0-bands", 5952, (), ()
        )

    assert resolve_model(channel(old), None).path == path
    with pytest.raises(ModelError, match="not a shipped model"):
        resolve_model(channel("0" * 64), None)
