"""The onset of the oscillation and its hysteresis: a slow sweep up and down with continuation.

A relief valve in liquid service often starts to oscillate *subcritically* (hard
self-excitation): when a parameter is raised slowly past the value where its equilibrium
loses stability, the valve jumps into a large-amplitude oscillation, and once oscillating
it keeps oscillating when the parameter is brought back below that value.  The
oscillation then stops at an *offset* before the *onset*: the width between them is the
hysteresis.  In a *supercritical* (soft) onset the amplitude grows from zero at the linear
boundary and vanishes there again on the way back.

:func:`hysteresis_sweep` finds out which one a valve (or a valve in its circuit) has, by
simulation (:func:`reliefvalve_lti.simulation.simulate`, Eqs. 8-18):

* one parameter -- the flow, a field of
  :class:`~reliefvalve_lti.parameters.ValveParameters` such as ``d_r2``, or with a
  circuit ``line_length`` / ``line_diameter`` -- takes its ``values`` one after the
  other (the *forward* branch, in the order given), then the same values in reverse
  (the *backward* branch);
* every point starts from the final state (and seat modes) of the previous one
  (continuation), receives a small kick of ``p_s`` (``disturbance`` times ``p_s``; the
  "noise" that lets an unstable equilibrium leave, too small to push a stable one into a
  large cycle) and dwells (criterion below);
* the amplitude is the peak-to-peak of ``p_s`` over the last ``window`` of the dwell, about its
  least-squares straight line (the slow drift of the mean ``p_s`` after a change of the flow
  is not counted).

Dwell criterion: a point is simulated for ``dwell`` seconds; unless the peak-to-peak of its
last three windows agree within ``tol`` (relative), or it is below the threshold and not
growing (a decaying kick), the run is extended by another ``dwell``, up to ``max_dwell`` in
total (a point that still drifts is flagged ``converged = False``; its trend, the ratio of the
last two windows, tells a growing oscillation from a decaying one).

The two branches are independent tasks (the backward branch starts from the
equilibrium at its own first value, i.e. the last value of the forward branch, kicked
the same way; when that value is past the onset, the oscillation builds up there),
run through :func:`reliefvalve_lti.parallel.run_tasks` on the executor of the other
studies (threads, the shared process pool, a Dask cluster); :func:`hysteresis_sweeps`
runs several sweeps (valves, cases) as one batch of tasks.

The linear boundary is where the least damping ratio ``zeta = -Re(p)/|p|`` of the
linear model (:func:`reliefvalve_lti.batch.evaluate_linear`, the poles of
:func:`reliefvalve_lti.linear_model.poles`, with ``circuit=`` the coupled valve + line
model) crosses 0, refined between the grid values by bisection.
"""
from __future__ import annotations

import inspect
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .batch import evaluate_linear
from .errors import ParameterError, ReliefValveError
from .export import write_csv
from .linear_model import check_model
from .nonlinear_model import STATE_INDEX
from .parallel import run_tasks
from .parameters import ParameterBatch, ValveParameters, resolve_params
from .steady_state import default_flows, resolve_flow
from .study import AXIS_FLOW, axis_unit, axis_values, check_circuit_axes, is_circuit_axis
from .export import json_ready

__all__ = ["hysteresis_sweep", "hysteresis_sweeps", "HysteresisResult", "DEFAULT_DWELL", "DEFAULT_DISTURBANCE",
           "DEFAULT_THRESHOLD", "DEFAULT_TOL", "VERDICTS", "SIM_TOL"]

DEFAULT_DWELL = 0.2
"""Dwell of every point of a sweep before its amplitude is measured [s] (about 180 periods of
the least damped mode of Table 3, 0.89 kHz)."""

DEFAULT_DISTURBANCE = 1e-5
"""Kick of ``p_s`` at the start of every point, relative to ``p_s`` [-] (230 Pa at 23 MPa)."""

DEFAULT_THRESHOLD = 5e-5
"""Peak-to-peak of ``p_s`` above which a point oscillates, relative to its mean ``p_s`` [-]
(1.2 kPa at 23 MPa: five times the kick, far above what is left of a decayed kick)."""

DEFAULT_TOL = 0.03
"""Relative change of the peak-to-peak between the last two windows accepted as settled [-].
Near the boundary the cycle is approached slowly (Table 3, ``d_r2`` = 0.2375 mm: 2929, 2614,
2567, 2559 Pa in successive 50 ms windows), so a loose tolerance stops early."""

