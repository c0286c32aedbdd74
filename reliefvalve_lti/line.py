"""Hydraulic lines: exact four-pole matrices and a modal state-space approximation.

Exact model (frequency domain)
------------------------------
A uniform line of length ``L`` and flow area ``A`` is the two-port (ISO 15086-1,
"four-pole" or transmission matrix)::

    [P_1]   [ cosh G         Z_c sinh G ] [P_2]
    [Q_1] = [ sinh G / Z_c   cosh G     ] [Q_2]        determinant 1 (reciprocity)

with upstream end 1, downstream end 2, flows positive from 1 to 2, the propagation
operator ``G = L sqrt(Z Y)`` and the characteristic impedance ``Z_c = sqrt(Z / Y)``
built from the series impedance ``Z(s)`` and the shunt admittance ``Y(s) = A s / E_eff``
per unit length.  Lossless: ``Z = rho s / A``.  Dissipative (the default): the laminar
frequency-dependent friction of D'Souza & Oldenburger (1964), in the Bessel-function form
of Goodson & Leonard (1972) and Stecki & Davis (1986),

    Z(s) = rho s / (A B(s)),  B(s) = 1 - 2 J_1(j k r_0) / (j k r_0 J_0(j k r_0)) = I_2(k r_0) / I_0(k r_0),
    k = sqrt(s / nu),

which tends to the Poiseuille resistance ``8 mu / (pi r_0^4)`` plus ``4/3`` of the
inertance at low frequency and to the inviscid line plus a Stokes boundary layer at high
frequency; ``+ dR`` for turbulent mean flow (below).  The matrix entries are computed
as ``cosh G``, ``L Z sinh(G)/G``, ``L Y sinh(G)/G``: even functions of ``G``, so no
branch of the square root has to be chosen, and the model is meromorphic in ``s``.

Turbulent correction
--------------------
When the mean flow is turbulent (``Re > 2300``) the steady friction is larger than the
laminar one.  The correction used (the quasi-steady correction of e.g. Stecki & Davis
1986, and of the TLM lines of Krus et al. 1994) adds the difference between the
linearised turbulent resistance per unit length and the laminar one as a
frequency-independent series resistance::

    dR = dR_t/dQ - 8 mu / (pi r_0^4),   dR_t/dQ = 1.75 f rho v / (2 d A),   f = 0.316 Re^-0.25 (Blasius)

(``Delta p ~ Q^1.75`` for Blasius friction).  It keeps the laminar unsteady
(frequency-dependent) part, which underestimates the unsteady friction of turbulent
flow at high frequency (Vardy & Brown 1995): the turbulent line is, if anything, less
damped here than in reality.  Blasius is valid to ``Re`` about 1e5.

The circuit port
----------------
With the pump an ideal flow source ``q_p`` into the source volume ``V_s`` at end 1
(:class:`~reliefvalve_lti.circuit.Circuit`), the line seen with inputs ``(q_p, p_2)``
and outputs ``(p_1, Q_2)`` is the hybrid matrix

    H = 1/D_1 [[ B, 1 ], [ 1, -(C + s C_s A) ]],   D_1 = cosh G + s C_s Z_c sinh G,  C_s = V_s / E

(entries of the four-pole matrix ``[[A, B], [C, D]]``).  ``Y_o = -H_22`` is the
admittance the valve sees looking upstream into the line (the source admittance).

Modal model (state space)
-------------------------
The poles of ``H`` are the zeros ``lambda_k`` of ``D_1``: the line's modes with end 1
closed by the source volume and end 2 held at constant pressure (quarter-wave modes
for ``V_s = 0``).  They are found by Newton's method on the exact dissipative ``D_1``
from the lossless roots, and each mode enters with its exact residue (``H`` has
rank-one residues, so one complex state per mode carries all four entries).  The
truncated modes are replaced by their low-frequency effect (the static correction of
modal truncation): a feedthrough matching ``H(0)`` and, in ``Q_2``, a residual
compliance ``C_res`` [m^3/Pa] such that ``Y_o'(0) = V_line / E_eff + C_s`` exactly.
``C_res`` is an improper term (``Q_2 = -s C_res p_2``); it is lumped into the valve's
chamber A by :mod:`reliefvalve_lti.linear_model` (physically: the compliance of the
unresolved modes sits at the valve port).  The order (number of modes) is chosen as the
smallest one whose source admittance matches the exact one within ``tol`` of the
lossless characteristic admittance ``1/Z_0 = A/(rho c)`` on ``0 < omega <= band``
(:data:`DEFAULT_BAND`, :data:`DEFAULT_TOL`); the order and error are reported.

References
----------
D'Souza, A. F., Oldenburger, R. (1964) Dynamic response of fluid lines. J. Basic Eng. 86, 589-598.
Goodson, R. E., Leonard, R. G. (1972) A survey of modeling techniques for fluid line transients.
J. Basic Eng. 94, 474-482.  Stecki, J. S., Davis, D. C. (1986) Fluid transmission lines -
distributed parameter models. Proc. IMechE 200(A4), 215-236.  ISO 15086-1:2001, Hydraulic fluid
power - Determination of the fluid-borne noise characteristics of components and systems.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import special

from .circuit import Circuit
from .errors import ParameterError
from .parameters import resolve_params

__all__ = ["LAMINAR_RE", "DEFAULT_BAND", "DEFAULT_TOL", "LineData", "line_data", "series_impedance",
           "four_pole", "hybrid_matrix", "source_admittance", "blocked_input_impedance",
           "turbulent_resistance", "frequency_response_data", "ModalLine", "modal_line", "modal_errors",
           "line_modes"]

LAMINAR_RE = 2300.0
"""Largest Reynolds number taken as laminar [-]; above it the turbulent correction applies."""

DEFAULT_BAND = 8.0e3
"""Default upper end of the band over which the modal model must match [rad/s]: 1.45 times the
valve's pilot mode (5.5e3 rad/s at Table 3) and 18 times the main-loop crossover (450 rad/s),
the two valve dynamics a line mode can couple with.  The valve's third mode (1.7e4 rad/s,
chamber C and R1) lies above it; the truncated line modes act on it through the residual
compliance.  The Nyquist route on the exact line checks the choice (tests, report)."""

DEFAULT_TOL = 0.02
"""Default accuracy target of the modal model: largest error of the source admittance over the
band, relative to the lossless characteristic admittance ``A/(rho c)`` [-]."""


@dataclass(frozen=True)
class LineData:
    """Line and fluid constants over a batch (arrays broadcast to one shape ``shape``), SI.

    ``L`` [m], ``d`` [m], ``A`` [m^2], ``rho`` [kg/m^3], ``nu`` [m^2/s], ``E_eff`` [Pa],
    ``c`` [m/s], ``Z0`` [Pa s/m^3], ``C_s`` source compliance [m^3/Pa], ``dR`` turbulent
    extra resistance per length [Pa s/m^4], ``Re`` [-], ``dissipative`` (bool).
    """

    L: np.ndarray
    d: np.ndarray
    A: np.ndarray
    rho: np.ndarray
    nu: np.ndarray
    E_eff: np.ndarray
    c: np.ndarray
    Z0: np.ndarray
    C_s: np.ndarray
    dR: np.ndarray
    Re: np.ndarray
    dissipative: bool

    @property
    def shape(self):
        return self.L.shape

    @property
    def volume(self):
        """Line volume [m^3]."""
        return self.A * self.L

    @property
    def compliance(self):
        """Total compliance of line and source volume ``A L / E_eff + C_s`` [m^3/Pa]."""
        return self.A * self.L / self.E_eff + self.C_s

    def expand(self):
        """The constants with a trailing axis (for broadcasting against frequencies)."""
        return {k: getattr(self, k)[..., None] for k in ("L", "d", "A", "rho", "nu", "E_eff", "c", "Z0",
                                                         "C_s", "dR")}


def turbulent_resistance(params=None, *, circuit: Circuit, flow=None):
    """Extra series resistance per unit length for turbulent mean flow ``dR`` [Pa s/m^4].

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Fluid properties ``rho``, ``mu``; default Table 3.
    circuit : Circuit
        The line.
    flow : float, optional
        Mean flow through the line [m^3/s]; default the valve's operating flow.

    Returns
    -------
    ndarray
        ``max(0, 1.75 f rho v / (2 d A) - 8 mu / (pi r_0^4))`` where ``Re > 2300``, else 0
        (module docstring, Blasius ``f = 0.316 Re^-0.25``).
    """
    from .steady_state import resolve_flow
    p = resolve_params(params)
    q = np.abs(np.asarray(resolve_flow(p, flow), dtype=float))
    d = np.asarray(circuit.line_diameter, dtype=float)
    A = np.pi * d ** 2 / 4.0
    rho, mu = np.asarray(p.rho, dtype=float), np.asarray(p.mu, dtype=float)
    Re = 4.0 * rho * q / (np.pi * d * mu)
    v = q / A
    f = 0.316 * np.maximum(Re, 1.0) ** -0.25                      # Blasius
    dRt = 1.75 * f * rho * v / (2.0 * d * A)                      # d(Delta p / L)/dQ, Delta p ~ Q^1.75
    R_lam = 128.0 * mu / (np.pi * d ** 4)                         # Poiseuille, per length
    return np.where(Re > LAMINAR_RE, np.maximum(dRt - R_lam, 0.0), 0.0)


def line_data(params=None, *, circuit: Circuit, flow=None) -> LineData:
    """Constants of the line (and source volume) for the fluid of ``params``, broadcast over the batch.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Fluid properties ``E``, ``rho``, ``mu``; default Table 3.
    circuit : Circuit
    flow : float, optional
        Mean flow [m^3/s] (turbulent correction); default the valve's operating flow.
    """
    from .steady_state import resolve_flow
    if not isinstance(circuit, Circuit):
        raise ParameterError(f"circuit: expected a Circuit, got {type(circuit).__name__}")
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    diss = circuit.line_model == "dissipative"
    E_eff = circuit.effective_bulk_modulus(p)
    dR = turbulent_resistance(p, circuit=circuit, flow=q) if diss else np.zeros(())
    Re = circuit.reynolds_number(p, flow=q)
    arrays = np.broadcast_arrays(
        np.asarray(circuit.line_length, float), np.asarray(circuit.line_diameter, float),
        np.asarray(p.rho, float), np.asarray(p.mu, float), np.asarray(p.E, float),
        np.asarray(E_eff, float), np.asarray(circuit.source_volume, float), np.asarray(dR, float),
        np.asarray(Re, float))
    L, d, rho, mu, E, E_eff, V_s, dR, Re = (np.array(a, dtype=float) for a in arrays)
    A = np.pi * d ** 2 / 4.0
    c = np.sqrt(E_eff / rho)
    return LineData(L=L, d=d, A=A, rho=rho, nu=mu / rho, E_eff=E_eff, c=c, Z0=rho * c / A,
                    C_s=V_s / E, dR=dR, Re=Re, dissipative=diss)


def _data(params, circuit, flow, data):
    return data if data is not None else line_data(params, circuit=circuit, flow=flow)


def _bessel_ratio(z):
    """``I_2(z) / I_0(z)`` for complex ``z`` (scaled Bessel functions; series near 0)."""
    z = np.asarray(z, dtype=complex)
    out = np.empty_like(z)
    small = np.abs(z) < 1e-3
    zz = z[small] ** 2
    out[small] = zz / 8.0 * (1.0 - zz / 6.0)                      # I_2/I_0 = z^2/8 (1 - z^2/6 + ...)
    zb = z[~small]
    out[~small] = special.ive(2, zb) / special.ive(0, zb)
    return out


def _inv_B_s(s, nu, r0):
    """``s / B(s)`` with ``B = I_2(k r_0)/I_0(k r_0)``, ``k = sqrt(s/nu)`` (finite at s = 0) [1/s]."""
    s = np.asarray(s, dtype=complex)
    z2 = r0 ** 2 * s / nu
    z = np.sqrt(z2)
    small = np.abs(z) < 1e-3
    out = np.empty(np.broadcast(s, z).shape, dtype=complex)
    sb = np.broadcast_to(s, out.shape)
    zb2 = np.broadcast_to(z2, out.shape)
    nub = np.broadcast_to(nu, out.shape)
    r0b = np.broadcast_to(r0, out.shape)
    # series: s / B = (8 nu / r0^2) (1 + z^2/6 + ...)  -> Poiseuille resistance + 4/3 of the inertance
    out[small] = 8.0 * nub[small] / r0b[small] ** 2 * (1.0 + zb2[small] / 6.0)
    big = ~small
    out[big] = sb[big] / _bessel_ratio(np.broadcast_to(z, out.shape)[big])
    return out


def series_impedance(s, params=None, *, circuit: Circuit, flow=None, data: LineData | None = None):
    """Series impedance per unit length ``Z(s)`` [Pa s/m^4] (module docstring).

    ``s`` [rad/s] of shape ``(n,)`` (or broadcastable to ``batch + (n,)``); returns ``batch + (n,)``.
    """
    g = _data(params, circuit, flow, data)
    e = g.expand()
    s = np.asarray(s, dtype=complex)
    if not g.dissipative:
        return e["rho"] * s / e["A"] + 0.0 * e["L"]
    return e["rho"] / e["A"] * _inv_B_s(s, e["nu"], e["d"] / 2.0) + e["dR"]   # D'Souza & Oldenburger (1964)


def _entries(s, g: LineData):
    """``cosh G``, ``L Z sinh(G)/G``, ``L Y sinh(G)/G`` and ``s`` broadcast, shape batch + (n,)."""
    e = g.expand()
    s = np.asarray(s, dtype=complex)
    Z = series_impedance(s, data=g, circuit=None)
    Y = e["A"] * s / e["E_eff"]
    G2 = e["L"] ** 2 * Z * Y
    G = np.sqrt(G2)
    ch = np.cosh(G)
    shc = np.sinc(1j * G / np.pi)                                 # sinh(G)/G, even in G
    return ch, e["L"] * Z * shc, e["L"] * Y * shc, np.broadcast_to(s, ch.shape), e


def four_pole(s, params=None, *, circuit: Circuit, flow=None, data: LineData | None = None) -> np.ndarray:
    """Four-pole (transmission) matrix ``[[A, B], [C, D]]``, ``[P_1, Q_1] = T [P_2, Q_2]`` (ISO 15086-1).

    Parameters
    ----------
    s : array_like
        Complex frequencies [rad/s], shape ``(n,)``.
    params : ValveParameters or ParameterBatch, optional
        Fluid properties; default Table 3.
    circuit : Circuit
    flow : float, optional
        Mean flow [m^3/s]; default the operating flow.

    Returns
    -------
    ndarray, shape ``batch + (n, 2, 2)``
        ``A = D`` [-], ``B`` [Pa s/m^3], ``C`` [m^3/(Pa s)].

    Examples
    --------
    >>> from reliefvalve_lti.circuit import Circuit
    >>> T = four_pole([100j, 1000j], circuit=Circuit(line_length=5.0))
    >>> bool(np.allclose(np.linalg.det(T), 1.0))
    True
    """
    g = _data(params, circuit, flow, data)
    ch, Bm, Cm, _, _ = _entries(s, g)
    return np.stack([np.stack([ch, Bm], -1), np.stack([Cm, ch], -1)], -2)


def hybrid_matrix(s, params=None, *, circuit: Circuit, flow=None, data: LineData | None = None) -> np.ndarray:
    """Hybrid matrix of line and source volume: ``[p_1, Q_2] = H [q_p, p_2]`` (module docstring).

    Returns shape ``batch + (n, 2, 2)``: ``H_11`` [Pa s/m^3], ``H_12 = H_21`` [-], ``H_22`` [m^3/(Pa s)].
    """
    g = _data(params, circuit, flow, data)
    ch, Bm, Cm, sb, e = _entries(s, g)
    D1 = ch + sb * e["C_s"] * Bm
    N = Cm + sb * e["C_s"] * ch
    return np.stack([np.stack([Bm / D1, 1.0 / D1], -1), np.stack([1.0 / D1, -N / D1], -1)], -2)


def source_admittance(s, params=None, *, circuit: Circuit, flow=None, data: LineData | None = None) -> np.ndarray:
    """Admittance seen from the valve port looking upstream ``Y_o = -Q_2/p_2`` at ``q_p = 0`` [m^3/(Pa s)].

    ``Y_o = (C + s C_s A) / (D + s C_s B)``; shape ``batch + (n,)``.
    """
    g = _data(params, circuit, flow, data)
    ch, Bm, Cm, sb, e = _entries(s, g)
    return (Cm + sb * e["C_s"] * ch) / (ch + sb * e["C_s"] * Bm)


def blocked_input_impedance(s, params=None, *, circuit: Circuit, flow=None, data: LineData | None = None):
    """Input impedance at end 1 of the line blocked at end 2 (``Q_2 = 0``): ``A / C`` [Pa s/m^3].

    Lossless: ``Z_0 coth(s L / c)``, poles at ``f = k c/(2L)``, zeros at ``f = (2k-1) c/(4L)``.
    """
    g = _data(params, circuit, flow, data)
    ch, _, Cm, _, _ = _entries(s, g)
    return ch / Cm


def frequency_response_data(omega, params=None, *, circuit: Circuit, flow=None, quantity: str = "source_admittance"):
    """A ``control.FrequencyResponseData`` of one line quantity at ``omega`` [rad/s].

    ``quantity``: ``"source_admittance"`` (``Y_o``, input ``p_2`` [Pa], output ``Q_2`` [m^3/s]),
    ``"transmission"`` (``H_21``, pump flow to valve flow at constant valve pressure [-]),
    ``"blocked_input_impedance"`` ([Pa s/m^3]).  One circuit only.
    """
    import control
    omega = np.asarray(omega, dtype=float)
    g = line_data(params, circuit=circuit, flow=flow)
    if g.shape != ():
        raise ParameterError("frequency_response_data: takes one circuit; evaluate four_pole() for batches")
    s = 1j * omega
    if quantity == "source_admittance":
        val = source_admittance(s, data=g, circuit=circuit)
    elif quantity == "transmission":
        val = hybrid_matrix(s, data=g, circuit=circuit)[..., 1, 0]
    elif quantity == "blocked_input_impedance":
        val = blocked_input_impedance(s, data=g, circuit=circuit)
    else:
        raise ParameterError(f"quantity: {quantity!r} is not one of 'source_admittance', 'transmission', "
                             f"'blocked_input_impedance'")
    return control.FrequencyResponseData(np.asarray(val).ravel(), omega, name=f"line-{quantity}")


# ---------------------------------------------------------------------------------------------
# modal model
# ---------------------------------------------------------------------------------------------
def _lossless_roots(beta, n):
    """Roots ``theta_k`` of ``cos(theta) = beta theta sin(theta)``, k = 1..n, one per ((k-1)pi, (k-1/2)pi]."""
    beta = np.asarray(beta, dtype=float)[..., None]
    k = np.arange(1, n + 1)
    lo = np.broadcast_to((k - 1) * np.pi + 1e-300, beta.shape[:-1] + (n,)).astype(float).copy()
    hi = np.broadcast_to((k - 0.5) * np.pi, lo.shape).astype(float).copy()
    sgn = (-1.0) ** (k - 1)                     # sign of g at lo
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        gm = (np.cos(mid) - beta * mid * np.sin(mid)) * sgn
        pos = gm > 0
        lo = np.where(pos, mid, lo)
        hi = np.where(pos, hi, mid)
    return 0.5 * (lo + hi)


def _D1(s, g):
    ch, Bm, _, sb, e = _entries(s, g)
    return ch + sb * e["C_s"] * Bm


def _modal_roots(g: LineData, n: int, *, iterations: int = 40):
    """Zeros of ``D_1`` (the modes), shape ``batch + (n,)``, by Newton from the lossless roots."""
    beta = g.C_s * g.c ** 2 * g.rho / (g.A * g.L)                 # C_s Z_0 c / L
    theta = _lossless_roots(beta, n)
    s = 1j * theta * (g.c / g.L)[..., None]
    lim = 0.25 * np.pi * (g.c / g.L)[..., None]
    # every root stops on its own (after its first step below 1e-13 relative): a root's iterates
    # depend on its own line only, so a line's modes do not depend on the other lines of the batch
    active = np.ones(s.shape, dtype=bool)
    last = np.full(s.shape, np.inf + 0j)
    for _ in range(iterations):
        f = _D1(s, g)
        h = 1e-7 * np.abs(s)
        df = (_D1(s + h, g) - _D1(s - h, g)) / (2.0 * h)
        step = f / df
        # keep each root near its lossless neighbour: limit the step to a quarter mode spacing
        mag = np.abs(step)
        step = np.where(mag > lim, step * lim / np.maximum(mag, 1e-300), step)
        s = np.where(active, s - step, s)
        last = np.where(active, step, last)
        active &= ~(np.abs(step) <= 1e-13 * np.abs(s))
        if not active.any():
            break
    step = last
    if not (np.all(np.abs(step) <= 1e-9 * np.abs(s)) and np.all(np.diff(s.imag, axis=-1) > 0)):
        raise ParameterError("line: the modal root search did not converge (line too viscous for the "
                             "modal model?); use the exact frequency-domain model")
    if not g.dissipative:
        s = 1j * s.imag                                           # exactly on the axis
    h = 1e-6 * np.abs(s)
    dD1 = (_D1(s + h, g) - _D1(s - h, g)) / (2.0 * h)
    _, Bm, _, _, _ = _entries(s, g)
    return s, Bm, dD1


def line_modes(params=None, *, circuit: Circuit, flow=None, n: int = 10) -> np.ndarray:
    """The first ``n`` modes of line and source volume (zeros of ``D_1``, upper half plane) [rad/s].

    Shape ``batch + (n,)``; the modes of the line closed by the source volume at the pump end and
    held at constant pressure at the valve end (module docstring).
    """
    return _modal_roots(line_data(params, circuit=circuit, flow=flow), int(n))[0]


@dataclass(frozen=True)
class ModalLine:
    """Modal state-space model of line and source volume, inputs ``(q_p, p_2)``, outputs ``(p_1, Q_2)``.

    Over a batch of circuits each design has its own order (:attr:`orders`); the arrays hold
    :attr:`order` (the largest) modes.  :meth:`uniform` gives a model with one order for all.

    Attributes
    ----------
    poles : ndarray, shape ``batch + (order,)``
        The modes ``lambda_k`` (upper half plane; with their conjugates) [rad/s].
    B_mode : ndarray
        ``B`` entry of the four-pole matrix at each mode [Pa s/m^3] (input weight of ``q_p``).
    dD1 : ndarray
        ``D_1'(lambda_k)`` [s].
    D_cum : ndarray, shape ``batch + (order, 2, 2)``
        Feedthrough of the static correction for each truncation order (``H(0)`` matched).
    C_cum : ndarray, shape ``batch + (order,)``
        Residual compliance ``C_res`` [m^3/Pa] for each truncation order.
    err_cum : ndarray, shape ``batch + (order,)``
        Largest error of ``Y_o`` over the band (relative to ``A/(rho c)``) for each order.
    orders : ndarray of int, shape ``batch``
        Order of each design (smallest meeting ``tol``, or the order asked for).
    band : float
        Band of the accuracy target [rad/s].
    tol : float
        Accuracy target (relative to ``A/(rho c)``).
    data : LineData
    """

    poles: np.ndarray
    B_mode: np.ndarray
    dD1: np.ndarray
    D_cum: np.ndarray
    C_cum: np.ndarray
    err_cum: np.ndarray
    orders: np.ndarray
    band: float
    tol: float
    data: LineData

    @property
    def order(self) -> int:
        """Largest order in the batch (number of modes)."""
        return int(self.poles.shape[-1])

    @property
    def nstates(self) -> int:
        return 2 * self.order

    def _at_order(self, arr):
        """``arr[..., orders - 1, ...]`` per design; ``arr`` of shape batch + (order,) + tail."""
        nb = self.orders.ndim
        tail = arr.shape[nb + 1:]
        flat = arr.reshape((-1, arr.shape[nb]) + tail)
        out = flat[np.arange(flat.shape[0]), (self.orders - 1).reshape(-1)]
        return out.reshape(self.orders.shape + tail)

    @property
    def D(self) -> np.ndarray:
        """Feedthrough at each design's order, shape ``batch + (2, 2)``."""
        return self._at_order(self.D_cum)

    @property
    def residual_compliance(self) -> np.ndarray:
        """``C_res`` [m^3/Pa] at each design's order, to be lumped at the valve port (module docstring)."""
        return self._at_order(self.C_cum)

    @property
    def error(self) -> np.ndarray:
        """Achieved error at each design's order (relative to ``A/(rho c)``)."""
        return self._at_order(self.err_cum)

    def uniform(self, order: int | None = None) -> "ModalLine":
        """The model with ``order`` modes (default :attr:`order`) for every design."""
        n = self.order if order is None else int(order)
        if not 1 <= n <= self.order:
            raise ParameterError(f"order: {order!r} must lie in 1..{self.order}")
        return ModalLine(poles=self.poles[..., :n], B_mode=self.B_mode[..., :n], dD1=self.dD1[..., :n],
                         D_cum=self.D_cum[..., :n, :, :], C_cum=self.C_cum[..., :n], err_cum=self.err_cum[..., :n],
                         orders=np.full(self.orders.shape, n), band=self.band, tol=self.tol, data=self.data)

    def take(self, index) -> "ModalLine":
        """The designs ``index`` of the flattened batch (a 1-D batch), orders kept."""
        def f(a, extra):
            return a.reshape((-1,) + a.shape[a.ndim - extra:])[index]
        g = self.data
        gd = LineData(**{k: f(np.broadcast_to(getattr(g, k), g.shape), 0) for k in
                         ("L", "d", "A", "rho", "nu", "E_eff", "c", "Z0", "C_s", "dR", "Re")},
                      dissipative=g.dissipative)
        return ModalLine(poles=f(self.poles, 1), B_mode=f(self.B_mode, 1), dD1=f(self.dD1, 1),
                         D_cum=f(self.D_cum, 3), C_cum=f(self.C_cum, 1), err_cum=f(self.err_cum, 1),
                         orders=f(self.orders, 0), band=self.band, tol=self.tol, data=gd)

    def state_names(self) -> list[str]:
        return [f"mode{k + 1}_{part}" for k in range(self.order) for part in ("re", "im")]

    def matrices(self):
        """Real state matrices ``A (batch, 2n, 2n)``, ``B (batch, 2n, 2)``, ``C (batch, 2, 2n)``, ``D (batch, 2, 2)``
        with ``n`` = :attr:`order` modes for every design (use :meth:`uniform` first over a mixed batch).

        Each mode ``k`` is the complex state ``z' = lambda z + B_k q_p + p_2`` with outputs
        ``p_1 = 2 Re(g B_k z)``, ``Q_2 = 2 Re(g z)``, ``g = 1/(B_k D_1'(lambda_k))``, written in
        real coordinates ``(Re z, Im z)``.
        """
        if np.any(self.orders != self.order):
            raise ParameterError("ModalLine.matrices(): the designs have different orders; call uniform() first")
        lam, Bk = self.poles, self.B_mode
        g = 1.0 / (Bk * self.dD1)
        batch = lam.shape[:-1]
        n = self.order
        A = np.zeros(batch + (2 * n, 2 * n))
        B = np.zeros(batch + (2 * n, 2))
        C = np.zeros(batch + (2, 2 * n))
        i = np.arange(n)
        A[..., 2 * i, 2 * i] = lam.real
        A[..., 2 * i, 2 * i + 1] = -lam.imag
        A[..., 2 * i + 1, 2 * i] = lam.imag
        A[..., 2 * i + 1, 2 * i + 1] = lam.real
        B[..., 2 * i, 0] = Bk.real
        B[..., 2 * i + 1, 0] = Bk.imag
        B[..., 2 * i, 1] = 1.0
        for row, cvec in ((0, g * Bk), (1, g)):
            C[..., row, 2 * i] = 2.0 * cvec.real
            C[..., row, 2 * i + 1] = -2.0 * cvec.imag
        return A, B, C, np.array(self.D)

    def state_space(self):
        """The modal model as a ``control.StateSpace`` (one circuit), inputs ``q_p, p_2``,
        outputs ``p_1, Q_2``, states ``mode<k>_re``, ``mode<k>_im``; name ``"line"``.

        The residual compliance :attr:`residual_compliance` is not in it (improper term); see
        the module docstring."""
        import control
        if self.poles.ndim != 1:
            raise ParameterError("ModalLine.state_space(): takes one circuit; use matrices() for batches")
        A, B, C, D = self.matrices()
        return control.ss(A, B, C, D, inputs=["q_p", "p_2"], outputs=["p_1", "Q_2"],
                          states=self.state_names(), name="line")

    def hybrid_response(self, s):
        """Frequency response of the modal model incl. the residual compliance, shape ``batch + (n, 2, 2)``
        (every design at :attr:`order`)."""
        s = np.asarray(s, dtype=complex)[..., :, None]
        lam = self.poles[..., None, :]
        g = 1.0 / (self.B_mode * self.dD1)[..., None, :]
        Bk = self.B_mode[..., None, :]
        D = self.D_cum[..., -1, :, :]
        C_res = self.C_cum[..., -1]

        def modal(r):
            return np.sum(r / (s - lam) + np.conj(r) / (s - np.conj(lam)), axis=-1)

        h11 = modal(g * Bk * Bk) + D[..., None, 0, 0]
        h12 = modal(g * Bk) + D[..., None, 0, 1]
        h21 = modal(g * Bk) + D[..., None, 1, 0]
        h22 = modal(g) + D[..., None, 1, 1] - s[..., 0] * C_res[..., None]
        return np.stack([np.stack([h11, h12], -1), np.stack([h21, h22], -1)], -2)


