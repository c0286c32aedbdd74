"""Symbolic layer (sympy): linearisation, Table 1, the reconstructed Table 2, loops.

Everything numeric in the toolkit that depends on the linearised coefficients comes
from the expressions derived here, through :func:`numeric` (the one ``lambdify``
place), which evaluates them over arrays of parameter sets and operating points.
The tuples of expressions the toolkit evaluates at run time (:func:`numeric_groups`)
are lambdified once and their source written to
:mod:`reliefvalve_lti.generated_expressions` by ``python -m reliefvalve_lti.symbolic --write``,
so that no command except those that show symbolic expressions imports sympy; a test
regenerates that module and compares the source.

Derivation
----------
* Table 1 (``K_A ... K_G, G_r``) is obtained by differentiating the flow laws
  (Eqs. 3, 4, 6, 7) and the steady flow forces (Eqs. 2, 5) at the operating point
  ``(p_sx, p_cx, x_x, y_x)``; ``K_D`` and ``K_G`` are the mixed second derivatives
  of the flow forces ``F_s1 = K_D y p_s`` and ``F_s2 = K_G x p_c``.
* The loop transfer functions are solved from the linearised Eqs. (19)-(27) in the
  Laplace domain (see :func:`loop_transfer_functions`); Table 2 (missing from the
  text) is reconstructed by matching them to the factored forms printed as
  Eqs. (28)-(34) and (40)-(41); :func:`table2_entries` says which equation is the evidence
  for each symbol.
* The full coupled state matrices of both variants (:func:`state_matrices`).
"""
from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np
import sympy as sp

__all__ = ["S", "flow_laws", "table1", "table1_printed", "table2", "table2_entries", "damping",
           "loop_transfer_functions", "paper_loop_forms", "state_matrices", "numeric",
           "coefficient_expressions", "table2_markdown", "table2_latex", "normalisation_equations",
           "PARAM_SYMBOLS", "OP_SYMBOLS", "numeric_groups", "generated_source", "GENERATED_MODULE"]

_PARAM_NAMES = ("m_1 m_2 k_1 k_2 x_0 y_0 d_1 d_2 alpha beta A_m A_p d_r1 C_r1 delta_1 delta_2 "
                "V_A V_B V_C C_d1 C_d2 C_v1 C_v2 E rho mu l_1 l_2 d_r2 l_r2").split()


class _Symbols:
    """The paper's symbols (all positive reals)."""

    def __init__(self):
        for n in _PARAM_NAMES + ["A_1", "A_2", "p_sx", "p_cx", "x_x", "y_x"]:
            setattr(self, n, sp.Symbol(n, positive=True))
        # state variables of the nonlinear model and the Laplace variable
        self.p_s, self.p_b, self.p_c = sp.symbols("p_s p_b p_c", positive=True)
        self.x, self.y = sp.symbols("x y", positive=True)
        self.s = sp.Symbol("s")


S = _Symbols()
PARAM_SYMBOLS = tuple(getattr(S, n) for n in _PARAM_NAMES)
OP_SYMBOLS = (S.p_sx, S.p_cx, S.x_x, S.y_x)
_AREAS = {S.A_1: sp.pi * S.d_1 ** 2 / 4, S.A_2: sp.pi * S.d_2 ** 2 / 4}  # inferred seat areas


def flow_laws() -> dict:
    """Flow laws and flow forces of Eqs. (2)-(7) as functions of the state symbols."""
    Q_y = S.C_d1 * sp.pi * S.d_1 * sp.sin(S.alpha) * S.y * sp.sqrt(2 * S.p_s / S.rho)      # Eq. (3)
    Q_r1 = S.C_r1 * sp.pi * S.d_r1 ** 2 / 4 * sp.sqrt(2 * (S.p_s - S.p_c) / S.rho)        # Eq. (4)
    Q_r2 = sp.pi * S.d_r2 ** 4 / (128 * S.mu * S.l_r2) * (S.p_b - S.p_c)                   # Eq. (6)
    Q_x = S.C_d2 * sp.pi * S.d_2 * sp.sin(S.beta) * S.x * sp.sqrt(2 * S.p_c / S.rho)       # Eq. (7)
    F_s1 = S.C_d1 * S.C_v1 * sp.pi * S.d_1 * sp.sin(2 * S.alpha) * S.y * S.p_s             # Eq. (2)
    F_s2 = S.C_d2 * S.C_v2 * sp.pi * S.d_2 * sp.sin(2 * S.beta) * S.x * S.p_c              # Eq. (5), p_c
    return dict(Q_y=Q_y, Q_r1=Q_r1, Q_r2=Q_r2, Q_x=Q_x, F_s1=F_s1, F_s2=F_s2)


def _at_op(expr):
    return expr.subs({S.p_s: S.p_sx, S.p_c: S.p_cx, S.p_b: S.p_cx, S.x: S.x_x, S.y: S.y_x})


