"""Loop transfer functions of the pilot and main stages, Eqs. (28)-(34), and the
paper's approximate forms, Eqs. (29)-(30), (35), (45) and (49).

Exact loops
-----------
The four loops of Sec. 4 are solved from the linearised Eqs. (19)-(27) in
:func:`reliefvalve_lti.symbolic.loop_transfer_functions` (read its docstring for
where each loop is opened) and evaluated here through the toolkit's one lambdify
place, :func:`reliefvalve_lti.symbolic.numeric` (written out as
:mod:`reliefvalve_lti.generated_expressions`, so no sympy at run time):

========================  ===========  ============================================
name                      equation     loop
========================  ===========  ============================================
``pilot-original``        Eq. (28)     ``p_c -> x -> Q_x, A_2 dx/dt -> p_c``, main held
``pilot-contrast``        Eq. (31)     the same with chambers B and C merged
``main-original``         Eq. (32)     ``p_s -> y -> Q_y, A_1 dy/dt -> p_s``, ``p_c`` held
``main-contrast``         Eq. (34)     the same without R2 (``p_b = p_c`` held);
                                       the printed product is a misprint, the second
                                       factor belongs in the denominator
========================  ===========  ============================================

Every loop ``L(s)`` is a *negative*-feedback loop gain: the returned flow lowers the
pressure that produced it, so the loop closed on its own is ``L/(1 + L)`` and its
characteristic equation is ``1 + L = 0``.  ``L`` is dimensionless; ``s`` is in rad/s.

Approximate forms
-----------------
=========  ==================  ========================================================
key        loop                form
=========  ==================  ========================================================
``eq29``   ``pilot-original``  Eq. (29) with the break frequency ``omega_a`` of Eq. (30)
``eq35``   ``main-original``   Eq. (32) with its denominator replaced by Eq. (35)
                               (``zeta_1`` neglected)
``eq45``   ``main-original``   Eq. (45), Condition I
``eq49``   ``main-original``   Eq. (49), Condition II
=========  ==================  ========================================================

:func:`approximation_errors` measures each against its exact loop (largest magnitude
error in dB and phase error in degrees over a band), and
:func:`assumption_checks` evaluates the assumptions the text uses to justify them
("V_B >> V_C, omega_4 >> omega_7", "K_h1 >> K_m1", "omega_7 is high", "the minor
effect of zeta_1") as numbers at the operating point.
"""
from __future__ import annotations

from dataclasses import dataclass, field, asdict

import numpy as np

from . import generated_expressions, lti
from .coefficients import coefficients
from .errors import ReliefValveError
from .parameters import resolve_params
from .steady_state import operating_point, OperatingPoint, resolve_flow
from .export import json_ready

__all__ = ["LOOP_NAMES", "LOOP_EQUATIONS", "APPROXIMATIONS", "loop_coefficients", "loop_transfer_functions",
           "approximate_loops", "approximation_errors", "ApproximationError", "assumption_checks",
           "AssumptionCheck", "bode_data", "BodeData", "DEFAULT_BAND", "check_loop_name"]

LOOP_NAMES = ("pilot-original", "pilot-contrast", "main-original", "main-contrast")
"""Names of the exact loops (public contract of ``reliefvalve loops --json``)."""

LOOP_EQUATIONS = {"pilot-original": "Eq. (28)", "pilot-contrast": "Eq. (31)",
                  "main-original": "Eq. (32)", "main-contrast": "Eq. (34), denominator corrected"}

APPROXIMATIONS = {
    "eq29": ("pilot-original", "Eq. (29) with omega_a of Eq. (30)"),
    "eq35": ("main-original", "Eq. (32) with the denominator of Eq. (35) (zeta_1 neglected)"),
    "eq45": ("main-original", "Eq. (45), Condition I"),
    "eq49": ("main-original", "Eq. (49), Condition II"),
}
"""Approximate forms: key -> (exact loop it approximates, description)."""

