"""Compiled (numba) kernels of the nonlinear simulation, Eqs. (8)-(18).

Nothing here is public API: :mod:`reliefvalve_lti.simulation.solvers` packs the
parameters, calls these kernels and turns their raw arrays into result objects.  The kernels
are compiled on first use and cached on disk (``cache=True``), so the compile cost
(about 50 s on 2 idle cores, announced once by a CompilationWarning) is paid once per installation.

Contents
--------
* :func:`rhs_jac` -- right-hand side of Eqs. (8)-(18) and its analytic Jacobian
  for both valves, with the seat-contact modes (a seated poppet has ``y = dy/dt = 0``
  and its two rows are zero).  It is tested against the plain-NumPy reference
  :func:`reliefvalve_lti.nonlinear_model.rhs` and against finite differences.
* :func:`integrate_many` -- the default solver: RODAS4, an L-stable, stiffly
  accurate Rosenbrock method of order 4 with an embedded order-3 error estimate
  and order-3 dense output (Hairer & Wanner, *Solving Ordinary Differential
  Equations II*, 2nd ed., Sec. IV.7; coefficients of their code ``rodas.f``),
  with event location for the seat contacts, run over many parameter sets in
  parallel (``numba.prange``).
* :func:`integrate_fixed` -- the paper's approach for reference (Sec. 5.1:
  "ode45 ... Runge-Kutta method ... fixed time step 1e-6 s"): the explicit
  Dormand-Prince 5(4) formula of ode45 at a fixed step (tableau in
  :mod:`reliefvalve_lti.simulation.dormand_prince`), with the seat contacts
  applied by projection at the end of each step.
* :func:`metrics_kernel` -- the step metrics of one ``p_s`` trace (definitions in
  :mod:`reliefvalve_lti.simulation.metrics`), with :func:`dominant_frequency_kernel` (FFT peak).

Stroke stops and impacts (beyond the paper; defaults ``c[I_YMAX] = c[I_XMAX] = inf``,
``c[I_REST] = 0`` give bit-identical results): a free poppet crossing its seat ``0`` or its
stop ``y_max`` / ``x_max`` is an event located like the seat contact; at the end of the step
that ends on it the velocity becomes ``-e v``.  If that rebound is slower than
:data:`V_REBOUND_MIN` the poppet is held (seat: while its net force is <= 0; stop: while it is
>= 0, flag ``ty`` / ``tx`` with ``sy`` / ``sx``, the rows frozen as when seated) and released
when the force reverses (a located event too).  Every seat and stop arrival is counted in the
statistics (``S_NSEAT*``, ``S_NSTOP*``; seat arrivals at ``t >= c[I_TW]`` also in ``S_WSEAT*``).

Layout of the constants vector ``c`` (per parameter set, SI): see the ``I_*``
indices below and :func:`reliefvalve_lti.simulation.solvers.kernel_constants`.
"""
from __future__ import annotations

import math

import numpy as np
from numba import njit, prange, types
from numba.extending import intrinsic

from .dormand_prince import DP_A, DP_B, DP_C      # the one Dormand-Prince tableau (frozen as constants)

# -- constants vector layout ---------------------------------------------------------------
I_EVA, I_EVB, I_EVC, I_EVBC = 0, 1, 2, 3          # E/V_A, E/V_B, E/V_C, E/(V_B+V_C) [Pa/m^3]
I_A1, I_A2 = 4, 5                                 # poppet areas [m^2]
I_CY, I_CR1, I_CX = 6, 7, 8                       # flow constants of Eqs. (3), (4), (7) [m^2 sqrt(m^3/kg)]
I_GR = 9                                          # laminar conductance of R2, Eq. (6) [m^3/(s Pa)]
I_K1, I_Y0, I_K2, I_X0 = 10, 11, 12, 13           # springs [N/m, m]
I_KD, I_KG = 14, 15                               # steady flow-force coefficients [m]
I_M1, I_M2 = 16, 17                               # masses [kg]
I_FM1, I_FT1, I_FM2, I_FT2 = 18, 19, 20, 21       # damping: f = f_m + f_t sqrt(|p|), Eqs. (10)-(12), (16)-(18)
I_REG = 22                                        # regularisation pressure of the square roots [Pa]
I_YMAX, I_XMAX = 23, 24                           # stroke stops of the main and pilot poppets [m] (inf: none)
I_REST = 25                                       # coefficient of restitution of the seat and stop impacts [-]
I_TW = 26                                         # impacts at t >= c[I_TW] are also counted in S_WSEAT* [s]
NC = 27

# -- model codes, and the constants of the orifice model (model 2: the line ended by a fixed orifice) --
MODEL_ORIGINAL, MODEL_CONTRAST, MODEL_ORIFICE = 0, 1, 2
O_EV, O_CO, O_TCLOSE = 0, 1, 2                    # 1/compliance [Pa/m^3], orifice coefficient [m^3/(s sqrt(Pa))], closing time [s]

# -- statistics vector layout ----------------------------------------------------------------
S_STATUS, S_STEPS, S_ACCEPT, S_REJECT, S_FEV, S_JEV, S_EVENTS, S_TLAST, S_HLAST, S_PMIN, S_SEATY, S_SEATX = range(12)
# impact counters: seat and stop impacts of the main (Y) and pilot (X) poppets over the run, and the
# seat impacts at t >= c[I_TW] (the metrics window: the chatter flag); S_STOPY/S_STOPX: final stop modes
S_NSEATY, S_NSEATX, S_NSTOPY, S_NSTOPX, S_WSEATY, S_WSEATX, S_STOPY, S_STOPX = range(12, 20)
NSTAT = 20

V_REBOUND_MIN = 1e-3
"""Smallest rebound velocity of an impact [m/s]: a poppet that would leave its seat or stop
slower than this (``e |v| < V_REBOUND_MIN``) stays there (the perfectly inelastic mode), which
ends a sequence of ever shorter bounces (Zeno) after ``ln(V_REBOUND_MIN / |v|) / ln(e)``
impacts; 1 mm/s is 0.1 % of the poppets' typical 1 m/s impact speeds."""

OK, MAX_STEPS, STEP_UNDERFLOW, NONFINITE, DIVERGED, EVENT_FAILED = 0, 1, 2, 3, 4, 5
STATUS_TEXT = {OK: "ok", MAX_STEPS: "maximum number of steps exceeded",
               STEP_UNDERFLOW: "step size underflow (the solver cannot meet the tolerance)",
               NONFINITE: "the state became non-finite", DIVERGED: "the solution diverged (|p| > 1e10 Pa)",
               EVENT_FAILED: "the seat event could not be located (scipy solve_ivp)"}

# -- RODAS4 coefficients (Hairer & Wanner, rodas.f, transformed formulation) --------------------
GAMMA = 0.25
A21 = 1.544
A31, A32 = 0.9466785280815826, 0.2557011698983284
A41, A42, A43 = 3.314825187068521, 2.896124015972201, 0.9986419139977817
A51, A52, A53, A54 = 1.221224509226641, 6.019134481288629, 12.53708332932087, -0.6878860361058950
C21 = -5.6688
C31, C32 = -2.430093356833875, -0.2063599157091915
C41, C42, C43 = -0.1073529058151375, -9.594562251023355, -20.47028614809616
C51, C52, C53, C54 = 7.496443313967647, -10.24680431464352, -33.99990352819905, 11.70890893206160
C61, C62, C63, C64, C65 = (8.083246795921522, -7.981132988064893, -31.52159432874371,
                           16.31930543123136, -6.058818238834054)
CC2, CC3, CC4 = 0.386, 0.21, 0.63
D1, D2, D3, D4 = 0.25, -0.1043, 0.1035, -0.0362
H21, H22, H23, H24, H25 = (10.12623508344586, -7.487995877610167, -34.80091861555747,
                           -7.992771707568823, 1.025137723295662)
H31, H32, H33, H34, H35 = (-0.6762803392801253, 6.087714651680015, 16.43084320892478,
                           24.76722511418386, -6.594389125716872)


@intrinsic
def _borrowed(typingctx, arr):
    """A view of the array ``arr`` that holds no reference to its memory (a NULL meminfo).

    numba counts the references of every array passed to a compiled function that is not
    inlined (an atomic increment on entry and a decrement on exit), and a RODAS4 step makes
    a dozen such calls with up to 13 arrays each: measured on the calibration scan, that
    counting took about 37 % of the solver's time.  On a view without a meminfo the counting
    is a null test.  Only for arrays that their owner keeps alive while the view is used (the
    arguments and work arrays of :func:`integrate_rodas`, for the run), and never returned or
    stored.  The data, shape and strides are the array's own, so every result is the same."""
    if not isinstance(arr, types.Array):
        return None

    def codegen(context, builder, signature, args):
        aryty = signature.args[0]
        src = context.make_array(aryty)(context, builder, value=args[0])
        view = context.make_array(aryty)(context, builder)
        context.populate_array(view, data=src.data, shape=src.shape, strides=src.strides,
                               itemsize=src.itemsize, meminfo=None, parent=None)
        return view._getvalue()
    return arr(arr), codegen


