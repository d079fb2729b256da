"""The Ray engine: an embedded local instance by default, or an existing cluster by address.

Ray (the extra ``relattr-viz[cluster]``) is imported here, on first use only. A local instance runs
in Ray's local-only mode, the mode it uses on macOS and Windows: every socket it opens listens on
127.0.0.1, there is no dashboard and no usage report, and its session token lives in this
process's environment (nothing is written to the home folder). Joining a cluster
(``--ray-address`` or ``RAY_ADDRESS``) is the user's explicit choice: a loopback address keeps the
local-only mode, any other address is joined as Ray joins it, with the token the user set up
(``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``). The address ``local`` (any case) is the
embedded local instance, as no address is.

Joining is bounded in time: before ``ray.init`` the address must answer a gRPC handshake within
``timeout_s`` (:data:`DEFAULT_CONNECT_TIMEOUT_S`), else a ClusterError names it, so that an address
where no Ray listens (a closed port, an unresolvable host, a web server) fails in seconds instead of
retrying forever. A local instance keeps its session files in a private folder (mode 0700) that is
removed when it ends.

Signals (issue 33). Ray installs handlers of its own in ``ray.init`` (a Python SIGTERM handler that
exits 15, and absl's C++ failure handler, which prints a crash dump and exits 1) and leaves SIGTERM
at its default action after ``ray.shutdown``. So that the caller's handlers (the CLI's, which
unwind and exit 143/130/129) are the only ones that ever act: Ray is imported with
``RAY_DISABLE_FAILURE_SIGNAL_HANDLER=1`` for this process only (its child processes keep their
crash dumps), and starting, joining and stopping run under a :class:`~relattr_viz.signals.SignalHold`,
which records a signal that lands there and delivers it once Ray is up (so the block's cleanup
stops it) or down.
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import secrets
import shutil
import socket
import sys
import tempfile
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from types import ModuleType
from typing import Any

from relattr_viz.errors import ClusterError, ConfigError, option_flag
from relattr_viz.signals import SignalHold

__all__ = [
    "DEFAULT_CONNECT_TIMEOUT_S",
    "ClusterInfo",
    "NodeInfo",
    "RayOptions",
    "check_reachable",
    "import_ray",
    "is_local",
    "is_loopback",
    "ray_cluster",
    "stop_tasks",
]

#: Ray's local-only mode: it then binds and advertises 127.0.0.1 instead of the machine's address
LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
_TOKEN_VARS = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")
#: how long joining a cluster may take before the address counts as not answering (seconds)
DEFAULT_CONNECT_TIMEOUT_S = 30.0
MAX_CONNECT_TIMEOUT_S = 3600.0
#: read once, when Ray is imported: absl's crash-dump handler stays out of this (the driver) process
_NO_FAILURE_HANDLER = "RAY_DISABLE_FAILURE_SIGNAL_HANDLER"


@dataclass(frozen=True)
class NodeInfo:
    """One alive node of the cluster and its logical resources."""

    node_id: str
    address: str
    cpus: float
    gpus: float


@dataclass(frozen=True)
class ClusterInfo:
    """What the runner needs to know of the cluster it runs on."""

    address: str | None  # None: the embedded local instance
    nodes: tuple[NodeInfo, ...]

    @property
    def cpus(self) -> float:
        return sum(n.cpus for n in self.nodes)

    @property
    def gpus(self) -> float:
        return sum(n.gpus for n in self.nodes)

    def describe(self) -> str:
        where = "local Ray instance" if self.address is None else f"Ray cluster at {self.address}"
        gpus = f", {self.gpus:g} GPUs" if self.gpus else ""
        return f"{where}: {len(self.nodes)} node(s), {self.cpus:g} CPUs{gpus}"


def is_local(address: str | None) -> bool:
    """Whether ``address`` asks for the embedded local instance: none, blank, or ``local``."""
    return address is None or address.strip().lower() in ("", "local")


def _host_port(address: str) -> tuple[str, str | None]:
    """The host and port text of ``host:port``, ``ray://host:port`` or ``[v6]:port``."""
    host = address.strip()
    if "://" in host:
        host = host.split("://", 1)[1]
    host = host.split("/", 1)[0]
    port: str | None = None
    if host.startswith("["):
        inner, _, rest = host[1:].partition("]")
        host, port = inner, rest[1:] if rest.startswith(":") else None
    elif host.count(":") == 1:
        host, port = host.split(":", 1)
    return host, port


def is_loopback(address: str) -> bool:
    """Whether a Ray address (``host:port``, ``ray://host:port``, ``[::1]:port``) is this machine's
    loopback interface (or ``0.0.0.0``/``::``, which name this machine too)."""
    host, _ = _host_port(address)
    if host.lower().rstrip(".") == "localhost":
        return True
    try:
        ip = ipaddress.ip_address(host)
    except ValueError:
        return False
    mapped = getattr(ip, "ipv4_mapped", None)
    if mapped is not None:
        ip = mapped
    return bool(ip.is_loopback or ip.is_unspecified)


