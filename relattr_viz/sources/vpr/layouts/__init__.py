"""The common place-recognition layouts whose images carry no position, read as sessions.

Recognised layouts (:func:`~.detect.detect_layout`; :data:`~.detect.LAYOUTS` says them in one
line), one module each:

- ``place-folders`` (:mod:`.place_folders`): place = subfolder. ``<root>/<place>/*.jpg``, or with
  condition folders ``<root>/<place>/<condition>/*.jpg`` (e.g. ``webcams-daynight/<camera>/{day,
  night}``); a session is one condition of every place (``condition``), the root is what is given.
- ``same-name`` (:mod:`.same_name`): the same file name is the same place across condition folders,
  ``<root>/<condition>/<name>.jpg`` (Nordland's seasons, GardensPoint's ``day_left``/``night_right``);
  a session is one condition folder, its places the file names (without extension) of all the
  condition folders beside it.
- ``vpr-bench`` (:mod:`.vpr_bench`): VPR-Bench's dataset folders, ``<root>/ref/``, ``<root>/query/``
  and ``<root>/ground_truth_new.npy``; a session is ``ref/`` or ``query/``. Each reference image is
  a place; a query's place (where its made-up position goes) is its first (lowest-index) matching
  reference, and its positives are every matching reference (``positives: list``). Indices count the images
  of each folder sorted by file name. The ground truth is read with ``allow_pickle=False`` only:
  VPR-Bench writes it as a pickled object array, which is refused (unpickling can run code); a
  plain integer array is accepted: ``(queries,)``, each query's reference index, or ``(pairs, 2)``,
  rows of (query index, reference index).

The place layouts' positives are the same place (``positives: place``); each frame's place ids
(indices into ``places``) are written on ``/positives``. None of these gives positions: each place
gets its own cell of a made-up grid (place ``k`` of the
dataset's sorted places at the centre of cell ``k``, cells of :data:`~.session.CELL_M` metres) and
its own made-up position there; times are synthetic, one second apart. The summary and the metadata
(``positions: made-up``, ``places``) say so. A session converted with ``--grid-from`` takes its
places' cells from the reference's ``places`` list, so a query session and its database agree
(:class:`~.session.PlaceLayoutSource`, which every layout gives). :mod:`.scan` lists a folder's
images and subfolders for them all.
"""

from relattr_viz.sources.vpr.layouts.detect import LAYOUTS, detect_layout
from relattr_viz.sources.vpr.layouts.session import CELL_M, PlaceImage, PlaceLayoutSource, made_up_grid
from relattr_viz.sources.vpr.layouts.vpr_bench import GROUND_TRUTH_NAME, SKIP_NO_MATCH, read_ground_truth

__all__ = [
    "CELL_M",
    "GROUND_TRUTH_NAME",
    "LAYOUTS",
    "SKIP_NO_MATCH",
    "PlaceImage",
    "PlaceLayoutSource",
    "detect_layout",
    "made_up_grid",
    "read_ground_truth",
]
