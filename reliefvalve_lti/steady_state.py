"""Steady operating point of the valve, Eqs. (1)-(7).

The static equations are reduced to one monotone equation in the pilot opening
``x``: for a given ``x`` the pilot balance (Eq. 5) gives ``p_c``, the pilot port
(Eq. 7) gives ``Q_x``, orifice R1 (Eq. 4, with ``Q_r1 = Q_x``) gives
``p_s - p_c``, the main balance (Eq. 2) gives ``y`` (zero while the main poppet is
seated) and the main port (Eq. 3) gives ``Q_y``; Eq. (1) ``Q = Q_x + Q_y`` is then
solved for ``x`` by bisection on the bracket ``0 < x < A_2/K_G`` (beyond it the
pilot flow force exceeds the pressure force and no equilibrium exists).  The
bracket always contains the root, so no initial guess is needed, and the
iteration is vectorised over any number of (parameter set, flow) pairs.

In steady state ``p_b = p_c`` (no flow through R2, Eq. 6).  The pilot flow force is
written with ``p_c`` (the text of Eq. 5 prints ``p_b``, a misprint: the pilot port is
fed by chamber C and the linearised Eq. 27 uses ``p_cx``).
"""
from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, asdict, field
from typing import Any

import numpy as np

from .errors import OperatingPointError, MainStageClosedError
from .parameters import ValveParameters, ParameterBatch

__all__ = ["OperatingPoint", "operating_point", "static_characteristic", "StaticCharacteristic",
           "cracking_pressures", "CrackingPressures", "SmallOpeningWarning", "RATED_FLOW",
           "flow_force_coefficients", "static_residuals", "resolve_flow"]

RATED_FLOW = 90e-3 / 60.0
"""Rated flow of the paper's valve, 90 L/min [m^3/s] (Table 4)."""



def resolve_flow(params, flow=None):
    """The one way to default a flow argument: ``None`` means the valve's operating flow.

    Parameters
    ----------
    params : ValveParameters, ParameterBatch or None
        The valve (its rating decides the default).
    flow : float, array or None
        Flow [m^3/s]; None for the default operating flow, :data:`RATED_FLOW`.

    Returns
    -------
    float or ndarray
        ``flow`` itself, or the default operating flow [m^3/s].
    """
    return RATED_FLOW if flow is None else flow


SMALL_OPENING_LIMIT = 0.05
"""Largest accepted relative size of the area term neglected in Eqs. (3) and (7),
``y sin(2 alpha) / (2 d_1)``; beyond it :class:`SmallOpeningWarning` is issued."""


class SmallOpeningWarning(UserWarning):
    """The opening is no longer small against the port diameter (y << d_1 fails)."""


def flow_force_coefficients(p):
    """``K_D = C_d1 C_v1 pi d_1 sin(2 alpha)`` and ``K_G = C_d2 C_v2 pi d_2 sin(2 beta)`` [m].

    Steady flow force per unit opening and pressure, Eqs. (2) and (5).
    """
    K_D = p.C_d1 * p.C_v1 * np.pi * p.d_1 * np.sin(2 * p.alpha)
    K_G = p.C_d2 * p.C_v2 * np.pi * p.d_2 * np.sin(2 * p.beta)
    return K_D, K_G


def _chain(p, x):
    """Static state for a pilot opening ``x`` [m]: every quantity of Eqs. (1)-(7)."""
    K_D, K_G = flow_force_coefficients(p)
    A_1, A_2 = p.A_1, p.A_2
    p_c = p.k_2 * (x + p.x_0) / (A_2 - K_G * x)                              # Eq. (5)
    Q_x = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * x * np.sqrt(2 * p_c / p.rho)  # Eq. (7)
    a_r1 = p.C_r1 * np.pi * p.d_r1 ** 2 / 4
    dp = 0.5 * p.rho * (Q_x / a_r1) ** 2                                       # Eq. (4), Q_r1 = Q_x
    p_s = p_c + dp
    y = np.maximum((A_1 * dp - p.k_1 * p.y_0) / (p.k_1 + K_D * p_s), 0.0)      # Eq. (2)
    Q_y = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * y * np.sqrt(2 * p_s / p.rho)  # Eq. (3)
    return p_s, p_c, x, y, Q_x, Q_y


def _x_max(p):
    _, K_G = flow_force_coefficients(p)
    return p.A_2 / K_G


