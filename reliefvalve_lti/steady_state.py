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

from .errors import OperatingPointError, MainStageClosedError, ParameterError
from .lti import bisect
from .parameters import ValveParameters, ParameterBatch, resolve_params
from .units import to_lpm, from_lpm, to_mm, to_mpa, to_si
from .export import json_ready

__all__ = ["OperatingPoint", "operating_point", "static_characteristic", "StaticCharacteristic",
           "cracking_pressures", "CrackingPressures", "SmallOpeningWarning", "RATED_FLOW",
           "flow_force_coefficients", "static_residuals", "resolve_flow", "default_flow_range", "default_flows",
           "FLOW_RANGE_LPM_AT_RATED", "FLOW_LIMIT_FACTOR", "P_S_LIMIT", "SMALL_OPENING_LIMIT",
           "plausibility_problems", "check_plausible", "stop_problems", "check_stops", "set_cracking_pressure", "static_flows", "small_opening_mask"]

RATED_FLOW = 90e-3 / 60.0
"""Rated flow of the paper's valve, 90 L/min [m^3/s] (Table 4); the default of
``ValveParameters.rated_flow``."""


def resolve_flow(params=None, flow=None):
    """The one way to default a flow argument: ``None`` means the valve's rated flow.

    Parameters
    ----------
    params : ValveParameters, ParameterBatch or None
        The valve; its ``rated_flow`` is the default (None: Table 3, 90 L/min).
    flow : float, array, str or None
        Flow [m^3/s], or a string with its unit (``"40 L/min"``); None for ``params.rated_flow``.

    Returns
    -------
    float or ndarray
        ``flow`` itself, or the valve's rated flow [m^3/s]: a float for one valve and for a
        batch whose designs share one rating, an array (one flow per design) otherwise.

    Examples
    --------
    >>> from reliefvalve_lti.units import to_lpm
    >>> round(to_lpm(resolve_flow(ValveParameters().replace(rated_flow="40 L/min"))), 9)
    40.0
    >>> resolve_flow(None, 1e-3)
    0.001
    >>> round(to_lpm(resolve_flow(None, "40 L/min")), 9)
    40.0
    """
    if isinstance(flow, str):        # "40 L/min", as the parameters take units (a bare number is m^3/s)
        return to_si("flow", flow, "m**3/s")
    if flow is not None:
        return flow
    rated = resolve_params(params).rated_flow
    if np.ndim(rated) and np.all(np.asarray(rated) == np.ravel(rated)[0]):
        return float(np.ravel(rated)[0])      # a batch of one rating: one flow, as for one valve
    return rated


FLOW_RANGE_LPM_AT_RATED = (10.0, 120.0)
"""The default flow range of the paper's valve at its 90 L/min rating, 10-120 L/min [L/min];
every default flow range scales it with the valve's rating (:func:`default_flow_range`)."""


def default_flow_range(params=None):
    """The default flow range of a valve: from 1/9 to 4/3 of its rated flow.

    For the paper's valve (rated 90 L/min) this is the 10-120 L/min of its figures; any
    other valve gets the same range relative to its own ``rated_flow``.  The ends are
    computed as ``(10, 120) L/min * rated_flow / (90 L/min)``, so that for Table 3 they are
    exactly the paper's numbers.  The low end is raised to 1.5 times the flow at which the
    main stage opens when that is higher (below it the main-stage analyses do not apply).

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.

    Returns
    -------
    tuple of float
        ``(lowest, highest)`` flow [m^3/s].

    Examples
    --------
    >>> from reliefvalve_lti.units import to_lpm
    >>> [to_lpm(q) for q in default_flow_range()]
    [10.0, 120.0]
    >>> [round(to_lpm(q), 9) for q in default_flow_range(ValveParameters().replace(rated_flow="45 L/min"))]
    [5.0, 60.0]
    """
    p = resolve_params(params)
    scale = _rating_scale(p)
    lo, hi = FLOW_RANGE_LPM_AT_RATED
    return max(from_lpm(lo) * scale, 1.5 * float(cracking_pressures(p).main_flow)), from_lpm(hi) * scale


