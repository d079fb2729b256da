"""The compression frontier: sized code methods, the sweep against direct protocol runs, its
files (JSON against its schema, PNG, SVG, a recording that reads back) and the command line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig, run_protocol
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.frontier import sweep_frontier
from relattr_viz.localization.frontier_types import FrontierConfig
from relattr_viz.localization.methods import MAX_SIZED_BYTES, is_method, method_spec
from relattr_viz.localization.wholedb import run_whole_database
from tests.helpers.code_sets import make_set

M, D = 6, 64
SCHEMA = Path(__file__).resolve().parents[2] / "schemas" / "frontier.schema.json"


@pytest.fixture(scope="module")
def sets() -> tuple[DescriptorSet, DescriptorSet]:
    return make_set(150, 8, 1, dim=D, absolute=True), make_set(100, 8, 2, dim=D, absolute=True)


CONFIG = FrontierConfig(
    protocol=ProtocolConfig(trials=3, classes=4, prototypes=4, seed=5),
    whole=WholeDatabaseConfig(draws=2),
    prototype_range=(2, 4, 9),
    code_bytes=(1, 3, 16),  # 16 B PCA-sign needs 128 components: more than D = 64
    osr=False,
)


@pytest.fixture(scope="module")
def frontier(sets: tuple[DescriptorSet, DescriptorSet]):  # type: ignore[no-untyped-def]
    return sweep_frontier(*sets, CONFIG, workers=1)


def test_sized_code_methods_are_parsed_and_bounded() -> None:
    spec = method_spec("pq-8B-map")
    assert spec.code is not None and spec.code.size == "8" and spec.code.fit == "map"
    assert is_method(f"itq-{MAX_SIZED_BYTES}B-osr")
    for bad in ("pq-0B-map", f"pq-{MAX_SIZED_BYTES + 1}B-map", "pq-8b-map", "lsh-8B-map", "pq-8B-db"):
        assert not is_method(bad)
        with pytest.raises(ConfigError, match="unknown method"):
            method_spec(bad)


def test_a_sized_code_takes_exactly_its_bytes(sets: tuple[DescriptorSet, DescriptorSet]) -> None:
    methods = ("pca-sign-2B-map", "itq-5B-map", "pq-7B-map")
    res = run_protocol(*sets, ProtocolConfig(trials=2, classes=4, prototypes=4, methods=methods), workers=1)
    assert {m: res.summary[m]["bytes_per_descriptor"] for m in methods} == {
        "pca-sign-2B-map": 2,
        "itq-5B-map": 5,
        "pq-7B-map": 7,
    }
    assert all(res.codes[m]["bytes"] == int(m.split("-")[-2][:-1]) for m in methods)


def test_every_point_has_its_size(frontier) -> None:  # type: ignore[no-untyped-def]
    by = {(p.method, p.prototypes): p for p in frontier.points}
    for n in CONFIG.prototype_range:
        assert by[("brs", n)].nbytes == 3  # BRS keeps M ranks whatever N
        assert by[("rrs", n)].nbytes == math.ceil(M * (n + 1) / 2)
    for scheme in ("pca-sign", "itq", "pq"):
        for b in (1, 3):
            assert by[(f"{scheme}-{b}B-map", 4)].nbytes == b
    assert by[("nn-feature", 4)].nbytes == 2 * D and by[("nn-feature-int8", 4)].nbytes == D
    assert by[("abs-brs", 4)].nbytes == 4
    assert all(s.startswith(("pca-sign-16B", "itq-16B", "pq-16B")) for s in frontier.skipped)
    assert len(frontier.skipped) == 3  # 128 components > 64 for every scheme
    assert not any(p.method.endswith("16B-map") for p in frontier.points)


def test_points_equal_the_protocols_run_directly(sets, frontier) -> None:  # type: ignore[no-untyped-def]
    """Each point is what run_protocol / run_whole_database give for its method and N."""
    by = {(p.method, p.prototypes): p for p in frontier.points}
    for n, methods in ((9, ("brs", "rrs")), (4, ("pq-3B-map", "nn-feature", "brs"))):
        cfg = replace(CONFIG.protocol, prototypes=n, methods=methods)
        cls = run_protocol(*sets, cfg, workers=1)
        assert CONFIG.whole is not None
        whole = run_whole_database(*sets, cfg, CONFIG.whole, workers=1, codes=cls.codebook)
        for m in methods:
            p = by[(m, n)]
            assert p.class_map == pytest.approx(cls.summary[m]["map_mean"], abs=1e-12)
            assert p.class_map_std == pytest.approx(cls.summary[m]["map_std"], abs=1e-12)
            assert p.whole_r1 == pytest.approx(whole.summary[m]["mean"]["metric_recall_at_1"], abs=1e-12)
    assert 0.0 < frontier.chance_map < 1.0 and frontier.chance_r1 is not None


def test_every_point_counts_its_side_information(sets, frontier) -> None:  # type: ignore[no-untyped-def]
    """A point's side bytes are those localize's side information gives the same method at the
    same N; a map fit is flagged as fit on the evaluated database, the others are not."""
    from relattr_viz.localization.side_info import side_information

    db = sets[0]
    n_db = len(db.utime)
    cfg = replace(CONFIG.protocol, prototypes=4, methods=("brs", "rrs", "pq-3B-map", "nn-feature"))
    cls = run_protocol(*sets, cfg, workers=1)
    sizes = {m: s["bytes_per_descriptor"] for m, s in cls.summary.items()}
    side = side_information(cfg.methods, db, cls.codebook, sizes, context_aware=cls.context_aware)
    by = {(p.method, p.prototypes): p for p in frontier.points}
    for m in cfg.methods:
        p = by[(m, 4)]
        assert p.side_bytes == side[m]["side_bytes"], m
        assert p.bytes_per_image == pytest.approx(p.nbytes + p.side_bytes / n_db), m
        assert p.fit_on_evaluated == (m == "pq-3B-map"), m
    assert by[("pq-3B-map", 4)].side_bytes > 0 and by[("brs", 4)].side_bytes > 0
    assert by[("nn-feature", 4)].side_bytes == 0
    assert by[("rrs", 9)].side_bytes > by[("rrs", 4)].side_bytes  # more prototypes held
    assert frontier.positives == "radius"


def test_the_sweep_is_refused_on_bad_settings() -> None:
    with pytest.raises(ConfigError, match="prototypes"):
        FrontierConfig(prototype_range=(1, 16))
    with pytest.raises(ConfigError, match="code sizes"):
        FrontierConfig(code_bytes=(0, 3))
    with pytest.raises(ConfigError, match="twice"):
        FrontierConfig(code_bytes=(3, 3))


def test_files_are_whole_and_read_back(frontier, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    jsonschema = pytest.importorskip("jsonschema")
    from rerun.chunk import RrdReader

    from relattr_viz.viz.frontier_plot import write_frontier_figure
    from relattr_viz.viz.frontier_view import frontier_table, record_frontier

    figs = write_frontier_figure(tmp_path / "f", frontier, "a vs b")
    assert [p.suffix for p in figs] == [".png", ".svg"]
    assert figs[0].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and b"<svg" in figs[1].read_bytes()[:500]
    again = write_frontier_figure(tmp_path / "g", frontier, "a vs b")
    assert again[1].read_bytes() == figs[1].read_bytes()  # no date in the file
    rrd = record_frontier(frontier, tmp_path / "f.rrd", "a vs b")
    paths = {str(p) for p in RrdReader(rrd).store().schema().entity_paths()}
    assert {"/frontier/class/axes", "/frontier/whole/axes", "/frontier/table"} <= paths
    assert not list(tmp_path.glob(".*partial*"))
    table = frontier_table(frontier)
    rows = [r for r in table.splitlines() if r.startswith("|")]
    assert len(rows) == len(frontier.points) + 3  # header, rule, points, chance
    assert table.count(" † |") == sum(p.fit_on_evaluated for p in frontier.points) > 0
    assert table.endswith("an upper reference, not a result")
    by_method = {r.split("|")[2].strip(" †"): r for r in rows[2:]}
    assert "(1 fit) |" in by_method["pq-3B-map"] and "(exact) |" in by_method["nn-feature"]
    whole_cells = {m: r.rstrip(" |").rsplit("|", 1)[1] for m, r in by_method.items()}
    assert "±" not in whole_cells["pq-3B-map"] and "±" in whole_cells["brs"]  # a spread only over draws
    data = json.loads(json.dumps(frontier.to_dict()))
    schema = json.loads(SCHEMA.read_text())
    part = {**schema["$defs"]["sweep"], "$defs": schema["$defs"]}
    jsonschema.validate(data, part)


def test_the_figure_has_error_bars_and_names_brs_and_rrs_prototype_counts(frontier) -> None:  # type: ignore[no-untyped-def]
    from relattr_viz.viz import frontier_plot

    plt = frontier_plot.pyplot()
    fig, ax = plt.subplots()
    try:
        frontier_plot._panel(ax, frontier, "class", "t")
        bars = [c for c in ax.containers if c.has_yerr]
        assert bars, "no error bars drawn"
        stds = sorted({p.class_map_std for p in frontier.points if p.class_map_std > 0})
        drawn = sorted(
            {
                round(float(abs(seg[1][1] - seg[0][1])) / 2, 9)
                for c in bars
                for lc in c.lines[2]
                for seg in lc.get_segments()
            }
        )
        assert drawn == [round(s, 9) for s in stds]  # each bar is its point's std over trials
        labels = {t.get_text() for t in ax.texts}
        ns = [n for n in CONFIG.prototype_range]
        assert {f"N={min(ns)}", f"N={max(ns)}"} <= labels  # the ends of the BRS/RRS series
        assert "std over trials" in ax.get_ylabel()
    finally:
        plt.close(fig)


@pytest.mark.slow
def test_the_command_writes_every_file(converted_sample, tmp_path: Path) -> None:  # type: ignore[no-untyped-def]
    jsonschema = pytest.importorskip("jsonschema")
    out = tmp_path / "frontier"
    cmd = [sys.executable, "-m", "relattr_viz", "frontier", str(converted_sample.database),
           str(converted_sample.queries), "-o", str(out), "--trials", "2", "--draws", "1",
           "--prototype-range", "2,8", "--code-bytes", "3", "--classes", "4"]  # fmt: skip
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == [
        "frontier.json",
        "frontier.png",
        "frontier.rrd",
        "frontier.svg",
    ]
    data = json.loads((out / "frontier.json").read_text())
    jsonschema.validate(data, json.loads(SCHEMA.read_text()))
    methods = {p["method"] for p in data["points"]}
    assert {"brs", "rrs", "pq-3B-map", "pq-3B-osr", "nn-feature", "nn-feature-int8"} <= methods
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=600, check=False)
    assert again.returncode == 2 and "force" in again.stderr and again.stderr.count("\n") == 1


def test_the_sweep_has_only_the_asked_prototype_counts_and_what_the_sets_hold() -> None:
    db, q = make_set(120, 6, 3, dim=D), make_set(90, 6, 4, dim=D)  # no absolute attributes
    config = FrontierConfig(
        protocol=ProtocolConfig(trials=2, classes=4, prototypes=4),
        whole=None,
        prototype_range=(2, 3),
        code_bytes=(1,),
        osr=False,
    )
    res = sweep_frontier(db, q, config, workers=1)
    assert sorted((p.method, p.prototypes) for p in res.points if p.method in ("brs", "rrs")) == [
        ("brs", 2), ("brs", 3), ("rrs", 2), ("rrs", 3)
    ]  # fmt: skip
    assert not [p for p in res.points if p.method.startswith("abs-")]
    assert all(p.whole_r1 is None for p in res.points) and res.chance_r1 is None