@njit(cache=True, inline="always", error_model="numpy")
def _ssqrt(dp, reg):
    """Sign-correct square root ``sign(dp) sqrt|dp|`` and its derivative, C1-regularised
    by an odd cubic below ``|dp| = reg`` (same as ``nonlinear_model.ssqrt``)."""
    a = abs(dp)
    if a >= reg:
        r = math.sqrt(a)
        return (r if dp >= 0.0 else -r), 0.5 / r
    sr = math.sqrt(reg)
    u = dp / reg
    return 0.25 * sr * u * (5.0 - u * u), 0.25 * (5.0 - 3.0 * u * u) / sr


@njit(cache=True, inline="always", error_model="numpy")
def _rsqrt(p, reg):
    """``sqrt|p|`` (damping, Eqs. 12 and 18) and its derivative, C1-regularised by an
    even quadratic below ``|p| = reg`` (same as ``nonlinear_model.rsqrt``)."""
    a = abs(p)
    if a >= reg:
        r = math.sqrt(a)
        return r, (0.5 / r if p >= 0.0 else -0.5 / r)
    sr = math.sqrt(reg)
    u = p / reg
    return sr * (0.75 + 0.25 * u * u), 0.5 * u / sr


@njit(cache=True, error_model="numpy")
def rhs_jac(c, model, z, q, seat_y, seat_x, f, J, want_jac):
    """Right-hand side ``f = dz/dt`` of Eqs. (8)-(18) and (optionally) ``J = df/dz``.

    ``model`` 0 = original (states p_s p_b p_c y v_y x v_x), 1 = contrast (states
    p_s p_c y v_y x v_x, chambers B and C merged).  ``q`` is the flow [m^3/s];
    ``seat_y``/``seat_x`` true means that poppet is seated (its rows are zero).
    """
    reg = c[I_REG]
    if model == 0:
        ps, pb, pc, y, vy, x, vx = z[0], z[1], z[2], z[3], z[4], z[5], z[6]
        ips, ipb, ipc, iy, ivy, ix, ivx = 0, 1, 2, 3, 4, 5, 6
    else:
        ps, pc, y, vy, x, vx = z[0], z[1], z[2], z[3], z[4], z[5]
        pb = pc
        ips, ipb, ipc, iy, ivy, ix, ivx = 0, 1, 1, 2, 3, 4, 5
    A1, A2 = c[I_A1], c[I_A2]
    ye = y if y > 0.0 else 0.0
    xe = x if x > 0.0 else 0.0
    hy = 1.0 if y > 0.0 else 0.0
    hx = 1.0 if x > 0.0 else 0.0
    s_ps, ds_ps = _ssqrt(ps, reg)
    s_r1, ds_r1 = _ssqrt(ps - pc, reg)
    s_pc, ds_pc = _ssqrt(pc, reg)
    r_ps, dr_ps = _rsqrt(ps, reg)
    r_pc, dr_pc = _rsqrt(pc, reg)
    Qy = c[I_CY] * ye * s_ps                      # Eq. (3)
    Qr1 = c[I_CR1] * s_r1                         # Eq. (4)
    Qx = c[I_CX] * xe * s_pc                      # Eq. (7)
    f1 = c[I_FM1] + c[I_FT1] * r_ps               # Eqs. (10)-(12)
    f2 = c[I_FM2] + c[I_FT2] * r_pc               # Eqs. (16)-(18)
    m1, m2 = c[I_M1], c[I_M2]
    eva = c[I_EVA]
    f[ips] = eva * (q - Qr1 - Qy - A1 * vy)                                                  # Eq. (8)
    ay = (A1 * (ps - pb) - c[I_K1] * (y + c[I_Y0]) - c[I_KD] * ye * ps - f1 * vy) / m1       # Eq. (9)
    ax = (A2 * pc - c[I_K2] * (x + c[I_X0]) - c[I_KG] * xe * pc - f2 * vx) / m2              # Eq. (15)
    if model == 0:
        Qr2 = c[I_GR] * (pb - pc)                                                            # Eq. (6)
        f[ipb] = c[I_EVB] * (A1 * vy - Qr2)                                                  # Eq. (13)
        f[ipc] = c[I_EVC] * (Qr1 + Qr2 - Qx - A2 * vx)                                       # Eq. (14)
    else:
        f[ipc] = c[I_EVBC] * (Qr1 + A1 * vy - Qx - A2 * vx)                                  # Eqs. (13)+(14), B+C merged
    if seat_y:
        f[iy] = 0.0
        f[ivy] = 0.0
    else:
        f[iy] = vy
        f[ivy] = ay
    if seat_x:
        f[ix] = 0.0
        f[ivx] = 0.0
    else:
        f[ix] = vx
        f[ivx] = ax
    if not want_jac:
        return
    n = 7 if model == 0 else 6
    for i in range(n):
        for j in range(n):
            J[i, j] = 0.0
    cr1 = c[I_CR1]
    # chamber A, Eq. (8)
    J[ips, ips] = eva * (-cr1 * ds_r1 - c[I_CY] * ye * ds_ps)
    J[ips, ipc] = eva * cr1 * ds_r1
    J[ips, iy] = -eva * c[I_CY] * s_ps * hy
    J[ips, ivy] = -eva * A1
    if model == 0:
        evb, evc, gr = c[I_EVB], c[I_EVC], c[I_GR]
        J[ipb, ipb] = -evb * gr
        J[ipb, ipc] = evb * gr
        J[ipb, ivy] = evb * A1
        J[ipc, ips] = evc * cr1 * ds_r1
        J[ipc, ipb] = evc * gr
        J[ipc, ipc] = evc * (-cr1 * ds_r1 - gr - c[I_CX] * xe * ds_pc)
        J[ipc, ix] = -evc * c[I_CX] * s_pc * hx
        J[ipc, ivx] = -evc * A2
    else:
        ev = c[I_EVBC]
        J[ipc, ips] = ev * cr1 * ds_r1
        J[ipc, ipc] = ev * (-cr1 * ds_r1 - c[I_CX] * xe * ds_pc)
        J[ipc, ivy] = ev * A1
        J[ipc, ix] = -ev * c[I_CX] * s_pc * hx
        J[ipc, ivx] = -ev * A2
    if not seat_y:
        J[iy, ivy] = 1.0
        J[ivy, ips] = (A1 - c[I_KD] * ye - c[I_FT1] * dr_ps * vy) / m1
        J[ivy, ipb] += -A1 / m1          # contrast: ipb == ipc, the p_c column gathers both terms
        J[ivy, iy] = (-c[I_K1] - c[I_KD] * ps * hy) / m1
        J[ivy, ivy] = -f1 / m1
    if not seat_x:
        J[ix, ivx] = 1.0
        J[ivx, ipc] += (A2 - c[I_KG] * xe - c[I_FT2] * dr_pc * vx) / m2
        J[ivx, ix] = (-c[I_K2] - c[I_KG] * pc * hx) / m2
        J[ivx, ivx] = -f2 / m2


@njit(cache=True, error_model="numpy")
def orifice_rhs_jac(c, z, q, closed, f, J, want_jac):
    """Right-hand side of the orifice model (model 2) and its Jacobian.

    One state, the pressure ``p_2`` of the chamber at the line's downstream end:
    ``dp_2/dt = (q - C_o ssqrt(p_2)) / C_ch`` with ``C_o = c[O_CO]`` (0 once ``closed``) and
    ``1/C_ch = c[O_EV]``; ``q`` is the line's flow ``Q_2`` into the chamber [m^3/s]."""
    reg = c[I_REG]
    s_p, ds_p = _ssqrt(z[0], reg)
    co = 0.0 if closed else c[O_CO]
    f[0] = c[O_EV] * (q - co * s_p)
    if want_jac:
        J[0, 0] = -c[O_EV] * co * ds_p


@njit(cache=True, inline="always", error_model="numpy")
def _model_rhs(c, model, z, q, sy, sx, f, J, want_jac):
    """:func:`rhs_jac` for the valves (models 0, 1), :func:`orifice_rhs_jac` for model 2
    (``sy`` is then the orifice's closed flag)."""
    if model == MODEL_ORIFICE:
        orifice_rhs_jac(c, z, q, sy, f, J, want_jac)
    else:
        rhs_jac(c, model, z, q, sy, sx, f, J, want_jac)


