"""Compact codes of the backbone feature vector: the equal-bytes baselines beside BRS and RRS.

The feature is what the descriptor channel holds (float16, 5,952-D for the default model). Every
code is fit without labels on a set of features (the database session, "fit on the map", or the
OSR training images stored in a model file) and knows its size from the bytes it encodes.

========== ====================================================== ============== ==================
scheme     code of ``b`` bytes per image                          distance       reference
========== ====================================================== ============== ==================
pca-sign   signs of the first ``8 b`` principal components        Hamming        PCA hashing
itq        the same ``8 b`` components rotated by ITQ, then signs Hamming        Gong & Lazebnik,
                                                                                 CVPR 2011
pq         ``b`` sub-quantizers of 8 bits on the first ``8 b``   asymmetric L2  Jégou, Douze &
           components (after a seeded random rotation), 8-D each  (query float)  Schmid, TPAMI 2011
int8       every dimension at 8 bits (faiss ``ScalarQuantizer``   asymmetric L2  faiss QT_8bit
           QT_8bit, per-dimension ranges): ``D`` bytes
float16    every dimension as float16 (the channel's own form):  L2
           ``2 D`` bytes
========== ====================================================== ============== ==================

Choices, and why
    * **All three codes of b bytes see the same subspace**, the first ``8 b`` principal
      components, so they differ only in how they spend the bits. For PQ this is the reduction
      that faiss's PQ needs (``d % m == 0``: 5,952 is not a multiple of 27) with 8-D
      sub-vectors, the sub-vector length of the classic PQ setups (SIFT 128-D in 16 x 8-D), and
      a random rotation first so that the sub-quantizers share the variance evenly (PCA puts it
      all in the first ones; Jégou et al., CVPR 2010, PCA + random rotation before PQ).
    * **Fit**: a float64 PCA (the directions are rounded to float16, as a model file stores
      them, before any use), ITQ in float64 (50 iterations from a seeded random rotation),
      faiss's ``ProductQuantizer`` k-means (25 iterations, seeded, one thread) and
      ``ScalarQuantizer``; projections are float64 products rounded to float32. At most
      :data:`MAX_TRAIN` vectors are used (a seeded subsample). Equal inputs and seed give the
      same bytes whatever the thread count (faiss's ``PCAMatrix`` and ``ITQMatrix`` did not:
      see :mod:`relattr_viz.codes._exact`).
    * **Small training sets** (a map of a few hundred images):

      - a PCA of ``n`` vectors has at most ``n - 1`` directions; when a code needs more (a
        27-byte code needs 216), the basis is completed with seeded random orthonormal directions
        orthogonal to the fitted ones (random projections of what the training set does not
        span), so the code keeps its size; ``pca_rank`` in :meth:`FittedCode.describe` says how
        many directions were fitted;
      - PQ's k-means needs a training vector per centroid: with fewer than 256 vectors each
        sub-quantizer gets the largest power of two of centroids not above ``n`` (e.g. 128 for a
        207-image map). Codes stay one byte per sub-quantizer (``b`` bytes, as stored);
        ``centroids`` and ``bits`` (``b log2(centroids)``) say how much of each byte is used;
      - fewer than 2 vectors, or a code needing more components than the feature has
        dimensions: :class:`~relattr_viz.errors.ConfigError`.

Public API (what the localization methods and the frontier call)
    * :func:`fit_code` ``(scheme, nbytes, train, seed)`` -> :class:`FittedCode` for any size
      from 1 to 64 bytes (``pca-sign``, ``itq``, ``pq``) and ``int8`` / ``float16``;
      :func:`fit_pca` fits a basis once that several codes can share (``basis=``).
    * :meth:`FittedCode.encode` ``(n, D)`` -> ``(n, nbytes)`` uint8 codes (their second axis is
      the size in bytes); :meth:`FittedCode.prepare_queries` and :meth:`FittedCode.distances`
      score queries against a :class:`~relattr_viz.packed_scan.PackedDatabase` of codes;
      :meth:`FittedCode.decode` gives the vectors of the L2 codes.
    * :func:`score_code` does all of it for one set of database and query features.
    * :func:`side_bytes`: the side information of a fit (mean, basis, rotation, centroids), in
      bytes, which the equal-bytes comparison reports beside the code bytes.
    * :func:`code_tensors` / :func:`codes_from_tensors`: a set of fits as plain arrays and
      metadata for the model file.
"""

from relattr_viz.codes._fit import MAX_CODE_BYTES as MAX_CODE_BYTES
from relattr_viz.codes._fit import MAX_TRAIN as MAX_TRAIN
from relattr_viz.codes._fit import PQ_SUBDIM as PQ_SUBDIM
from relattr_viz.codes._fit import FittedCode as FittedCode
from relattr_viz.codes._fit import PcaBasis as PcaBasis
from relattr_viz.codes._fit import Scheme as Scheme
from relattr_viz.codes._fit import fit_code as fit_code
from relattr_viz.codes._fit import fit_pca as fit_pca
from relattr_viz.codes._fit import pca_dims as pca_dims
from relattr_viz.codes._fit import pq_centroid_count as pq_centroid_count
from relattr_viz.codes._scan import hamming_distances as hamming_distances
from relattr_viz.codes._scan import scan_tables as scan_tables
from relattr_viz.codes._score import DatabaseView as DatabaseView
from relattr_viz.codes._score import EncodedSet as EncodedSet
from relattr_viz.codes._score import score_code as score_code
from relattr_viz.codes._side import side_bytes as side_bytes
from relattr_viz.codes._store import CodeFits as CodeFits
from relattr_viz.codes._store import code_tensors as code_tensors
from relattr_viz.codes._store import codes_from_tensors as codes_from_tensors
from relattr_viz.codes._store import fit_code_set as fit_code_set

__all__ = [
    "MAX_CODE_BYTES",
    "MAX_TRAIN",
    "PQ_SUBDIM",
    "CodeFits",
    "DatabaseView",
    "EncodedSet",
    "FittedCode",
    "PcaBasis",
    "Scheme",
    "code_tensors",
    "codes_from_tensors",
    "fit_code",
    "fit_code_set",
    "fit_pca",
    "hamming_distances",
    "pca_dims",
    "pq_centroid_count",
    "scan_tables",
    "score_code",
    "side_bytes",
]
