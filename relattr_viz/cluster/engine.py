"""The Ray engine: an embedded local instance by default, or an existing cluster by address.

Ray (the extra ``relattr-viz[cluster]``) is imported here, on first use only. A local instance runs
in Ray's local-only mode, the mode it uses on macOS and Windows: every socket it opens listens on
127.0.0.1, there is no dashboard and no usage report, and its session token lives in this
process's environment (nothing is written to the home folder). Joining a cluster
(``--ray-address`` or ``RAY_ADDRESS``) is the user's explicit choice: a loopback address keeps the
local-only mode, any other address is joined as Ray joins it, with the token the user set up
(``RAY_AUTH_TOKEN_PATH`` or ``~/.ray/auth_token``).
"""

from __future__ import annotations

import contextlib
import ipaddress
import logging
import os
import secrets
import sys
from collections.abc import Iterator
from dataclasses import dataclass
from types import ModuleType

from relattr_viz.errors import ClusterError, ConfigError

__all__ = ["ClusterInfo", "NodeInfo", "import_ray", "is_loopback", "ray_cluster"]

#: Ray's local-only mode: it then binds and advertises 127.0.0.1 instead of the machine's address
LOCAL_ONLY = "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER"
_TOKEN_VARS = ("RAY_AUTH_TOKEN", "RAY_AUTH_TOKEN_PATH")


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


def is_loopback(address: str) -> bool:
    """Whether a Ray address (``host:port``, ``ray://host:port``, ``[::1]:port``) is this machine's
    loopback interface."""
    host = address.strip()
    if "://" in host:
        host = host.split("://", 1)[1]
    if host.startswith("["):
        host = host[1:].split("]", 1)[0]
    elif host.count(":") == 1:
        host = host.split(":", 1)[0]
    if host.lower() == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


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


@contextlib.contextmanager
def ray_cluster(address: str | None = None, *, num_cpus: int | None = None) -> Iterator[ClusterInfo]:
    """Connect this process to Ray for the duration of the block, and disconnect after.

    ``address`` None starts an embedded local instance with ``num_cpus`` (default: all cores) that
    ends with the block. Sets, in this process's environment and for the block only,
    ``RAY_USAGE_STATS_ENABLED=0``, the local-only mode for a local instance or a loopback address,
    and a random ``RAY_AUTH_TOKEN`` for a local instance when no token is set. When Ray is already
    initialised in this process (a caller that manages Ray itself), that connection is used as is.
    """
    if address is not None and not address.strip():
        address = None
    if address is not None and num_cpus is not None:
        raise ConfigError("applies to a local Ray instance, not to joining a cluster", option="num_cpus")
    if num_cpus is not None and num_cpus < 1:
        raise ConfigError(f"must be >= 1, got {num_cpus}", option="num_cpus")
    if "ray" in sys.modules and sys.modules["ray"].is_initialized():
        yield _cluster_info(sys.modules["ray"], address)
        return
    local = address is None or is_loopback(address)
    env = {"RAY_USAGE_STATS_ENABLED": "0"}
    if local:
        env[LOCAL_ONLY] = "0"
    if address is None and not any(os.environ.get(k) for k in _TOKEN_VARS):
        env["RAY_AUTH_TOKEN"] = secrets.token_hex(32)
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        ray = import_ray()
        from ray._private import ray_constants

        if local and ray_constants.ENABLE_RAY_CLUSTER:
            raise ClusterError(
                "Ray was imported in this process before its local-only mode could be set, so it "
                f"would listen on the network; set {LOCAL_ONLY}=0 before Ray is first imported"
            )
        kwargs: dict[str, object] = {"log_to_driver": False, "logging_level": logging.WARNING}
        if address is None:
            kwargs.update(address="local", num_cpus=num_cpus, include_dashboard=False)
        else:
            kwargs.update(address=address)
        try:
            ray.init(**kwargs)
        except (ConnectionError, RuntimeError, ValueError, TimeoutError, OSError) as exc:
            what = "start a local Ray instance" if address is None else f"join the Ray cluster at {address}"
            raise ClusterError(f"cannot {what} ({_first_line(exc)})") from exc
        try:
            yield _cluster_info(ray, address)
        finally:
            ray.shutdown()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
