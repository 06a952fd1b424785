"""The matrix exponential of a stack of matrices, by scaling and squaring of its Taylor series.

The one matrix exponential of the package: the plant's integrator needs
e^{A h} of a 5 x 5 matrix once per rig and the batched loop once per member,
the Kalman estimator its zero-order hold, the identification its filters;
numpy has no ``expm`` and scipy is not a dependency of the core. Every product is written out element by element in a
fixed order, so a matrix's exponential does not depend on the others in its
stack: one rig alone and the same rig in a batch get the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from fjr_control.core.errors import InvalidArgumentError

Stack = NDArray[np.float64]
# ||A / 2^s||_1 <= 1/2: the Taylor remainder after 18 terms is below e^{1/2} 2^-19 / 19! ~ 3e-23,
# far below round-off, so the count is fixed.
SCALED_NORM = 0.5
TERMS = 18


def _product(x: Stack, y: Stack) -> Stack:
    """The product x @ y of every pair in the stacks, summed over k = 0, 1, ... in that order."""
    total = x[:, :, 0:1] * y[:, 0:1, :]
    for k in range(1, x.shape[2]):
        total = total + x[:, :, k : k + 1] * y[:, k : k + 1, :]
    return total


def expm(a: Stack) -> Stack:
    r"""Return :math:`e^{A}` of a square, finite matrix (n, n), or of each matrix of a stack (N, n, n).

    .. math::

        e^{A} = \left(\sum_{j=0}^{18} \frac{(A / 2^s)^j}{j!}\right)^{2^s},
        \qquad \lVert A / 2^s \rVert_1 \le 1/2

    with s chosen per matrix. Squaring multiplies the relative round-off by
    about 2^s: balance A first (a diagonal similarity) so that its norm is its
    spectral scale. A matrix with a non-finite entry gives all nan, and an
    exponential beyond the floats comes back with inf or nan entries, without
    a warning: the caller decides (the plant's
    integrator then refuses to advance, as for any state that leaves the
    finite numbers).
    """
    a = np.asarray(a, dtype=np.float64)
    if a.ndim == 2:
        single: Stack = expm(a[None])[0]
        return single
    if a.ndim != 3 or a.shape[1] != a.shape[2] or a.shape[0] == 0:
        raise InvalidArgumentError(f"expm needs a square matrix or a stack of them (N, n, n), got shape {a.shape}")
    # A matrix with a non-finite entry gets nan, the rest of its stack is computed: one bad member
    # of a batch (a Gauss-Newton trial of fjr identify, say) must not stop the others.
    with np.errstate(over="ignore", invalid="ignore"):
        norms = np.max(np.sum(np.abs(a), axis=1), axis=1)
    bad = ~np.isfinite(norms)  # a non-finite entry, or entries whose norm overflows
    a = np.where(bad[:, None, None], 0.0, a)
    norms = np.where(bad, 0.0, norms)
    squarings = [max(0, math.ceil(math.log2(float(norm) / SCALED_NORM))) if norm > SCALED_NORM else 0 for norm in norms]
    # Division by a power of two is exact: the scaled matrix is the one a lone matrix would get.
    scaled = a / np.array([2.0**s for s in squarings])[:, None, None]
    identity = np.broadcast_to(np.eye(a.shape[1]), a.shape)
    total = identity.copy()
    term = identity.copy()
    remaining = np.array(squarings)
    with np.errstate(over="ignore", invalid="ignore"):
        for j in range(1, TERMS + 1):
            term = _product(term, scaled) / j
            total = total + term
        while np.any(remaining > 0):
            total = np.where((remaining > 0)[:, None, None], _product(total, total), total)
            remaining -= 1
    total[bad] = np.nan
    return total
