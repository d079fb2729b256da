"""Fitting, encoding and scoring the compact codes of a feature vector (see the package docstring)."""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np
import numpy.typing as npt

from relattr_viz.codes._exact import faiss_single_thread, fit_itq64, principal_directions, project64
from relattr_viz.codes._scan import hamming_distances, scan_tables
from relattr_viz.errors import ConfigError
from relattr_viz.packed_scan import PackedDatabase

__all__ = [
    "MAX_CODE_BYTES",
    "MAX_TRAIN",
    "PQ_SUBDIM",
    "FittedCode",
    "PcaBasis",
    "Scheme",
    "fit_code",
    "fit_pca",
    "pca_dims",
    "pq_centroid_count",
]

F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

#: the largest code a fit makes, in bytes (the frontier's range is 1..64)
MAX_CODE_BYTES = 64
#: at most this many training vectors are used (a seeded subsample of larger sets)
MAX_TRAIN = 10_000
#: dimensions per PQ sub-quantizer: a code of ``m`` bytes quantizes the first ``8 m`` principal
#: components in ``m`` sub-vectors of 8
PQ_SUBDIM = 8
#: centroids of a full 8-bit sub-quantizer
PQ_CENTROIDS = 256


class Scheme(Enum):
    """The kinds of code (the value is the name used in method names and results files)."""

    PCA_SIGN = "pca-sign"  # signs of the first 8b principal components, Hamming distance
    ITQ = "itq"  # PCA to 8b dims, ITQ rotation (Gong & Lazebnik), signs, Hamming distance
    PQ = "pq"  # PCA to 8b dims, random rotation, b sub-quantizers of 8 bits, asymmetric L2
    SQ8 = "int8"  # every dimension at 8 bits (faiss ScalarQuantizer QT_8bit), asymmetric L2
    FLOAT16 = "float16"  # every dimension as float16 (the descriptor channel's own form), L2

    @property
    def binary(self) -> bool:
        return self in (Scheme.PCA_SIGN, Scheme.ITQ)

    @property
    def uses_pca(self) -> bool:
        return self in (Scheme.PCA_SIGN, Scheme.ITQ, Scheme.PQ)


def pca_dims(scheme: Scheme, nbytes: int) -> int:
    """Principal components a code of ``nbytes`` bytes uses: 8 per byte (1 bit each for the sign
    codes, ``PQ_SUBDIM = 8`` per sub-quantizer for PQ); 0 for the codes without PCA."""
    return 8 * nbytes if scheme.uses_pca else 0


def _rng_matrix(rng: np.random.Generator, rows: int, cols: int) -> npt.NDArray[np.float64]:
    return rng.standard_normal((rows, cols))


def _orthonormal_rows(a: npt.NDArray[np.float64]) -> npt.NDArray[np.float64]:
    q, r = np.linalg.qr(a.T)
    q = q * np.sign(np.diag(r))[None, :]  # a unique QR: deterministic signs
    out: npt.NDArray[np.float64] = q.T
    return out


def _check_train(train: npt.ArrayLike, what: str = "training features") -> F32:
    x = np.ascontiguousarray(train, dtype=np.float32)
    if x.ndim != 2 or x.shape[0] < 2 or x.shape[1] < 1:
        raise ConfigError(f"{what} must be (n, D) with n >= 2, got shape {x.shape}")
    if not np.isfinite(x).all():
        raise ConfigError(f"{what} hold NaN or infinite values")
    return x


def _subsample(x: F32, rng: np.random.Generator) -> F32:
    if x.shape[0] <= MAX_TRAIN:
        return x
    keep = np.sort(rng.choice(x.shape[0], MAX_TRAIN, replace=False))
    return np.ascontiguousarray(x[keep])


@dataclass(frozen=True)
class PcaBasis:
    """Mean and the first ``dims`` principal directions (rows, orthonormal) of a training set.

    ``rank`` directions come from the PCA (float64, :mod:`relattr_viz.codes._exact`; at most
    ``n - 1`` for ``n`` training vectors, only directions with variance); when more are asked
    for, the rest complete the basis with seeded random orthonormal
    directions orthogonal to them (the training set has no variance there; new images do).
    The directions are rounded to float16, as a model file stores them, before any use.
    """

    mean: F32
    components: F32
    rank: int
    train_count: int

    @property
    def dims(self) -> int:
        return int(self.components.shape[0])

    def project(self, x: npt.ArrayLike, dims: int) -> F32:
        """``(n, D)`` features -> ``(n, dims)`` coordinates on the first ``dims`` directions."""
        f = np.asarray(x)
        if f.ndim != 2 or f.shape[1] != self.mean.shape[0]:
            raise ConfigError(f"features must be (n, {self.mean.shape[0]}), got shape {f.shape}")
        if dims > self.dims:
            raise ConfigError(f"the PCA basis holds {self.dims} directions, {dims} asked for")
        # float64 products rounded to float32: the same bits under any BLAS thread count
        return project64(np.asarray(f, dtype=np.float32), self.mean, self.components[:dims])


