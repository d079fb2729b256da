"""The describer on Ray: a pool of actors that keep the attribute model loaded.

:class:`DescriberActor` loads the model once and describes batches of model inputs; on a cluster
with GPUs there is one actor per GPU (``num_gpus=1``), otherwise one per node, pinned to it, that
computes on all its cores with torch's intra-op threads. :class:`RemoteDescriber` is convert's
:class:`~relattr_viz.conversion.describer.Describer` backed by the pool, so that the convert stage runs
unchanged inside a session task: each batch that a session's convert hands it goes to one actor,
the actors taken in turn, and every actor serves the batches of every session.

Each call is one forward pass over the very batch that an in-process convert would pass (measured
on the CPU models: a frame's outputs depend on the size of its batch, and with the EfficientNet
models on the number of torch threads, in the last bits). A CPU actor therefore uses the thread
count that torch picks in a plain process on its node, which is what a single ``convert`` uses,
so that the files are byte-identical to one; ``threads`` overrides it (faster on big nodes with
several actors, but no longer bit-equal to a single convert).
"""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.cluster.engine import ClusterInfo, import_ray
from relattr_viz.conversion.describer import ModelDescriber
from relattr_viz.errors import ClusterError, ConfigError, ModelError, RelattrError
from relattr_viz.mcapio.channels import DescriptorChannelInfo

__all__ = [
    "DescriberActor",
    "DescriberInfo",
    "DescriberPool",
    "RemoteDescriber",
    "plain_torch_threads",
    "start_describers",
]

#: restarts of a describer actor whose process died, and retries of the call it was serving
ACTOR_RESTARTS = 3

Described = tuple[npt.NDArray[np.float32], npt.NDArray[np.float32], npt.NDArray[np.float16]]


@dataclass(frozen=True)
class DescriberInfo:
    """What one actor loaded, and where."""

    model_file: str  # the model file as the actor's node names it
    input_size: int
    input_fit: str
    channel: DescriptorChannelInfo
    device: str
    threads: int
    node_ip: str
    pid: int


