"""Stability margins, frequency-response metrics and the paper's three qualities.

Two views of stability are computed side by side:

* the **loop-by-loop view** of the paper (Sec. 4): each loop of
  :mod:`reliefvalve_lti.loops` closed on its own by unity negative feedback, with
  every gain and phase crossover (:func:`all_margins`);
* the **coupled view**: the full linear model of Eqs. (19)-(27)
  (:mod:`reliefvalve_lti.linear_model`), input ``Q = Q_p - Q_L``, output ``p_s``.

:class:`StabilityAnalysis` says plainly where the two disagree.

The three qualities (Sec. 4.2.1, 4.3.2-4.3.3)
----------------------------------------------
The paper judges "stability, rapidity and immunity" from Bode plots without
defining them as numbers.  The toolkit defines them as follows, for a closed-loop
response ``H`` (a loop closed on itself, ``H = L/(1 + L)``; or the coupled valve,
``H = p_s/Q``):

stability [-]
    The smallest damping ratio ``zeta_min = min(-Re p / |p|)`` over the closed-loop
    poles ``p`` (:func:`reliefvalve_lti.lti.damping_ratio`: 0 for a pole at the origin).  Negative means unstable.  The gain and phase margins of the open
    loop are reported beside it.
rapidity [rad/s]
    The closed-loop bandwidth: the lowest frequency at which ``|H(j w)|`` falls to
    ``|H(0)|/sqrt(2)`` (half power, -3.01 dB; python-control's ``bandwidth`` uses
    exactly -3 dB, 0.04 % lower in gain).  This is the toolkit's one bandwidth
    definition (:data:`HALF_POWER`).
immunity [dB]
    The rejection of high-frequency disturbances and noise:
    ``I = -20 log10( max_{w in band} |H(j w)| / |H(0)| )`` over the noise band
    :data:`NOISE_BAND` = 1e4 to 1e5 rad/s (1.6 to 16 kHz; above the valve's
    regulating band, below the fast chamber poles).  Larger is better: a lead
    element that lifts the high-frequency gain (the paper's "high-frequency first
    order differential element", the zero at ``omega_7``) lowers it.

Batch functions for design studies
----------------------------------
:func:`coupled_response`, :func:`bandwidth`, :func:`immunity`,
:func:`resonant_peak`, :func:`min_damping` and :func:`qualities` accept a
:class:`~reliefvalve_lti.parameters.ParameterBatch` and arrays of flows and are
vectorised (modal decomposition of the batched state matrices,
:func:`reliefvalve_lti.lti.modal_form`); they are the building blocks of the
design-exploration maps.
"""
from __future__ import annotations

from dataclasses import dataclass, asdict

import numpy as np
from scipy import optimize

from . import lti
from .errors import ReliefValveError
from .linear_model import MODELS, check_model, state_matrices, state_space, OUTPUT_NAMES
from .loops import LOOP_EQUATIONS, loop_transfer_functions
from .parameters import resolve_params
from .steady_state import operating_point, OperatingPoint, resolve_flow
from .export import json_ready

__all__ = ["NOISE_BAND", "HALF_POWER", "LoopMargins", "all_margins", "PoleMode", "pole_modes", "ClosedLoopMetrics",
           "closed_loop_metrics", "Qualities", "LoopAnalysis", "CoupledAnalysis", "StabilityAnalysis",
           "loop_analysis", "coupled_analysis", "stability_analysis", "coupled_response", "bandwidth",
           "immunity", "resonant_peak", "min_damping", "qualities", "transmission_zeros"]

NOISE_BAND = (1.0e4, 1.0e5)
"""Noise band of the immunity measure of ``p_s/Q`` and of the closed loops [rad/s]."""

HALF_POWER = 1.0 / np.sqrt(2.0)
"""The bandwidth threshold ``|H|/|H(0)| = 1/sqrt(2)`` (half power, -3.01 dB) [-]."""


# -- margins: every crossing ----------------------------------------------------------------