def default_flows(params=None, n: int = 40):
    """``n`` evenly spaced flows over the valve's default range (the flow axis of a map).

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    n : int
        Number of flows [-].

    Returns
    -------
    ndarray
        Flows [m^3/s]: 10-120 L/min for Table 3, scaled with the rating otherwise
        (the same range as :func:`default_flow_range`, without its main-stage guard).
    """
    scale = _rating_scale(params)
    lo, hi = FLOW_RANGE_LPM_AT_RATED
    return from_lpm(np.linspace(lo * scale, hi * scale, n))


def _rating_scale(params):
    """``rated_flow / RATED_FLOW`` (exactly 1.0 for Table 3, so its ranges are unchanged)."""
    return resolve_params(params).rated_flow / RATED_FLOW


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
    """Vectorised bisection of ``fun(x) = 0`` with ``fun(lo) < 0 < fun(hi)`` (:func:`lti.bisect`
    down to floating-point resolution, several halvings per call of ``fun`` for a few brackets:
    the same numbers); returns the final midpoint."""
    lo, hi = bisect(lambda x: fun(x) < 0, np.array(lo, dtype=float, copy=True),
                    np.array(hi, dtype=float, copy=True), n=n, at_lo=True, until_resolution=True,
                    levels="auto")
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
                f"flow {to_lpm(q):.4g} L/min: the main poppet is seated (the pilot alone carries the flow); "
                f"{what} needs the main stage open: linear models, loops, margins, poles and normalisation "
                f"are defined only above the main-stage opening flow")
        return self

    def to_csv(self, path=None) -> str:
        """CSV of the point(s), one row per flow, SI units; written atomically to ``path`` if given."""
        from .export import write_csv
        cols = {f"{k} [{u}]": np.atleast_1d(getattr(self, k)) for k, u in _OP_UNITS.items()}
        cols.update({k: np.atleast_1d(getattr(self, k)) for k in ("main_open", "pilot_open")})
        return write_csv(path, cols)

    @json_ready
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


def operating_point(params: ValveParameters | ParameterBatch | None = None, flow=None,
                    warn: bool = True) -> OperatingPoint:
    """Solve the static Eqs. (1)-(7) for the operating point at ``flow``.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Parameter set, default Table 3; a batch solves every set at once.
    flow : float or array_like, optional
        Flow through the valve ``Q_p - Q_L`` [m^3/s], broadcast against the batch.
        Default the valve's ``rated_flow`` (:func:`resolve_flow`).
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
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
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


def _opening_ratios(p, x, y):
    """Relative size of the area terms neglected in Eqs. (3) and (7): main, pilot [-]."""
    ry = np.asarray(y * np.sin(2 * p.alpha) / (2 * p.d_1))
    rx = np.asarray(x * np.sin(2 * p.beta) / (2 * p.d_2))
    return ry, rx


def _warn_small_opening(p, x, y):
    ry, rx = _opening_ratios(p, x, y)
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

    @json_ready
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
    p = resolve_params(params)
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

    @json_ready
    def to_dict(self):
        return {"flow": self.flow.tolist(), "p_s": self.p_s.tolist(),
                "main_open": np.asarray(self.operating_points.main_open).tolist(),
                "cracking": self.cracking.to_dict()}


def static_flows(params=None, *, n: int = 200) -> np.ndarray:
    """Default flows of a static characteristic: ``n`` points from 1/900 to 4/3 of the rated flow.

    The upper end is that of :func:`default_flow_range`; the lower end is near zero so that
    the curve shows both cracking points.  For Table 3: 0.1 to 120 L/min.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    n : int
        Number of flows.

    Returns
    -------
    ndarray
        Flows [m^3/s].
    """
    return from_lpm(np.linspace(0.1, 120.0, n)) * _rating_scale(params)


def static_characteristic(params: ValveParameters | None = None, flows=None) -> StaticCharacteristic:
    """Static pressure-flow characteristic, Eqs. (1)-(7).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flows : array_like, optional
        Flows [m^3/s]; default 200 points from 1/900 to 4/3 of the rated flow (0.1 to
        120 L/min for Table 3; the upper end is that of :func:`default_flow_range`).
    """
    p = resolve_params(params)
    if flows is None:
        flows = static_flows(p)
    flows = np.asarray(flows, dtype=float)
    op = operating_point(p, flows, warn=False)
    return StaticCharacteristic(flow=flows, p_s=np.asarray(op.p_s), operating_points=op,
                                cracking=cracking_pressures(p))


def static_residuals(params=None, flow=None, *, p_s, p_c, x, y) -> dict:
    """Residuals of Eqs. (1), (2), (4), (5) at given pressures [Pa] and openings [m].

    Used to test whether a printed operating point (Table 4) solves the static
    model.  Returns ``{"flow_eq1": Q_x + Q_y - flow [m^3/s], "implied_flow": Q_x + Q_y,
    "force_main_eq2": [N], "r1_eq4": Q_r1 - Q_x [m^3/s], "force_pilot_eq5": [N],
    "p_c_eq5": p_c that Eq. (5) gives at x [Pa]}``.
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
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