DEFAULT_BAND = (1.0, 1.0e6)
"""Default frequency band of the approximation errors [rad/s]: it holds every corner
frequency of the four loops at Table 3 except the fast chamber-C pole (~1.3e6 rad/s)."""


def check_loop_name(name: str) -> str:
    """Validate a loop name; raise :class:`ReliefValveError` naming the known ones."""
    if name not in LOOP_NAMES:
        raise ReliefValveError(f"loop: {name!r} is not one of {', '.join(LOOP_NAMES)}")
    return name


def _op(params, flow, op):
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    op.require_main_open("the loop analysis")
    return p, op


def loop_coefficients(params=None, *, flow=None, op: OperatingPoint | None = None) -> dict:
    """Numerator and denominator coefficients of the exact loops, vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow ``Q_p - Q_L`` [m^3/s], default the operating flow
        (:func:`~reliefvalve_lti.steady_state.resolve_flow`).
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).

    Returns
    -------
    dict
        ``{name: (num, den)}`` for each of :data:`LOOP_NAMES`; ``num`` and ``den`` are
        arrays of shape ``batch_shape + (k,)`` in descending powers of ``s`` [rad/s],
        normalised so that the leading denominator coefficient is 1 (``L`` is
        dimensionless).
    """
    p, op = _op(params, flow, op)
    index = generated_expressions.LOOP_INDEX
    vals = generated_expressions.evaluate("loops", p, op)
    shape = np.broadcast(np.asarray(op.p_s), np.asarray(p.d_r2)).shape
    vals = [np.broadcast_to(np.asarray(v, dtype=float), shape) for v in vals]
    out = {}
    for name, (i0, nn, nd) in index.items():
        num = np.stack(vals[i0:i0 + nn], axis=-1)
        den = np.stack(vals[i0 + nn:i0 + nn + nd], axis=-1)
        out[name] = (num, den)
    return out


def loop_transfer_functions(params=None, *, flow=None, op: OperatingPoint | None = None) -> dict:
    """The exact loops Eqs. (28), (31), (32), (34) as ``control.TransferFunction``.

    Parameters
    ----------
    params : ValveParameters, optional
        One parameter set, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    op : OperatingPoint, optional
        Precomputed operating point.

    Returns
    -------
    dict
        ``{name: control.TransferFunction}`` keyed by :data:`LOOP_NAMES`; each loop
        gain is dimensionless, ``s`` in rad/s, negative-feedback convention.

    Examples
    --------
    >>> L = loop_transfer_functions()["main-original"]
    >>> round(float(L.dcgain()), 2)
    21.18
    """
    import control
    coeffs = loop_coefficients(params, flow=flow, op=op)
    out = {}
    for name, (num, den) in coeffs.items():
        if num.ndim != 1:
            raise ReliefValveError("loop_transfer_functions() takes one parameter set and one flow; "
                                   "use loop_coefficients() for batches")
        out[name] = control.tf(num, den, name=name, inputs="e", outputs="r")
    return out


# -- approximate forms ---------------------------------------------------------------------

def _first(w):
    """Polynomial ``s/w + 1`` (descending powers)."""
    return np.array([1.0 / w, 1.0])


def _quad(w, two_zeta_over_w):
    """Polynomial ``s^2/w^2 + (2 zeta/w) s + 1``."""
    return np.array([1.0 / w ** 2, two_zeta_over_w, 1.0])


