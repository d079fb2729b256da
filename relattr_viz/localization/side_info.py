"""Side information: what a method holds besides each database image's code, in bytes.

Equal code bytes are equal only when the rest is counted too (``../shared/docs/method.md``, "Fair
equal bytes"). Per method of a run:

* **codes** (``Kind.CODE``): their fit, as a model file stores it
  (:func:`relattr_viz.codes.side_bytes`): PCA mean and basis, ITQ's or PQ's rotation, PQ's trained
  centroids, the ScalarQuantizer's ranges;
* **BRS, RRS and the other prototype methods**: the N prototypes, in the form a query's code is
  computed against (their M per-image scores, float32; with a context-aware ranker their D-D
  features, float16, since the set model scores them with each query; the absolute methods their
  K scene probabilities), and the model heads that score them (the feature normalisation and the
  rankers, the context ranker, or the scene head, as the model file stores them);
* **nn-feature** and **chance**: none.
* **an imported descriptor** (``ext-<name>``, its codes): as above; the extractor that made it is
  not this tool's, so no ``shared`` backbone is listed for it.

The feature extractor (the backbone) is shared by every method, nn-feature and the codes
included, so it is listed apart (``shared``) and not counted in ``side_bytes``.
``bytes_per_image`` is the code bytes plus ``side_bytes`` spread over the database's frames.

A ``map`` fit is fit on the evaluated database itself: transductive, an upper reference. It is
flagged (``flag``, a reason) where the database has fewer frames than the code has centroids
(PQ: sub-quantizers x centroids each) or principal directions (the sign codes): the fit can then
index the database itself.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from relattr_viz.localization.methods import Family, Kind, MethodSpec, method_spec

if TYPE_CHECKING:
    from relattr_viz.codes import FittedCode
    from relattr_viz.localization.codebook import CodeBook
    from relattr_viz.localization.inputs import DescriptorSet

__all__ = ["SIDE_COUNTED", "map_fit_flag", "side_information"]

#: what ``side_bytes`` counts, written to the results file's notes
SIDE_COUNTED = (
    "side_bytes: what a method holds besides each database image's code: a code's fit (PCA mean "
    "float32, its principal directions float16, rotation and trained centroids float32, "
    "ScalarQuantizer ranges); BRS/RRS's N prototypes (their per-image scores float32, or their "
    "features float16 for a context-aware ranker) and the model heads scoring them (normalisation "
    "and rankers, as the model file stores them); the backbone is shared by every method and "
    "listed apart ('shared'); "
    "bytes_per_image = code bytes + side_bytes / database frames"
)


def map_fit_flag(code: FittedCode, n_database: int) -> str | None:
    """Why a code fit on the database itself can index it (None when it cannot): fewer frames
    than PQ's centroids (sub-quantizers x centroids each) or than a sign code's directions."""
    from relattr_viz.codes import Scheme

    if code.scheme is Scheme.PQ:
        cells = code.nbytes * code.centroids_used
        if n_database < cells:
            return (
                f"transductive: the database's {n_database} frames are fewer than the codebook's "
                f"{code.nbytes} x {code.centroids_used} centroids, so the code can index the database itself"
            )
    elif code.scheme.binary and n_database <= code.dims:
        return (
            f"transductive: the database's {n_database} frames are no more than the code's "
            f"{code.dims} principal directions, so its basis spans the database itself"
        )
    return None


def _prototype_side(
    spec: MethodSpec, database: DescriptorSet, prototypes: int, context_aware: bool, model: Mapping[str, int]
) -> dict[str, int]:
    m = int(np.asarray(database.scores).shape[1])
    if spec.family is Family.ABSOLUTE:
        k = 0 if database.absolute is None else int(np.asarray(database.absolute).shape[1])
        return {"prototypes": 4 * prototypes * k, "model": model.get("norm", 0) + model.get("absolute", 0)}
    if spec.family is Family.RELATIVE and context_aware:
        d = 0 if database.features is None else int(np.asarray(database.features).shape[1])
        return {"prototypes": 2 * prototypes * d, "model": model.get("norm", 0) + model.get("context", 0)}
    return {"prototypes": 4 * prototypes * m, "model": model.get("norm", 0) + model.get("rankers", 0)}


def side_information(
    methods: Sequence[str],
    database: DescriptorSet,
    codebook: CodeBook,
    code_bytes: Mapping[str, float],
    *,
    context_aware: bool,
    model: Mapping[str, int] | None = None,
) -> dict[str, dict[str, Any]]:
    """Per method: ``code_bytes`` (as the run's summary has them), ``side`` (bytes by part),
    ``side_bytes``, ``database_frames``, ``bytes_per_image``, ``shared`` (the backbone),
    ``transductive`` and ``flag`` (see the module docstring). ``model`` is the attribute
    model's part bytes (``AttributeModel.part_bytes``)."""
    from relattr_viz.codes import side_bytes

    parts = dict(model or {})
    n = int(np.asarray(database.utime).shape[0])
    out: dict[str, dict[str, Any]] = {}
    for name in methods:
        spec = method_spec(name)
        side: dict[str, int] = {}
        transductive, flag = False, None
        if spec.kind is Kind.CODE and spec.code is not None:
            code = codebook.encoded(spec).code
            side = side_bytes(code)
            transductive = spec.code.fit == "map"
            flag = map_fit_flag(code, n) if transductive else None
        elif spec.uses_prototypes:
            side = _prototype_side(spec, database, codebook.prototypes, context_aware, parts)
        nbytes = int(code_bytes[name])
        total = int(sum(side.values()))
        out[name] = {
            "code_bytes": nbytes,
            "side": side,
            "side_bytes": total,
            "database_frames": n,
            "bytes_per_image": nbytes + total / max(n, 1),
            "shared": {}
            if spec.kind is Kind.CHANCE or spec.source is not None
            else {"backbone": int(parts.get("backbone", 0))},
            "transductive": transductive,
            "flag": flag,
        }
    return out
