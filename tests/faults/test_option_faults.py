"""Options that expand or list (issue 28 #10 and its smaller items): every number list of every
command read by one parser (relattr_viz/limits.py ``number_list``: ASCII digits only, no empty
item, each number once, bounded before a range is expanded), short messages, and the frontier's
and convert-many's output checks made before any work, leaving no folder behind."""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

import pytest

from tests.helpers.cli import bounded_cli, cli, one_line_error, sole_error, sole_error_line
from tests.helpers.faults import snapshot, vpr_folder

pytestmark = [pytest.mark.faults, pytest.mark.usefixtures("no_ray_env")]

HUGE = "9" * 5000  # past Python's 4300-digit limit of int()


# -- 10. ranges bounded before they expand ---------------------------------------------------------


@pytest.mark.parametrize(
    ("option", "value"),
    [
        ("--prototype-range", "2-2000000000"),  # issue 28 #10: 10.9 GB RSS in 40 s
        ("--prototype-range", "2-99999999999999"),  # issue 28 #10: a bare MemoryError
        ("--code-bytes", "1-2000000000"),  # mine: the same expansion in the other option
    ],
)
def test_a_huge_range_is_refused_before_it_expands(tmp_path: Path, option: str, value: str) -> None:
    out = tmp_path / "front"
    t0 = time.monotonic()
    p = bounded_cli(
        ["frontier", "db.mcap", "q.mcap", "-o", str(out), option, value], memory_gib=3, timeout=90
    )
    sole_error(p, option, value, "is outside 1..")
    assert time.monotonic() - t0 < 60
    assert not out.exists()


def test_a_range_error_is_one_short_line(tmp_path: Path) -> None:
    """issue 28 (smaller): ``--prototype-range 2-100000`` printed all 100,000 numbers."""
    line = sole_error_line(
        cli("frontier", "a.mcap", "b.mcap", "-o", tmp_path / "f", "--prototype-range", "2-100000")
    )
    assert "--prototype-range" in line and len(line) < 300, line


def test_a_backwards_range_says_so(tmp_path: Path) -> None:
    """mine: ``15-2`` was read as no numbers at all ("got []")."""
    r = cli("frontier", "a.mcap", "b.mcap", "-o", tmp_path / "f", "--prototype-range", "15-2")
    sole_error_line(r, "--prototype-range", "'15-2' runs backwards")


# -- one parser for every command's number lists (smaller) -------------------------------------------


@pytest.mark.parametrize(
    ("command", "option", "value", "needle"),
    [
        ("fit-codes", "--bytes", "3,,27", "holds an empty item"),
        ("fit-codes", "--bytes", " ", "holds an empty item"),  # was taken as the default
        ("frontier", "--code-bytes", ",", "holds an empty item"),
        ("frontier", "--code-bytes", "1,,2", "holds an empty item"),
        ("fit-codes", "--bytes", "３", "not a number in ASCII digits"),
        ("frontier", "--code-bytes", "３", "not a number or a range in ASCII digits"),
        ("frontier", "--prototype-range", "２-３", "not a number or a range in ASCII digits"),
    ],
)
def test_number_lists_are_read_alike_by_every_command(
    tmp_path: Path, command: str, option: str, value: str, needle: str
) -> None:
    """issue 28 (smaller): localize refused ``--methods brs,,rrs``, while these were accepted."""
    out = tmp_path / "out"
    where = ["--model", tmp_path / "m.safetensors", "--osr", tmp_path, "-o", out / "x.safetensors"]
    args = where if command == "fit-codes" else ["a.mcap", "b.mcap", "-o", out]
    sole_error_line(cli(command, *args, option, value), option, needle)
    assert not out.exists()


@pytest.mark.parametrize(
    ("value", "needle"),
    [
        (HUGE, "is outside 1..64"),  # mine: the 5,000 digits were printed back whole
        ("3,3", "lists 3 twice"),  # mine: fit-codes took it, frontier refused it
    ],
)
def test_fit_codes_bytes_are_read_as_the_frontier_reads_its_sizes(
    tmp_path: Path, value: str, needle: str
) -> None:
    out = tmp_path / "x.safetensors"
    r = cli(
        "fit-codes", "--model", tmp_path / "m.safetensors", "--osr", tmp_path, "-o", out, "--bytes", value
    )
    line = sole_error_line(r, "--bytes", needle)
    assert len(line) < 300, len(line)
    assert not out.exists()


