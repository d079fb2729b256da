"""Positives from the dataset's own ground truth: each layout's place ids in the MCAP (both
profiles) against a brute-force reading of the folders, whole-database chance R@1 against its
closed form (p / n per query) on the real webcams and on a VPR-Bench folder with several
references per query, and the refusal of pairs whose positives disagree."""

from __future__ import annotations

import io
import json
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
from rich.console import Console

from relattr_viz.cli.table import results_tables, table_notes
from relattr_viz.cli.wholedb_table import NOT_METRES
from relattr_viz.conversion.describer import ModelDescriber, load_describer
from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.errors import ConfigError
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.positive_kinds import LIST, PLACE, RADIUS
from relattr_viz.runs.localize import LocalizeRun, localize
from relattr_viz.sources.registry import open_source
from relattr_viz.sources.vpr.layouts import GROUND_TRUTH_NAME
from tests.helpers.paths import REPO, shared_path
from tests.helpers.ros2 import typestore
from tests.helpers.vpr import GIST, grid_places, place_image, write_folder

OPTS = ConvertOptions(workers=1)
CFG = ProtocolConfig(trials=2, classes=2, prototypes=2, seed=0, methods=("brs", "nn-feature", "chance"))


def _img(path: Path, k: int) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(cv2.imencode(path.suffix, place_image(k, 40, 48))[1].tobytes())


def _ids(path: Path) -> tuple[str, list[str], list[str], list[tuple[int, ...]]]:
    """positives, places, frame names and each frame's place ids as the file stores them."""
    with SessionReader(path) as r:
        frames, ids = r.frames(), r.place_ids()
        md = r.info.metadata
    assert ids is not None and np.array_equal(ids.utime, frames.utime)
    return md["positives"], md["places"], list(frames.names), list(ids.ids)


@pytest.mark.parametrize("profile", ["foxglove", "ros2"])
def test_place_folders_store_each_frame_s_place(tmp_path: Path, profile: str) -> None:
    root = tmp_path / "cams"
    for p in range(4):
        for i in range(2 + p % 2):
            _img(root / f"cam{p}" / "day" / f"{i}.jpg", p * 10 + i)
            _img(root / f"cam{p}" / "night" / f"{i}.jpg", p * 10 + i + 5)
    out = tmp_path / f"day-{profile}"
    convert_session(open_source(root, condition="day"), out, ConvertOptions(workers=1, profile=profile))
    kind, places, names, ids = _ids(out)
    assert kind == PLACE and places == [f"cam{p}" for p in range(4)]
    assert ids == [(places.index(n.split("/")[0]),) for n in names]  # brute force: the subfolder
    assert len(set(ids)) == 4
    if profile == "ros2":  # an independent reader decodes the same ids from the bag
        from rosbags.rosbag2 import Reader

        store = typestore()
        with Reader(out) as reader:
            conns = [c for c in reader.connections if c.topic == "/positives"]
            assert [c.msgtype for c in conns] == ["relattr_viz_msgs/msg/PlacePositives"]
            got = [store.deserialize_cdr(raw, c.msgtype).place_ids for c, _t, raw in reader.messages(conns)]
        assert [tuple(int(v) for v in g) for g in got] == ids


def test_same_name_layout_stores_the_name_as_the_place(tmp_path: Path) -> None:
    root = tmp_path / "gardens"
    for cond, off in (("day_left", 0), ("night_right", 50)):
        for k in range(5):
            _img(root / cond / f"Image{k:03d}.png", k + off)
    out = tmp_path / "night.mcap"
    convert_session(open_source(root / "night_right"), out, OPTS)
    kind, places, names, ids = _ids(out)
    assert kind == PLACE and ids == [(places.index(Path(n).stem),) for n in names]


def _bench(root: Path, gt: np.ndarray, refs: int = 6, queries: int = 4) -> None:
    for k in range(refs):
        _img(root / "ref" / f"{k:04d}.jpg", k)
    for k in range(queries):
        _img(root / "query" / f"{k:04d}.jpg", k + 100)
    root.mkdir(parents=True, exist_ok=True)
    np.save(root / GROUND_TRUTH_NAME, gt)


