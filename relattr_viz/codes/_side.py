"""The side information of a fitted code: what a decoder must hold besides the codes themselves."""

from __future__ import annotations

from relattr_viz.codes._fit import PQ_SUBDIM, FittedCode

__all__ = ["side_bytes"]


def side_bytes(code: FittedCode) -> dict[str, int]:
    """The side information of ``code`` in bytes, by part, as a model file stores it: the PCA mean
    (float32, ``D``), the code's ``dims`` principal directions (float16, ``dims x D``), ITQ's or
    PQ's rotation (float32), PQ's trained centroids (float32, ``m x k x 8``) and the
    ScalarQuantizer's ranges (float32, ``2 D``); a float16 code holds none."""
    out: dict[str, int] = {}
    if code.basis is not None:
        out["pca_mean"] = 4 * code.feature_dim
        out["pca_components"] = 2 * code.dims * code.feature_dim
    if code.rotation is not None:
        out["rotation"] = 4 * int(code.rotation.size)
    if code.centroids is not None:
        out["centroids"] = 4 * code.nbytes * code.centroids_used * PQ_SUBDIM
    if code.sq_trained is not None:
        out["sq_ranges"] = 4 * int(code.sq_trained.size)
    return out
