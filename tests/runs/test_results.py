"""The results file against its documented JSON Schema (schemas/localize-results.schema.json)."""

from __future__ import annotations

import copy
import itertools
import json
from pathlib import Path
from typing import Any

import jsonschema
import pytest

from relattr_viz.localization import PAPER_METHODS, ProtocolConfig
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.methods import method_spec
from relattr_viz.runs.localize import localize, write_results
from relattr_viz.runs.results import RESULTS_SCHEMA_VERSION
from relattr_viz.runs.sessions import file_sha256
from tests.conftest import ConvertedSample
from tests.helpers.paths import REPO

SCHEMA = REPO / "schemas" / "localize-results.schema.json"
CODES = ("pq-rrs-map", "itq-brs-osr", "nn-feature-int8")  # a code of each kind of fit
CONFIG = ProtocolConfig(
    trials=3, classes=4, prototypes=4, seed=1, positive_radius=20.0, methods=(*PAPER_METHODS, *CODES)
)


@pytest.fixture(scope="module")
def validator() -> jsonschema.protocols.Validator:
    schema = json.loads(SCHEMA.read_text())
    cls = jsonschema.validators.validator_for(schema)
    cls.check_schema(schema)
    return cls(schema)


@pytest.fixture(scope="module")
def written(converted_sample: ConvertedSample, tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    run = localize(
        converted_sample.database,
        converted_sample.queries,
        CONFIG,
        rankings=3,
        command=("relattr-viz", "localize", "a.mcap", "b.mcap"),
        whole_database=WholeDatabaseConfig(draws=2),  # both protocols in one file
    )
    out = write_results(run, tmp_path_factory.mktemp("results") / "results.json")
    data: dict[str, Any] = json.loads(out.read_text())  # strict JSON: no NaN may be written
    return data


def test_written_file_validates(validator: jsonschema.protocols.Validator, written: dict[str, Any]) -> None:
    validator.validate(written)
    assert written["schema_version"] == RESULTS_SCHEMA_VERSION
    assert written["protocol"]["positive_radius_m"] == 20.0
    assert "top_k" not in written["protocol"] and written["display"]["top_k"] == CONFIG.top_k
    assert set(written["codes"]) == set(CODES)
    assert written["codes"]["pq-rrs-map"]["bytes"] == written["summary"]["rrs"]["bytes_per_descriptor"] == 15
    assert written["codes"]["itq-brs-osr"]["fit"] == "OSR training images"
    assert written["left_out"] == {}  # methods named: nothing left out


def test_every_method_gives_its_side_information(written: dict[str, Any]) -> None:
    side = written["side_information"]
    assert set(side) == set(written["summary"])
    n = side["brs"]["database_frames"]
    assert n == written["whole_database"]["database_frames"] > 0
    for m, s in side.items():
        assert s["code_bytes"] == written["summary"][m]["bytes_per_descriptor"], m
        assert s["bytes_per_image"] == pytest.approx(s["code_bytes"] + s["side_bytes"] / n), m
    pq = side["pq-rrs-map"]
    assert set(pq["side"]) == {"pca_mean", "pca_components", "rotation", "centroids"}
    assert pq["transductive"] and "can index the database itself" in pq["flag"]  # a small sample map
    assert not side["itq-brs-osr"]["transductive"] and side["itq-brs-osr"]["flag"] is None
    assert side["brs"]["side"]["prototypes"] == 4 * 4 * 6  # N = 4 prototypes' 6 float32 scores
    assert side["brs"]["side"]["model"] > 0 and side["brs"]["shared"]["backbone"] > 0
    assert side["nn-feature"]["side_bytes"] == 0 and side["chance"]["shared"] == {}
    assert "side_bytes" in written["notes"]["side_information"]


def test_file_says_what_ran_on_what(written: dict[str, Any], converted_sample: ConvertedSample) -> None:
    db = written["inputs"]["database"]
    assert Path(db["path"]) == converted_sample.database.resolve()
    assert db["sha256"] == file_sha256(converted_sample.database)
    assert written["inputs"]["queries"]["sha256"] == file_sha256(converted_sample.queries)
    assert written["command"] == ["relattr-viz", "localize", "a.mcap", "b.mcap"]
    assert written["versions"]["numpy"] and written["versions"]["relattr-viz"]
    assert written["wall_s"] > 0


def test_prototypes_are_database_frames_and_rankings_are_per_query(written: dict[str, Any]) -> None:
    from relattr_viz.mcapio.reader import SessionReader

    path = Path(written["inputs"]["database"]["path"])
    with SessionReader(path) as reader:
        utimes = reader.frames().utime.tolist()
    for trial in written["trials"]:
        assert [utimes[r] for r in trial["prototype_rows"]] == trial["prototype_utimes"]
        assert set(trial["rankings"]) == {m for m in CONFIG.methods if m != "chance"}
        ranked = trial["rankings"]["brs"]
        assert len(ranked["query_utime"]) == trial["n_queries"]
        assert all(len(row) == 3 and set(row) <= set(utimes) for row in ranked["top_utime"])


def test_pointwise_twins_are_folded_into_one_summary_row(written: dict[str, Any]) -> None:
    """The sample's model has no context-aware ranker: each -pointwise method is its twin, so the
    summary holds it once and ``folded`` says where; its per-trial figures stay."""
    assert written["protocol"]["context_aware"] is False
    assert written["folded"] == {
        "brs-pointwise": "brs",
        "rrs-pointwise": "rrs",
        "rrs-strength-pointwise": "rrs-strength",
    }
    ran = written["protocol"]["methods"]
    assert list(written["summary"]) == [m for m in ran if m not in written["folded"]]
    for trial in written["trials"]:
        for p, t in written["folded"].items():
            assert trial["methods"][p] == trial["methods"][t]  # the same method, so nothing is lost
    assert "folded" in written["notes"]


def test_a_context_ranker_or_a_lone_twin_folds_nothing(converted_sample: ConvertedSample) -> None:
    import dataclasses

    one = ProtocolConfig(trials=1, classes=4, prototypes=4, seed=1, methods=("brs-pointwise", "rrs"))
    run = localize(converted_sample.database, converted_sample.queries, one)
    doc = run.to_dict()
    assert doc["folded"] == {} and list(doc["summary"]) == ["brs-pointwise", "rrs"]
    full = dataclasses.replace(run.results, config=CONFIG, summary={m: {} for m in CONFIG.methods})
    doc = dataclasses.replace(run, results=dataclasses.replace(full, context_aware=True)).to_dict()
    assert doc["folded"] == {} and list(doc["summary"]) == list(CONFIG.methods)


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: d.pop("schema_version"),
        lambda d: d.update(schema_version=1),
        lambda d: d["summary"]["brs"].update(map_mean="NaN"),
        lambda d: d["summary"]["brs"].update(auc_pr=1.5),
        lambda d: d["inputs"]["database"].update(sha256="abc"),
        lambda d: d["trials"][0]["methods"]["rrs"].pop("error_p90_m"),
        lambda d: d["protocol"].update(top_k=5),
        lambda d: d.pop("folded"),
        lambda d: d["folded"].update(brs="rrs"),
        lambda d: d["folded"].update({"rrs-pointwise": "abs-rrs"}),
        lambda d: d.pop("whole_database"),
        lambda d: d["whole_database"].pop("queries_left_out"),
        lambda d: d["whole_database"]["protocol"].update(draws=0),
        lambda d: d["whole_database"]["summary"]["brs"]["mean"].update(auc_pr=1.5),
        lambda d: d["whole_database"]["summary"]["brs"]["std"].update(metric_recall_at_1=-0.1),
        lambda d: d["whole_database"]["draws"][0]["methods"]["brs"].pop("error_p90_m"),
        lambda d: d["whole_database"]["once"]["chance"].update(map=0.5),
    ],
)
def test_schema_rejects_a_damaged_file(
    validator: jsonschema.protocols.Validator, written: dict[str, Any], damage: Any
) -> None:
    bad = copy.deepcopy(written)
    damage(bad)
    with pytest.raises(jsonschema.ValidationError):
        validator.validate(bad)


