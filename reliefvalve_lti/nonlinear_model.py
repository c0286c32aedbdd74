"""The nonlinear dynamic model, Eqs. (8)-(18), in plain NumPy / plain Python.

This is the reference formulation of the nonlinear model: the numeric Jacobian
route to the linear model differentiates :func:`rhs`; the compiled kernels of the
simulation (:mod:`reliefvalve_lti.simulation.kernels`) are tested against it; and
:class:`PlainRHS` (the same equations in plain Python floats) drives the
``scipy.integrate.solve_ivp`` route of :mod:`reliefvalve_lti.simulation`, which is
both an independent check of the compiled solver and the benchmark baseline.

States, original valve: ``[p_s, p_b, p_c, y, dy/dt, x, dx/dt]`` [Pa, Pa, Pa, m, m/s,
m, m/s]; contrast valve (chambers B and C merged, volume ``V_B + V_C``):
``[p_s, p_c, y, dy/dt, x, dx/dt]``.  The input is the flow ``Q = Q_p - Q_L``
[m^3/s] into chamber A.

Equations
---------
* Chamber A, Eq. (8): ``V_A/E dp_s/dt = Q - Q_r1 - Q_y - A_1 dy/dt``.
* Main poppet, Eq. (9): ``m_1 y'' = A_1 (p_s - p_b) - k_1 (y + y_0) - K_D y p_s - f_1 y'``
  with ``f_1 = mu A_m/delta_1 + C_d1 pi d_1 l_1 sin(alpha) sqrt(2 rho p_s)``, Eqs. (10)-(12).
* Chamber B, Eq. (13): ``V_B/E dp_b/dt = A_1 dy/dt - Q_r2``, ``Q_r2 = G_r (p_b - p_c)``, Eq. (6).
* Chamber C, Eq. (14): ``V_C/E dp_c/dt = Q_r1 + Q_r2 - Q_x - A_2 dx/dt``.
* Pilot poppet, Eq. (15): ``m_2 x'' = A_2 p_c - k_2 (x + x_0) - K_G x p_c - f_2 x'``,
  ``f_2`` from Eqs. (16)-(18).
* Flows: ``Q_y = C_d1 pi d_1 sin(alpha) y sqrt(2 p_s/rho)`` (Eq. 3), ``Q_r1 = C_r1 pi
  d_r1^2/4 sqrt(2 (p_s - p_c)/rho)`` (Eq. 4), ``Q_x = C_d2 pi d_2 sin(beta) x sqrt(2 p_c/rho)``
  (Eq. 7).

Modelling choices the paper leaves open
----------------------------------------
* **Square roots.** Turbulent flows use a sign-correct square root ``sign(dp) sqrt|dp|``
  (flow reverses with the pressure difference); below :data:`DP_REG` [Pa] it is
  replaced by the odd cubic matching value and slope at ``|dp| = DP_REG`` (C1)
  (:func:`ssqrt`), so the derivative stays finite at zero pressure difference (a
  step from rest starts at ``p = 0``).  The transient-flow damping ``f_1``, ``f_2``
  (Eqs. 12, 18) use ``sqrt|p|``, regularised the same way by an even quadratic
  (:func:`rsqrt`).  At the operating point every pressure and pressure difference
  is many MPa, so the regularisation is inactive there (tested).
* **Pilot flow force.** Written with ``p_c`` (Eq. 5 prints ``p_b``, a misprint: the
  pilot port is fed by chamber C and the linearised Eq. 27 uses ``p_c``).
* **Port areas.** ``A_y = pi d_1 y sin(alpha)`` and ``A_x = pi d_2 x sin(beta)`` (the
  paper's small-opening approximation), with the opening clipped at 0.
* **Contrast valve.** Without R2 the main spring chamber B opens straight into the
  pilot chamber C: one chamber of volume ``V_B + V_C`` at pressure ``p_c = p_b``
  (Eqs. 13 and 14 added), as in :mod:`reliefvalve_lti.linear_model`.
* **Seat contact.** The paper does not say how the seats are modelled.  A poppet
  cannot pass below its seat (``y >= 0``, ``x >= 0``).  It is a hybrid model with two
  modes per poppet: *seated* (``y = dy/dt = 0`` held exactly; its equation of motion is
  replaced by ``dy/dt = 0``, ``d^2y/dt^2 = 0``) and *free* (Eqs. 9/15).  A free poppet
  that reaches its seat stops there (a perfectly inelastic impact: the velocity is
  set to 0; the paper models no restitution) and becomes seated if the net force
  :func:`seat_forces` holds it there; a seated poppet lifts off the moment its net
  force ``A_1 (p_s - p_b) - k_1 y_0`` (pilot: ``A_2 p_c - k_2 x_0``) becomes positive.
  The solvers locate both events in time (to :data:`EVENT_TIME_TOL`-ish accuracy)
  and restart there.  This formulation cannot leak (a seated poppet has exactly
  zero opening, so ``Q_y = 0``), cannot chatter numerically (the mode changes only at
  a located event, not at every step) and adds no artificial stiffness, unlike a
  penalty (stiff-spring) contact, whose penetration would be a leak and whose
  stiffness would add a pole far beyond the chambers' -1.3e6 rad/s.  A step from
  rest starts with both poppets seated at zero pressure; at low flow (below the
  main-stage opening flow, 1.22 L/min at Table 3) the main poppet stays seated.
* **No stroke limit, no cavitation.** Neither poppet has an upper stop (the paper
  gives none).  The bulk modulus is constant (the paper's assumption 1) and chamber
  pressures are not clipped at vapour pressure; a simulation reports its lowest
  chamber pressure (``metrics["min_pressure"]``) so a user sees when a transient
  leaves this range of validity.
* **Tank pressure** is zero (assumption 2): pressures are gauge pressures.
"""
from __future__ import annotations