@dataclass(frozen=True)
class LoopMargins:
    """Every gain and phase crossover of an open loop ``L(j w)`` (negative feedback).

    Attributes
    ----------
    gain_margins : ndarray
        ``1/|L|`` at each phase crossover (ratio, not dB) [-].
    phase_crossovers : ndarray
        Frequencies where ``arg L = -180 deg (mod 360)`` and ``L`` is on the
        negative real axis [rad/s], increasing.
    phase_margins : ndarray
        ``arg L + 180 deg``, wrapped into [-180, 180), at each gain crossover [deg].
    gain_crossovers : ndarray
        Frequencies where ``|L| = 1`` [rad/s], increasing.
    stability_margins : ndarray
        Local minima of ``|1 + L(j w)|`` (distance to the critical point) [-].
    stability_margin_frequencies : ndarray
        Where they occur [rad/s].

    Notes
    -----
    The summary properties follow python-control's ``stability_margins``: ``gm`` is
    the gain margin closest to 1 on a log scale, ``pm`` the phase margin smallest in
    magnitude, ``sm`` the smallest stability margin; ``inf`` / ``nan`` when there is
    no crossing.
    """

    gain_margins: np.ndarray
    phase_crossovers: np.ndarray
    phase_margins: np.ndarray
    gain_crossovers: np.ndarray
    stability_margins: np.ndarray
    stability_margin_frequencies: np.ndarray

    @property
    def gain_margins_db(self) -> np.ndarray:
        """Gain margins in dB, ``20 log10(gm)``."""
        with np.errstate(divide="ignore"):
            return 20 * np.log10(self.gain_margins)

    def _pick_gm(self):
        g = self.gain_margins
        if g.size == 0 or np.all(np.isinf(g)):
            return np.inf, np.nan
        i = int(np.argmin(np.abs(np.log(g))))
        return float(g[i]), float(self.phase_crossovers[i])

    @property
    def gm(self) -> float:
        """Decisive gain margin (closest to 1 on a log scale) [-]."""
        return self._pick_gm()[0]

    @property
    def w_gm(self) -> float:
        """Frequency of :attr:`gm` [rad/s]."""
        return self._pick_gm()[1]

    @property
    def pm(self) -> float:
        """Decisive phase margin (smallest in magnitude) [deg]."""
        if self.phase_margins.size == 0:
            return np.inf
        return float(self.phase_margins[int(np.argmin(np.abs(self.phase_margins)))])

    @property
    def w_pm(self) -> float:
        """Frequency of :attr:`pm` [rad/s]."""
        if self.phase_margins.size == 0:
            return np.nan
        return float(self.gain_crossovers[int(np.argmin(np.abs(self.phase_margins)))])

    @property
    def sm(self) -> float:
        """Smallest stability margin ``min |1 + L|`` [-]."""
        return float(np.min(self.stability_margins)) if self.stability_margins.size else np.inf

    def as_tuple(self):
        """``(gm, pm, sm, wpc, wgc, wms)`` arrays, the order of python-control's
        ``stability_margins(sys, returnall=True)``."""
        return (self.gain_margins, self.phase_margins, self.stability_margins, self.phase_crossovers,
                self.gain_crossovers, self.stability_margin_frequencies)

    @json_ready
    def to_dict(self) -> dict:
        return {"gain_margins": self.gain_margins.tolist(), "gain_margins_db": self.gain_margins_db.tolist(),
                "phase_crossovers": self.phase_crossovers.tolist(),
                "phase_margins_deg": self.phase_margins.tolist(), "gain_crossovers": self.gain_crossovers.tolist(),
                "stability_margins": self.stability_margins.tolist(),
                "stability_margin_frequencies": self.stability_margin_frequencies.tolist(),
                "gm": self.gm, "gm_db": float(20 * np.log10(self.gm)) if np.isfinite(self.gm) else None,
                "w_gm": self.w_gm, "pm_deg": self.pm, "w_pm": self.w_pm, "sm": self.sm}


def _default_range(sys):
    pz = np.concatenate([np.atleast_1d(sys.poles()), np.atleast_1d(sys.zeros())])
    mags = np.abs(pz)
    mags = mags[mags > 1e-12]
    if mags.size == 0:
        return 1e-3, 1e3
    return float(mags.min()) / 1e3, float(mags.max()) * 1e3