def test_both_protocols_are_in_the_file(
    validator: jsonschema.protocols.Validator, written: dict[str, Any]
) -> None:
    whole = written["whole_database"]
    assert whole["protocol"]["draws"] == 2 and whole["protocol"]["positive_radius_m"] == 20.0
    assert whole["queries_kept"] + whole["queries_left_out"] == whole["queries"]
    assert [d["index"] for d in whole["draws"]] == [0, 1]
    assert all(len(d["prototype_rows"]) == CONFIG.prototypes for d in whole["draws"])
    assert set(whole["once"]) == {m for m in CONFIG.methods if not method_spec(m).uses_prototypes}
    assert {"nn-feature", "chance"} <= set(whole["once"]) and "brs" not in whole["once"]
    assert set(whole["summary"]) == set(CONFIG.methods) - set(
        written["folded"]
    )  # one row per distinct method
    assert whole["summary"]["brs"]["draws"] == 2 and whole["summary"]["chance"]["draws"] == 1
    curves = whole["curves"]
    assert curves["recall_n"] == list(range(1, 101)) and len(curves["recall_levels"]) == 101
    assert set(curves["methods"]) == {m for m in whole["summary"]}
    for m, c in curves["methods"].items():
        rec, pre = c["recall_at_n"], c["precision"]
        for k in (1, 5, 10, 20):  # the curve holds the table's recalls
            assert rec[k - 1] == pytest.approx(whole["summary"][m]["mean"][f"metric_recall_at_{k}"])
        assert all(a <= b + 1e-12 for a, b in itertools.pairwise(rec)), m  # more N, more recall
        assert all(a >= b - 1e-12 for a, b in itertools.pairwise(pre)), m  # interpolated: falls
    off = copy.deepcopy(written)
    off["whole_database"] = None  # a run without it
    validator.validate(off)


