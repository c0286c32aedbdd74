"""Interactive explorer: sliders for the orifice, the flow and chamber A, with the pole map, the
Bode plots and the nonlinear step response following them.

The module holds the explorer's logic as plain functions and classes that run without a browser
(and are tested that way); the widgets and figures are drawn by
:mod:`reliefvalve_lti.plotting.explorer` (Panel and Bokeh, the ``explore`` extra), which receives
the functions of this module and imports no analysis module.

Views
-----
:func:`linear_views` (one operating point, the full coupled linear model of Eqs. (19)-(27))
    the poles grouped into modes (:func:`reliefvalve_lti.margins.pole_modes`), each named after the
    part of the valve that dominates it (:func:`reliefvalve_lti.modes.modes`, participation
    factors) where that module is in the package; the Bode data of
    the main and pilot loops (Eqs. (32)/(34) and (28)/(31)) and of the coupled ``p_s/Q``
    (normalised by its DC gain); and a one-line :class:`Verdict`: stable or not, the least
    damping ratio ``zeta = -Re p/|p|`` and the mode it belongs to, and Condition I or II of the
    main stage (Eqs. (35)-(49), from the exact roots as
    :func:`reliefvalve_lti.normalisation.classify`).
:func:`step_view`
    the nonlinear response of ``p_s`` to the flow step ``0 -> Q`` (Sec. 5.4) with its metrics.

Sliders
-------
:data:`SLIDERS` describes each slider (name, label, display unit, range, and how its value
enters the analysis); :func:`apply_values` turns slider values into ``(params, flow, model)``.
The inlet line's length and bore are sliders of kind ``"circuit"``: they make a
:class:`~reliefvalve_lti.circuit.Circuit` (pump -> line -> chamber A), and a length of 0 means no
line, the isolated valve of the paper (the default, with every number as without the sliders).
With a line the linear views are those of the valve coupled with the modal line model
(:func:`reliefvalve_lti.linear_model.state_space` with ``circuit=``; ``V_A`` is then the valve's
own inlet chamber): the poles, with the modes whose participation lies mostly in the line's
states named line modes (as :func:`reliefvalve_lti.circuit_stability.circuit_stability` decides
its critical mode), the Bode plot of ``p_s/Q`` from the pump flow through the line, and the
verdict; the main and pilot loops stay the valve's.  The step view is the nonlinear step of the
valve behind the same line (the line's modal states in the simulator, ``simulate_step(...,
circuit=)``, a pump-flow step) and says so in its note.  The app draws whatever
:data:`SLIDERS` holds.

Throttling
----------
:class:`LatestOnly` runs one computation at a time per view; values arriving while it runs
replace each other, and only the latest is computed next, so dragging a slider never queues
stale work.  The linear views and the step view have one runner each, so the fast views do not
wait for the slower one.
"""
from __future__ import annotations

import concurrent.futures
import functools
import os
import tempfile
import threading
from dataclasses import dataclass, field
from typing import Callable

import numpy as np

from .circuit import Circuit
from .errors import ReliefValveError
from .export import write_csv
from .linear_model import MODELS, OUTPUT_NAMES, check_model, poles as _poles, state_space
from .loops import BodeData, bode_data, loop_transfer_functions
from .margins import pole_modes
from .normalisation import DEFAULT_TOLERANCE, condition_errors, normalisation_roots
from .parameters import ValveParameters, resolve_params
from .simulation import simulate_step
from .steady_state import operating_point, resolve_flow
from .units import from_lpm, from_mm, to_lpm, to_mm, to_mpa, to_si

try:   # the valve's parts, to name the valve modes of the circuit model as the modes module names them
    from .modes import PARTS as _PARTS, SECOND_PART_SHARE as _SECOND_SHARE
except ImportError:
    _PARTS, _SECOND_SHARE = None, 0.25

try:   # modes named by the parts of the valve that move in them (participation factors)
    from .modes import modes as _named_modes
except ImportError:   # a package without that module: modes are described by kind and frequency
    _named_modes = None

__all__ = ["SliderSpec", "SLIDERS", "apply_values", "initial_values", "Mode", "Verdict", "LinearViews",
           "StepView", "linear_views", "step_view", "verdict", "Explorer", "LatestOnly", "explorer_app",
           "serve", "missing_dependencies", "load_params", "EXPLORE_EXTRA", "DEFAULT_OMEGA",
           "step_note", "NO_LINE_DIAMETER"]

DEFAULT_OMEGA = np.logspace(0.0, 6.0, 400)
"""Frequencies of the Bode views [rad/s] (1 to 1e6 rad/s, every corner of the loops at Table 3
except the fast chamber-C pole)."""

EXPLORE_EXTRA = ("panel", "bokeh")
"""Import names of the optional dependencies of the app (``pip install 'reliefvalve_lti[explore]'``)."""

