"""Stability of the valve in its circuit, by two independent routes.

(a) **Eigenvalues** of the coupled state space: the valve (Eqs. 19-27) and the modal line
model connected by ``control.interconnect`` (:func:`reliefvalve_lti.linear_model.state_space`
with ``circuit=``).

(b) **Nyquist criterion** on the exact, irrational minor-loop gain.  At the valve port the
upstream circuit (pump as an ideal flow source, source volume, line) is a source admittance
``Y_o(s)`` (:func:`reliefvalve_lti.line.source_admittance`) and the valve an input impedance
``Z_v(s) = p_s / Q`` (the isolated valve's transfer function with its own chamber ``V_A``).
The port pressure is ``p_s = Z_v / (1 + Z_v Y_o) Q_eq``, so the coupled system is stable
exactly when ``1 + L(s)`` with the minor-loop gain

    L(s) = Z_v(s) Y_o(s)

has no zero in the closed right half plane (Middlebrook's impedance-ratio criterion with
the roles of source and load as here).  ``L`` is evaluated on the imaginary axis with the
exact dissipative line; the number of clockwise encirclements ``N`` of -1 comes from
``control.nyquist_response`` on a ``control.FrequencyResponseData`` of ``L``, on a frequency
grid refined until the phase of ``1 + L`` moves less than 0.3 rad between neighbours.  The
open-loop right-half-plane poles ``P`` of ``L`` are counted, not assumed: the valve's
(eigenvalues of its state matrix with ``Re > 0``) plus the line's (zeros of ``D_1`` with
``Re > 0``, from the root search of :mod:`reliefvalve_lti.line`; none for a passive line).
Then ``Z = N + P`` closed-loop poles lie in the right half plane.

``L(0) = 0`` (the line's admittance vanishes at DC) and ``|L| < 1`` above a frequency
``omega_c`` found from the envelope ``|Z_v| coth(Re G) / |Z_c|`` of the loop, so the curve
beyond ``omega_c`` cannot wind around -1; the grid ends there.  A lossless line has its poles
on the imaginary axis and an unbounded envelope: the Nyquist route needs the dissipative
line model and reports no verdict for a lossless one.

The minor-loop gain and phase margins are ``control.stability_margins`` of the same
frequency response.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .circuit import Circuit
from .errors import ParameterError
from .lti import damping_ratio
from .linear_model import state_matrices, state_space
from .parameters import resolve_params
from .steady_state import resolve_flow
from .export import json_ready

__all__ = ["CircuitStability", "NyquistVerdict", "circuit_stability", "nyquist_verdict", "minor_loop_gain",
           "valve_input_impedance", "exact_root"]

PHASE_STEP = 0.3
"""Largest phase change of ``1 + L`` between neighbouring grid frequencies [rad]."""


def _valve_modal(m):
    """Poles and residues of the valve's ``p_s / Q`` (state 0 is ``p_s``)."""
    lam, V = np.linalg.eig(m.A)
    W = np.linalg.solve(V, m.B[:, 0])          # modal input weights
    res = V[0, :] * W                           # residues of p_s/Q
    return lam, res


def valve_input_impedance(s, params=None, *, flow=None, model="original", op=None):
    """Input impedance of the isolated valve ``Z_v(s) = p_s(s)/Q(s)`` [Pa s/m^3] at complex ``s`` [rad/s]."""
    m = state_matrices(resolve_params(params), flow=flow, model=model, op=op)
    lam, res = _valve_modal(m)
    s = np.asarray(s, dtype=complex)
    return np.sum(res / (s[..., None] - lam), axis=-1)


def minor_loop_gain(s, params=None, *, circuit: Circuit, flow=None, model="original", op=None):
    """Minor-loop gain ``L(s) = Z_v(s) Y_o(s)`` [-] at complex ``s`` [rad/s] (module docstring)."""
    from .line import source_admittance
    p = resolve_params(params)
    m = state_matrices(p, flow=flow, model=model, op=op)
    lam, res = _valve_modal(m)
    s = np.asarray(s, dtype=complex)
    Zv = np.sum(res / (s[..., None] - lam), axis=-1)
    return Zv * source_admittance(s, p, circuit=circuit, flow=m.op.flow)