SIM_TOL = 1e-8
"""Default ``rtol`` and ``atol`` of the simulations of a sweep [-].  The simulator's default
(1e-6, ``atol`` relative to 10 MPa) damps an oscillation of a few tens of Pa numerically (a
1e-6 kick of Table 3 with ``d_1`` = 9.4 mm, linearly unstable, decays at 1e-6 and grows to the
26 kPa cycle at 1e-8 and 1e-9), which would hide the onset."""

VERDICTS = ("supercritical", "subcritical", "undetermined", "no oscillation", "always oscillating")
"""Verdicts of :class:`~reliefvalve_lti.HysteresisResult`: onset and offset together (within the grid step),
apart (hysteresis), apart only at values too close to the linear boundary to tell, no point
oscillates, or every point oscillates on both branches."""


@dataclass
class HysteresisResult:
    """A sweep of one parameter forward and back, with continuation (see :mod:`reliefvalve_lti.hysteresis`).

    Attributes
    ----------
    parameter : str
        The swept quantity (``"flow"``, a valve parameter or a circuit field).
    values : ndarray, shape (n,)
        Its values in the order of the forward branch [SI unit of :attr:`unit`].
    amplitude_up, amplitude_down : ndarray, shape (n,)
        Peak-to-peak of ``p_s`` over the last window at each value, forward and backward
        branch (both indexed like :attr:`values`) [Pa].
    mean_up, mean_down : ndarray, shape (n,)
        Mean ``p_s`` over that window [Pa].
    converged_up, converged_down : ndarray of bool, shape (n,)
        Whether the dwell criterion was met at each point.
    trend_up, trend_down : ndarray, shape (n,)
        Peak-to-peak of the last window over that of the window before [-] (> 1 growing,
        < 1 decaying).
    min_damping : ndarray, shape (n,)
        Least damping ratio of the linear model at each value [-] (NaN where the main stage is seated).
    least_damped_frequency : ndarray, shape (n,)
        ``|p|`` of the least damped pole [rad/s].
    slowest_rate : ndarray, shape (n,), optional
        ``-max Re p`` of the linear model at each value: the decay rate of its slowest mode
        [1/s] (negative where it grows); None: not computed (then :attr:`marginal` uses the
        least damped pole alone).
    linear_boundaries : tuple of float
        Values where ``min_damping`` crosses 0 [SI unit of :attr:`unit`].
    threshold : float
        Relative peak-to-peak above which a point oscillates [-].
    model : str
    params : ValveParameters
    flow : float
        Flow of a sweep over a parameter [m^3/s] (NaN for a sweep of the flow).
    circuit : Circuit or None
    dwell, window, max_dwell, disturbance, tol : float
        Settings of the run [s, s, s, -, -].
    wall_time : float
        Wall-clock time of the simulations [s].
    """

    parameter: str
    values: np.ndarray
    amplitude_up: np.ndarray
    amplitude_down: np.ndarray
    mean_up: np.ndarray
    mean_down: np.ndarray
    converged_up: np.ndarray
    converged_down: np.ndarray
    trend_up: np.ndarray
    trend_down: np.ndarray
    min_damping: np.ndarray
    least_damped_frequency: np.ndarray
    linear_boundaries: tuple
    threshold: float = DEFAULT_THRESHOLD
    model: str = "original"
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)
    flow: float = math.nan
    circuit: Any = field(default=None, repr=False)
    dwell: float = DEFAULT_DWELL
    window: float = DEFAULT_DWELL / 5
    max_dwell: float = 4 * DEFAULT_DWELL
    disturbance: float = DEFAULT_DISTURBANCE
    tol: float = 0.03
    wall_time: float = math.nan
    slowest_rate: Any = None

    # -- derived ---------------------------------------------------------------------------
    @property
    def unit(self) -> str:
        """SI unit of the swept quantity."""
        return axis_unit(self.parameter)

    def _oscillating(self, amp, mean, trend):
        tol = self.tol
        above = (amp > self.threshold * mean) & ~(trend < 1.0 - tol)     # sustained, not a decaying transient
        growing = (trend > 1.0 + tol) & (amp > 1e-3 * self.threshold * mean)   # still growing: unstable
        return above | growing

    @property
    def oscillating_up(self) -> np.ndarray:
        """Points of the forward branch that oscillate (bool, shape (n,)): peak-to-peak above the
        threshold and not decaying, or still growing at the end of the dwell."""
        return self._oscillating(self.amplitude_up, self.mean_up, self.trend_up)

    @property
    def oscillating_down(self) -> np.ndarray:
        """Points of the backward branch that oscillate (bool, shape (n,)), as :attr:`oscillating_up`."""
        return self._oscillating(self.amplitude_down, self.mean_down, self.trend_down)

    @property
    def _i_onset(self):
        k = np.nonzero(self.oscillating_up)[0]
        return int(k[0]) if k.size else None

    @property
    def _i_offset(self):
        k = np.nonzero(self.oscillating_down)[0]
        return int(k[0]) if k.size else None

    @property
    def onset(self) -> float:
        """First value of the forward branch that oscillates [SI] (NaN if none)."""
        i = self._i_onset
        return math.nan if i is None else float(self.values[i])

    @property
    def offset(self) -> float:
        """Last value of the backward branch that still oscillates [SI] (NaN if none)."""
        i = self._i_offset
        return math.nan if i is None else float(self.values[i])

    @property
    def step(self) -> float:
        """Largest grid step of :attr:`values` [SI]."""
        return float(np.max(np.abs(np.diff(self.values)))) if self.values.size > 1 else math.nan

    @property
    def width(self) -> float:
        """Width of the hysteresis [SI]: ``|onset - offset|`` when the backward branch still
        oscillates at values before the onset, else 0 (NaN when a branch never oscillates)."""
        i, j = self._i_onset, self._i_offset
        if i is None or j is None:
            return math.nan
        return abs(float(self.values[i] - self.values[j])) if j < i else 0.0

    @property
    def linear_boundary(self) -> float:
        """First linear boundary in the order of the forward branch [SI] (NaN if none)."""
        if not self.linear_boundaries:
            return math.nan
        b = np.asarray(self.linear_boundaries)
        pos = np.abs(b - self.values[0])
        return float(b[np.argmin(pos)])

    @property
    def marginal(self) -> np.ndarray:
        """Values too close to the linear boundary, or with too slow a mode for the dwell, to tell
        a sustained oscillation from a slowly decaying (or growing) transient within the dwell
        (bool, shape (n,)): the least damped pole's envelope ``exp(-zeta |p| t)`` changes by
        less than a factor of 2 over ``max_dwell``, or a slower mode than that one (e.g. the
        pressure settling after the change of the flow from the previous value, a real pole) with
        ``exp(-slowest_rate t)`` not falling by the factor ``1/threshold`` over ``max_dwell``:
        its transient, which the trend of the window does not tell from a growth, could still
        stand above the threshold."""
        rate = np.abs(self.min_damping * self.least_damped_frequency)
        near = np.isfinite(rate) & (rate * self.max_dwell < math.log(2.0))
        if self.slowest_rate is None:
            return near
        slow = np.asarray(self.slowest_rate, dtype=float)
        slower = np.isfinite(slow) & (slow > 0) & (slow < (1.0 - 1e-3) * rate)   # another, slower mode
        return near | (slower & (slow * self.max_dwell < math.log(1.0 / self.threshold)))

    @property
    def unsettled(self) -> np.ndarray:
        """Points above the threshold on either branch that did not meet the dwell criterion
        within ``max_dwell`` (bool, shape (n,)): dwell longer."""
        return ((~self.converged_up & (self.amplitude_up > self.threshold * self.mean_up))
                | (~self.converged_down & (self.amplitude_down > self.threshold * self.mean_down)))

    @property
    def hysteresis_points(self) -> np.ndarray:
        """Values where the backward branch oscillates and the forward one does not (bool, shape (n,))."""
        return self.oscillating_down & ~self.oscillating_up

    @property
    def verdict(self) -> str:
        """One of :data:`~reliefvalve_lti.hysteresis.VERDICTS`.  ``"supercritical"``: the oscillation starts and stops at
        the same grid value (onset = offset, within the grid step); ``"subcritical"``: the
        backward branch still oscillates at a value where the forward branch did not, and that
        value is neither :attr:`marginal` nor :attr:`unsettled` (a hysteresis of :attr:`width`; or only the backward
        branch oscillates: the equilibrium is stable over the whole grid but a large
        oscillation survives); ``"undetermined"``: the branches differ only at marginal or unsettled
        values (refine the grid away from the boundary or dwell longer), or nothing oscillates but
        some point above the threshold is :attr:`unsettled`."""
        up, dn = self.oscillating_up, self.oscillating_down
        if not (up.any() or dn.any()):
            return "undetermined" if self.unsettled.any() else "no oscillation"
        if up.all() and dn.all():
            return "always oscillating"
        differ = up != dn
        if not differ.any():
            return "supercritical"
        if (self.hysteresis_points & ~self.marginal & ~self.unsettled).any():   # a settled, clear difference
            return "subcritical"
        return "undetermined"

    @property
    def amplitude_at_offset(self) -> float:
        """Peak-to-peak at the offset over the largest of the backward branch [-]: small for a
        soft (supercritical) onset on a fine grid, near 1 for a jump (NaN without offset)."""
        j = self._i_offset
        if j is None:
            return math.nan
        return float(self.amplitude_down[j] / np.max(self.amplitude_down))

    # -- output ----------------------------------------------------------------------------
    def _fmt(self, v) -> str:
        from .units import to_lpm, to_mm
        if math.isnan(v):
            return "none"
        if self.parameter == AXIS_FLOW or self.unit == "m**3/s":
            return f"{to_lpm(v):.4g} L/min"
        if self.unit == "m" and not is_circuit_axis(self.parameter):
            return f"{to_mm(v):.4g} mm"
        return f"{v:.4g} {self.unit}"

    def summary(self) -> str:
        """One line: the verdict with the onset, offset, width and linear boundary."""
        from .units import to_mpa
        amp = max(np.nanmax(self.amplitude_up), np.nanmax(self.amplitude_down))
        j = self._i_offset
        z_off = f" (zeta_min there {self.min_damping[j]:+.3g})" if j is not None else ""
        return (f"{self.parameter}: {self.verdict}; onset {self._fmt(self.onset)}, offset {self._fmt(self.offset)}{z_off}, "
                f"width {self._fmt(self.width) if not math.isnan(self.width) else 'none'} (grid step "
                f"{self._fmt(self.step)}); linear boundary {self._fmt(self.linear_boundary)}; largest "
                f"peak-to-peak {to_mpa(amp):.3g} MPa"
                + (f"; {int(self.unsettled.sum())} value(s) not settled within {self.max_dwell:g} s"
                   if self.unsettled.any() else "")
                + (f"; {int(self.marginal.sum())} value(s) marginal for a dwell of {self.max_dwell:g} s at most "
                   "(dwell longer, or refine the grid away from the linear boundary)"
                   if self.verdict == "undetermined" and self.marginal.any() else ""))

    @json_ready
    def to_dict(self) -> dict:
        """JSON-ready dict (SI): values, amplitudes, onset, offset, width, verdict, linear boundary."""
        def num(v):
            return None if math.isnan(v) else float(v)
        d = {"parameter": self.parameter, "unit": self.unit, "model": self.model,
             "values": self.values.tolist(),
             "amplitude_up": self.amplitude_up.tolist(), "amplitude_down": self.amplitude_down.tolist(),
             "mean_up": self.mean_up.tolist(), "mean_down": self.mean_down.tolist(),
             "converged_up": self.converged_up.tolist(), "converged_down": self.converged_down.tolist(),
             "trend_up": self.trend_up.tolist(), "trend_down": self.trend_down.tolist(),
             "oscillating_up": self.oscillating_up.tolist(), "oscillating_down": self.oscillating_down.tolist(),
             "marginal": self.marginal.tolist(), "unsettled": self.unsettled.tolist(),
             "least_damped_frequency": [num(v) for v in self.least_damped_frequency],
             "min_damping": [num(v) for v in self.min_damping],
             "slowest_rate": (None if self.slowest_rate is None
                              else [num(v) for v in np.asarray(self.slowest_rate, dtype=float)]),
             "onset": num(self.onset), "offset": num(self.offset), "width": num(self.width),
             "step": num(self.step), "verdict": self.verdict, "amplitude_at_offset": num(self.amplitude_at_offset),
             "linear_boundary": num(self.linear_boundary),
             "linear_boundaries": [float(b) for b in self.linear_boundaries],
             "threshold": self.threshold, "flow": num(self.flow), "dwell": self.dwell, "window": self.window,
             "max_dwell": self.max_dwell, "disturbance": self.disturbance, "tol": self.tol,
             "parameters": {k: v[0] for k, v in self.params.differences().items()},
             "units": {"amplitude": "Pa", "mean": "Pa", "min_damping": "-", "flow": "m^3/s",
                       "least_damped_frequency": "rad/s", "slowest_rate": "1/s"}}
        if self.circuit is not None:
            d["circuit"] = self.circuit.to_dict()
        return d

    def to_csv(self, path=None) -> str:
        """One row per value, SI units; written atomically to ``path`` if given.  Returns the text."""
        return write_csv(path, {f"{self.parameter} [{self.unit}]": self.values,
                                "amplitude_up [Pa]": self.amplitude_up, "amplitude_down [Pa]": self.amplitude_down,
                                "mean_up [Pa]": self.mean_up, "mean_down [Pa]": self.mean_down,
                                "converged_up": self.converged_up.astype(int),
                                "converged_down": self.converged_down.astype(int),
                                "trend_up [-]": self.trend_up, "trend_down [-]": self.trend_down,
                                "oscillating_up": self.oscillating_up.astype(int),
                                "oscillating_down": self.oscillating_down.astype(int),
                                "min_damping [-]": self.min_damping,
                                "least_damped_frequency [rad/s]": self.least_damped_frequency,
                                "marginal": self.marginal.astype(int)})

    def plot(self, ax=None, **kw):
        """The bifurcation diagram (see :func:`reliefvalve_lti.plotting.design.plot_hysteresis`).

        Returns ``{"ax": Axes, "up": Line2D, "down": Line2D, "boundary": Line2D or None}``."""
        from .plotting.design import plot_hysteresis
        return plot_hysteresis(self, ax=ax, **kw)


