"""The compiler of the replay loop.

Every function the loop calls is decorated with :func:`jit`: numba's ``njit`` with an on-disk
cache. Set ``NUMBA_DISABLE_JIT=1`` to run the very same source as plain Python; the tests
compare the two. This module is the only place numba is imported.

Numba invalidates a cached function only when *its own* file changes, not when a function it
calls (in another file) does, so a cache could serve a loop compiled against old models. The
cache therefore lives in a folder named after a digest of every compiled module's source:
``$XDG_CACHE_HOME/kalnav/numba-<digest>`` (``~/.cache`` by default; the temp folder when that
is not writable), or ``$NUMBA_CACHE_DIR`` when the user sets it. A read-only install location
is never written to.
"""

import hashlib
import os
import tempfile
from pathlib import Path

import numba

#: Packages whose functions are compiled (their sources make the cache digest).
COMPILED_PACKAGES = ("core", "models", "replay")


def _source_digest() -> str:
    package = Path(__file__).resolve().parent.parent
    digest = hashlib.sha256()
    for name in COMPILED_PACKAGES:
        for path in sorted((package / name).glob("*.py")):
            digest.update(path.name.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _cache_dir() -> str:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    leaf = Path("kalnav") / f"numba-{_source_digest()}"
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    for root in (base, Path(tempfile.gettempdir())):
        try:
            (root / leaf).mkdir(parents=True, exist_ok=True)
            return str(root / leaf)
        except OSError:
            continue
    return str(Path(tempfile.gettempdir()) / leaf)


#: Where the compiled functions are cached (module docstring).
CACHE_DIR = _cache_dir()
numba.config.CACHE_DIR = CACHE_DIR

# LLVM's SLP vectorizer (straight-line code packed into vector instructions; on at -O2 in
# clang, off by default in numba): the covariance update's rows are written out for it
# (:func:`~kalnav_cli.core.ekf._subtract_outer_8`). It changes no result (no reassociation).
# numba reads the setting when it optimises a function, so it applies to what is compiled after
# this import, in this process.
numba.config.SLP_VECTORIZE = 1


def _noalias_option() -> dict:
    """The decorator option that compiles a function's array arguments as ``noalias``, or none.

    Numba's compiler has the flag (``Flags.noalias``: LLVM's ``noalias`` on every pointer
    argument, which numba's own parallel lowering sets when it has proved the arrays distinct),
    but its decorators do not expose it (numba PR 9108 proposed that and was left). This maps a
    private option name onto the flag. Where a numba release lacks the parts, nothing is mapped
    and the loop compiles as before: same results, slower.
    """
    try:
        from numba.core.cpu import CPUTargetOptions
        from numba.core.options import TargetOptions
    except ImportError:
        return {}
    if not hasattr(CPUTargetOptions, "_kalnav_noalias"):
        CPUTargetOptions._kalnav_noalias = TargetOptions.Mapping("noalias")
    return {"_kalnav_noalias": True}


_NOALIAS = _noalias_option()


def jit(func):
    """Compile ``func`` in nopython mode with caching; the plain function under NUMBA_DISABLE_JIT.

    ``inline="always"``: every function is inlined into its callers at numba's level, so the
    loop is one function with no calls carrying arrays (measured on the 1-hour bench log: the
    loop 1.5x faster, the first-run compile about twice as long, 30 s instead of 16 s).
    ``nogil=True``: the compiled loop releases the GIL, so the output writer's thread encodes and
    writes the previous chunk meanwhile. ``error_model="numpy"``: a division by zero gives inf
    or NaN, as in NumPy, instead of a test and a raised exception around every division
    (measured: a predict took 1.6x as long with the tests). The loop checks its results for
    finiteness itself (ledger reason ``innovation_invalid``, the covariance check).
    """
    return numba.njit(cache=True, nogil=True, error_model="numpy", inline="always")(func)


def jit_cold(func):
    """:func:`jit` for a function the loop calls rarely (a recovery, an event record, the
    zero-velocity pseudo-measurement): compiled on its own and called, not inlined, so that it
    does not grow the loop's hot code. The other options are :func:`jit`'s."""
    return numba.njit(cache=True, nogil=True, error_model="numpy")(func)


def jit_loop(func):
    """:func:`jit` for the replay loop itself (the outermost compiled function), without numba's
    reference counting (``_nrt=False``).

    Inlined helpers bind their array arguments to new variables, and numba counts references
    to each such variable (an atomic increment and decrement) wherever its pruning pass cannot
    prove the pair redundant, which in a loop with branches is most places: measured on the
    1-hour bench log, over half the loop's time went to those counts (loop 0.44 s -> 0.22 s
    without them). Without reference counting nothing the loop compiles may allocate an array
    (every scratch buffer is made by the caller; models work on scalars and tuples) or copy one
    by slice assignment; numba rejects such code at compile time ("NRT required but not
    enabled"). Functions the loop calls, cold ones too, are compiled under the same option.

    The loop's array arguments are declared ``noalias`` (:func:`_noalias_option`): no two of
    them share memory, which :func:`~kalnav_cli.replay.engine.run_filter` guarantees (each is an
    array of its own or a buffer of its own), so the compiler may keep values in registers
    across stores into another array and vectorise the updates of P. Measured on the 1-hour
    bench log: the loop about 5 % faster. A caller that passed overlapping arrays would get
    undefined results; ``tests/test_compiled.py`` compares the compiled loop with the same
    source run as Python.
    """
    return numba.njit(cache=True, nogil=True, error_model="numpy", _nrt=False, **_NOALIAS)(func)


def is_cached(function) -> bool:
    """Whether the on-disk cache holds compiled code of ``function`` (decorated here), so that
    its first call loads it instead of compiling: False on the first run after an install or an
    upgrade (the cache folder is named after the sources), when the loop takes 75-90 s to
    compile on the bench machine. Reads the index file numba's cache keeps for the function (an
    internal of numba's caching: where that is not there, and under ``NUMBA_DISABLE_JIT``,
    True)."""
    try:
        index_path = function._cache._cache_file._index_path
    except AttributeError:
        return True
    return os.path.exists(index_path)

