"""Jacobian rows of the measurement models: how a model clears its row before filling it."""

from kalnav_cli.core.jit import jit
from kalnav_cli.core.state import N_STATES


@jit
def clear_row(H):
    """Set every entry of the Jacobian row ``H`` (shape (n,)) to zero, in place.

    For the 8-state filter the length is tested first, so the compiled loop clears the row with
    a few stores instead of calling ``memset`` on a length known only at run time (``H[:] = 0.0``
    did: one call per scalar update).
    """
    if H.shape[0] == N_STATES:
        for i in range(N_STATES):
            H[i] = 0.0
    else:
        H[:] = 0.0