import math

import numpy as np

from .parameters import ValveParameters, resolve_params
from .steady_state import flow_force_coefficients, operating_point, resolve_flow
from .linear_model import check_model

__all__ = ["rhs", "equilibrium_state", "equilibrium", "jacobian", "seat_forces", "ssqrt", "rsqrt",
           "PlainRHS", "DP_REG", "EVENT_TIME_TOL", "STATE_INDEX", "rhs_circuit", "circuit_outputs",
           "equilibrium_state_circuit"]

DP_REG = 1.0e3
"""Pressure (difference) below which the square roots are regularised [Pa]."""

EVENT_TIME_TOL = 1e-9
"""Default time tolerance of the seat-contact event location [s]."""

STATE_INDEX = {
    "original": {"p_s": 0, "p_b": 1, "p_c": 2, "y": 3, "v_y": 4, "x": 5, "v_x": 6},
    "contrast": {"p_s": 0, "p_b": 1, "p_c": 1, "y": 2, "v_y": 3, "x": 4, "v_x": 5},
}
"""Index of each quantity in the state vector (contrast: ``p_b`` is ``p_c``)."""


def ssqrt(dp, dp_reg=DP_REG):
    """Sign-correct, regularised square root of a pressure difference [sqrt(Pa)].

    ``sign(dp) sqrt|dp|`` for ``|dp| >= dp_reg``; below, the odd cubic
    ``(sqrt(reg)/4) u (5 - u^2)``, ``u = dp/reg``, which matches value and slope
    (``1/(2 sqrt(reg))``) at ``|dp| = reg`` and has the finite slope ``1.25/sqrt(reg)``
    at 0 (increasing throughout).
    """
    a = np.abs(dp)
    r = np.sqrt(np.maximum(a, dp_reg))
    # for |dp| < dp_reg: sqrt(reg) (5u - u^3)/4, u = dp/reg: value and slope continuous at |dp| = reg
    small = 0.25 * np.sqrt(dp_reg) * (dp / dp_reg) * (5.0 - (dp / dp_reg) ** 2)
    return np.where(a >= dp_reg, np.sign(dp) * r, small)