_ML_PER_M3 = None  # set lazily from pint (mL in one m^3), see _ml


def _ml():
    global _ML_PER_M3
    if _ML_PER_M3 is None:
        _ML_PER_M3 = 1.0 / to_si("V_A", "1 mL", "m**3")
    return _ML_PER_M3


# -- sliders ------------------------------------------------------------------------------------

@dataclass(frozen=True)
class SliderSpec:
    """One slider of the explorer.

    Attributes
    ----------
    name : str
        Key of the value (a :class:`~reliefvalve_lti.parameters.ValveParameters` field for
        ``kind="parameter"``, ``"flow"`` for the flow).
    label : str
        Text beside the slider (with the display unit).
    unit : str
        Display unit.
    start, end, step : float
        Range and step in the display unit.
    kind : str
        ``"parameter"`` (a field of the valve), ``"flow"`` (the operating flow) or ``"circuit"``
        (a field of the :class:`~reliefvalve_lti.circuit.Circuit`; ``line_length`` 0 is no line).
    to_display, from_display : callable
        SI -> display unit and back (through :mod:`reliefvalve_lti.units`).
    """

    name: str
    label: str
    unit: str
    start: float
    end: float
    step: float
    kind: str
    to_display: Callable = field(repr=False, compare=False)
    from_display: Callable = field(repr=False, compare=False)


SLIDERS = (
    SliderSpec("d_r2", "d_r2, orifice R2 [mm]", "mm", 0.10, 2.00, 0.01, "parameter", to_mm, from_mm),
    SliderSpec("flow", "flow Q [L/min]", "L/min", 10.0, 120.0, 1.0, "flow", to_lpm, from_lpm),
    SliderSpec("V_A", "V_A, chamber A [mL]", "mL", 100.0, 5000.0, 50.0, "parameter",
               lambda v: v * _ml(), lambda v: to_si("V_A", f"{v!r} mL", "m**3")),
    SliderSpec("line_length", "inlet line length L [m] (0: no line)", "m", 0.0, 10.0, 0.1, "circuit",
               float, float),
    SliderSpec("line_diameter", "inlet line bore d [mm]", "mm", 12.0, 32.0, 0.5, "circuit", to_mm, from_mm),
)
"""The sliders, in display order.  The valve variant (``"model"``) is a choice beside them.  The line
length ends at 10 m (2 L in the 16 mm bore, above the paper's lumped 1.5 L) and the bore starts at
12 mm: the modal line model grows with the length and the friction of a narrow bore (below 12 mm
at 10 m no modal order up to 400 meets its tolerance), and within these ranges an update stays
within the 200 ms the views aim at.  A value outside (typed, or from a file) is computed all the same."""

NO_LINE_DIAMETER = 16e-3
"""Bore shown by the diameter slider when there is no line [m] (the :class:`Circuit` default)."""

def step_note(circuit) -> str:
    """What the step view says before its metrics: ``""`` without a line, else which line the pump
    feeds the valve through (``circuit`` a :class:`~reliefvalve_lti.circuit.Circuit` or None)."""
    if circuit is None:
        return ""
    return (f"the pump-flow step through the {circuit.line_length:.4g} m x {to_mm(circuit.line_diameter):.3g} mm "
            f"inlet line (p_s at the valve)")


def _circuit_si(circuit):
    """``{line_length, line_diameter}`` [m] of a circuit (None: length 0, the default bore)."""
    if circuit is None:
        return {"line_length": 0.0, "line_diameter": NO_LINE_DIAMETER}
    return {"line_length": float(circuit.line_length), "line_diameter": float(circuit.line_diameter)}


def initial_values(params=None, *, flow=None, model: str = "original", circuit=None) -> dict:
    """Slider values (display units) of a valve: ``{name: value, ..., "model": model}``.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s]; default the operating flow (:func:`~reliefvalve_lti.steady_state.resolve_flow`).
    model : {"original", "contrast"}
    circuit : Circuit, optional
        The inlet line; None (default) for the isolated valve (line length 0).

    Examples
    --------
    >>> initial_values()
    {'d_r2': 0.8, 'flow': 90.0, 'V_A': 1500.0, 'line_length': 0.0, 'line_diameter': 16.0, 'model': 'original'}
    """
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    line = _circuit_si(circuit)
    out = {}
    for s in SLIDERS:
        si = q if s.kind == "flow" else line[s.name] if s.kind == "circuit" else getattr(p, s.name)
        out[s.name] = float(np.round(s.to_display(si), 10))
    out["model"] = check_model(model)
    return out


