"""Step metrics of a simulated inlet-pressure response (time domain, SI units).

Not to be confused with the closed-loop frequency-domain metrics of
:mod:`reliefvalve_lti.margins`.  One implementation of the definitions below, the
compiled :func:`reliefvalve_lti.simulation.kernels.metrics_kernel`, serves single runs
(:func:`step_metrics`), stored traces (:func:`metrics_arrays`) and metrics-only batches.

Definitions
-----------
With ``t_0`` the time of the step (ramp: its start), ``W`` the window (default
the last 20 ms of the run):

``final_p_s`` [Pa]
    Mean of ``p_s`` over the last ``W`` (the set value the valve settles at).
``reach_time`` [s]
    From ``t_0`` until ``p_s`` first reaches 98 % of ``final_p_s`` (linear
    interpolation between samples); NaN if it never does.  The paper's "response
    time" (Sec. 5.4).  For a downward step (``p_s(t_0)``, the last sample at or before
    ``t_0``, above ``final_p_s``): until ``p_s`` first comes down to within 2 % of the
    step of ``final_p_s``.
``settling_time`` [s]
    From ``t_0`` until ``p_s`` enters the band ``final_p_s +- 2 %`` for the last time
    (0 if it never leaves it after ``t_0``); NaN if it leaves the band within the
    last ``W`` (the valve has not settled in the run: e.g. it oscillates or chatters).
``overshoot`` [-]
    ``(max p_s after t_0 - final_p_s) / final_p_s``, 0 if there is none; for a
    downward step the undershoot ``(final_p_s - min p_s after t_0) / final_p_s``.
``peak_p_s`` [Pa]
    ``max p_s`` after ``t_0``.
``ripple`` [Pa]
    Peak-to-peak of ``p_s`` over the last ``W``: the paper's "pressure fluctuation
    amplitude" (Sec. 5.3).
``oscillation_frequency`` [rad/s]
    Of a sustained oscillation of ``p_s`` in the last ``W``, from the crossings of its
    mean; NaN when there is none (ripple below ``1e-3 final_p_s``, or the second half
    of the window has less than half the ripple of the first, i.e. a decaying
    transient).
``min_pressure`` [Pa]
    Lowest chamber pressure over the run (the model has no cavitation; negative
    values flag a transient outside its validity).
``dominant_frequency`` [rad/s]
    The peak of the spectrum of ``p_s`` over the last ``W``: the window resampled
    linearly onto ``N`` uniform points (``N`` the next power of 2 of its sample count),
    mean and least-squares linear trend removed, Hann window, FFT; the largest bin among ``2 .. N/2 - 2`` (at least two
    periods in the window) refined by a parabola through the logarithms of its magnitude
    and its two neighbours.  Within 0.3 % of a pure sine with five or more periods in the
    window.  NaN under the same amplitude threshold as ``oscillation_frequency`` (ripple
    below ``1e-3 final_p_s``); unlike it, also defined for a decaying oscillation.
``main_seat_impacts``, ``pilot_seat_impacts`` [count]
    Impacts of the main / pilot poppet on its seat over the run (every arrival, with or
    without rebound; see the impact law in :mod:`reliefvalve_lti.simulation`).
``main_stop_impacts``, ``pilot_stop_impacts`` [count]
    Impacts on the stroke stops ``y_max`` / ``x_max`` (0 without stops).
``chatter`` [flag, 1.0 or 0.0]
    1 when a poppet hits its seat at least :data:`CHATTER_IMPACTS` (3) times within the
    last ``W`` while the pressure oscillates (ripple at least :data:`CHATTER_RIPPLE`
    ``= 1e-3`` of ``final_p_s``): the repeated seat impacts of a chattering valve, as
    opposed to one closing or a smooth limit cycle clear of the seats.
"""
from __future__ import annotations

import numpy as np

from ..errors import SimulationError

__all__ = ["step_metrics", "metrics_arrays", "impact_metrics", "METRIC_NAMES", "METRIC_UNITS", "WINDOW",
           "CHATTER_IMPACTS", "CHATTER_RIPPLE"]

METRIC_NAMES = ("final_p_s", "reach_time", "settling_time", "overshoot", "peak_p_s", "ripple",
                "oscillation_frequency", "min_pressure", "dominant_frequency", "main_seat_impacts",
                "pilot_seat_impacts", "main_stop_impacts", "pilot_stop_impacts", "chatter")
"""Keys of ``SimulationResult.metrics`` (definitions in the module docstring); ``final_p_s`` to
``oscillation_frequency`` and ``dominant_frequency`` are computed from the ``p_s`` trace,
``min_pressure`` and the impact counts by the solver, ``chatter`` from both
(:func:`impact_metrics`)."""

METRIC_UNITS = {"final_p_s": "Pa", "reach_time": "s", "settling_time": "s", "overshoot": "-", "peak_p_s": "Pa",
                "ripple": "Pa", "oscillation_frequency": "rad/s", "min_pressure": "Pa",
                "dominant_frequency": "rad/s", "main_seat_impacts": "count", "pilot_seat_impacts": "count",
                "main_stop_impacts": "count", "pilot_stop_impacts": "count", "chatter": "flag"}
"""SI unit of each metric (``count``: a number of events; ``flag``: 1.0 true, 0.0 false)."""