def fit_pca(train: npt.ArrayLike, dims: int, seed: int = 0) -> PcaBasis:
    """The first ``dims`` principal directions of ``train`` ``(n, D)`` (float64 eigenvectors)."""
    x = _check_train(train)
    n, d = x.shape
    if not 1 <= dims <= d:
        raise ConfigError(f"a PCA of {d}-D features gives 1..{d} directions, {dims} asked for")
    rng = np.random.default_rng(seed)
    x = _subsample(x, rng)
    mean64, comps = principal_directions(x, dims)
    mean = mean64.astype(np.float32)
    rank = int(comps.shape[0])
    if rank < dims:
        extra = _rng_matrix(rng, dims - rank, d)
        extra -= (extra @ comps.T) @ comps  # orthogonal to the fitted directions
        comps = np.concatenate([comps, _orthonormal_rows(extra)])
    stored = comps.astype(np.float16).astype(np.float32)
    return PcaBasis(mean=mean, components=stored, rank=rank, train_count=int(n))


@dataclass(frozen=True)
class FittedCode:
    """One fitted code: how to encode a feature vector into ``nbytes`` bytes and score codes.

    ``basis`` is the PCA (for the PCA codes), ``rotation`` ITQ's (``itq``) or the random one
    (``pq``) applied after it, ``centroids`` PQ's ``(m, 256, 8)`` sub-quantizer centroids
    (``centroids_used`` of the 256 are trained, the rest never chosen), ``sq_trained`` faiss's
    ScalarQuantizer ranges (``int8``). ``info`` says what it was fit on.
    """

    scheme: Scheme
    nbytes: int
    feature_dim: int
    basis: PcaBasis | None = None
    rotation: F32 | None = None
    centroids: F32 | None = None
    centroids_used: int = 0
    sq_trained: F32 | None = None
    info: dict[str, Any] = field(default_factory=dict)

    @property
    def dims(self) -> int:
        """Dimensions the code quantizes (principal components, or the whole feature)."""
        return pca_dims(self.scheme, self.nbytes) if self.scheme.uses_pca else self.feature_dim

    @property
    def bits(self) -> int:
        """Bits of information per image: sign bits, or ``m log2(centroids)`` for PQ, or 8 / 16 per dim."""
        if self.scheme.binary:
            return 8 * self.nbytes
        if self.scheme is Scheme.PQ:
            return self.nbytes * int(np.log2(max(self.centroids_used, 1)))
        return 8 * self.nbytes

    def _coords(self, x: npt.ArrayLike) -> F32:
        assert self.basis is not None
        z = self.basis.project(x, self.dims)
        if self.rotation is not None:
            z = _rotate(z, self.rotation)
        return np.ascontiguousarray(z, dtype=np.float32)

    def prepare_queries(self, x: npt.ArrayLike) -> npt.NDArray[Any]:
        """What a query is scored with: its code (sign codes) or its float coordinates (others)."""
        if self.scheme.binary:
            return self.encode(x)
        if self.scheme is Scheme.PQ:
            return self._coords(x)
        return np.ascontiguousarray(x, dtype=np.float32)

    def encode(self, x: npt.ArrayLike) -> U8:
        """``(n, D)`` features -> ``(n, nbytes)`` uint8 codes (the stored, compact form)."""
        f = np.asarray(x)
        if f.ndim != 2 or f.shape[1] != self.feature_dim:
            raise ConfigError(f"features must be (n, {self.feature_dim}), got shape {f.shape}")
        if self.scheme.binary:
            codes = np.packbits(self._coords(f) > 0, axis=1, bitorder="little")
        elif self.scheme is Scheme.PQ:
            codes = _pq_assign(self._coords(f), self._centroids())
        elif self.scheme is Scheme.SQ8:
            codes = self._sq().compute_codes(np.ascontiguousarray(f, dtype=np.float32))
        else:
            codes = np.ascontiguousarray(f, dtype=np.float16).view(np.uint8)
        return np.ascontiguousarray(codes, dtype=np.uint8)

    def decode(self, codes: npt.ArrayLike) -> F32:
        """The float vectors the L2 codes (``int8``, ``float16``) stand for; ConfigError otherwise."""
        c = np.ascontiguousarray(codes, dtype=np.uint8)
        if self.scheme is Scheme.SQ8:
            out: F32 = self._sq().decode(c)
            return out
        if self.scheme is Scheme.FLOAT16:
            return c.view(np.float16).astype(np.float32)
        raise ConfigError(f"{self.scheme.value} codes are scored from their bytes, not decoded")

    def distances(self, prepared: npt.NDArray[Any], database: PackedDatabase) -> npt.NDArray[Any]:
        """``(Q, n)`` distances of prepared queries (:meth:`prepare_queries`) to packed database codes:
        Hamming (uint16) for the sign codes, asymmetric squared L2 (float32) for PQ."""
        if self.scheme.binary:
            return hamming_distances(prepared, database)
        if self.scheme is Scheme.PQ:
            return scan_tables(self.adc_tables(prepared), database)
        raise ConfigError(f"{self.scheme.value} codes are scored as decoded vectors (squared L2)")

    def adc_tables(self, coords: npt.ArrayLike) -> F32:
        """``(Q, m, 256)`` squared distances of each query sub-vector to each centroid (PQ)."""
        return _sub_distances(np.asarray(coords, dtype=np.float32), self._centroids())

    def _centroids(self) -> F32:
        if self.centroids is None:
            raise ConfigError("this code has no PQ centroids")
        return self.centroids

    def _sq(self) -> Any:
        import faiss

        if self.sq_trained is None:
            raise ConfigError("this code has no scalar-quantizer ranges")
        sq = faiss.ScalarQuantizer(self.feature_dim, faiss.ScalarQuantizer.QT_8bit)
        faiss.copy_array_to_vector(self.sq_trained.astype(np.float32), sq.trained)
        return sq

    def describe(self) -> dict[str, Any]:
        """What the results file says of the code: scheme, size, what it quantizes, what it was fit on."""
        out: dict[str, Any] = {
            "scheme": self.scheme.value,
            "bytes": self.nbytes,
            "bits": self.bits,
            "dims": self.dims,
        }
        if self.scheme is Scheme.PQ:
            out["sub_quantizers"] = self.nbytes
            out["centroids"] = self.centroids_used
        if self.basis is not None:
            out["pca_rank"] = min(self.basis.rank, self.dims)
        out.update(self.info)
        return out