def rsqrt(p, p_reg=DP_REG):
    """``sqrt|p|`` for the damping coefficients (Eqs. 12, 18), regularised [sqrt(Pa)].

    Below ``|p| = p_reg`` the even quadratic ``sqrt(reg) (3/4 + u^2/4)``, ``u = p/reg``,
    matching value and slope at ``|p| = reg`` (smooth at ``p = 0``).
    """
    a = np.abs(p)
    u = p / p_reg
    return np.where(a >= p_reg, np.sqrt(np.maximum(a, p_reg)), np.sqrt(p_reg) * (0.75 + 0.25 * u * u))


def _unpack(z, model):
    if model == "original":
        p_s, p_b, p_c, y, v_y, x, v_x = z
    else:
        p_s, p_c, y, v_y, x, v_x = z
        p_b = p_c
    return p_s, p_b, p_c, y, v_y, x, v_x


def rhs(z, params: ValveParameters | None = None, *, flow=None, model: str = "original",
        seated=(False, False)):
    """Time derivative of the state, Eqs. (8)-(18).

    Parameters
    ----------
    z : array_like, shape (n,)
        State (see module docstring) [Pa, m, m/s].
    params : ValveParameters, optional
        Default Table 3.
    flow : float
        Supply flow ``Q_p - Q_L`` [m^3/s].
    model : {"original", "contrast"}
    seated : (bool, bool)
        Seat modes of the (main, pilot) poppets; a seated poppet's two rows are 0.

    Returns
    -------
    ndarray, shape (n,)
        ``dz/dt`` [Pa/s, m/s, m/s^2].
    """
    check_model(model)
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    K_D, K_G = flow_force_coefficients(p)
    A_1, A_2 = p.A_1, p.A_2
    p_s, p_b, p_c, y, v_y, x, v_x = _unpack(z, model)
    ye, xe = np.maximum(y, 0.0), np.maximum(x, 0.0)
    rq = np.sqrt(2.0 / p.rho)
    Q_y = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * ye * rq * ssqrt(p_s)            # Eq. (3)
    Q_r1 = p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * rq * ssqrt(p_s - p_c)                # Eq. (4)
    Q_x = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * xe * rq * ssqrt(p_c)            # Eq. (7)
    f_1 = p.mu * p.A_m / p.delta_1 + p.C_d1 * np.pi * p.d_1 * p.l_1 * np.sin(p.alpha) * np.sqrt(2 * p.rho) * rsqrt(p_s)  # Eqs. (10)-(12)
    f_2 = p.mu * p.A_p / p.delta_2 + p.C_d2 * np.pi * p.d_2 * p.l_2 * np.sin(p.beta) * np.sqrt(2 * p.rho) * rsqrt(p_c)   # Eqs. (16)-(18)
    dps = p.E / p.V_A * (flow - Q_r1 - Q_y - A_1 * v_y)                           # Eq. (8)
    a_y = (A_1 * (p_s - p_b) - p.k_1 * (y + p.y_0) - K_D * ye * p_s - f_1 * v_y) / p.m_1  # Eq. (9)
    a_x = (A_2 * p_c - p.k_2 * (x + p.x_0) - K_G * xe * p_c - f_2 * v_x) / p.m_2   # Eq. (15)
    if seated[0]:
        v_y, a_y = 0.0 * v_y, 0.0 * a_y
    if seated[1]:
        v_x, a_x = 0.0 * v_x, 0.0 * a_x
    if model == "original":
        Q_r2 = p.G_r * (p_b - p_c)                                                # Eq. (6)
        dpb = p.E / p.V_B * (A_1 * z[4] - Q_r2)                                   # Eq. (13)
        dpc = p.E / p.V_C * (Q_r1 + Q_r2 - Q_x - A_2 * z[6])                      # Eq. (14)
        return np.array([dps, dpb, dpc, v_y, a_y, v_x, a_x])
    dpc = p.E / (p.V_B + p.V_C) * (Q_r1 + A_1 * z[3] - Q_x - A_2 * z[5])          # Eqs. (13)+(14) merged
    return np.array([dps, dpc, v_y, a_y, v_x, a_x])