# -- one branch (a task) ----------------------------------------------------------------------
def _point(p, model, q_from, q_to, ramp, duration, z, seated, circuit, solver):
    """Simulate one point: the flow from ``q_from`` to ``q_to`` over ``ramp``, held to ``duration``."""
    from .simulation import FlowProfile, simulate
    if q_from != q_to and ramp > 0:
        prof = FlowProfile((0.0, ramp, duration), (q_from, q_to, q_to))
    else:
        prof = FlowProfile((0.0, duration), (q_to, q_to))
    kw = dict(solver)
    kw["window"] = min(kw.get("window", duration / 2), duration / 2)     # the step metrics' window (unused)
    if circuit is not None:
        kw["circuit"] = circuit
    r = simulate(p, model=model, profile=prof, z0=z, seated=seated, scenario="hysteresis", **kw)
    zf = getattr(r, "final_state", None)
    zf = np.array(r.states[-1] if zf is None else zf, dtype=float)
    sf = getattr(r, "final_seated", None)
    return r, zf, (None if sf is None else tuple(bool(s) for s in sf))


def _ptp_detrended(t, x):
    """Peak-to-peak of ``x`` about its least-squares straight line (a slow drift of the mean
    ``p_s`` after a change of the flow is not an oscillation)."""
    if x.size < 3:
        return float(np.ptp(x))
    tc = t - t.mean()
    slope = float(np.dot(tc, x - x.mean()) / np.dot(tc, tc))
    return float(np.ptp(x - slope * tc))