def _correction(lam, Bk, dD1, g: LineData):
    """Feedthrough ``D`` matching ``H(0)``, per cumulative order: three arrays of shape batch + (n,)."""
    gk = 1.0 / (Bk * dD1)

    def at0(r):          # cumulative modal value at s = 0: sum 2 Re(r / (0 - lam))
        return np.cumsum(2.0 * np.real(-r / lam), axis=-1)

    H11_0 = (g.L * (g.rho / g.A * (8.0 * g.nu / (g.d / 2.0) ** 2) + g.dR) if g.dissipative
             else np.zeros(g.shape))                              # B(0) = L R_dc
    D11 = H11_0[..., None] - at0(gk * Bk * Bk)
    D12 = 1.0 - at0(gk * Bk)
    D22 = 0.0 - at0(gk)
    return D11, D12, D22


def modal_errors(params=None, *, circuit: Circuit, flow=None, max_order: int = 200, band: float = DEFAULT_BAND,
                 n_omega: int = 600):
    """Error of the modal source admittance for every order 1..``max_order`` (the convergence table).

    Returns
    -------
    orders : ndarray of int
    errors : ndarray, shape ``batch + (max_order,)``
        ``max |Y_N - Y_o| Z_0`` over ``0 < omega <= band`` [-].
    """
    g = line_data(params, circuit=circuit, flow=flow)
    lam, Bk, dD1 = _modal_roots(g, max_order)
    return np.arange(1, max_order + 1), _errors(lam, Bk, dD1, g, band, n_omega)[0]


