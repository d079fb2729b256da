"""The equal-bytes codes of one run: each code method's fit and both sessions encoded, made once.

A :class:`CodeBook` belongs to a run (``run_protocol`` makes one and every trial shares it). On
a method's first use it fits the code (``map``: on every database image of the session, seeded
by the protocol's seed, all ``map`` codes sharing one PCA basis; ``osr``: taken from the model
file's fits), encodes every database image and prepares every query once; a trial only picks its
rows. Sizes come from the run's M and N through :func:`~relattr_viz.descriptors.bytes_per_code`.
"""

from __future__ import annotations

import dataclasses
import threading
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.descriptors import bytes_per_code
from relattr_viz.errors import ConfigError, option_flag
from relattr_viz.localization.config import ProtocolConfig
from relattr_viz.localization.inputs import DescriptorSet
from relattr_viz.localization.methods import DEFAULT_METHODS, FIT_ON, Kind, MethodSpec, method_spec

if TYPE_CHECKING:
    from relattr_viz.codes import CodeFits, EncodedSet, FittedCode, PcaBasis

__all__ = ["CodeBook", "code_bytes", "default_methods", "external_run_methods"]


def code_bytes(spec: MethodSpec, attributes: int, prototypes: int) -> int:
    """The bytes a code method's code takes for M = ``attributes`` and N = ``prototypes``
    (0: the scheme's own size, e.g. D for ``int8``)."""
    assert spec.code is not None
    if spec.code.size == "brs":
        return bytes_per_code(attributes)
    if spec.code.size == "rrs":
        return bytes_per_code(attributes * (prototypes + 1))
    if spec.code.size.isdigit():
        return int(spec.code.size)
    return 0