def _bisect(fun, lo, hi, n=200):
    """Vectorised bisection of ``fun(x) = 0`` with ``fun(lo) < 0 < fun(hi)``."""
    lo = np.array(lo, dtype=float, copy=True)
    hi = np.array(hi, dtype=float, copy=True)
    for _ in range(n):
        mid = 0.5 * (lo + hi)
        done = (mid == lo) | (mid == hi)
        if np.all(done):
            break
        neg = fun(mid) < 0
        lo = np.where(neg & ~done, mid, lo)
        hi = np.where(~neg & ~done, mid, hi)
    return 0.5 * (lo + hi)


_OP_UNITS = {"flow": "m^3/s", "p_s": "Pa", "p_b": "Pa", "p_c": "Pa", "x": "m", "y": "m",
             "Q_x": "m^3/s", "Q_y": "m^3/s", "Q_r1": "m^3/s", "Q_r2": "m^3/s"}


@dataclass(frozen=True)
class OperatingPoint:
    """Steady state of the valve at one flow (or arrays of them).

    Attributes
    ----------
    flow : float
        Flow through the valve ``Q_p - Q_L`` [m^3/s].
    p_s, p_b, p_c : float
        Pressures of chambers A, B, C [Pa] (gauge, tank = 0); ``p_b = p_c``.
    x, y : float
        Pilot and main poppet openings [m].
    Q_x, Q_y, Q_r1, Q_r2 : float
        Pilot port, main port, R1 and R2 flows [m^3/s] (``Q_r1 = Q_x``, ``Q_r2 = 0``).
    main_open, pilot_open : bool
        Whether each stage is open (the pilot is open at any positive flow).
    params : ValveParameters or ParameterBatch
        The parameter set(s).
    """

    flow: Any
    p_s: Any
    p_b: Any
    p_c: Any
    x: Any
    y: Any
    Q_x: Any
    Q_y: Any
    Q_r1: Any
    Q_r2: Any
    main_open: Any
    pilot_open: Any
    params: Any = field(repr=False, compare=False, default=None)

    @property
    def stage(self) -> str:
        """``"main and pilot open"`` or ``"pilot open, main seated"`` (scalar points)."""
        return "main and pilot open" if bool(np.all(self.main_open)) else "pilot open, main seated"

    def require_main_open(self, what: str = "this analysis"):
        """Raise :class:`MainStageClosedError` unless the main stage is open everywhere."""
        if not bool(np.all(self.main_open)):
            q = np.atleast_1d(self.flow)[~np.atleast_1d(self.main_open)][0]
            raise MainStageClosedError(
                f"flow {q * 60e3:.4g} L/min: the main poppet is seated (the pilot alone carries the flow); "
                f"{what} needs the main stage open: linear models, loops, margins, poles and normalisation "
                f"are defined only above the main-stage opening flow")
        return self

    def to_csv(self, path=None) -> str:
        """CSV of the point(s), one row per flow, SI units; written atomically to ``path`` if given."""
        from .export import write_csv
        cols = {f"{k} [{u}]": np.atleast_1d(getattr(self, k)) for k, u in _OP_UNITS.items()}
        cols.update({k: np.atleast_1d(getattr(self, k)) for k in ("main_open", "pilot_open")})
        return write_csv(path, cols)

    def to_dict(self) -> dict:
        """SI values (floats or lists) and the stage states, for JSON export."""
        out = {}
        for k in ("flow", "p_s", "p_b", "p_c", "x", "y", "Q_x", "Q_y", "Q_r1", "Q_r2"):
            v = np.asarray(getattr(self, k))
            out[k] = v.item() if v.ndim == 0 else v.tolist()
        for k in ("main_open", "pilot_open"):
            v = np.asarray(getattr(self, k))
            out[k] = bool(v) if v.ndim == 0 else v.tolist()
        return out