def seat_forces(z, params: ValveParameters | None = None, model: str = "original"):
    """Net forces on the (main, pilot) poppets without damping, Eqs. (9) and (15) [N].

    At the seat (``y = 0``) the main one is ``A_1 (p_s - p_b) - k_1 y_0``: a seated
    poppet lifts off when it becomes positive.
    """
    check_model(model)
    p = resolve_params(params)
    K_D, K_G = flow_force_coefficients(p)
    p_s, p_b, p_c, y, v_y, x, v_x = _unpack(z, model)
    ye, xe = np.maximum(y, 0.0), np.maximum(x, 0.0)
    F_y = p.A_1 * (p_s - p_b) - p.k_1 * (y + p.y_0) - K_D * ye * p_s              # Eq. (9)
    F_x = p.A_2 * p_c - p.k_2 * (x + p.x_0) - K_G * xe * p_c                      # Eq. (15)
    return F_y, F_x


def equilibrium_state(params=None, *, flow=None, model: str = "original", op=None) -> np.ndarray:
    """State vector of the operating point (Eqs. 1-7) in the layout of :func:`rhs`."""
    check_model(model)
    if op is None:
        op = operating_point(params, flow=resolve_flow(params, flow))
    if model == "original":
        return np.array([op.p_s, op.p_b, op.p_c, op.y, 0.0, op.x, 0.0])
    return np.array([op.p_s, op.p_c, op.y, 0.0, op.x, 0.0])


def equilibrium(params=None, *, flow=None, model: str = "original", guess=None) -> np.ndarray:
    """Equilibrium of the dynamic model: the root of :func:`rhs` found by Newton iteration.

    An independent route to :func:`reliefvalve_lti.steady_state.operating_point` (which
    solves the static Eqs. 1-7 by bisection): here ``rhs(z) = 0`` is solved by
    ``scipy.optimize.root`` in scaled variables, started from ``guess`` or, by
    default, from a generic point built from the pilot cracking pressure (not from
    the operating point).  Valid while both stages are open.

    Returns
    -------
    ndarray
        The equilibrium state [SI].

    Raises
    ------
    OperatingPointError
        If the iteration does not converge.
    """
    from scipy.optimize import root
    from .errors import OperatingPointError
    check_model(model)
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    p_crack = p.k_2 * p.x_0 / p.A_2
    if guess is None:
        g = {"p_s": 1.1 * p_crack, "p_b": p_crack, "p_c": p_crack, "y": 1e-4, "v_y": 0.0,
             "x": 1e-4, "v_x": 0.0}
        idx = STATE_INDEX[model]
        n = 7 if model == "original" else 6
        guess = np.zeros(n)
        for k, i in idx.items():
            guess[i] = g[k]
    scale = np.array([p_crack if k.startswith("p") else (1e-3 if k in ("x", "y") else 1.0)
                      for k in _names(model)])

    def F(u):
        return rhs(u * scale, p, flow=flow, model=model) / _residual_scale(p, model, flow)

    sol = root(F, np.asarray(guess, float) / scale, method="hybr", options={"xtol": 1e-13})
    z = sol.x * scale
    if not sol.success or not np.all(np.isfinite(z)):
        raise OperatingPointError(f"equilibrium: Newton iteration did not converge at flow {flow:g} m^3/s "
                                  f"({sol.message})")
    return z


def _names(model):
    return ["p_s", "p_b", "p_c", "y", "v_y", "x", "v_x"] if model == "original" else \
        ["p_s", "p_c", "y", "v_y", "x", "v_x"]


def _residual_scale(p, model, flow):
    """Size of each derivative at the scale of the state (flow into chamber A etc.)."""
    pa = p.E * flow
    out = {"p_s": pa / p.V_A, "p_b": pa / p.V_B, "p_c": pa / (p.V_C if model == "original" else p.V_B + p.V_C),
           "y": 1.0, "v_y": p.k_1 * p.y_0 / p.m_1, "x": 1.0, "v_x": p.k_2 * p.x_0 / p.m_2}
    return np.array([out[k] for k in _names(model)])


