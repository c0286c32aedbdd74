"""Report section: operating point (Table 4), Tables 1-2, static p-Q, poles."""
from __future__ import annotations

import numpy as np

from . import Section, Verdict
from ..coefficients import coefficients
from ..linear_model import poles, state_matrices
from ..nonlinear_model import jacobian
from ..normalisation import symbolic_check
from ..paper_values import TABLE4, TABLE4_ROUNDING, TABLE4_FLOW
from ..units import from_lpm, to_lpm, to_mm, to_mpa
from ..steady_state import operating_point, static_characteristic, cracking_pressures, static_residuals

_UNITS = {"p_s": (1e6, "MPa"), "p_c": (1e6, "MPa"), "x": (1e-3, "mm"), "y": (1e-3, "mm")}


def table4_comparison(params, flow=TABLE4_FLOW):
    """Rows (name, paper, toolkit, relative difference, within rounding) for Table 4."""
    op = operating_point(params, flow=flow)
    rows = []
    for k, paper in TABLE4.items():
        ours = getattr(op, k)
        rows.append((k, paper, ours, (ours - paper) / paper, abs(ours - paper) <= TABLE4_ROUNDING[k]))
    return op, rows


def table1_values(params, op):
    """Derived Table 1 values next to the printed expressions evaluated at the same point."""
    from .. import symbolic          # sympy: imported by the worker that builds this section only
    derived = coefficients(params, op=op)
    printed = symbolic.table1_printed()
    vals = symbolic.numeric(tuple(printed.values()), params, op)
    return [(k, float(derived[k]), float(v)) for k, v in zip(printed, vals)]