def operating_point(params: ValveParameters | ParameterBatch | None = None, flow=RATED_FLOW,
                    warn: bool = True) -> OperatingPoint:
    """Solve the static Eqs. (1)-(7) for the operating point at ``flow``.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Parameter set, default Table 3; a batch solves every set at once.
    flow : float or array_like
        Flow through the valve ``Q_p - Q_L`` [m^3/s], broadcast against the batch.
        Default 90 L/min.
    warn : bool
        Issue :class:`SmallOpeningWarning` where the small-opening assumption
        ``y << d_1`` (Eqs. 3, 7) fails.

    Returns
    -------
    OperatingPoint
        Pressures [Pa], openings [m], flows [m^3/s] and the stage states.  Below the
        main-stage opening flow the main poppet is seated (``y = 0``,
        ``main_open = False``) and the pilot carries all the flow.

    Raises
    ------
    OperatingPointError
        For a flow that is zero, negative or not finite.

    Examples
    --------
    >>> op = operating_point()                # Table 3 at 90 L/min
    >>> round(op.p_s / 1e6, 1), round(op.x * 1e3, 2)
    (23.1, 0.1)
    """
    p = ValveParameters() if params is None else params
    q = np.asarray(flow, dtype=float)
    if not np.all(np.isfinite(q)):
        raise OperatingPointError(f"flow: value {flow!r} is not finite; expected a positive flow in m^3/s")
    if np.any(q <= 0):
        bad = q[q <= 0].flat[0] if q.ndim else float(q)
        raise OperatingPointError(
            f"flow: value {bad:g} m^3/s gives no operating point; the relief valve is closed at zero or "
            f"negative flow (expected a positive flow, e.g. '90 L/min')")
    x_hi = _x_max(p)
    shape = np.broadcast_shapes(np.shape(q), np.shape(x_hi))
    q_b = np.broadcast_to(q, shape)
    x_hi_b = np.broadcast_to(x_hi, shape) * (1 - 1e-12)
    x_sol = _bisect(lambda x: _total_flow(p, x) - q_b, np.zeros(shape), x_hi_b)
    p_s, p_c, x, y, Q_x, Q_y = _chain(p, x_sol)
    main_open = y > 0
    if warn:
        _warn_small_opening(p, x, y)
    zero = np.zeros(shape)
    return OperatingPoint(flow=_out(q_b), p_s=_out(p_s), p_b=_out(p_c), p_c=_out(p_c), x=_out(x),
                          y=_out(y), Q_x=_out(Q_x), Q_y=_out(Q_y), Q_r1=_out(Q_x), Q_r2=_out(zero),
                          main_open=_out(main_open), pilot_open=_out(x > 0), params=p)


def _total_flow(p, x):
    _, _, _, _, Q_x, Q_y = _chain(p, x)
    return Q_x + Q_y  # Eq. (1)


def _out(a):
    a = np.asarray(a)
    return a.item() if a.ndim == 0 else a


def _warn_small_opening(p, x, y):
    ry = np.asarray(y * np.sin(2 * p.alpha) / (2 * p.d_1))
    rx = np.asarray(x * np.sin(2 * p.beta) / (2 * p.d_2))
    if np.any(ry > SMALL_OPENING_LIMIT) or np.any(rx > SMALL_OPENING_LIMIT):
        worst = max(float(np.max(ry)), float(np.max(rx)))
        stage = "main" if float(np.max(ry)) >= float(np.max(rx)) else "pilot"
        warnings.warn(
            f"the {stage} opening is not small against its port diameter: the area term neglected in "
            f"Eqs. (3)/(7) is {100 * worst:.1f} % (> {100 * SMALL_OPENING_LIMIT:.0f} %), so the paper's "
            f"assumption y << d_1 (x << d_2) no longer holds at this flow",
            SmallOpeningWarning, stacklevel=3)


@dataclass(frozen=True)
class CrackingPressures:
    """Cracking pressures of the two stages.

    Attributes
    ----------
    pilot : float
        ``p_s`` at which the pilot poppet lifts, ``k_2 x_0 / A_2`` [Pa] (Eq. 5, x = 0).
    main : float
        ``p_s`` at which the main poppet lifts (Eq. 2 with y = 0) [Pa].
    main_flow : float
        Flow at which the main poppet lifts, carried by the pilot alone [m^3/s].
    """

    pilot: Any
    main: Any
    main_flow: Any

    def to_dict(self):
        return {k: float(v) for k, v in asdict(self).items()}


def cracking_pressures(params: ValveParameters | None = None) -> CrackingPressures:
    """Cracking pressures of pilot and main stages and the main-stage opening flow.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.

    Returns
    -------
    CrackingPressures
        Pressures [Pa] and flow [m^3/s].
    """
    p = ValveParameters() if params is None else params
    pilot = p.k_2 * p.x_0 / p.A_2                                              # Eq. (5), x = 0
    dp_main = p.k_1 * p.y_0 / p.A_1                                            # Eq. (2), y = 0
    a_r1 = p.C_r1 * np.pi * p.d_r1 ** 2 / 4

    def dp_of_x(x):
        _, _, _, _, Q_x, _ = _chain(p, x)
        return 0.5 * p.rho * (Q_x / a_r1) ** 2 - dp_main

    x_c = _bisect(dp_of_x, np.zeros(np.shape(dp_main)), _x_max(p) * (1 - 1e-12))
    p_s, p_c, _, _, Q_x, _ = _chain(p, x_c)
    return CrackingPressures(pilot=_out(pilot), main=_out(p_c + dp_main), main_flow=_out(Q_x))