def check_reachable(address: str, timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S) -> None:
    """ClusterError naming ``address`` unless a gRPC server (Ray's GCS, or a Ray Client server for
    ``ray://``) answers there within ``timeout_s`` seconds. ``auto`` (Ray finds a running local
    cluster itself) is not probed."""
    if address.strip().lower() == "auto":
        return
    what = f"cannot join the Ray cluster at {address}"
    host, port_text = _host_port(address)
    if not host:
        raise ClusterError(f"{what}: the address names no host (give HOST:PORT)")
    port_text = port_text or ("10001" if address.strip().startswith("ray://") else "6379")
    if not (port_text.isascii() and port_text.isdigit()) or not 0 < int(port_text) < 65536:
        raise ClusterError(f"{what}: the port must be a number in 1..65535, got {port_text!r}")
    port = int(port_text)
    deadline = time.monotonic() + timeout_s
    try:
        with socket.create_connection((host, port), timeout=timeout_s):
            pass
    except socket.gaierror as exc:
        raise ClusterError(f"{what}: the host is unknown ({exc.strerror or exc})") from None
    except TimeoutError:
        raise ClusterError(
            f"{what}: no answer within {timeout_s:g} s ({option_flag('ray_timeout')})"
        ) from None
    except OSError as exc:
        raise ClusterError(f"{what}: {exc.strerror or exc} (is Ray running there?)") from None
    import grpc  # type: ignore[import-untyped]  # Ray's own dependency

    target = f"[{host}]:{port}" if ":" in host else f"{host}:{port}"
    channel = grpc.insecure_channel(target)
    try:
        grpc.channel_ready_future(channel).result(timeout=max(0.1, deadline - time.monotonic()))
    except grpc.FutureTimeoutError:
        raise ClusterError(
            f"{what}: something listens there, but no Ray answered within {timeout_s:g} s "
            f"({option_flag('ray_timeout')}); is it Ray's GCS port?"
        ) from None
    finally:
        channel.close()