@functools.lru_cache(maxsize=None)
def table1() -> dict:
    """Table 1 derived by differentiation at the operating point (Eqs. 19-22, 24, 27)."""
    f = flow_laws()
    out = {
        "K_A": sp.diff(f["Q_y"], S.p_s),              # Eq. (19)
        "K_B": sp.diff(f["Q_y"], S.y),                # Eq. (19)
        "K_C": sp.diff(f["Q_r1"], S.p_s),             # Eq. (20)
        "K_D": sp.diff(f["F_s1"], S.y, S.p_s),        # Eq. (24)
        "K_E": sp.diff(f["Q_x"], S.p_c),              # Eq. (22)
        "K_F": sp.diff(f["Q_x"], S.x),                # Eq. (22)
        "K_G": sp.diff(f["F_s2"], S.x, S.p_c),        # Eq. (27)
        "G_r": sp.diff(f["Q_r2"], S.p_b),             # Eq. (21)
    }
    return {k: sp.simplify(_at_op(v)) for k, v in out.items()}


def table1_printed() -> dict:
    """Table 1 as printed in the paper (used only to test the derivation against it).

    ``G_r`` is printed as ``pi d_r^2 / (128 mu l_2)``; Eq. (6) gives
    ``pi d_r2^4 / (128 mu l_r2)`` (misprint: exponent 2 for 4 and ``l_2`` for ``l_r2``).
    """
    d_r = S.d_r2
    return {
        "K_A": S.C_d1 * sp.pi * S.d_1 * sp.sin(S.alpha) * S.y_x * sp.sqrt(1 / (2 * S.rho * S.p_sx)),
        "K_B": S.C_d1 * sp.pi * S.d_1 * sp.sin(S.alpha) * sp.sqrt(2 * S.p_sx / S.rho),
        "K_C": sp.pi * S.d_r1 ** 2 / 4 * S.C_r1 * sp.sqrt(1 / (2 * S.rho * (S.p_sx - S.p_cx))),
        "K_D": S.C_d1 * S.C_v1 * sp.pi * S.d_1 * sp.sin(2 * S.alpha),
        "K_E": S.C_d2 * sp.pi * S.d_2 * S.x_x * sp.sin(S.beta) * sp.sqrt(1 / (2 * S.rho * S.p_cx)),
        "K_F": S.C_d2 * sp.pi * S.d_2 * sp.sin(S.beta) * sp.sqrt(2 * S.p_cx / S.rho),
        "K_G": S.C_d2 * S.C_v2 * sp.pi * S.d_2 * sp.sin(2 * S.beta),
        "G_r": sp.pi * d_r ** 2 / (128 * S.mu * S.l_2),
    }


@functools.lru_cache(maxsize=None)
def damping() -> dict:
    """Viscous damping coefficients at the operating point, Eqs. (10)-(12), (16)-(18) [N s/m]."""
    f_m1 = S.mu * S.A_m / S.delta_1                                                        # Eq. (11)
    f_t1 = S.C_d1 * sp.pi * S.d_1 * S.l_1 * sp.sin(S.alpha) * sp.sqrt(2 * S.rho * S.p_sx)   # Eq. (12)
    f_m2 = S.mu * S.A_p / S.delta_2                                                        # Eq. (17)
    f_t2 = S.C_d2 * sp.pi * S.d_2 * S.l_2 * sp.sin(S.beta) * sp.sqrt(2 * S.rho * S.p_cx)    # Eq. (18)
    return {"f_m1": f_m1, "f_t1": f_t1, "f_1": f_m1 + f_t1,                                # Eq. (10)
            "f_m2": f_m2, "f_t2": f_t2, "f_2": f_m2 + f_t2}                                # Eq. (16)


@dataclass(frozen=True)
class Table2Entry:
    """One reconstructed symbol of the missing Table 2.

    ``display`` is written with the Table 1 coefficients (``K_A``...), ``K_m1``,
    ``K_m2``, ``K_h1``, ``f_1``, ``f_2`` as symbols, the way the paper writes them;
    ``expr`` is the same quantity fully in parameters and operating point."""

    symbol: str
    display: sp.Expr
    expr: sp.Expr
    unit: str
    meaning: str
    evidence: str


@functools.lru_cache(maxsize=None)
def table2() -> dict:
    """The reconstructed Table 2 (and the other derived symbols of Sec. 4) as sympy expressions.

    Keys are the names used in JSON output: ``K_m1 K_m2 K_h1 omega_1 ... omega_10 omega_4c
    zeta_1 zeta_2 omega_a omega_c omega_h1``.
    """
    return {k: e.expr for k, e in _table2_entries().items()}