def apply_values(params=None, *, values: dict) -> tuple:
    """Turn slider values into what the analyses take.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve the sliders start from (default Table 3); fields without a slider keep
        their value.
    values : dict
        ``{slider name: value in its display unit, "model": variant}``; missing names keep
        the valve's value (flow: the operating flow; model: ``"original"``; line length: 0,
        no line; line bore: 16 mm).

    Returns
    -------
    (ValveParameters, float, str, Circuit or None)
        Parameters, flow [m^3/s], model, and the inlet line (None for a line length of 0:
        the isolated valve).

    Examples
    --------
    >>> p, q, m, c = apply_values(values={"line_length": 7.46, "line_diameter": 16.0})
    >>> c.describe()
    'line 7.46 m x 16 mm bore (dissipative), source volume 0 L, rigid pipe'
    >>> apply_values(values={"line_length": 0.0})[3] is None
    True

    Raises
    ------
    ParameterError
        A value outside the plausible range of its parameter.
    ReliefValveError
        An unknown slider name or model.
    """
    p = resolve_params(params)
    specs = {s.name: s for s in SLIDERS}
    unknown = [k for k in values if k not in specs and k != "model"]
    if unknown:
        raise ReliefValveError(f"explorer: unknown slider {unknown[0]!r}; known: "
                               f"{', '.join(list(specs) + ['model'])}")
    changes, flow, line = {}, None, _circuit_si(None)
    for name, v in values.items():
        if name == "model":
            continue
        s = specs[name]
        si = s.from_display(float(v))
        if s.kind == "flow":
            flow = si
        elif s.kind == "parameter":
            changes[name] = si
        elif s.kind == "circuit":
            line[name] = si
        else:  # pragma: no cover - a new kind needs its branch here
            raise ReliefValveError(f"explorer: slider kind {s.kind!r} is not handled")
    if changes:
        p = p.replace(**changes)
    if line["line_length"] < 0:
        raise ReliefValveError(f"line_length: {line['line_length']!r} m is negative (0 means no line)")
    circuit = Circuit(**line) if line["line_length"] > 0 else None
    return p, resolve_flow(p, flow), check_model(values.get("model", "original")), circuit


# -- linear views -------------------------------------------------------------------------------

@dataclass(frozen=True)
class Mode:
    """A pole or pole pair of the coupled model, with its damping.

    Attributes
    ----------
    name : str
        Short description: the part of the valve that dominates the mode (where the ``modes``
        module names it), the kind and the natural frequency.
    pole : complex
        The pole (the one with ``Im >= 0`` of a pair) [rad/s].
    omega_n : float
        Natural frequency ``|p|`` [rad/s].
    zeta : float
        Damping ratio ``-Re p/|p|`` [-].
    kind : str
        ``"pair"`` or ``"real"``.
    part : str
        The part(s) of the valve that move in the mode (``"pilot poppet"``, ``"main poppet +
        chamber A"``, ...; participation factors), ``"line"`` for a line mode (with a line),
        or ``""`` where not named.
    line_share : float
        Share of the participation that lies in the line's states [-] (0 without a line).
    """

    name: str
    pole: complex
    omega_n: float
    zeta: float
    kind: str
    part: str = ""
    line_share: float = 0.0

    @property
    def frequency_hz(self) -> float:
        """Natural frequency [Hz]."""
        return self.omega_n / (2 * np.pi)


def _part_names(p, q, model, op, poles):
    """Name of the valve part(s) dominating each pole (participation factors, ``modes.modes``),
    or None where that module is not in the package."""
    if _named_modes is None:
        return None
    named = _named_modes(p, flow=q, model=model, op=op)
    return [named.names[int(np.argmin(np.abs(named.poles - z)))] for z in poles]


def _modes(poles, parts=None, line_shares=None) -> list:
    """Real poles and pairs (:func:`~reliefvalve_lti.margins.pole_modes`) with their names."""
    out = []
    poles = np.asarray(poles)
    for m in pole_modes(poles):
        where = (f"pair at {m.omega_n:.4g} rad/s ({m.omega_n / (2 * np.pi):.4g} Hz)" if m.kind == "pair"
                 else f"real pole at {m.pole.real:.4g} rad/s")
        i = int(np.argmin(np.abs(poles - m.pole)))
        part = parts[i] if parts is not None else ""
        name = f"{part} mode, {where}" if part else where
        share = float(line_shares[i]) if line_shares is not None else 0.0
        out.append(Mode(name, complex(m.pole), float(m.omega_n), float(m.zeta), m.kind, part, share))
    return out


def _single_blas_thread():
    """A context with one BLAS thread: for the ~100-state coupled models a threaded OpenBLAS is many
    times slower on the 2-core machine (see ``linear_model``); without threadpoolctl, BLAS decides."""
    try:
        from threadpoolctl import threadpool_limits
    except ImportError:                                     # optional
        import contextlib
        return contextlib.nullcontext()
    return threadpool_limits(1, user_api="blas")