def all_margins(sys) -> LoopMargins:
    """Every gain crossover, phase crossover and local stability margin of an open loop.

    A thin wrapper over ``control.stability_margins(sys, returnall=True)`` (python-control
    finds the crossings as the real roots of polynomials in ``w``), with each kind of
    crossing sorted by frequency and kept in a :class:`~reliefvalve_lti.margins.LoopMargins`.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        SISO open loop, negative-feedback convention (``L`` dimensionless, ``s`` in rad/s).

    Returns
    -------
    LoopMargins

    Examples
    --------
    >>> import control
    >>> m = all_margins(control.tf([1], [1, 2, 3, 4]))
    >>> round(float(m.gain_margins[0]), 4), round(float(m.phase_crossovers[0]), 4)
    (2.0, 1.7321)
    """
    import control
    # python-control returns every crossing the former grid + Brent search found (same values to
    # 1e-7 on the valve loops and on python-control's own margin fixtures, see tests/test_margins.py),
    # including the second phase crossover of the pilot loop with R2; only the sorting is added here.
    gm, pm, sm, wpc, wgc, wms = (np.atleast_1d(np.asarray(v, dtype=float))
                                 for v in control.stability_margins(sys, returnall=True))
    i, j, k = np.argsort(wpc, kind="stable"), np.argsort(wgc, kind="stable"), np.argsort(wms, kind="stable")
    return LoopMargins(gm[i], wpc[i], pm[j], wgc[j], sm[k], wms[k])


# -- zeros ------------------------------------------------------------------------------------------

def transmission_zeros(sys, max_abs: float = 1e12) -> np.ndarray:
    """Transmission zeros of a SISO state-space system, computed on a balanced realisation.

    The states of the valve models span Pa, m and m/s, so the Rosenbrock pencil is
    badly scaled: ``control.StateSpace.zeros()`` on the raw model returns spurious
    right-half-plane zeros at Table 3 (e.g. about ``2.0e3 +/- 1.5e4j`` rad/s for the
    original valve), which the frequency response contradicts.  Here ``A`` is first
    balanced by a diagonal similarity (``scipy.linalg.matrix_balance``), ``B`` and
    ``C`` are scaled to the size of ``A``, and the zeros are the finite generalised
    eigenvalues of ``([[A, B], [C, D]], [[I, 0], [0, 0]])``.

    Parameters
    ----------
    sys : control.StateSpace
        SISO system.
    max_abs : float
        Generalised eigenvalues larger than this [rad/s] are treated as infinite.

    Returns
    -------
    ndarray
        Complex zeros [rad/s], sorted by magnitude.
    """
    import scipy.linalg as sl
    A, B, C, D = (np.asarray(x, dtype=float) for x in (sys.A, sys.B, sys.C, sys.D))
    n = A.shape[0]
    if n == 0:
        return np.array([], dtype=complex)
    _, (scale, _perm) = sl.matrix_balance(A, permute=False, separate=True)
    A2 = A * scale[None, :] / scale[:, None]
    B2 = B / scale[:, None]
    C2 = C * scale[None, :]
    a = np.max(np.abs(A2)) or 1.0
    bs = a / (np.max(np.abs(B2)) or 1.0)
    cs = a / (np.max(np.abs(C2)) or 1.0)
    M = np.block([[A2, B2 * bs], [C2 * cs, D * bs * cs]])
    N = np.zeros_like(M)
    N[:n, :n] = np.eye(n)
    with np.errstate(all="ignore"):
        ev = sl.eigvals(M, N)
    ev = ev[np.isfinite(ev) & (np.abs(ev) < max_abs)]
    return ev[np.argsort(np.abs(ev) + 1e-9 * ev.imag)]


# -- poles as modes ------------------------------------------------------------------------------

@dataclass(frozen=True)
class PoleMode:
    """A real pole or a complex pole pair.

    Attributes
    ----------
    pole : complex
        The pole (the one with non-negative imaginary part of a pair) [rad/s].
    omega_n : float
        Natural frequency ``|p|`` [rad/s].
    zeta : float
        Damping ratio ``-Re p / |p|`` [-] (1 for a stable real pole, -1 unstable, 0 at the
        origin; :func:`reliefvalve_lti.lti.damping_ratio`).
    omega_d : float
        Damped frequency ``Im p`` [rad/s] (0 for a real pole).
    kind : str
        ``"pair"`` or ``"real"``.
    """

    pole: complex
    omega_n: float
    zeta: float
    omega_d: float
    kind: str

    @json_ready
    def to_dict(self) -> dict:
        return {"pole": [self.pole.real, self.pole.imag], "omega_n": self.omega_n, "zeta": self.zeta,
                "omega_d": self.omega_d, "frequency_hz": self.omega_n / (2 * np.pi), "kind": self.kind}


