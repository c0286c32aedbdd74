"""Benchmark: one explorer update per slider move, linear views and step view timed separately.

A drag of the d_r2 slider over 50 positions (0.3 to 1.6 mm at 90 L/min).  Each update is what the
server does for one slider value: the explorer's callback (``Explorer.linear`` or
``Explorer.step``) and writing its result into the page's Bokeh models (detached from any
document, so no browser time is counted).  Baselines in the same run:

* the naive recomputation a user would write with the library's one-shot analyses: for every
  value, ``stability_analysis`` (both views, margins, metrics), ``classify`` (Condition I/II)
  and ``bode_data`` of the loops; timed over the first 10 positions;
* the separate CLI calls (``reliefvalve margins``, ``condition``, ``simulate step``), each a new
  process, timed once.

With an inlet line: a drag of the line-length slider over 50 positions (0.2 to 10 m, 16 mm bore,
d_r2 = 0.8 mm), the linear views of the valve coupled with the modal line, and the worst corner of
the sliders' ranges (10 m x 12 mm, the largest modal line model) timed 10 times.  Its baseline:
the library's one-shot circuit analyses for every position, ``circuit_stability`` (eigenvalues
and Nyquist) and python-control's frequency response of ``p_s/Q`` of ``state_space(circuit=)``
on the same 400 frequencies; timed over every 10th position (5 of them, 0.2 to 8 m).

    python bench/bench_explorer.py [N]
"""
import statistics
import subprocess
import sys
import time

import numpy as np

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.circuit_stability import circuit_stability
from reliefvalve_lti.explorer import DEFAULT_OMEGA, Explorer
from reliefvalve_lti.linear_model import state_space
from reliefvalve_lti.loops import bode_data, loop_transfer_functions
from reliefvalve_lti.margins import stability_analysis
from reliefvalve_lti.normalisation import classify
from reliefvalve_lti.units import from_lpm, from_mm

TARGET = 0.200   # [s] per update of the linear views, on the 2-core machine


def _models():
    try:
        from reliefvalve_lti.plotting import explorer as app
        return app, app.make_models()
    except ImportError:      # without the 'explore' extra: time the callbacks alone
        return None, None


def naive(d_r2_mm, flow_lpm=90.0):
    p = ValveParameters().replace(d_r2=from_mm(d_r2_mm))
    q = from_lpm(flow_lpm)
    s = stability_analysis(p, flow=q)
    c = classify(p, flow=q)
    tfs = loop_transfer_functions(p, flow=q)
    b = bode_data({"main": tfs["main-original"], "pilot": tfs["pilot-original"]}, omega=np.logspace(0, 6, 400))
    return s, c, b


def naive_line(length_m, bore_mm=16.0):
    import control
    c = Circuit(line_length=length_m, line_diameter=from_mm(bore_mm))
    r = circuit_stability(circuit=c)
    sys = state_space(circuit=c)
    h = control.frequency_response(sys[sys.output_labels.index("p_s"), 0], DEFAULT_OMEGA)
    return r, h


def _timed_linear(ex, app, models, values):
    out = []
    for v in values:
        t0 = time.perf_counter()
        r = ex.linear(v)
        if app is not None:
            app.draw_linear(r, models)
        out.append(time.perf_counter() - t0)
        if isinstance(r, str):
            raise RuntimeError(f"{v}: {r}")
    return out


def with_line(ex, app, models, n):
    lengths = np.round(np.linspace(0.2, 10.0, n), 3)
    values = [dict(ex.values, line_length=float(L), line_diameter=16.0) for L in lengths]
    _timed_linear(ex, app, models, values[:1])                      # warm
    lin = _timed_linear(ex, app, models, values)
    worst = _timed_linear(ex, app, models, [dict(ex.values, line_length=10.0, line_diameter=12.0)] * 10)
    naive_line(0.2)
    nv = []
    for L in lengths[::10]:
        t0 = time.perf_counter()
        naive_line(float(L))
        nv.append(time.perf_counter() - t0)
    return lin, worst, nv