@functools.lru_cache(maxsize=None)
def _table2_entries() -> dict:
    c = _coefficient_symbols()
    K_A, K_B, K_C, K_D, K_E, K_F, K_G, G_r, f_1, f_2 = c.values()
    K_m1s, K_m2s, K_h1s = sp.symbols("K_m1 K_m2 K_h1", positive=True)
    K_m1 = S.k_1 + K_D * S.p_sx
    K_m2 = S.k_2 + K_G * S.p_cx
    K_h1 = S.E * S.A_1 ** 2 / S.V_B
    w_c = G_r * K_m1s / S.A_1 ** 2
    rows = [
        ("K_m1", K_m1, "N/m", "equivalent mechanical stiffness of the main valve (spring + flow force)",
         "text after Eq. (33): K_m1 = k_1 + K_D p_sx"),
        ("K_m2", K_m2, "N/m", "equivalent mechanical stiffness of the pilot valve (spring + flow force)",
         "text after Eq. (28): K_m2 = k_2 + K_G p_cx (the text says 'main valve': misprint)"),
        ("K_h1", K_h1, "N/m", "hydraulic spring stiffness of the oil in chamber B acting on A_1",
         "text after Eq. (41)"),
        ("omega_1", sp.sqrt(K_m1s / S.m_1), "rad/s", "natural frequency of the main poppet mass-spring system",
         "Eq. (32): the quadratic s^2/omega_1^2 + 2 zeta_1 s/omega_1 + 1 is m_1 s^2 + f_1 s + K_m1 over K_m1"),
        ("zeta_1", f_1 / (2 * sp.sqrt(K_m1s * S.m_1)), "-", "damping ratio of the main poppet",
         "Eq. (32), same quadratic"),
        ("omega_2", sp.sqrt(K_m2s / S.m_2), "rad/s", "natural frequency of the pilot poppet mass-spring system",
         "Eq. (28): the quadratic is m_2 s^2 + f_2 s + K_m2 over K_m2"),
        ("zeta_2", f_2 / (2 * sp.sqrt(K_m2s * S.m_2)), "-", "damping ratio of the pilot poppet",
         "Eq. (28), same quadratic"),
        ("omega_3", S.E * (K_A + K_C) / S.V_A, "rad/s", "break frequency of chamber A (capacitance V_A/E against K_A + K_C)",
         "Eq. (32): the factor 1/((K_A + K_C)(s/omega_3 + 1)) is chamber A's impedance"),
        ("omega_4", S.E * (K_C + K_E) / S.V_C, "rad/s", "break frequency of chamber C (capacitance V_C/E against K_C + K_E)",
         "Eq. (28): (s/omega_4 + 1)(s/omega_7 + 1) + s/(omega_9 (K_C + K_E)) is chamber C with chamber B behind R2"),
        ("omega_5", K_B / S.A_1, "rad/s", "break frequency of the main port flow K_B y against the displacement flow A_1 s y",
         "Eq. (32): numerator factor (s/omega_5 + 1)"),
        ("omega_6", K_F / S.A_2, "rad/s", "break frequency of the pilot port flow K_F x against the displacement flow A_2 s x",
         "Eq. (28): numerator factor (s/omega_6 + 1)"),
        ("omega_7", S.E * G_r / S.V_B, "rad/s", "break frequency of orifice R2 with chamber B (V_B/E against G_r)",
         "Eq. (29): (s/omega_7 + 1) + s/(omega_9 (K_C + K_E)) is written [V_B/(E G_r) + V_B/(E (K_C + K_E))] s + 1"),
        ("omega_8", S.E * (K_C + K_E + G_r) / S.V_C, "rad/s",
         "break frequency of chamber C in the original valve's block diagram, where R2 adds G_r to the conductance",
         "inferred: no surviving equation uses omega_8; it is the remaining first-order element of chamber C in Fig. 5"),
        ("omega_9", S.E / S.V_B, "Pa/m^3", "stiffness of chamber B per unit volume, E/V_B (not a frequency: s/(omega_9 (K_C+K_E)) is dimensionless)",
         "Eq. (29): s/(omega_9 (K_C + K_E)) = V_B s/(E (K_C + K_E))"),
        ("omega_10", w_c, "rad/s", "normalising frequency of Eq. (40); equals omega_c",
         "Eq. (40) follows from Eqs. (37)-(39) exactly when omega_10 = omega_c (symbolic test)"),
        ("omega_4c", S.E * (K_C + K_E) / (S.V_B + S.V_C), "rad/s",
         "contrast valve: break frequency of the merged chamber B+C (volume V_B + V_C)",
         "toolkit assumption for the contrast valve; Eq. (31) writes omega_4"),
        ("omega_a", S.E * G_r * (K_C + K_E) / (S.V_B * (G_r + K_C + K_E)), "rad/s",
         "break frequency of the first-order element of R2 with chambers B and C (approximation)", "Eq. (30)"),
        ("omega_c", w_c, "rad/s", "equivalent break frequency of R2 with the main spring", "Eq. (33)"),
        ("omega_h1", sp.sqrt(K_h1s / S.m_1), "rad/s", "natural frequency of the main poppet on the liquid spring of chamber B",
         "text after Eq. (41) prints K_h1/m_1 (misprint: a square root is missing); Eq. (41) needs omega_h1^2 = K_h1/m_1"),
    ]
    full = {K_m1s: K_m1, K_m2s: K_m2, K_h1s: K_h1}
    out = {}
    for name, display, unit, meaning, evidence in rows:
        expr = _substitute_coefficients(display.subs(full))
        out[name] = Table2Entry(name, display, expr, unit, meaning, evidence)
    return out


def table2_entries() -> dict:
    """Reconstructed Table 2 entries (symbol, expression, unit, meaning, evidence)."""
    return dict(_table2_entries())


def coefficient_expressions() -> dict:
    """Every linearised coefficient: Table 1, damping f_1 f_2, and Table 2."""
    out = dict(table1())
    d = damping()
    out["f_1"], out["f_2"] = d["f_1"], d["f_2"]
    out.update(table2())
    return out