def build(ctx) -> Section:
    p = ctx.params
    verdicts = []
    body = []
    # Table 4 ---------------------------------------------------------------------------
    if ctx.is_table3:
        op, implied = _table4_part(ctx, body, verdicts)
    else:
        op = operating_point(p, flow=ctx.flow)
        ctx.cache["op_rated"] = op
        implied = None
        body += [f"### Operating point at {to_lpm(ctx.flow):.4g} L/min", "",
                 "The comparison with the paper's Table 4 does not apply: the parameters differ from Table 3 "
                 f"({', '.join(sorted(p.differences()))}).", "",
                 "| quantity | toolkit |", "|---|---|"]
        for k in ("p_s", "p_b", "p_c"):
            body.append(f"| {k} | {to_mpa(getattr(op, k)):.4g} MPa |")
        for k in ("x", "y"):
            body.append(f"| {k} | {to_mm(getattr(op, k)):.4g} mm |")
        body.append("")
    cr = cracking_pressures(p)
    body += [f"Cracking pressures: pilot {cr.pilot / 1e6:.3f} MPa, main {cr.main / 1e6:.3f} MPa; the main "
             f"poppet opens at {to_lpm(cr.main_flow):.3f} L/min (below it the pilot carries all the flow).", ""]
    # static characteristic ---------------------------------------------------------------
    char = static_characteristic(p, flows=from_lpm(np.linspace(0.05, 2.0 * to_lpm(ctx.flow), 400)))
    ctx.cache["static"] = char
    fig_name = _static_figure(ctx, char)
    body += [f"![static p-Q characteristic]({fig_name})", ""]
    # Table 1 ------------------------------------------------------------------------------
    t1 = table1_values(p, op)
    body += ["### Table 1, derived by differentiation", "",
             "| coefficient | derived (SI) | Table 1 as printed | agreement |", "|---|---|---|---|"]
    for k, d, pr in t1:
        agree = abs(d - pr) <= 1e-12 * abs(d)
        body.append(f"| {k} | {d:.6g} | {pr:.6g} | {'identical' if agree else f'printed differs by factor {pr / d:.3g}'} |")
        if k == "G_r":
            verdicts.append(Verdict("Table 1 G_r", "pi d_r^2/(128 mu l_2)", "pi d_r2^4/(128 mu l_r2) (Eq. 6)",
                                    "differs" if not agree else "reproduced",
                                    f"misprint: the printed form is {pr / d:.3g} x Eq. (6) at Table 3"))
    ks = [(k, d, pr) for k, d, pr in t1 if k != "G_r"]
    n_ok = sum(abs(d - pr) <= 1e-12 * abs(d) for _, d, pr in ks)
    verdicts.append(Verdict("Table 1 K_A..K_G", "printed expressions",
                            f"{n_ok} of {len(ks)} equal to the derivatives of Eqs. (2)-(7)",
                            "reproduced" if n_ok == len(ks) else "differs",
                            "" if n_ok == len(ks) else "see the Table 1 section"))
    # Table 2 ------------------------------------------------------------------------------
    c = coefficients(p, op=op)
    ctx.cache["coefficients"] = c
    from .. import symbolic
    label = f"{'Table 3' if ctx.is_table3 else 'this valve'}, {to_lpm(ctx.flow):.4g} L/min"
    table2 = symbolic.table2_markdown(c.to_dict(), label)      # shown in the report and in the README block
    body += ["", "### Table 2, reconstructed", "",
             "Table 2 is missing from the text; each symbol below is defined by matching the loop transfer "
             "functions solved from Eqs. (19)-(27) to the factored Eqs. (28)-(34) and (40)-(41) (a symbolic "
             "identity tested in the suite).", "", table2]
    verdicts.append(Verdict("Table 2 (missing)", "not printed", "reconstructed: omega_1..omega_10, zeta_1, zeta_2",
                            "reproduced", "Eqs. (28), (31), (32), (34) hold identically with the reconstruction"))
    # linear models and poles --------------------------------------------------------------------
    pl = {m: poles(p, flow=ctx.flow, model=m) for m in ("original", "contrast")}
    ctx.cache["poles"] = pl
    agree = []
    for m in ("original", "contrast"):
        A_num, _ = jacobian(p, flow=ctx.flow, model=m)
        A_sym = state_matrices(p, flow=ctx.flow, model=m).A
        mask = A_sym != 0
        agree.append(float(np.max(np.abs(A_num[mask] - A_sym[mask]) / np.abs(A_sym[mask]))))
    body += ["### Full coupled linear models", "",
             f"Symbolic state matrices and the numeric Jacobian of the nonlinear Eqs. (8)-(18) agree to "
             f"{max(agree):.1e} (largest relative entry difference).", "",
             "| model | pole [rad/s] | natural frequency [rad/s] | damping ratio |", "|---|---|---|---|"]
    for m, zs in pl.items():
        for z in zs:
            if z.imag < 0:
                continue
            body.append(f"| {m} | {z.real:.5g} {z.imag:+.5g}j | {abs(z):.5g} | {-z.real / abs(z):.4f} |")
    stable = {m: bool(np.all(zs.real < 0)) for m, zs in pl.items()}
    body += ["", f"At the operating point the linear model of the original valve is "
             f"{'stable' if stable['original'] else 'unstable'} and that of the contrast valve is "
             f"{'stable' if stable['contrast'] else 'unstable'} (largest real parts "
             f"{max(pl['original'].real):.4g} and {max(pl['contrast'].real):.4g} rad/s).", ""]
    readme = [
        f"- Operating point at {to_lpm(ctx.flow):.4g} L/min ({'Table 3' if ctx.is_table3 else 'own parameters'}): "
        f"p_s = {op.p_s / 1e6:.3f} MPa, p_c = {op.p_c / 1e6:.3f} MPa, "
        f"x = {op.x * 1e3:.4f} mm, y = {op.y * 1e3:.4f} mm"
        + (f" (Table 4: 23.0 MPa, 20.5 MPa, 0.10 mm, 0.45 mm); "
           f"Table 4's own values carry {implied:.1f} L/min through Eqs. (3) and (7)." if implied is not None else "."),
        f"- Cracking pressures: pilot {cr.pilot / 1e6:.3f} MPa, main {cr.main / 1e6:.3f} MPa "
        f"(main stage opens at {to_lpm(cr.main_flow):.3f} L/min).",
        f"- Full linear models at {to_lpm(ctx.flow):.4g} L/min: original {'stable' if stable['original'] else 'UNSTABLE'} "
        f"(least damping ratio {_min_damping(pl['original']):.3f}), contrast "
        f"{'stable' if stable['contrast'] else 'UNSTABLE'} (least damping ratio {_min_damping(pl['contrast']):.3f}); "
        f"symbolic and numeric-Jacobian routes agree to {max(agree):.0e}.",
        "", f"Reconstructed Table 2 (values at {'Table 3' if ctx.is_table3 else 'these parameters'}, {to_lpm(ctx.flow):.4g} L/min):", "", table2,
    ]
    # the sympy proof of Eqs. (40)-(41) that the frequency section reports: done here, where sympy
    # is loaded anyway for Table 1, so that a worker building the frequency section does not load it
    ctx.cache["normalisation_symbolic"] = symbolic_check()
    return Section("core", "Steady state, linearisation and linear models", "\n".join(body),
                   figures=list(ctx.written), verdicts=verdicts, readme="\n".join(readme))


