"""localize on files that change under it, results files of bounded size, and its options
(issue 21 #6, #7 and smaller items). The sessions are the suite's shared converted sample."""

from __future__ import annotations

import hashlib
import os
import pickle
import shutil
import socket
import time
from pathlib import Path

import numpy as np
import pytest

from relattr_viz import limits
from relattr_viz.errors import ConfigError, McapFormatError
from relattr_viz.localization import DescriptorSet, ProtocolConfig
from relattr_viz.localization.sampling import sample_trials
from relattr_viz.mcapio.reader import SessionReader
from relattr_viz.runs.sessions import load_session
from tests.conftest import ConvertedSample
from tests.helpers.cli import cli, one_line_error

pytestmark = pytest.mark.faults


def _copy(src: Path, dest: Path) -> Path:
    shutil.copyfile(src, dest)
    return dest


# -- a session is read once and held (#6) ------------------------------------------------------------


def test_a_database_replaced_after_loading_is_not_read(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """issue 21 #6: the scores came from the old file and the recording's images from the new one."""
    db = _copy(converted_sample.database, tmp_path / "db.mcap")
    old_sha = hashlib.sha256(db.read_bytes()).hexdigest()
    loaded = load_session(db)
    rows = [0, 5, 17]
    with SessionReader(converted_sample.database) as r:
        ut = loaded.descriptors.utime
        expected = {int(u): j for u, j in r.images([int(ut[k]) for k in rows])}
    _copy(converted_sample.queries, tmp_path / "other.mcap").replace(db)  # another session at the path
    got = loaded.jpeg(rows)
    assert {k: got[k] for k in rows} == {k: expected[int(ut[k])] for k in rows}
    assert loaded.sha256 == old_sha
    assert np.isfinite(loaded.latlon()).any() or loaded.latlon().shape[0] == len(ut)


def test_a_sent_session_finds_a_replaced_file_and_says_so(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """A LoadedSession sent to another process (pickled, as Ray does) holds no open file: reading
    by path then refuses a file that is no longer the one it read."""
    db = _copy(converted_sample.database, tmp_path / "db.mcap")
    sent = pickle.loads(pickle.dumps(load_session(db)))
    assert sent.jpeg([0])  # the same file: read by path
    _copy(converted_sample.queries, tmp_path / "other.mcap").replace(db)
    with pytest.raises(McapFormatError, match="was replaced or changed since this run read it"):
        sent.jpeg([0])


def test_a_session_rewritten_in_place_is_caught_by_path(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    db = _copy(converted_sample.database, tmp_path / "db.mcap")
    sent = pickle.loads(pickle.dumps(load_session(db)))
    st = db.stat()
    os.utime(db, ns=(st.st_atime_ns, st.st_mtime_ns + 2_000_000_000))
    with pytest.raises(McapFormatError, match="replaced or changed"):
        sent.latlon()


def test_localize_rrd_with_the_database_replaced_meanwhile_uses_the_file_it_read(
    converted_sample: ConvertedSample, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The whole command: the database is swapped for the query session right after loading; the
    results name the sha256 of the file that was read, and the recording is written from it."""
    import relattr_viz.runs.sessions as loc

    db = _copy(converted_sample.database, tmp_path / "db.mcap")
    old_sha = hashlib.sha256(db.read_bytes()).hexdigest()
    real = loc.load_session
    swapped: list[Path] = []

    def load_then_swap(path: Path) -> object:
        loaded = real(path)
        if Path(path) == db and not swapped:
            _copy(converted_sample.queries, tmp_path / "other.mcap").replace(db)
            swapped.append(db)
        return loaded

    monkeypatch.setattr(loc, "load_session", load_then_swap)
    res, rrd = tmp_path / "r.json", tmp_path / "r.rrd"
    r = cli("localize", db, converted_sample.queries, "--trials", 1, "-o", res, "--rrd", rrd)
    assert r.exit_code == 0, r.output
    assert swapped
    import json

    data = json.loads(res.read_text())
    assert data["inputs"]["database"]["sha256"] == old_sha
    assert rrd.stat().st_size > 0


# -- results files of bounded size (#7) -------------------------------------------------------------


def test_save_rankings_over_the_bound_is_refused_before_any_trial(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """issue 21 #7: 1,000 trials on SPED wrote 428 MB at 3.2 GB; now refused, naming the bound
    (here 1,000 trials x 10 methods x the queries x 20 is over 2,000,000)."""
    res = tmp_path / "r.json"
    t0 = time.monotonic()
    r = cli(
        "localize",
        converted_sample.database,
        converted_sample.queries,
        "--trials",
        1_000,
        "--save-rankings",
        "-o",
        res,
    )
    bound = f"{getattr(limits, 'MAX_SAVED_MATCHES', 0):,}"
    line = one_line_error(r, "--save-rankings would keep", bound, "--trials")
    assert time.monotonic() - t0 < 30, line
    assert not res.exists()


def test_save_rankings_under_the_bound_writes(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    res = tmp_path / "r.json"
    r = cli(
        "localize",
        converted_sample.database,
        converted_sample.queries,
        "--trials",
        2,
        "--methods",
        "brs",
        "--save-rankings",
        "-o",
        res,
    )
    assert r.exit_code == 0, r.output
    import json

    trials = json.loads(res.read_text())["trials"]
    assert all("rankings" in t for t in trials)


# -- options (smaller) -------------------------------------------------------------------------------


@pytest.mark.parametrize("methods", [",", "brs,,rrs", " , ", "brs,"])
def test_methods_naming_nothing_is_a_usage_error(converted_sample: ConvertedSample, methods: str) -> None:
    """issue 21 (smaller): ``--methods ,`` silently ran every method."""
    r = cli(
        "localize", converted_sample.database, converted_sample.queries, "--trials", 1, "--methods", methods
    )
    assert r.exit_code == 2, r.output
    assert "--methods" in r.stderr and "empty name" in r.stderr


@pytest.mark.parametrize(
    ("args", "needle"),
    [(["--classes", 0], "--classes must be >= 1"), (["--prototypes", 0], "--prototypes must be >= 1")],
)
def test_messages_name_the_flag_not_the_field(
    converted_sample: ConvertedSample, args: list[object], needle: str
) -> None:
    """issue 21 (smaller): messages said ``trials must be ...``, ``top_k must be ...``."""
    r = cli("localize", converted_sample.database, converted_sample.queries, *args)
    one_line_error(r, needle)


def test_every_query_outside_the_grid_says_so() -> None:
    """issue 21 (smaller): the message was only "only 0 cells hold both ..."."""
    n = 20
    db = DescriptorSet(
        utime=np.arange(n, dtype=np.int64), x=np.zeros(n), y=np.zeros(n),
        classes=np.arange(n, dtype=np.int32) % 10, scores=np.zeros((n, 3), np.float32),
    )  # fmt: skip
    q = DescriptorSet(
        utime=np.arange(n, dtype=np.int64), x=np.zeros(n), y=np.zeros(n),
        classes=np.full(n, -1, np.int32), scores=np.zeros((n, 3), np.float32),
    )  # fmt: skip
    with pytest.raises(
        ConfigError, match=r"every one of the 20 query images lies outside the place grid.*--grid-from"
    ):
        sample_trials(db, q, ProtocolConfig(trials=1, classes=2, prototypes=2))


def test_connect_to_a_dead_viewer_fails_in_seconds(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """issue 21 (smaller): ``--connect rerun+http://127.0.0.1:1/proxy`` took 47 s and printed two
    coloured Rust ERROR lines; it is now refused before the run."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # closed once the block ends: nothing listens
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    t0 = time.monotonic()
    r = cli(
        "localize",
        converted_sample.database,
        converted_sample.queries,
        "--trials",
        1,
        "--connect",
        url,
        "-o",
        tmp_path / "r.json",
    )
    one_line_error(r, url, "no Rerun viewer")
    assert time.monotonic() - t0 < 15
    assert "ERROR" not in r.stderr.replace("error:", "")
    assert not (tmp_path / "r.json").exists()


# -- a pair's sessions checked against their own metadata (issue 28, smaller) -------------------------


def _rewritten(
    src: Path, dest: Path, options: dict[str, object] | None = None, class_id: int | None = None
) -> Path:
    """A copy of a converted session with its metadata's ``options`` updated, and (``class_id``)
    every frame's place class replaced."""
    from relattr_viz.mcapio.writer import FrameRecord, SessionWriter

    with SessionReader(src) as r:
        info, frames, desc = r.descriptor_info(), r.frames(), r.descriptors()
        jpegs = dict(r.images())
        md = dict(r.info.metadata)
        grid = r.info.grid
    md["options"] = {**md["options"], **(options or {})}
    with dest.open("wb") as fh:
        w = SessionWriter(stream=fh, grid=grid, camera=5, metadata=md, descriptors=info)
        for i, u in enumerate(frames.utime):
            w.add(
                FrameRecord(
                    utime=int(u),
                    jpeg=jpegs[int(u)],
                    xyz=frames.xyz[i],
                    quat_xyzw=frames.quat_xyzw[i],
                    class_id=int(frames.class_id[i]) if class_id is None else class_id,
                    scores=desc.scores[i],
                    absolute=desc.absolute[i],
                    feature=desc.features[i],
                )
            )
        w.finish()
    return dest


def test_sessions_converted_at_two_image_scales_are_refused(
    converted_sample: ConvertedSample, tmp_path: Path
) -> None:
    """issue 28 (smaller): sessions at scales 0.5 and 1.0 were compared without a word, though both
    files record their scale."""
    half = _rewritten(converted_sample.queries, tmp_path / "half.mcap", options={"scale": 0.5})
    out = tmp_path / "r.json"
    r = cli("localize", converted_sample.database, half, "--trials", 1, "-o", out)
    one_line_error(r, str(half), "converted at image scale 0.5 and the database", "at 1;", "--scale")
    assert not out.exists()


def test_a_class_beyond_the_grid_is_named(converted_sample: ConvertedSample, tmp_path: Path) -> None:
    """issue 28 (smaller): a class id out of the grid was reported as "only 0 cells hold ..."."""
    bad = _rewritten(converted_sample.database, tmp_path / "bad.mcap", class_id=500)
    out = tmp_path / "r.json"
    r = cli("localize", bad, converted_sample.queries, "--trials", 1, "-o", out)
    one_line_error(r, str(bad), "has place class 500, which is not a cell of the session's 10 x 10 grid")
    assert not out.exists()
