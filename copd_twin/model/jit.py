"""The one place that decides how the numerical kernels are compiled.

Kernels are compiled with numba (cached on disk, so a node starts in well under a second after
the first run). ``COPD_TWIN_NO_JIT=1`` runs them as plain Python, for debugging.
"""

import hashlib
import os
import shutil
from pathlib import Path

import numba
from numba.core.caching import UserProvidedCacheLocator

_DISABLED = os.environ.get("COPD_TWIN_NO_JIT", "") not in ("", "0")
_PREFIX = "kernels-"
_KEEP = 4        # digests kept side by side: checkouts, worktrees and installs of other versions


def _model_digest() -> str:
    model = Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for src in sorted(model.glob("*.py")):
        digest.update(src.name.encode() + b"\0" + src.read_bytes())
    return digest.hexdigest()[:16]


def _writable(path: Path) -> bool:
    try:
        path.mkdir(parents=True, exist_ok=True)
        return os.access(path, os.W_OK)
    except OSError:
        return False


def _keyed_cache_dir() -> Path:
    """Numba checks a cached kernel against its own source file only, yet the kernels it calls
    from other modules are compiled into it: after a change to, say, transport.py, the cached
    process_window would run the old look-up. The cache is therefore kept in a directory named
    by a digest of all model sources, under NUMBA_CACHE_DIR if set, else the user's cache
    (``$XDG_CACHE_HOME/copd_twin``, ``~/.cache/copd_twin``), else the package's __pycache__.
    Every copy of the same sources (the checkout, a wheel or colcon install, a worktree) finds
    its kernels there (:class:`ByDigestLocator`); the least recently used digests beyond
    the newest ``_KEEP`` are removed."""
    model = Path(__file__).resolve().parent
    if numba.config.CACHE_DIR:
        base = Path(numba.config.CACHE_DIR)
    else:
        user = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "copd_twin"
        base = user if _writable(user) else model / "__pycache__"
    here = base / (_PREFIX + _model_digest())
    if _writable(here):
        os.utime(here)                     # used now: the cleanup keeps the recently used
        others = sorted((d for d in base.glob(_PREFIX + "*") if d != here),
                        key=lambda d: d.stat().st_mtime, reverse=True)
        for old in others[_KEEP - 1:]:
            shutil.rmtree(old, ignore_errors=True)
    return here


class ByDigestLocator(UserProvidedCacheLocator):
    """Numba's locator for NUMBA_CACHE_DIR without the hash of the source's absolute folder
    in the path: the digest folder already names the sources, so copies of them installed
    elsewhere share the compiled kernels (numba still checks each kernel's source file by
    its content)."""

    @classmethod
    def get_suitable_cache_subpath(cls, py_file):
        return os.path.basename(os.path.dirname(os.path.abspath(py_file)))


if not _DISABLED:
    numba.config.CACHE_DIR = str(_keyed_cache_dir())
    if not numba.config.CACHE_LOCATOR_CLASSES:       # unless the user chose locators
        numba.config.CACHE_LOCATOR_CLASSES = f"{__name__}.{ByDigestLocator.__name__}"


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
