"""Reading descriptor files made elsewhere (hloc's HDF5, .npy + names, .npz): what is read, and
each bad input refused in one line naming the file, before any data is loaded (issue 30)."""

from __future__ import annotations

import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from relattr_viz.errors import ConfigError, DatasetError
from relattr_viz.runs import descriptor_files as files
from relattr_viz.runs.descriptor_files import ExternalSpec, names_file, read_descriptor_file

NAMES = ["a.jpg", "b.jpg", "c.jpg"]


def _npy(tmp_path: Path, vectors: np.ndarray, names: list[str] = NAMES) -> Path:
    path = tmp_path / "d.npy"
    np.save(path, vectors, allow_pickle=True)
    names_file(path).write_text("".join(n + "\n" for n in names))
    return path


def _h5(tmp_path: Path, rows: dict[str, np.ndarray]) -> Path:
    h5py = pytest.importorskip("h5py", reason="hloc's HDF5 layout needs h5py (the hloc extra)")
    path = tmp_path / "global-feats.h5"
    with h5py.File(path, "w") as fd:
        for name, vec in rows.items():
            fd.create_group(name).create_dataset("global_descriptor", data=vec)
    return path


def test_each_format_reads_the_same_names_and_vectors(tmp_path: Path) -> None:
    vectors = np.arange(12, dtype=np.float32).reshape(3, 4)
    npy = _npy(tmp_path, vectors)
    npz = tmp_path / "d.npz"
    np.savez(npz, descriptors=vectors, names=np.array(NAMES))
    h5 = _h5(tmp_path, {f"db/{n}": v for n, v in zip(NAMES, vectors, strict=True)})
    for path in (npy, npz):
        got = read_descriptor_file(path)
        assert got.names == tuple(NAMES) and np.array_equal(got.vectors, vectors) and got.dim == 4
    got = read_descriptor_file(h5)  # nested groups named as hloc names them
    assert sorted(got.names) == [f"db/{n}" for n in NAMES]
    assert np.array_equal(got.vectors[list(got.names).index("db/b.jpg")], vectors[1])


def test_a_npy_whose_data_are_shorter_than_its_header_says_is_refused(tmp_path: Path) -> None:
    """A .npy cut short (its header declares 3 x 4 float32, 48 bytes; it holds 20): one line, not
    numpy's 'cannot reshape' traceback; a FIFO under the name is refused without blocking."""
    path = _npy(tmp_path, np.arange(12, dtype=np.float32).reshape(3, 4))
    path.write_bytes(path.read_bytes()[:-28])
    with pytest.raises(DatasetError, match="truncated or damaged") as err:
        read_descriptor_file(path)
    assert str(path) in str(err.value)
    fifo = tmp_path / "f.npy"
    os.mkfifo(fifo)
    names_file(fifo).write_text("".join(n + "\n" for n in NAMES))
    with pytest.raises(DatasetError, match="not a file"):
        read_descriptor_file(fifo)


def test_integer_vectors_become_float32(tmp_path: Path) -> None:
    got = read_descriptor_file(_npy(tmp_path, np.ones((3, 2), dtype=np.int16)))
    assert got.vectors.dtype == np.float32


@pytest.mark.parametrize(
    ("names", "match"),
    [(["a.jpg", "a.jpg", "c.jpg"], "appear more than once"), (["a.jpg", "b.jpg"], "2 names for 3")],
)
def test_duplicate_or_missing_names_are_refused(tmp_path: Path, names: list[str], match: str) -> None:
    path = _npy(tmp_path, np.zeros((3, 2), np.float32), names)
    with pytest.raises(DatasetError, match=match) as err:
        read_descriptor_file(path)
    assert str(path) in str(err.value) and "\n" not in str(err.value)


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_nan_or_infinite_rows_are_refused_naming_the_first(tmp_path: Path, bad: float) -> None:
    vectors = np.zeros((3, 2), np.float32)
    vectors[1, 0] = bad
    with pytest.raises(DatasetError, match=r"1 descriptor row\(s\) hold NaN or infinite.*'b.jpg'"):
        read_descriptor_file(_npy(tmp_path, vectors))