def pole_modes(poles, *, imag_tol: float = 1e-9) -> list:
    """Group poles into real poles and complex pairs, each with frequency and damping.

    Parameters
    ----------
    poles : array_like of complex
        Poles [rad/s].
    imag_tol : float
        A pole with ``|Im p| <= imag_tol |p|`` is real [-].

    Returns
    -------
    list of PoleMode
        Sorted by natural frequency.
    """
    out = []
    for p in np.asarray(poles, dtype=complex).ravel():
        wn = abs(p)
        if abs(p.imag) <= imag_tol * max(wn, 1e-300):
            pr = complex(p.real, 0.0)
            out.append(PoleMode(pr, wn, float(lti.damping_ratio(pr)), 0.0, "real"))
        elif p.imag > 0:
            out.append(PoleMode(complex(p), wn, float(lti.damping_ratio(p)), float(p.imag), "pair"))
    return sorted(out, key=lambda m: m.omega_n)


def _min_zeta(poles):
    return float(np.min(lti.damping_ratio(poles)))


# -- frequency-response metrics ---------------------------------------------------------------------

@dataclass(frozen=True)
class ClosedLoopMetrics:
    """Frequency-response metrics of a closed-loop response ``H`` (not the step metrics
    of :mod:`reliefvalve_lti.simulation`).

    Attributes
    ----------
    dc_gain : float
        ``|H(0)|`` [unit of H].
    resonant_peak_db : float
        ``max_w 20 log10(|H(j w)|/|H(0)|)`` [dB] (0 when the maximum is at w -> 0).
    resonant_frequency : float
        Where it occurs [rad/s] (0 when the maximum is at w -> 0).
    bandwidth : float
        Lowest frequency with ``|H| = |H(0)|/sqrt(2)`` (half power) [rad/s] (inf if none).
    immunity_db : float
        ``-20 log10(max_{band} |H|/|H(0)|)`` [dB], see the module docstring.
    immunity_band : tuple
        The noise band [rad/s].
    """

    dc_gain: float
    resonant_peak_db: float
    resonant_frequency: float
    bandwidth: float
    immunity_db: float
    immunity_band: tuple

    @json_ready
    def to_dict(self) -> dict:
        d = asdict(self)
        d["immunity_band"] = list(self.immunity_band)
        return d


def closed_loop_metrics(sys, *, band=NOISE_BAND, omega_range=None, points_per_decade: int = 200) -> ClosedLoopMetrics:
    """Resonant peak, bandwidth and immunity of a SISO closed-loop response.

    Parameters
    ----------
    sys : control.TransferFunction or control.StateSpace
        The closed-loop response ``H``.
    band : (float, float)
        Noise band of the immunity [rad/s].
    omega_range : (float, float), optional
        Search range [rad/s]; default three decades beyond the smallest and largest
        pole/zero magnitudes (widened to hold ``band``).
    points_per_decade : int
        Density of the search grid.

    Returns
    -------
    ClosedLoopMetrics

    Examples
    --------
    >>> import control
    >>> m = closed_loop_metrics(control.tf([100.0], [1.0, 100.0]))
    >>> round(m.bandwidth, 6), m.resonant_peak_db
    (100.0, 0.0)
    """
    lo, hi = _default_range(sys) if omega_range is None else map(float, omega_range)
    lo, hi = min(lo, band[0]), max(hi, band[1])
    n = max(int(np.ceil(np.log10(hi / lo) * points_per_decade)), 50)
    lw = np.linspace(np.log(lo), np.log(hi), n)
    mag = np.abs(lti.frequency_response(sys, np.exp(lw)))
    h0 = float(abs(lti.frequency_response(sys, 0.0)[0]))
    ev = lambda x: float(abs(lti.frequency_response(sys, np.exp(x))[0]))  # noqa: E731
    i = int(np.argmax(mag))
    if i == 0 or mag[i] <= h0:
        peak, wr = 0.0, 0.0
    else:
        r = optimize.minimize_scalar(lambda x: -ev(x), bounds=(lw[max(i - 1, 0)], lw[min(i + 1, n - 1)]),
                                     method="bounded", options={"xatol": 1e-12})
        peak, wr = float(20 * np.log10(-r.fun / h0)), float(np.exp(r.x))
    below = np.nonzero(mag < h0 * HALF_POWER)[0]
    if below.size == 0:
        bw = np.inf
    elif below[0] == 0:
        bw = float(np.exp(lw[0]))
    else:
        j = below[0]
        bw = float(np.exp(optimize.brentq(lambda x: ev(x) - h0 * HALF_POWER, lw[j - 1], lw[j], xtol=1e-13)))
    wb = np.logspace(np.log10(band[0]), np.log10(band[1]), 101)
    imm = float(-20 * np.log10(np.max(np.abs(lti.frequency_response(sys, wb))) / h0))
    return ClosedLoopMetrics(h0, peak, wr, bw, imm, tuple(map(float, band)))


