"""Place and list positives of the whole-database protocol against brute force, and chance's
closed form (p / n per query) under them."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from relattr_viz.errors import ConfigError
from relattr_viz.localization import DescriptorSet, ProtocolConfig
from relattr_viz.localization.config import METRIC_KS, WholeDatabaseConfig
from relattr_viz.localization.metrics import metrics_for_block
from relattr_viz.localization.positives import PlaceIndex, PlaceSets
from relattr_viz.localization.wholedb import run_whole_database, whole_database_matches
from relattr_viz.positive_kinds import LIST, PLACE, RADIUS


def _random_sets(rng: np.random.Generator, n: int, places: int, most: int) -> list[list[int]]:
    return [list(rng.choice(places, size=int(rng.integers(0, most + 1)), replace=True)) for _ in range(n)]


@pytest.mark.parametrize("seed", range(5))
def test_place_index_positives_are_the_brute_force_intersections(seed: int) -> None:
    rng = np.random.default_rng(seed)
    db_lists = _random_sets(rng, 23, 9, 2)
    q_lists = _random_sets(rng, 11, 12, 4)  # ids the database lacks (9..11) and empty sets
    rows = rng.permutation(23)[:17]
    got = PlaceIndex(PlaceSets.from_lists(db_lists), rows).positives(PlaceSets.from_lists(q_lists))
    want = np.array([[bool(set(q) & set(db_lists[r])) for r in rows] for q in q_lists])
    assert got.shape == (11, 17)
    np.testing.assert_array_equal(got, want)
    assert want.any() and not want.all()  # the case is not trivial


def test_place_sets_take_and_checks() -> None:
    sets = PlaceSets.from_lists([[3, 1, 3], [], [0]])
    assert [list(sets.row(i)) for i in range(3)] == [[1, 3], [], [0]]
    taken = sets.take([2, 0, 0])
    assert [list(taken.row(i)) for i in range(3)] == [[0], [1, 3], [1, 3]]
    with pytest.raises(ConfigError, match=">= 0"):
        PlaceSets.from_lists([[-1]])


def _sets(seed: int, n_db: int, n_q: int, places: int) -> tuple[DescriptorSet, DescriptorSet]:
    """Positions that put every frame within any radius of every other (so radius positives would
    be all), integer scores, and place ids: one per database frame, up to three per query."""
    rng = np.random.default_rng(seed)

    def one(n: int, lists: list[list[int]]) -> DescriptorSet:
        return DescriptorSet(
            utime=np.arange(n, dtype=np.int64),
            x=rng.uniform(0, 1, size=n),
            y=rng.uniform(0, 1, size=n),
            classes=np.zeros(n, dtype=np.int32),
            scores=rng.integers(0, 3, size=(n, 3)).astype(np.float32),
            features=rng.normal(size=(n, 4)).astype(np.float16),
            places=PlaceSets.from_lists(lists),
        )

    db = one(n_db, [[int(rng.integers(places))] for _ in range(n_db)])
    q = one(n_q, [list(rng.choice(places + 2, size=int(rng.integers(1, 4)))) for _ in range(n_q)])
    return db, q


@pytest.mark.parametrize("kind", [PLACE, LIST])
def test_chance_r_at_1_is_positives_over_database_size(kind: str) -> None:
    db, q = _sets(3, 40, 30, 8)
    cfg = ProtocolConfig(methods=("chance", "nn-feature"), positive_radius=25.0, query_block=7)
    res = run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=1), workers=1, positives=kind)
    assert db.places is not None and q.places is not None
    pos = np.array(
        [[bool(set(q.places.row(i)) & set(db.places.row(j))) for j in range(40)] for i in range(30)]
    )
    p = pos.sum(axis=1)
    kept = p > 0
    assert res.n_kept == int(kept.sum()) and 0 < res.n_left_out < 30  # ids 8, 9 are nowhere
    chance = res.once["chance"]
    assert chance.recall_at[1] == pytest.approx(float((p[kept] / 40).mean()), abs=1e-12)
    assert chance.recall_at[1] < 0.5  # radius positives would make it 1.0 here
    assert np.isnan(chance.error_median_m) and np.isnan(res.once["nn-feature"].error_p90_m)
    # nn-feature's recalls against brute force with the same positives
    assert q.features is not None and db.features is not None
    qf, dbf = q.features[kept].astype(np.float64), db.features.astype(np.float64)
    d = np.sqrt(((qf[:, None, :] - dbf[None]) ** 2).sum(-1))
    _, rec = metrics_for_block(d, pos[kept], METRIC_KS)
    for k in METRIC_KS:
        assert res.once["nn-feature"].recall_at[k] == pytest.approx(float(rec[k].mean()), abs=1e-6)
    out = res.to_dict()["protocol"]
    assert out["positives"] == kind and out["positive_radius_m"] is None


def test_radius_is_the_default_and_place_positives_need_place_ids() -> None:
    db, q = _sets(4, 20, 10, 5)
    cfg = ProtocolConfig(methods=("chance",), positive_radius=25.0)
    bare = dataclasses.replace(q, places=None)
    res = run_whole_database(db, bare, cfg, WholeDatabaseConfig(draws=1), workers=1)
    assert res.positives == RADIUS and res.once["chance"].recall_at[1] == pytest.approx(1.0)
    assert res.to_dict()["protocol"]["positive_radius_m"] == 25.0
    assert run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=1), workers=1).positives == PLACE
    assert q.places is not None
    listed = dataclasses.replace(q, places=dataclasses.replace(q.places, kind=LIST))
    with pytest.raises(ConfigError, match="a place, the queries' a list"):
        run_whole_database(db, listed, cfg, WholeDatabaseConfig(draws=1), workers=1)
    with pytest.raises(ConfigError, match="query set has none"):
        run_whole_database(db, bare, cfg, WholeDatabaseConfig(draws=1), workers=1, positives=PLACE)
    with pytest.raises(ConfigError, match="one of radius, place, list"):
        run_whole_database(db, q, cfg, WholeDatabaseConfig(draws=1), workers=1, positives="near")


def test_matches_mark_place_positives() -> None:
    db, q = _sets(5, 25, 9, 6)
    cfg = ProtocolConfig(methods=("nn-feature",), positive_radius=25.0)
    m = whole_database_matches(db, q, cfg, "nn-feature", np.arange(9), 5, positives=LIST)
    assert db.places is not None and q.places is not None
    want = np.array(
        [[bool(set(q.places.row(i)) & set(db.places.row(int(r)))) for r in m.top_rows[i]] for i in range(9)]
    )
    np.testing.assert_array_equal(m.top_positive, want)
    assert not m.top_positive.all()