def exact_root(params=None, *, circuit: Circuit, guess, flow=None, model="original", op=None,
               iterations: int = 40) -> complex:
    """A zero of ``1 + L(s)`` (a pole of the valve on the exact line) near ``guess`` [rad/s], by Newton.

    ``L`` is analytic off the negative real axis, so the exact line model can be continued to
    complex ``s``; started at a pole of the modal coupled model this gives the exact pole it
    approximates (the check of the modal model's accuracy on the coupled system).
    """
    s = complex(guess)
    for _ in range(iterations):
        f = 1.0 + minor_loop_gain(np.array([s]), params, circuit=circuit, flow=flow, model=model, op=op)[0]
        h = 1e-7 * abs(s)
        f1 = 1.0 + minor_loop_gain(np.array([s + h]), params, circuit=circuit, flow=flow, model=model, op=op)[0]
        step = f * h / (f1 - f)
        s -= step
        if abs(step) <= 1e-13 * abs(s):
            break
    return s


@dataclass(frozen=True)
class NyquistVerdict:
    """The Nyquist route's result.

    Attributes
    ----------
    stable : bool
        ``Z == 0``.
    encirclements : int
        Clockwise encirclements ``N`` of -1 by ``L(j omega)``, ``-inf < omega < inf``.
    open_loop_rhp : int
        Right-half-plane poles ``P`` of ``L`` (valve + line), counted.
    valve_rhp, line_rhp : int
        The two parts of ``P``.
    closed_loop_rhp : int
        ``Z = N + P``.
    omega : ndarray
        Grid frequencies [rad/s] (0 first).
    loop : ndarray
        ``L(j omega)`` [-].
    omega_c : float
        Frequency above which ``|L| < 1`` [rad/s].
    """

    stable: bool
    encirclements: int
    open_loop_rhp: int
    valve_rhp: int
    line_rhp: int
    closed_loop_rhp: int
    omega: np.ndarray = field(repr=False)
    loop: np.ndarray = field(repr=False)
    omega_c: float = 0.0

    def frd(self):
        """``control.FrequencyResponseData`` of ``L`` on the grid (``omega > 0``)."""
        import control
        return control.FrequencyResponseData(self.loop[1:], self.omega[1:], name="minor-loop")


def _envelope_cutoff(p, m, circuit, lam, res, g):
    """Smallest frequency on a log grid above which the loop envelope stays below 0.5 [rad/s]."""
    from .line import series_impedance
    w = np.logspace(0, 10, 401)
    s = 1j * w
    Zv = np.abs(np.sum(res / (s[:, None] - lam), axis=-1))
    Z = series_impedance(s, data=g, circuit=None)
    Y = g.A * s / g.E_eff
    G = g.L * np.sqrt(Z * Y)
    Zc = np.sqrt(Z / Y)
    a = np.abs(G.real)
    with np.errstate(divide="ignore", over="ignore"):
        env = Zv / np.abs(Zc) / np.tanh(np.maximum(a, 1e-300))
        # the source volume can only lower the port admittance's envelope at high frequency;
        # at low frequency the loop is bounded by |Z_v| |Y_o| itself, checked on the grid below
    above = env < 0.5
    # last index where the envelope is not below 0.5
    bad = np.nonzero(~above)[0]
    if len(bad) == 0:
        return w[0]
    if bad[-1] == len(w) - 1:
        raise ParameterError("circuit: the minor-loop gain does not fall below 1 up to 1e10 rad/s")
    return w[bad[-1] + 1]