@dataclass(frozen=True)
class Qualities:
    """The paper's three qualities as numbers (definitions in the module docstring).

    Attributes
    ----------
    stability : float
        Smallest closed-loop damping ratio [-] (negative: unstable).
    rapidity : float
        Closed-loop bandwidth [rad/s].
    immunity : float
        High-frequency attenuation over :data:`NOISE_BAND` [dB].
    """

    stability: float
    rapidity: float
    immunity: float

    @json_ready
    def to_dict(self) -> dict:
        return {"stability_min_damping": self.stability, "rapidity_bandwidth_rad_s": self.rapidity,
                "immunity_db": self.immunity}


# -- loop-by-loop and coupled analyses ---------------------------------------------------------------

@dataclass(frozen=True)
class LoopAnalysis:
    """One loop of the paper analysed on its own.

    Attributes
    ----------
    name, equation : str
    loop : control.TransferFunction
        The open loop ``L`` (dimensionless).
    margins : LoopMargins
        Every crossing of ``L``.
    open_loop_poles, closed_loop_poles : ndarray
        Poles of ``L`` and of ``L/(1 + L)`` [rad/s].
    closed_loop_stable : bool
    modes : list of PoleMode
        Closed-loop modes.
    metrics : ClosedLoopMetrics
        Of ``L/(1 + L)``.
    qualities : Qualities
    """

    name: str
    equation: str
    loop: object
    margins: LoopMargins
    open_loop_poles: np.ndarray
    closed_loop_poles: np.ndarray
    closed_loop_stable: bool
    modes: list
    metrics: ClosedLoopMetrics
    qualities: Qualities

    @property
    def dc_gain(self) -> float:
        """Open-loop gain ``L(0)`` [-]."""
        return float(np.real(lti.frequency_response(self.loop, 0.0)[0]))

    @json_ready
    def to_dict(self) -> dict:
        num, den = self.loop.num[0][0], self.loop.den[0][0]
        return {"name": self.name, "equation": self.equation, "num": np.asarray(num).tolist(),
                "den": np.asarray(den).tolist(), "dc_gain": self.dc_gain, "margins": self.margins.to_dict(),
                "open_loop_poles": [[z.real, z.imag] for z in self.open_loop_poles],
                "closed_loop_poles": [[z.real, z.imag] for z in self.closed_loop_poles],
                "closed_loop_stable": self.closed_loop_stable,
                "modes": [m.to_dict() for m in self.modes], "metrics": self.metrics.to_dict(),
                "qualities": self.qualities.to_dict()}


def loop_analysis(loop, *, name: str = "", equation: str = "", band=NOISE_BAND) -> LoopAnalysis:
    """Margins, closed-loop poles, modes, metrics and qualities of one open loop.

    Parameters
    ----------
    loop : control.TransferFunction
        SISO open loop, negative-feedback convention.
    name, equation : str
        Labels.
    band : (float, float)
        Immunity noise band [rad/s].
    """
    import control
    num = np.atleast_1d(np.asarray(loop.num[0][0], dtype=float))
    den = np.atleast_1d(np.asarray(loop.den[0][0], dtype=float))
    cl_den = np.polyadd(den, num)
    T = control.tf(num, cl_den)
    cl_poles = np.roots(cl_den)
    modes = pole_modes(cl_poles)
    m = closed_loop_metrics(T, band=band)
    q = Qualities(_min_zeta(cl_poles), m.bandwidth, m.immunity_db)
    return LoopAnalysis(name, equation, loop, all_margins(loop), np.roots(den), cl_poles,
                        bool(np.all(cl_poles.real < 0)), modes, m, q)


