"""The compiler of the replay loop.

Every function the loop calls is decorated with :func:`jit`: numba's ``njit`` with an on-disk
cache (next to the module, or numba's per-user cache directory when the install location is
read-only). Set ``NUMBA_DISABLE_JIT=1`` to run the very same source as plain Python; the tests
compare the two. This module is the only place numba is imported.
"""

import numba


def jit(func):
    """Compile ``func`` in nopython mode with caching; the plain function under NUMBA_DISABLE_JIT."""
    return numba.njit(cache=True)(func)