# -- plausibility of an operating point ------------------------------------------------------
FLOW_LIMIT_FACTOR = 4.0
"""Largest accepted flow relative to the valve's rated flow [-].

Four times the rating: a relief valve passes more than its rating only in a fault, and
for Table 3 the main opening reaches the small-opening limit (:data:`SMALL_OPENING_LIMIT`)
at about 4.2 times the rating (380 L/min), so beyond this factor the model's Eqs. (3) and
(7) no longer describe the valve either."""

P_S_LIMIT = 63e6
"""Largest accepted inlet pressure p_s [Pa] (63 MPa).

The model keeps the bulk modulus ``E`` and the density ``rho`` of the oil constant, a fair
approximation over the working range of industrial relief valves (the paper's operating
point is 23 MPa; industrial cartridge relief valves are commonly rated up to 35-42 MPa).  63 MPa, about three
times the paper's point, is taken as the end of that range; a higher p_s almost always
means a unit mistake (e.g. a pre-compression in m instead of mm)."""


def plausibility_problems(params=None, *, flow=None, op=None, openings: bool = True) -> list:
    """Why an operating point lies outside what the model covers (empty list if it does not).

    Three checks, each giving one sentence that names the quantity, its value and the limit:

    * the flow is at most :data:`FLOW_LIMIT_FACTOR` times ``params.rated_flow``;
    * ``p_s`` is at most :data:`P_S_LIMIT`;
    * both openings keep the area terms neglected in Eqs. (3) and (7) under
      :data:`SMALL_OPENING_LIMIT` (``y << d_1``, ``x << d_2``).

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    flow : float or array_like, optional
        Flow(s) [m^3/s], default the rated flow.
    op : OperatingPoint, optional
        The operating point at ``flow`` if already solved.
    openings : bool
        Include the small-opening check (a characteristic over many flows may leave it out
        and mark the flows where it fails instead, see :func:`small_opening_mask`).

    Returns
    -------
    list of str
        One message per failed check (for arrays of flows, the worst flow of each check).
    """
    p = resolve_params(params)
    q = np.atleast_1d(np.asarray(resolve_flow(p, flow), dtype=float))
    if op is None:
        op = operating_point(p, q, warn=False)
    problems = []
    rated = float(np.max(p.rated_flow))
    ratio = q / p.rated_flow
    if np.any(ratio > FLOW_LIMIT_FACTOR):
        k = int(np.argmax(ratio))
        problems.append(
            f"flow {to_lpm(q[k]):.4g} L/min is {ratio.flat[k]:.3g} times the rated flow {to_lpm(rated):.4g} L/min "
            f"(more than {FLOW_LIMIT_FACTOR:g} times is outside what the valve is rated for; set rated_flow "
            f"if the rating is wrong)")
    p_s = np.atleast_1d(op.p_s)
    if np.any(p_s > P_S_LIMIT):
        k = int(np.argmax(p_s))
        problems.append(
            f"p_s = {to_mpa(p_s[k]):.4g} MPa at {to_lpm(q.flat[min(k, q.size - 1)]):.4g} L/min is above "
            f"{to_mpa(P_S_LIMIT):g} MPa, beyond the pressures the model (constant E and rho) is meant for; "
            f"check the spring pre-compressions and stiffnesses (bare numbers are SI: m, N/m)")
    ry, rx = _opening_ratios(p, np.atleast_1d(op.x), np.atleast_1d(op.y))
    for stage, r, opening, sym, d_name in (("main", ry, op.y, "y", "d_1"), ("pilot", rx, op.x, "x", "d_2")):
        if not openings:
            break
        if np.any(r > SMALL_OPENING_LIMIT):
            k = int(np.argmax(r))
            problems.append(
                f"the {stage} opening {sym} = {to_mm(np.atleast_1d(opening)[k]):.4g} mm at "
                f"{to_lpm(q.flat[min(k, q.size - 1)]):.4g} L/min is not small against "
                f"{d_name} = {to_mm(float(np.max(getattr(p, d_name)))):.4g} mm: the area term neglected in Eqs. (3)/(7) "
                f"is {100 * r.flat[k]:.1f} % (limit {100 * SMALL_OPENING_LIMIT:.0f} %)")
    return problems