def _circuit_model(p, q, model, op, circuit, omega):
    """Poles, their names and line shares, and ``p_s/Q`` of the valve coupled with the modal line.

    The state space is :func:`~reliefvalve_lti.linear_model.state_space` with ``circuit=`` (states
    ``valve_<state>`` and ``line_mode<k>_re/_im``, input the pump flow ``q_p``).  One eigen-
    decomposition ``A = V diag(p) V^-1`` gives the poles, the participation factors
    ``|v_ki w_ik|`` (shares per mode summing to 1, as :mod:`reliefvalve_lti.modes`) and the modal
    form of ``p_s/q_p`` (``sum_k r_k / (j omega - p_k)``, as :func:`reliefvalve_lti.lti.modal_form`).
    A mode is named after the group of states with the largest share: the valve's parts
    (:data:`reliefvalve_lti.modes.PARTS`) or ``"line"`` (every line state), with the second group
    where it has at least ``SECOND_PART_SHARE``; a mode with a line share above 0.5 is a line mode,
    as in :func:`reliefvalve_lti.circuit_stability.circuit_stability`.
    """
    sys = state_space(p, flow=q, model=model, op=op, circuit=circuit)
    A, B = np.asarray(sys.A), np.asarray(sys.B)
    c_ps = np.asarray(sys.C)[sys.output_labels.index("p_s")]
    lam, V = np.linalg.eig(A)
    W = np.linalg.inv(V)                                    # rows: left eigenvectors, w_i v_i = 1
    order = np.argsort(np.abs(lam) + 1e-9 * lam.imag)       # as linear_model.poles sorts them
    lam, V, W = lam[order], V[:, order], W[order, :]
    share = np.abs(V * W.T)
    share = share / share.sum(axis=0, keepdims=True)
    labels = list(sys.state_labels)
    is_line = np.array([n.startswith("line_") for n in labels])
    groups = {}
    if _PARTS is not None:
        for part, states in _PARTS.items():
            rows = [labels.index(f"valve_{n}") for n in states if f"valve_{n}" in labels]
            if rows:
                groups[part] = share[rows].sum(axis=0)
    else:
        groups["valve"] = share[~is_line].sum(axis=0)
    groups["line"] = share[is_line].sum(axis=0)
    names_ = list(groups)
    stack = np.stack([groups[k] for k in names_])            # (groups, modes)
    parts = []
    for i in range(len(lam)):
        first, second = np.argsort(-stack[:, i])[:2]
        name = names_[first]
        if stack[second, i] >= _SECOND_SHARE:
            a, b = sorted((first, second))
            name = f"{names_[a]} + {names_[b]}"
        parts.append(name)
    resid = (c_ps @ V) * (W @ B[:, 0])                       # residues of p_s/q_p
    h = np.sum(resid[None, :] / (1j * np.asarray(omega)[:, None] - lam[None, :]), axis=-1)
    dc = float(-c_ps @ np.linalg.solve(A, B[:, 0]))          # p_s/q_p at DC, solved directly
    return lam, parts, groups["line"], h, dc


@dataclass(frozen=True)
class Verdict:
    """The one-line verdict of the linear views.

    Attributes
    ----------
    stable : bool
        Every pole of the coupled model has ``Re p < 0``.
    least_damping : float
        Smallest damping ratio ``-Re p/|p|`` over the poles [-].
    mode : Mode
        The mode that has it.
    condition : str
        ``"I"``, ``"II"``, ``"neither"`` (main stage, original valve), or ``"n/a"`` (the
        contrast valve has no R2).
    ratio : float
        ``omega_c/omega_1`` [-] (NaN for the contrast valve).
    model : str
    flow : float
        [m^3/s].
    circuit : Circuit or None
        The inlet line of the coupled model (None: the isolated valve).  The Condition is the
        valve's main stage either way.
    """

    stable: bool
    least_damping: float
    mode: Mode
    condition: str
    ratio: float
    model: str
    flow: float
    circuit: Circuit | None = None

    @property
    def text(self) -> str:
        """The verdict as one line of text."""
        head = "STABLE" if self.stable else "UNSTABLE"
        cond = ("no Condition (no R2 in the contrast valve)" if self.condition == "n/a"
                else f"Condition {self.condition} (omega_c/omega_1 = {self.ratio:.3g})" if self.condition != "neither"
                else f"neither Condition I nor II (omega_c/omega_1 = {self.ratio:.3g})")
        line = ("" if self.circuit is None else
                f", with a {self.circuit.line_length:.4g} m x {to_mm(self.circuit.line_diameter):.3g} mm inlet line")
        return (f"{head} ({self.model} valve, {to_lpm(self.flow):.4g} L/min{line}): least damping ratio "
                f"{self.least_damping:.4f} at the {self.mode.name}; {cond}")