@dataclass(frozen=True)
class CoupledAnalysis:
    """The full coupled linear model of one valve variant, ``p_s / Q``.

    Attributes
    ----------
    model : str
        ``"original"`` or ``"contrast"``.
    poles : ndarray
        Poles of the full model [rad/s].
    zeros : ndarray
        Transmission zeros of ``p_s/Q`` [rad/s].
    stable : bool
    modes : list of PoleMode
    metrics : ClosedLoopMetrics
        Of ``p_s/Q`` [Pa/(m^3/s)].
    qualities : Qualities
    """

    model: str
    poles: np.ndarray
    zeros: np.ndarray
    stable: bool
    modes: list
    metrics: ClosedLoopMetrics
    qualities: Qualities

    @property
    def max_real_part(self) -> float:
        """Largest real part of the poles [rad/s]."""
        return float(np.max(self.poles.real))

    @json_ready
    def to_dict(self) -> dict:
        return {"model": self.model, "poles": [[z.real, z.imag] for z in self.poles],
                "zeros": [[z.real, z.imag] for z in self.zeros], "stable": self.stable,
                "max_real_part": self.max_real_part, "modes": [m.to_dict() for m in self.modes],
                "metrics": self.metrics.to_dict(), "qualities": self.qualities.to_dict()}


def coupled_analysis(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
                     band=NOISE_BAND) -> CoupledAnalysis:
    """Poles, zeros, modes, metrics and qualities of the full coupled model ``p_s/Q``.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow (:func:`~reliefvalve_lti.steady_state.resolve_flow`).
    model : {"original", "contrast"}
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).
    band : (float, float)
        Immunity noise band [rad/s].
    """
    check_model(model)
    p, op = _resolve(params, flow, op)
    sys = state_space(p, model=model, op=op)[OUTPUT_NAMES[model].index("p_s"), 0]
    poles = np.linalg.eigvals(sys.A)
    poles = poles[np.argsort(np.abs(poles))]
    zeros = transmission_zeros(sys)
    m = closed_loop_metrics(sys, band=band)
    q = Qualities(_min_zeta(poles), m.bandwidth, m.immunity_db)
    return CoupledAnalysis(model, poles, zeros, bool(np.all(poles.real < 0)), pole_modes(poles), m, q)


@dataclass(frozen=True)
class StabilityAnalysis:
    """Loop-by-loop and coupled views at one operating point, with their verdicts.

    Attributes
    ----------
    loops : dict
        ``{loop name: LoopAnalysis}`` for :data:`reliefvalve_lti.loops.LOOP_NAMES`.
    coupled : dict
        ``{model: CoupledAnalysis}``.
    flow : float
        [m^3/s].
    """

    loops: dict
    coupled: dict
    flow: float

    def loop_view_stable(self, model: str) -> bool:
        """True when both loops of ``model`` are stable when closed on their own."""
        return all(self.loops[f"{stage}-{model}"].closed_loop_stable for stage in ("pilot", "main"))

    def agreement(self) -> dict:
        """``{model: (loop view stable, coupled view stable, agree)}``."""
        out = {}
        for m in MODELS:
            a, b = self.loop_view_stable(m), self.coupled[m].stable
            out[m] = (a, b, a == b)
        return out

    def statements(self) -> list:
        """Plain sentences with computed numbers: what each view says, and where they disagree."""
        lines = []
        for m in MODELS:
            lv, cv, agree = self.agreement()[m]
            parts = []
            for stage in ("pilot", "main"):
                la = self.loops[f"{stage}-{m}"]
                mr = la.margins
                pm = f"phase margin {mr.pm:.1f} deg at {mr.w_pm:.4g} rad/s" if np.isfinite(mr.pm) else "no gain crossover"
                gm = (f"gain margin {20 * np.log10(mr.gm):.1f} dB at {mr.w_gm:.4g} rad/s"
                      if np.isfinite(mr.gm) else "no phase crossover")
                parts.append(f"{stage} loop {'stable' if la.closed_loop_stable else 'UNSTABLE'} "
                             f"({pm}, {gm}; closed-loop max Re p = {np.max(la.closed_loop_poles.real):.4g} rad/s)")
            ca = self.coupled[m]
            coupled = (f"coupled model {'stable' if cv else 'UNSTABLE'} (max Re p = {ca.max_real_part:.4g} rad/s, "
                       f"least damping ratio {ca.qualities.stability:.4f})")
            verdict = "the two views agree" if agree else "the two views DISAGREE"
            lines.append(f"{m} valve: loop-by-loop view: {'; '.join(parts)}; {coupled}: {verdict}.")
        return lines

    @json_ready
    def to_dict(self) -> dict:
        return {"flow": self.flow,
                "loops": {k: v.to_dict() for k, v in self.loops.items()},
                "coupled": {k: v.to_dict() for k, v in self.coupled.items()},
                "agreement": {m: {"loop_view_stable": a, "coupled_view_stable": b, "agree": c}
                              for m, (a, b, c) in self.agreement().items()},
                "statements": self.statements()}