def _omega_grid(band, n):
    return np.linspace(band / n, band, n)


def _errors(lam, Bk, dD1, g, band, n_omega):
    """Errors and residual compliances for every cumulative order, each of shape batch + (n,).

    ``D_22`` keeps ``Y_N(0) = Y_o(0) = 0``; the residual compliance is the least-squares fit of
    ``Im(Y_o - Y_modal) / omega`` over the band grid (the truncated modes act as a compliance in
    the band; fitting over the band, not at ``s = 0``, keeps out the low-frequency viscous part
    of the dissipative model, which no wave mode represents)."""
    w = _omega_grid(band, n_omega)
    s = 1j * w
    exact = source_admittance(s, data=g, circuit=None)            # batch + (nw,)
    gk = 1.0 / (Bk * dD1)                                         # batch + (n,)
    sl = s[:, None]
    # g/(s - lam) + conj(g)/(s - conj(lam)) = (2 Re(g) s - 2 Re(g conj(lam))) / (s^2 - 2 Re(lam) s + |lam|^2)
    num1, num0 = (2.0 * gk.real)[..., None, :], (-2.0 * (gk * np.conj(lam)).real)[..., None, :]
    den1, den0 = (-2.0 * lam.real)[..., None, :], (np.abs(lam) ** 2)[..., None, :]
    terms = (num1 * sl + num0) / (sl * sl + den1 * sl + den0)     # batch + (nw, n)
    cum = np.cumsum(terms, axis=-1)
    _, _, D22 = _correction(lam, Bk, dD1, g)
    rest = exact[..., None] + cum + D22[..., None, :]            # Y_o - (-(modal + D22))
    C_res = np.sum(w[:, None] * rest.imag, axis=-2) / np.sum(w ** 2)
    approx = -(cum + D22[..., None, :]) + sl * C_res[..., None, :]
    err = np.abs(approx - exact[..., None]) * g.Z0[..., None, None]
    return np.max(err, axis=-2), C_res


