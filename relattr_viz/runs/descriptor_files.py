"""Reading descriptor files computed elsewhere: hloc's global-features HDF5, a ``.npy`` matrix
with its names list, or a ``.npz`` holding both.

- ``FILE.h5`` / ``FILE.hdf5``: hloc's layout, one group per image name (a name with ``/`` is a
  nested group, as h5py makes it), each with a 1-D ``global_descriptor`` dataset; other datasets
  of a group are ignored, as hloc ignores them.
- ``FILE.npy``: an ``(n, d)`` matrix, row ``i`` the image named on line ``i`` of
  ``FILE.names.txt`` (UTF-8, one name a line) beside it.
- ``FILE.npz``: arrays ``descriptors`` ``(n, d)`` and ``names`` ``(n,)`` (text), as
  ``relattr-viz export`` writes them.

Nothing is loaded in a way that can run code: ``np.load(..., allow_pickle=False)`` only, and the
``.npy`` header (or each ``.npz`` member's, or each HDF5 dataset's shape) is read and checked
against :data:`~relattr_viz.limits.MAX_IMPORT_BYTES` before any data. Every refusal is one
:class:`~relattr_viz.errors.DatasetError` naming the file.
"""

from __future__ import annotations

import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import numpy.typing as npt

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.infiles import NpyHeader, read_npy
from relattr_viz.limits import MAX_IMPORT_BYTES, MAX_IMPORT_DIMS
from relattr_viz.localization.methods import EXTERNAL_NAME

#: bytes a .npy file may hold beyond its data (its header)
_NPY_HEADER_ROOM = 1 << 20

__all__ = [
    "HDF5_SUFFIXES",
    "HLOC_KEY",
    "DescriptorFile",
    "ExternalSpec",
    "external_inputs",
    "names_file",
    "read_descriptor_file",
]

#: the dataset hloc keeps a global descriptor in, one per image group
HLOC_KEY = "global_descriptor"
HDF5_SUFFIXES = (".h5", ".hdf5")


@dataclass(frozen=True)
class DescriptorFile:
    """One file's descriptors: row ``i`` of ``vectors`` (float16, float32 or float64) is the image
    ``names[i]``."""

    path: Path
    names: tuple[str, ...]
    vectors: npt.NDArray[np.floating[Any]]

    @property
    def dim(self) -> int:
        return int(self.vectors.shape[1])


@dataclass(frozen=True)
class ExternalSpec:
    """One imported descriptor: its name (the method is ``ext-<name>``) and its file, or its
    database file and its query file."""

    name: str
    files: tuple[Path, ...]

    def __post_init__(self) -> None:
        if EXTERNAL_NAME.fullmatch(self.name) is None:
            raise ConfigError(
                f"names a descriptor {self.name!r}: use 1 to 32 letters, digits or underscores "
                "(no dash), starting with a letter or digit",
                option="ext",
            )
        if len(self.files) not in (1, 2):
            raise ConfigError(
                f"takes one file (both sessions) or two (database,queries) for {self.name}", option="ext"
            )

    @classmethod
    def parse(cls, text: str) -> ExternalSpec:
        """``NAME=FILE`` or ``NAME=DB_FILE,QUERY_FILE``."""
        name, sep, files = text.partition("=")
        parts = [p for p in files.split(",")] if sep else []
        if not sep or not parts or any(not p.strip() for p in parts):
            raise ConfigError(f"must be NAME=FILE or NAME=DB_FILE,QUERY_FILE, got {text!r}", option="ext")
        return cls(name.strip(), tuple(Path(p.strip()) for p in parts))


def external_inputs(specs: Sequence[ExternalSpec]) -> list[tuple[str, Path]]:
    """The files the imports read, as ``(what, path)``: no output may replace one."""
    return [(f"descriptor file of {s.name}", f) for s in specs for f in s.files]


def names_file(path: Path) -> Path:
    """The names list beside a ``.npy`` matrix: ``FILE.names.txt`` for ``FILE.npy``."""
    return path.with_name(path.name[: -len(".npy")] + ".names.txt")


