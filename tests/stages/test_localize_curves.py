"""localize --curves: the whole-database curves drawn next to the results, checked before work."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from relattr_viz.errors import ConfigError, OutputError
from relattr_viz.localization import ProtocolConfig
from relattr_viz.stages.localize import LocalizeRequest, run_localize
from tests.conftest import ConvertedSample

pytest.importorskip("matplotlib")

CONFIG = ProtocolConfig(trials=2, classes=4, prototypes=4, seed=1, methods=("brs", "nn-feature", "chance"))


def test_curves_are_drawn_from_the_results_curves(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    req = LocalizeRequest(
        converted_sample.database,
        converted_sample.queries,
        CONFIG,
        results=tmp_path / "r.json",
        curves=tmp_path / "fig.v1",  # a dot in the stem is kept: fig.v1.png, fig.v1.svg
    )
    out = run_localize(req)
    assert [p.name for p in out.curves] == ["fig.v1.png", "fig.v1.svg"]
    assert all(p.stat().st_size > 1000 for p in out.curves)
    data = json.loads((tmp_path / "r.json").read_text())
    assert set(data["whole_database"]["curves"]["methods"]) == {"brs", "nn-feature", "chance"}


def test_curves_without_the_whole_database_or_over_an_input_stop_before_work(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    calls: list[int] = []

    def progress(stage: str, done: int, total: int) -> None:
        calls.append(done)

    off = LocalizeRequest(
        converted_sample.database,
        converted_sample.queries,
        CONFIG,
        curves=tmp_path / "c",
        whole_database=None,
    )
    with pytest.raises(ConfigError, match="--no-whole-database") as err:
        run_localize(off, progress)
    assert err.value.option == "curves"
    taken = tmp_path / "c.png"
    taken.write_bytes(b"mine")
    busy = LocalizeRequest(converted_sample.database, converted_sample.queries, CONFIG, curves=tmp_path / "c")
    with pytest.raises(OutputError, match="already exists"):
        run_localize(busy, progress)
    assert taken.read_bytes() == b"mine" and calls == []  # nothing replaced, no trial ran