#: (query, reference) rows: several correct references per query, one query without any
GT = np.array([[0, 2], [0, 1], [0, 3], [1, 5], [2, 0], [2, 5], [0, 2]], dtype=np.int64)


@pytest.mark.parametrize("profile", ["foxglove", "ros2"])
def test_vpr_bench_keeps_every_correct_reference(tmp_path: Path, profile: str) -> None:
    root = tmp_path / "bench"
    _bench(root, GT)
    ref, q = tmp_path / f"ref-{profile}", tmp_path / f"q-{profile}"
    convert_session(open_source(root / "ref"), ref, ConvertOptions(workers=1, profile=profile))
    convert_session(open_source(root / "query"), q, ConvertOptions(workers=1, profile=profile, grid_from=ref))
    rkind, rplaces, rnames, rids = _ids(ref)
    qkind, qplaces, qnames, qids = _ids(q)
    assert rkind == qkind == LIST and rplaces == qplaces
    assert rids == [(rplaces.index(Path(n).stem),) for n in rnames]
    brute = {qi: sorted({int(r) for qq, r in GT if qq == qi}) for qi in range(4)}
    want = [tuple(sorted(rplaces.index(f"{r:04d}") for r in brute[int(Path(n).stem)])) for n in qnames]
    assert qids == want and qnames == ["0000.jpg", "0001.jpg", "0002.jpg"]  # query 3 has none
    assert qids[0] == (1, 2, 3)  # three references, not the lowest one only


@pytest.fixture(scope="module")
def describer() -> ModelDescriber:
    return load_describer(GIST)


def _r1(run_whole: object) -> float:
    return float(run_whole.once["chance"].recall_at[1])  # type: ignore[attr-defined]


def test_vpr_bench_chance_is_its_closed_form(tmp_path: Path, describer: ModelDescriber) -> None:
    root = tmp_path / "bench"
    _bench(root, GT, refs=6, queries=4)
    ref, q = tmp_path / "ref.mcap", tmp_path / "q.mcap"
    convert_session(open_source(root / "ref"), ref, OPTS, model=describer)
    convert_session(open_source(root / "query"), q, ConvertOptions(workers=1, grid_from=ref), model=describer)
    run = localize(ref, q, CFG, model=GIST, workers=1, whole_database=WholeDatabaseConfig(draws=2))
    whole = run.whole_database
    assert whole is not None and whole.positives == LIST and whole.n_kept == 3
    assert _r1(whole) == pytest.approx(np.mean([3 / 6, 1 / 6, 2 / 6]), abs=1e-12)
    assert np.isnan(whole.once["chance"].error_median_m) and np.isnan(whole.once["nn-feature"].error_p90_m)
    out = run.to_dict()["whole_database"]["protocol"]
    assert out["positives"] == LIST and out["positive_radius_m"] is None
    # a database of another ref/ folder (its places differ) is refused in one line, naming both
    other = tmp_path / "other"
    _bench(other, GT, refs=5)
    short = tmp_path / "short.mcap"
    convert_session(open_source(other / "ref"), short, OPTS, model=describer)
    with pytest.raises(ConfigError, match=r"short\.mcap and .*q\.mcap come from different datasets"):
        localize(short, q, CFG, model=GIST, workers=1)
    # so is one that lacks a reference a query's list names (an unreadable image, not written)
    broken = tmp_path / "broken"
    _bench(broken, GT)
    (broken / "ref" / "0005.jpg").write_bytes(b"not a jpeg")
    lacking = tmp_path / "lacking.mcap"
    convert_session(open_source(broken / "ref"), lacking, OPTS, model=describer)
    with pytest.raises(
        ConfigError, match=r"lacking\.mcap and .*q\.mcap name 1 reference.*lacks \(first: 0005\)"
    ):
        localize(lacking, q, CFG, model=GIST, workers=1)