def _check_dtype(dtype: np.dtype[Any], path: Path, what: str) -> None:
    if dtype.hasobject:
        raise DatasetError(
            f"{what} holds Python objects (a pickled array); only plain numeric arrays are read", path
        )
    if dtype.kind not in "fiu":
        raise DatasetError(f"{what} has dtype {dtype}, not a number type (float or integer)", path)


def _check_shape(shape: tuple[int, ...], dtype: np.dtype[Any], path: Path, what: str) -> None:
    if len(shape) != 2 or shape[0] < 1 or not 1 <= shape[1] <= MAX_IMPORT_DIMS:
        raise DatasetError(
            f"{what} has shape {shape}; expected (images, dimensions) with 1..{MAX_IMPORT_DIMS:,} dimensions",
            path,
        )
    size = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
    if size > MAX_IMPORT_BYTES:
        raise DatasetError(
            f"{what} would take {size:,} bytes, more than the {MAX_IMPORT_BYTES:,} read at most", path
        )


def _npy_header(fh: IO[bytes], path: Path, what: str) -> tuple[tuple[int, ...], np.dtype[Any]]:
    """The shape and dtype of a ``.npy`` stream, from its header alone."""
    try:
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    except (ValueError, OSError, SyntaxError) as exc:
        raise DatasetError(f"{what} is not a readable .npy array ({exc})", path) from None
    return tuple(int(s) for s in shape), np.dtype(dtype)


def _finite_floats(vectors: npt.NDArray[Any], names: tuple[str, ...], path: Path) -> npt.NDArray[Any]:
    """``vectors`` as floats (integers as float32), every row finite."""
    if vectors.dtype.kind in "iu":
        vectors = vectors.astype(np.float32)
    bad = ~np.isfinite(vectors).all(axis=1)
    if bad.any():
        first = int(np.flatnonzero(bad)[0])
        raise DatasetError(
            f"{int(bad.sum())} descriptor row(s) hold NaN or infinite values (first: {names[first]!r})",
            path,
        )
    return vectors


def _checked(path: Path, names: list[str], vectors: npt.NDArray[Any]) -> DescriptorFile:
    if len(names) != vectors.shape[0]:
        raise DatasetError(f"has {len(names)} names for {vectors.shape[0]} descriptor rows", path)
    seen: dict[str, int] = {}
    for n in names:
        seen[n] = seen.get(n, 0) + 1
    twice = [n for n, c in seen.items() if c > 1]
    if twice:
        raise DatasetError(f"{len(twice)} name(s) appear more than once (first: {twice[0]!r})", path)
    return DescriptorFile(path, tuple(names), _finite_floats(vectors, tuple(names), path))


def _read_names(path: Path, what: Path) -> list[str]:
    if not path.is_file():
        raise DatasetError(f"has no names list beside it: {path.name} (one image name a line)", what)
    if path.stat().st_size > MAX_IMPORT_BYTES:
        raise DatasetError(f"is larger than the {MAX_IMPORT_BYTES:,} bytes read at most", path)
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise DatasetError("is not UTF-8 text (one image name a line)", path) from None
    return [line for line in text.splitlines() if line.strip()]


def _read_npy(path: Path) -> DescriptorFile:
    """A ``.npy`` matrix, read by :func:`~relattr_viz.infiles.read_npy`: a regular file, its
    header checked (dtype, shape, and that the file holds the bytes it declares) before its data."""

    def check(header: NpyHeader) -> None:
        _check_dtype(header.dtype, path, "the matrix")
        _check_shape(header.shape, header.dtype, path, "the matrix")

    vectors = read_npy(path, DatasetError, MAX_IMPORT_BYTES + _NPY_HEADER_ROOM, check)
    return _checked(path, _read_names(names_file(path), path), vectors)