def stability_analysis(params=None, *, flow=None, op: OperatingPoint | None = None,
                       band=NOISE_BAND) -> StabilityAnalysis:
    """Both views of stability at one operating point (``reliefvalve margins``).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).
    band : (float, float)
        Immunity noise band [rad/s].

    Returns
    -------
    StabilityAnalysis
    """
    p, op = _resolve(params, flow, op)
    loops = {name: loop_analysis(L, name=name, equation=LOOP_EQUATIONS[name], band=band)
             for name, L in loop_transfer_functions(p, op=op).items()}
    coupled = {m: coupled_analysis(p, model=m, op=op, band=band) for m in MODELS}
    return StabilityAnalysis(loops, coupled, float(op.flow))


# -- vectorised batch functions --------------------------------------------------------------------

def _resolve(params, flow, op):
    """``(params, op)`` with the defaults of the toolkit (Table 3, the operating flow)."""
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    return p, op


def _modal(params, flow, model, op, output="p_s") -> lti.ModalForm:
    """Modal form of ``output/Q`` of the full coupled model (batched)."""
    check_model(model)
    p, op = _resolve(params, flow, op)
    m = state_matrices(p, model=model, op=op)
    return lti.modal_form(m.A, m.B, m.C[OUTPUT_NAMES[model].index(output)])


def coupled_response(params=None, *, flow=None, model: str = "original", omega=None,
                     op: OperatingPoint | None = None, output: str = "p_s") -> np.ndarray:
    """Frequency response ``output/Q`` of the full coupled model, vectorised over a batch.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like
        Flow [m^3/s].
    model : {"original", "contrast"}
    omega : array_like
        Frequencies [rad/s].
    output : str
        One of the model's outputs (default ``p_s``; [Pa/(m^3/s)]).

    Returns
    -------
    ndarray
        Complex, shape ``batch_shape + (len(omega),)``.

    Notes
    -----
    Evaluated from the modal decomposition ``sum_k r_k/(j w - p_k)`` of the batched
    state matrices (``numpy.linalg.eig`` on stacked matrices), which costs
    ``O(batch x n)`` per frequency.
    """
    omega = np.atleast_1d(np.asarray([1.0] if omega is None else omega, dtype=float))
    return _modal(params, flow, model, op, output).response(omega)


def bandwidth(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
              omega_range=(1e-1, 1e8), points_per_decade: int = 40) -> np.ndarray:
    """Closed-loop bandwidth of ``p_s/Q`` (rapidity) over a batch [rad/s].

    The lowest frequency at which ``|p_s/Q|`` falls to ``1/sqrt(2)`` of its DC value; ``inf``
    where it does not fall within ``omega_range``.  Grid search, then 50 bisection
    steps in ``log w`` (relative accuracy ~1e-12), all vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
    flow : float or array_like
        Flow [m^3/s].
    model : {"original", "contrast"}
    omega_range : (float, float)
        Search range [rad/s].

    Returns
    -------
    ndarray
        Shape of the batch (a float for a single set).
    """
    lo, hi = (float(v) for v in omega_range)
    if not (0 < lo < hi and np.isfinite(hi)):
        raise ReliefValveError(f"omega_range: {omega_range!r} must be two increasing positive frequencies in rad/s")
    md = _modal(params, flow, model, op)
    thr = np.abs(md.dc) * HALF_POWER
    grid = np.logspace(np.log10(omega_range[0]), np.log10(omega_range[1]),
                       int(np.log10(omega_range[1] / omega_range[0]) * points_per_decade) + 1)
    shape = np.shape(thr)
    lo = np.full(shape, np.nan)
    hi = np.full(shape, np.nan)
    prev = np.full(shape, grid[0])
    found = np.zeros(shape, dtype=bool)
    for w in grid:
        below = (np.abs(md.response(w)) < thr) & ~found
        hi = np.where(below, w, hi)
        lo = np.where(below, prev, lo)
        found |= below
        prev = np.full(shape, w)
        if np.all(found):
            break
    a, b = np.log(np.where(found, lo, 1.0)), np.log(np.where(found, hi, 1.0))
    # bisection in log w: |H| >= thr at a (the grid point before the first one below)
    a, b = lti.bisect(lambda u: np.abs(md.response(np.exp(u)[..., None])[..., 0]) < thr, a, b, n=50, at_lo=False)
    out = np.where(found, np.exp(0.5 * (a + b)), np.inf)
    return out if np.ndim(out) else float(out)