def _condition(p, op, tol=DEFAULT_TOLERANCE):
    """Condition I / II / neither from the exact roots of Eq. (35), as ``normalisation.classify``
    decides it (Eqs. (42)-(44) within ``tol`` for I, Eqs. (46)-(47) for II) without the
    thresholds scan that ``classify`` adds (150 ms), so that the verdict follows a slider."""
    roots = normalisation_roots(p, op=op)
    R, K = float(roots.ratio), float(roots.K)
    errs = condition_errors(np.array([R]), K)

    def holds(which, keys):
        return all(abs(float(np.nan_to_num(np.asarray(errs[which][k]).ravel()[0], nan=np.inf))) <= tol
                   for k in keys)

    okI = holds("I", ("omega_alpha", "omega_beta", "zeta_beta"))        # Eqs. (42)-(44)
    okII = holds("II", ("omega_alpha", "omega_beta"))                   # Eqs. (46)-(47)
    cond = "I and II" if okI and okII else "I" if okI else "II" if okII else "neither"
    return cond, R


def verdict(params=None, *, flow=None, model: str = "original", poles=None, circuit=None) -> Verdict:
    """The one-line verdict at one operating point.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    poles : array_like, optional
        Poles of the coupled model [rad/s], if already computed (without a circuit).
    circuit : Circuit, optional
        The inlet line (default None: the isolated valve).

    Returns
    -------
    Verdict

    Examples
    --------
    >>> v = verdict()
    >>> v.stable, round(v.least_damping, 4), v.condition
    (True, 0.1076, 'I')
    """
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    check_model(model)
    op = operating_point(p, flow=q)
    if circuit is not None:
        with _single_blas_thread():
            lam, parts, shares, _, _ = _circuit_model(p, q, model, op, circuit, np.array([1.0]))
        return _verdict(p, q, model, op, lam, _modes(lam, parts, shares), circuit)
    if poles is None:
        poles = _poles(p, flow=q, model=model, op=op)
    poles = np.asarray(poles)
    return _verdict(p, q, model, op, poles, _modes(poles, _part_names(p, q, model, op, poles)))


def _verdict(p, q, model, op, poles, modes, circuit=None):
    least = min(modes, key=lambda m: m.zeta)
    if model == "original":
        cond, R = _condition(p, op)
    else:
        cond, R = "n/a", float("nan")
    return Verdict(bool(np.all(poles.real < 0)), float(least.zeta), least, cond, R, model, float(q), circuit)


@dataclass(frozen=True)
class LinearViews:
    """What the linear views show at one operating point.

    Attributes
    ----------
    params : ValveParameters
    flow : float
        [m^3/s].
    model : str
    poles : ndarray
        Poles of the full coupled model [rad/s], sorted by frequency.
    modes : list of Mode
        Sorted by natural frequency.
    bode : BodeData
        On :data:`~reliefvalve_lti.explorer.DEFAULT_OMEGA` [rad/s]: ``"main loop"`` and ``"pilot loop"`` (dimensionless
        loop gains of the model's variant, the valve's own also with a line), ``"p_s/Q (re
        DC)"`` (the coupled response divided by its DC gain, dimensionless; with a line the
        response of ``p_s`` to the pump flow through the line).
    coupled_dc_gain : float
        ``|p_s/Q(0)|`` [Pa/(m^3/s)].
    loop_names : dict
        ``{"main loop": loop name, "pilot loop": loop name}`` (keys of
        :data:`reliefvalve_lti.loops.LOOP_NAMES`).
    verdict : Verdict
    circuit : Circuit or None
        The inlet line (None: the isolated valve).
    """

    params: ValveParameters = field(repr=False)
    flow: float
    model: str
    poles: np.ndarray
    modes: list
    bode: BodeData = field(repr=False)
    coupled_dc_gain: float
    loop_names: dict
    verdict: Verdict
    circuit: Circuit | None = None

    def plot(self, ax=None, **kwargs):
        """Bode plot of the loops and of ``p_s/Q`` (:meth:`reliefvalve_lti.loops.BodeData.plot`); returns what it drew."""
        return self.bode.plot(ax=ax, **kwargs)

    def to_csv(self, path=None) -> str:
        """The poles with their modes as CSV (``re``, ``im`` [rad/s], ``mode``, ``zeta`` [-]); written
        atomically to ``path`` if given.  Returns the text."""
        tab = self.pole_table()
        return write_csv(path, {"re [rad/s]": tab["re"], "im [rad/s]": tab["im"], "mode": tab["mode"],
                                "zeta [-]": tab["zeta"]})

    def pole_table(self) -> dict:
        """Every pole with its mode: ``{"re": [rad/s], "im": [rad/s], "mode": [str], "zeta": [-]}``."""
        out = {"re": [], "im": [], "mode": [], "zeta": []}
        for p in self.poles:
            md = min(self.modes, key=lambda m: abs(m.pole - complex(p.real, abs(p.imag))))
            out["re"].append(float(p.real))
            out["im"].append(float(p.imag))
            out["mode"].append(md.name)
            out["zeta"].append(md.zeta)
        return out


