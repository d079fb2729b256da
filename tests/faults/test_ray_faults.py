"""Ray addresses: joining is bounded in time and ends in one line naming the address; ``local``
stays the embedded local-only instance; usage errors come before Ray starts (issue 21 #1, #3).

None of these cases starts a Ray cluster: an address that does not answer fails in the probe
before Ray is imported, and a bad option or output fails before that.
"""

from __future__ import annotations

import http.server
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from relattr_viz.cluster import engine
from relattr_viz.errors import ClusterError
from tests.helpers.cli import cli, one_line_error
from tests.helpers.faults import vpr_folder

pytestmark = [pytest.mark.faults, pytest.mark.usefixtures("no_ray_env")]


@pytest.fixture
def http_port() -> Iterator[int]:
    """A web server on loopback: it accepts connections but speaks no gRPC."""

    class Quiet(http.server.BaseHTTPRequestHandler):
        def log_message(self, *args: object) -> None:
            pass

    srv = http.server.HTTPServer(("127.0.0.1", 0), Quiet)
    t = threading.Thread(target=srv.serve_forever, daemon=True)
    t.start()
    try:
        yield int(srv.server_port)
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.mark.parametrize(
    ("address", "needle"),
    [
        ("127.0.0.1:1", "Connection refused"),
        ("no-such-host.invalid:6379", "the host is unknown"),
        ("127.0.0.1:99999", "port must be a number in 1..65535"),
        ("[::1]:1", "cannot join the Ray cluster at [::1]:1"),
        ("ray://127.0.0.1:1", "cannot join the Ray cluster at ray://127.0.0.1:1"),
        ("127.0.0.1:port", "port must be a number"),
    ],
)
def test_convert_many_address_that_does_not_answer_fails_fast(
    tmp_path: Path, address: str, needle: str
) -> None:
    """issue 21 #1: these hung for ever (TimedOut retries past 300 s); now one line in seconds."""
    folder = tmp_path / "db"
    vpr_folder(folder, 2)
    t0 = time.monotonic()
    r = cli("convert-many", folder, "-o", tmp_path / "out", "--no-descriptors", "--ray-address", address)
    line = one_line_error(r, needle, address)
    assert time.monotonic() - t0 < 20, line
    assert not list((tmp_path / "out").glob("*.mcap"))


def test_a_web_server_port_is_refused_within_ray_timeout(tmp_path: Path, http_port: int) -> None:
    """issue 21 #1: an HTTP server's port accepted the TCP connection and Ray retried forever."""
    folder = tmp_path / "db"
    vpr_folder(folder, 2)
    address = f"127.0.0.1:{http_port}"
    t0 = time.monotonic()
    r = cli(
        "convert-many", folder, "-o", tmp_path / "out", "--no-descriptors",
        "--ray-address", address, "--ray-timeout", "1.5",
    )  # fmt: skip
    one_line_error(r, address, "no Ray answered within 1.5 s")
    assert 1.0 < time.monotonic() - t0 < 15


def test_localize_many_address_that_does_not_answer_fails_fast(tmp_path: Path) -> None:
    """issue 21 #1 for localize-many (an MCAP that exists, so that only the address is wrong)."""
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.sources.vpr import open_vpr_folder

    mcaps = []
    for name in ("db", "q"):
        vpr_folder(tmp_path / name, 4)
        mcaps.append(tmp_path / f"{name}.mcap")
        convert_session(open_vpr_folder(tmp_path / name), mcaps[-1], ConvertOptions(workers=1))
    t0 = time.monotonic()
    r = cli("localize-many", *mcaps, "-o", tmp_path / "m.json", "--ray-address", "127.0.0.1:1")
    one_line_error(r, "127.0.0.1:1")
    assert time.monotonic() - t0 < 20
    assert not (tmp_path / "m.json").exists()


@pytest.mark.parametrize("value", ["0", "-1", "nan", "1e9"])
def test_ray_timeout_out_of_range_is_a_usage_error(tmp_path: Path, value: str) -> None:
    folder = tmp_path / "db"
    vpr_folder(folder, 2)
    r = cli(
        "convert-many", folder, "-o", tmp_path / "out", "--ray-address", "127.0.0.1:1", "--ray-timeout", value
    )
    one_line_error(r, "--ray-timeout must be in")


