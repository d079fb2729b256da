"""``--fit-session``: codes fit on another converted session, refused where it is not disjoint."""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from relattr_viz.cli import app
from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig
from relattr_viz.runs.localize import localize
from relattr_viz.runs.sessions import LoadedSession, load_session
from tests.conftest import ConvertedSample

METHODS = ("brs", "pq-brs-session", "pq-brs-osr", "pq-brs-map", "chance")
CONFIG = ProtocolConfig(trials=2, classes=4, prototypes=8, seed=0, methods=METHODS)


def _other(session: LoadedSession) -> LoadedSession:
    """A third session: the database's frames with features moved, under another name and file."""
    d = session.descriptors
    assert d.features is not None
    rng = np.random.default_rng(5)
    feats = (np.asarray(d.features, dtype=np.float32) + rng.normal(0, 0.5, d.features.shape)).astype(
        np.float16
    )
    moved: DescriptorSet = dataclasses.replace(d, features=feats)
    return dataclasses.replace(
        session,
        path=session.path.with_name("other.mcap"),
        session="other",
        sha256="0" * 64,
        descriptors=moved,
    )


def test_session_codes_are_fit_on_the_other_session(converted_sample: ConvertedSample) -> None:
    db, q = load_session(converted_sample.database), load_session(converted_sample.queries)
    run = localize(db, q, CONFIG, fit_session=_other(db), whole_database=None)
    codes = run.results.codes
    assert codes["pq-brs-session"]["fit"] == "another session: session other"
    assert codes["pq-brs-session"]["fit_session"] == "other.mcap"
    assert codes["pq-brs-session"]["bytes"] == 3
    side = run.side_information["pq-brs-session"]
    assert not side["transductive"] and side["flag"] is None  # disjoint: never flagged
    assert side["side_bytes"] > 0
    # a fit on other data gives another code than the map's own fit
    s = run.results.summary
    assert s["pq-brs-session"]["map_mean"] != s["pq-brs-map"]["map_mean"]


def test_a_session_code_without_the_option_names_it(converted_sample: ConvertedSample) -> None:
    with pytest.raises(ConfigError, match="--fit-session"):
        localize(converted_sample.database, converted_sample.queries, CONFIG, whole_database=None)


def test_the_fit_session_must_be_disjoint_and_name_a_session_code(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    db, q = converted_sample.database, converted_sample.queries
    copy = tmp_path / "copy.mcap"
    shutil.copyfile(db, copy)  # another file, the same bytes: the database session itself
    for fit, what in ((db, "database"), (q, "query"), (copy, "database")):
        with pytest.raises(ConfigError, match=f"is the {what} session"):
            localize(db, q, CONFIG, fit_session=fit, whole_database=None)
    paper = dataclasses.replace(CONFIG, methods=("brs", "chance"))
    with pytest.raises(ConfigError, match="none is named"):
        localize(db, q, paper, fit_session=copy, whole_database=None)


def test_the_cli_refuses_the_map_as_fit_session_in_one_line(converted_sample: ConvertedSample) -> None:
    db, q = str(converted_sample.database), str(converted_sample.queries)
    r = CliRunner().invoke(
        app, ["localize", db, q, "--trials", "2", "--methods", "brs,pq-brs-session", "--fit-session", q]
    )
    assert r.exit_code != 0
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "--fit-session" in lines[0] and "is the query session" in lines[0], r.stderr
