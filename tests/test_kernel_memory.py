"""Memory discipline of the compiled simulator: its bodies work on borrowed views of their arrays
(``kernels._borrowed``, no reference counting inside a step), so check that a run neither leaks
nor frees what it does not own: numba's allocation statistics balance, the caller's arrays keep
their Python reference counts, and repeated runs (serial and in the parallel batch kernel) give
the same numbers."""
import sys

import numpy as np
import pytest

from reliefvalve_lti import ValveParameters
from reliefvalve_lti.circuit import Circuit
from reliefvalve_lti.simulation import simulate_batch, simulate_step, warm_up


@pytest.fixture(scope="module", autouse=True)
def _compiled():
    warm_up("rodas4")
    warm_up("fixed-rk")


def _nrt_balance(fn):
    """meminfo allocations minus frees over a call of ``fn`` (numba's runtime statistics)."""
    from numba.core.runtime import _nrt_python as nrt, rtsys
    enabled = nrt.memsys_stats_enabled()
    nrt.memsys_enable_stats()
    try:
        before = rtsys.get_allocation_stats()
        fn()
        after = rtsys.get_allocation_stats()
    finally:
        if not enabled:
            nrt.memsys_disable_stats()
    return (after.mi_alloc - before.mi_alloc) - (after.mi_free - before.mi_free)


def test_a_run_frees_every_work_array():
    """A step of the isolated valve, behind a line, and the fixed-step method: every array the
    kernels allocate is freed again (the borrowed views allocate nothing)."""
    p = ValveParameters(V_A=100e-6)
    runs = [lambda: simulate_step(None, t_end=0.08),
            lambda: simulate_step(p, circuit=Circuit(line_length=2.0), t_end=0.08),
            lambda: simulate_step(None, method="fixed-rk", t_end=0.052),
            lambda: simulate_batch(ValveParameters.batch(V_A=[15e-6, 1.5e-3]), model="contrast")]
    for run in runs:
        run()                                       # first call: lazily created objects
        assert _nrt_balance(run) == 0


def test_the_callers_arrays_keep_their_references_and_values():
    from reliefvalve_lti.simulation import kernels as K
    from reliefvalve_lti.simulation.solvers import kernel_constants, state_scales, NoLine
    c = kernel_constants(ValveParameters())
    z0, seat = np.zeros(7), np.ones(2, dtype=np.int64)
    times, flows = np.array([0.0, 0.05, 0.05, 0.08]), np.array([0.0, 0.0, 1.5e-3, 1.5e-3])
    t_out, sc = np.linspace(0.0, 0.08, 801), state_scales("original")
    nol = NoLine(1)
    inputs = (c, z0, seat, times, flows, t_out, sc)
    copies = [a.copy() for a in inputs]
    counts = [sys.getrefcount(a) for a in inputs]
    outs = []
    for _ in range(3):
        out, stats, zf = np.zeros((801, 7)), np.zeros(K.NSTAT), np.zeros(7)
        status = K.integrate_rodas(c, 0, z0, seat, times, flows, t_out, 1e-6, 1e-6, sc, 1e-7, 1e-2, 10 ** 6, 1e-9,
                                   out, stats, zf, 0, nol.A[0], nol.B[0], nol.C[0], nol.D[0], -1)
        assert status == K.OK
        outs.append((out, stats[K.S_STEPS], zf))
    assert [sys.getrefcount(a) for a in inputs] == counts
    for a, b in zip(inputs, copies):
        assert np.array_equal(a, b)                  # read-only inputs untouched
    for out, steps, zf in outs[1:]:
        assert np.array_equal(out, outs[0][0]) and steps == outs[0][1] and np.array_equal(zf, outs[0][2])
    assert outs[0][0][-1, 0] > 1e7                   # p_s after the step to 90 L/min (about 23 MPa)


def test_parallel_batch_equals_single_runs():
    """The batch kernel (prange over the runs, the views of one shared constants matrix) gives
    each run's metrics exactly as the single-run kernel does."""
    b = ValveParameters.batch(V_A=np.geomspace(5e-6, 3e-3, 12), E=np.geomspace(0.3e9, 2e9, 12))
    res = simulate_batch(b, model="original")
    again = simulate_batch(b, model="original")
    for k in ("ripple", "reach_time", "pilot_seat_impacts"):
        assert np.array_equal(res.metrics[k], again.metrics[k], equal_nan=True), k
    for i in (0, 5, 11):
        m = simulate_step(b[i], model="original", t_end=float(res.t[-1])).metrics
        assert res.metrics["ripple"][i] == pytest.approx(m["ripple"], rel=1e-9, abs=1e-9)
        assert res.metrics["pilot_seat_impacts"][i] == m["pilot_seat_impacts"]