def small_opening_mask(op: OperatingPoint) -> np.ndarray:
    """Where the small-opening assumption fails (either area term above :data:`SMALL_OPENING_LIMIT`).

    Parameters
    ----------
    op : OperatingPoint
        Operating point(s) with their parameters.

    Returns
    -------
    ndarray of bool
        True where ``y sin(2 alpha)/(2 d_1)`` or ``x sin(2 beta)/(2 d_2)`` exceeds the limit.
    """
    ry, rx = _opening_ratios(op.params, np.asarray(op.x), np.asarray(op.y))
    return (ry > SMALL_OPENING_LIMIT) | (rx > SMALL_OPENING_LIMIT)


def stop_problems(params=None, *, flow=None, op=None) -> list:
    """Stroke stops that cut the static opening: ``y_max`` / ``x_max`` below the equilibrium
    opening ``y`` / ``x`` at the flow (empty list without stops or if they clear it).

    A stop below the equilibrium holds the poppet off its steady state: the static curve, the
    linearisation and every analysis built on them no longer describe the valve.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the rated flow.
    op : OperatingPoint, optional
        The operating point at ``flow`` if already solved.

    Returns
    -------
    list of str
        One message per stop that cuts the opening.
    """
    p = resolve_params(params)
    if getattr(p, "y_max", None) is None and getattr(p, "x_max", None) is None:
        return []
    q = resolve_flow(p, flow)
    if op is None:
        op = operating_point(p, q, warn=False)
    problems = []
    for stage, sym, stop in (("main", "y", p.y_max), ("pilot", "x", p.x_max)):
        opening = float(np.max(np.atleast_1d(getattr(op, sym))))
        if stop is not None and stop < opening:
            problems.append(
                f"{sym}_max = {to_mm(stop):.4g} mm is below the {stage} opening {sym} = {to_mm(opening):.4g} mm "
                f"at {to_lpm(float(np.max(q))):.4g} L/min: the stop holds the poppet off its equilibrium")
    return problems


def check_stops(params=None, *, flow=None, op=None, allow_implausible: bool = False) -> None:
    """Refuse stroke stops below the equilibrium openings (:func:`stop_problems`) at the flow and
    at the rated flow, unless ``allow_implausible``.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the rated flow.
    op : OperatingPoint, optional
        The operating point at ``flow`` if already solved.
    allow_implausible : bool
        Accept such stops.

    Raises
    ------
    ParameterError
        One line naming the stop, the opening and how to override the check.
    """
    p = resolve_params(params)
    if allow_implausible or (getattr(p, "y_max", None) is None and getattr(p, "x_max", None) is None):
        return
    problems = stop_problems(p, flow=flow, op=op)
    if not problems and flow is not None:
        problems = stop_problems(p)
    if problems:
        raise ParameterError(f"{problems[0]}. Pass allow_implausible=True (CLI: --allow-implausible) to use it anyway")


