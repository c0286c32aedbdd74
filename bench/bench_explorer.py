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

    python bench/bench_explorer.py [N]
"""
import statistics
import subprocess
import sys
import time

import numpy as np

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.explorer import Explorer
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
    return m_lin, m_stp, m_nv, cli


if __name__ == "__main__":
    main(*(int(a) for a in sys.argv[1:2]))