@njit(cache=True, inline="always", error_model="numpy")
def _force_y(c, model, z):
    """Net force on the main poppet without damping, Eq. (9) [N]."""
    if model == 0:
        ps, pb, y = z[0], z[1], z[3]
    else:
        ps, pb, y = z[0], z[1], z[2]
    ye = y if y > 0.0 else 0.0
    return c[I_A1] * (ps - pb) - c[I_K1] * (y + c[I_Y0]) - c[I_KD] * ye * ps


@njit(cache=True, inline="always", error_model="numpy")
def _force_x(c, model, z):
    """Net force on the pilot poppet without damping, Eq. (15) [N]."""
    if model == 0:
        pc, x = z[2], z[5]
    else:
        pc, x = z[1], z[4]
    xe = x if x > 0.0 else 0.0
    return c[I_A2] * pc - c[I_K2] * (x + c[I_X0]) - c[I_KG] * xe * pc


@njit(cache=True, inline="always", error_model="numpy")
def _lu(a, piv, n):
    """In-place LU factorisation with partial pivoting; returns False if singular."""
    for k in range(n):
        p = k
        m = abs(a[k, k])
        for i in range(k + 1, n):
            if abs(a[i, k]) > m:
                m = abs(a[i, k])
                p = i
        piv[k] = p
        if m == 0.0 or not math.isfinite(m):
            return False
        if p != k:
            for j in range(n):
                t = a[k, j]
                a[k, j] = a[p, j]
                a[p, j] = t
        inv = 1.0 / a[k, k]
        for i in range(k + 1, n):
            a[i, k] *= inv
            lik = a[i, k]
            if lik != 0.0:
                for j in range(k + 1, n):
                    a[i, j] -= lik * a[k, j]
    return True


