"""The Dormand-Prince 5(4) formula of ode45, the paper's integrator (Sec. 5.1): tableau and linear stability.

The one copy of the Butcher tableau: the compiled fixed-step solver
(:func:`reliefvalve_lti.simulation.kernels.integrate_fixed`) reads it from here, and
:func:`reliefvalve_lti.simulation.checks.stiffness_report` evaluates its stability
function.  Coefficients: Dormand & Prince (1980), the 5th-order solution (FSAL row).

Plain NumPy (and the generic :func:`reliefvalve_lti.lti.bisect`); numba freezes the tuples
as constants when it compiles the kernels.
"""
from __future__ import annotations

import math

import numpy as np

from ..lti import bisect

__all__ = ["DP_A", "DP_B", "DP_C", "stability_function", "ray_stability_limit", "DP_REAL_STABILITY"]

DP_A = ((0.2, 0.0, 0.0, 0.0, 0.0),
        (3.0 / 40.0, 9.0 / 40.0, 0.0, 0.0, 0.0),
        (44.0 / 45.0, -56.0 / 15.0, 32.0 / 9.0, 0.0, 0.0),
        (19372.0 / 6561.0, -25360.0 / 2187.0, 64448.0 / 6561.0, -212.0 / 729.0, 0.0),
        (9017.0 / 3168.0, -355.0 / 33.0, 46732.0 / 5247.0, 49.0 / 176.0, -5103.0 / 18656.0))
"""Stage coefficients ``a_ij``: row ``i - 1`` holds stage ``i`` (``i = 1..5``), zero-padded [-]."""

DP_B = (35.0 / 384.0, 0.0, 500.0 / 1113.0, 125.0 / 192.0, -2187.0 / 6784.0, 11.0 / 84.0)
"""Weights ``b_j`` of the 5th-order solution [-]."""

DP_C = (0.0, 0.2, 0.3, 0.8, 8.0 / 9.0, 1.0)
"""Nodes ``c_i`` [-]."""


def stability_function(z):
    """Stability function ``R(z)`` of the 5th-order Dormand-Prince formula at ``z = h lambda``.

    One step on ``dz/dt = lambda z`` multiplies ``z`` by ``R(h lambda)``.

    Parameters
    ----------
    z : complex or array_like
        ``h lambda`` [-].

    Returns
    -------
    complex or ndarray
        ``R(z)`` [-].

    Examples
    --------
    >>> round(stability_function(-1.0), 6)      # 1 + z + ... + z^5/120 + z^6/600 at z = -1
    0.368333
    """
    k = []
    for i in range(6):
        k.append(z * (1 + sum(DP_A[i - 1][j] * k[j] for j in range(i))))
    return 1 + sum(bi * ki for bi, ki in zip(DP_B, k))


def ray_stability_limit(lam) -> float:
    """Largest step ``h`` with ``|R(h' lambda)| <= 1`` for all ``h'`` in ``[0, h]`` [s].

    Parameters
    ----------
    lam : complex
        A pole [rad/s].

    Returns
    -------
    float
        The step limit along the ray of ``lam`` [s]; ``inf`` for a pole at the origin or
        where the formula is stable along the whole ray up to ``|h lambda| = 5``.
    """
    lam = complex(lam)
    if lam == 0:
        return math.inf
    r = np.linspace(0.0, 5.0, 5001)[1:]         # |h lambda| up to 5, beyond the region
    amp = np.abs(stability_function(r * lam / abs(lam)))
    bad = np.nonzero(amp > 1.0 + 1e-12)[0]
    if len(bad) == 0:
        return math.inf
    i = bad[0]
    lo, _hi = bisect(lambda h: abs(stability_function(h * lam / abs(lam))) > 1.0,
                     (r[i - 1] if i > 0 else 0.0), r[i], n=60, at_lo=False)
    return lo / abs(lam)


DP_REAL_STABILITY = ray_stability_limit(-1.0)
"""Negative-real-axis stability limit ``|h lambda|`` of the formula (computed, about 3.307) [-]."""
