"""Matrix exponentials of many small matrices at once.

The zero-order-hold discretisation of the libration feedback needs ``exp(M h)`` for one
11 x 11 block per control period of a plan: thousands per plan. ``scipy.linalg.expm``
takes a stack but computes its Pade approximant one matrix at a time, in Python. Over a
control period ``|M h|`` is small, so a Taylor series after scaling and squaring, with
every step a batched matrix product, is as accurate and much faster.
"""

from __future__ import annotations

import math

import numpy as np

# Scaled norms are brought to at most this, and the series is cut where its remainder
# bound theta^(p+1) / (p+1)! falls below _TRUNCATION (p = 14 at the largest theta).
_SCALED_NORM = 0.5
_TRUNCATION = 1e-17


def _order(theta: float) -> int:
    order, term = 1, theta
    while term * theta / (order + 1) > _TRUNCATION:
        order += 1
        term *= theta / order
    return order


def expm_stack(matrices: np.ndarray) -> np.ndarray:
    """Return ``exp(M)`` of every matrix of a stack.

    Parameters
    ----------
    matrices : numpy.ndarray
        Square matrices, shape (K, n, n).

    Returns
    -------
    numpy.ndarray
        Their exponentials, same shape.

    Raises
    ------
    ValueError
        If the stack is not (K, n, n) or holds a non-finite entry.
    """
    m = np.asarray(matrices, dtype=float)
    if m.ndim != 3 or m.shape[1] != m.shape[2]:
        raise ValueError(f'expected a stack of square matrices (K, n, n), got {m.shape}')
    if not np.all(np.isfinite(m)):
        raise ValueError('expm_stack: the matrices hold a non-finite entry')
    if m.shape[0] == 0:
        return m.copy()
    # One scaling for the whole stack (its largest 1-norm): squaring a smaller matrix more
    # often than it needs costs no accuracy that matters here.
    norm = float(np.max(np.abs(m).sum(axis=1)))
    squarings = max(0, math.ceil(math.log2(norm / _SCALED_NORM))) if norm > 0.0 else 0
    x = m / 2.0 ** squarings
    eye = np.broadcast_to(np.eye(m.shape[1]), m.shape)
    order = _order(norm / 2.0 ** squarings)
    # Horner: I + X (I + X/2 (I + X/3 (...))), in two buffers (the same arithmetic).
    result = eye + x / order
    spare = np.empty_like(result)
    for k in range(order - 1, 0, -1):
        np.matmul(x, result, out=spare)
        spare /= k
        spare += eye
        result, spare = spare, result
    for _ in range(squarings):
        np.matmul(result, result, out=spare)
        result, spare = spare, result
    return result