# -- linearised model ------------------------------------------------------------------

@functools.lru_cache(maxsize=None)
def loop_transfer_functions() -> dict:
    """Exact loop transfer functions solved from the linearised Eqs. (19)-(27).

    Each loop is opened where the paper's block diagram closes it; the other
    stage's coupling variable is held at its operating value (zero deviation):

    ``pilot-original`` (Eq. 28)
        pilot loop, main poppet held (y = 0, p_s = 0): ``p_c -> x`` (Eq. 27), the
        returned flow ``(K_F + A_2 s) x`` into chamber C with chamber B behind R2
        (Eqs. 21, 25, 26), back to ``p_c``.
    ``pilot-contrast`` (Eq. 31)
        the same with chambers B and C merged (volume V_B + V_C), no R2.
    ``main-original`` (Eq. 32)
        main loop, pilot chamber held (p_c = 0): ``p_s -> y`` through the poppet
        and chamber B via R2 (Eqs. 24, 25), the returned flow ``(K_B + A_1 s) y``
        into chamber A (Eq. 23), back to ``p_s``.
    ``main-contrast`` (Eq. 34, with the second factor in the denominator)
        the same with ``p_b = p_c`` held.

    Returns sympy rational functions of ``S.s`` in the coefficient symbols of Table 1.
    """
    s = S.s
    KA, KB, KC, KD, KE, KF, KG, Gr = sp.symbols("K_A K_B K_C K_D K_E K_F K_G G_r", positive=True)
    f1, f2 = sp.symbols("f_1 f_2", positive=True)
    Km1 = S.k_1 + KD * S.p_sx
    Km2 = S.k_2 + KG * S.p_cx
    E, VA, VB, VC, A1, A2 = S.E, S.V_A, S.V_B, S.V_C, S.A_1, S.A_2
    Pc, Pb, Ps, X, Y, q = sp.symbols("P_c P_b P_s X Y q")
    out = {}
    # pilot loop, original: inject flow q into chamber C (Eqs. 21, 25, 26 with y = 0, p_s = 0)
    sol = sp.solve([sp.Eq(-Gr * (Pb - Pc) - VB / E * s * Pb, 0),                       # Eq. (25)
                    sp.Eq(KC * (0 - Pc) + Gr * (Pb - Pc) - KE * Pc + q - VC / E * s * Pc, 0)],  # Eq. (26)
                   [Pb, Pc], dict=True)[0]
    Z_C = sp.simplify(sol[Pc] / q)
    H_x = (A2 - KG * S.x_x) / (S.m_2 * s ** 2 + f2 * s + Km2)                            # Eq. (27)
    out["pilot-original"] = sp.simplify(Z_C * (KF + A2 * s) * H_x)
    Z_Cc = 1 / (KC + KE + (VB + VC) / E * s)                                              # merged chamber
    out["pilot-contrast"] = sp.simplify(Z_Cc * (KF + A2 * s) * H_x)
    # main loop, original: p_c = 0 (Eqs. 23-25)
    sol = sp.solve([sp.Eq((A1 - KD * S.y_x) * Ps - A1 * Pb, (S.m_1 * s ** 2 + f1 * s + Km1) * Y),  # Eq. (24)
                    sp.Eq(A1 * s * Y - Gr * Pb - VB / E * s * Pb, 0)],                          # Eq. (25)
                   [Y, Pb], dict=True)[0]
    H_y = sp.simplify(sol[Y] / Ps)
    Z_A = 1 / (KA + KC + VA / E * s)                                                       # Eq. (23)
    out["main-original"] = sp.simplify(Z_A * (KB + A1 * s) * H_y)
    H_yc = (A1 - KD * S.y_x) / (S.m_1 * s ** 2 + f1 * s + Km1)                             # Eq. (24), p_b = 0
    out["main-contrast"] = sp.simplify(Z_A * (KB + A1 * s) * H_yc)
    return out


def _coefficient_symbols():
    return dict(zip("K_A K_B K_C K_D K_E K_F K_G G_r f_1 f_2".split(),
                    sp.symbols("K_A K_B K_C K_D K_E K_F K_G G_r f_1 f_2", positive=True)))