def test_probe_is_bounded_for_an_address_that_never_answers() -> None:
    """A TEST-NET address (RFC 5737, routed nowhere): the probe gives up after its timeout."""
    t0 = time.monotonic()
    with pytest.raises(ClusterError, match=r"192\.0\.2\.1:6379"):
        engine.check_reachable("192.0.2.1:6379", timeout_s=1.0)
    assert time.monotonic() - t0 < 5


@pytest.mark.parametrize("address", ["local", "LOCAL", " local ", "", None])
def test_local_names_the_embedded_instance(address: str | None) -> None:
    """issue 21 #3: ``--ray-address local`` left the local-only mode (every interface, a token
    under ~/.ray); it now means the embedded instance, as no address does."""
    assert engine.is_local(address)


@pytest.mark.parametrize(
    ("address", "loopback"),
    [
        ("0.0.0.0:6379", True),
        ("[::]:6379", True),
        ("[::ffff:127.0.0.1]:6379", True),
        ("localhost.:6379", True),
        ("ray://LOCALHOST:10001", True),
        ("127.0.0.2:1", True),
        ("192.0.2.1:6379", False),
        ("auto", False),
    ],
)
def test_addresses_that_name_this_machine_keep_the_local_only_mode(address: str, loopback: bool) -> None:
    assert engine.is_loopback(address) is loopback
    assert not engine.is_local(address)


def test_output_on_a_regular_file_is_a_usage_error_before_ray(tmp_path: Path) -> None:
    """issue 21 (smaller): -o on a regular file started Ray (9 s) and exited 1."""
    folder = tmp_path / "db"
    vpr_folder(folder, 2)
    target = tmp_path / "file"
    target.write_bytes(b"keep")
    t0 = time.monotonic()
    r = cli("convert-many", folder, "-o", target, "--no-descriptors")
    one_line_error(r, "is not a folder")
    assert time.monotonic() - t0 < 5
    assert target.read_bytes() == b"keep"


def test_output_that_cannot_be_created_is_a_usage_error_before_ray(tmp_path: Path) -> None:
    """issue 21 (smaller): an output folder on a file system that refuses it (here /proc)."""
    folder = tmp_path / "db"
    vpr_folder(folder, 2)
    t0 = time.monotonic()
    r = cli("convert-many", folder, "-o", "/proc/relattr-viz-out", "--no-descriptors")
    one_line_error(r, "/proc/relattr-viz-out", "cannot create the output folder")
    assert time.monotonic() - t0 < 5


@pytest.mark.parametrize("which", ["results", "rrd", "fit"])
def test_localize_many_never_writes_over_an_input(tmp_path: Path, which: str) -> None:
    """issue 28 (found beside #2): localize-many compared its outputs with no input, so ``-o`` (or
    ``--rrd``) on one of its sessions, with --force, would have replaced it after the run. Refused
    in one line before Ray starts, the session unchanged."""
    from relattr_viz.conversion.options import ConvertOptions
    from relattr_viz.conversion.pipeline import convert_session
    from relattr_viz.sources.vpr import open_vpr_folder

    mcaps = []
    for name in ("db", "q", "fit"):
        vpr_folder(tmp_path / name, 4)
        mcaps.append(tmp_path / f"{name}.mcap")
        convert_session(open_vpr_folder(tmp_path / name), mcaps[-1], ConvertOptions(workers=1))
    before = [m.read_bytes() for m in mcaps]
    target = {"results": mcaps[0], "rrd": tmp_path / "q.rrd", "fit": mcaps[2]}[which]
    if which == "rrd":  # a session given under a .rrd name
        mcaps[1].rename(target)
        mcaps[1] = target
    args = ["localize-many", mcaps[0], mcaps[1], "--force", "--ray-address", "127.0.0.1:1"]
    if which == "rrd":
        args += ["-o", tmp_path / "m.json", "--rrd", target]
    elif which == "fit":
        args += ["-o", target, "--fit-session", mcaps[2]]
    else:
        args += ["-o", target]
    r = cli(*args)
    one_line_error(r, str(target), "an input is never replaced")
    assert [m.read_bytes() for m in mcaps] == before
