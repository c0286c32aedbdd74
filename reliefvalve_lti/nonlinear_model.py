"""Right-hand side of the nonlinear dynamic model, Eqs. (8)-(18), in plain NumPy.

This is the reference formulation of the nonlinear model: the numeric Jacobian
route to the linear model differentiates it, and the compiled simulation kernels
are tested against it.

States, original valve: ``[p_s, p_b, p_c, y, dy/dt, x, dx/dt]`` [Pa, Pa, Pa, m, m/s,
m, m/s]; contrast valve (chambers B and C merged, volume ``V_B + V_C``):
``[p_s, p_c, y, dy/dt, x, dx/dt]``.

Modelling choices the paper leaves open
----------------------------------------
* Turbulent flows use a sign-correct square root ``sign(dp) sqrt(|dp|)``; below
  :data:`DP_REG` [Pa] it is replaced by the odd polynomial matching value and slope
  at ``|dp| = DP_REG``, so the derivative stays finite at zero pressure difference.
  At the operating point every pressure difference is many MPa and the
  regularisation is inactive.
* The damping coefficient ``f_1`` (Eq. 12) and ``f_2`` (Eq. 18) use ``|p|`` under the
  square root.
* Openings enter the port areas as in the paper, ``A_y = pi d_1 y sin(alpha)`` (the
  small-opening approximation) and are clipped at 0 (a seated poppet passes no flow).
"""
from __future__ import annotations

import numpy as np

from .parameters import ValveParameters
from .steady_state import flow_force_coefficients, operating_point, RATED_FLOW
from .linear_model import check_model

__all__ = ["rhs", "equilibrium_state", "jacobian", "DP_REG"]

DP_REG = 1.0e3
"""Pressure difference below which the square-root flow law is regularised [Pa]."""


def ssqrt(dp, dp_reg=DP_REG):
    """Sign-correct, regularised square root of a pressure difference [sqrt(Pa)]."""
    a = np.abs(dp)
    r = np.sqrt(np.maximum(a, dp_reg))
    # for |dp| < dp_reg: (3/2) sqrt(reg) (dp/reg) - (1/2) sqrt(reg) (dp/reg)^3, C1 at |dp| = reg
    small = 0.5 * np.sqrt(dp_reg) * (dp / dp_reg) * (3.0 - (dp / dp_reg) ** 2)
    return np.where(a >= dp_reg, np.sign(dp) * r, small)


def rhs(z, params: ValveParameters | None = None, flow=RATED_FLOW, model: str = "original"):
    """Time derivative of the state, Eqs. (8)-(18).

    Parameters
    ----------
    z : array_like, shape (n,)
        State (see module docstring), SI.
    params : ValveParameters, optional
    flow : float
        Supply flow ``Q_p - Q_L`` [m^3/s].
    model : {"original", "contrast"}

    Returns
    -------
    ndarray, shape (n,)
    """
    check_model(model)
    p = ValveParameters() if params is None else params
    K_D, K_G = flow_force_coefficients(p)
    A_1, A_2 = p.A_1, p.A_2
    if model == "original":
        p_s, p_b, p_c, y, v_y, x, v_x = z
    else:
        p_s, p_c, y, v_y, x, v_x = z
        p_b = p_c
    ye, xe = np.maximum(y, 0.0), np.maximum(x, 0.0)
    rq = np.sqrt(2.0 / p.rho)
    Q_y = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * ye * rq * ssqrt(p_s)            # Eq. (3)
    Q_r1 = p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * rq * ssqrt(p_s - p_c)                # Eq. (4)
    Q_x = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * xe * rq * ssqrt(p_c)            # Eq. (7)
    f_1 = p.mu * p.A_m / p.delta_1 + p.C_d1 * np.pi * p.d_1 * p.l_1 * np.sin(p.alpha) * np.sqrt(2 * p.rho * np.abs(p_s))  # Eqs. (10)-(12)
    f_2 = p.mu * p.A_p / p.delta_2 + p.C_d2 * np.pi * p.d_2 * p.l_2 * np.sin(p.beta) * np.sqrt(2 * p.rho * np.abs(p_c))   # Eqs. (16)-(18)
    dps = p.E / p.V_A * (flow - Q_r1 - Q_y - A_1 * v_y)                           # Eq. (8)
    a_y = (A_1 * (p_s - p_b) - p.k_1 * (y + p.y_0) - K_D * ye * p_s - f_1 * v_y) / p.m_1  # Eq. (9)
    a_x = (A_2 * p_c - p.k_2 * (x + p.x_0) - K_G * xe * p_c - f_2 * v_x) / p.m_2   # Eq. (15)
    if model == "original":
        Q_r2 = p.G_r * (p_b - p_c)                                                # Eq. (6)
        dpb = p.E / p.V_B * (A_1 * v_y - Q_r2)                                    # Eq. (13)
        dpc = p.E / p.V_C * (Q_r1 + Q_r2 - Q_x - A_2 * v_x)                       # Eq. (14)
        return np.array([dps, dpb, dpc, v_y, a_y, v_x, a_x])
    dpc = p.E / (p.V_B + p.V_C) * (Q_r1 + A_1 * v_y - Q_x - A_2 * v_x)            # Eqs. (13)+(14) merged
    return np.array([dps, dpc, v_y, a_y, v_x, a_x])


def equilibrium_state(params=None, flow=RATED_FLOW, model: str = "original", op=None) -> np.ndarray:
    """State vector of the operating point (Eqs. 1-7) in the layout of :func:`rhs`."""
    check_model(model)
    if op is None:
        op = operating_point(params, flow)
    if model == "original":
        return np.array([op.p_s, op.p_b, op.p_c, op.y, 0.0, op.x, 0.0])
    return np.array([op.p_s, op.p_c, op.y, 0.0, op.x, 0.0])


def jacobian(params=None, flow=RATED_FLOW, model: str = "original", rel_step: float = 1e-4):
    """Numeric Jacobian ``(A, B)`` of :func:`rhs` at the operating point.

    Central differences with Richardson extrapolation (steps ``h`` and ``h/2``), the
    perturbation of each state scaled to that state's size at the operating point
    (pressures by ``p_s``, openings by the opening, velocities by opening times
    ``omega_1``): a fixed absolute step would be wrong for states that span
    10^7 Pa and 10^-4 m.  Input column ``B`` by the same rule on the flow.

    Returns
    -------
    A : ndarray (n, n)
    B : ndarray (n, 1)
    """
    p = ValveParameters() if params is None else params
    op = operating_point(p, flow)
    op.require_main_open("the numeric Jacobian")
    z0 = equilibrium_state(p, flow, model, op)
    w = np.sqrt(p.k_1 / p.m_1)
    if model == "original":
        scale = np.array([op.p_s, op.p_s, op.p_s, op.y, op.y * w, op.x, op.x * w])
    else:
        scale = np.array([op.p_s, op.p_s, op.y, op.y * w, op.x, op.x * w])
    n = len(z0)

    def d(fun, h):
        return (fun(h) - fun(-h)) / (2 * h)

    A = np.zeros((n, n))
    for j in range(n):
        def f(h, j=j):
            z = z0.copy()
            z[j] += h
            return rhs(z, p, flow, model)
        h = rel_step * scale[j]
        A[:, j] = (4 * d(f, h / 2) - d(f, h)) / 3
    hq = rel_step * flow
    fq = lambda h: rhs(z0, p, flow + h, model)
    B = ((4 * d(fq, hq / 2) - d(fq, hq)) / 3).reshape(n, 1)
    return A, B