def _approx_polys(p, op, c) -> dict:
    f = lambda k: float(np.asarray(c[k]))  # noqa: E731
    A_1, A_2 = p.A_1, p.A_2
    gain_pilot = f("K_F") * (A_2 - f("K_G") * op.x) / (f("K_m2") * (f("K_C") + f("K_E")))
    gain_main = f("K_B") * (A_1 - f("K_D") * op.y) / ((f("K_A") + f("K_C")) * f("K_m1"))
    w1, w2, w3, w5, w6, w7 = (f(k) for k in ("omega_1", "omega_2", "omega_3", "omega_5", "omega_6", "omega_7"))
    wa, wc, wh1, z2 = f("omega_a"), f("omega_c"), f("omega_h1"), f("zeta_2")
    q2 = _quad(w2, 2 * z2 / w2)
    out = {}
    # Eq. (29): K (s/w6 + 1)(s/w7 + 1) / ((s/wa + 1)(s^2/w2^2 + 2 zeta_2 s/w2 + 1)), wa of Eq. (30)
    out["eq29"] = (gain_pilot * np.polymul(_first(w6), _first(w7)), np.polymul(_first(wa), q2))
    # Eq. (35): denominator (s^3/(w1^2 w7) + s^2/w1^2 + s/w7 + s/wc + 1)(s/w3 + 1)
    cubic = np.array([1.0 / (w1 ** 2 * w7), 1.0 / w1 ** 2, 1.0 / w7 + 1.0 / wc, 1.0])
    out["eq35"] = (gain_main * np.polymul(_first(w5), _first(w7)), np.polymul(_first(w3), cubic))
    # Eq. (45): K (s/w5 + 1) / ((s/w3 + 1)(s^2/w1^2 + s/wc + 1))
    out["eq45"] = (gain_main * _first(w5), np.polymul(_first(w3), _quad(w1, 1.0 / wc)))
    # Eq. (49): K (s/w5 + 1)(s/w7 + 1) / ((s/w3 + 1)(s^2/wh1^2 + s/w7 + 1)(s/wc + 1))
    out["eq49"] = (gain_main * np.polymul(_first(w5), _first(w7)),
                   np.polymul(np.polymul(_first(w3), _quad(wh1, 1.0 / w7)), _first(wc)))
    return out


def approximate_loops(params=None, *, flow=None, op: OperatingPoint | None = None) -> dict:
    """The paper's approximate loop forms as ``control.TransferFunction``.

    Parameters
    ----------
    params : ValveParameters, optional
        One parameter set, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    op : OperatingPoint, optional
        Precomputed operating point.

    Returns
    -------
    dict
        ``{key: TransferFunction}`` for the keys of :data:`APPROXIMATIONS`
        (``eq29``: Eq. (29) with Eq. (30); ``eq35``: Eq. (32) with the denominator of
        Eq. (35); ``eq45``: Eq. (45); ``eq49``: Eq. (49)), built from the
        reconstructed Table 2 values at the operating point.  Each form is returned
        whatever the Condition; :func:`reliefvalve_lti.normalisation.classify` says
        which one applies.
    """
    import control
    p, op = _op(params, flow, op)
    c = coefficients(p, op=op)
    out = {}
    for key, (num, den) in _approx_polys(p, op, c).items():
        lead = den[0]
        out[key] = control.tf(num / lead, den / lead, name=key, inputs="e", outputs="r")
    return out


@dataclass(frozen=True)
class ApproximationError:
    """Error of an approximate loop form against the exact loop over a band.

    Attributes
    ----------
    key, equation : str
        Key of :data:`APPROXIMATIONS` and its description.
    exact : str
        Name of the loop compared with (``"eq35"`` when ``reference="eq35"``).
    band : tuple of float
        Frequency band [rad/s].
    max_db : float
        Largest ``|20 log10 |L_approx| - 20 log10 |L_exact||`` in the band [dB].
    omega_max_db : float
        Where it occurs [rad/s].
    max_deg : float
        Largest phase difference ``|arg L_approx - arg L_exact|`` (wrapped into
        [0, 180]) [deg].
    omega_max_deg : float
        Where it occurs [rad/s].
    """

    key: str
    equation: str
    exact: str
    band: tuple
    max_db: float
    omega_max_db: float
    max_deg: float
    omega_max_deg: float

    @json_ready
    def to_dict(self) -> dict:
        d = asdict(self)
        d["band"] = list(self.band)
        return d


