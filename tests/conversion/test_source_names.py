"""Every frame keeps its source name: in the MCAP (PlaceClass.source), read back (the utime for
files written before), in the results file's rankings and in the recording's text."""

from __future__ import annotations

import io
from dataclasses import replace
from pathlib import Path

import numpy as np

from relattr_viz.conversion.options import ConvertOptions
from relattr_viz.conversion.pipeline import convert_session
from relattr_viz.grid import PlaceGrid
from relattr_viz.localization import DescriptorSet, ProtocolConfig, run_protocol
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.mcapio.writer import FrameRecord, SessionWriter
from relattr_viz.sources.nclt.session import locate_session
from relattr_viz.sources.registry import open_source
from tests.helpers.vpr import grid_places, write_folder

OPTS = ConvertOptions(workers=1)


def test_vpr_file_names_are_stored_and_read_back(tmp_path: Path) -> None:
    paths = write_folder(tmp_path / "db", grid_places(3, 2))
    out = tmp_path / "db.mcap"
    convert_session(open_source(tmp_path / "db"), out, OPTS)
    with SessionReader(out) as r:
        frames = r.frames()
        raw = [m.source for _, m in r._iter("/place_class")]
    # synthetic times follow the sorted file names
    assert list(frames.names) == sorted(p.name for p in paths)
    assert raw == list(frames.names)  # what Foxglove's raw-message panel shows


def test_nclt_frames_are_named_by_their_camera_file(tmp_path: Path, make_session) -> None:  # type: ignore[no-untyped-def]
    for tar in (False, True):
        s = make_session(n_frames=4, extra=False, tarball=tar, date=f"2012-08-0{4 + tar}")
        src = locate_session(s.root, s.date, tarball=s.tarball) if tar else locate_session(s.root, s.date)
        out = tmp_path / f"nclt{tar}.mcap"
        convert_session(src, out, OPTS)
        with SessionReader(out) as r:
            frames = r.frames()
        assert list(frames.names) == [f"Cam5/{u}.tiff" for u in frames.utime.tolist()]
        assert len(frames.names) == 4


def test_files_written_before_names_were_kept_read_as_utimes(tmp_path: Path) -> None:
    buf = io.BytesIO()
    grid = PlaceGrid(0.0, 10.0, 0.0, 10.0, 2, 2)
    w = SessionWriter(stream=buf, grid=grid, camera=None, metadata={"session": "old"})
    for k, name in enumerate(["", "b.jpg"]):
        w.add(
            FrameRecord(
                utime=1_000_000 * (k + 1),
                jpeg=b"\xff\xd8\xff\xd9",
                xyz=np.array([1.0, 1.0, 0.0]),
                quat_xyzw=np.array([0.0, 0.0, 0.0, 1.0]),
                class_id=0,
                name=name,
            )
        )
    w.finish()
    p = tmp_path / "old.mcap"  # an empty source is what a file written before names were kept holds
    p.write_bytes(buf.getvalue())
    with SessionReader(p) as r:
        assert r.frames().names == ("1000000", "b.jpg")


def _sets() -> tuple[DescriptorSet, DescriptorSet]:
    rng = np.random.default_rng(0)

    def one(n: int, tag: str) -> DescriptorSet:
        x = rng.uniform(0, 80, size=n)
        return DescriptorSet(
            utime=np.arange(n, dtype=np.int64) * 1000,
            x=x,
            y=np.zeros(n),
            classes=np.minimum((x // 20).astype(np.int32), 3),
            scores=(np.round(x / 20)[:, None] + rng.integers(0, 3, size=(n, 6))).astype(np.float32),
            names=tuple(f"{tag}/{i:03d}.jpg" for i in range(n)),
        )

    return one(40, "db"), one(30, "q")


def test_rankings_name_their_frames() -> None:
    db, q = _sets()
    cfg = ProtocolConfig(trials=1, classes=4, prototypes=4, seed=0, methods=("brs",))
    ranked = run_protocol(db, q, cfg, workers=1, rankings=3).trials[0].rankings
    assert ranked is not None
    r = ranked["brs"]
    assert list(r.query_name) == [f"q/{int(u) // 1000:03d}.jpg" for u in r.query_utime]
    assert [list(row) for row in r.top_name] == [
        [f"db/{int(u) // 1000:03d}.jpg" for u in row] for row in r.top_utime
    ]
    d = r.to_dict()
    assert d["query_name"] == list(r.query_name) and len(d["top_name"]) == len(d["top_utime"])
    # without names, rankings name frames by their utimes
    plain = run_protocol(replace(db, names=None), replace(q, names=None), cfg, workers=1, rankings=2)
    assert plain.trials[0].rankings is not None
    assert list(plain.trials[0].rankings["brs"].query_name) == [
        str(u) for u in plain.trials[0].rankings["brs"].query_utime
    ]


def test_the_queries_table_shows_the_file_names() -> None:
    from relattr_viz.localization import QueryDetail, TrialDetail
    from relattr_viz.viz.session import SessionView, short_name
    from relattr_viz.viz.text import queries_by_ap_markdown

    names = ("@0500000.00@5700000.00@31@U@@@p0@@@@@@@a|b@.jpg", "second.png")
    view = SessionView(
        name="q",
        utime=np.array([1, 2], dtype=np.int64),
        x_north=np.zeros(2),
        y_east=np.zeros(2),
        class_id=np.zeros(2, dtype=np.int32),
        jpeg=lambda rows: {},
        names=names,
    )
    qd = [
        QueryDetail(
            query_index=i,
            query_class=0,
            average_precision=ap,
            top_indices=np.array([0]),
            top_distances=np.array([1.0]),
            top_correct=np.array([True]),
            rank_matrix=np.zeros((1, 1), dtype=np.uint8),
        )
        for i, ap in enumerate((0.5, 0.25))
    ]
    md = queries_by_ap_markdown(
        PlaceGrid(0.0, 1.0, 0.0, 1.0, 1, 1), view, TrialDetail(0, "brs", (0,), (0,), tuple(qd))
    )
    lines = md.splitlines()
    assert "`second.png`" in lines[4] and "a¦b@.jpg`" in lines[5]  # worst first; a pipe cannot split a cell
    assert all(line.count("|") == lines[2].count("|") for line in lines[4:])
    assert short_name(names[0], 20) == names[0][:9] + "…" + names[0][-10:]
    assert len(short_name(names[0], 20)) == 20 and short_name("a.jpg") == "a.jpg"
