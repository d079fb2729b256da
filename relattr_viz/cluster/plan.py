"""The sessions a ``convert-many`` run converts: one :class:`SessionJob` per VPR image folder or
NCLT session date, each with its own output ``<out_dir>/<name>.mcap``.

A VPR dataset root (``<dataset>``, ``<dataset>/images`` or a split) stands for its ``database``
and ``queries`` folders. A ``queries`` folder whose ``database`` folder is converted in the same
run is converted on the database's grid and local frame (its ``grid_from`` is the database's
output), as ``convert --grid-from`` does, so that ``localize-many`` finds the pair; so is a
VPR-Bench ``query/`` folder with its ``ref/``."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

from relattr_viz.errors import ConfigError, printable
from relattr_viz.mcapio.encoding import FOXGLOVE
from relattr_viz.mcapio.output import output_name
from relattr_viz.sources.nclt.session import nclt_sessions

__all__ = ["SessionJob", "plan_jobs"]


@dataclass(frozen=True)
class SessionJob:
    """One session to convert: what :func:`~relattr_viz.sources.registry.open_source` is given, and the
    output MCAP."""

    out: Path
    root: Path | None
    session: str = ""
    fmt: str = "auto"
    #: the output of the job whose grid and local frame this one shares (converted first)
    grid_from: Path | None = None

    @property
    def name(self) -> str:
        return self.session or printable(str(self.root))


def plan_jobs(
    roots: Sequence[Path],
    sessions: Sequence[str],
    all_sessions: bool,
    out_dir: Path,
    fmt: str = "auto",
    profile: str = FOXGLOVE,
) -> list[SessionJob]:
    """The sessions to convert, one output ``<out_dir>/<name>.mcap`` each (with ``profile``
    ``ros2``: one rosbag2 folder ``<out_dir>/<name>``).

    Each root is a VPR image folder (one session) or an NCLT dataset root, of which ``sessions``
    (dates) or, with ``all_sessions``, every session with images are converted.
    """
    if not roots:
        raise ConfigError("give an NCLT dataset root or one or more VPR image folders")
    if sessions and all_sessions:
        raise ConfigError(
            "names sessions, and every session is asked for too: give one or the other, not both",
            option="session",
        )
    jobs: list[SessionJob] = []
    for root in _expanded(roots, fmt):
        vpr = _vpr_job(root, out_dir, fmt, profile)
        jobs += [vpr] if vpr is not None else _nclt_jobs(root, sessions, all_sessions, out_dir, profile)
    outs: dict[Path, SessionJob] = {}
    for job in jobs:
        if job.out in outs:
            raise ConfigError(
                f"{outs[job.out].name} and {job.name} would both be written to {printable(str(job.out))}"
            )
        outs[job.out] = job
    return _paired(jobs)


def _expanded(roots: Sequence[Path], fmt: str) -> list[Path]:
    """The roots, a VPR dataset root replaced by its session folders."""
    from relattr_viz.sources.vpr.folder import find_session_folders, looks_like_vpr_folder

    expanded: list[Path] = []
    for root in roots:
        root = Path(root)
        subs = [] if fmt == "nclt" or looks_like_vpr_folder(root) else find_session_folders(root)
        expanded += [p for p in subs if looks_like_vpr_folder(p)] or [root]
    return expanded


def _vpr_job(root: Path, out_dir: Path, fmt: str, profile: str) -> SessionJob | None:
    """The job of ``root`` when it is a VPR image folder (or a VPR-Bench ``ref``/``query``), else None."""
    from relattr_viz.sources.vpr.folder import default_session_name, looks_like_vpr_folder
    from relattr_viz.sources.vpr.layouts import GROUND_TRUTH_NAME

    bench = (root.parent / GROUND_TRUTH_NAME).is_file() and root.name in ("ref", "query")
    vpr = fmt == "vpr" or (fmt == "auto" and root.is_dir() and looks_like_vpr_folder(root))
    if not (vpr or (bench and fmt == "auto")):
        return None
    name = default_session_name(root)
    return SessionJob(
        out=out_dir / output_name(name.replace("/", "_"), profile),
        root=root,
        fmt="vpr" if vpr else fmt,
    )


def _nclt_jobs(
    root: Path, sessions: Sequence[str], all_sessions: bool, out_dir: Path, profile: str
) -> list[SessionJob]:
    """The jobs of NCLT dataset root ``root``: its sessions ``sessions``, or every one."""
    if not root.is_dir():
        raise ConfigError(f"{printable(str(root))} is not a folder (an NCLT root or a VPR image folder)")
    dates = list(sessions) if sessions else nclt_sessions(root) if all_sessions else []
    if not dates:
        if not all_sessions:
            raise ConfigError(
                "is needed: the dates of the NCLT sessions to convert (or ask for every session)",
                root,
                option="session",
            )
        raise ConfigError(
            f"{printable(str(root))}: no NCLT session images found (images/<date>_lb3.tar.gz "
            "or images/<date>/lb3)"
        )
    return [
        SessionJob(out=out_dir / output_name(date, profile), root=root, session=date, fmt="nclt")
        for date in dict.fromkeys(dates)
    ]


#: a query folder's name -> the name of its database folder beside it
_PAIRS = {"queries": "database", "query": "ref"}


def _paired(jobs: list[SessionJob]) -> list[SessionJob]:
    """Each query folder whose database folder is in the run gets its grid (see the module
    docstring); databases come first, so that they are converted before their queries."""
    by_folder = {j.root.resolve(): j for j in jobs if j.root is not None and not j.session}
    out: list[SessionJob] = []
    for job in jobs:
        if job.root is not None and not job.session and job.root.name in _PAIRS:
            db = by_folder.get(job.root.resolve().parent / _PAIRS[job.root.name])
            if db is not None:
                job = SessionJob(job.out, job.root, job.session, job.fmt, grid_from=db.out)
        out.append(job)
    return sorted(out, key=lambda j: j.grid_from is not None)