def test_a_non_numeric_dtype_is_refused(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="not a number type"):
        read_descriptor_file(_npy(tmp_path, np.array([["x", "y"]] * 3)))
    with pytest.raises(DatasetError, match="not a number type"):
        read_descriptor_file(_npy(tmp_path, np.zeros((3, 2), dtype=complex)))


def test_a_pickled_object_array_is_refused_before_it_is_loaded(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _npy(tmp_path, np.array([[object(), 1]] * 3, dtype=object))
    loads: list[object] = []
    monkeypatch.setattr(pickle, "load", lambda *a, **k: loads.append(a))  # would run code
    monkeypatch.setattr(np, "load", lambda *a, **k: loads.append(a))
    with pytest.raises(DatasetError, match="Python objects"):
        read_descriptor_file(path)
    assert loads == []  # the header alone decided


def test_the_size_limit_is_checked_from_the_header_before_reading(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _npy(tmp_path, np.zeros((3, 4), np.float32))
    monkeypatch.setattr(files, "MAX_IMPORT_BYTES", 47)  # 3 x 4 x 4 = 48 bytes
    monkeypatch.setattr(np, "load", lambda *a, **k: pytest.fail("read before the size check"))
    with pytest.raises(DatasetError, match="48 bytes, more than the 47"):
        read_descriptor_file(path)


def test_a_vector_per_row_is_required(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match=r"shape \(3,\)"):
        read_descriptor_file(_npy(tmp_path, np.zeros(3, np.float32)))


def test_npz_needs_both_arrays_and_text_names(tmp_path: Path) -> None:
    path = tmp_path / "d.npz"
    np.savez(path, descriptors=np.zeros((3, 2), np.float32))
    with pytest.raises(DatasetError, match="no 'names' array"):
        read_descriptor_file(path)
    np.savez(path, descriptors=np.zeros((3, 2), np.float32), names=np.arange(3))
    with pytest.raises(DatasetError, match="1-D text"):
        read_descriptor_file(path)


def test_a_npy_without_its_names_list_and_other_suffixes_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "alone.npy"
    np.save(path, np.zeros((3, 2), np.float32))
    with pytest.raises(DatasetError, match=r"no names list beside it: alone\.names\.txt"):
        read_descriptor_file(path)
    other = tmp_path / "d.csv"
    other.write_text("x")
    with pytest.raises(DatasetError, match="not a descriptor file"):
        read_descriptor_file(other)
    with pytest.raises(DatasetError, match="does not exist"):
        read_descriptor_file(tmp_path / "missing.h5")


def test_hdf5_bad_inputs(tmp_path: Path) -> None:
    path = _h5(tmp_path, {"a.jpg": np.zeros(4, np.float32), "b.jpg": np.zeros(3, np.float32)})
    with pytest.raises(DatasetError, match="differ in size"):
        read_descriptor_file(path)
    path = _h5(tmp_path, {"a.jpg": np.array([1.0, np.nan])})
    with pytest.raises(DatasetError, match="NaN or infinite"):
        read_descriptor_file(path)
    path.write_bytes(b"not hdf5 at all")
    with pytest.raises(DatasetError, match="not a readable HDF5"):
        read_descriptor_file(path)


def test_ext_specs_parse_and_refuse_bad_names() -> None:
    spec = ExternalSpec.parse("net_vlad=db.h5,q.h5")
    assert spec.name == "net_vlad" and spec.files == (Path("db.h5"), Path("q.h5"))
    assert ExternalSpec.parse("x=all.h5").files == (Path("all.h5"),)
    for text in ("nofile", "a=", "a=x,,y", "has-dash=x.h5", "a=1,2,3"):
        with pytest.raises(ConfigError):
            ExternalSpec.parse(text)