def _table4_part(ctx, body, verdicts):
    """The Table 4 comparison (Table 3 only): rows, the computed reasons, verdicts."""
    p = ctx.params
    op, rows = table4_comparison(p)
    ctx.cache["op_rated"] = op
    res = static_residuals(p, TABLE4_FLOW, **TABLE4)
    body += ["### Operating point at 90 L/min (Table 4)", "",
             "| quantity | Table 4 | toolkit | difference | within the table's rounding |", "|---|---|---|---|---|"]
    for k, paper, ours, rel, ok in rows:
        s, u = _UNITS[k]
        body.append(f"| {k} | {paper / s:.3g} {u} | {ours / s:.4g} {u} | {100 * rel:+.2f} % | {'yes' if ok else 'no'} |")
    implied = to_lpm(res["implied_flow"])
    body += ["", f"Table 4's printed values are not an exact solution of Eqs. (1)-(7) with Table 3: at "
             f"p_s = 23.0 MPa, p_c = 20.5 MPa, x = 0.10 mm, y = 0.45 mm, Eqs. (3) and (7) give a flow of "
             f"{implied:.2f} L/min, not 90 L/min, and the pilot balance Eq. (5) at x = 0.10 mm gives "
             f"p_c = {res['p_c_eq5'] / 1e6:.3f} MPa (poppet areas inferred as seat areas, "
             f"A_1 = {p.A_1 * 1e6:.2f} mm^2, A_2 = {p.A_2 * 1e6:.3f} mm^2).", ""]
    reason_y = (f"Table 4 itself violates Eq. (1): its p_s, x, y give {implied:.1f} L/min via Eqs. (3), (7)")
    reason_pc = f"Eq. (5) at Table 4's x = 0.10 mm gives p_c = {res['p_c_eq5'] / 1e6:.2f} MPa"
    reasons = {"y": reason_y, "p_c": reason_pc, "p_s": reason_pc + ", and p_s = p_c + (p_s - p_c) follows",
               "x": reason_pc}
    for k, paper, ours, rel, ok in rows:
        s, u = _UNITS[k]
        reason = "" if ok else f"{100 * rel:+.2f} %; " + reasons[k]
        verdicts.append(Verdict(f"Table 4 {k}", f"{paper / s:.3g} {u}", f"{ours / s:.4g} {u}",
                                "reproduced" if ok else "differs", reason))
    return op, implied


def _min_damping(pl):
    pl = np.asarray(pl)
    return float(np.min(-pl.real / np.abs(pl)))


def _static_figure(ctx, char):
    from ..plotting import new_axes
    fig, ax = new_axes(figsize=(6.4, 4.2))
    char.plot(ax=ax)
    if ctx.is_table3:
        from ..paper_values import TABLE4
        ax.plot([to_lpm(TABLE4_FLOW)], [to_mpa(TABLE4["p_s"])], "s", mfc="none", color="C3", label="Table 4")
    ax.legend(loc="upper left", fontsize=8)
    ax.set_title("Static p-Q characteristic (" + ("Table 3" if ctx.is_table3 else
                 "changed: " + ", ".join(sorted(ctx.params.differences()))) + ")")
    return ctx.save_figure(fig, "static_pq_characteristic.png")