def external_run_methods(
    source: str, dim: int, attributes: int, prototypes: int
) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The methods an imported descriptor of ``dim`` dimensions adds to a run at M =
    ``attributes`` and N = ``prototypes`` (``ext-<source>`` and its codes at BRS's and RRS's
    sizes, fit on the database), and the codes left out because they need more principal
    components than it has, each with why."""
    from relattr_viz.codes import Scheme, pca_dims
    from relattr_viz.localization.methods import external_methods

    kept, left = [], []
    for m in external_methods(source):
        spec = method_spec(m)
        need = (
            0
            if spec.code is None
            else pca_dims(Scheme(spec.code.scheme), code_bytes(spec, attributes, prototypes))
        )
        if need > dim:
            left.append(f"{m}: needs {need} components, the imported descriptor has {dim}")
        else:
            kept.append(m)
    return tuple(kept), tuple(left)


def default_methods(
    config: ProtocolConfig, code_fits: CodeFits | None, attributes: int
) -> tuple[ProtocolConfig, dict[str, str]]:
    """``config`` less the default methods it cannot run, and why each was left out: when the
    methods are the default (:data:`DEFAULT_METHODS`), an ``-osr`` code whose size the model
    file's fits do not hold (another N, or no fits) is left out; a method named is never. The
    methods of imported descriptors (``ext-*``) may follow the default ones."""
    if tuple(m for m in config.methods if method_spec(m).source is None) != DEFAULT_METHODS:
        return config, {}
    from relattr_viz.codes import Scheme

    left: dict[str, str] = {}
    for m in config.methods:
        spec = method_spec(m)
        if spec.code is None or spec.code.fit != "osr":
            continue
        nbytes = code_bytes(spec, attributes, config.prototypes)
        if code_fits is None or (Scheme(spec.code.scheme), nbytes) not in code_fits.fits:
            left[m] = f"the model file holds no {nbytes}-byte {spec.code.scheme} fit of OSR images"
    if not left:
        return config, {}
    return dataclasses.replace(config, methods=tuple(m for m in config.methods if m not in left)), left


class CodeBook:
    """Fitted codes and encoded sessions of one run, made on first use (safe across threads)."""

    def __init__(
        self,
        database: DescriptorSet,
        queries: DescriptorSet,
        prototypes: int,
        seed: int,
        osr: CodeFits | None = None,
        methods: tuple[str, ...] = (),
        session: CodeFits | None = None,
    ) -> None:
        self.database = database
        self.queries = queries
        self.prototypes = prototypes
        self.seed = seed
        self.osr = osr
        self.session = session  # fit on another session's features (``--fit-session``)
        self.attributes = int(np.asarray(database.scores).shape[1])
        self._methods = tuple(m for m in methods if method_spec(m).kind is Kind.CODE)
        self._lock = threading.Lock()
        self._basis: dict[str | None, PcaBasis] = {}  # one per source (None: the session's features)
        self._encoded: dict[str, EncodedSet] = {}

    def nbytes(self, spec: MethodSpec) -> int:
        return code_bytes(spec, self.attributes, self.prototypes)

    def check(self) -> None:
        """Fail before any trial when a method of the run cannot have its code."""
        for m in self._methods:
            spec = method_spec(m)
            if spec.code is not None and spec.code.fit in ("osr", "session"):
                self._given_code(spec)
            else:
                self._features(spec)

    def _given_code(self, spec: MethodSpec) -> FittedCode:
        """An ``-osr`` code from the model file's fits, a ``-session`` one from ``--fit-session``'s."""
        from relattr_viz.codes import Scheme

        assert spec.code is not None
        if spec.code.fit == "session":
            if self.session is None:
                raise ConfigError(
                    f"{spec.name} is fit on another converted session: name it with "
                    f"{option_flag('fit_session')} FILE.mcap"
                )
            return self.session.get(Scheme(spec.code.scheme), self.nbytes(spec))
        if self.osr is None:
            raise ConfigError(
                f"{spec.name} needs code fits of the OSR training images, and none were given "
                "(the model file's, code_fits=...)"
            )
        return self.osr.get(Scheme(spec.code.scheme), self.nbytes(spec))

    def _features(self, spec: MethodSpec) -> tuple[Any, Any]:
        """The database's and the queries' vectors that ``spec`` codes: the features, or the
        imported descriptor ``spec.source``'s."""
        db, q = self.database.for_source(spec.source), self.queries.for_source(spec.source)
        if db.features is None or q.features is None:
            raise ConfigError(f"{spec.name} needs features in both descriptor sets")
        return np.asarray(db.features), np.asarray(q.features)

    def _map_basis(self, train: Any, source: str | None) -> PcaBasis:
        from relattr_viz.codes import Scheme, fit_pca, pca_dims

        if source not in self._basis:
            dims = 0
            for m in self._methods:
                s = method_spec(m)
                if s.code is not None and s.code.fit == "map" and s.source == source:
                    dims = max(dims, pca_dims(Scheme(s.code.scheme), self.nbytes(s)))
            self._basis[source] = fit_pca(train, max(dims, 1), self.seed)
        return self._basis[source]

    def _map_code(self, spec: MethodSpec) -> FittedCode:
        from relattr_viz.codes import Scheme, fit_code, pca_dims

        assert spec.code is not None
        train = np.asarray(self._features(spec)[0], dtype=np.float32)
        scheme = Scheme(spec.code.scheme)
        nbytes = self.nbytes(spec)
        basis = None
        if scheme.uses_pca:
            basis = self._map_basis(train, spec.source)
            if basis.dims < pca_dims(scheme, nbytes):  # a method outside the run's list
                basis = None
        info = {"fit": FIT_ON["map"]}
        return fit_code(scheme, nbytes, train, seed=self.seed, basis=basis, info=info)

    def encoded(self, spec: MethodSpec) -> EncodedSet:
        """The code of ``spec`` with every database image encoded and every query prepared."""
        from relattr_viz.codes import EncodedSet

        with self._lock:
            if spec.name not in self._encoded:
                assert spec.code is not None
                given = spec.code.fit in ("osr", "session")
                code = self._given_code(spec) if given else self._map_code(spec)
                self._encoded[spec.name] = EncodedSet.build(code, *self._features(spec))
            return self._encoded[spec.name]

    def describe(self) -> dict[str, dict[str, Any]]:
        """Per code method of the run: its scheme, bytes (from the codes), bits, dims and fit."""
        out: dict[str, dict[str, Any]] = {}
        for m in self._methods:
            spec = method_spec(m)
            assert spec.code is not None
            enc = self.encoded(spec)
            desc = enc.code.describe()
            desc["bytes"] = enc.nbytes
            desc["size_of"] = spec.code.size
            if spec.code.fit == "osr" and self.osr is not None:
                desc["fit"] = FIT_ON["osr"]
                desc["train_images"] = self.osr.train_images
                if self.osr.path is not None:
                    desc["model_file"] = Path(self.osr.path).name
            if spec.code.fit == "session" and self.session is not None:
                desc["fit"] = f"{FIT_ON['session']}: {self.session.fit}"
                desc["train_images"] = self.session.train_images
                desc["fit_session"] = self.session.source
            out[m] = desc
        return out