def paper_loop_forms() -> dict:
    """The factored forms printed as Eqs. (28), (31), (32) and (34) (denominator corrected),
    written with the reconstructed Table 2 in the Table 1 coefficient symbols.
    Used to prove the reconstruction: each equals :func:`loop_transfer_functions`.
    """
    s = S.s
    c = _coefficient_symbols()
    KA, KB, KC, KD, KE, KF, KG, Gr, f1, f2 = c.values()
    E, VA, VB, VC, A1, A2 = S.E, S.V_A, S.V_B, S.V_C, S.A_1, S.A_2
    Km1 = S.k_1 + KD * S.p_sx
    Km2 = S.k_2 + KG * S.p_cx
    w1, z1 = sp.sqrt(Km1 / S.m_1), f1 / (2 * sp.sqrt(Km1 * S.m_1))
    w2, z2 = sp.sqrt(Km2 / S.m_2), f2 / (2 * sp.sqrt(Km2 * S.m_2))
    w3, w4, w5, w6, w7, w9 = E * (KA + KC) / VA, E * (KC + KE) / VC, KB / A1, KF / A2, E * Gr / VB, E / VB
    w4c = E * (KC + KE) / (VB + VC)
    wc = Gr * Km1 / A1 ** 2                                                               # Eq. (33)
    q1 = s ** 2 / w1 ** 2 + 2 * z1 * s / w1 + 1
    q2 = s ** 2 / w2 ** 2 + 2 * z2 * s / w2 + 1
    pilot_o = (1 / (KC + KE)) / ((s / w4 + 1) * (s / w7 + 1) + s / (w9 * (KC + KE))) * \
        (KF * (A2 - KG * S.x_x) / Km2 * (s / w6 + 1) * (s / w7 + 1)) / q2                  # Eq. (28)
    pilot_c = KF * (A2 - KG * S.x_x) / (Km2 * (KC + KE)) * (s / w6 + 1) / ((s / w4c + 1) * q2)  # Eq. (31)
    main_o = KB * (A1 - KD * S.y_x) / (Km1 * (KA + KC)) * (s / w5 + 1) * (s / w7 + 1) / \
        ((s / w3 + 1) * (q1 * (s / w7 + 1) + s / wc))                                     # Eq. (32)
    main_c = KB * (A1 - KD * S.y_x) / (Km1 * (KA + KC)) * (s / w5 + 1) / ((s / w3 + 1) * q1)  # Eq. (34) corrected
    return {"pilot-original": pilot_o, "pilot-contrast": pilot_c, "main-original": main_o,
            "main-contrast": main_c}


def _substitute_coefficients(expr):
    """Replace the Table 1 / damping symbols by their derived expressions."""
    c = _coefficient_symbols()
    derived = dict(table1())
    d = damping()
    derived["f_1"], derived["f_2"] = d["f_1"], d["f_2"]
    return expr.subs({sym: derived[name] for name, sym in c.items()})


@functools.lru_cache(maxsize=None)
def loop_polynomials() -> dict:
    """Numerator and denominator coefficient lists (descending powers of s) of each exact loop,
    in terms of parameters and operating point."""
    out = {}
    for name, tf in loop_transfer_functions().items():
        num, den = sp.fraction(sp.together(tf))
        pn = sp.Poly(sp.expand(num), S.s)
        pd = sp.Poly(sp.expand(den), S.s)
        lead = pd.all_coeffs()[0]
        out[name] = ([_substitute_coefficients(c / lead) for c in pn.all_coeffs()],
                     [_substitute_coefficients(c / lead) for c in pd.all_coeffs()])
    return out


@functools.lru_cache(maxsize=None)
def state_matrices(model: str = "original"):
    """State-space matrices (A, B, C, D) of the linearised Eqs. (19)-(27) as sympy matrices.

    States, original: ``p_s, p_b, p_c, y, dy/dt, x, dx/dt``; contrast: ``p_s, p_c, y,
    dy/dt, x, dx/dt`` (chambers B and C merged, volume ``V_B + V_C``).  Input
    ``Q_p - Q_L``.  Outputs ``p_s, p_b, p_c, y, x`` (contrast: ``p_s, p_c, y, x``).
    """
    c = _coefficient_symbols()
    KA, KB, KC, KD, KE, KF, KG, Gr, f1, f2 = c.values()
    E, VA, VB, VC, A1, A2 = S.E, S.V_A, S.V_B, S.V_C, S.A_1, S.A_2
    Km1 = S.k_1 + KD * S.p_sx
    Km2 = S.k_2 + KG * S.p_cx
    if model == "original":
        ps, pb, pc, y, vy, x, vx = sp.symbols("ps pb pc y vy x vx")
        q = sp.Symbol("q")
        states = [ps, pb, pc, y, vy, x, vx]
        rhs = [
            E / VA * (q - (KA * ps + KB * y) - KC * (ps - pc) - A1 * vy),                # Eqs. (19), (20), (23)
            E / VB * (A1 * vy - Gr * (pb - pc)),                                           # Eqs. (21), (25)
            E / VC * (KC * (ps - pc) + Gr * (pb - pc) - (KE * pc + KF * x) - A2 * vx),     # Eqs. (20)-(22), (26)
            vy,
            ((A1 - KD * S.y_x) * ps - A1 * pb - Km1 * y - f1 * vy) / S.m_1,                # Eq. (24)
            vx,
            ((A2 - KG * S.x_x) * pc - Km2 * x - f2 * vx) / S.m_2,                          # Eq. (27)
        ]
        outputs = [ps, pb, pc, y, x]
    elif model == "contrast":
        ps, pc, y, vy, x, vx = sp.symbols("ps pc y vy x vx")
        q = sp.Symbol("q")
        states = [ps, pc, y, vy, x, vx]
        rhs = [
            E / VA * (q - (KA * ps + KB * y) - KC * (ps - pc) - A1 * vy),                # Eq. (23)
            E / (VB + VC) * (KC * (ps - pc) + A1 * vy - (KE * pc + KF * x) - A2 * vx),     # merged B+C
            vy,
            ((A1 - KD * S.y_x) * ps - A1 * pc - Km1 * y - f1 * vy) / S.m_1,                # Eq. (24), p_b = p_c
            vx,
            ((A2 - KG * S.x_x) * pc - Km2 * x - f2 * vx) / S.m_2,                          # Eq. (27)
        ]
        outputs = [ps, pc, y, x]
    else:
        raise ValueError(f"model: {model!r} is not 'original' or 'contrast'")
    Rv = sp.Matrix(rhs)
    A = Rv.jacobian(states)
    B = Rv.jacobian([q])
    C = sp.Matrix(outputs).jacobian(states)
    D = sp.zeros(len(outputs), 1)
    A = A.applyfunc(_substitute_coefficients)
    return A, B, C, D