def _npz_member(archive: zipfile.ZipFile, key: str, path: Path) -> tuple[tuple[int, ...], np.dtype[Any]]:
    member = f"{key}.npy"
    if member not in archive.namelist():
        raise DatasetError(f"has no {key!r} array (expected 'descriptors' and 'names')", path)
    with archive.open(member) as fh:
        return _npy_header(fh, path, f"its {key!r} array")


def _read_npz(path: Path) -> DescriptorFile:
    try:
        with zipfile.ZipFile(path) as archive:
            shape, dtype = _npz_member(archive, "descriptors", path)
            name_shape, name_dtype = _npz_member(archive, "names", path)
    except zipfile.BadZipFile:
        raise DatasetError("is not a readable .npz archive", path) from None
    _check_dtype(dtype, path, "its 'descriptors' array")
    _check_shape(shape, dtype, path, "its 'descriptors' array")
    if name_dtype.hasobject or name_dtype.kind != "U" or len(name_shape) != 1:
        raise DatasetError(
            f"its 'names' array must be 1-D text (numpy 'U'), got {name_dtype} of shape {name_shape}", path
        )
    if int(np.prod(name_shape, dtype=np.int64)) * name_dtype.itemsize > MAX_IMPORT_BYTES:
        raise DatasetError(
            f"its 'names' array is larger than the {MAX_IMPORT_BYTES:,} bytes read at most", path
        )
    with np.load(path, allow_pickle=False) as data:
        vectors, names = data["descriptors"], [str(n) for n in data["names"]]
    return _checked(path, names, vectors)


def _hloc_datasets(fd: Any) -> list[tuple[str, Any]]:
    """``(image name, dataset)`` of every ``global_descriptor``, found as hloc finds them (the
    dataset's parent group, less the leading ``/``)."""
    import h5py

    found: list[tuple[str, Any]] = []

    def visit(_name: str, obj: Any) -> None:
        if isinstance(obj, h5py.Dataset) and obj.name.rsplit("/", 1)[-1] == HLOC_KEY:
            found.append((obj.parent.name.strip("/"), obj))

    fd.visititems(visit)
    return found


def _read_hdf5(path: Path) -> DescriptorFile:
    try:
        import h5py
    except ImportError:
        raise DatasetError(
            "is an HDF5 file, which needs h5py: pip install 'relattr-viz[hloc]'", path
        ) from None
    try:
        with h5py.File(path, "r") as fd:
            found = _hloc_datasets(fd)
            if not found:
                raise DatasetError(f"holds no {HLOC_KEY!r} dataset (hloc's global-features layout)", path)
            dtypes = {ds.dtype for _n, ds in found}
            dims = {int(np.prod(ds.shape, dtype=np.int64)) for _n, ds in found}
            for dt in dtypes:
                _check_dtype(np.dtype(dt), path, f"a {HLOC_KEY!r} dataset")
            if len(dims) > 1:
                raise DatasetError(f"its {HLOC_KEY!r} datasets differ in size: {sorted(dims)[:4]}", path)
            dtype = np.result_type(*dtypes)
            _check_shape((len(found), dims.pop()), dtype, path, f"its {HLOC_KEY!r} datasets")
            vectors = np.stack([np.asarray(ds[()], dtype=dtype).reshape(-1) for _n, ds in found])
    except OSError as exc:
        raise DatasetError(f"is not a readable HDF5 file ({exc})", path) from None
    return _checked(path, [n for n, _ds in found], vectors)


def read_descriptor_file(path: Path) -> DescriptorFile:
    """The descriptors of one file (module doc), by its suffix; DatasetError naming the file for
    anything else, a file too large, or contents that are not finite numeric vectors with
    distinct names."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError("does not exist (or is not a file)", path)
    suffix = path.suffix.lower()
    if suffix in HDF5_SUFFIXES:
        return _read_hdf5(path)
    if suffix == ".npz":
        return _read_npz(path)
    if suffix == ".npy":
        return _read_npy(path)
    raise DatasetError(
        "is not a descriptor file: expected hloc's .h5 (global features), .npy (with FILE.names.txt) "
        "or .npz (descriptors and names)",
        path,
    )