def _window_stats(t, ps, window):
    """Peak-to-peak (detrended) and mean of ``ps`` over the last ``window``, and the
    peak-to-peak of the two windows before ``(pp, mean, (pp_1, pp_2))`` (NaN where the run is
    shorter)."""
    last = t >= t[-1] - window
    prev = []
    for k in (1, 2):
        sel = (t >= t[-1] - (k + 1) * window) & (t < t[-1] - k * window)
        prev.append(_ptp_detrended(t[sel], ps[sel]) if np.count_nonzero(sel) > 2 else math.nan)
    return _ptp_detrended(t[last], ps[last]), float(np.mean(ps[last])), tuple(prev)


def _settled(pp, pp_prev, mean, threshold, tol):
    """The dwell criterion: the peak-to-peak of the last three windows agree within ``tol`` (two
    windows could agree by chance at a turn of a transient's envelope), or it is below the
    threshold and not growing (a decaying kick)."""
    if all(abs(pp - q) <= tol * pp for q in pp_prev):
        return True
    return pp <= threshold * mean and pp <= (1.0 + tol) * pp_prev[0]


def _run_branch(payload):
    """One branch of a sweep (module level, so processes and Dask can run it)."""
    (base, model, name, values, flow, circuit_dict, opts) = payload
    from .circuit import Circuit
    dwell, window, max_dwell = opts["dwell"], opts["window"], opts["max_dwell"]
    tol, threshold, disturbance, ramp = opts["tol"], opts["threshold"], opts["disturbance"], opts["ramp"]
    solver = dict(opts.get("solver") or {})
    solver.setdefault("dt_out", opts["dt_out"])
    i_ps = STATE_INDEX[model]["p_s"]
    n = len(values)
    out = {k: np.full(n, np.nan) for k in ("amplitude", "mean", "converged", "duration", "trend")}
    z = seated = None
    q_prev = None
    for i, v in enumerate(values):
        circuit = None
        if circuit_dict is not None:
            cd = dict(circuit_dict)
            if is_circuit_axis(name):
                cd[name] = float(v)
            circuit = Circuit(**cd)
        if name == AXIS_FLOW:
            p, q = base, float(v)
        else:
            p, q = (base if is_circuit_axis(name) else base.replace(**{name: float(v)})), float(flow)
        if z is None:                                  # the first point: its own equilibrium (simulate's default)
            _, z, seated = _point(p, model, q, q, 0.0, min(1e-3, dwell), None, None, circuit, solver)
            q_prev = q
        z = z.copy()
        z[i_ps] *= 1.0 + disturbance                   # the kick
        r, z, seated = _point(p, model, q_prev, q, ramp, dwell, z, seated, circuit, solver)
        pp, mean, pp_prev = _window_stats(r.t, r.p_s, window)
        total = dwell
        while not _settled(pp, pp_prev, mean, threshold, tol) and total + dwell <= max_dwell + 1e-12:
            r, z, seated = _point(p, model, q, q, 0.0, dwell, z, seated, circuit, solver)
            pp, mean, pp_prev = _window_stats(r.t, r.p_s, window)
            total += dwell
        out["amplitude"][i], out["mean"][i] = pp, mean
        out["converged"][i] = float(_settled(pp, pp_prev, mean, threshold, tol))
        out["duration"][i] = total
        out["trend"][i] = pp / pp_prev[0] if pp_prev[0] > 0 else 1.0
        q_prev = q
    return out