# -- normalisation (Eqs. 35-41) -----------------------------------------------------------

def normalisation_equations() -> dict:
    """Eqs. (37)-(41) in normalised symbols, for the symbolic proof that (40)-(41) follow.

    Returns a dict with the symbols and the right-hand sides of Eqs. (40) and (41)
    squared, and the residual of the system (37)-(39) after eliminating
    ``omega_beta``, ``zeta_beta``.
    """
    wa, wb, zb, w1, w7, wc, K = sp.symbols("omega_alpha omega_beta zeta_beta omega_1 omega_7 omega_c K", positive=True)
    r, qb = sp.symbols("r q", positive=True)  # r = omega_alpha/omega_10, q = omega_beta/omega_h1
    eq40_sq = ((K + 1) * r - K) / (K * r ** 2 - r ** 3)                                   # Eq. (40)^2
    eq41_sq = ((K + 1) * qb ** 4 - K * qb ** 6) / (K * qb ** 2 - 1)                        # Eq. (41)^2
    e37 = sp.Eq(wa * wb ** 2, w7 * w1 ** 2)                                               # Eq. (37)
    e38 = sp.Eq(2 * zb / (wb * wa) + 1 / wb ** 2, 1 / w1 ** 2)                            # Eq. (38)
    e39 = sp.Eq(1 / wa + 2 * zb / wb, 1 / w7 + 1 / wc)                                    # Eq. (39)
    return dict(symbols=(wa, wb, zb, w1, w7, wc, K, r, qb), eq37=e37, eq38=e38, eq39=e39,
                eq40_squared=eq40_sq, eq41_squared=eq41_sq)


# -- the one lambdify place ---------------------------------------------------------------

def _prepare(expr):
    return sp.sympify(expr).subs(_AREAS)


@functools.lru_cache(maxsize=None)
def _compiled(exprs: tuple):
    args = list(PARAM_SYMBOLS) + list(OP_SYMBOLS)
    return sp.lambdify(args, [_prepare(e) for e in exprs], modules="numpy", cse=True)


def numeric(exprs, params, op) -> list:
    """Evaluate sympy expressions numerically (the toolkit's single ``lambdify`` place).

    The run-time models do not call this: they call the functions it generates for
    :func:`numeric_groups`, written out in :mod:`reliefvalve_lti.generated_expressions`.
    It serves any other expression (the printed Table 1, studies, tests).

    Parameters
    ----------
    exprs : sequence of sympy expressions
        In the parameter symbols and the operating-point symbols ``p_sx p_cx x_x y_x`` [SI].
    params : ValveParameters or ParameterBatch
        Parameter set(s) [SI]; arrays broadcast.
    op : OperatingPoint
        Operating point(s) [Pa, m], broadcast against ``params``.

    Returns
    -------
    list of ndarray
        One array (or float) per expression, broadcast over the batch.
    """
    exprs = tuple(exprs)
    f = _compiled(exprs)
    vals = [np.asarray(getattr(params, n), dtype=float) for n in _PARAM_NAMES]
    vals += [np.asarray(op.p_s, float), np.asarray(op.p_c, float), np.asarray(op.x, float), np.asarray(op.y, float)]
    return f(*vals)


# -- the run-time expressions, written out once: generated_expressions.py ----------------------

GENERATED_MODULE = "reliefvalve_lti.generated_expressions"
"""The module that :func:`generated_source` writes (``python -m reliefvalve_lti.symbolic --write``)."""

_LOOP_ORDER = ("pilot-original", "pilot-contrast", "main-original", "main-contrast")  # = loops.LOOP_NAMES


@functools.lru_cache(maxsize=None)
def _state_matrix_layout(model):
    """Non-zero entries of A and B of :func:`state_matrices` (row-major), C, and the entries' expressions."""
    A, B, C, _ = state_matrices(model)
    n = A.shape[0]
    entries = tuple((i, j) for i in range(n) for j in range(n) if A[i, j] != 0)
    b_entries = tuple((i, 0) for i in range(n) if B[i, 0] != 0)
    exprs = tuple(A[i, j] for i, j in entries) + tuple(B[i, 0] for i, _ in b_entries)
    c_rows = tuple(tuple(float(v) for v in row) for row in C.tolist())
    return (n, entries, b_entries, c_rows), exprs


