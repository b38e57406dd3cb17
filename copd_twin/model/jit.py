"""The one place that decides how the numerical kernels are compiled.

Kernels are compiled with numba (cached on disk, so a node starts in well under a second after
the first run). ``COPD_TWIN_NO_JIT=1`` runs them as plain Python, for debugging.
"""

import os

import numba

_DISABLED = os.environ.get("COPD_TWIN_NO_JIT", "") not in ("", "0")


def kernel(fn):
    """Compile ``fn`` in nopython mode (fastmath off: results must be reproducible)."""
    if _DISABLED:
        return fn
    return numba.njit(cache=True, nogil=True)(fn)