# -- the linear boundary ----------------------------------------------------------------------
def _min_damping(base, model, name, values, flow, circuit, frequency=False):
    """Least damping ratio of the linear model at each value [-] (NaN where the main stage is seated);
    with ``frequency``, also ``|p|`` of the least damped pole [rad/s] and the decay rate of the
    slowest mode, ``-max Re p`` [1/s]."""
    values = np.atleast_1d(np.asarray(values, dtype=float))
    if name == AXIS_FLOW:
        r = evaluate_linear(base, flow=values, model=model, circuit=circuit)
    elif is_circuit_axis(name):
        import dataclasses
        r = evaluate_linear(base, flow=np.full(values.shape, flow), model=model,
                            circuit=dataclasses.replace(circuit, **{name: values}))
    else:
        r = evaluate_linear(ParameterBatch.from_base(base, **{name: values}), flow=flow, model=model,
                            circuit=circuit)
    zeta = np.broadcast_to(np.asarray(r["min_damping"], dtype=float), values.shape).copy()
    if not frequency:
        return zeta
    shaped = [np.broadcast_to(np.asarray(r[k], dtype=float), values.shape).copy()
              for k in ("least_damped_frequency", "max_real_part")]
    return zeta, shaped[0], -shaped[1]


def _linear_boundaries(base, model, name, values, flow, circuit, zeta):
    """Values where ``zeta`` changes sign between grid points, refined by bisection [SI]."""
    out = []
    order = np.argsort(values)
    v, z = values[order], zeta[order]
    for k in range(len(v) - 1):
        a, b, za, zb = v[k], v[k + 1], z[k], z[k + 1]
        if not (np.isfinite(za) and np.isfinite(zb)) or np.sign(za) == np.sign(zb) or za == 0:
            continue
        for _ in range(40):                            # bisection to 1e-12 of the interval
            m = 0.5 * (a + b)
            zm = float(_min_damping(base, model, name, [m], flow, circuit)[0])
            if not np.isfinite(zm):
                break
            if np.sign(zm) == np.sign(za):
                a, za = m, zm
            else:
                b = m
            if b - a <= 1e-9 * abs(v[k + 1] - v[k]):
                break
        out.append(float(0.5 * (a + b)))
    return tuple(out)