def approximation_errors(params=None, *, flow=None, band=DEFAULT_BAND, n: int = 3000,
                         op: OperatingPoint | None = None, keys=None, reference: str = "exact") -> dict:
    """Errors of the approximate forms against the exact loops.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    band : (float, float)
        Frequency band [rad/s], default :data:`DEFAULT_BAND`.
    n : int
        Number of log-spaced frequencies in the band.
    keys : iterable of str, optional
        Subset of :data:`APPROXIMATIONS` (default all).
    reference : {"exact", "eq35"}
        Compare with the exact loop (default) or, for ``eq45`` and ``eq49``, with the
        ``eq35`` form (Eq. 32 with the cubic of Eq. 35): this isolates the error of
        the Condition I / II factorisation from that of neglecting ``zeta_1``.

    Returns
    -------
    dict
        ``{key: ApproximationError}``.
    """
    lo, hi = float(band[0]), float(band[1])
    if not (0 < lo < hi and np.isfinite(hi)):
        raise ReliefValveError(f"band: {band!r} must be two increasing positive frequencies in rad/s")
    p, op = _op(params, flow, op)
    exact = loop_transfer_functions(p, op=op)
    approx = approximate_loops(p, op=op)
    w = np.logspace(np.log10(lo), np.log10(hi), int(n))
    out = {}
    if reference not in ("exact", "eq35"):
        raise ReliefValveError(f"reference: {reference!r} is not 'exact' or 'eq35'")
    unknown = [k for k in (keys or ()) if k not in APPROXIMATIONS]
    if unknown:
        raise ReliefValveError(f"keys: {unknown} not among the approximations {', '.join(APPROXIMATIONS)}")
    for key in (keys or APPROXIMATIONS):
        loop, text = APPROXIMATIONS[key]
        if reference == "eq35":
            if key not in ("eq45", "eq49"):
                raise ReliefValveError(f"reference: 'eq35' applies to 'eq45' and 'eq49', not {key!r}")
            ref_sys, loop = approx["eq35"], "eq35"
        else:
            ref_sys = exact[loop]
        ge, ga = lti.frequency_response(ref_sys, w), lti.frequency_response(approx[key], w)
        db = np.abs(20 * np.log10(np.abs(ga) / np.abs(ge)))
        deg = np.abs(lti.wrap_phase_deg(np.degrees(np.angle(ga / ge))))
        i, j = int(np.argmax(db)), int(np.argmax(deg))
        out[key] = ApproximationError(key, text, loop, (lo, hi), float(db[i]), float(w[i]),
                                      float(deg[j]), float(w[j]))
    return out


# -- assumptions of the text ------------------------------------------------------------------

@dataclass(frozen=True)
class AssumptionCheck:
    """One assumption of the text evaluated at the operating point.

    Attributes
    ----------
    key : str
        Short identifier.
    statement : str
        The assumption as the text states it.
    where : str
        Where the text uses it.
    quantity : str
        The ratio evaluated (``a/b`` for ``a >> b``).
    value : float
        Its value [-].
    required : float
        The value it must reach for ``>>`` to hold (``factor``).
    holds : bool
        ``value >= required``.
    detail : str
        Extra computed context.
    """

    key: str
    statement: str
    where: str
    quantity: str
    value: float
    required: float
    holds: bool
    detail: str = ""

    @json_ready
    def to_dict(self) -> dict:
        return asdict(self)