_ROWS = 1024  # vectors per block of sub-vector distances (1024 x m x 256 floats at a time)


def _sub_distances(z: F32, centroids: F32) -> F32:
    """``(n, m, 256)`` squared L2 of each sub-vector of ``z`` ``(n, 8 m)`` to each centroid:
    ``|z_k|^2 - 2 z_k . c + |c|^2``, one matrix product per block of rows and sub-quantizer."""
    m = centroids.shape[0]
    if z.ndim != 2 or z.shape[1] != m * PQ_SUBDIM:
        raise ConfigError(f"PQ coordinates must be (n, {m * PQ_SUBDIM}), got shape {z.shape}")
    # float64, rounded to float32 at the end: the same bits under any BLAS thread count
    c64 = centroids.astype(np.float64)
    c_sq = np.einsum("mcs,mcs->mc", c64, c64)  # (m, 256)
    c_t = np.ascontiguousarray(c64.transpose(0, 2, 1))  # (m, 8, 256)
    out = np.empty((z.shape[0], m, PQ_CENTROIDS), dtype=np.float32)
    for s in range(0, z.shape[0], _ROWS):
        zb = z[s : s + _ROWS].astype(np.float64)
        sub = np.ascontiguousarray(zb.reshape(-1, m, PQ_SUBDIM).transpose(1, 0, 2))  # (m, b, 8)
        d = np.matmul(sub, c_t)  # (m, b, 256)
        d *= -2.0
        d += np.einsum("mbs,mbs->mb", sub, sub)[:, :, None]
        d += c_sq[:, None, :]
        out[s : s + _ROWS] = np.maximum(d, 0.0).transpose(1, 0, 2)
    return out


def _pq_assign(z: F32, centroids: F32) -> U8:
    # the nearest centroid of each sub-vector (unused slots lie far away: never chosen)
    out = np.empty((z.shape[0], centroids.shape[0]), dtype=np.uint8)
    for s in range(0, z.shape[0], _ROWS):
        out[s : s + _ROWS] = np.argmin(_sub_distances(z[s : s + _ROWS], centroids), axis=2)
    return out


def _check_size(scheme: Scheme, nbytes: int, d: int) -> None:
    if scheme.uses_pca and not 1 <= nbytes <= MAX_CODE_BYTES:
        raise ConfigError(f"{scheme.value} codes take 1..{MAX_CODE_BYTES} bytes, {nbytes} asked for")
    if scheme.uses_pca and pca_dims(scheme, nbytes) > d:
        raise ConfigError(
            f"a {nbytes}-byte {scheme.value} code needs {pca_dims(scheme, nbytes)} principal "
            f"components, more than the {d} feature dimensions"
        )


def _random_rotation(k: int, seed: int) -> F32:
    rng = np.random.default_rng([seed, k])
    return _orthonormal_rows(_rng_matrix(rng, k, k)).astype(np.float32)