def cli_seconds(args):
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "reliefvalve_lti", *args], check=True, capture_output=True)
    return time.perf_counter() - t0


def main(n=50):
    ex = Explorer()
    app, models = _models()
    values = [dict(ex.values, d_r2=float(d)) for d in np.round(np.linspace(0.3, 1.6, n), 3)]
    ex.linear(values[0]), ex.step(values[0])          # warm: lambdify, compiled kernels
    if app is not None:
        app.draw_linear(ex.linear(values[0]), models)
        app.draw_step(ex.step(values[0]), models)
    lin, stp = [], []
    for v in values:
        t0 = time.perf_counter()
        r = ex.linear(v)
        if app is not None:
            app.draw_linear(r, models)
        lin.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        r = ex.step(v)
        if app is not None:
            app.draw_step(r, models)
        stp.append(time.perf_counter() - t0)
    naive(0.8)
    nv = []
    for v in values[:10]:
        t0 = time.perf_counter()
        naive(v["d_r2"])
        nv.append(time.perf_counter() - t0)
    line_lin, line_worst, line_nv = with_line(ex, app, models, n)
    cli = {" ".join(a): cli_seconds(a) for a in (["margins"], ["condition"], ["simulate", "step"])}
    m_lin, m_stp, m_nv = statistics.median(lin), statistics.median(stp), statistics.median(nv)
    what = "callback + Bokeh models" if app is not None else "callback only (no 'explore' extra)"
    print(f"slider moves: {n} (d_r2 0.3 to 1.6 mm at 90 L/min); per update: {what}")
    print(f"linear views (poles, modes, Bode of main/pilot loops and p_s/Q, verdict): median {1e3 * m_lin:.1f} ms, "
          f"max {1e3 * max(lin):.1f} ms; target < {1e3 * TARGET:.0f} ms: {'met' if m_lin < TARGET else 'MISSED'}")
    print(f"step view (nonlinear step 0 -> 90 L/min, 150 ms, metrics): median {1e3 * m_stp:.1f} ms, "
          f"max {1e3 * max(stp):.1f} ms")
    print(f"naive recomputation (stability_analysis + classify + bode_data), 10 moves: median {1e3 * m_nv:.0f} ms; "
          f"ratio naive / linear views: {m_nv / m_lin:.0f}x")
    print("separate CLI calls (new process each): " + ", ".join(f"`reliefvalve {k}` {v:.1f} s" for k, v in cli.items())
          + f"; together {sum(cli.values()):.1f} s per slider position")
    m_ll, m_lw, m_lnv = statistics.median(line_lin), statistics.median(line_worst), statistics.median(line_nv)
    print(f"with an inlet line, {n} moves of the line length (0.2 to 10 m, 16 mm bore): linear views (coupled "
          f"valve + modal line poles and modes, Bode, verdict): median {1e3 * m_ll:.1f} ms, max "
          f"{1e3 * max(line_lin):.1f} ms; target < {1e3 * TARGET:.0f} ms: {'met' if m_ll < TARGET else 'MISSED'}")
    print(f"with an inlet line, the largest model of the slider ranges (10 m x 12 mm bore), 10 updates: median "
          f"{1e3 * m_lw:.1f} ms, max {1e3 * max(line_worst):.1f} ms; target < {1e3 * TARGET:.0f} ms: "
          f"{'met' if m_lw < TARGET else 'MISSED'}")
    print(f"naive recomputation with a line (circuit_stability + python-control frequency response of p_s/Q), "
          f"every 10th move: median {1e3 * m_lnv:.0f} ms; ratio naive / linear views: {m_lnv / m_ll:.0f}x")
    return m_lin, m_stp, m_nv, cli, m_ll, m_lw, m_lnv


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