def modal_line(params=None, *, circuit: Circuit, flow=None, order: int | None = None, band: float = DEFAULT_BAND,
               tol: float = DEFAULT_TOL, max_order: int = 400, n_omega: int = 600) -> ModalLine:
    """Modal state-space model of the line, order chosen for ``tol`` over ``band`` (module docstring).

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Fluid properties; default Table 3.
    circuit : Circuit
        One circuit or a batch (array fields); each design gets its own order.
    flow : float, optional
        Mean flow [m^3/s]; default the operating flow.
    order : int, optional
        Number of modes for every design; default the smallest meeting ``tol``, per design.
    band : float
        Upper end of the accuracy band [rad/s]; default :data:`DEFAULT_BAND`.
    tol : float
        Largest error of ``Y_o`` over the band relative to ``A/(rho c)`` [-]; default :data:`DEFAULT_TOL`.
    max_order : int
        Largest order tried.
    n_omega : int
        Number of frequencies of the error grid (uniform on ``(0, band]``).

    Returns
    -------
    ModalLine

    Raises
    ------
    ParameterError
        When no order up to ``max_order`` meets ``tol``.

    Examples
    --------
    >>> from reliefvalve_lti.circuit import Circuit
    >>> m = modal_line(circuit=Circuit(line_length=2.0))
    >>> int(m.order), bool(m.error <= m.tol)
    (10, True)
    """
    g = line_data(params, circuit=circuit, flow=flow)
    if order is not None:
        n = int(order)
        if n < 1:
            raise ParameterError(f"order: {order!r} must be a positive number of modes")
        lam, Bk, dD1 = _modal_roots(g, n)
        errs, cres = _errors_chunked(lam, Bk, dD1, g, band, n_omega)
        orders = np.full(g.shape, n)
    else:
        m_band = int(np.max(np.ceil(band * g.L / (np.pi * g.c) + 0.5)))     # modes in the band
        n_try = min(max(2 * m_band + 2, 4), max_order)
        while True:
            lam, Bk, dD1 = _modal_roots(g, n_try)
            errs, cres = _errors_chunked(lam, Bk, dD1, g, band, n_omega)     # batch + (n_try,)
            ok = errs <= tol
            met = np.any(ok, axis=-1)
            if np.all(met):
                orders = np.argmax(ok, axis=-1) + 1
                n = int(np.max(orders))
                lam, Bk, dD1, errs, cres = lam[..., :n], Bk[..., :n], dD1[..., :n], errs[..., :n], cres[..., :n]
                break
            if n_try >= max_order:
                raise ParameterError(f"line: no modal order up to {max_order} meets tol = {tol:g} over "
                                     f"{band:g} rad/s (best {np.min(errs):.3g}: the modal form of the "
                                     "dissipative line's friction has an error floor); raise tol or max_order, "
                                     "or take the lossless line (CLI: --line-model lossless)")
            n_try = min(2 * n_try, max_order)
    D11, D12, D22 = _correction(lam, Bk, dD1, g)
    D = np.zeros(g.shape + (n, 2, 2))
    D[..., 0, 0] = D11
    D[..., 0, 1] = D12
    D[..., 1, 0] = D12
    D[..., 1, 1] = D22
    return ModalLine(poles=lam, B_mode=Bk, dD1=dD1, D_cum=D, C_cum=cres, err_cum=errs, orders=np.asarray(orders),
                     band=float(band), tol=float(tol), data=g)


def _errors_chunked(lam, Bk, dD1, g, band, n_omega, chunk_bytes=64e6):
    """:func:`_errors` over the flattened batch in chunks (bounded memory)."""
    if g.shape == ():
        return _errors(lam, Bk, dD1, g, band, n_omega)
    m = int(np.prod(g.shape))
    n = lam.shape[-1]
    per = max(1, int(chunk_bytes // (16 * n_omega * n * 3)))
    flat = {k: np.broadcast_to(getattr(g, k), g.shape).reshape(-1) for k in
            ("L", "d", "A", "rho", "nu", "E_eff", "c", "Z0", "C_s", "dR", "Re")}
    errs, cres = np.empty((m, n)), np.empty((m, n))
    L2, B2, d2 = lam.reshape(m, n), Bk.reshape(m, n), dD1.reshape(m, n)
    for i in range(0, m, per):
        sl = slice(i, min(m, i + per))
        gi = LineData(**{k: v[sl] for k, v in flat.items()}, dissipative=g.dissipative)
        errs[sl], cres[sl] = _errors(L2[sl], B2[sl], d2[sl], gi, band, n_omega)
    return errs.reshape(g.shape + (n,)), cres.reshape(g.shape + (n,))
