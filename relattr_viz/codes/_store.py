"""A set of code fits sharing one PCA basis, as plain arrays and metadata (for the model file).

Arrays (names as in the model file; every code of ``b`` bytes uses the first ``8 b`` rows):

* ``codes.pca.mean`` ``(D,)`` float32, ``codes.pca.components`` ``(K, D)`` float16;
* ``codes.itq.<b>.rotation`` ``(8b, 8b)`` float32: ITQ's rotation of a ``b``-byte code;
* ``codes.pq.<b>.rotation`` ``(8b, 8b)`` float32 and ``codes.pq.<b>.centroids`` ``(b, k, 8)``
  float32: the random rotation and the ``k`` trained centroids of each sub-quantizer.

Metadata ``codes`` (JSON): ``fit`` (what they were fit on, e.g. ``OSR training images``),
``train_images``, ``seed``, ``pca_rank``, ``source`` (free text: folder, split) and ``codes``, the
list of ``{"scheme", "bytes"}`` held (``pca-sign`` codes need the basis only).
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.codes._fit import (
    PQ_CENTROIDS,
    PQ_SUBDIM,
    FittedCode,
    PcaBasis,
    Scheme,
    fit_code,
    fit_pca,
    pca_dims,
)
from relattr_viz.errors import ConfigError, ModelError, option_flag
from relattr_viz.limits import brief

__all__ = ["PREFIX", "CodeFits", "code_tensors", "codes_from_tensors", "fit_code_set"]

PREFIX = "codes."
#: the schemes a model file can hold (the L2 codes need no stored fit beyond ranges)
STORED = (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ)
_MAX_CODES = 64
#: the largest code a model file may hold, in bytes
_MAX_BYTES = 64
#: bounds on the ``codes`` metadata's other fields (every one is checked: it lies outside the
#: tensor digest, so anyone can edit it without re-digesting the file)
_MAX_TRAIN_IMAGES = 10**9
_MAX_SEED = 2**63 - 1
_MAX_TEXT = 4096


@dataclass(frozen=True)
class CodeFits:
    """Codes fit on one training set, keyed by ``(scheme, bytes)``."""

    fits: dict[tuple[Scheme, int], FittedCode]
    fit: str
    train_images: int
    seed: int
    source: str = ""
    path: Path | None = None  # the model file they were read from

    def get(self, scheme: Scheme, nbytes: int) -> FittedCode:
        """The ``nbytes``-byte ``scheme`` code; ConfigError naming the file and what it holds otherwise."""
        code = self.fits.get((scheme, nbytes))
        if code is not None:
            return code
        if not self.fits:
            raise ConfigError(
                "holds no code fits of the OSR training images, which the *-osr methods need; "
                f"add them with: relattr-viz fit-codes {option_flag('model')} FILE {option_flag('osr')} DIR "
                f"-o NEW (or leave the *-osr methods out of {option_flag('methods')})",
                self.path,
            )
        held = ", ".join(f"{s.value} {b} B" for s, b in self.fits)
        raise ConfigError(
            f"its code fits ({self.fit}) hold {held}, not a {nbytes}-byte {scheme.value} code; "
            f"add it with: relattr-viz fit-codes {option_flag('bytes')} {nbytes} ...",
            self.path,
        )

    def describe(self) -> dict[str, Any]:
        return {
            "fit": self.fit,
            "train_images": self.train_images,
            "seed": self.seed,
            "source": self.source,
            "codes": [{"scheme": s.value, "bytes": b} for s, b in self.fits],
        }


def fit_code_set(
    train: npt.ArrayLike,
    wanted: Sequence[tuple[Scheme, int]],
    seed: int = 0,
    fit: str = "OSR training images",
    source: str = "",
) -> CodeFits:
    """Fit every ``(scheme, bytes)`` of ``wanted`` on ``train``, sharing one PCA basis."""
    if not wanted:
        raise ConfigError("no codes to fit")
    bad = [s.value for s, _ in wanted if s not in STORED]
    if bad:
        raise ConfigError(f"only pca-sign, itq and pq codes are stored in a model file, not {bad}")
    x = np.asarray(train, dtype=np.float32)
    basis = fit_pca(x, max(pca_dims(s, b) for s, b in wanted), seed)
    info = {"fit": fit}
    fits = {(s, b): fit_code(s, b, x, seed=seed, basis=basis, info=info) for s, b in dict.fromkeys(wanted)}
    return CodeFits(fits=fits, fit=fit, train_images=int(x.shape[0]), seed=seed, source=source)


def code_tensors(fits: CodeFits) -> tuple[dict[str, npt.NDArray[Any]], str]:
    """The arrays and the ``codes`` metadata (JSON) of a set of fits."""
    bases = {id(c.basis): c.basis for c in fits.fits.values() if c.basis is not None}
    if len(bases) != 1:
        raise ConfigError("a model file holds code fits that share one PCA basis")
    (basis,) = bases.values()
    arrays: dict[str, npt.NDArray[Any]] = {
        PREFIX + "pca.mean": basis.mean.astype(np.float32),
        PREFIX + "pca.components": basis.components.astype(np.float16),
    }
    listed = []
    for (scheme, b), code in fits.fits.items():
        listed.append({"scheme": scheme.value, "bytes": b})
        if code.rotation is not None:
            arrays[f"{PREFIX}{scheme.value}.{b}.rotation"] = code.rotation.astype(np.float32)
        if code.centroids is not None:
            arrays[f"{PREFIX}{scheme.value}.{b}.centroids"] = code.centroids[:, : code.centroids_used].copy()
    meta = {
        "fit": fits.fit,
        "train_images": fits.train_images,
        "seed": fits.seed,
        "source": fits.source,
        "pca_rank": basis.rank,
        "codes": listed,
    }
    return arrays, json.dumps(meta)


def _array(arrays: Mapping[str, npt.NDArray[Any]], name: str, shape: tuple[int, ...], path: Path) -> Any:
    if name not in arrays:
        raise ModelError(f"the code fits lack tensor {name!r}", path)
    a = np.asarray(arrays[name], dtype=np.float32)
    if a.shape != shape:
        raise ModelError(f"tensor {name!r} has shape {a.shape}, expected {shape}", path)
    if not np.isfinite(a).all():
        raise ModelError(f"tensor {name!r} holds non-finite values", path)
    return a


def _int_field(meta: dict[str, Any], key: str, high: int, default: int, path: Path) -> int:
    """Field ``key`` of the ``codes`` metadata: a JSON integer in 0..``high`` (not true, 3.7 or
    1e400), ``default`` where it is absent; ModelError naming the field otherwise."""
    value = meta.get(key, default)
    if isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= high:
        return value
    raise ModelError(
        f"metadata 'codes' field {key!r} must be an integer in 0..{high}, got {brief(json.dumps(value))}",
        path,
    )


def _text_field(meta: dict[str, Any], key: str, default: str, path: Path) -> str:
    """Field ``key`` of the ``codes`` metadata: a string of at most :data:`_MAX_TEXT` characters."""
    value = meta.get(key, default)
    if isinstance(value, str) and len(value) <= _MAX_TEXT:
        return value
    raise ModelError(
        f"metadata 'codes' field {key!r} must be a string of at most {_MAX_TEXT} characters, "
        f"got {brief(json.dumps(value))}",
        path,
    )


def _listed(meta: Any, path: Path) -> list[tuple[Scheme, int]]:
    if not isinstance(meta, dict) or not isinstance(meta.get("codes"), list):
        raise ModelError("metadata 'codes' must be a JSON object with a list 'codes'", path)
    entries = meta["codes"]
    if not 1 <= len(entries) <= _MAX_CODES:
        raise ModelError(f"metadata 'codes' lists {len(entries)} codes (1..{_MAX_CODES} allowed)", path)
    out: list[tuple[Scheme, int]] = []
    for e in entries:
        scheme = e.get("scheme") if isinstance(e, dict) else None
        b = e.get("bytes") if isinstance(e, dict) else None
        known = isinstance(scheme, str) and scheme in {s.value for s in STORED}
        # a JSON integer: not true (1), 3.7 (3) or 1e400 (infinity)
        if not (known and isinstance(b, int) and not isinstance(b, bool) and 1 <= b <= _MAX_BYTES):
            raise ModelError(
                f"metadata 'codes' has a bad entry {brief(json.dumps(e))}: each is "
                f'{{"scheme": pca-sign, itq or pq, "bytes": an integer in 1..{_MAX_BYTES}}}',
                path,
            )
        key = (Scheme(scheme), b)
        if key in out:
            raise ModelError(f"metadata 'codes' lists the {b}-byte {scheme} code twice", path)
        out.append(key)
    return out


def codes_from_tensors(meta_json: str, arrays: Mapping[str, npt.NDArray[Any]], path: Path) -> CodeFits:
    """The fits a model file holds, every shape checked; :class:`ModelError` names the first problem."""
    try:
        meta = json.loads(meta_json)
    except (json.JSONDecodeError, RecursionError) as exc:
        raise ModelError(f"metadata 'codes' is not JSON: {exc}", path) from exc
    listed = _listed(meta, path)
    # every field is checked before a tensor is: the metadata lies outside the tensor digest
    fit = _text_field(meta, "fit", "model file", path)
    source = _text_field(meta, "source", "", path)
    seed = _int_field(meta, "seed", _MAX_SEED, 0, path)
    train_count = _int_field(meta, "train_images", _MAX_TRAIN_IMAGES, 0, path)
    comps = arrays.get(PREFIX + "pca.components")
    if comps is None or np.asarray(comps).ndim != 2:
        raise ModelError(f"the code fits lack a 2-D tensor {PREFIX}pca.components", path)
    k, d = (int(v) for v in np.asarray(comps).shape)
    mean = _array(arrays, PREFIX + "pca.mean", (d,), path)
    need = max(pca_dims(s, b) for s, b in listed)
    if need > k:
        raise ModelError(f"the code fits need {need} PCA directions, the file holds {k}", path)
    basis = PcaBasis(
        mean=mean,
        components=_array(arrays, PREFIX + "pca.components", (k, d), path),
        rank=_int_field(meta, "pca_rank", k, k, path),  # directions with variance: at most those held
        train_count=train_count,
    )
    info = {"fit": fit}
    fits: dict[tuple[Scheme, int], FittedCode] = {}
    for scheme, b in listed:
        dims = pca_dims(scheme, b)
        if scheme is Scheme.PCA_SIGN:
            fits[(scheme, b)] = FittedCode(scheme, b, d, basis=basis, info=info)
            continue
        rot = _array(arrays, f"{PREFIX}{scheme.value}.{b}.rotation", (dims, dims), path)
        if scheme is Scheme.ITQ:
            fits[(scheme, b)] = FittedCode(scheme, b, d, basis=basis, rotation=rot, info=info)
            continue
        name = f"{PREFIX}pq.{b}.centroids"
        shape = np.asarray(arrays.get(name, np.zeros(0))).shape
        used = int(shape[1]) if len(shape) == 3 else 0
        if not 2 <= used <= PQ_CENTROIDS:
            raise ModelError(f"tensor {name!r} is missing or holds {used} centroids (2..256 allowed)", path)
        trained = _array(arrays, name, (b, used, PQ_SUBDIM), path)
        cent = np.full((b, PQ_CENTROIDS, PQ_SUBDIM), np.float32(1e18), dtype=np.float32)
        cent[:, :used] = trained
        fits[(scheme, b)] = FittedCode(
            scheme, b, d, basis=basis, rotation=rot, centroids=cent, centroids_used=used, info=info
        )
    return CodeFits(
        fits=fits,
        fit=info["fit"],
        train_images=basis.train_count,
        seed=seed,
        source=source,
        path=path,
    )
