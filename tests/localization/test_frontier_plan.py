"""The frontier checks every N before any run, and meters its progress by work from the start."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig
from relattr_viz.localization import frontier as frontier_mod
from relattr_viz.localization.config import WholeDatabaseConfig
from relattr_viz.localization.frontier import sweep_frontier
from relattr_viz.localization.frontier_plan import WORK_STEPS, WorkMeter, check_frontier_draws, spans
from relattr_viz.localization.frontier_types import FrontierConfig
from relattr_viz.localization.sampling import sample_trials
from tests.helpers.code_sets import make_set

D = 64


def _thin_cell(ds: DescriptorSet, cell: int, keep: int) -> DescriptorSet:
    """``ds`` with only ``keep`` images left in ``cell`` (the others moved to cell 0)."""
    classes = np.asarray(ds.classes).copy()
    rows = np.flatnonzero(classes == cell)
    classes[rows[keep:]] = 0
    return replace(ds, classes=classes)


@pytest.fixture(scope="module")
def coarse() -> tuple[DescriptorSet, DescriptorSet]:
    # 8 cells, one of which holds a single database image: N > --classes cannot always be drawn
    return _thin_cell(make_set(150, 8, 1, dim=D), 7, 1), make_set(100, 8, 2, dim=D)


def _config(prototype_range: tuple[int, ...], whole: bool = True) -> FrontierConfig:
    return FrontierConfig(
        protocol=ProtocolConfig(trials=30, classes=4, prototypes=4, seed=5),
        whole=WholeDatabaseConfig(draws=2) if whole else None,
        prototype_range=prototype_range,
        code_bytes=(1,),
        osr=False,
    )


def _no_runs(monkeypatch: pytest.MonkeyPatch) -> None:
    def refuse(*_a: object, **_k: object) -> None:
        raise AssertionError("a run started before the draws were checked")

    monkeypatch.setattr(frontier_mod, "run_protocol", refuse)
    monkeypatch.setattr(frontier_mod, "run_whole_database", refuse)


def test_an_n_that_cannot_be_drawn_stops_the_sweep_before_any_run(
    coarse: tuple[DescriptorSet, DescriptorSet], monkeypatch: pytest.MonkeyPatch
) -> None:
    config = _config((2, 3, 4, 8, 9))
    # the run itself would fail at N = 8 (each of 4 cells gives 2 prototypes; cell 7 holds 1)
    with pytest.raises(ConfigError, match="cell 7 holds 1 database images"):
        sample_trials(*coarse, replace(config.protocol, prototypes=8))
    _no_runs(monkeypatch)
    with pytest.raises(ConfigError) as err:
        sweep_frontier(*coarse, config, workers=1)
    msg = str(err.value)
    assert "\n" not in msg
    assert "--prototype-range 2-4,8-9" in msg and "--classes 4" in msg
    assert "--classes 4 at N = 8-9 (" in msg  # N <= 4 draw one image per cell
    assert "8 cells hold both sessions' images" in msg and "N up to 4 always works" in msg


def test_the_run_s_own_n_is_checked_and_named_by_its_option(
    coarse: tuple[DescriptorSet, DescriptorSet], monkeypatch: pytest.MonkeyPatch
) -> None:
    config = replace(_config((2, 3)), protocol=ProtocolConfig(trials=30, classes=4, prototypes=8, seed=5))
    _no_runs(monkeypatch)
    with pytest.raises(ConfigError, match="--prototypes 8 cannot be drawn with --classes 4"):
        sweep_frontier(*coarse, config, workers=1)


def test_too_few_cells_keeps_sampling_s_own_message(monkeypatch: pytest.MonkeyPatch) -> None:
    db, q = make_set(60, 3, 1, dim=D), make_set(40, 3, 2, dim=D)
    _no_runs(monkeypatch)
    with pytest.raises(ConfigError, match="only 3 cells hold both database and query images; --classes 4"):
        sweep_frontier(db, q, _config((2,)), workers=1)


def test_the_whole_database_draws_are_checked_too(monkeypatch: pytest.MonkeyPatch) -> None:
    # every cell can give its prototypes, but only 6 database images have a position
    db, q = make_set(60, 4, 1, dim=D), make_set(40, 4, 2, dim=D)
    x = np.asarray(db.x, dtype=np.float64).copy()
    x[6:] = np.nan
    db = replace(db, x=x)
    protocol = ProtocolConfig(trials=3, classes=4, prototypes=2, seed=1)
    assert check_frontier_draws(db, q, protocol, (2, 8), whole=False)  # the class protocol alone draws
    _no_runs(monkeypatch)
    config = replace(_config((2, 8)), protocol=protocol)
    with pytest.raises(ConfigError, match=r"needs 8 distinct prototypes .* only 6 database images"):
        sweep_frontier(db, q, config, workers=1)


def test_progress_starts_at_zero_ends_whole_and_moves_within_runs() -> None:
    db, q = make_set(150, 8, 1, dim=D), make_set(100, 8, 2, dim=D)
    calls: list[tuple[int, int | None]] = []
    fits: list[tuple[int, int | None]] = []
    config = _config((2, 4, 5))
    sweep_frontier(
        db,
        q,
        config,
        workers=1,
        progress=lambda d, t: calls.append((d, t)),
        fit_progress=lambda d, t: fits.append((d, t)),
    )
    codes = 4  # pca-sign, itq and pq at 1 byte fit on the map, and int8: each counted when fit and encoded
    assert fits == [(i, codes) for i in range(codes + 1)]
    assert calls[0] == (0, WORK_STEPS) and calls[-1] == (WORK_STEPS, WORK_STEPS)
    done = [d for d, _ in calls]
    assert done == sorted(done)
    runs = 2 * 3  # class and whole-database run at each of the 3 N
    assert len(set(done)) > runs + 1  # steps inside runs, not only when a run ends


def test_the_meter_weighs_runs_by_their_work() -> None:
    seen: list[int] = []
    meter = WorkMeter(lambda d, _t: seen.append(d), [1, 9])
    meter.start()
    meter.finished(0)  # the small run: a tenth of the work
    meter.part(1)(1, 2)  # half of the large one
    meter.finished(1)
    assert seen == [0, WORK_STEPS // 10, WORK_STEPS * 55 // 100, WORK_STEPS]


def test_spans_reads_as_the_option_does() -> None:
    assert spans([9, 2, 3, 4, 11, 13, 14, 15]) == "2-4,9,11,13-15"
    assert spans([5]) == "5"