@functools.lru_cache(maxsize=None)
def _loop_layout():
    """``{loop: (first index, numerator length, denominator length)}`` and the expressions of
    every loop's coefficients, concatenated in the order of ``loops.LOOP_NAMES``."""
    polys = loop_polynomials()
    exprs, index = [], {}
    for name in _LOOP_ORDER:
        num, den = polys[name]
        index[name] = (len(exprs), len(num), len(den))
        exprs += list(num) + list(den)
    return index, tuple(exprs)


def numeric_groups() -> dict:
    """Every tuple of expressions that the toolkit evaluates at run time, by name.

    Each tuple is lambdified as one function (common subexpressions shared), exactly as
    :func:`numeric` does for it, so the generated functions give the same numbers bit for bit.

    Returns
    -------
    dict
        ``{name: (expressions, description)}`` with the names ``"coefficients"``
        (:func:`coefficient_expressions`), ``"state_matrix:original"`` and
        ``"state_matrix:contrast"`` (the non-zero entries of A, then of B, of
        :func:`state_matrices`), ``"loops"`` (the coefficients of every loop of
        :func:`loop_polynomials`) and ``"loop:<name>"`` (one loop: numerator, then denominator).
    """
    out = {"coefficients": (tuple(coefficient_expressions().values()),
                            "Table 1, f_1, f_2 (Eqs. 10, 16) and the reconstructed Table 2, "
                            "in the order of COEFFICIENT_NAMES.")}
    for model in ("original", "contrast"):
        out[f"state_matrix:{model}"] = (_state_matrix_layout(model)[1],
                                        f"Non-zero entries of A, then of B, of the {model} valve's linear "
                                        f"model (Eqs. 19-27), as in STATE_MATRIX_LAYOUT[{model!r}].")
    out["loops"] = (_loop_layout()[1], "Numerator and denominator coefficients of every exact loop, as in LOOP_INDEX.")
    polys = loop_polynomials()
    for name in _LOOP_ORDER:
        num, den = polys[name]
        out[f"loop:{name}"] = (tuple(num) + tuple(den),
                               f"Numerator, then denominator coefficients of the {name} loop "
                               f"(descending powers of s).")
    return out


def _function_name(group: str) -> str:
    return group.replace(":", "_").replace("-", "_")


def _pformat(obj) -> str:
    import pprint
    return pprint.pformat(obj, width=110, compact=True, sort_dicts=False)


_GENERATED_HEADER = '''"""Numeric functions of the symbolic layer: GENERATED, do not edit.

Generated by ``python -m reliefvalve_lti.symbolic --write`` from the sympy expressions of
:mod:`reliefvalve_lti.symbolic`.  Each function is the source that the toolkit's one
``lambdify`` place (:func:`reliefvalve_lti.symbolic.numeric`) produces for one named tuple of
expressions (:func:`reliefvalve_lti.symbolic.numeric_groups`), written out once so that
evaluating the linearised model needs neither sympy nor a derivation at run time; the
numbers are the same bit for bit.  ``tests/test_symbolic.py`` regenerates this module and
compares the source: after changing an expression (or upgrading sympy), run the command above.

Arguments of every function: the parameters (:data:`PARAMETER_ARGUMENTS`, SI) and the
operating point ``p_sx, p_cx, x_x, y_x`` [Pa, Pa, m, m]; :func:`evaluate` passes them.
"""'''

_EVALUATE = '''

def evaluate(name, params, op) -> list:
    """Evaluate the function ``name`` of :data:`FUNCTIONS` over parameter sets and operating points.

    Parameters
    ----------
    name : str
        A key of :data:`FUNCTIONS`, e.g. ``"coefficients"`` or ``"state_matrix:original"`` [-].
    params : ValveParameters or ParameterBatch
        Parameter set(s) [SI]; arrays broadcast.
    op : OperatingPoint
        Operating point(s) ``p_s, p_c, x, y`` [Pa, Pa, m, m], broadcast against ``params``.

    Returns
    -------
    list
        One value (float or ndarray, SI) per expression of the group.
    """
    args = [numpy.asarray(getattr(params, n), dtype=float) for n in PARAMETER_ARGUMENTS]
    args += [numpy.asarray(op.p_s, float), numpy.asarray(op.p_c, float), numpy.asarray(op.x, float),
             numpy.asarray(op.y, float)]
    return FUNCTIONS[name](*args)
'''


