"""The frontier's ``<scheme> (session)`` series: codes fit on another session's features."""

from __future__ import annotations

from relattr_viz.codes import Scheme, fit_code_set
from relattr_viz.localization import ProtocolConfig
from relattr_viz.localization.frontier import session_code_sizes, sweep_frontier
from relattr_viz.localization.frontier_types import FrontierConfig
from tests.helpers.code_sets import make_set

D = 64
CONFIG = FrontierConfig(
    protocol=ProtocolConfig(trials=2, classes=4, prototypes=4, seed=5),
    whole=None,
    prototype_range=(4,),
    code_bytes=(1, 3, 16),  # 16 B PCA-sign needs 128 components: more than D = 64
    osr=False,
)


def test_session_fits_add_a_series_per_scheme_at_each_size() -> None:
    sizes = session_code_sizes(CONFIG, D)
    assert ("pca-sign", 16) not in sizes and ("pq", 3) in sizes and ("itq", 1) in sizes
    db, q = make_set(150, 8, 1, dim=D), make_set(100, 8, 2, dim=D)
    other = make_set(200, 8, 3, dim=D).features
    fits = fit_code_set(other, [(Scheme(s), b) for s, b in sizes], seed=5, fit="session other")
    res = sweep_frontier(db, q, CONFIG, session_fits=fits, workers=1)
    session = [p for p in res.points if p.method.endswith("-session")]
    assert {p.method for p in session} == {f"{s}-{b}B-session" for s, b in sizes}
    assert {p.series for p in session} == {"pca-sign (session)", "itq (session)", "pq (session)"}
    assert all(p.nbytes == int(p.method.split("-")[-2][:-1]) for p in session)
    assert res.codes["pq-3B-session"]["fit"] == "another session: session other"
    # the map fits are still there, apart: another fit, another series
    assert any(p.series == "pq (map)" for p in res.points)
