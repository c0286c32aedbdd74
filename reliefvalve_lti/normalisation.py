"""Normalisation analysis of the main-stage loop, Eqs. (35)-(49), and Conditions I / II.

The cubic of Eq. (35)
---------------------
Neglecting ``zeta_1``, the denominator of Eq. (32) becomes (Eq. 35)::

    (s^3/(omega_1^2 omega_7) + s^2/omega_1^2 + s/omega_7 + s/omega_c + 1)(s/omega_3 + 1)

and the paper factors the cubic as ``(s/omega_alpha + 1)(s^2/omega_beta^2 +
2 zeta_beta s/omega_beta + 1)`` (Eq. 36).  Eqs. (37)-(39) are exactly the
coefficient identities of that factorisation (Vieta's formulas), so they are no
approximation; :func:`symbolic_check` proves with sympy that Eqs. (40)-(41) follow
from them with ``omega_10 = omega_c`` and ``omega_h1 = sqrt(K_h1/m_1)`` (the text
prints ``K_h1/m_1``: a square root is missing).  Two identities make the problem
one-parametric: ``omega_7/omega_c = K_h1/K_m1`` and ``omega_h1^2 = (K_h1/K_m1)
omega_1^2``, so in units of ``omega_1`` the cubic depends only on ``K = K_h1/K_m1``
and ``R = omega_c/omega_1`` (and ``R`` scales with ``d_r2^4``).

:func:`normalisation_roots` gives the exact roots for any parameter set
(vectorised over batches): the real root ``omega_alpha`` and the quadratic's
``omega_beta``, ``zeta_beta``.  Where the cubic has three real roots there is no
oscillatory quadratic (``zeta_beta >= 1``); ``omega_alpha`` is then taken as the
largest real root and ``oscillatory`` is False.

Conditions I and II
-------------------
Condition I (printed: ``omega_c/omega_1 >= 0.5``) approximates the roots by
Eqs. (42)-(44): ``omega_alpha = omega_7``, ``omega_beta = omega_1``,
``zeta_beta = omega_1/(2 omega_c)``.  Condition II (printed: ``omega_c/omega_1 <=
2 sqrt(K_h1/K_m1)``, which overlaps Condition I) by Eqs. (46)-(48):
``omega_alpha = omega_c``, ``omega_beta = omega_h1``, ``zeta_beta =
omega_h1/(2 omega_7)``.

:func:`classify` decides from the exact roots: a Condition *holds* where each of
its approximations is within a relative tolerance (default 10 %) of the exact
value.  For Condition II only the frequencies, Eqs. (46)-(47), are required:
Eq. (48) for ``zeta_beta`` does not follow from ``omega_alpha = omega_c`` (with
``omega_alpha -> omega_c K/(K+1)`` the s-coefficient identity Eq. (39) leaves
``2 zeta_beta/omega_beta -> 0``, not ``1/omega_7``) and its error is reported
separately.  :func:`condition_thresholds` finds the ``omega_c/omega_1`` thresholds
that the exact roots support, and :func:`dr2_ranges` turns them into ranges of
``d_r2``.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass, asdict

import numpy as np

from . import lti
from .coefficients import coefficients
from .errors import ReliefValveError
from .parameters import ValveParameters, resolve_params
from .paper_values import CONDITION_I_PRINTED
from .steady_state import operating_point, OperatingPoint, resolve_flow
from .export import json_ready

__all__ = ["NormalisationRoots", "normalisation_roots", "normalised_roots", "eq40", "eq41",
           "symbolic_check", "condition_errors", "condition_thresholds", "ConditionThresholds",
           "Classification", "classify", "dr2_ranges", "DR2Ranges", "dr2_for_ratio", "NormalisationCurves",
           "normalisation_curves", "DEFAULT_TOLERANCE", "DR2_BRACKET"]

DEFAULT_TOLERANCE = 0.10
"""Relative tolerance within which an approximation of Eqs. (42)-(48) is said to hold."""

DR2_BRACKET = (1e-5, 2e-2)
"""Search interval of the orifice diameter ``d_r2`` [m] (0.01 to 20 mm)."""


# -- roots of the cubic ------------------------------------------------------------------------

def _cubic_roots(c3, c2, c1, c0=1.0):
    """Roots of ``c3 s^3 + c2 s^2 + c1 s + c0`` for arrays of coefficients (companion eigvals)."""
    c3, c2, c1, c0 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (c3, c2, c1, c0)))
    comp = np.zeros(c3.shape + (3, 3))
    comp[..., 0, 0] = -c2 / c3
    comp[..., 0, 1] = -c1 / c3
    comp[..., 0, 2] = -c0 / c3
    comp[..., 1, 0] = 1.0
    comp[..., 2, 1] = 1.0
    return np.linalg.eigvals(comp)


def _split(roots):
    """(omega_alpha, omega_beta, zeta_beta, oscillatory) from the three roots (..., 3)."""
    im = np.abs(roots.imag)
    scale = np.max(np.abs(roots), axis=-1, keepdims=True)
    real = im <= 1e-10 * scale
    n_real = real.sum(axis=-1)
    three = n_real == 3
    # one real root: the one with the smallest |imag|; three: the largest magnitude
    idx_one = np.argmin(im, axis=-1)
    idx_three = np.argmax(np.where(real, np.abs(roots.real), -np.inf), axis=-1)
    idx = np.where(three, idx_three, idx_one)
    alpha = np.take_along_axis(roots, idx[..., None], axis=-1)[..., 0]
    mask = np.ones(roots.shape, dtype=bool)
    np.put_along_axis(mask, idx[..., None], False, axis=-1)
    rest = roots[mask].reshape(roots.shape[:-1] + (2,))
    prod = np.real(rest[..., 0] * rest[..., 1])
    ssum = np.real(rest[..., 0] + rest[..., 1])
    w_beta = np.sqrt(prod)
    zeta = -ssum / (2 * w_beta)
    return -alpha.real, w_beta, zeta, ~three


def normalised_roots(R, K, zeta_1=0.0):
    """Exact roots of the cubic Eq. (35) in units of ``omega_1``.

    Parameters
    ----------
    R : array_like
        ``omega_c/omega_1`` [-].
    K : array_like
        ``K_h1/K_m1`` [-] (``omega_7 = K omega_c``).
    zeta_1 : array_like
        0 for Eq. (35); the actual ``zeta_1`` for the full denominator of Eq. (32) [-].

    Returns
    -------
    tuple of ndarray
        ``(omega_alpha/omega_1, omega_beta/omega_1, zeta_beta, oscillatory, roots/omega_1)``.
    """
    R, K, z1 = np.broadcast_arrays(*(np.asarray(v, dtype=float) for v in (R, K, zeta_1)))
    w7 = K * R
    # q1 (s/w7 + 1) + s/wc in s/omega_1:  s^3/w7 + s^2 (1 + 2 z1/w7) + s (1/w7 + 1/R + 2 z1) + 1
    roots = _cubic_roots(1.0 / w7, 1.0 + 2 * z1 / w7, 1.0 / w7 + 1.0 / R + 2 * z1)
    a, b, z, osc = _split(roots)
    return a, b, z, osc, roots


@dataclass(frozen=True)
class NormalisationRoots:
    """Exact roots of the cubic Eq. (35) (or of the full denominator of Eq. 32).

    Attributes
    ----------
    omega_alpha : ndarray
        Break frequency of the first-order factor [rad/s].
    omega_beta : ndarray
        Natural frequency of the quadratic factor [rad/s].
    zeta_beta : ndarray
        Its damping ratio [-] (>= 1 where ``oscillatory`` is False).
    oscillatory : ndarray of bool
        False where the cubic has three real roots.
    roots : ndarray
        The three roots [rad/s], shape ``batch + (3,)``.
    ratio : ndarray
        ``omega_c/omega_1`` [-].
    K : ndarray
        ``K_h1/K_m1`` [-].
    omega_1, omega_7, omega_c, omega_h1 : ndarray
        [rad/s].
    include_zeta1 : bool
        True: roots of the full denominator of Eq. (32) instead of Eq. (35).
    """

    omega_alpha: np.ndarray
    omega_beta: np.ndarray
    zeta_beta: np.ndarray
    oscillatory: np.ndarray
    roots: np.ndarray
    ratio: np.ndarray
    K: np.ndarray
    omega_1: np.ndarray
    omega_7: np.ndarray
    omega_c: np.ndarray
    omega_h1: np.ndarray
    include_zeta1: bool = False

    def approximations(self) -> dict:
        """The printed approximations at this point: ``{"I": (omega_alpha, omega_beta, zeta_beta), "II": ...}``
        of Eqs. (42)-(44) and (46)-(48) [rad/s, rad/s, -]."""
        return {"I": (self.omega_7, self.omega_1, self.omega_1 / (2 * self.omega_c)),          # Eqs. (42)-(44)
                "II": (self.omega_c, self.omega_h1, self.omega_h1 / (2 * self.omega_7))}       # Eqs. (46)-(48)

    @json_ready
    def to_dict(self) -> dict:
        def conv(v):
            v = np.asarray(v)
            return v.item() if v.ndim == 0 else v.tolist()
        d = {k: conv(getattr(self, k)) for k in ("omega_alpha", "omega_beta", "zeta_beta", "oscillatory", "ratio",
                                                 "K", "omega_1", "omega_7", "omega_c", "omega_h1")}
        r = np.asarray(self.roots)
        d["roots"] = np.stack([r.real, r.imag], axis=-1).tolist()
        d["include_zeta1"] = self.include_zeta1
        return d


def normalisation_roots(params=None, *, flow=None, op: OperatingPoint | None = None,
                        include_zeta1: bool = False) -> NormalisationRoots:
    """Exact ``omega_alpha``, ``omega_beta``, ``zeta_beta`` of the cubic Eq. (35), vectorised.

    Parameters
    ----------
    params : ValveParameters or ParameterBatch, optional
        Default Table 3.
    flow : float or array_like, optional
        Flow [m^3/s], default the operating flow (:func:`~reliefvalve_lti.steady_state.resolve_flow`).
    op : OperatingPoint, optional
        Precomputed operating point.
    include_zeta1 : bool
        Factor the full denominator of Eq. (32) (with ``zeta_1``) instead of Eq. (35).

    Returns
    -------
    NormalisationRoots

    Examples
    --------
    >>> r = normalisation_roots()
    >>> round(float(r.ratio), 3), bool(r.oscillatory)
    (2.857, True)
    """
    p = resolve_params(params)
    if op is None:
        op = operating_point(p, flow=resolve_flow(p, flow))
    c = coefficients(p, op=op)
    w1, w7, wc, wh1 = (np.asarray(c[k], dtype=float) for k in ("omega_1", "omega_7", "omega_c", "omega_h1"))
    K = np.asarray(c["K_h1"], dtype=float) / np.asarray(c["K_m1"], dtype=float)
    R = wc / w1
    z1 = np.asarray(c["zeta_1"], dtype=float) if include_zeta1 else 0.0
    a, b, z, osc, roots = normalised_roots(R, K, z1)
    w1e = np.asarray(w1)[..., None]
    out = lambda v: v if np.ndim(v) else v.item()  # noqa: E731
    return NormalisationRoots(out(a * w1), out(b * w1), out(z), out(osc), roots * w1e, out(R), out(K),
                              out(w1), out(w7), out(wc), out(wh1), include_zeta1)


# -- Eqs. (40), (41) ---------------------------------------------------------------------------

def eq40(r, K):
    """``omega_c/omega_1`` from Eq. (40) as a function of ``r = omega_alpha/omega_10`` (NaN outside its domain).

    Domain: ``K/(K+1) <= r < K``.
    """
    r = np.asarray(r, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        val = ((K + 1) * r - K) / (K * r ** 2 - r ** 3)            # Eq. (40) squared
        return np.where(val >= 0, np.sqrt(np.abs(val)), np.nan)


def eq41(q, K):
    """``omega_c/omega_1`` from Eq. (41) as a function of ``q = omega_beta/omega_h1`` (NaN outside its domain).

    Domain: ``1/sqrt(K) < q <= sqrt((K+1)/K)``.
    """
    q = np.asarray(q, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        val = ((K + 1) * q ** 4 - K * q ** 6) / (K * q ** 2 - 1)   # Eq. (41) squared
        return np.where(val >= 0, np.sqrt(np.abs(val)), np.nan)


@functools.lru_cache(maxsize=None)
def symbolic_check() -> dict:
    """Prove with sympy that Eqs. (40) and (41) follow from Eqs. (37)-(39).

    Eliminates ``omega_beta`` and ``zeta_beta`` from Eqs. (37)-(39), substitutes
    ``omega_7 = K omega_c`` (``K = K_h1/K_m1``), ``omega_alpha = r omega_10`` with
    ``omega_10 = omega_c``, and compares ``(omega_c/omega_1)^2`` with the square of
    Eq. (40); then substitutes ``r = 1/q^2`` (``omega_beta = q omega_h1`` with
    ``omega_h1^2 = K omega_1^2``) into the result and compares with Eq. (41).

    Returns
    -------
    dict
        ``{"eq40": bool, "eq41": bool, "eq40_residual": str, "eq41_residual": str,
        "omega_beta_relation": bool}``.
    """
    import sympy as sp
    from .symbolic import normalisation_equations
    ne = normalisation_equations()
    wa, wb, zb, w1, w7, wc, K, r, qb = ne["symbols"]
    X = sp.Symbol("X", positive=True)  # X = (omega_c/omega_1)^2
    # Eq. (37): omega_beta^2 = omega_7 omega_1^2 / omega_alpha; Eq. (38): solve for zeta_beta
    wb2 = sp.solve(ne["eq37"], wb)[0]
    zb_sol = sp.solve(ne["eq38"].subs(wb, wb2), zb)[0]
    e39 = (ne["eq39"].lhs - ne["eq39"].rhs).subs({zb: zb_sol}).subs(wb, wb2)
    e39 = sp.simplify(e39.subs({w7: K * wc, wa: r * wc}).subs(w1, wc / sp.sqrt(X)))
    X_sol = sp.solve(sp.numer(sp.together(e39)), X)
    res40 = [sp.simplify(xs - ne["eq40_squared"]) for xs in X_sol]
    ok40 = len(X_sol) == 1 and res40[0] == 0
    # Eq. (41): omega_beta = q omega_h1, omega_h1^2 = K omega_1^2 -> omega_alpha = omega_c / q^2 by Eq. (37)
    wa_of_q = sp.solve(ne["eq37"].subs({wb: qb * sp.sqrt(K) * w1, w7: K * wc}), wa)[0]
    rel = sp.simplify(wa_of_q / wc - 1 / qb ** 2) == 0
    res41 = sp.simplify(ne["eq40_squared"].subs(r, 1 / qb ** 2) - ne["eq41_squared"])
    return {"eq40": bool(ok40), "eq41": bool(res41 == 0), "eq40_residual": str(res40[0] if res40 else None),
            "eq41_residual": str(res41), "omega_beta_relation": bool(rel)}


# -- conditions ------------------------------------------------------------------------------------

def condition_errors(R, K, zeta_1=0.0) -> dict:
    """Relative errors of the Condition I and II approximations against the exact roots.

    Returns
    -------
    dict
        ``{"I": {"omega_alpha": e, "omega_beta": e, "zeta_beta": e}, "II": {...}}``,
        each ``approximation/exact - 1`` (arrays over ``R``); NaN for ``zeta_beta``
        where the cubic has three real roots.
    """
    R = np.asarray(R, dtype=float)
    a, b, z, osc, _ = normalised_roots(R, K, zeta_1)
    sK = np.sqrt(K)
    zI = 1.0 / (2 * R)                      # Eq. (44): omega_1 / (2 omega_c)
    zII = sK / (2 * K * R)                  # Eq. (48): omega_h1 / (2 omega_7)
    with np.errstate(invalid="ignore", divide="ignore"):
        return {"I": {"omega_alpha": K * R / a - 1, "omega_beta": 1.0 / b - 1,          # Eqs. (42), (43)
                      "zeta_beta": np.where(osc, zI / z - 1, np.nan)},                  # Eq. (44)
                "II": {"omega_alpha": R / a - 1, "omega_beta": sK / b - 1,              # Eqs. (46), (47)
                       "zeta_beta": np.where(osc, zII / z - 1, np.nan)}}                # Eq. (48)


def _holds(R, K, tol, which, zeta_1=0.0):
    e = condition_errors(R, K, zeta_1)[which]
    keys = ("omega_alpha", "omega_beta", "zeta_beta") if which == "I" else ("omega_alpha", "omega_beta")
    ok = np.ones(np.shape(R), dtype=bool)
    for k in keys:
        ok &= np.abs(np.nan_to_num(e[k], nan=np.inf)) <= tol
    return ok


def _intervals(R, ok):
    """Contiguous intervals [lo, hi] of a grid where ``ok`` holds."""
    out, start = [], None
    for i, v in enumerate(ok):
        if v and start is None:
            start = i
        if not v and start is not None:
            out.append((R[start], R[i - 1]))
            start = None
    if start is not None:
        out.append((R[start], R[-1]))
    return out


def _bisect_boundary(f, a, b, n=60):
    """Boundary between f(a) != f(b) in log space (f boolean, scalar)."""
    la, lb = lti.bisect(lambda u: f(np.exp(u)), np.log(a), np.log(b), n=n, at_lo=f(a))
    return float(np.exp(0.5 * (la + lb)))


@dataclass(frozen=True)
class ConditionThresholds:
    """Thresholds on ``omega_c/omega_1`` for Conditions I and II.

    Attributes
    ----------
    K : float
        ``K_h1/K_m1`` [-].
    tolerance : float
        Relative tolerance of the approximations [-].
    condition_I_min : float
        Condition I (Eqs. 42-44 within tolerance) holds for ``omega_c/omega_1 >=`` this.
    condition_II_max : float
        Condition II (Eqs. 46-47 within tolerance) holds for ``omega_c/omega_1 <=`` this.
    printed_I_min : float
        0.5 (Sec. 4.3.1).
    printed_II_max : float
        ``2 sqrt(K)`` as printed (Sec. 4.3.1).
    three_real_roots : tuple
        ``(lo, hi)``: interval of ``omega_c/omega_1`` with three real roots (no
        oscillatory quadratic), or ``None``.
    eq48_intervals : list
        Intervals of ``omega_c/omega_1`` where Eq. (48)'s ``zeta_beta`` is within tolerance.
    scan : tuple
        ``(lo, hi)`` scanned range of ``omega_c/omega_1``.
    """

    K: float
    tolerance: float
    condition_I_min: float
    condition_II_max: float
    printed_I_min: float
    printed_II_max: float
    three_real_roots: tuple | None
    eq48_intervals: list
    scan: tuple

    @property
    def printed_overlap(self) -> tuple:
        """The interval where the printed Conditions I and II both claim to hold."""
        return (self.printed_I_min, self.printed_II_max) if self.printed_II_max >= self.printed_I_min else None

    @json_ready
    def to_dict(self) -> dict:
        d = asdict(self)
        d["printed_overlap"] = self.printed_overlap
        return d


def condition_thresholds(K, *, tol: float = DEFAULT_TOLERANCE, scan=(1e-4, 1e4), n: int = 4001,
                         zeta_1: float = 0.0) -> ConditionThresholds:
    """The ``omega_c/omega_1`` thresholds of Conditions I and II that the exact roots support.

    ``omega_c/omega_1`` is scanned on a log grid; Condition I must hold up to the
    top of the scan and Condition II down to its bottom; each boundary (the last
    change of the verdict coming from that end) is refined by bisection.

    Parameters
    ----------
    K : float
        ``K_h1/K_m1`` [-].
    tol : float
        Relative tolerance [-].
    scan : (float, float)
        Range of ``omega_c/omega_1`` scanned [-].
    zeta_1 : float
        0 for the cubic Eq. (35) (default) [-].

    Returns
    -------
    ConditionThresholds
    """
    K = float(K)
    if not (K > 0 and np.isfinite(K)):
        raise ReliefValveError(f"K_h1/K_m1: value {K!r} must be positive and finite")
    R = np.logspace(np.log10(scan[0]), np.log10(scan[1]), n)
    okI = _holds(R, K, tol, "I", zeta_1)
    okII = _holds(R, K, tol, "II", zeta_1)
    fI = lambda x: bool(_holds(np.array([x]), K, tol, "I", zeta_1)[0])  # noqa: E731
    fII = lambda x: bool(_holds(np.array([x]), K, tol, "II", zeta_1)[0])  # noqa: E731
    if okI[-1]:
        bad = np.nonzero(~okI)[0]
        thr_I = float(R[0]) if bad.size == 0 else _bisect_boundary(fI, R[bad[-1]], R[bad[-1] + 1])
    else:
        thr_I = np.inf
    if okII[0]:
        bad = np.nonzero(~okII)[0]
        thr_II = float(R[-1]) if bad.size == 0 else _bisect_boundary(fII, R[bad[0] - 1], R[bad[0]])
    else:
        thr_II = 0.0
    _, _, _, osc, _ = normalised_roots(R, K, zeta_1)
    three = np.nonzero(~osc)[0]
    if three.size:
        fosc = lambda x: bool(normalised_roots(np.array([x]), K, zeta_1)[3][0])  # noqa: E731
        lo = _bisect_boundary(fosc, R[three[0] - 1], R[three[0]]) if three[0] > 0 else float(R[0])
        hi = _bisect_boundary(fosc, R[three[-1]], R[three[-1] + 1]) if three[-1] < n - 1 else float(R[-1])
        three_real = (lo, hi)
    else:
        three_real = None
    e48 = condition_errors(R, K, zeta_1)["II"]["zeta_beta"]
    eq48 = [(float(a), float(b)) for a, b in _intervals(R, np.abs(np.nan_to_num(e48, nan=np.inf)) <= tol)]
    return ConditionThresholds(K, float(tol), float(thr_I), float(thr_II), float(CONDITION_I_PRINTED),
                               float(2 * np.sqrt(K)), three_real, eq48, (float(scan[0]), float(scan[1])))


@dataclass(frozen=True)
class Classification:
    """Condition I / II / neither of one design, from the exact roots.

    Attributes
    ----------
    ratio : float
        ``omega_c/omega_1`` [-].
    K : float
        ``K_h1/K_m1`` [-].
    condition : str
        ``"I"``, ``"II"`` or ``"neither"`` (from the exact roots, see :func:`classify`).
    printed : list of str
        The printed Conditions whose inequality the ratio satisfies (may be both).
    roots : NormalisationRoots
    errors : dict
        Relative errors of Eqs. (42)-(44) and (46)-(48) (see :func:`condition_errors`).
    thresholds : ConditionThresholds
    """

    ratio: float
    K: float
    condition: str
    printed: list
    roots: NormalisationRoots
    errors: dict
    thresholds: ConditionThresholds

    @json_ready
    def to_dict(self) -> dict:
        return {"omega_c_over_omega_1": self.ratio, "K_h1_over_K_m1": self.K, "condition": self.condition,
                "printed_conditions_satisfied": list(self.printed),
                "roots": self.roots.to_dict(),
                "errors": {c: {k: float(v) for k, v in e.items()} for c, e in self.errors.items()},
                "thresholds": self.thresholds.to_dict()}


def classify(params=None, *, flow=None, tol: float = DEFAULT_TOLERANCE,
             op: OperatingPoint | None = None) -> Classification:
    """Classify a design into Condition I, Condition II or neither from the exact roots of Eq. (35).

    Condition I holds where Eqs. (42)-(44) are all within ``tol`` of the exact
    ``omega_alpha``, ``omega_beta``, ``zeta_beta``; Condition II where Eqs. (46)-(47)
    are (Eq. 48 is reported, not required: see the module docstring).

    Parameters
    ----------
    params : ValveParameters, optional
        One parameter set, default Table 3.
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    tol : float
        Relative tolerance [-], default 10 %.
    op : OperatingPoint, optional
        Precomputed operating point (``flow`` is then ignored).

    Returns
    -------
    Classification
    """
    if not (np.isfinite(tol) and tol >= 0):
        raise ReliefValveError(f"tol: {tol!r} must be a relative tolerance >= 0 (e.g. 0.1 for 10 %)")
    roots = normalisation_roots(params, flow=flow, op=op)
    if np.ndim(roots.ratio):
        raise ReliefValveError("classify() takes one parameter set and one flow; use condition_errors() for batches")
    R, K = float(roots.ratio), float(roots.K)
    okI = bool(_holds(np.array([R]), K, tol, "I")[0])
    okII = bool(_holds(np.array([R]), K, tol, "II")[0])
    cond = "I" if okI else ("II" if okII else "neither")
    if okI and okII:  # cannot happen for K > 0 at 10 %, kept for completeness
        cond = "I and II"
    printed = [c for c, ok in (("I", R >= CONDITION_I_PRINTED), ("II", R <= 2 * np.sqrt(K))) if ok]
    errs = {c: {k: float(np.asarray(v).ravel()[0]) for k, v in e.items()}
            for c, e in condition_errors(np.array([R]), K).items()}
    return Classification(R, K, cond, printed, roots, errs, condition_thresholds(K, tol=tol))


@dataclass(frozen=True)
class DR2Ranges:
    """Ranges of the orifice diameter ``d_r2`` for Conditions I and II.

    Attributes
    ----------
    condition_I_min : float
        Condition I holds for ``d_r2 >=`` this [m].
    condition_II_max : float
        Condition II holds for ``d_r2 <=`` this [m].
    printed_I_min : float
        ``d_r2`` at the printed Condition I threshold ``omega_c/omega_1 = 0.5`` [m].
    printed_II_max : float
        ``d_r2`` at the printed Condition II threshold ``2 sqrt(K_h1/K_m1)`` [m].

        Each of these four is NaN when no ``d_r2`` of the search bracket reaches its threshold of
        ``omega_c/omega_1`` (e.g. Condition II for a small ``K``, where :attr:`thresholds` gives the
        threshold 0); ``to_dict`` gives None there.
    three_real_roots : tuple or None
        ``d_r2`` interval with three real roots [m]; None when there is none.
    thresholds : ConditionThresholds
    """

    condition_I_min: float
    condition_II_max: float
    printed_I_min: float
    printed_II_max: float
    three_real_roots: tuple | None
    thresholds: ConditionThresholds

    @json_ready
    def to_dict(self) -> dict:
        d = {k: getattr(self, k) for k in ("condition_I_min", "condition_II_max", "printed_I_min",
                                           "printed_II_max", "three_real_roots")}
        d["thresholds"] = self.thresholds.to_dict()
        return d


def _ratio_of_dr2(params, flow, d):
    b = ValveParameters.batch(params, d_r2=np.atleast_1d(d))
    c = coefficients(b, flow=flow)
    return np.asarray(c["omega_c"]) / np.asarray(c["omega_1"]), float(np.asarray(c["K_h1"] / c["K_m1"]).ravel()[0])


def dr2_ranges(params=None, *, flow=None, tol: float = DEFAULT_TOLERANCE,
               bracket=DR2_BRACKET) -> DR2Ranges:
    """The ``d_r2`` ranges of Conditions I and II, from the exact roots.

    Each threshold on ``omega_c/omega_1`` (:func:`condition_thresholds`) is turned
    into a diameter by bisection on ``d_r2`` (``omega_c/omega_1`` increases
    monotonically with ``d_r2``; every trial point gets its own operating point).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (its ``d_r2`` is ignored).
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    tol : float
        Relative tolerance [-].
    bracket : (float, float)
        Search interval of ``d_r2`` [m].
    """
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    _, K = _ratio_of_dr2(p, flow, p.d_r2)
    th = condition_thresholds(K, tol=tol)

    targets = [th.condition_I_min, th.condition_II_max, th.printed_I_min, th.printed_II_max]
    if th.three_real_roots is not None:
        targets += list(th.three_real_roots)
    sol = _solve_dr2(p, flow, np.array(targets, dtype=float), bracket)
    three = None if th.three_real_roots is None else (float(sol[4]), float(sol[5]))
    return DR2Ranges(float(sol[0]), float(sol[1]), float(sol[2]), float(sol[3]), three, th)


def _solve_dr2(p, flow, targets, bracket, n=60):
    """``d_r2`` [m] with ``omega_c/omega_1 = target``, vectorised bisection in ``log d_r2``
    (NaN for a target outside the bracket or not finite)."""
    ok = np.isfinite(targets) & (targets > 0)
    lo = np.full(targets.shape, np.log(bracket[0]))
    hi = np.full(targets.shape, np.log(bracket[1]))
    r_ends = _ratio_of_dr2(p, flow, np.array(bracket, dtype=float))[0]
    ok &= (r_ends[0] <= targets) & (targets <= r_ends[1])
    t = np.where(ok, targets, 1.0)
    # the ratio is below the target at the lower end of the bracket
    lo, hi = lti.bisect(lambda u: _ratio_of_dr2(p, flow, np.exp(u))[0] < t, lo, hi, n=n, at_lo=True)
    return np.where(ok, np.exp(0.5 * (lo + hi)), np.nan)


def dr2_for_ratio(params=None, *, ratio, flow=None, bracket=DR2_BRACKET) -> np.ndarray:
    """Orifice diameters ``d_r2`` [m] at which ``omega_c/omega_1`` takes the given values.

    Vectorised bisection in ``log d_r2`` (``omega_c/omega_1`` increases with ``d_r2``;
    every trial diameter gets its own operating point).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (its ``d_r2`` is ignored).
    ratio : float or array_like
        Target values of ``omega_c/omega_1`` [-].
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    bracket : (float, float)
        Search interval of ``d_r2`` [m].

    Returns
    -------
    ndarray
        ``d_r2`` [m], the shape of ``ratio`` (at least 1-D); NaN for a ratio outside the
        bracket or not finite.

    Examples
    --------
    >>> import numpy as np
    >>> d = dr2_for_ratio(ratio=float(normalisation_roots().ratio))
    >>> bool(np.isclose(d[0], 0.8e-3, rtol=1e-9))
    True
    """
    p = resolve_params(params)
    targets = np.atleast_1d(np.asarray(ratio, dtype=float))
    return _solve_dr2(p, resolve_flow(p, flow), targets, tuple(map(float, bracket)))


# -- normalisation curves (Figs. 9, 10) -------------------------------------------------------------------

@dataclass
class NormalisationCurves:
    """The curves of Eqs. (40) and (41) for one ``K = K_h1/K_m1`` with the exact roots overlaid.

    Attributes
    ----------
    K : float
    r, eq40_ratio : ndarray
        ``omega_alpha/omega_10`` and ``omega_c/omega_1`` along Eq. (40) [-].
    q, eq41_ratio : ndarray
        ``omega_beta/omega_h1`` and ``omega_c/omega_1`` along Eq. (41) [-].
    exact_ratio : ndarray
        ``omega_c/omega_1`` of the exact-root points [-] (a sweep).
    exact_r : ndarray
        Every real root of the cubic as ``|root|/omega_c``, shape ``(len(exact_ratio), 3)``
        (NaN for complex roots): each lies on Eq. (40).
    exact_q : ndarray
        ``omega_beta/omega_h1`` for each choice of the real root, same shape (NaN where none).
    design : dict
        The design point(s): ``{label: (omega_c/omega_1, omega_alpha/omega_c, omega_beta/omega_h1)}``.
    thresholds : ConditionThresholds
    """

    K: float
    r: np.ndarray
    eq40_ratio: np.ndarray
    q: np.ndarray
    eq41_ratio: np.ndarray
    exact_ratio: np.ndarray
    exact_r: np.ndarray
    exact_q: np.ndarray
    design: dict
    thresholds: ConditionThresholds

    def plot(self, ax=None, *, which: str = "alpha"):
        """Fig. 9 (``which="alpha"``, Eq. 40) or Fig. 10 (``which="beta"``, Eq. 41) with the exact
        roots (see :func:`reliefvalve_lti.plotting.frequency.plot_normalisation`); returns what it drew."""
        if which not in ("alpha", "beta"):
            raise ReliefValveError(f"which: {which!r} is not 'alpha' or 'beta'")
        from .plotting.frequency import plot_normalisation
        return plot_normalisation(self, which, ax=ax)

    @json_ready
    def to_dict(self) -> dict:
        f = lambda a: np.where(np.isfinite(a), a, np.nan).tolist()  # noqa: E731
        return {"K": self.K, "r": f(self.r), "eq40_ratio": f(self.eq40_ratio), "q": f(self.q),
                "eq41_ratio": f(self.eq41_ratio), "exact_ratio": f(self.exact_ratio), "exact_r": f(self.exact_r),
                "exact_q": f(self.exact_q), "design": {k: list(v) for k, v in self.design.items()},
                "thresholds": self.thresholds.to_dict()}


def normalisation_curves(params=None, *, flow=None, n: int = 800, ratios=None,
                         tol: float = DEFAULT_TOLERANCE, designs: dict | None = None) -> NormalisationCurves:
    """Data of Figs. 9 and 10 for the actual ``K_h1/K_m1``.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (sets ``K``; its own point is the design point).
    flow : float, optional
        Flow [m^3/s], default the operating flow.
    n : int
        Points along each curve.
    ratios : array_like, optional
        ``omega_c/omega_1`` values of the exact-root sweep; default 60 log-spaced
        from 1e-2 to 1e2 plus 5 inside the three-real-root band [-].
    designs : dict, optional
        Extra design points ``{label: ValveParameters}`` to mark.
    """
    if not (isinstance(n, (int, float, np.integer, np.floating)) and float(n).is_integer() and n >= 2):
        raise ReliefValveError(f"n: {n!r} must be a whole number of points, at least 2")
    p = resolve_params(params)
    flow = resolve_flow(p, flow)
    base = normalisation_roots(p, flow=flow)
    K = float(base.K)
    lo = K / (K + 1)
    r = np.logspace(np.log10(lo), np.log10(K), n + 2)[1:-1]
    r = np.concatenate([[lo], r])
    qlo, qhi = 1 / np.sqrt(K), np.sqrt((K + 1) / K)
    q = np.logspace(np.log10(qlo), np.log10(qhi), n + 2)[1:-1]
    q = np.concatenate([q, [qhi]])
    if ratios is None:
        R = np.logspace(-2, 2, 60)
        th0 = condition_thresholds(K, tol=tol)
        if th0.three_real_roots:   # resolve the three-real-root band too
            lo3, hi3 = th0.three_real_roots
            R = np.unique(np.concatenate([R, np.linspace(lo3, hi3, 7)[1:-1]]))
    else:
        R = np.asarray(ratios, dtype=float)
    _, _, _, _, roots = normalised_roots(R, K)
    real = np.abs(roots.imag) <= 1e-10 * np.max(np.abs(roots), axis=-1, keepdims=True)
    exact_r = np.where(real, np.abs(roots.real) / R[:, None], np.nan)
    # omega_beta^2 = omega_7 omega_1^2 / omega_alpha (Eq. 37) for each real root; q^2 = omega_beta^2 / (K omega_1^2)
    with np.errstate(invalid="ignore", divide="ignore"):
        exact_q = np.sqrt(K * R[:, None] / np.where(real, np.abs(roots.real), np.nan) / K)
    pts = {"this design": p}
    pts.update(designs or {})
    design = {}
    for label, dp in pts.items():
        nr = normalisation_roots(dp, flow=flow)
        design[label] = (float(nr.ratio), float(nr.omega_alpha / nr.omega_c), float(nr.omega_beta / nr.omega_h1))
    return NormalisationCurves(K, r, eq40(r, K), q, eq41(q, K), R, exact_r, exact_q, design,
                               condition_thresholds(K, tol=tol))