@dataclass(frozen=True)
class StaticCharacteristic:
    """Static p-Q characteristic: ``p_s`` against flow.

    Attributes
    ----------
    flow : ndarray
        Flows [m^3/s].
    p_s : ndarray
        Inlet pressure [Pa].
    operating_points : OperatingPoint
        The full static solution at every flow.
    cracking : CrackingPressures
        Both stages' cracking pressures.
    """

    flow: np.ndarray
    p_s: np.ndarray
    operating_points: OperatingPoint
    cracking: CrackingPressures

    def plot(self, ax=None, **kwargs):
        """Draw the characteristic (see :func:`reliefvalve_lti.plotting.static.plot_static_characteristic`)."""
        from .plotting.static import plot_static_characteristic
        return plot_static_characteristic(self, ax=ax, **kwargs)

    def to_csv(self, path=None) -> str:
        """The characteristic as CSV (every static quantity at every flow, SI)."""
        return self.operating_points.to_csv(path)

    def to_dict(self):
        return {"flow": self.flow.tolist(), "p_s": self.p_s.tolist(),
                "main_open": np.asarray(self.operating_points.main_open).tolist(),
                "cracking": self.cracking.to_dict()}


def static_characteristic(params: ValveParameters | None = None, flows=None) -> StaticCharacteristic:
    """Static pressure-flow characteristic, Eqs. (1)-(7).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flows : array_like, optional
        Flows [m^3/s]; default 200 points from 0.1 to 120 L/min.
    """
    p = ValveParameters() if params is None else params
    if flows is None:
        flows = np.linspace(0.1, 120.0, 200) / 60e3
    flows = np.asarray(flows, dtype=float)
    op = operating_point(p, flows, warn=False)
    return StaticCharacteristic(flow=flows, p_s=np.asarray(op.p_s), operating_points=op,
                                cracking=cracking_pressures(p))


def static_residuals(params=None, flow=RATED_FLOW, *, p_s, p_c, x, y) -> dict:
    """Residuals of Eqs. (1), (2), (4), (5) at given pressures [Pa] and openings [m].

    Used to test whether a printed operating point (Table 4) solves the static
    model.  Returns ``{"flow_eq1": Q_x + Q_y - flow [m^3/s], "implied_flow": Q_x + Q_y,
    "force_main_eq2": [N], "r1_eq4": Q_r1 - Q_x [m^3/s], "force_pilot_eq5": [N],
    "p_c_eq5": p_c that Eq. (5) gives at x [Pa]}``.
    """
    p = ValveParameters() if params is None else params
    K_D, K_G = flow_force_coefficients(p)
    rq = np.sqrt(2.0 / p.rho)
    Q_y = p.C_d1 * np.pi * p.d_1 * np.sin(p.alpha) * y * rq * np.sqrt(p_s)      # Eq. (3)
    Q_x = p.C_d2 * np.pi * p.d_2 * np.sin(p.beta) * x * rq * np.sqrt(p_c)       # Eq. (7)
    Q_r1 = p.C_r1 * np.pi * p.d_r1 ** 2 / 4 * rq * np.sqrt(p_s - p_c)          # Eq. (4)
    return {
        "implied_flow": Q_x + Q_y,
        "flow_eq1": Q_x + Q_y - flow,                                          # Eq. (1)
        "force_main_eq2": p.A_1 * (p_s - p_c) - p.k_1 * (y + p.y_0) - K_D * y * p_s,  # Eq. (2)
        "r1_eq4": Q_r1 - Q_x,
        "force_pilot_eq5": p.A_2 * p_c - p.k_2 * (x + p.x_0) - K_G * x * p_c,  # Eq. (5)
        "p_c_eq5": p.k_2 * (x + p.x_0) / (p.A_2 - K_G * x),
        "Q_x": Q_x, "Q_y": Q_y, "Q_r1": Q_r1,
    }