# -- the studies --------------------------------------------------------------------------------
def _prepare(params, parameter, values, model, circuit, flow):
    check_model(model)
    base = resolve_params(params)
    if values is None:
        if parameter != AXIS_FLOW:
            raise ParameterError(f"values: give the values of {parameter!r} to sweep")
        values = default_flows(base, n=12)
    name, vals = axis_values(parameter, values, option="parameter")
    check_circuit_axes([name], circuit, option="parameter")
    if model == "contrast" and name in ("d_r2", "l_r2"):
        raise ReliefValveError(f"parameter: the contrast valve has no orifice R2, so sweeping {name} needs "
                               f"model='original'")
    if vals.size < 2:
        raise ParameterError("values: a hysteresis sweep needs at least 2 values")
    q = math.nan if name == AXIS_FLOW else float(resolve_flow(base, flow=flow))
    return base, name, vals, q


def _line_order(base, name, values, flow, circuit, solver):
    """One modal order of the line for the whole sweep (the largest that
    :func:`reliefvalve_lti.line.modal_line` chooses over the values), so that every point has
    the same state vector and the line's modal states carry over from point to point."""
    import dataclasses
    from .line import modal_line
    kw = {k: solver[s] for k, s in (("band", "line_band"), ("tol", "line_tol")) if solver.get(s) is not None}
    orders = []
    for v in values:
        c, q = circuit, flow
        if name == AXIS_FLOW:
            q = float(v)
        elif is_circuit_axis(name):
            c = dataclasses.replace(circuit, **{name: float(v)})
        p = base if (name == AXIS_FLOW or is_circuit_axis(name)) else base.replace(**{name: float(v)})
        orders.append(int(np.max(modal_line(p, circuit=c, flow=q, **kw).orders)))
    return max(orders)