def jacobian(params=None, *, flow=None, model: str = "original", rel_step: float = 1e-4):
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
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    op = operating_point(p, flow=flow)
    op.require_main_open("the numeric Jacobian")
    z0 = equilibrium_state(p, flow=flow, model=model, op=op)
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
            return rhs(z, p, flow=flow, model=model)
        h = rel_step * scale[j]
        A[:, j] = (4 * d(f, h / 2) - d(f, h)) / 3
    hq = rel_step * flow
    fq = lambda h: rhs(z0, p, flow=flow + h, model=model)
    B = ((4 * d(fq, hq / 2) - d(fq, hq)) / 3).reshape(n, 1)
    return A, B


class PlainRHS:
    """Eqs. (8)-(18) in plain Python floats (``math``), for ``scipy.integrate.solve_ivp``.

    The same equations and modelling choices as :func:`rhs` (tested equal), written
    without NumPy overhead: this is the fair "plain Python right-hand side" of the
    benchmark and the driver of the scipy route of the simulation.

    Parameters
    ----------
    params : ValveParameters
    model : {"original", "contrast"}

    Attributes
    ----------
    seat_y, seat_x : bool
        Current seat modes (set by the hybrid driver).
    q0, dq, t0 : float
        The flow ``Q(t) = q0 + dq (t - t0)`` on the current segment [m^3/s, m^3/s^2, s].
    nfev : int
        Number of calls.
    """

    def __init__(self, params: ValveParameters, model: str = "original"):
        check_model(model)
        p = params
        K_D, K_G = flow_force_coefficients(p)
        rq = math.sqrt(2.0 / p.rho)
        self.original = model == "original"
        self.c = dict(
            EVA=p.E / p.V_A, EVB=p.E / p.V_B, EVC=p.E / p.V_C, EVBC=p.E / (p.V_B + p.V_C),
            A1=p.A_1, A2=p.A_2, CY=p.C_d1 * math.pi * p.d_1 * math.sin(p.alpha) * rq,
            CR1=p.C_r1 * math.pi * p.d_r1 ** 2 / 4 * rq, CX=p.C_d2 * math.pi * p.d_2 * math.sin(p.beta) * rq,
            GR=p.G_r, K1=p.k_1, Y0=p.y_0, K2=p.k_2, X0=p.x_0, KD=float(K_D), KG=float(K_G),
            M1=p.m_1, M2=p.m_2, FM1=p.mu * p.A_m / p.delta_1,
            FT1=p.C_d1 * math.pi * p.d_1 * p.l_1 * math.sin(p.alpha) * math.sqrt(2 * p.rho),
            FM2=p.mu * p.A_p / p.delta_2,
            FT2=p.C_d2 * math.pi * p.d_2 * p.l_2 * math.sin(p.beta) * math.sqrt(2 * p.rho), REG=DP_REG)
        self.iy = 3 if self.original else 2
        self.ix = self.iy + 2
        self.seat_y = self.seat_x = False
        self.q0 = self.dq = self.t0 = 0.0
        self.nfev = 0

    @staticmethod
    def _ss(dp, reg):
        a = abs(dp)
        if a >= reg:
            return math.copysign(math.sqrt(a), dp)
        u = dp / reg
        return 0.25 * math.sqrt(reg) * u * (5.0 - u * u)

    @staticmethod
    def _rs(p, reg):
        a = abs(p)
        if a >= reg:
            return math.sqrt(a)
        u = p / reg
        return math.sqrt(reg) * (0.75 + 0.25 * u * u)

    def __call__(self, t, z):
        self.nfev += 1
        c = self.c
        reg = c["REG"]
        if self.original:
            ps, pb, pc, y, vy, x, vx = z
        else:
            ps, pc, y, vy, x, vx = z
            pb = pc
        q = self.q0 + self.dq * (t - self.t0)
        ye = y if y > 0.0 else 0.0
        xe = x if x > 0.0 else 0.0
        A1, A2 = c["A1"], c["A2"]
        Qy = c["CY"] * ye * self._ss(ps, reg)                                         # Eq. (3)
        Qr1 = c["CR1"] * self._ss(ps - pc, reg)                                       # Eq. (4)
        Qx = c["CX"] * xe * self._ss(pc, reg)                                         # Eq. (7)
        dps = c["EVA"] * (q - Qr1 - Qy - A1 * vy)                                     # Eq. (8)
        if self.seat_y:
            dy = ay = 0.0
        else:
            f1 = c["FM1"] + c["FT1"] * self._rs(ps, reg)                              # Eqs. (10)-(12)
            dy = vy
            ay = (A1 * (ps - pb) - c["K1"] * (y + c["Y0"]) - c["KD"] * ye * ps - f1 * vy) / c["M1"]  # Eq. (9)
        if self.seat_x:
            dx = ax = 0.0
        else:
            f2 = c["FM2"] + c["FT2"] * self._rs(pc, reg)                              # Eqs. (16)-(18)
            dx = vx
            ax = (A2 * pc - c["K2"] * (x + c["X0"]) - c["KG"] * xe * pc - f2 * vx) / c["M2"]  # Eq. (15)
        if self.original:
            Qr2 = c["GR"] * (pb - pc)                                                 # Eq. (6)
            dpb = c["EVB"] * (A1 * vy - Qr2)                                          # Eq. (13)
            dpc = c["EVC"] * (Qr1 + Qr2 - Qx - A2 * vx)                               # Eq. (14)
            return [dps, dpb, dpc, dy, ay, dx, ax]
        dpc = c["EVBC"] * (Qr1 + A1 * vy - Qx - A2 * vx)                              # Eqs. (13)+(14)
        return [dps, dpc, dy, ay, dx, ax]

    def force_y(self, z):
        """Net force on the main poppet without damping [N] (Eq. 9)."""
        c = self.c
        ps, pb, y = (z[0], z[1], z[3]) if self.original else (z[0], z[1], z[2])
        ye = y if y > 0.0 else 0.0
        return c["A1"] * (ps - pb) - c["K1"] * (y + c["Y0"]) - c["KD"] * ye * ps

    def force_x(self, z):
        """Net force on the pilot poppet without damping [N] (Eq. 15)."""
        c = self.c
        pc, x = (z[2], z[5]) if self.original else (z[1], z[4])
        xe = x if x > 0.0 else 0.0
        return c["A2"] * pc - c["K2"] * (x + c["X0"]) - c["KG"] * xe * pc