def test_the_real_webcams_chance_is_positives_over_database(
    tmp_path: Path, describer: ModelDescriber
) -> None:
    root = shared_path("data", "webcams-daynight")
    day, night = tmp_path / "day.mcap", tmp_path / "night.mcap"
    convert_session(open_source(root, condition="day"), day, OPTS, model=describer)
    convert_session(
        open_source(root, condition="night"), night, ConvertOptions(workers=1, grid_from=day), model=describer
    )
    run = localize(day, night, CFG, model=GIST, workers=1, whole_database=WholeDatabaseConfig(draws=2))
    whole = run.whole_database
    assert whole is not None and whole.positives == PLACE
    dnames, nnames = run.database.descriptors.names, run.queries.descriptors.names
    assert dnames is not None and nnames is not None
    # brute force: p = the day frames of the night frame's camera, n = every day frame
    p = np.array([sum(d.split("/")[0] == n.split("/")[0] for d in dnames) for n in nnames])
    assert whole.n_kept == len(nnames) == 68 and whole.n_database == len(dnames) == 68
    assert _r1(whole) == pytest.approx(float((p / 68).mean()), abs=1e-12)
    assert _r1(whole) == pytest.approx(4 / 68, abs=1e-12)  # 4 day frames per camera, 17 cameras
    assert whole.once["nn-feature"].recall_at[20] < 1.0  # radius positives made every R@20 1.000
    _check_report(run)


def _check_report(run: LocalizeRun) -> None:
    """The table says which positives, prints no metres of made-up positions, fits 80 columns;
    the results file says the same and validates against its schema."""
    buf = io.StringIO()
    console = Console(file=buf, width=80, color_system=None)
    for table in results_tables(run, wide=True):
        console.print(table)
    lines = buf.getvalue().splitlines()
    assert max(len(ln) for ln in lines) <= 80
    text = "\n".join(lines)
    at = text.index("whole database (VPR)")
    title = " ".join(text[at : text.index("method", at)].split())  # the title wraps at 80 columns
    assert title.endswith("positives: the same place") and "within" not in title
    row = next(ln.split() for ln in text[at:].splitlines() if ln.split()[:1] == ["nn-feature"])
    assert row[6:8] == [NOT_METRES, NOT_METRES]  # med m, p90 m (after "R@1 exact", R@5, R@10, R@20)
    assert "made-up positions" in text[:at]  # the class protocol's metric table too
    notes = table_notes(run)
    assert any("positions are made up, so med m and p90 m are n/a" in n for n in notes) and all(
        len(n) <= 80 for n in notes
    )
    assert not any("within 25 m" in n for n in notes)
    schema = json.loads((REPO / "schemas" / "localize-results.schema.json").read_text())
    written = json.loads(json.dumps(run.to_dict(), allow_nan=False))
    jsonschema.validators.validator_for(schema)(schema).validate(written)
    assert written["whole_database"]["protocol"]["positives"] == PLACE
    assert written["whole_database"]["once"]["chance"]["error_median_m"] is None


def test_pairs_whose_positives_disagree_are_refused(tmp_path: Path, describer: ModelDescriber) -> None:
    # a VPR folder with real positions (radius) against a place layout (place), on one grid
    write_folder(tmp_path / "utm", grid_places(2, 2), size=(40, 48))
    utm = tmp_path / "utm.mcap"
    convert_session(open_source(tmp_path / "utm"), utm, OPTS, model=describer)
    root = tmp_path / "cams"
    for p in range(3):
        _img(root / f"cam{p}" / "a.jpg", p)
    cams = tmp_path / "cams.mcap"
    convert_session(open_source(root), cams, OPTS, model=describer)
    with SessionReader(utm) as r:
        assert r.info.metadata["positives"] == RADIUS and r.place_ids() is None
    with pytest.raises(ConfigError, match=r"utm\.mcap and .*cams\.mcap disagree.*by radius.*by place"):
        localize(utm, cams, CFG, model=GIST, workers=1)


def test_resume_checks_every_frame_has_its_place_ids(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    from relattr_viz.cluster.verify import check_output
    from relattr_viz.conversion import pipeline

    root = tmp_path / "cams"
    for p in range(3):
        _img(root / f"cam{p}" / "a.jpg", p)
    whole, bare = tmp_path / "whole.mcap", tmp_path / "bare.mcap"
    convert_session(open_source(root), whole, OPTS)
    assert check_output(whole, open_source(root), OPTS, None) is None
    monkeypatch.setattr(pipeline, "metric_positions", lambda kind: True)  # as if /positives were not written
    convert_session(open_source(root), bare, OPTS)
    assert check_output(bare, open_source(root), OPTS, None) == (
        "holds 0 messages on /positives, but its metadata says 3 frames"
    )
