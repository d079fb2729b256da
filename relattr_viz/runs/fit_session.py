"""``--fit-session``: the equal-bytes codes fit on another converted session's features.

The ``-session`` codes (``pq-brs-session``, ``itq-rrs-session``, ``pq-8B-session``) are fit
without labels on a third session, disjoint from the evaluated database and queries: the fit a
VPR benchmark makes on a training split. The session must be another file and another session
than both, hold features, and come from the model that made theirs.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.localization.codebook import code_bytes
from relattr_viz.localization.methods import method_spec

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits, Scheme
    from relattr_viz.localization.config import ProtocolConfig
    from relattr_viz.runs.sessions import LoadedSession

__all__ = ["fit_session_codes", "localize_session_codes", "session_codes_wanted"]


def session_codes_wanted(
    methods: tuple[str, ...], attributes: int, prototypes: int
) -> list[tuple[Scheme, int]]:
    """The ``(scheme, bytes)`` of every ``-session`` code among ``methods``."""
    from relattr_viz.codes import Scheme

    out: list[tuple[Scheme, int]] = []
    for m in methods:
        code = method_spec(m).code
        if code is not None and code.fit == "session":
            out.append((Scheme(code.scheme), code_bytes(method_spec(m), attributes, prototypes)))
    return list(dict.fromkeys(out))


def _check_disjoint(fit: LoadedSession, database: LoadedSession, queries: LoadedSession) -> None:
    for what, other in (("database", database), ("query", queries)):
        same_file = fit.path.resolve() == other.path.resolve() or (fit.sha256 and fit.sha256 == other.sha256)
        if same_file or (fit.session and fit.session == other.session):
            raise ConfigError(
                f"is the {what} session ({other.session}); the codes must be fit on data disjoint from "
                "both evaluated sessions: name another converted session",
                fit.path,
                option="fit_session",
            )
    if fit.descriptors.features is None or not np.asarray(fit.descriptors.features).size:
        raise ConfigError("has no feature descriptors to fit codes on", fit.path, option="fit_session")
    if fit.channel.model_sha256 != database.channel.model_sha256:
        raise ConfigError(
            f"was described by another model ({fit.channel.model_name}) than the database "
            f"({database.channel.model_name}); convert it with the same {option_flag('model')}",
            fit.path,
            option="fit_session",
        )


def fit_session_codes(
    path: Path | LoadedSession | None,
    database: LoadedSession,
    queries: LoadedSession,
    wanted: list[tuple[Scheme, int]],
    seed: int,
) -> CodeFits | None:
    """The ``wanted`` codes fit on the session at ``path`` (or already loaded), seeded by
    ``seed``; None without ``path``. ConfigError, in one line, when it is the database or query
    session, holds no features, comes from another model, or no ``-session`` code is wanted."""
    from relattr_viz.codes import fit_code_set
    from relattr_viz.runs.sessions import LoadedSession, load_session

    if path is None:
        return None
    if not wanted:
        raise ConfigError(
            "fits the -session codes, and none is named: add them, e.g. "
            f"{option_flag('methods')} default,pq-brs-session,pq-rrs-session",
            option="fit_session",
        )
    fit = path if isinstance(path, LoadedSession) else load_session(Path(path))
    _check_disjoint(fit, database, queries)
    train = np.asarray(fit.descriptors.features, dtype=np.float32)
    return fit_code_set(train, wanted, seed=seed, fit=f"session {fit.session}", source=fit.path.name)


def localize_session_codes(
    path: Path | LoadedSession | None, database: LoadedSession, queries: LoadedSession, config: ProtocolConfig
) -> CodeFits | None:
    """:func:`fit_session_codes` for the ``-session`` methods of ``config``."""
    attributes = int(np.asarray(database.descriptors.scores).shape[1])
    wanted = session_codes_wanted(config.methods, attributes, config.prototypes)
    return fit_session_codes(path, database, queries, wanted, config.seed)
