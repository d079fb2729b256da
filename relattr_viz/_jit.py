"""The project's compiled kernels go through :func:`kernel`: numba's ``njit`` with fixed settings.

numba (https://numba.pydata.org) compiles the few inner loops that numpy cannot express without
extra passes over memory (nibble-wise L1 scans, tie-aware AP from per-distance counts). Kernels
are compiled on first use and cached on disk (numba's cache: beside the module when writable,
else in the user cache directory), so a later process loads them instead of compiling again.

Kernels never hold Python objects, run on the calling thread and release the GIL (``nogil``), so
callers parallelise at a coarse grain (whole trials on a thread pool). Fine-grained fork-join
inside a kernel was measured 15x slower whenever another job held one of the two cores.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar, cast

import numba

__all__ = ["inline_kernel", "kernel"]

F = TypeVar("F", bound=Callable[..., Any])


def kernel(fn: F) -> F:
    """Compile ``fn`` in nopython mode, single-threaded, GIL released, cached on disk."""
    return cast(F, numba.njit(cache=True, nogil=True, boundscheck=False)(fn))


def inline_kernel(fn: F) -> F:
    """Like :func:`kernel`, inlined into its callers by numba (so LLVM can vectorise through it)."""
    return cast(F, numba.njit(cache=True, nogil=True, boundscheck=False, inline="always")(fn))