# -------------------------------------------------------------------------------------------
# The valve fed through an inlet line (modal model): the plain reference of the coupled model
# -------------------------------------------------------------------------------------------
def _modal(line, params, flow):
    """``(A_l, B_l, C_l, D_l, C_res)`` of one line: a ModalLine, or a Circuit modelled at ``flow``."""
    from .circuit import Circuit
    from .errors import ParameterError
    from .line import ModalLine, modal_line
    if isinstance(line, Circuit):
        line = modal_line(params, circuit=line, flow=flow)
    if not isinstance(line, ModalLine) or line.poles.ndim != 1:
        raise ParameterError("line: expected the ModalLine (or Circuit) of one line")
    A, B, C, D = line.uniform().matrices()
    return A, B, C, D, float(line.residual_compliance)


def rhs_circuit(z, params: ValveParameters | None = None, *, line, flow=None, model: str = "original",
                seated=(False, False)):
    """Time derivative of the valve fed through an inlet line (modal model), plain NumPy.

    The reference formulation of the valve in its circuit, coupled exactly as
    :func:`reliefvalve_lti.linear_model.state_space` with ``circuit=`` couples the linear
    models: the line's modal model (``ModalLine.matrices()`` of :func:`reliefvalve_lti.line.modal_line`, inputs
    ``q_p``, ``p_2``; outputs ``p_1``, ``Q_2``) is driven by the pump flow and by the port
    pressure ``p_2 = p_s``; the valve (:func:`rhs`, Eqs. 8-18) is fed with ``Q = Q_2``; the
    line's residual compliance ``C_res`` is added to chamber A, Eq. (8) becoming
    ``(V_A/E + C_res) dp_s/dt = Q_2 - Q_r1 - Q_y - A_1 dy/dt``.  The line is linear in the
    absolute pressures and flows (its friction linearised at the flow it was modelled at).

    Parameters
    ----------
    z : array_like, shape (n_v + 2 n,)
        The valve's state (layout of :func:`rhs`) followed by the line's ``2 n`` modal states
        (``Re``, ``Im`` of each mode) [Pa, m, m/s; line states in Pa s/m^3 ... as the modal model's].
    params : ValveParameters, optional
        Default Table 3.
    line : ModalLine or Circuit
        The line's modal model (one line); a Circuit is modelled by
        :func:`reliefvalve_lti.line.modal_line` at ``flow``.
    flow : float, optional
        Pump flow ``q_p`` [m^3/s]; default the valve's rated flow.
    model : {"original", "contrast"}
    seated : (bool, bool)
        Seat modes of the (main, pilot) poppets.

    Returns
    -------
    ndarray, shape (n_v + 2 n,)
        ``dz/dt``.
    """
    check_model(model)
    p = resolve_params(params)
    q_p = resolve_flow(p, flow)
    Al, Bl, Cl, Dl, C_res = _modal(line, p, q_p)
    z = np.asarray(z, dtype=float)
    nv = 7 if model == "original" else 6
    zv, xl = z[:nv], z[nv:]
    if xl.shape != (Al.shape[0],):
        from .errors import ParameterError
        raise ParameterError(f"z: expected {nv + Al.shape[0]} states (valve {nv}, line {Al.shape[0]}), got {len(z)}")
    p_s = zv[0]
    Q_2 = Cl[1] @ xl + Dl[1, 0] * q_p + Dl[1, 1] * p_s                    # line output: flow into the port
    dv = rhs(zv, p, flow=Q_2, model=model, seated=seated)
    cap = p.V_A / p.E
    dv[0] *= cap / (cap + C_res)                                          # Eq. (8) with C_res at chamber A
    dl = Al @ xl + Bl[:, 0] * q_p + Bl[:, 1] * p_s
    return np.concatenate([dv, dl])