def test_the_headline_pairs_are_compared_trial_by_trial(written: dict[str, Any]) -> None:
    """brs against the code at its size, rrs against the code at its size, each against chance:
    the mean difference is the trials' own, and the interval lies around it."""
    paired = written["paired"]["class_protocol"]
    got = {(c["first"], c["second"], c["metric"]) for c in paired}
    for metric in ("map", "recall_at_1"):
        assert {("brs", "itq-brs-osr", metric), ("rrs", "pq-rrs-map", metric)} <= got
        assert {(m, "chance", metric) for m in ("brs", "rrs", "itq-brs-osr", "pq-rrs-map")} <= got
    assert not any(c["second"] == "nn-feature" or c["first"] == "nn-feature" for c in paired)
    trials = written["trials"]
    for c in paired:
        d = [t["methods"][c["first"]][c["metric"]] - t["methods"][c["second"]][c["metric"]] for t in trials]
        assert c["n"] == len(trials)
        assert c["mean_difference"] == pytest.approx(sum(d) / len(d))
        lo, hi = c["ci95"]
        assert min(d) - 1e-12 <= lo <= c["mean_difference"] <= hi <= max(d) + 1e-12
        assert c["won"] == pytest.approx(sum(x > 1e-12 for x in d) / len(d))
        # a code fit on the evaluated map is a reference: no verdict in the file, as in the table
        assert (
            c["second_fit_on_evaluated_database"] == written["side_information"][c["second"]]["transductive"]
        )
        if c["second_fit_on_evaluated_database"]:
            assert c["verdict"] == "no verdict (map fit)"
        else:
            assert c["verdict"] in {
                f"{c['first']} > {c['second']}",
                f"{c['first']} < {c['second']}",
                "within noise",
            }
    assert any(c["second"] == "pq-rrs-map" and c["second_fit_on_evaluated_database"] for c in paired)


def test_the_headline_pairs_are_compared_query_by_query_in_the_whole_database(
    written: dict[str, Any],
) -> None:
    """The whole database's pairs are over its scored queries; a pair's mean difference is the
    difference of the two methods' R@1 in the summary (means over the same queries)."""
    whole = written["whole_database"]
    paired = written["paired"]["whole_database"]
    assert {(c["first"], c["second"]) for c in paired} >= {
        ("brs", "itq-brs-osr"),
        ("rrs", "pq-rrs-map"),
        ("brs", "chance"),
    }
    for c in paired:
        assert c["unit"] == "queries" and c["metric"] == "metric_recall_at_1"
        assert c["n"] == whole["queries_kept"]
        r1 = {m: whole["summary"][m]["mean"]["metric_recall_at_1"] for m in (c["first"], c["second"])}
        assert c["mean_difference"] == pytest.approx(r1[c["first"]] - r1[c["second"]], abs=1e-9)
        lo, hi = c["ci95"]
        assert lo <= c["mean_difference"] <= hi


def test_save_rankings_keeps_the_whole_database_top_k_per_query(written: dict[str, Any]) -> None:
    whole = written["whole_database"]
    ranked = [m for m in whole["summary"] if m != "chance"]
    assert sorted(whole["rankings"]) == sorted(ranked)
    for m, r in whole["rankings"].items():
        assert len(r["query_utime"]) == len(r["query_name"]) == whole["queries_kept"]
        assert all(len(row) == 3 for row in r["top_utime"]) and len(r["top_name"]) == whole["queries_kept"]
        assert all(a <= b for row in r["top_distance"] for a, b in itertools.pairwise(row)), m


def test_whole_database_rankings_are_bounded_before_any_work(converted_sample: ConvertedSample) -> None:
    from relattr_viz.errors import ConfigError
    from relattr_viz.limits import MAX_SAVED_MATCHES

    calls: list[int] = []
    with pytest.raises(ConfigError, match="whole-database matches") as err:
        localize(
            converted_sample.database,
            converted_sample.queries,
            CONFIG,
            rankings=MAX_SAVED_MATCHES,  # far more than any file should hold
            whole_database=WholeDatabaseConfig(draws=1),
            progress=lambda done, total: calls.append(done),
        )
    assert err.value.option == "save_rankings" and calls == []  # no trial ran