def _rotate(z: F32, rotation: F32) -> F32:
    return (z.astype(np.float64) @ rotation.astype(np.float64)).astype(np.float32)


def _fit_itq(z: F32, seed: int) -> F32:
    # float64 ITQ from a seeded random rotation (faiss's ITQMatrix differs with the thread count)
    k = z.shape[1]
    start = _orthonormal_rows(_rng_matrix(np.random.default_rng([seed, k, 1]), k, k))
    return np.ascontiguousarray(fit_itq64(z, start), dtype=np.float32)


def pq_centroid_count(n_train: int) -> int:
    """Centroids per PQ sub-quantizer for ``n_train`` training vectors: 256, or the largest power
    of two not above ``n_train`` when fewer are given (k-means needs a vector per centroid)."""
    if n_train < 2:
        raise ConfigError(f"PQ needs at least 2 training vectors, got {n_train}")
    return int(min(PQ_CENTROIDS, 1 << (int(n_train).bit_length() - 1)))


def _fit_pq(z: F32, m: int, seed: int) -> tuple[F32, int]:
    import faiss

    k = pq_centroid_count(z.shape[0])
    pq = faiss.ProductQuantizer(z.shape[1], m, k.bit_length() - 1)
    pq.cp.seed = seed
    pq.cp.min_points_per_centroid = 1  # small maps are expected: no warning on stderr
    with faiss_single_thread():  # k-means' BLAS reductions on one thread: the same bits anywhere
        pq.train(np.ascontiguousarray(z))
    trained = faiss.vector_to_array(pq.centroids).reshape(m, k, PQ_SUBDIM).astype(np.float32)
    # slots beyond the k trained centroids lie far away (never chosen, so never read in a table;
    # 1e18 squared over 8 dims still fits float32)
    full = np.full((m, PQ_CENTROIDS, PQ_SUBDIM), np.float32(1e18), dtype=np.float32)
    full[:, :k] = trained
    return full, k


def fit_code(
    scheme: Scheme | str,
    nbytes: int,
    train: npt.ArrayLike,
    seed: int = 0,
    basis: PcaBasis | None = None,
    info: dict[str, Any] | None = None,
) -> FittedCode:
    """Fit a code of ``nbytes`` bytes per image on ``train`` ``(n, D)`` features, without labels.

    ``basis`` reuses a PCA already fit on the same ``train`` (it must hold enough directions);
    ``info`` is recorded with the code (e.g. ``{"fit": "database session"}``). ``int8`` and
    ``float16`` take ``D`` and ``2 D`` bytes: ``nbytes`` must be 0 or exactly that. Seeded and
    deterministic: equal inputs give equal codes.
    """
    sch = Scheme(scheme) if isinstance(scheme, str) else scheme
    x = _check_train(train)
    d = int(x.shape[1])
    extra = {"train_images": int(x.shape[0]), **(info or {})}
    if not sch.uses_pca:
        want = d if sch is Scheme.SQ8 else 2 * d
        if nbytes not in (0, want):
            raise ConfigError(f"{sch.value} codes of {d}-D features take {want} bytes, not {nbytes}")
        return _fit_flat(sch, want, x, extra)
    _check_size(sch, nbytes, d)
    dims = pca_dims(sch, nbytes)
    if basis is None:
        basis = fit_pca(x, dims, seed)
    elif basis.dims < dims or basis.mean.shape[0] != d:
        raise ConfigError(f"the PCA basis holds {basis.dims} of the {dims} directions this code needs")
    z = basis.project(_subsample(x, np.random.default_rng(seed)), dims)
    if sch is Scheme.PCA_SIGN:
        return FittedCode(sch, nbytes, d, basis=basis, info=extra)
    if sch is Scheme.ITQ:
        return FittedCode(sch, nbytes, d, basis=basis, rotation=_fit_itq(z, seed), info=extra)
    rot = _random_rotation(dims, seed)
    centroids, used = _fit_pq(np.ascontiguousarray(_rotate(z, rot)), nbytes, seed)
    return FittedCode(
        sch, nbytes, d, basis=basis, rotation=rot, centroids=centroids, centroids_used=used, info=extra
    )


def _fit_flat(sch: Scheme, nbytes: int, x: F32, info: dict[str, Any]) -> FittedCode:
    if sch is Scheme.FLOAT16:
        return FittedCode(sch, nbytes, x.shape[1], info=info)
    import faiss

    sq = faiss.ScalarQuantizer(x.shape[1], faiss.ScalarQuantizer.QT_8bit)
    sq.train(x)
    trained = faiss.vector_to_array(sq.trained).astype(np.float32)
    return FittedCode(sch, nbytes, x.shape[1], sq_trained=trained, info=info)