def generated_source() -> str:
    """The source of :mod:`reliefvalve_lti.generated_expressions`, generated from the expressions.

    Every function body is the source of :func:`numeric`'s lambdified function for one group
    of :func:`numeric_groups`; the names it takes from numpy are imported from numpy (checked
    to be the very objects that lambdify used).

    Returns
    -------
    str
        Python source.
    """
    import ast
    import inspect
    functions, used_numpy = [], set()
    for group, (exprs, description) in numeric_groups().items():
        f = _compiled(tuple(exprs))
        head, sep, body = inspect.getsource(f).partition("\n")
        if not head.startswith("def _lambdifygenerated("):
            raise RuntimeError(f"unexpected lambdify source for {group!r}: {head[:60]!r}")
        src = head.replace("_lambdifygenerated", _function_name(group), 1) + sep + f'    """{description}"""\n' + body
        fn = ast.parse(src).body[0]
        bound = {a.arg for a in fn.args.args}
        bound |= {t.id for node in ast.walk(fn) if isinstance(node, ast.Assign) for t in node.targets
                  if isinstance(t, ast.Name)}
        free = {n.id for n in ast.walk(fn) if isinstance(n, ast.Name) and isinstance(n.ctx, ast.Load)} - bound
        for name in free:
            if f.__globals__.get(name) is not getattr(np, name, None):
                raise RuntimeError(f"lambdify source for {group!r} uses {name!r}, which is not numpy.{name}")
        used_numpy |= free
        functions.append((group, src.rstrip("\n")))
    layout = {m: _state_matrix_layout(m)[0] for m in ("original", "contrast")}
    parts = [
        _GENERATED_HEADER,
        "import numpy",
        f"from numpy import {', '.join(sorted(used_numpy))}",
        "",
        "PARAMETER_ARGUMENTS = " + _pformat(tuple(str(a) for a in PARAM_SYMBOLS)),
        '"""Parameter names in the order of the functions\' first arguments (SI)."""',
        "",
        "COEFFICIENT_NAMES = " + _pformat(tuple(coefficient_expressions())),
        '"""Names of the values of :func:`coefficients`, in order."""',
        "",
        "TABLE2_UNITS = " + _pformat({k: e.unit for k, e in _table2_entries().items()}),
        '"""SI unit of each reconstructed Table 2 symbol."""',
        "",
        "STATE_MATRIX_LAYOUT = " + _pformat(layout),
        '"""``{model: (n, A entries (i, j), B entries (i, 0), C rows)}`` of the values of ``state_matrix_<model>``."""',
        "",
        "LOOP_INDEX = " + _pformat(_loop_layout()[0]),
        '"""``{loop: (first index, numerator length, denominator length)}`` in the values of :func:`loops`."""',
        "",
    ]
    for _, src in functions:
        parts += ["", src, ""]
    parts += ["", "FUNCTIONS = {", *[f"    {g!r}: {_function_name(g)}," for g, _ in functions], "}",
              '"""Every generated function by its group name (:func:`reliefvalve_lti.symbolic.numeric_groups`)."""']
    return "\n".join(parts) + "\n" + _EVALUATE


def _generated_path() -> str:
    import os
    return os.path.join(os.path.dirname(os.path.abspath(__file__)), "generated_expressions.py")


def _main(argv=None) -> int:
    """``python -m reliefvalve_lti.symbolic --write | --check``."""
    import argparse
    import os
    ap = argparse.ArgumentParser(prog="python -m reliefvalve_lti.symbolic",
                                 description="Write (or check) reliefvalve_lti/generated_expressions.py, the "
                                             "numeric functions generated from the symbolic expressions.")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--write", action="store_true", help="regenerate the module")
    g.add_argument("--check", action="store_true", help="exit 1 if the module differs from a regeneration")
    args = ap.parse_args(argv)
    path = _generated_path()
    src = generated_source()
    if args.write:
        from .export import atomic_write_text
        atomic_write_text(path, src)
        os.chmod(path, 0o644)  # a source file like the others (the atomic write creates it 0600)
        print(f"wrote {path}")
        return 0
    try:
        with open(path, encoding="utf-8") as fh:
            same = fh.read() == src
    except FileNotFoundError:
        same = False
    print(f"{path}: {'up to date' if same else 'out of date; run python -m reliefvalve_lti.symbolic --write'}")
    return 0 if same else 1


def _latex(expr):
    return sp.latex(expr)


def table2_markdown(values: dict | None = None, label: str = "Table 3, 90 L/min") -> str:
    """The reconstructed Table 2 as a markdown table, with a column of ``values`` if given (headed
    ``value (label)``: the valve and flow they belong to)."""
    rows = ["| symbol | expression | unit | meaning | evidence |" + (f" value ({label}) |" if values else ""),
            "|---|---|---|---|---|" + ("---|" if values else "")]
    for k, e in _table2_entries().items():
        row = f"| `{k}` | ${_latex(e.display)}$ | {e.unit} | {e.meaning} | {e.evidence} |"
        if values:
            row += f" {float(values[k]):.5g} |"
        rows.append(row)
    return "\n".join(rows) + "\n"


def table2_latex(values: dict | None = None) -> str:
    """The reconstructed Table 2 as a LaTeX ``tabular``."""
    lines = [r"\begin{tabular}{llll}" if not values else r"\begin{tabular}{lllll}", r"\hline",
             "Symbol & Expression & Unit & Meaning" + (" & Value" if values else "") + r" \\", r"\hline"]
    for k, e in _table2_entries().items():
        sym = sp.latex(sp.Symbol(k))
        unit = e.unit.replace("^", r"\^{}")
        line = f"${sym}$ & ${_latex(e.display)}$ & {unit} & {e.meaning}"
        if values:
            line += f" & {float(values[k]):.5g}"
        lines.append(line + r" \\")
    lines += [r"\hline", r"\end{tabular}"]
    return "\n".join(lines) + "\n"


if __name__ == "__main__":  # pragma: no cover
    import sys
    sys.exit(_main())
