"""The one place that decides how the numerical kernels are compiled.

Kernels are compiled with numba (cached on disk, so a node starts in well under a second after
the first run). ``COPD_TWIN_NO_JIT=1`` runs them as plain Python, for debugging.
"""

import hashlib
import os
import shutil
from pathlib import Path

import numba

_DISABLED = os.environ.get("COPD_TWIN_NO_JIT", "") not in ("", "0")
_PREFIX = "kernels-"


def _keyed_cache_dir() -> Path:
    """Numba checks a cached kernel against its own source file only, yet the kernels it calls
    from other modules are compiled into it: after a change to, say, transport.py, the cached
    process_window would run the old look-up. The cache is therefore kept in a directory named
    by a digest of all model sources (under NUMBA_CACHE_DIR if set, else __pycache__), and the
    directories of older digests are removed."""
    model = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(model.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    base = Path(numba.config.CACHE_DIR) if numba.config.CACHE_DIR else model / "__pycache__"
    here = base / (_PREFIX + digest.hexdigest()[:16])
    if base.is_dir():
        for old in base.glob(_PREFIX + "*"):
            if old != here:
                shutil.rmtree(old, ignore_errors=True)
    return here


if not _DISABLED:
    numba.config.CACHE_DIR = str(_keyed_cache_dir())


def _compile(fn, **options):
    if _DISABLED:
        return fn
    return numba.njit(cache=True, nogil=True, error_model="numpy", **options)(fn)


def kernel(fn):
    """Compile ``fn`` in nopython mode (fastmath off: results must be reproducible).

    error_model 'numpy': a float division by zero gives inf / nan instead of raising, which
    spares a branch on every division of the inner loops (~15 % of the circulation step). The
    parameters are validated so that no divisor vanishes (params.relation_errors, BOUNDS), and
    a non-finite value that got through anyway is refused by the next block's input check.
    """
    return _compile(fn)


def inline_kernel(fn):
    """A :func:`kernel` that numba inlines into its callers (inline='always'): the small
    helpers of the per-step loops that take arrays. Called, each would count every array
    argument in and out with an atomic operation (numba's reference counts); inlined into a
    :func:`window_kernel`, none is counted."""
    return _compile(fn, inline="always")


def window_kernel(fn):
    """A :func:`kernel` compiled without numba's runtime (its private ``_nrt`` option: no
    reference counts, no allocation): the per-window kernels, which allocate nothing and only
    borrow their caller's arrays. With the runtime, each array an inner loop hands to a helper
    costs two atomic operations: some 20 per 1 ms step of the process, ~10 % of its time
    (perf, issue 28)."""
    return _compile(fn, _nrt=False)
