"""hloc's readers, as its source has them (``hloc/utils/parsers.py`` ``parse_retrieval``,
``hloc/utils/io.py`` ``list_h5_names``, ``hloc/pairs_from_retrieval.py`` ``get_descriptors``),
without hloc or torch: what a test reads back must be what hloc would read."""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def list_h5_names(path: Path) -> list[str]:
    import h5py

    names: list[str] = []
    with h5py.File(str(path), "r", libver="latest") as fd:

        def visit_fn(_: str, obj: Any) -> None:
            if isinstance(obj, h5py.Dataset):
                names.append(obj.parent.name.strip("/"))

        fd.visititems(visit_fn)
    return list(set(names))


def get_descriptors(names: list[str], path: Path, key: str = "global_descriptor") -> np.ndarray:
    import h5py

    desc = []
    with h5py.File(str(path), "r", libver="latest") as fd:
        for n in names:
            desc.append(fd[n][key].__array__())
    return np.stack(desc, 0).astype(np.float32)  # hloc: torch.from_numpy(...).float()


def parse_retrieval(path: Path) -> dict[str, list[str]]:
    retrieval: dict[str, list[str]] = defaultdict(list)
    with Path(path).open() as f:  # hloc: open(path, 'r')
        for p in f.read().rstrip("\n").split("\n"):
            if len(p) == 0:
                continue
            q, r = p.split()
            retrieval[q].append(r)
    return dict(retrieval)