def nyquist_verdict(params=None, *, circuit: Circuit, flow=None, model: str = "original", op=None,
                    max_refine: int = 14) -> NyquistVerdict:
    """Stability of the valve in its circuit by the Nyquist criterion on the exact minor-loop gain.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (``V_A`` is the valve's own inlet chamber).
    circuit : Circuit
        One circuit with a dissipative line.
    flow : float, optional
        Flow [m^3/s]; default the valve's operating flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
    max_refine : int
        Largest number of grid refinements.

    Returns
    -------
    NyquistVerdict
    """
    import control
    from .line import line_data, line_modes, source_admittance
    if circuit.line_model != "dissipative":
        raise ParameterError("circuit: the Nyquist route needs line_model='dissipative' (a lossless line has "
                             "its poles on the imaginary axis)")
    if circuit.shape != ():
        raise ParameterError("nyquist_verdict: takes one circuit")
    p = resolve_params(params)
    m = state_matrices(p, flow=flow, model=model, op=op)
    lam, res = _valve_modal(m)
    g = line_data(p, circuit=circuit, flow=m.op.flow)
    w_c = _envelope_cutoff(p, m, circuit, lam, res, g)
    spacing = np.pi * float(g.c / g.L)                         # line mode spacing [rad/s]
    step = min(spacing / 8.0, w_c / 400.0)
    n0 = int(np.clip(np.ceil(w_c / step), 400, 400000))
    w = np.concatenate([[0.0], np.geomspace(min(1.0, w_c / 1e4), w_c, 200), np.linspace(0.0, w_c, n0)[1:]])
    w = np.unique(w)

    def loop(wv):
        s = 1j * wv
        Zv = np.sum(res / (s[:, None] - lam), axis=-1)
        return Zv * source_admittance(s, data=g, circuit=None)

    Lw = loop(w)
    for _ in range(max_refine):
        F = 1.0 + Lw
        d = np.angle(F[1:] / F[:-1])
        bad = np.nonzero(np.abs(d) > PHASE_STEP)[0]
        if len(bad) == 0:
            break
        mid = 0.5 * (w[bad] + w[bad + 1])
        Lm = loop(mid)
        w = np.concatenate([w, mid])
        Lw = np.concatenate([Lw, Lm])
        order = np.argsort(w, kind="stable")
        w, Lw = w[order], Lw[order]
    # close the contour: beyond w_c, |L| < 1 and the phase of 1 + L returns to 0 without winding
    w_all = np.concatenate([w, [w[-1] * 1e3]])
    L_all = np.concatenate([Lw, [0.0]])
    frd = control.FrequencyResponseData(L_all, w_all, name="minor-loop")
    with np.errstate(all="ignore"):                            # control's default-range helper takes log10(0)
        N = int(control.nyquist_response(frd, warn_encirclements=False).count)
    valve_rhp = int(np.sum(lam.real > 0))
    roots = line_modes(p, circuit=circuit, flow=m.op.flow, n=max(1, int(np.ceil(w_c / spacing + 0.5))))
    line_rhp = int(np.sum(roots.real > 0))
    P = valve_rhp + 2 * line_rhp                                # line roots are listed in the upper half plane
    Z = N + P
    return NyquistVerdict(stable=(Z == 0), encirclements=N, open_loop_rhp=P, valve_rhp=valve_rhp,
                          line_rhp=2 * line_rhp, closed_loop_rhp=Z, omega=w, loop=Lw, omega_c=float(w_c))


@dataclass(frozen=True)
class CircuitStability:
    """Both verdicts on the valve in its circuit, the critical mode and the minor-loop margins.

    Attributes
    ----------
    stable_eigen : bool
        Every pole of the coupled state space in the open left half plane.
    stable_nyquist : bool or None
        The Nyquist route's verdict (None for a lossless line).
    poles : ndarray
        Coupled poles [rad/s].
    least_damping : float
        Smallest damping ratio ``-Re(p)/|p|`` [-].
    critical_pole : complex
        The least damped pole [rad/s] (upper half plane).
    critical_frequency : float
        ``|Im|`` of it [rad/s].
    critical_kind : str
        ``"line mode"`` or ``"valve mode"``: where most of its participation lies.
    dominant_states : list of (str, float)
        The states with the largest participation factors (shares summing to 1 over all states).
    line_share : float
        Participation share of the line's states in the critical mode [-].
    gain_margin, phase_margin : float
        Of the minor loop ``L`` (``control.stability_margins``) [-], [deg]; inf where not crossed.
    omega_gain_crossover, omega_phase_crossover : float
        [rad/s].
    nyquist : NyquistVerdict or None
    line_order : int
        Order (modes) of the modal line model; ``line_error`` its error [-].
    model : str
    circuit : Circuit
    """

    stable_eigen: bool
    stable_nyquist: Any
    poles: np.ndarray = field(repr=False)
    least_damping: float = 0.0
    critical_pole: complex = 0j
    critical_frequency: float = 0.0
    critical_kind: str = ""
    dominant_states: list = field(default_factory=list)
    line_share: float = 0.0
    gain_margin: float = float("inf")
    phase_margin: float = float("inf")
    omega_gain_crossover: float = float("nan")
    omega_phase_crossover: float = float("nan")
    nyquist: Any = field(default=None, repr=False)
    line_order: int = 0
    line_error: float = 0.0
    model: str = "original"
    circuit: Any = field(default=None, repr=False)

    @property
    def agree(self) -> bool | None:
        """Whether both routes give the same verdict (None without a Nyquist verdict)."""
        return None if self.stable_nyquist is None else bool(self.stable_nyquist) == bool(self.stable_eigen)

    def __iter__(self):
        return iter((self.stable_eigen, self.stable_nyquist))

    def summary(self) -> str:
        """One line: verdicts, critical mode, margins."""
        v = {True: "stable", False: "unstable", None: "n/a"}
        return (f"{self.model} valve in circuit: eigenvalues {v[bool(self.stable_eigen)]}, Nyquist "
                f"{v[self.stable_nyquist if self.stable_nyquist is None else bool(self.stable_nyquist)]}; "
                f"critical mode {self.critical_frequency:.4g} rad/s, damping {self.least_damping:.4g} "
                f"({self.critical_kind}); minor loop GM {self.gain_margin:.3g}, PM {self.phase_margin:.3g} deg")

    @json_ready
    def to_dict(self) -> dict:
        """JSON-ready summary (SI)."""
        return {"model": self.model, "stable_eigen": bool(self.stable_eigen),
                "stable_nyquist": None if self.stable_nyquist is None else bool(self.stable_nyquist),
                "least_damping": float(self.least_damping), "critical_frequency": float(self.critical_frequency),
                "critical_kind": self.critical_kind, "line_share": float(self.line_share),
                "dominant_states": [[n, float(v)] for n, v in self.dominant_states],
                "gain_margin": float(self.gain_margin), "phase_margin": float(self.phase_margin),
                "encirclements": None if self.nyquist is None else self.nyquist.encirclements,
                "open_loop_rhp": None if self.nyquist is None else self.nyquist.open_loop_rhp,
                "line_order": int(self.line_order), "line_error": float(self.line_error),
                "circuit": None if self.circuit is None else self.circuit.to_dict()}

    def plot(self, ax=None, **kwargs):
        """Nyquist plot of the minor-loop gain (:func:`reliefvalve_lti.plotting.circuit.plot_minor_loop`)."""
        from .plotting.circuit import plot_minor_loop
        return plot_minor_loop(self, ax=ax, **kwargs)