def check_plausible(params=None, *, flow=None, allow_implausible: bool = False,
                    openings: bool = True) -> OperatingPoint:
    """Solve the operating point and refuse it if it lies outside the model's assumptions.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    flow : float or array_like, optional
        Flow(s) [m^3/s], default the rated flow.
    allow_implausible : bool
        Return the operating point even when :func:`plausibility_problems` finds some.
    openings : bool
        Include the small-opening check.

    Returns
    -------
    OperatingPoint
        The operating point(s), solved without the small-opening warning.

    Raises
    ------
    OperatingPointError
        One line: the first problem found and how to override the check.
    ParameterError
        A stroke stop below the equilibrium opening (:func:`check_stops`).

    Examples
    --------
    >>> from reliefvalve_lti.units import from_lpm
    >>> round(check_plausible(flow=from_lpm(90.0)).p_s / 1e6, 1)
    23.1
    >>> check_plausible(flow=from_lpm(5400.0))
    Traceback (most recent call last):
    ...
    reliefvalve_lti.errors.OperatingPointError: flow 5400 L/min is 60 times the rated flow 90 L/min ...
    """
    p = resolve_params(params)
    op = operating_point(p, resolve_flow(p, flow), warn=False)
    if not allow_implausible:
        if np.ndim(op.p_s) == 0:
            check_stops(p, flow=op.flow, op=op)
        problems = plausibility_problems(p, flow=op.flow, op=op, openings=openings)
        if problems:
            raise OperatingPointError(
                f"{problems[0]}. Pass allow_implausible=True (CLI: --allow-implausible) to use it anyway")
    return op


# -- setting the valve's pressure --------------------------------------------------------------
def set_cracking_pressure(params=None, *, pressure, by: str = "preload") -> ValveParameters:
    """A copy of the parameters whose pilot cracks at ``pressure``.

    The pilot poppet lifts when ``p_c A_2 = k_2 x_0`` (Eq. 5 with ``x = 0``); at that point
    no flow passes R1, so ``p_s = p_c`` and the cracking pressure is ``k_2 x_0 / A_2``.
    Solved in closed form for the pre-compression ``x_0 = pressure A_2 / k_2`` (``by="preload"``,
    the spring is re-shimmed) or the stiffness ``k_2 = pressure A_2 / x_0``
    (``by="stiffness"``, another spring).

    Parameters
    ----------
    params : ValveParameters, optional
        The valve, default Table 3.
    pressure : float or str
        Pilot cracking pressure [Pa], or a string with a unit (``"16 MPa"``).
    by : {"preload", "stiffness"}
        Which pilot spring quantity is changed.

    Returns
    -------
    ValveParameters
        The same valve with ``x_0`` or ``k_2`` changed.

    Raises
    ------
    ParameterError
        For a pressure that is not positive and finite, an unknown ``by``, or a resulting
        ``x_0``/``k_2`` outside its plausible range.

    Examples
    --------
    >>> p = set_cracking_pressure(pressure="16 MPa")
    >>> round(p.x_0 * 1e3, 4), round(cracking_pressures(p).pilot / 1e6, 6)
    (2.8274, 16.0)
    """
    p = resolve_params(params)
    value = to_si("pressure", pressure, "Pa")
    if not math.isfinite(value) or value <= 0:
        raise ParameterError(f"pressure: value {pressure!r} must be a positive, finite pressure (e.g. '16 MPa')")
    if by == "preload":
        return p.replace(x_0=value * p.A_2 / p.k_2)                           # Eq. (5), x = 0
    if by == "stiffness":
        return p.replace(k_2=value * p.A_2 / p.x_0)                           # Eq. (5), x = 0
    raise ParameterError(f"by: {by!r} is not one of 'preload', 'stiffness'")
