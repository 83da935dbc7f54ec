r"""The transition tracker's limb corrections, compiled (numba): one damped least-squares step
per point, on the columns of its own limb.

Why compiled: each step is a 3 x 3 symmetric positive-definite solve and two small products,
a few hundred flops; as numpy calls (a stack, an eye, a batched solve, one product per
point) they cost some 30 us a tick, a tenth of the tracker's, most of it numpy's per-call
overhead (docs/control.md, "Compiled kernels"). Here the solve is a hand-written 3 x 3 Cholesky
factorisation: its damping makes the matrix positive definite, so no pivoting is needed.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = ["limb_corrections"]


@njit(cache=True)
def limb_corrections(
    jacobians: np.ndarray,
    columns: np.ndarray,
    displacements_world: np.ndarray,
    damping_m: float,
) -> np.ndarray:
    r"""(k, n) joint steps that move k points by ``displacements_world`` (k, 3) m, to first
    order.

    ``jacobians`` (k, 3, nv): each point's linear velocity Jacobian, world axes;
    ``columns`` (k, n): the columns of v of each point's limb (base and other limbs held),
    padded with -1 after a limb shorter than n (its steps there are 0). Damped least squares:
    :math:`\delta_i = J_i^\top (J_i J_i^\top + \lambda^2 I)^{-1} d_i` with
    :math:`\lambda` = ``damping_m`` > 0. The tracker re-solves them every tick from the
    plan's q, so the first-order error does not accumulate.
    """
    k, n = columns.shape
    out = np.zeros((k, n))
    damping2 = damping_m * damping_m
    g = np.empty((3, 3))
    low = np.zeros((3, 3))
    w = np.empty(3)
    for i in range(k):
        for a in range(3):
            for b in range(a, 3):
                total = 0.0
                for c in range(n):
                    col = columns[i, c]
                    if col >= 0:
                        total += jacobians[i, a, col] * jacobians[i, b, col]
                g[a, b] = total
                g[b, a] = total
            g[a, a] += damping2
        # g = L L^T, then L y = d and L^T w = y.
        low[0, 0] = math.sqrt(g[0, 0])
        low[1, 0] = g[1, 0] / low[0, 0]
        low[2, 0] = g[2, 0] / low[0, 0]
        low[1, 1] = math.sqrt(g[1, 1] - low[1, 0] ** 2)
        low[2, 1] = (g[2, 1] - low[2, 0] * low[1, 0]) / low[1, 1]
        low[2, 2] = math.sqrt(g[2, 2] - low[2, 0] ** 2 - low[2, 1] ** 2)
        d = displacements_world[i]
        y0 = d[0] / low[0, 0]
        y1 = (d[1] - low[1, 0] * y0) / low[1, 1]
        y2 = (d[2] - low[2, 0] * y0 - low[2, 1] * y1) / low[2, 2]
        w[2] = y2 / low[2, 2]
        w[1] = (y1 - low[2, 1] * w[2]) / low[1, 1]
        w[0] = (y0 - low[1, 0] * w[1] - low[2, 0] * w[2]) / low[0, 0]
        for c in range(n):
            col = columns[i, c]
            if col >= 0:
                out[i, c] = (
                    jacobians[i, 0, col] * w[0]
                    + jacobians[i, 1, col] * w[1]
                    + jacobians[i, 2, col] * w[2]
                )
    return out