def assumption_checks(params=None, *, flow=None, factor: float = 10.0,
                      op: OperatingPoint | None = None) -> dict:
    """The text's assumptions as numbers at the operating point.

    ``a >> b`` is taken to hold when ``a/b >= factor`` (default 10, one decade).

    ============  =========================================  ==========================================
    key           statement (where)                          ratio
    ============  =========================================  ==========================================
    ``VB_VC``     "V_B >> V_C" (Eq. 29)                      ``V_B / V_C``
    ``w4_w7``     "omega_4 >> omega_7" (Eq. 29)              ``omega_4 / omega_7``
    ``Kh1_Km1``   "K_h1 >> K_m1" (Sec. 4.3.1, Eqs. 40-42)    ``K_h1 / K_m1``
    ``w7_high``   "omega_7 is high" (Secs. 4.2, 4.3.3)       ``omega_7`` over the highest gain
                                                             crossover of the pilot-original loop
    ``zeta1``     "the minor effect of zeta_1" (Eq. 35)      ``(1/omega_7 + 1/omega_c)`` over the
                                                             neglected ``2 zeta_1/omega_1`` (the
                                                             s-coefficients of the denominator)
    ============  =========================================  ==========================================

    Parameters
    ----------
    params : ValveParameters, optional
        One parameter set, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    factor : float
        Ratio for ``>>`` [-].
    op : OperatingPoint, optional
        Precomputed operating point.

    Returns
    -------
    dict
        ``{key: AssumptionCheck}``.
    """
    import control
    p, op = _op(params, flow, op)
    c = coefficients(p, op=op)
    f = lambda k: float(np.asarray(c[k]))  # noqa: E731
    out = {}

    def add(key, statement, where, quantity, value, detail=""):
        out[key] = AssumptionCheck(key, statement, where, quantity, float(value), float(factor),
                                   bool(value >= factor), detail)

    add("VB_VC", "V_B >> V_C", "Eq. (29)", "V_B/V_C", p.V_B / p.V_C)
    add("w4_w7", "omega_4 >> omega_7", "Eq. (29)", "omega_4/omega_7", f("omega_4") / f("omega_7"),
        f"omega_4 = {f('omega_4'):.4g} rad/s, omega_7 = {f('omega_7'):.4g} rad/s")
    add("Kh1_Km1", "K_h1 >> K_m1", "Sec. 4.3.1, Eqs. (40)-(42)", "K_h1/K_m1", f("K_h1") / f("K_m1"))
    L = loop_transfer_functions(p, op=op)["pilot-original"]
    # every gain crossover (control.stability_margins, as reliefvalve_lti.margins.all_margins)
    wgc = np.atleast_1d(np.asarray(control.stability_margins(L, returnall=True)[4], dtype=float))
    w_ref = float(np.max(wgc)) if len(wgc) else f("omega_2")
    lead = np.degrees(np.arctan(w_ref / f("omega_7")))
    add("w7_high", "omega_7 is high", "Secs. 4.2, 4.3.3", "omega_7/omega_gc(pilot-original)",
        f("omega_7") / w_ref,
        f"the zero at omega_7 = {f('omega_7'):.4g} rad/s adds {lead:.2f} deg of phase lead at the gain "
        f"crossover {w_ref:.4g} rad/s")
    kept = 1 / f("omega_7") + 1 / f("omega_c")
    dropped = 2 * f("zeta_1") / f("omega_1")
    add("zeta1", "the minor effect of zeta_1 is disregarded", "Eq. (35)",
        "(1/omega_7 + 1/omega_c)/(2 zeta_1/omega_1)", kept / dropped,
        f"zeta_1 = {f('zeta_1'):.4f}: the neglected s-coefficient 2 zeta_1/omega_1 = {dropped:.4g} s, "
        f"the kept 1/omega_7 + 1/omega_c = {kept:.4g} s")
    return out


# -- frequency responses for Bode plots ---------------------------------------------------------