def circuit_stability(params=None, *, circuit: Circuit, flow=None, model: str = "original", op=None,
                      **line_options) -> CircuitStability:
    """Stability of the valve in its circuit by eigenvalues and by the Nyquist criterion.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (``V_A`` is the valve's own inlet chamber).
    circuit : Circuit
        One circuit.
    flow : float, optional
        Flow [m^3/s]; default the valve's operating flow.
    model : {"original", "contrast"}
    op : OperatingPoint, optional
    **line_options
        ``order``, ``band``, ``tol`` of :func:`reliefvalve_lti.line.modal_line`.

    Returns
    -------
    CircuitStability

    Examples
    --------
    >>> from reliefvalve_lti.circuit import Circuit
    >>> r = circuit_stability(circuit=Circuit(line_length=2.0))
    >>> r.stable_eigen, r.stable_nyquist, r.agree
    (True, True, True)
    """
    import control
    from .line import modal_line
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    sys = state_space(p, flow=q, model=model, op=op, circuit=circuit, **line_options)
    ml = modal_line(p, circuit=circuit, flow=q if op is None else op.flow, **line_options)
    lam, V = np.linalg.eig(sys.A)
    W = np.linalg.inv(V)
    zeta = damping_ratio(lam)
    upper = lam.imag >= 0
    idx = np.nonzero(upper)[0][np.argmin(zeta[upper])]
    part = np.abs(V[:, idx] * W[idx, :])
    part = part / part.sum()
    names = sys.state_labels
    line_share = float(sum(v for n, v in zip(names, part) if n.startswith("line_")))
    top = np.argsort(part)[::-1][:4]
    dominant = [(names[i], float(part[i])) for i in top]
    verdict = None
    gm = pm = float("inf")
    wg = wp = float("nan")
    if circuit.line_model == "dissipative":
        verdict = nyquist_verdict(p, circuit=circuit, flow=q, model=model, op=op)
        gm_, pm_, _, wpc, wgc, _ = control.stability_margins(verdict.frd(), returnall=False)
        gm, pm, wg, wp = float(gm_), float(pm_), float(wgc), float(wpc)
    return CircuitStability(
        stable_eigen=bool(np.all(lam.real < 0)), stable_nyquist=None if verdict is None else verdict.stable,
        poles=lam, least_damping=float(zeta[idx]), critical_pole=complex(lam[idx]),
        critical_frequency=float(abs(lam[idx].imag)), critical_kind="line mode" if line_share > 0.5 else "valve mode",
        dominant_states=dominant, line_share=line_share, gain_margin=gm, phase_margin=pm,
        omega_gain_crossover=wg, omega_phase_crossover=wp, nyquist=verdict, line_order=int(ml.order),
        line_error=float(ml.error), model=model, circuit=circuit)