def import_ray() -> ModuleType:
    """The ``ray`` module, or a ConfigError that says how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise ConfigError(
            f"this command needs Ray ({exc}); install it with: pip install 'relattr-viz[cluster]'"
        ) from None
    return ray


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0] if text else ''}".rstrip(": ")


def _cluster_info(ray: ModuleType, address: str | None) -> ClusterInfo:
    nodes = []
    for n in ray.nodes():
        if not n.get("Alive"):
            continue
        res = n.get("Resources", {})
        nodes.append(
            NodeInfo(
                node_id=str(n["NodeID"]),
                address=str(n.get("NodeManagerAddress", "")),
                cpus=float(res.get("CPU", 0.0)),
                gpus=float(res.get("GPU", 0.0)),
            )
        )
    return ClusterInfo(address=address, nodes=tuple(nodes))


def _checked(address: str | None, timeout_s: float, num_cpus: int | None) -> str | None:
    """The address to join (None: a local instance), after checking ``timeout_s`` and ``num_cpus``."""
    if not 0 < timeout_s <= MAX_CONNECT_TIMEOUT_S:
        raise ConfigError(
            f"must be in (0, {MAX_CONNECT_TIMEOUT_S:g}] seconds, got {timeout_s}", option="ray_timeout"
        )
    address = None if is_local(address) else address
    if address is not None and num_cpus is not None:
        raise ConfigError("applies to a local Ray instance, not to joining a cluster", option="num_cpus")
    if num_cpus is not None and num_cpus < 1:
        raise ConfigError(f"must be >= 1, got {num_cpus}", option="num_cpus")
    return address


@contextlib.contextmanager
def ray_cluster(
    address: str | None = None,
    *,
    num_cpus: int | None = None,
    timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
) -> Iterator[ClusterInfo]:
    """Connect this process to Ray for the duration of the block, and disconnect after.

    ``address`` None starts an embedded local instance with ``num_cpus`` (default: all cores) that
    ends with the block. Sets, in this process's environment and for the block only,
    ``RAY_USAGE_STATS_ENABLED=0``, the local-only mode for a local instance or a loopback address,
    and a random ``RAY_AUTH_TOKEN`` for a local instance when no token is set. When Ray is already
    initialised in this process (a caller that manages Ray itself), that connection is used as is.
    Joining ``address`` fails with a ClusterError when it does not answer within ``timeout_s``.
    """
    address = _checked(address, timeout_s, num_cpus)
    if "ray" in sys.modules and sys.modules["ray"].is_initialized():
        yield _cluster_info(sys.modules["ray"], address)
        return
    if address is not None:
        check_reachable(address, timeout_s)
    local = address is None or is_loopback(address)
    with _ray_environment(local, token=address is None):
        ray = _import_driver_ray()
        _check_local_only(local)
        hold = SignalHold()  # Ray starts and stops with the caller's signals held
        temp_dir: str | None = None
        try:
            temp_dir = _session_dir() if address is None else None
            _init(ray, address, num_cpus, temp_dir)
            hold.release()  # a signal that came while Ray started is raised here, inside the try
            yield _cluster_info(ray, address)
        finally:
            hold.hold()
            try:
                ray.shutdown()
                if temp_dir is not None:
                    _remove_session_dir(temp_dir)
            finally:
                hold.release()


@contextlib.contextmanager
def _ray_environment(local: bool, *, token: bool) -> Iterator[None]:
    """For the block: ``RAY_USAGE_STATS_ENABLED=0``, the local-only mode when ``local``, and with
    ``token`` a random ``RAY_AUTH_TOKEN`` when no token is set; the environment is restored after."""
    env = {"RAY_USAGE_STATS_ENABLED": "0"}
    if local:
        env[LOCAL_ONLY] = "0"
    if token and not any(os.environ.get(k) for k in _TOKEN_VARS):
        env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def _check_local_only(local: bool) -> None:
    """ClusterError when a local run would not be in the local-only mode: Ray reads it on import."""
    from ray._private import ray_constants

    if local and ray_constants.ENABLE_RAY_CLUSTER:
        raise ClusterError(
            "Ray was imported in this process before its local-only mode could be set, so it "
            f"would listen on the network; set {LOCAL_ONLY}=0 before Ray is first imported"
        )


def _import_driver_ray() -> ModuleType:
    """``ray``, imported with absl's failure-signal handler off in this process: the variable is
    set for the import only, so the processes Ray starts later keep their crash dumps. When Ray was
    imported before, its choice stands (the hold still keeps the caller's handlers in place)."""
    saved = os.environ.get(_NO_FAILURE_HANDLER)
    os.environ[_NO_FAILURE_HANDLER] = "1"
    try:
        return import_ray()
    finally:
        if saved is None:
            os.environ.pop(_NO_FAILURE_HANDLER, None)
        else:
            os.environ[_NO_FAILURE_HANDLER] = saved


#: how long a local instance's folder may take to empty after ``ray.shutdown`` (its processes may
#: still be writing their last logs on a busy machine)
SESSION_DIR_WAIT_S = 15.0


def _remove_session_dir(path: str, wait_s: float = SESSION_DIR_WAIT_S) -> None:
    """Remove a local instance's folder. ``ray.shutdown`` returns before every Ray process has
    exited, and one still closing writes into the folder while it is removed (seen under load:
    the folder was left behind), so the removal is repeated until the folder is gone or
    ``wait_s`` has passed."""
    deadline = time.monotonic() + wait_s
    while True:
        shutil.rmtree(path, ignore_errors=True)
        if not os.path.lexists(path) or time.monotonic() >= deadline:
            return
        time.sleep(0.1)


def _session_dir() -> str:
    """A local instance's private session folder (short: Ray's sockets live there)."""
    return tempfile.mkdtemp(prefix="rv-ray-", dir="/tmp")


def _init(ray: ModuleType, address: str | None, num_cpus: int | None, temp_dir: str | None) -> None:
    """``ray.init``: a local instance in ``temp_dir`` (``address`` None), else join ``address``;
    a ClusterError when it cannot."""
    kwargs: dict[str, object] = {"log_to_driver": False, "logging_level": logging.WARNING}
    if address is None:
        kwargs.update(address="local", num_cpus=num_cpus, include_dashboard=False, _temp_dir=temp_dir)
    else:
        kwargs.update(address=address)
    try:
        ray.init(**kwargs)
    except (ConnectionError, RuntimeError, ValueError, TimeoutError, OSError) as exc:
        what = "start a local Ray instance" if address is None else f"join the Ray cluster at {address}"
        raise ClusterError(f"cannot {what} ({_first_line(exc)})") from exc


#: seconds the tasks of an interrupted run on a cluster get to end after they were told to stop
#: (a busy worker can take seconds to unwind); the rest end when the driver disconnects
CLUSTER_STOP_WAIT_S = 30.0


def stop_tasks(ray: ModuleType, board: Any, refs: Sequence[Any], wait_s: float = CLUSTER_STOP_WAIT_S) -> None:
    """Tell the started tasks ``refs`` of an interrupted run to stop, through their progress
    ``board`` (an actor with a ``stop`` method that their progress calls read; see
    :mod:`relattr_viz.cluster.board`), and wait up to ``wait_s`` seconds for them to end.

    Tasks are never cancelled through Ray: ``ray.cancel`` of a task whose reply is already on
    its way aborts Ray 2.61's driver ("Check failed: ... Tried to complete task that was not
    pending", exit 1), forced or gentle; the repeat series of issue 33 caught both. A task that
    does not stop in time ends when the driver disconnects (Ray ends a finished job's workers)."""
    refs = list(refs)
    with contextlib.suppress(Exception):
        board.stop.remote()
    if refs:
        with contextlib.suppress(Exception):
            ray.wait(refs, num_returns=len(refs), timeout=wait_s)


@dataclass(frozen=True)
class RayOptions:
    """Where the work runs: an existing cluster's address, else a local instance of ``num_cpus``."""

    address: str | None = None  # None or "local": a local instance
    num_cpus: int | None = None  # None: all cores
    timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S  # joining an address that does not answer fails after this