@pytest.mark.parametrize(
    ("option", "value", "needle"),
    [
        ("--grid-cells", "３x３", "must be COLSxROWS"),  # mine: full-width digits made a 3 x 3 grid
        ("--grid-cells", f"{HUGE}x1", "at most 10000 a side"),  # mine: a ValueError traceback
        ("--grid-bounds", "０,２０,０,２０", "must be four numbers"),  # mine: float() read them
    ],
)
def test_grid_options_take_ascii_numbers_only(tmp_path: Path, option: str, value: str, needle: str) -> None:
    folder = tmp_path / "imgs"
    vpr_folder(folder, 4)
    out = tmp_path / "x.mcap"
    r = cli("convert", folder, "-o", out, "--workers", 1, "--no-descriptors", option, value)
    line = sole_error_line(r, option, needle)
    assert len(line) < 300, len(line)
    assert not out.exists()


# -- method names (smaller) ---------------------------------------------------------------------------


def test_a_sized_code_out_of_range_names_the_form_and_its_range(tmp_path: Path) -> None:
    """issue 28 (smaller): ``pq-1000000B-map`` was an "unknown method" whose list never named the
    sized ``<scheme>-<b>B-<fit>`` form or its range."""
    r = cli("localize", "a.mcap", "b.mcap", "--methods", "pq-1000000B-map", "-o", tmp_path / "r.json")
    sole_error_line(r, "pq-1000000B-map", "<pca-sign|itq|pq>-<b>B-<map|osr|session>", "1..64", "not 1000000")


def test_many_unknown_methods_give_a_short_line(tmp_path: Path) -> None:
    """mine: a thousand unknown names were all printed back."""
    names = ",".join(f"m{i}" for i in range(1000))
    r = cli("localize", "a.mcap", "b.mcap", "--methods", names, "-o", tmp_path / "r.json")
    line = sole_error_line(r, "unknown method(s) m0, m1, m2 and 997 more", "<b>B-")
    assert len(line) < 1000, len(line)


# -- the frontier's order, convert-many's folder (smaller) ---------------------------------------------

_PROBE = """
import sys
from relattr_viz.cli import app
try:
    app(sys.argv[1:])
except SystemExit:
    pass
print("torch imported" if "torch" in sys.modules else "torch not imported")
"""


def test_the_frontier_checks_its_outputs_before_loading_anything(tmp_path: Path) -> None:
    """issue 28 (smaller): the output-is-input check came after 5 to 8 s of loading (torch)."""
    out = tmp_path / "out"
    out.mkdir()
    model = out / "frontier.json"  # an input where the frontier would write its JSON
    model.write_bytes(b"not read")
    args = ["frontier", "a.mcap", "b.mcap", "-o", str(out), "--model", str(model)]
    p = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True, text=True, timeout=120)
    assert "is the model file" in p.stderr, p.stderr
    assert p.stdout.strip().endswith("torch not imported"), p.stdout
    assert model.read_bytes() == b"not read"


_SIGNALLED = """
import signal, sys
import relattr_viz.runs.sessions as sessions
how = sys.argv[1]
def load(*args, **kwargs):
    if how == "error":
        raise sessions.McapFormatError("cannot be read (a test)", args[0])
    signal.raise_signal(getattr(signal, how))
sessions.load_session = load
from relattr_viz.cli import main
sys.argv = ["relattr-viz", *sys.argv[2:]]
main()
"""


@pytest.mark.parametrize(("how", "code"), [("SIGINT", 130), ("SIGTERM", 143), ("error", 2)])
def test_a_frontier_that_wrote_nothing_leaves_no_folder(tmp_path: Path, how: str, code: int) -> None:
    """issue 28 (smaller): SIGINT or SIGTERM while loading left the empty output folder."""
    out = tmp_path / "new" / "front"
    args = ["frontier", "a.mcap", "b.mcap", "-o", str(out), "--no-figure"]
    p = subprocess.run(
        [sys.executable, "-c", _SIGNALLED, how, *args], capture_output=True, text=True, timeout=120
    )
    assert p.returncode == code, p.stderr
    assert "Traceback" not in p.stderr, p.stderr
    assert not (tmp_path / "new").exists()  # the signal is raised by the process itself, at the load


def test_convert_many_makes_no_folder_inside_an_input_it_refuses(tmp_path: Path) -> None:
    """issue 28 (smaller): ``convert-many A B -o B/out`` was refused only after making B/out."""
    a, b = tmp_path / "A", tmp_path / "B"
    vpr_folder(a, 3)
    vpr_folder(b, 3)
    before = snapshot(a, b)
    r = cli("convert-many", a, b, "-o", b / "out", "--no-descriptors")
    one_line_error(r, "lies inside the VPR image folder")
    assert not (b / "out").exists()
    assert snapshot(a, b) == before