WINDOW = 0.02
"""Default metrics window: the last 20 ms of a run [s]."""

CHATTER_IMPACTS = 3
"""Seat impacts of one poppet within the metrics window that make ``chatter`` (with
:data:`CHATTER_RIPPLE`)."""

CHATTER_RIPPLE = 1e-3
"""Ripple of ``p_s`` over the window, relative to ``final_p_s``, above which the pressure counts
as oscillating for ``chatter`` (the amplitude threshold of ``oscillation_frequency``) [-]."""


def impact_metrics(stats, ripple, final_p_s) -> dict:
    """The impact counts and the chatter flag of runs, from their solver statistics.

    Parameters
    ----------
    stats : ndarray, shape (NSTAT,) or (m, NSTAT)
        Statistics vectors of :mod:`reliefvalve_lti.simulation.kernels` (the window of the
        seat-impact counts set by :func:`~reliefvalve_lti.simulation.solvers.set_impact_window`).
    ripple : float or ndarray (m,)
        ``ripple`` metric of the runs [Pa].
    final_p_s : float or ndarray (m,)
        ``final_p_s`` metric of the runs [Pa].

    Returns
    -------
    dict
        ``main_seat_impacts``, ``pilot_seat_impacts``, ``main_stop_impacts``,
        ``pilot_stop_impacts`` [count] and ``chatter`` [flag] (definitions in the module
        docstring), floats or (m,) arrays like ``ripple``.
    """
    from . import kernels as K
    st = np.asarray(stats, dtype=float)
    one = st.ndim == 1
    st = np.atleast_2d(st)
    ripple = np.asarray(ripple, dtype=float)
    final = np.abs(np.asarray(final_p_s, dtype=float))
    window_impacts = np.maximum(st[:, K.S_WSEATY], st[:, K.S_WSEATX])
    oscillating = np.nan_to_num(ripple, nan=0.0) >= CHATTER_RIPPLE * np.nan_to_num(final, nan=np.inf)
    d = {"main_seat_impacts": st[:, K.S_NSEATY], "pilot_seat_impacts": st[:, K.S_NSEATX],
         "main_stop_impacts": st[:, K.S_NSTOPY], "pilot_stop_impacts": st[:, K.S_NSTOPX],
         "chatter": ((window_impacts >= CHATTER_IMPACTS) & oscillating).astype(float)}
    return {k: float(v[0]) for k, v in d.items()} if one else {k: np.asarray(v, dtype=float) for k, v in d.items()}


def metrics_arrays(t, P, t0, window=WINDOW):
    """Metrics of many ``p_s`` traces ``P`` (m, len(t)) on the common grid ``t``; dict of (m,) arrays.

    Computed by the compiled :func:`reliefvalve_lti.simulation.kernels.metrics_kernel` (the one
    implementation of the definitions in the module docstring), in parallel over rows.
    Keys: the metrics of the ``p_s`` trace (:data:`METRIC_NAMES` but ``min_pressure``, the
    impact counts and ``chatter``, which need the solver: :func:`impact_metrics`)."""
    from . import kernels as K
    t = np.ascontiguousarray(t, dtype=float)
    P = np.ascontiguousarray(np.atleast_2d(P), dtype=float)
    out = np.zeros((P.shape[0], K.NM))
    if P.shape[0] == 1:
        K.metrics_kernel(t, P[0], float(t0), float(window), out[0])
    else:
        K.metrics_many(t, P, float(t0), float(window), out)
    return {k: out[:, i] for i, k in enumerate(K.METRIC_KEYS)}


def step_metrics(t, p_s, *, t_step=0.05, window=WINDOW) -> dict:
    """Metrics of one inlet-pressure response (definitions in the module docstring).

    Parameters
    ----------
    t : array_like
        Sample times [s], increasing, uniform or not.
    p_s : array_like
        Inlet pressure [Pa] at ``t``.
    t_step : float
        Time of the step (ramp: start of the ramp) [s].
    window : float
        Length of the final window for ``final_p_s``, ``ripple`` and the oscillation
        frequency [s]; default 20 ms.

    Returns
    -------
    dict
        ``final_p_s`` [Pa], ``reach_time`` [s], ``settling_time`` [s], ``overshoot`` [-],
        ``peak_p_s`` [Pa], ``ripple`` [Pa], ``oscillation_frequency`` [rad/s],
        ``dominant_frequency`` [rad/s].

    Examples
    --------
    >>> import numpy as np
    >>> t = np.linspace(0, 0.1, 10001)
    >>> p = 2e7 * (1 - np.exp(-np.maximum(t - 0.05, 0) / 2e-3))
    >>> m = step_metrics(t, p, t_step=0.05)
    >>> round(m["reach_time"] / 2e-3, 2)       # -ln(0.02) time constants
    3.91
    """
    t = np.asarray(t, float)
    p_s = np.asarray(p_s, float)
    if t.ndim != 1 or t.shape != p_s.shape or len(t) < 4:
        raise SimulationError("step_metrics: t and p_s must be 1-D arrays of equal length (>= 4)")
    if not t[-1] - t[0] > window:
        raise SimulationError(f"step_metrics: the run ({t[-1] - t[0]:g} s) must be longer than the window {window:g} s")
    m = metrics_arrays(t, p_s[None, :], t_step, window)
    return {k: float(v[0]) for k, v in m.items()}