def circuit_outputs(z, params: ValveParameters | None = None, *, line, flow=None, model: str = "original"):
    """Pump-end pressure ``p_1`` [Pa] and port flow ``Q_2`` [m^3/s] of the state ``z`` of :func:`rhs_circuit`.

    Parameters
    ----------
    z : array_like, shape (n_v + 2 n,) or (m, n_v + 2 n)
        State(s) of :func:`rhs_circuit` [SI].
    params : ValveParameters, optional
    line : ModalLine or Circuit
    flow : float or array_like, optional
        Pump flow ``q_p`` [m^3/s] (one per state); default the rated flow.
    model : {"original", "contrast"}
    """
    p = resolve_params(params)
    q_p = np.asarray(resolve_flow(p, flow), dtype=float)
    Al, Bl, Cl, Dl, _ = _modal(line, p, float(np.max(q_p)) if q_p.ndim else float(q_p))
    z = np.asarray(z, dtype=float)
    nv = 7 if model == "original" else 6
    xl, p_s = z[..., nv:], z[..., 0]
    p_1 = xl @ Cl[0] + Dl[0, 0] * q_p + Dl[0, 1] * p_s
    Q_2 = xl @ Cl[1] + Dl[1, 0] * q_p + Dl[1, 1] * p_s
    return p_1, Q_2


def equilibrium_state_circuit(params=None, *, line, flow=None, model: str = "original") -> np.ndarray:
    """Equilibrium of :func:`rhs_circuit` at the pump flow ``flow`` [m^3/s].

    The line passes the mean flow (its static correction matches ``H_21(0) = 1``,
    ``H_22(0) = 0``), so the valve sits at its operating point at ``flow``
    (:func:`equilibrium_state`) and the line's states solve ``A_l x + B_l [q_p, p_s] = 0``.
    """
    p = resolve_params(params)
    q_p = resolve_flow(p, flow)
    Al, Bl, _, _, _ = _modal(line, p, q_p)
    zv = equilibrium_state(p, flow=q_p, model=model)
    xl = np.linalg.solve(Al, -(Bl[:, 0] * q_p + Bl[:, 1] * zv[0]))
    return np.concatenate([zv, xl])