def _options(dwell, window, max_dwell, tol, threshold, disturbance, ramp, dt_out, sim_options):
    window = dwell / 5 if window is None else float(window)
    max_dwell = 4 * dwell if max_dwell is None else float(max_dwell)
    for nm, v in (("dwell", dwell), ("window", window), ("dt_out", dt_out)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            raise ParameterError(f"{nm}: {v!r} must be a positive time in s")
    if window > dwell / 3:
        raise ParameterError(f"window: {window!r} s must be at most a third of the dwell ({dwell!r} s)")
    if max_dwell < dwell:
        raise ParameterError(f"max_dwell: {max_dwell!r} s must be at least the dwell ({dwell!r} s)")
    for nm, v in (("tol", tol), ("threshold", threshold), ("disturbance", disturbance)):
        if not (isinstance(v, (int, float)) and math.isfinite(v) and 0 <= v < 1):
            raise ParameterError(f"{nm}: {v!r} must be a fraction in [0, 1)")
    if not (math.isfinite(ramp) and 0 <= ramp < dwell):
        raise ParameterError(f"ramp: {ramp!r} s must lie in [0, dwell)")
    return {"dwell": float(dwell), "window": window, "max_dwell": max_dwell, "tol": float(tol),
            "threshold": float(threshold), "disturbance": float(disturbance), "ramp": float(ramp),
            "dt_out": float(dt_out), "solver": {"rtol": SIM_TOL, "atol": SIM_TOL, **dict(sim_options or {})}}


def hysteresis_sweeps(cases, *, executor=None, client=None, progress: bool | None = None) -> list:
    """Several hysteresis sweeps as one batch of tasks (two per sweep: the branches).

    Parameters
    ----------
    cases : sequence of dict
        Keyword arguments of :func:`hysteresis_sweep` per sweep (``params``,
        ``parameter``, ``values``, ``model``, ``circuit``, ``flow``, ``dwell`` ... [SI]).
    executor, client, progress
        See :func:`reliefvalve_lti.parallel.run_tasks`.

    Returns
    -------
    list of HysteresisResult
        In the order of ``cases``.
    """
    import time
    known = set(inspect.signature(hysteresis_sweep).parameters) - {"executor", "client", "progress"}
    prepared, payloads = [], []
    for j, case in enumerate(cases):
        case = dict(case)
        bad = set(case) - known
        if bad:
            raise ParameterError(f"cases[{j}]: unknown option {sorted(bad)[0]!r}")
        d = {k: v.default for k, v in inspect.signature(hysteresis_sweep).parameters.items() if k in known}
        d.update(case)
        base, name, vals, q = _prepare(d["params"], d["parameter"], d["values"], d["model"], d["circuit"], d["flow"])
        opts = _options(d["dwell"], d["window"], d["max_dwell"], d["tol"], d["threshold"], d["disturbance"],
                        d["ramp"], d["dt_out"], d["sim_options"])
        cdict = None if d["circuit"] is None else d["circuit"].to_dict()
        if d["circuit"] is not None and opts["solver"].get("line_order") is None:
            opts["solver"]["line_order"] = _line_order(base, name, vals, q, d["circuit"], opts["solver"])
        prepared.append((base, name, vals, q, d, opts))
        payloads += [(base, d["model"], name, vals, q, cdict, opts),
                     (base, d["model"], name, vals[::-1].copy(), q, cdict, opts)]
    start = time.perf_counter()
    parts = run_tasks(_run_branch, payloads, executor=executor, client=client, progress=progress,
                      desc="hysteresis branches")
    wall = time.perf_counter() - start
    results = []
    for j, (base, name, vals, q, d, opts) in enumerate(prepared):
        up, dn = parts[2 * j], {k: v[::-1] for k, v in parts[2 * j + 1].items()}
        zeta, wn, slow = _min_damping(base, d["model"], name, vals, q, d["circuit"], frequency=True)
        bounds = _linear_boundaries(base, d["model"], name, vals, q, d["circuit"], zeta)
        results.append(HysteresisResult(
            parameter=name, values=vals, amplitude_up=up["amplitude"], amplitude_down=dn["amplitude"],
            mean_up=up["mean"], mean_down=dn["mean"], converged_up=up["converged"].astype(bool),
            converged_down=dn["converged"].astype(bool), trend_up=up["trend"], trend_down=dn["trend"], min_damping=zeta, least_damped_frequency=wn, linear_boundaries=bounds,
            threshold=opts["threshold"], model=d["model"], params=base, flow=q, circuit=d["circuit"],
            dwell=opts["dwell"], window=opts["window"], max_dwell=opts["max_dwell"],
            disturbance=opts["disturbance"], tol=opts["tol"], wall_time=wall, slowest_rate=slow))
    return results


def hysteresis_sweep(params=None, *, parameter: str = "flow", values=None, model: str = "original", circuit=None,
                     flow=None, dwell: float = DEFAULT_DWELL, window: float | None = None,
                     max_dwell: float | None = None, tol: float = DEFAULT_TOL, threshold: float = DEFAULT_THRESHOLD,
                     disturbance: float = DEFAULT_DISTURBANCE, ramp: float = 0.0, dt_out: float = 1e-5,
                     sim_options: dict | None = None, executor=None, client=None,
                     progress: bool | None = None) -> HysteresisResult:
    """Sweep one parameter forward and back with continuation; measure the oscillation of ``p_s``.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3 (:func:`reliefvalve_lti.parameters.resolve_params`).
    parameter : str
        ``"flow"``, a field of :class:`~reliefvalve_lti.parameters.ValveParameters`
        (``"d_r2"``...) or, with a circuit, ``"line_length"`` / ``"line_diameter"``.
    values : array_like, optional
        The values of the forward branch, in order (SI numbers or strings with units)
        [SI unit of the parameter]; default for the flow 12 flows over the valve's range
        (:func:`reliefvalve_lti.steady_state.default_flows`).
    model : {"original", "contrast"}
    circuit : Circuit, optional
        The valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`): the simulator with
        the inlet line as modal states (``params.V_A`` is then the valve's own chamber).  Every
        point uses the same modal order (the largest chosen over the sweep, unless
        ``sim_options`` gives ``line_order``), so the line's modal states carry over with the
        valve's; the line is linearised at each point's flow.
    flow : float, optional
        Flow of a sweep over a parameter [m^3/s]; default the operating flow.
    dwell : float
        Simulated time per point before the amplitude is measured [s]; default 0.2 s.
    window : float, optional
        Window of the peak-to-peak at the end of the dwell [s]; default ``dwell / 5``.
    max_dwell : float, optional
        Longest time per point while the amplitude still drifts [s]; default ``4 dwell``.
    tol : float
        Relative change of the peak-to-peak between two windows accepted as settled [-];
        default :data:`~reliefvalve_lti.hysteresis.DEFAULT_TOL`.
    threshold : float
        Relative peak-to-peak (to the mean ``p_s``) above which a point oscillates [-].
    disturbance : float
        Relative kick of ``p_s`` at the start of every point [-].
    ramp : float
        For a sweep of the flow: time over which the flow moves from one value to the
        next at the start of a point [s] (0: a step).
    dt_out : float
        Output sampling of the simulations [s].
    sim_options : dict, optional
        Solver options of :func:`reliefvalve_lti.simulation.simulate` (default ``rtol = atol =``
        :data:`~reliefvalve_lti.hysteresis.SIM_TOL`).
    executor, client, progress
        Where the two branches run (:func:`reliefvalve_lti.parallel.run_tasks`).

    Returns
    -------
    HysteresisResult

    Examples
    --------
    >>> r = hysteresis_sweep(parameter="d_r2", values=["0.26 mm", "0.22 mm"], dwell=0.1, executor="serial")
    >>> r.verdict, round(r.linear_boundary * 1e3, 3), r.onset == r.offset == 0.22e-3
    ('supercritical', 0.24, True)
    """
    case = {k: v for k, v in locals().items() if k not in ("executor", "client", "progress")}
    return hysteresis_sweeps([case], executor=executor, client=client, progress=progress)[0]