def linear_views(params=None, *, flow=None, model: str = "original", omega=None, circuit=None) -> LinearViews:
    """Poles with modes, Bode data of the loops and of ``p_s/Q``, and the verdict.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    omega : array_like, optional
        Frequencies of the Bode data [rad/s]; default :data:`DEFAULT_OMEGA`.
    circuit : Circuit, optional
        The inlet line; None (default) for the isolated valve.  With a line the poles, modes,
        ``p_s/Q`` and the verdict are those of the valve coupled with the modal line model
        (``V_A`` is then the valve's own inlet chamber); the loops stay the valve's.

    Returns
    -------
    LinearViews

    Raises
    ------
    MainStageClosedError
        When the main stage is closed at ``flow`` (no linear model there).

    Examples
    --------
    >>> v = linear_views()
    >>> [round(m.omega_n) for m in v.modes[:2]]
    [478, 5616]
    >>> from reliefvalve_lti.circuit import Circuit
    >>> c = linear_views(circuit=Circuit(line_length=7.46, line_diameter=16e-3))
    >>> c.verdict.mode.part, round(c.verdict.least_damping, 5)
    ('line', 0.00138)
    """
    import control
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    check_model(model)
    w = DEFAULT_OMEGA if omega is None else np.asarray(omega, dtype=float)
    op = operating_point(p, flow=q)
    tfs = loop_transfer_functions(p, flow=q, op=op)
    names = {"main loop": f"main-{model}", "pilot loop": f"pilot-{model}"}
    systems = {k: tfs[v] for k, v in names.items()}
    title = f"{model} valve, {to_lpm(q):.4g} L/min, d_r2 = {to_mm(p.d_r2):.3g} mm"
    if circuit is None:
        poles = _poles(p, flow=q, model=model, op=op)
        modes = _modes(poles, _part_names(p, q, model, op, poles))
        ps_q = state_space(p, flow=q, model=model, op=op)[OUTPUT_NAMES[model].index("p_s"), 0]
        dc = abs(float(np.real(ps_q.dcgain())))
        systems["p_s/Q (re DC)"] = ps_q * (1.0 / dc)
    else:
        with _single_blas_thread():
            poles, parts, shares, h, dc = _circuit_model(p, q, model, op, circuit, w)
        modes = _modes(poles, parts, shares)
        dc = abs(dc)
        systems["p_s/Q (re DC)"] = control.FrequencyResponseData(h / dc, w, name="p_s/Q with line")
        title += f", line {circuit.line_length:.4g} m x {to_mm(circuit.line_diameter):.3g} mm"
    bode = bode_data(systems, omega=w, units="-", title=title)
    return LinearViews(p, float(q), model, poles, modes, bode, dc, names,
                       _verdict(p, q, model, op, poles, modes, circuit), circuit)


# -- step view ----------------------------------------------------------------------------------