def immunity(params=None, *, flow=None, model: str = "original", band=NOISE_BAND,
             op: OperatingPoint | None = None, n: int = 101) -> np.ndarray:
    """Immunity of the coupled valve over a batch [dB].

    ``I = -20 log10(max_{w in band} |p_s/Q (j w)| / |p_s/Q (0)|)`` on ``n``
    log-spaced frequencies of ``band`` (default :data:`NOISE_BAND`); larger means
    better rejection of high-frequency flow disturbances.

    Returns
    -------
    ndarray
        Shape of the batch (a float for a single set).
    """
    if not (0 < float(band[0]) < float(band[1]) and np.isfinite(float(band[1]))):
        raise ReliefValveError(f"band: {band!r} must be two increasing positive frequencies in rad/s")
    md = _modal(params, flow, model, op)
    wb = np.logspace(np.log10(band[0]), np.log10(band[1]), n)
    peak = np.zeros(np.shape(md.dc))
    for w in wb:
        peak = np.maximum(peak, np.abs(md.response(w)))
    out = -20 * np.log10(peak / np.abs(md.dc))
    return out if np.ndim(out) else float(out)


def resonant_peak(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
                  omega_range=(1e-1, 1e7), points_per_decade: int = 100):
    """Resonant peak of ``p_s/Q`` over a batch: ``(peak [dB] re DC, frequency [rad/s])``.

    Grid maximum of ``|p_s/Q|/|p_s/Q(0)|`` (0 dB and 0 rad/s when it is at DC).
    """
    md = _modal(params, flow, model, op)
    grid = np.logspace(np.log10(omega_range[0]), np.log10(omega_range[1]),
                       int(np.log10(omega_range[1] / omega_range[0]) * points_per_decade) + 1)
    dc = np.abs(md.dc)
    best = np.ones(np.shape(dc))
    wbest = np.zeros(np.shape(dc))
    for w in grid:
        r = np.abs(md.response(w)) / dc
        better = r > best
        best = np.where(better, r, best)
        wbest = np.where(better, w, wbest)
    peak = 20 * np.log10(best)
    return (peak, wbest) if np.ndim(peak) else (float(peak), float(wbest))


def min_damping(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None):
    """Smallest damping ratio of the full coupled poles (stability) over a batch [-].

    :func:`reliefvalve_lti.lti.damping_ratio` (a pole at the origin counts as 0).

    Examples
    --------
    >>> bool(min_damping(model="contrast") < min_damping())
    True
    """
    check_model(model)
    p, op = _resolve(params, flow, op)
    ev = np.linalg.eigvals(state_matrices(p, model=model, op=op).A)
    z = np.min(lti.damping_ratio(ev), axis=-1)
    return z if np.ndim(z) else float(z)


def qualities(params=None, *, flow=None, model: str = "original", op: OperatingPoint | None = None,
              band=NOISE_BAND) -> dict:
    """The three qualities of the coupled valve over a batch.

    Returns
    -------
    dict
        ``{"stability": min damping ratio [-], "rapidity": bandwidth [rad/s],
        "immunity": [dB]}``, arrays of the batch shape.
    """
    p, op = _resolve(params, flow, op)
    return {"stability": min_damping(p, model=model, op=op), "rapidity": bandwidth(p, model=model, op=op),
            "immunity": immunity(p, model=model, band=band, op=op)}