@dataclass
class BodeData:
    """Frequency responses of several SISO systems on one frequency grid.

    Each response is a ``control.FrequencyResponseData`` (from
    :func:`control.frequency_response`); the class adds the labels, the styles, the
    continuously unwrapped phase, the plot and the CSV export.

    Attributes
    ----------
    frd : dict
        ``{label: control.FrequencyResponseData}`` (SISO), all on the grid :attr:`omega`.
    title : str
    units : str
        Unit of the magnitude (``"-"`` for loop gains).
    styles : dict
        Optional ``{label: matplotlib keyword dict}``.
    """

    frd: dict
    title: str = ""
    units: str = "-"
    styles: dict = field(default_factory=dict)

    @property
    def omega(self) -> np.ndarray:
        """Frequencies [rad/s], increasing."""
        return np.asarray(next(iter(self.frd.values())).omega, dtype=float)

    @property
    def response(self) -> dict:
        """``{label: complex ndarray}`` ``G(j omega)`` [unit of G]."""
        return {k: np.asarray(v.frdata[0, 0], dtype=complex) for k, v in self.frd.items()}

    @property
    def magnitude_db(self) -> dict:
        """``{label: 20 log10 |G|}`` [dB]."""
        return {k: 20 * np.log10(np.abs(v)) for k, v in self.response.items()}

    @property
    def phase_deg(self) -> dict:
        """``{label: unwrapped phase}`` [deg], the lowest frequency inside (-180, 180]."""
        out = {}
        for k, v in self.response.items():
            ph = np.degrees(np.unwrap(np.angle(v)))
            out[k] = ph - 360.0 * np.round((ph[0] - lti.wrap_phase_deg(ph[0])) / 360.0)
        return out

    def plot(self, ax=None, hz: bool = False, **kwargs):
        """Bode plot (see :func:`reliefvalve_lti.plotting.frequency.plot_bode`); returns
        ``{label: (magnitude line, phase line)}``."""
        from .plotting.frequency import plot_bode
        return plot_bode(self, ax=ax, hz=hz, **kwargs)

    @json_ready
    def to_dict(self) -> dict:
        mag, ph = self.magnitude_db, self.phase_deg
        return {"omega": self.omega.tolist(), "title": self.title, "units": self.units,
                "magnitude_db": {k: v.tolist() for k, v in mag.items()},
                "phase_deg": {k: v.tolist() for k, v in ph.items()}}

    def to_csv(self, path=None) -> str:
        """``omega`` and each label's magnitude [dB] and phase [deg] as CSV text, written
        atomically to ``path`` when given."""
        from .export import write_csv
        mag, ph = self.magnitude_db, self.phase_deg
        cols = {"omega_rad_s": self.omega}
        for k in self.frd:
            cols[f"{k} magnitude_dB"] = mag[k]
            cols[f"{k} phase_deg"] = ph[k]
        return write_csv(path, cols)


def bode_data(systems: dict, omega=None, *, title: str = "", units: str = "-", styles: dict | None = None) -> BodeData:
    """Evaluate SISO systems on a frequency grid for a Bode plot (:func:`control.frequency_response`).

    Parameters
    ----------
    systems : dict
        ``{label: control.TransferFunction or StateSpace (SISO)}``.
    omega : array_like, optional
        Increasing frequencies [rad/s]; default 2000 points from 1 to 1e6 rad/s.
    title : str
    units : str
        Unit of the magnitude (``"-"`` for loop gains).
    styles : dict, optional
        ``{label: matplotlib keyword dict}``.

    Examples
    --------
    >>> import control
    >>> d = bode_data({"1/(s+1)": control.tf([1], [1, 1])}, [0.1, 1.0, 10.0])
    >>> [round(float(v), 2) for v in d.magnitude_db["1/(s+1)"]]
    [-0.04, -3.01, -20.04]
    """
    import control
    w = np.logspace(0, 6, 2000) if omega is None else np.asarray(omega, dtype=float).ravel()
    if w.size == 0 or np.any(np.diff(w) <= 0) or not np.all(np.isfinite(w)):
        raise ReliefValveError("omega: the frequencies of a Bode plot must be finite and increasing (rad/s)")
    frd = {}
    for k, sys in systems.items():
        r = control.frequency_response(sys, w)
        if r.frdata.shape[:2] != (1, 1):
            raise ReliefValveError(f"systems: {k!r} is not SISO")
        frd[k] = r
    return BodeData(frd, title, units, dict(styles or {}))