@dataclass(frozen=True)
class StepView:
    """The nonlinear step response ``0 -> Q`` and its metrics.

    Attributes
    ----------
    t : ndarray
        Time [s].
    p_s : ndarray
        Inlet pressure [Pa].
    metrics : dict
        As :attr:`reliefvalve_lti.simulation.SimulationResult.metrics` (``reach_time`` [s],
        ``overshoot`` [-], ``ripple`` [Pa], ``final_p_s`` [Pa], ...).
    t_step : float
        Time of the step [s].
    model : str
    flow : float
        [m^3/s].
    note : str
        Said before the metrics (:func:`step_note`: the line when there is one); ``""`` by default.
    """

    t: np.ndarray
    p_s: np.ndarray
    metrics: dict
    t_step: float
    model: str
    flow: float
    note: str = ""

    def plot(self, ax=None, **kwargs):
        """``p_s(t)`` (:func:`reliefvalve_lti.plotting.explorer.plot_step_view`); returns the line."""
        from .plotting.explorer import plot_step_view
        return plot_step_view(self, ax=ax, **kwargs)

    def to_csv(self, path=None) -> str:
        """``t`` [s] and ``p_s`` [Pa] as CSV; written atomically to ``path`` if given.  Returns the text."""
        return write_csv(path, {"t [s]": self.t, "p_s [Pa]": self.p_s})

    def trace(self, n_max: int = 3000) -> tuple:
        """``(t [s], p_s [Pa])`` thinned to at most about ``n_max`` samples (every k-th) for drawing."""
        k = max(1, len(self.t) // int(n_max))
        return self.t[::k], self.p_s[::k]

    @property
    def text(self) -> str:
        """The metrics as one line of text (display units)."""
        m = self.metrics
        reach = (f"reach time {1e3 * m['reach_time']:.1f} ms" if np.isfinite(m["reach_time"])
                 else "not reached in the run")
        head = f"{self.note}. " if self.note else ""
        return (f"{head}step from rest to {to_lpm(self.flow):.4g} L/min ({self.model} valve): {reach}, overshoot "
                f"{100 * m['overshoot']:.1f} %, final p_s {to_mpa(m['final_p_s']):.3f} MPa, ripple "
                f"{to_mpa(m['ripple']):.3g} MPa")


def step_view(params=None, *, flow=None, model: str = "original", circuit=None) -> StepView:
    """Simulate the step ``0 -> flow`` (Sec. 5.4) and keep ``p_s(t)`` and the metrics.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow after the step [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    circuit : Circuit, optional
        Inlet line the pump feeds the valve through (the step is then the pump flow's); default
        None, the isolated valve.

    Returns
    -------
    StepView
    """
    p = resolve_params(params)
    q = resolve_flow(p, flow)
    r = simulate_step(p, model=model, flow=q, circuit=circuit)
    return StepView(r.t, r.p_s, dict(r.metrics), float(r.t_step), model, float(q), step_note(circuit))


# -- the callback logic ---------------------------------------------------------------------------

class Explorer:
    """The explorer's state and callbacks, without widgets.

    Parameters
    ----------
    params : ValveParameters, optional
        The valve the sliders start from (default Table 3).
    flow : float, optional
        Initial flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
    circuit : Circuit, optional
        Initial inlet line (length and bore on the sliders); default None, no line.

    Each callback takes the slider values (display units, as :func:`initial_values`) and
    returns the data of its view, or an error message (str) when the values have no answer
    (e.g. the main stage closed, or an implausible parameter).

    Examples
    --------
    >>> ex = Explorer()
    >>> ex.linear(dict(ex.values, d_r2=0.5)).verdict.condition
    'neither'
    """

    sliders = SLIDERS
    models = MODELS

    def __init__(self, params=None, *, flow=None, model: str = "original", circuit=None):
        self.params = resolve_params(params)
        self.values = initial_values(self.params, flow=flow, model=model, circuit=circuit)

    def load_file(self, data: bytes, name: str = "parameters.toml") -> dict:
        """Start from the valve of a TOML parameter file (its content, e.g. an upload).

        Parameters
        ----------
        data : bytes
            The file's content (keys and units as :meth:`ValveParameters.from_toml`).
        name : str
            The file's name, for messages.

        Returns
        -------
        dict
            The new slider values (the file's valve at the current flow and variant).

        Raises
        ------
        ParameterFileError, ParameterError
            A malformed file or an implausible value (the explorer keeps its valve).
        """
        with tempfile.TemporaryDirectory() as d:
            path = os.path.join(d, os.path.basename(name) or "parameters.toml")
            with open(path, "wb") as fh:
                fh.write(data)
            p = ValveParameters.from_toml(path)
        flow = next(s for s in SLIDERS if s.kind == "flow").from_display(self.values["flow"])
        line = {s.name: self.values[s.name] for s in SLIDERS if s.kind == "circuit"}   # the line stays
        self.params = p
        self.values = dict(initial_values(p, flow=flow, model=self.values["model"]), **line)
        return dict(self.values)

    def resolve(self, values: dict) -> tuple:
        """``(params, flow, model, circuit)`` of the values (see :func:`apply_values`)."""
        return apply_values(self.params, values=values)

    def linear(self, values: dict):
        """Data of the linear views (:class:`LinearViews`), or the error message (str)."""
        try:
            p, q, m, c = self.resolve(values)
            return linear_views(p, flow=q, model=m, circuit=c)
        except ReliefValveError as exc:
            return f"no linear model here: {exc}"

    def step(self, values: dict):
        """Data of the step view (:class:`StepView`, behind the line when one is set), or the error
        message (str)."""
        try:
            p, q, m, c = self.resolve(values)
            return step_view(p, flow=q, model=m, circuit=c)
        except ReliefValveError as exc:
            return f"no step response here: {exc}"


class LatestOnly:
    """Run ``compute(values)`` one at a time in a worker thread; newer values replace older ones.

    :meth:`submit` (called by the widget's callback, returns at once) records the values; when
    no computation is running it starts one.  When a computation ends, its result goes to
    ``apply`` through ``schedule`` (e.g. Bokeh's ``Document.add_next_tick_callback``, so that
    the figures change in the document's own thread), and the newest values that arrived
    meanwhile, if any, are computed next.  Values replaced before their turn are never computed,
    so dragging a slider never queues stale work.

    Parameters
    ----------
    compute : callable
        ``compute(values) -> result`` (runs in the worker thread).
    apply : callable
        ``apply(result)``.
    schedule : callable, optional
        ``schedule(fn)`` runs ``fn()`` where the views may be changed; default: call it at once
        (in the worker thread).

    Attributes
    ----------
    computed : list
        The values computed, in order.
    """

    def __init__(self, compute, apply, schedule=None):
        self.compute = compute
        self.apply = apply
        self.schedule = schedule or (lambda fn: fn())
        self.computed = []
        self.errors = []
        self._pending = None
        self._busy = False
        self._lock = threading.Lock()
        self._idle = threading.Event()
        self._idle.set()
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="explorer")

    def submit(self, values: dict) -> None:
        """Ask for the views of ``values`` (returns at once)."""
        with self._lock:
            self._pending = dict(values)
            if self._busy:
                return
            self._busy = True
            self._idle.clear()
        self._pool.submit(self._run)

    def _run(self):
        while True:
            with self._lock:
                v, self._pending = self._pending, None
                if v is None:
                    self._busy = False
                    self._idle.set()
                    return
            self.computed.append(v)
            try:
                result = self.compute(v)
                self.schedule(functools.partial(self.apply, result))
            except Exception as exc:  # keep the runner alive; the app shows the views it can
                self.errors.append(exc)

    def wait(self, timeout: float | None = None) -> bool:
        """Block until nothing is running or pending; False on time-out [s]."""
        return self._idle.wait(timeout)

    def close(self):
        """Stop the worker thread (pending values are dropped)."""
        with self._lock:
            self._pending = None
        self._pool.shutdown(wait=False, cancel_futures=True)