def _probe() -> subprocess.Popen[str] | None:
    env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
    try:
        return subprocess.Popen(
            [sys.executable, "-c", "import torch; print(torch.get_num_threads())"],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
    except OSError:
        return None


def _probe_result(probe: subprocess.Popen[str] | None) -> int:
    if probe is not None:
        try:
            out, _ = probe.communicate(timeout=300)
            if probe.returncode == 0:
                return max(1, int(out.strip()))
        except (ValueError, subprocess.SubprocessError):
            probe.kill()
    return os.cpu_count() or 1


def plain_torch_threads() -> int:
    """The intra-op thread count torch picks in a plain process on this machine (its physical
    cores), asked of a fresh interpreter: Ray sets ``OMP_NUM_THREADS`` in its workers."""
    return _probe_result(_probe())


class DescriberActor:
    """Holds one loaded attribute model (run as a Ray actor). A package error while loading is
    kept and returned by :meth:`info`, so that the driver reports it as such."""

    def __init__(self, model: str | None, device: str, threads: int | None) -> None:
        self._error: str | None = None
        self._describer: ModelDescriber | None = None
        self._threads = 0
        self._device = device
        # torch's own thread count is asked of a fresh interpreter while the model loads here
        probe = _probe() if device == "cpu" and threads is None else None
        try:
            import torch

            from relattr_viz.attributes.model import load_model

            describer = ModelDescriber(load_model(None if model is None else Path(model), device=device))
            describer.input_size  # noqa: B018  (builds the extractor and checks its weights now)
            if device == "cpu":
                torch.set_num_threads(threads or _probe_result(probe))
            self._threads = int(torch.get_num_threads())
            self._describer = describer
        except RelattrError as exc:
            self._error = str(exc)
        finally:
            if probe is not None and probe.poll() is None:
                probe.kill()

    def info(self) -> DescriberInfo | str:
        if self._describer is None:
            return self._error or "the describer did not load"
        import ray

        return DescriberInfo(
            model_file=str(self._describer.model.path),
            input_size=self._describer.input_size,
            input_fit=self._describer.input_fit,
            channel=self._describer.channel_info(),
            device=self._device,
            threads=self._threads,
            node_ip=str(ray.util.get_node_ip_address()),  # type: ignore[no-untyped-call]
            pid=os.getpid(),
        )

    def describe(self, images: Sequence[npt.NDArray[np.uint8]]) -> Described:
        if self._describer is None:
            raise ModelError(self._error or "the describer did not load")
        return self._describer.describe_prepared(images)


@dataclass(frozen=True)
class DescriberPool:
    """Handles of the started actors and what they loaded (all the same model)."""

    actors: tuple[Any, ...]
    infos: tuple[DescriberInfo, ...]

    @property
    def info(self) -> DescriberInfo:
        return self.infos[0]

    def describe(self) -> str:
        i = self.info
        where = "GPU" if i.device.startswith("cuda") else f"CPU, {i.threads} torch threads"
        return f"{len(self.actors)} describer actor(s) ({where}) with {i.channel.model_name}"


@dataclass
class RemoteDescriber:
    """convert's Describer backed by a :class:`DescriberPool`; ``start`` staggers the sessions
    over the actors. Counts the frames it described (for progress)."""

    pool: DescriberPool
    start: int = 0
    frames: int = field(default=0, init=False)
    _calls: int = field(default=0, init=False)

    @property
    def input_size(self) -> int:
        return self.pool.info.input_size

    @property
    def input_fit(self) -> str:
        return self.pool.info.input_fit

    def channel_info(self) -> DescriptorChannelInfo:
        return self.pool.info.channel

    def describe_prepared(self, images: Sequence[npt.NDArray[np.uint8]]) -> Described:
        ray = import_ray()
        actor = self.pool.actors[(self.start + self._calls) % len(self.pool.actors)]
        self._calls += 1
        try:
            scores, absolute, feats = ray.get(actor.describe.remote(list(images)))
        except ray.exceptions.RayActorError as exc:
            raise ClusterError(
                f"a describer actor was lost and could not be restarted ({type(exc).__name__})"
            ) from exc
        except ray.exceptions.RayTaskError as exc:
            cause = exc.cause if isinstance(exc.cause, Exception) else exc
            raise ClusterError(f"the describer failed: {str(cause).strip().splitlines()[0]}") from exc
        self.frames += len(images)
        return scores, absolute, feats


def start_describers(
    cluster: ClusterInfo,
    model: Path | None = None,
    *,
    count: int | None = None,
    threads: int | None = None,
    leave_cpus: float = 1.0,
) -> DescriberPool:
    """Start the pool and wait until every actor has loaded the model.

    With GPUs in the cluster: ``count`` actors (default: one per GPU), each on one GPU. Without:
    one actor per node that has CPUs (or ``count`` actors spread over the nodes), each reserving
    one logical CPU and computing on ``threads`` torch threads (default: :func:`plain_torch_threads`
    on its node). ``leave_cpus`` is what must stay free for the sessions' own tasks.
    """
    ray = import_ray()
    if count is not None and count < 1:
        raise ConfigError(f"must be >= 1, got {count}", option="describers")
    if threads is not None and threads < 1:
        raise ConfigError(f"must be >= 1, got {threads}", option="describer_threads")
    actor_cls = ray.remote(DescriberActor)
    path = None if model is None else str(Path(model).resolve())
    if cluster.gpus >= 1:
        handles = _gpu_actors(actor_cls, cluster, path, count, threads)
    else:
        handles = _cpu_actors(actor_cls, cluster, path, count, threads, leave_cpus)
    return DescriberPool(actors=tuple(handles), infos=_ready(ray, handles))


#: what every describer actor is started with: restarted, and its calls retried, when it dies
_RESTARTS: dict[str, Any] = {"max_restarts": ACTOR_RESTARTS, "max_task_retries": ACTOR_RESTARTS}


def _gpu_actors(
    actor_cls: Any, cluster: ClusterInfo, path: str | None, count: int | None, threads: int | None
) -> list[Any]:
    """``count`` actors (default: one per GPU), each on one GPU."""
    n = count or int(cluster.gpus)
    if n > cluster.gpus:
        raise ConfigError(f"{n} is more than the cluster's {cluster.gpus:g} GPUs", option="describers")
    return [
        actor_cls.options(num_gpus=1, num_cpus=1, **_RESTARTS).remote(path, "cuda", threads) for _ in range(n)
    ]


def _cpu_actors(
    actor_cls: Any,
    cluster: ClusterInfo,
    path: str | None,
    count: int | None,
    threads: int | None,
    leave_cpus: float,
) -> list[Any]:
    """One actor per node that has CPUs (or ``count`` actors spread over the nodes), each of one
    logical CPU, leaving ``leave_cpus`` free for the sessions' own tasks."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    nodes = [node for node in cluster.nodes if node.cpus >= 1]
    n = count or len(nodes)
    if not nodes or n > cluster.cpus - leave_cpus:
        raise ConfigError(
            f"{n}: describer actors of one CPU each would leave too little of the cluster's "
            f"{cluster.cpus:g} CPUs for the sessions ({leave_cpus:g} each); ask for fewer, or let "
            "each session reserve fewer CPUs (session_cpus)",
            option="describers",
        )
    handles: list[Any] = []
    for i in range(n):
        if count is None:
            strategy: Any = NodeAffinitySchedulingStrategy(nodes[i].node_id, soft=False)
        else:
            strategy = "SPREAD"
        handles.append(
            actor_cls.options(num_cpus=1, scheduling_strategy=strategy, **_RESTARTS).remote(
                path, "cpu", threads
            )
        )
    return handles


def _ready(ray: Any, handles: list[Any]) -> tuple[DescriberInfo, ...]:
    """Wait until every actor has loaded the model, which must be the same everywhere; the
    actors are killed when one cannot."""
    try:
        infos = ray.get([h.info.remote() for h in handles])
    except ray.exceptions.RayError as exc:
        for h in handles:
            ray.kill(h)
        raise ClusterError(f"the describer actors did not start ({type(exc).__name__}: {exc})") from exc
    errors = [i for i in infos if isinstance(i, str)]
    if errors:
        for h in handles:
            ray.kill(h)
        raise ModelError(errors[0])
    good = [i for i in infos if isinstance(i, DescriberInfo)]
    if len({i.channel for i in good}) != 1:
        for h in handles:
            ray.kill(h)
        raise ModelError(
            "the describer actors loaded different models (is the model file the same on every node?)"
        )
    return tuple(good)


def stop_describers(pool: DescriberPool | None) -> None:
    """End the pool's actors."""
    if pool is None:
        return
    ray = import_ray()
    for h in pool.actors:
        ray.kill(h)
