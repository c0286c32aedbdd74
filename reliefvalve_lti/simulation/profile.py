"""The flow input of a simulation: a piecewise-linear ``Q(t) = Q_p - Q_L`` into chamber A (Eq. 8).

:class:`FlowProfile` describes the input; :func:`check_flow` validates a flow
argument and :func:`output_times` builds the output sampling grid of a run.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SimulationError
from ..steady_state import RATED_FLOW, resolve_flow

__all__ = ["FlowProfile", "check_flow", "output_times"]


@dataclass(frozen=True)
class FlowProfile:
    """Piecewise-linear flow ``Q(t) = Q_p - Q_L`` into chamber A.

    ``times`` [s] non-decreasing, ``flows`` [m^3/s]; two equal consecutive times make
    a jump.  The solvers never step across a knot.

    Examples
    --------
    >>> prof = FlowProfile.step(1.5e-3, t_step=0.05, t_end=0.15)
    >>> prof.times, prof.flows
    ((0.0, 0.05, 0.05, 0.15), (0.0, 0.0, 0.0015, 0.0015))
    >>> float(prof(0.1))
    0.0015
    """

    times: tuple
    flows: tuple

    def __post_init__(self):
        t = np.asarray(self.times, float)
        q = np.asarray(self.flows, float)
        if t.ndim != 1 or t.shape != q.shape or len(t) < 2:
            raise SimulationError("flow profile: times and flows must be equal-length sequences of >= 2 values")
        if not (np.all(np.isfinite(t)) and np.all(np.isfinite(q))):
            raise SimulationError("flow profile: times and flows must be finite")
        if np.any(np.diff(t) < 0) or t[-1] <= t[0]:
            raise SimulationError(f"flow profile: times {t.tolist()} must be non-decreasing and span a positive interval")
        if np.any(q < 0):
            raise SimulationError(f"flow profile: flow {q.min():g} m^3/s is negative; expected flows >= 0")

    @classmethod
    def step(cls, flow=None, *, t_step=0.05, t_end=0.15, flow_initial=0.0) -> "FlowProfile":
        """``flow_initial`` until ``t_step``, then ``flow`` until ``t_end`` [m^3/s, s].

        ``flow=None`` is the default operating flow (:func:`reliefvalve_lti.steady_state.resolve_flow`).
        """
        flow = resolve_flow(None, flow)
        if not 0.0 <= t_step < t_end:
            raise SimulationError(f"t_step: {t_step!r} s must satisfy 0 <= t_step < t_end = {t_end!r} s")
        return cls((0.0, t_step, t_step, t_end), (flow_initial, flow_initial, flow, flow))

    @classmethod
    def ramp(cls, flow=None, *, t_ramp=1.0, t_hold=0.05, flow_initial=0.0, t_start=0.0) -> "FlowProfile":
        """Hold ``flow_initial`` until ``t_start``, ramp to ``flow`` over ``t_ramp``, hold ``t_hold`` [m^3/s, s].

        ``flow=None`` is the default operating flow (:func:`reliefvalve_lti.steady_state.resolve_flow`).
        """
        flow = resolve_flow(None, flow)
        if not (t_ramp > 0 and t_hold >= 0 and t_start >= 0):
            raise SimulationError(f"ramp: t_ramp = {t_ramp!r} s must be > 0, t_hold = {t_hold!r} s and "
                                  f"t_start = {t_start!r} s >= 0")
        return cls((0.0, t_start, t_start + t_ramp, t_start + t_ramp + t_hold),
                   (flow_initial, flow_initial, flow, flow))

    @property
    def t_end(self) -> float:
        """End of the input [s]."""
        return float(self.times[-1])

    def __call__(self, t):
        """Flow at times ``t`` [m^3/s] (right-continuous at a jump)."""
        t = np.asarray(t, float)
        tk = np.asarray(self.times, float)
        qk = np.asarray(self.flows, float)
        idx = np.clip(np.searchsorted(tk, t, side="right") - 1, 0, len(tk) - 2)
        t0, t1, q0, q1 = tk[idx], tk[idx + 1], qk[idx], qk[idx + 1]
        span = np.where(t1 > t0, t1 - t0, 1.0)
        frac = np.clip(np.where(t1 > t0, (t - t0) / span, 1.0), 0.0, 1.0)
        return q0 + frac * (q1 - q0)


def check_flow(q, name, allow_zero=False):
    """Raise :class:`~reliefvalve_lti.errors.SimulationError` unless ``q`` is a plausible flow.

    Parameters
    ----------
    q : float
        Flow [m^3/s]: finite, positive (or zero with ``allow_zero``), at most 1 m^3/s.
    name : str
        Argument name for the message.
    allow_zero : bool
        Accept 0 (a run from rest).
    """
    try:
        qf = float(q)
    except (TypeError, ValueError):
        raise SimulationError(f"{name}: value {q!r} is not a number (m^3/s)") from None
    if not math.isfinite(qf) or qf < 0 or (qf == 0 and not allow_zero):
        raise SimulationError(f"{name}: value {q!r} must be a {'non-negative' if allow_zero else 'positive'} "
                              f"finite flow in m^3/s (90 L/min = {RATED_FLOW:.6g} m^3/s)")
    if qf > 1.0:
        raise SimulationError(f"{name}: value {q!r} m^3/s is implausibly large; flows are in m^3/s "
                              f"(90 L/min = {RATED_FLOW:.6g} m^3/s)")


def output_times(profile: FlowProfile, dt_out: float) -> np.ndarray:
    """Uniform output grid over the profile, spacing close to ``dt_out`` [s].

    Raises :class:`~reliefvalve_lti.errors.SimulationError` for fewer than 4 or more than
    5e6 samples.
    """
    t0, t1 = float(profile.times[0]), profile.t_end
    n = int(round((t1 - t0) / dt_out))
    if n < 4:
        raise SimulationError(f"dt_out: {dt_out!r} s gives fewer than 4 output samples over {t1 - t0:g} s")
    if n > 5_000_000:
        raise SimulationError(f"dt_out: {dt_out!r} s gives {n} output samples; choose a larger dt_out")
    return np.linspace(t0, t1, n + 1)