# -- the app ---------------------------------------------------------------------------------------

def missing_dependencies() -> list:
    """Import names of the app's optional dependencies that are not installed."""
    import importlib.util
    return [m for m in EXPLORE_EXTRA if importlib.util.find_spec(m) is None]


def _require():
    missing = missing_dependencies()
    if missing:
        raise ReliefValveError(f"the explorer needs {' and '.join(missing)}, which are not installed: "
                               f"pip install 'reliefvalve_lti[explore]'")


def load_params(params=None):
    """A :class:`ValveParameters` from ``params``: itself, a TOML file's path, or None for Table 3."""
    if isinstance(params, (str, bytes)) or hasattr(params, "__fspath__"):
        return ValveParameters.from_toml(params)
    return resolve_params(params)


def explorer_app(params=None, *, flow=None, model: str = "original", circuit=None):
    """The explorer as a Panel layout (shows in Jupyter; served by :func:`serve`).

    Parameters
    ----------
    params : ValveParameters or path, optional
        The valve (a TOML parameter file is read with
        :meth:`~reliefvalve_lti.parameters.ValveParameters.from_toml`); default Table 3.
    flow : float, optional
        Initial flow [m^3/s]; default the operating flow.
    model : {"original", "contrast"}
        Initial valve variant.
    circuit : Circuit, optional
        Initial inlet line; default None (no line, line length 0 on its slider).

    Returns
    -------
    panel.viewable.Viewable
        Sliders, the pole map with its mode table, the Bode plots, the step response and
        the verdict line.

    Raises
    ------
    ReliefValveError
        When Panel or Bokeh is missing (the message says what to install).
    """
    _require()
    from .plotting.explorer import build_app
    ex = Explorer(load_params(params), flow=flow, model=model, circuit=circuit)
    return build_app(ex, runner=LatestOnly)


def serve(params=None, *, flow=None, model: str = "original", port: int | None = None, show: bool = False,
          on_ready=None, circuit=None):
    """Serve the explorer at ``http://127.0.0.1:PORT/`` until interrupted.

    Parameters
    ----------
    params : ValveParameters or path, optional
        As :func:`explorer_app`.
    flow : float, optional
        Initial flow [m^3/s].
    model : {"original", "contrast"}
    port : int, optional
        TCP port; default a free one.  Only the loopback address 127.0.0.1 is bound.
    show : bool
        Open a browser.
    on_ready : callable, optional
        ``on_ready(url)`` once the server listens (the CLI prints the address).
    circuit : Circuit, optional
        Initial inlet line, as :func:`explorer_app`; default None, no line.

    Returns
    -------
    None
        When the server stops (Ctrl-C raises ``KeyboardInterrupt`` after stopping it).
    """
    p = load_params(params)
    linear_views(p, flow=flow, model=model, circuit=circuit)   # bad initial values (e.g. the main stage closed) fail here
    _require()
    from .plotting.explorer import serve_app
    serve_app(lambda: explorer_app(p, flow=flow, model=model, circuit=circuit), port=port, show=show,
              on_ready=on_ready)