@njit(cache=True, inline="always", error_model="numpy")
def _lu_solve(a, piv, b, n):
    for k in range(n):
        p = piv[k]
        if p != k:
            t = b[k]
            b[k] = b[p]
            b[p] = t
    for i in range(1, n):
        s = b[i]
        for j in range(i):
            s -= a[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= a[i, j] * b[j]
        b[i] = s / a[i, i]


@njit(cache=True, error_model="numpy")
def _line_scaled(c, sc, nv, nl, lA, lB, lC, jl, jb, jr, b1, c2):
    """The line's constant operator in the solver's scaled states ``u = z / sc``, once per run.

    ``jl`` (nl, 2): the 2 x 2 blocks of ``D^-1 A D`` (row ``i``: its entries in the columns
    ``2 (i // 2)``, ``2 (i // 2) + 1`` of the line block); ``jb = B_2 sc_0 / sc``, ``b1 = B_1 / sc``
    (the inputs ``p_s`` and ``q_p``); ``c2 = C_2 sc`` (``Q_2`` from the scaled states [m^3/s]) and
    ``jr = E/V_A c2 / sc_0`` (the coupling row of chamber A).  The line is linear, so these are
    its whole Jacobian: no line entry is evaluated per step.  O(nl)."""
    eva = c[I_EVA]                        # = c[O_EV] of the orifice model: d f_0 / d Q_2
    for k in range(nl):
        b0 = nv + 2 * (k // 2)
        r = 1.0 / sc[nv + k]
        jl[k, 0] = lA[k, 0] * sc[b0] * r
        jl[k, 1] = lA[k, 1] * sc[b0 + 1] * r
        jb[k] = lB[k, 1] * sc[0] * r
        b1[k] = lB[k, 0] * r
        c2[k] = lC[1, k] * sc[nv + k]
        jr[k] = eva * c2[k] / sc[0]


@njit(cache=True, inline="always", error_model="numpy")
def _fu(c, model, u, sc, q, sy, sx, fu, Ju, zt, ft, Jt, want_jac, n, nl, lD, jl, jb, b1, c2):
    """Scaled right-hand side: ``u = z / sc``; ``fu = f(sc u) / sc``, ``Ju = D^-1 J D``.

    Without a line (``nl = 0``) ``q`` is the flow into chamber A and ``Ju`` the whole scaled
    Jacobian.  With ``nl`` line states (after the ``nv = n - nl`` valve states) ``q`` is the pump
    flow ``q_p``: chamber A receives ``Q_2 = C_2 x_l + D_21 q_p + D_22 p_s`` and the line states
    obey ``x_l' = A x_l + B_1 q_p + B_2 p_s``, evaluated directly in the scaled states with the
    constants of :func:`_line_scaled` (``jl``, ``jb``, ``b1``, ``c2``); ``Ju`` is then the valve
    block only (the line's part of the Jacobian is the constant ``jl``, ``jb`` and ``jr`` of
    :func:`_line_scaled`: the structure the linear algebra of :func:`integrate_rodas` uses).
    A call costs O(nl) beyond the valve's."""
    if nl == 0:
        for i in range(n):
            zt[i] = u[i] * sc[i]
        _model_rhs(c, model, zt, q, sy, sx, ft, Jt, want_jac)
        for i in range(n):
            fu[i] = ft[i] / sc[i]
        if want_jac:
            for i in range(n):
                for j in range(n):
                    Ju[i, j] = Jt[i, j] * sc[j] / sc[i]
        return
    nv = n - nl
    for i in range(nv):
        zt[i] = u[i] * sc[i]
    q2 = lD[1, 0] * q + lD[1, 1] * zt[0]
    for k in range(nl):
        q2 += c2[k] * u[nv + k]
    _model_rhs(c, model, zt, q2, sy, sx, ft, Jt, want_jac)
    for i in range(nv):
        fu[i] = ft[i] / sc[i]
    qs = q
    ps = u[0]
    for m in range(nl // 2):                  # mode by mode (2 x 2 blocks)
        i = 2 * m
        b0 = nv + i
        u0 = u[b0]
        u1 = u[b0 + 1]
        fu[b0] = jl[i, 0] * u0 + jl[i, 1] * u1 + b1[i] * qs + jb[i] * ps
        fu[b0 + 1] = jl[i + 1, 0] * u0 + jl[i + 1, 1] * u1 + b1[i + 1] * qs + jb[i + 1] * ps
    if want_jac:
        Jt[0, 0] += c[I_EVA] * lD[1, 1]       # c[I_EVA] = c[O_EV] of the orifice model: d f_0 / d Q_2
        for i in range(nv):
            for j in range(nv):
                Ju[i, j] = Jt[i, j] * sc[j] / sc[i]


@njit(cache=True, error_model="numpy")
def _schur_prepare(E, Ju, fac, nv, nl, jr, jb, jl, Linv, g):
    """Iteration matrix ``fac I - J`` of valve and line reduced onto the valve block.

    The line block ``fac I - J_ll`` is block diagonal (2 x 2 per mode) and coupled to the valve
    only through ``p_s`` (column ``jb``) and chamber A (row ``jr``), so its Schur complement
    changes ``E[0, 0]`` only: ``E = fac I - J_vv`` with ``E[0, 0] -= jr . g``,
    ``g = (fac I - J_ll)^-1 jb``.  ``Linv`` (nl, 2) receives the inverted 2 x 2 blocks.  O(nl)."""
    for i in range(nv):
        for j in range(nv):
            E[i, j] = -Ju[i, j]
        E[i, i] += fac
    for m in range(nl // 2):
        i = 2 * m
        a = fac - jl[i, 0]
        b = -jl[i, 1]
        cc = -jl[i + 1, 0]
        d = fac - jl[i + 1, 1]
        r = 1.0 / (a * d - b * cc)
        Linv[i, 0] = d * r
        Linv[i, 1] = -b * r
        Linv[i + 1, 0] = -cc * r
        Linv[i + 1, 1] = a * r
    s = 0.0
    for i in range(nl):
        m0 = 2 * (i // 2)
        g[i] = Linv[i, 0] * jb[m0] + Linv[i, 1] * jb[m0 + 1]
        s += jr[i] * g[i]
    E[0, 0] -= s


@njit(cache=True, inline="always", error_model="numpy")
def _solve(E, piv, b, nv, nl, jr, Linv, g, w):
    """Solve ``(fac I - J) x = b`` in place: the valve LU alone (``nl = 0``), or through the Schur
    complement of :func:`_schur_prepare` (the line part by its 2 x 2 blocks)."""
    if nl == 0:
        _lu_solve(E, piv, b, nv)
        return
    s = 0.0
    for m in range(nl // 2):                  # mode by mode (2 x 2 blocks)
        i = 2 * m
        x0 = b[nv + i]
        x1 = b[nv + i + 1]
        w[i] = Linv[i, 0] * x0 + Linv[i, 1] * x1
        s += jr[i] * w[i]
        w[i + 1] = Linv[i + 1, 0] * x0 + Linv[i + 1, 1] * x1
        s += jr[i + 1] * w[i + 1]
    b[0] += s
    _lu_solve(E, piv, b, nv)
    for i in range(nl):
        b[nv + i] = w[i] + g[i] * b[0]


@njit(cache=True, error_model="numpy")
def _q_at(knots_t, knots_q, seg, t):
    """The profile's flow at ``t`` within segment ``seg``, right-continuous at a jump (as
    ``FlowProfile.__call__``): at the segment's end the value after any jump there."""
    ta = knots_t[seg]
    tb = knots_t[seg + 1]
    if t >= tb:
        j = seg + 1
        while j + 1 < knots_t.shape[0] and knots_t[j + 1] == tb:
            j += 1
        return knots_q[j]
    return knots_q[seg] + (knots_q[seg + 1] - knots_q[seg]) * (t - ta) / (tb - ta)


@njit(cache=True, inline="always", error_model="numpy")
def _p1(nv, nl, lC, lD, qp, ps, x):
    """Pump-end pressure ``p_1 = C_1 x_l + D_11 q_p + D_12 p_s`` [Pa] (``x`` holds the line states at ``nv``)."""
    p = lD[0, 0] * qp + lD[0, 1] * ps
    for k in range(nl):
        p += lC[0, k] * x[nv + k]
    return p


@njit(cache=True, error_model="numpy")
def _pmin(c, model, z, pmin):
    if model == MODEL_ORIFICE:
        return z[0] if z[0] < pmin else pmin
    if z[0] < pmin:
        pmin = z[0]
    if z[1] < pmin:
        pmin = z[1]
    if model == 0 and z[2] < pmin:
        pmin = z[2]
    return pmin


@njit(cache=True, error_model="numpy")
def integrate_rodas(c, model, z0, seat0, knots_t, knots_q, t_out, rtol, atol, sc, h_init, h_max,
                    max_steps, evt_tol, out, stats, zf, nl, lA, lB, lC, lD, p1_col):
    """Integrate one run with RODAS4 and seat- and stop-contact events (impact law in the module docstring),
    optionally with inlet-line states.

    Parameters
    ----------
    c : (NC,) constants; model : 0 original, 1 contrast, 2 the orifice model (a chamber
    ``p_2`` emptied by an orifice, closed from ``c[O_TCLOSE]`` on; no poppets, no events);
    z0 : (>= n,) initial state [SI], ``n = nv + nl`` (``nv`` = 7, 6, 1 valve states);
    seat0 : (2,) initial seat modes (main, pilot), 1 = seated;
    knots_t, knots_q : piecewise-linear flow Q(t) [s, m^3/s]; equal consecutive times
    make a jump; steps never cross a knot;
    t_out : increasing output times [s], within [knots_t[0], knots_t[-1]];
    rtol : relative tolerance; atol : absolute tolerance relative to ``sc``;
    sc : (n,) state scales (the solver works in ``z / sc``);
    h_init, h_max : first and largest step [s]; max_steps : attempted-step limit;
    evt_tol : time tolerance of the event location [s];
    out : (len(t_out), n_store) output, the first ``n_store`` states at t_out;
    stats : (NSTAT,) filled with the solver statistics; zf : (n,) final state;
    nl : number of line states (0: no line, the flow ``Q(t)`` enters chamber A; this path is
    the isolated valve's arithmetic unchanged); with ``nl > 0`` (even) the profile is the pump
    flow ``q_p`` and the states ``nv..n-1`` are the line's modal states (see :func:`_fu`):
    lA : (>= nl, 2) the line's 2 x 2 blocks, row ``i`` its entries in columns ``2 (i // 2)``,
    ``2 (i // 2) + 1`` of the line block; lB : (>= nl, 2) the input columns (q_p, p_s);
    lC : (2, >= nl) the output rows (p_1, Q_2); lD : (2, 2) the feedthrough;
    p1_col : column of ``out`` that receives the pump pressure ``p_1`` (the states then
    fill the columns before it), or -1 for none.

    The line's Jacobian block is never formed densely: the iteration matrix is reduced onto
    the valve block by its Schur complement (:func:`_schur_prepare`, :func:`_solve`), so a step
    costs O(nl) beyond the valve's.  The error norm is the larger of the RMS norms of the valve
    states and of the line states (each scaled by ``sc``), so that adding line states does not
    dilute the valve's error.

    Returns the status code (``OK`` = 0 on success).
    """
    nv = 7 if model == MODEL_ORIGINAL else (6 if model == MODEL_CONTRAST else 1)
    n = nv + nl
    # the work arrays, owned here for the whole run; the core borrows them (see _borrowed)
    u = np.empty(n)
    f0 = np.empty(n)
    fx = np.zeros(n)
    Ju = np.empty((nv, nv))
    E = np.empty((nv, nv))
    piv = np.empty(nv, dtype=np.int64)
    zt = np.empty(n)
    ft = np.empty(n)
    Jt = np.empty((nv, nv))
    jr = np.empty(nl)
    jb = np.empty(nl)
    jl = np.empty((nl, 2))
    b1 = np.empty(nl)
    c2 = np.empty(nl)
    Linv = np.empty((nl, 2))
    gl = np.empty(nl)
    wl = np.empty(nl)
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    k5 = np.empty(n)
    k6 = np.empty(n)
    ui = np.empty(n)
    fi = np.empty(n)
    unew = np.empty(n)
    znew = np.ones(n + 4)
    zold = np.ones(n + 4)
    cd2 = np.empty(n)
    cd3 = np.empty(n)
    dummy = np.empty((nv, nv))
    c1 = np.empty(nl)
    return _rodas_core(c, model, z0, seat0, knots_t, knots_q, t_out, rtol, atol, sc, h_init, h_max, max_steps,
                       evt_tol, out, stats, zf, nl, lA, lB, lC, lD, p1_col,
                       u, f0, fx, Ju, E, piv, zt, ft, Jt, jr, jb, jl, b1, c2, Linv, gl, wl,
                       k1, k2, k3, k4, k5, k6, ui, fi, unew, znew, zold, cd2, cd3, dummy, c1)


@njit(cache=True, error_model="numpy")
def _rodas_core(c, model, z0, seat0, knots_t, knots_q, t_out, rtol, atol, sc, h_init, h_max, max_steps, evt_tol,
                out, stats, zf, nl, lA, lB, lC, lD, p1_col,
                u, f0, fx, Ju, E, piv, zt, ft, Jt, jr, jb, jl, b1, c2, Linv, gl, wl,
                k1, k2, k3, k4, k5, k6, ui, fi, unew, znew, zold, cd2, cd3, dummy, c1):
    """The body of :func:`integrate_rodas`, on arrays borrowed from its caller: every array
    is first viewed through :func:`_borrowed`, so that the helper calls of a step (six
    right-hand sides, six solves) do no reference counting on them.  The arrays belong to
    :func:`integrate_rodas` and its caller, which outlive this call."""
    c = _borrowed(c)
    z0 = _borrowed(z0)
    seat0 = _borrowed(seat0)
    knots_t = _borrowed(knots_t)
    knots_q = _borrowed(knots_q)
    t_out = _borrowed(t_out)
    sc = _borrowed(sc)
    out = _borrowed(out)
    stats = _borrowed(stats)
    zf = _borrowed(zf)
    lA = _borrowed(lA)
    lB = _borrowed(lB)
    lC = _borrowed(lC)
    lD = _borrowed(lD)
    u = _borrowed(u)
    f0 = _borrowed(f0)
    fx = _borrowed(fx)
    Ju = _borrowed(Ju)
    E = _borrowed(E)
    piv = _borrowed(piv)
    zt = _borrowed(zt)
    ft = _borrowed(ft)
    Jt = _borrowed(Jt)
    jr = _borrowed(jr)
    jb = _borrowed(jb)
    jl = _borrowed(jl)
    b1 = _borrowed(b1)
    c2 = _borrowed(c2)
    Linv = _borrowed(Linv)
    gl = _borrowed(gl)
    wl = _borrowed(wl)
    k1 = _borrowed(k1)
    k2 = _borrowed(k2)
    k3 = _borrowed(k3)
    k4 = _borrowed(k4)
    k5 = _borrowed(k5)
    k6 = _borrowed(k6)
    ui = _borrowed(ui)
    fi = _borrowed(fi)
    unew = _borrowed(unew)
    znew = _borrowed(znew)
    zold = _borrowed(zold)
    cd2 = _borrowed(cd2)
    cd3 = _borrowed(cd3)
    dummy = _borrowed(dummy)
    c1 = _borrowed(c1)
    nv = 7 if model == MODEL_ORIGINAL else (6 if model == MODEL_CONTRAST else 1)
    n = nv + nl
    n_store = out.shape[1]
    if p1_col >= 0:
        n_store = p1_col
    if n_store > n:
        n_store = n
    iy = 3 if model == 0 else 2
    if model == MODEL_ORIFICE:
        iy = n + 1          # no poppets: iy, ix index pad entries of znew/zold held at +1 (no seat event fires)
    ix = iy + 2
    for i in range(n):
        u[i] = z0[i] / sc[i]
    sy = seat0[0] != 0
    sx = seat0[1] != 0
    _line_scaled(c, sc, nv, nl, lA, lB, lC, jl, jb, jr, b1, c2)     # the line's constant scaled operator
    n_cd = n_store                                # states interpolated at the output times
    if p1_col >= 0:
        if n_cd < 1:
            n_cd = 1                              # p_s, for the feedthrough D_12 p_s
        for k in range(nl):
            c1[k] = lC[0, k] * sc[nv + k]
    pu = 0.0                                      # c1 . (u, unew, cd2, cd3) of the step: p_1's interpolant
    pn = 0.0
    p2 = 0.0
    p3 = 0.0
    for s in range(NSTAT):
        stats[s] = 0.0
    ty = False                                # held at the stroke stops (with sy / sx true)
    tx = False
    ymax = c[I_YMAX]
    xmax = c[I_XMAX]
    if model == MODEL_ORIFICE:                # no poppets (the constants vector has another layout)
        ymax = math.inf
        xmax = math.inf
    n_out = t_out.shape[0]
    ko = 0
    t = knots_t[0]
    while ko < n_out and t_out[ko] <= t:
        for i in range(n_store):
            out[ko, i] = u[i] * sc[i]
        if p1_col >= 0:
            out[ko, p1_col] = _p1(nv, nl, lC, lD, _q_at(knots_t, knots_q, 0, t), z0[0], z0)
        ko += 1
    pmin = _pmin(c, model, z0, 1e300)
    h = h_init
    nsteps = 0
    status = OK
    n_knots = knots_t.shape[0]
    for seg in range(n_knots - 1):
        ta = knots_t[seg]
        tb = knots_t[seg + 1]
        if tb <= ta:
            continue
        qa = knots_q[seg]
        dq = (knots_q[seg + 1] - qa) / (tb - ta)
        if nl == 0:
            fx[0] = c[I_EVA] * dq / sc[0]       # time derivative of f (only Eq. 8 depends on t)
        else:
            fx[0] = c[I_EVA] * lD[1, 0] * dq / sc[0]    # q_p enters chamber A through D_21 ...
            for i in range(nl):
                fx[nv + i] = lB[i, 0] * dq / sc[nv + i]  # ... and the line states through B_1
        if model == MODEL_ORIFICE:
            sy = ta >= c[O_TCLOSE]              # the orifice is shut from its closing time (a knot) on
        t = ta
        h = h_init                          # restart after a knot (the flow may jump there)
        have_jac = False
        while t < tb:
            if nsteps >= max_steps:
                status = MAX_STEPS
                break
            if h > h_max:
                h = h_max
            last = False
            if t + h >= tb - 1e-12 * (tb - ta):
                h = tb - t
                last = True
            if h < 1e-15 + 1e-13 * abs(t):
                status = STEP_UNDERFLOW
                break
            nsteps += 1
            if not have_jac:
                _fu(c, model, u, sc, qa + dq * (t - ta), sy, sx, f0, Ju, zt, ft, Jt, True, n, nl, lD, jl,
                    jb, b1, c2)
                stats[S_FEV] += 1
                stats[S_JEV] += 1
                have_jac = True
            fac = 1.0 / (h * GAMMA)
            if nl == 0:
                for i in range(n):
                    for j in range(n):
                        E[i, j] = -Ju[i, j]
                    E[i, i] += fac
            else:
                _schur_prepare(E, Ju, fac, nv, nl, jr, jb, jl, Linv, gl)
            ok = _lu(E, piv, nv)
            if ok:
                # stage 1
                for i in range(n):
                    k1[i] = f0[i] + h * D1 * fx[i]
                _solve(E, piv, k1, nv, nl, jr, Linv, gl, wl)
                # stages 2-6: one right-hand side and one solve each, written once (a single call
                # site of each, so that _fu can be inlined without six copies of it)
                for st in range(2, 7):
                    if st == 2:
                        for i in range(n):
                            ui[i] = u[i] + A21 * k1[i]
                        ts = t + CC2 * h
                    elif st == 3:
                        for i in range(n):
                            ui[i] = u[i] + A31 * k1[i] + A32 * k2[i]
                        ts = t + CC3 * h
                    elif st == 4:
                        for i in range(n):
                            ui[i] = u[i] + A41 * k1[i] + A42 * k2[i] + A43 * k3[i]
                        ts = t + CC4 * h
                    elif st == 5:              # at t + h
                        for i in range(n):
                            ui[i] = u[i] + A51 * k1[i] + A52 * k2[i] + A53 * k3[i] + A54 * k4[i]
                        ts = t + h
                    else:                      # the embedded solution ui + k5, then the final correction k6
                        for i in range(n):
                            ui[i] = ui[i] + k5[i]
                        ts = t + h
                    _fu(c, model, ui, sc, qa + dq * (ts - ta), sy, sx, fi, dummy, zt, ft, Jt, False, n, nl, lD,
                        jl, jb, b1, c2)
                    if st == 2:
                        for i in range(n):
                            k2[i] = fi[i] + (C21 / h) * k1[i] + h * D2 * fx[i]
                        ks = k2
                    elif st == 3:
                        for i in range(n):
                            k3[i] = fi[i] + (C31 * k1[i] + C32 * k2[i]) / h + h * D3 * fx[i]
                        ks = k3
                    elif st == 4:
                        for i in range(n):
                            k4[i] = fi[i] + (C41 * k1[i] + C42 * k2[i] + C43 * k3[i]) / h + h * D4 * fx[i]
                        ks = k4
                    elif st == 5:
                        for i in range(n):
                            k5[i] = fi[i] + (C51 * k1[i] + C52 * k2[i] + C53 * k3[i] + C54 * k4[i]) / h
                        ks = k5
                    else:
                        for i in range(n):
                            k6[i] = fi[i] + (C61 * k1[i] + C62 * k2[i] + C63 * k3[i] + C64 * k4[i]
                                             + C65 * k5[i]) / h
                        ks = k6
                    _solve(E, piv, ks, nv, nl, jr, Linv, gl, wl)
                stats[S_FEV] += 5
                err = 0.0
                if nl == 0:
                    for i in range(n):
                        unew[i] = ui[i] + k6[i]
                        w = atol + rtol * max(abs(u[i]), abs(unew[i]))
                        err += (k6[i] / w) ** 2
                    err = math.sqrt(err / n)
                else:
                    err_l = 0.0
                    for i in range(n):
                        unew[i] = ui[i] + k6[i]
                        w = atol + rtol * max(abs(u[i]), abs(unew[i]))
                        if i < nv:
                            err += (k6[i] / w) ** 2
                        else:
                            err_l += (k6[i] / w) ** 2
                    err = max(math.sqrt(err / nv), math.sqrt(err_l / nl))
                if not math.isfinite(err):
                    ok = False
            if not ok:
                stats[S_REJECT] += 1
                h *= 0.25
                continue
            if err > 1.0:
                stats[S_REJECT] += 1
                h *= max(0.2, 0.9 * err ** -0.25)
                continue
            # -- seat-contact events within the step -------------------------------------------
            for i in range(n):
                znew[i] = unew[i] * sc[i]
                zold[i] = u[i] * sc[i]
            # (sy/sx: the poppet is held, rows frozen; ty/tx: held at its stroke stop, not its seat)
            theta = 2.0
            if not sy and znew[iy] < 0.0:
                th = zold[iy] / (zold[iy] - znew[iy]) if zold[iy] > 0.0 else 0.0
                theta = min(theta, th)
            if not sx and znew[ix] < 0.0:
                th = zold[ix] / (zold[ix] - znew[ix]) if zold[ix] > 0.0 else 0.0
                theta = min(theta, th)
            if not sy and znew[iy] > ymax:            # the main poppet reaches its stop
                th = (ymax - zold[iy]) / (znew[iy] - zold[iy]) if zold[iy] < ymax else 0.0
                theta = min(theta, th)
            if not sx and znew[ix] > xmax:
                th = (xmax - zold[ix]) / (znew[ix] - zold[ix]) if zold[ix] < xmax else 0.0
                theta = min(theta, th)
            if sy and not ty:
                fn = _force_y(c, model, znew)
                if fn > 0.0:
                    fo = _force_y(c, model, zold)
                    th = fo / (fo - fn) if fo < 0.0 else 0.0
                    theta = min(theta, th)
            if sx and not tx:
                fn = _force_x(c, model, znew)
                if fn > 0.0:
                    fo = _force_x(c, model, zold)
                    th = fo / (fo - fn) if fo < 0.0 else 0.0
                    theta = min(theta, th)
            if sy and ty:                             # held at the stop: released when the force reverses
                fn = _force_y(c, model, znew)
                if fn < 0.0:
                    fo = _force_y(c, model, zold)
                    th = fo / (fo - fn) if fo > 0.0 else 0.0
                    theta = min(theta, th)
            if sx and tx:
                fn = _force_x(c, model, znew)
                if fn < 0.0:
                    fo = _force_x(c, model, zold)
                    th = fo / (fo - fn) if fo > 0.0 else 0.0
                    theta = min(theta, th)
            if theta <= 1.0 and (1.0 - theta) * h > evt_tol:
                # retry the step so that it ends just after the first event
                h = theta * h + 0.5 * evt_tol
                continue
            # -- accept ------------------------------------------------------------------
            stats[S_ACCEPT] += 1
            t_new = tb if last else t + h
            if ko < n_out and t_out[ko] <= t_new:
                for i in range(n_cd):         # dense-output coefficients of this step
                    cd2[i] = H21 * k1[i] + H22 * k2[i] + H23 * k3[i] + H24 * k4[i] + H25 * k5[i]
                    cd3[i] = H31 * k1[i] + H32 * k2[i] + H33 * k3[i] + H34 * k4[i] + H35 * k5[i]
                if p1_col >= 0:               # p_1 is linear in the line states: interpolate c1 . u_l
                    pu = 0.0
                    pn = 0.0
                    p2 = 0.0
                    p3 = 0.0
                    for k in range(nl):
                        i = nv + k
                        pu += c1[k] * u[i]
                        pn += c1[k] * unew[i]
                        p2 += c1[k] * (H21 * k1[i] + H22 * k2[i] + H23 * k3[i] + H24 * k4[i] + H25 * k5[i])
                        p3 += c1[k] * (H31 * k1[i] + H32 * k2[i] + H33 * k3[i] + H34 * k4[i] + H35 * k5[i])
            while ko < n_out and t_out[ko] <= t_new:
                th = (t_out[ko] - t) / h
                if th > 1.0:
                    th = 1.0
                for i in range(n_store):
                    out[ko, i] = sc[i] * ((1.0 - th) * u[i] + th * (unew[i] + (1.0 - th) * (cd2[i] + th * cd3[i])))
                if p1_col >= 0:
                    ps_o = sc[0] * ((1.0 - th) * u[0] + th * (unew[0] + (1.0 - th) * (cd2[0] + th * cd3[0])))
                    out[ko, p1_col] = (lD[0, 0] * _q_at(knots_t, knots_q, seg, t_out[ko]) + lD[0, 1] * ps_o
                                       + (1.0 - th) * pu + th * (pn + (1.0 - th) * (p2 + th * p3)))
                # the interpolant of a free poppet near its seat may dip ~1e-12 m below it: clip
                if iy < n_store and out[ko, iy] < 0.0:
                    out[ko, iy] = 0.0
                if ix < n_store and out[ko, ix] < 0.0:
                    out[ko, ix] = 0.0
                if iy < n_store and out[ko, iy] > ymax:      # ... or beyond its stop
                    out[ko, iy] = ymax
                if ix < n_store and out[ko, ix] > xmax:
                    out[ko, ix] = xmax
                ko += 1
            t = t_new
            for i in range(n):
                u[i] = unew[i]
            have_jac = False
            if theta <= 1.0:
                # apply the events at the end of the step
                stats[S_EVENTS] += 1
                if not sy and znew[iy] < 0.0:
                    stats[S_NSEATY] += 1
                    if t_new >= c[I_TW]:
                        stats[S_WSEATY] += 1
                    vr = -c[I_REST] * znew[iy + 1]           # rebound velocity, -e v
                    u[iy] = 0.0
                    znew[iy] = 0.0
                    if vr >= V_REBOUND_MIN:
                        u[iy + 1] = vr / sc[iy + 1]          # bounce: free, leaving the seat
                        znew[iy + 1] = vr
                    else:
                        u[iy + 1] = 0.0
                        znew[iy + 1] = 0.0
                        sy = _force_y(c, model, znew) <= 0.0     # perfectly inelastic impact
                elif not sy and znew[iy] > ymax:
                    stats[S_NSTOPY] += 1
                    vr = -c[I_REST] * znew[iy + 1]
                    u[iy] = ymax / sc[iy]
                    znew[iy] = ymax
                    if vr <= -V_REBOUND_MIN:
                        u[iy + 1] = vr / sc[iy + 1]          # bounce off the stop
                        znew[iy + 1] = vr
                    else:
                        u[iy + 1] = 0.0
                        znew[iy + 1] = 0.0
                        sy = _force_y(c, model, znew) >= 0.0     # held at the stop
                        ty = sy
                elif sy and not ty and _force_y(c, model, znew) > 0.0:
                    sy = False                               # lift-off
                elif sy and ty and _force_y(c, model, znew) < 0.0:
                    sy = False                               # release from the stop
                    ty = False
                if not sx and znew[ix] < 0.0:
                    stats[S_NSEATX] += 1
                    if t_new >= c[I_TW]:
                        stats[S_WSEATX] += 1
                    vr = -c[I_REST] * znew[ix + 1]
                    u[ix] = 0.0
                    znew[ix] = 0.0
                    if vr >= V_REBOUND_MIN:
                        u[ix + 1] = vr / sc[ix + 1]
                        znew[ix + 1] = vr
                    else:
                        u[ix + 1] = 0.0
                        znew[ix + 1] = 0.0
                        sx = _force_x(c, model, znew) <= 0.0
                elif not sx and znew[ix] > xmax:
                    stats[S_NSTOPX] += 1
                    vr = -c[I_REST] * znew[ix + 1]
                    u[ix] = xmax / sc[ix]
                    znew[ix] = xmax
                    if vr <= -V_REBOUND_MIN:
                        u[ix + 1] = vr / sc[ix + 1]
                        znew[ix + 1] = vr
                    else:
                        u[ix + 1] = 0.0
                        znew[ix + 1] = 0.0
                        sx = _force_x(c, model, znew) >= 0.0
                        tx = sx
                elif sx and not tx and _force_x(c, model, znew) > 0.0:
                    sx = False
                elif sx and tx and _force_x(c, model, znew) < 0.0:
                    sx = False
                    tx = False
            ok_state = True
            for i in range(n):
                if not math.isfinite(u[i]):
                    ok_state = False
            if not ok_state:
                status = NONFINITE
                break
            if abs(znew[0]) > 1e10:
                status = DIVERGED
                break
            pmin = _pmin(c, model, znew, pmin)
            fac_h = 0.9 * err ** -0.25 if err > 0.0 else 6.0
            h *= min(6.0, max(0.2, fac_h))
        if status != OK:
            break
    stats[S_STATUS] = status
    stats[S_STEPS] = nsteps
    stats[S_TLAST] = t
    stats[S_HLAST] = h
    stats[S_PMIN] = pmin
    stats[S_SEATY] = 1.0 if sy and not ty else 0.0
    stats[S_SEATX] = 1.0 if sx and not tx else 0.0
    stats[S_STOPY] = 1.0 if ty else 0.0
    stats[S_STOPX] = 1.0 if tx else 0.0
    for i in range(n):
        zf[i] = u[i] * sc[i]
    return status


@njit(cache=True, parallel=True, error_model="numpy")
def integrate_many(C, model, Z0, SEAT0, knots_t, knots_q, t_out, rtol, atol, sc_all, h_init, h_max,
                   max_steps, evt_tol, OUT, STATS, ZF, NL, LA, LB, LC, LD, p1_col):
    """:func:`integrate_rodas` over many parameter sets in parallel (``prange``).

    ``C`` (m, NC), ``Z0`` (m, n), ``SEAT0`` (m, 2), ``sc_all`` (m, n), ``OUT``
    (m, len(t_out), n_store), ``STATS`` (m, NSTAT), ``ZF`` (m, n); the line of each run:
    ``NL`` (m,) its number of states, ``LA``, ``LB`` (m, nl_max, 2), ``LC`` (m, 2, nl_max),
    ``LD`` (m, 2, 2), padded to the largest ``nl_max`` (``n = nv + nl_max``)."""
    m = C.shape[0]
    for r in prange(m):
        integrate_rodas(C[r], model, Z0[r], SEAT0[r], knots_t, knots_q, t_out, rtol, atol, sc_all[r],
                        h_init, h_max, max_steps, evt_tol, OUT[r], STATS[r], ZF[r], NL[r], LA[r], LB[r], LC[r],
                        LD[r], p1_col)


# -- the paper's approach: fixed-step Dormand-Prince (ode45's formula) ---------------------------
@njit(cache=True, error_model="numpy")
def integrate_fixed(c, model, z0, seat0, knots_t, knots_q, t_out, dt, out, stats, zf):
    """Fixed-step Dormand-Prince 5 (the paper's Sec. 5.1 approach) with seat and stop projection.

    After every step a poppet below its seat is put on it with zero velocity
    (seated if the net force holds it there); a seated poppet is released when its
    net force becomes positive.  With a coefficient of restitution ``e = c[I_REST] > 0`` it
    leaves with ``-e v`` instead (if faster than :data:`V_REBOUND_MIN`); a poppet beyond its
    stroke stop is projected onto it likewise (held while the net force pushes it there).  Output by linear interpolation between steps.
    Returns the status code (``DIVERGED`` when the explicit method blows up)."""
    n = z0.shape[0]
    # the work arrays, owned here for the whole run; the core borrows them (see _borrowed)
    z = z0.copy()
    zs = np.empty(n)
    K = np.empty((6, n))
    ft = np.empty(n)
    dummy = np.empty((n, n))
    zprev = np.empty(n)
    return _fixed_core(c, model, z0, seat0, knots_t, knots_q, t_out, dt, out, stats, zf, z, zs, K, ft, dummy, zprev)


@njit(cache=True, error_model="numpy")
def _fixed_core(c, model, z0, seat0, knots_t, knots_q, t_out, dt, out, stats, zf, z, zs, K, ft, dummy, zprev):
    """The body of :func:`integrate_fixed` on arrays borrowed from it (see :func:`_rodas_core`)."""
    c = _borrowed(c)
    z0 = _borrowed(z0)
    seat0 = _borrowed(seat0)
    knots_t = _borrowed(knots_t)
    knots_q = _borrowed(knots_q)
    t_out = _borrowed(t_out)
    out = _borrowed(out)
    stats = _borrowed(stats)
    zf = _borrowed(zf)
    z = _borrowed(z)
    zs = _borrowed(zs)
    K = _borrowed(K)
    ft = _borrowed(ft)
    dummy = _borrowed(dummy)
    zprev = _borrowed(zprev)
    n = z0.shape[0]
    n_store = out.shape[1]
    iy = 3 if model == 0 else 2
    ix = iy + 2
    sy = seat0[0] != 0
    sx = seat0[1] != 0
    ty = False
    tx = False
    ymax = c[I_YMAX]
    xmax = c[I_XMAX]
    for s in range(NSTAT):
        stats[s] = 0.0
    n_out = t_out.shape[0]
    ko = 0
    t = knots_t[0]
    while ko < n_out and t_out[ko] <= t:
        for i in range(n_store):
            out[ko, i] = z[i]
        ko += 1
    status = OK
    nsteps = 0
    pmin = _pmin(c, model, z0, 1e300)
    for seg in range(knots_t.shape[0] - 1):
        ta = knots_t[seg]
        tb = knots_t[seg + 1]
        if tb <= ta:
            continue
        qa = knots_q[seg]
        dq = (knots_q[seg + 1] - qa) / (tb - ta)
        m = int(math.ceil((tb - ta) / dt - 1e-9))
        h = (tb - ta) / m
        for k in range(m):
            t0 = ta + k * h
            for st in range(6):
                for i in range(n):
                    acc = z[i]
                    for j in range(st):
                        acc += h * DP_A[st - 1][j] * K[j, i]
                    zs[i] = acc
                rhs_jac(c, model, zs, qa + dq * (t0 + DP_C[st] * h - ta), sy, sx, ft, dummy, False)
                for i in range(n):
                    K[st, i] = ft[i]
            for i in range(n):
                zprev[i] = z[i]
                acc = z[i]
                for st in range(6):
                    acc += h * DP_B[st] * K[st, i]
                z[i] = acc
            nsteps += 1
            bad = False
            for i in range(n):
                if not math.isfinite(z[i]):
                    bad = True
            if bad:
                status = NONFINITE
            elif abs(z[0]) > 1e10 or abs(z[1]) > 1e10:
                status = DIVERGED
            if status != OK:
                t = t0 + h
                break
            # seat and stop projection (impact law as in integrate_rodas: v -> -e v, held below V_REBOUND_MIN)
            t1 = tb if k == m - 1 else t0 + h
            if not sy and z[iy] < 0.0:
                vr = -c[I_REST] * z[iy + 1]
                z[iy] = 0.0
                stats[S_NSEATY] += 1
                if t1 >= c[I_TW]:
                    stats[S_WSEATY] += 1
                if vr >= V_REBOUND_MIN:
                    z[iy + 1] = vr
                else:
                    z[iy + 1] = 0.0
                    sy = _force_y(c, model, z) <= 0.0
                stats[S_EVENTS] += 1
            elif not sy and z[iy] > ymax:
                vr = -c[I_REST] * z[iy + 1]
                z[iy] = ymax
                stats[S_NSTOPY] += 1
                if vr <= -V_REBOUND_MIN:
                    z[iy + 1] = vr
                else:
                    z[iy + 1] = 0.0
                    sy = _force_y(c, model, z) >= 0.0
                    ty = sy
                stats[S_EVENTS] += 1
            elif sy and not ty and _force_y(c, model, z) > 0.0:
                sy = False
                stats[S_EVENTS] += 1
            elif sy and ty and _force_y(c, model, z) < 0.0:
                sy = False
                ty = False
                stats[S_EVENTS] += 1
            if not sx and z[ix] < 0.0:
                vr = -c[I_REST] * z[ix + 1]
                z[ix] = 0.0
                stats[S_NSEATX] += 1
                if t1 >= c[I_TW]:
                    stats[S_WSEATX] += 1
                if vr >= V_REBOUND_MIN:
                    z[ix + 1] = vr
                else:
                    z[ix + 1] = 0.0
                    sx = _force_x(c, model, z) <= 0.0
                stats[S_EVENTS] += 1
            elif not sx and z[ix] > xmax:
                vr = -c[I_REST] * z[ix + 1]
                z[ix] = xmax
                stats[S_NSTOPX] += 1
                if vr <= -V_REBOUND_MIN:
                    z[ix + 1] = vr
                else:
                    z[ix + 1] = 0.0
                    sx = _force_x(c, model, z) >= 0.0
                    tx = sx
                stats[S_EVENTS] += 1
            elif sx and not tx and _force_x(c, model, z) > 0.0:
                sx = False
                stats[S_EVENTS] += 1
            elif sx and tx and _force_x(c, model, z) < 0.0:
                sx = False
                tx = False
                stats[S_EVENTS] += 1
            pmin = _pmin(c, model, z, pmin)
            while ko < n_out and t_out[ko] <= t1:
                th = (t_out[ko] - t0) / h
                for i in range(n_store):
                    out[ko, i] = (1.0 - th) * zprev[i] + th * z[i]
                ko += 1
            t = t1
        if status != OK:
            break
    stats[S_STATUS] = status
    stats[S_STEPS] = nsteps
    stats[S_ACCEPT] = nsteps
    stats[S_FEV] = 6 * nsteps
    stats[S_TLAST] = t
    stats[S_HLAST] = dt
    stats[S_PMIN] = pmin
    stats[S_SEATY] = 1.0 if sy and not ty else 0.0
    stats[S_SEATX] = 1.0 if sx and not tx else 0.0
    stats[S_STOPY] = 1.0 if ty else 0.0
    stats[S_STOPX] = 1.0 if tx else 0.0
    for i in range(n):
        zf[i] = z[i]
    return status


# -- step metrics (definitions in reliefvalve_lti.simulation.metrics) -----------------------------
M_FINAL, M_REACH, M_SETTLE, M_OVERSHOOT, M_PEAK, M_RIPPLE, M_FREQ, M_DOMFREQ = range(8)
NM = 8
METRIC_KEYS = ("final_p_s", "reach_time", "settling_time", "overshoot", "peak_p_s", "ripple",
               "oscillation_frequency", "dominant_frequency")


@njit(cache=True, error_model="numpy")
def _fft(re, im):
    """In-place iterative radix-2 FFT of ``re + i im`` (length a power of 2), sign ``exp(-i ...)``."""
    n = re.shape[0]
    j = 0
    for i in range(1, n):
        bit = n >> 1
        while j & bit:
            j ^= bit
            bit >>= 1
        j |= bit
        if i < j:
            re[i], re[j] = re[j], re[i]
            im[i], im[j] = im[j], im[i]
    size = 2
    while size <= n:
        ang = -2.0 * math.pi / size
        wr, wi = math.cos(ang), math.sin(ang)
        half = size // 2
        for start in range(0, n, size):
            cr, ci = 1.0, 0.0
            for k in range(half):
                a = start + k
                b = a + half
                tr = cr * re[b] - ci * im[b]
                ti = cr * im[b] + ci * re[b]
                re[b] = re[a] - tr
                im[b] = im[a] - ti
                re[a] += tr
                im[a] += ti
                cr, ci = cr * wr - ci * wi, cr * wi + ci * wr
        size *= 2


@njit(cache=True, error_model="numpy")
def dominant_frequency_kernel(t, p, w0):
    """Dominant angular frequency [rad/s] of ``p`` over the samples ``w0 ..`` of ``t`` [s].

    The window is resampled linearly onto ``N`` (the next power of 2 of its sample count)
    uniform points, its mean and linear trend removed, a Hann window applied; the peak of the FFT magnitude
    (bins 2 .. N/2 - 2, i.e. at least two periods in the window) is refined by a parabola
    through the logarithms of the peak bin and its neighbours.  NaN for fewer than 8 samples
    or a flat window."""
    n = t.shape[0]
    nw = n - w0
    if nw < 8:
        return math.nan
    T = t[n - 1] - t[w0]
    if not T > 0.0:
        return math.nan
    N = 8
    while N < nw:
        N *= 2
    re = np.empty(N)
    im = np.zeros(N)
    d = T / (N - 1)
    j = w0
    mean = 0.0
    for i in range(N):
        ti = t[w0] + i * d if i < N - 1 else t[n - 1]
        while j < n - 2 and t[j + 1] < ti:
            j += 1
        dt = t[j + 1] - t[j]
        fr = (ti - t[j]) / dt if dt > 0.0 else 0.0
        if fr < 0.0:
            fr = 0.0
        elif fr > 1.0:
            fr = 1.0
        re[i] = p[j] + fr * (p[j + 1] - p[j])
        mean += re[i]
    mean /= N
    sxy = 0.0                                   # least-squares trend: slope over the centred index
    sxx = 0.0
    for i in range(N):
        xi = i - 0.5 * (N - 1)
        sxy += xi * (re[i] - mean)
        sxx += xi * xi
    slope = sxy / sxx
    for i in range(N):
        re[i] = (re[i] - mean - slope * (i - 0.5 * (N - 1))) * (0.5 - 0.5 * math.cos(2.0 * math.pi * i / (N - 1)))
    _fft(re, im)
    kbest = -1
    best = 0.0
    for k in range(2, N // 2 - 1):
        a = re[k] * re[k] + im[k] * im[k]
        if a > best:
            best = a
            kbest = k
    if kbest < 0 or not best > 0.0:
        return math.nan
    la = 0.5 * math.log(max(re[kbest - 1] ** 2 + im[kbest - 1] ** 2, 1e-300))
    lb = 0.5 * math.log(best)
    lg = 0.5 * math.log(max(re[kbest + 1] ** 2 + im[kbest + 1] ** 2, 1e-300))
    den = la - 2.0 * lb + lg
    delta = 0.5 * (la - lg) / den if den < 0.0 else 0.0
    return 2.0 * math.pi * (kbest + delta) / (N * d)


@njit(cache=True, error_model="numpy")
def metrics_kernel(t, p, t0, window, out):
    """Metrics of one ``p_s`` trace ``p`` [Pa] at times ``t`` [s] into ``out`` (NM,).

    ``t0``: time of the step [s]; ``window``: length of the final window [s].  See
    :func:`reliefvalve_lti.simulation.metrics.step_metrics` for the definitions."""
    n = t.shape[0]
    w0 = 0
    while w0 < n - 1 and t[w0] < t[n - 1] - window - 1e-12:
        w0 += 1
    s = 0.0
    lo = math.inf
    hi = -math.inf
    for i in range(w0, n):
        s += p[i]
        lo = min(lo, p[i])
        hi = max(hi, p[i])
    final = s / (n - w0)
    ripple = hi - lo
    a0 = 0
    while a0 < n - 1 and t[a0] < t0:
        a0 += 1
    peak = -math.inf
    for i in range(a0, n):
        peak = max(peak, p[i])
    af = abs(final)
    i0 = a0 - 1 if a0 > 0 and t[a0] > t0 else a0
    p_start = p[i0]             # the level at the step: the last sample at or before t0
    down = p_start > final      # a downward step: the metrics mirrored about the final value
    if down:
        trough = math.inf
        for i in range(a0, n):
            trough = min(trough, p[i])
        overshoot = max(final - trough, 0.0) / af if af > 0 else math.nan
        thr = final + 0.02 * (p_start - final)
    else:
        overshoot = max(peak - final, 0.0) / af if af > 0 else math.nan
        thr = 0.98 * final
    reach = math.nan
    for i in range(a0, n):
        if (p[i] <= thr) if down else (p[i] >= thr):
            if i == a0:
                reach = t[i] - t0
            else:
                reach = t[i - 1] + (thr - p[i - 1]) / (p[i] - p[i - 1]) * (t[i] - t[i - 1]) - t0
            break
    band = 0.02 * af
    last = -1
    for i in range(n - 1, a0 - 1, -1):
        if abs(p[i] - final) > band:
            last = i
            break
    if last < 0:
        settle = 0.0
    elif last >= w0:            # leaves the band within the final window: not settled in the run
        settle = math.nan
    else:
        p0, p1 = p[last], p[last + 1]
        edge = final + (band if p0 > final else -band)
        frac = (edge - p0) / (p1 - p0) if p1 != p0 else 1.0
        frac = min(max(frac, 0.0), 1.0)
        settle = t[last] + frac * (t[last + 1] - t[last]) - t0
    # sustained oscillation in the window
    nw = n - w0
    half = nw // 2
    lo1, hi1, lo2, hi2 = math.inf, -math.inf, math.inf, -math.inf
    for i in range(w0, w0 + half):
        lo1 = min(lo1, p[i])
        hi1 = max(hi1, p[i])
    for i in range(w0 + half, n):
        lo2 = min(lo2, p[i])
        hi2 = max(hi2, p[i])
    freq = math.nan
    if ripple >= 1e-3 * af and (hi2 - lo2) >= 0.5 * (hi1 - lo1):
        count = 0
        tc_first = 0.0
        tc_last = 0.0
        for i in range(w0, n - 1):
            d0 = p[i] - final
            d1 = p[i + 1] - final
            if (d0 < 0.0) != (d1 < 0.0):
                tc = t[i] + d0 / (d0 - d1) * (t[i + 1] - t[i])
                if count == 0:
                    tc_first = tc
                tc_last = tc
                count += 1
        if count >= 3 and tc_last > tc_first:
            freq = 2.0 * math.pi * 0.5 * (count - 1) / (tc_last - tc_first)
    out[M_FINAL] = final
    out[M_REACH] = reach
    out[M_SETTLE] = settle
    out[M_OVERSHOOT] = overshoot
    out[M_PEAK] = peak
    out[M_RIPPLE] = ripple
    out[M_FREQ] = freq
    out[M_DOMFREQ] = dominant_frequency_kernel(t, p, w0) if ripple >= 1e-3 * af else math.nan


@njit(cache=True, parallel=True, error_model="numpy")
def metrics_many(t, P, t0, window, OUT):
    """:func:`metrics_kernel` over the rows of ``P`` (m, len(t)) into ``OUT`` (m, NM)."""
    for r in prange(P.shape[0]):
        metrics_kernel(t, P[r], t0, window, OUT[r])


@njit(cache=True, parallel=True, error_model="numpy")
def integrate_many_metrics(C, model, Z0, SEAT0, knots_t, knots_q, t_out, rtol, atol, sc_all, h_init, h_max,
                           max_steps, evt_tol, t0, window, METRICS, STATS, ZF, NL, LA, LB, LC, LD):
    """Metrics-only batch: :func:`integrate_rodas` then :func:`metrics_kernel` per run, in
    parallel; the ``p_s`` trace of each run lives only in a per-run work array.  The line
    arrays as :func:`integrate_many`."""
    m = C.shape[0]
    n_out = t_out.shape[0]
    for r in prange(m):
        work = np.empty((n_out, 1))
        integrate_rodas(C[r], model, Z0[r], SEAT0[r], knots_t, knots_q, t_out, rtol, atol, sc_all[r],
                        h_init, h_max, max_steps, evt_tol, work, STATS[r], ZF[r], NL[r], LA[r], LB[r], LC[r],
                        LD[r], -1)
        metrics_kernel(t_out, work[:, 0], t0, window, METRICS[r])
