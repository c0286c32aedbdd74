"""Calibration: fit uncertain valve parameters to a measured trace or to reported metrics.

Two entry points share one machinery (``scipy.optimize.least_squares`` on the compiled
simulator of :mod:`reliefvalve_lti.simulation`):

* :func:`calibrate` -- fit the free parameters to a measured :class:`~reliefvalve_lti.traces.Trace`
  (residuals on every measured channel at the trace's sample times);
* :func:`fit_metrics` -- fit them to scalar targets (reach time, overshoot, ripple, final
  pressure; :class:`MetricTarget`), possibly of several valve variants at once, for a
  paper or a data sheet that gives numbers instead of traces.

Method
------
Parameters.  Every field of :class:`~reliefvalve_lti.parameters.ValveParameters` is
positive, so the free parameters are fitted as ``theta = ln(value)``: the problem is
scale-free (a volume in m^3 and a modulus in Pa are both O(1) steps), positivity holds
by construction, and the bounds become a box.  Default bounds: a factor of 10 either
side of the starting value, limited to the field's plausible range (coefficients <= 1,
angles < 90 deg).

Residuals (:func:`calibrate`).  For each measured channel ``c`` the residual is
``w_c (sim_c(t_i) - meas_c(t_i)) / sigma_c``, with ``sigma_c`` the channel's noise
level estimated from the data (median absolute second difference, robust to steps:
for white noise ``var(Delta^2 e) = 6 sigma^2``) and ``w_c`` the user weight (default 1;
0 drops the channel).  The simulation is sampled on a grid at least as fine as the
trace's and interpolated linearly to the trace times.

Global stage.  The response is not a convex function of the parameters (a larger
chamber-A volume delays the pilot's opening, a smaller one makes the poppets ring), so
before the local fit ``starts`` quasi-random points (scrambled Sobol, seeded; default
``4 n + 4``) of the log box are evaluated together with the starting point, in one
parallel :func:`~reliefvalve_lti.simulation.simulate_batch` call when there are at least
:data:`BATCH_MIN` of them; one trust-region fit (``least_squares(method="trf")``, bounded
by the box) starts from the lowest cost.

Jacobian.  Forward differences in ``theta`` (step ``1e-3``) during the fit; at the
optimum, central differences (step ``1e-3``) for the statistics.  These few runs go one
by one (see :data:`BATCH_MIN`).

Statistics at the optimum (linearised, e.g. Bates & Watts, *Nonlinear Regression
Analysis and Its Applications*, Wiley 1988, ch. 2).  With ``J`` the Jacobian of the
normalised residuals in ``theta``, ``N`` residuals and ``n`` free parameters,
``s^2 = sum r^2 / (N - n)`` and ``Cov(theta) = s^2 (J^T J)^-1``.  Standard error of a
value ``v = exp(theta)``: ``v se(theta)`` (delta method); 95 % interval
``exp(theta +- t_{0.975, N-n} se(theta))`` (positive, asymmetric; for metric targets, whose
sigma is known, the normal quantile 1.96); correlation
``Cov_ij / (se_i se_j)``.  For metric targets the ``sigma`` of each target is taken as
known, so ``Cov = max(1, s^2) (J^T J)^-1`` (inflated when the targets cannot be met
within their ``sigma``; with as many targets as parameters, ``(J^T J)^-1``).

Warnings (:class:`CalibrationWarning`, also kept in ``result.warnings``): two
parameters with ``|corr| > 0.95`` (the data cannot separate them), a parameter on its
bound, a singular ``J^T J`` or a standard error of ``ln(value)`` above 1 (a parameter
the data do not see).

The circuit
-----------
``circuit=None`` fits the isolated valve.  With a :class:`~reliefvalve_lti.circuit.Circuit`
every candidate is simulated with the valve fed through its line (the simulator's
``circuit=``: the scenario's flow is the pump's, ``V_A`` the valve's own chamber, compiled
RODAS4 only); residuals and statistics are the same.  The simulation of a candidate goes
through one internal evaluator (``_Evaluator``), the one place where the system is chosen.
"""
from __future__ import annotations

import math
import time
import warnings
from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from .circuit import Circuit
from .errors import ParameterError, SimulationError
from .parameters import ValveParameters, ParameterBatch, parameter_info, resolve_name, resolve_params
from .steady_state import resolve_flow
from .simulation import simulate, simulate_step, simulate_ramp, simulate_batch, FlowProfile
from .traces import Trace, CHANNELS

__all__ = ["calibrate", "CalibrationResult", "Estimate", "fit_metrics", "MetricTarget", "MetricFitResult",
           "CalibrationWarning", "default_bounds", "noise_level", "CORRELATION_LIMIT", "METRICS"]

CORRELATION_LIMIT = 0.95
"""|correlation| above which two fitted parameters are reported as strongly correlated [-]."""

METRICS = ("reach_time", "overshoot", "ripple", "final_p_s", "settling_time", "peak_p_s", "oscillation_frequency")
"""Step metrics a :class:`MetricTarget` may name (definitions in :mod:`reliefvalve_lti.simulation`)."""

FD_STEP = 1e-3
"""Finite-difference step in ln(value) [-]."""

DEFAULT_SPAN = 10.0
"""Default bounds: the starting value divided and multiplied by this factor [-]."""

DEFAULT_DT_OUT = 1e-5
"""Finest simulation output interval used for the residuals [s]."""

BATCH_MIN = 16
"""Fewest runs sent to the parallel ``simulate_batch``; smaller sets run one by one.  Measured
on 2 shared cores: 8 step runs took 55 ms in one parallel batch and 30 ms one by one (the
launch of the parallel kernel costs ~40 ms), so the Jacobian's few runs go serially."""


class CalibrationWarning(UserWarning):
    """The data cannot separate two parameters, or a parameter ended on its bound."""


# -------------------------------------------------------------------------------------------
# results
# -------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Estimate:
    """One fitted parameter (SI units of the parameter).

    Attributes
    ----------
    name : str
    value, initial : float
        Fitted and starting values [SI].
    std_error : float
        Standard error [SI] (delta method from ``ln(value)``); inf when not identifiable.
    low, high : float
        95 % confidence interval [SI].
    lower_bound, upper_bound : float
        The bounds of the fit [SI].
    unit : str
        SI unit; ``table_unit`` is the unit Table 3 prints it in.
    on_bound : str
        ``"lower"``, ``"upper"`` or ``""``.
    """

    name: str
    value: float
    initial: float
    std_error: float
    low: float
    high: float
    lower_bound: float
    upper_bound: float
    unit: str
    table_unit: str
    on_bound: str = ""

    @property
    def rel_width(self) -> float:
        """Width of the 95 % interval relative to the value, ``(high - low) / value`` [-]."""
        return (self.high - self.low) / self.value

    def contains(self, value: float) -> bool:
        """Whether ``value`` [SI] lies in the 95 % interval."""
        return bool(self.low <= value <= self.high)

    def format(self, digits: int = 4) -> str:
        """``'V_A = 0.3 L [0.29, 0.31] (95 %)'`` in the parameter's Table 3 unit."""
        f = _display_factor(self)
        u = self.table_unit or self.unit
        return (f"{self.name} = {self.value * f:.{digits}g} {u} [{self.low * f:.{digits}g}, "
                f"{self.high * f:.{digits}g}] (95 %)")


def _in_table_unit(name, value) -> str:
    """``value`` [SI] of parameter ``name`` written in its Table 3 unit, e.g. ``'1000 mL'``."""
    from .units import format_quantity
    meta = parameter_info(name)
    return format_quantity(value, meta["unit"], meta["table_unit"] or None, digits=4).replace("**", "^")


def _display_factor(est) -> float:
    from .units import ureg
    if not est.table_unit or est.table_unit == est.unit:
        return 1.0
    reg = ureg()
    return float(reg.Quantity(1.0, reg.parse_units(est.unit)).to(est.table_unit).magnitude)


@dataclass(frozen=True)
class _FitCore:
    """What both fits share: estimates, correlation, warnings, costs, counters."""

    params: ValveParameters
    initial_params: ValveParameters
    free: tuple
    estimates: dict
    correlation: np.ndarray
    covariance: np.ndarray
    cost: float
    cost_initial: float
    dof: int
    warnings: tuple
    n_simulations: int
    n_starts: int
    wall_time: float
    success: bool
    message: str

    def __iter__(self):
        """Unpacks as ``params, estimates = result``."""
        return iter((self.params, self.estimates))

    @property
    def values(self) -> dict:
        """``{name: fitted value}`` [SI]."""
        return {k: e.value for k, e in self.estimates.items()}

    def table(self) -> list:
        """Rows ``[name, value, std error, 95 % low, 95 % high, unit, note]`` in Table 3 units."""
        rows = []
        for e in self.estimates.values():
            f = _display_factor(e)
            rows.append([e.name, f"{e.value * f:.5g}", f"{e.std_error * f:.3g}", f"{e.low * f:.5g}",
                         f"{e.high * f:.5g}", e.table_unit or e.unit, f"on {e.on_bound} bound" if e.on_bound else ""])
        return rows

    def to_toml(self) -> str:
        """A parameter file of the fitted set (readable by ``ValveParameters.from_toml``), the
        estimates and their 95 % intervals as comments."""
        head = ["# fitted by reliefvalve_lti calibration: "
                f"{', '.join(self.free)} free, cost {self.cost:.6g} (initial {self.cost_initial:.6g}), "
                f"{self.n_simulations} simulations"]
        for e in self.estimates.values():
            head.append(f"# {e.format(6)}, standard error {e.std_error * _display_factor(e):.4g} "
                        f"{e.table_unit or e.unit}" + (f", on its {e.on_bound} bound" if e.on_bound else ""))
        for i, a in enumerate(self.free):
            for j in range(i + 1, len(self.free)):
                head.append(f"# correlation({a}, {self.free[j]}) = {self.correlation[i, j]:+.4f}")
        for w in self.warnings:
            head.append(f"# warning: {w}")
        return "\n".join(head) + "\n" + self.params.to_toml()


@dataclass(frozen=True)
class CalibrationResult(_FitCore):
    """Result of :func:`calibrate` (SI units).

    Attributes
    ----------
    params : ValveParameters
        The fitted parameter set.
    initial_params : ValveParameters
    free : tuple of str
    estimates : dict
        ``{name: Estimate}``: value, standard error, 95 % interval.
    correlation, covariance : ndarray (n, n)
        Of ``ln(value)`` of the free parameters, in the order of ``free``.
    residuals : dict
        ``{channel: {"rms", "max", "rms_initial", "noise"}}`` [SI of the channel]: the fitted
        and initial root-mean-square residuals, the largest fitted residual and the
        estimated noise level of the measurement.
    trace : Trace
    fitted, initial : dict
        ``{channel: ndarray}``: the simulated responses at the trace times [SI].
    model : str
    warnings : tuple of str
    n_simulations : int
        Simulations run (global stage, local fits and the final Jacobian).
    """

    residuals: dict = field(default_factory=dict)
    trace: Trace | None = None
    fitted: dict = field(default_factory=dict)
    initial: dict = field(default_factory=dict)
    model: str = "original"

    def plot(self, ax=None, **kw):
        """Measurement, initial and fitted responses and the residuals
        (:func:`reliefvalve_lti.plotting.calibration.plot_calibration`); returns the axes."""
        from .plotting.calibration import plot_calibration
        return plot_calibration(self, ax=ax, **kw)

    def summary(self) -> str:
        """A plain-text table of the estimates, the residuals and the warnings."""
        lines = [f"{'parameter':<10} {'value':>11} {'std error':>10} {'95 % low':>11} {'95 % high':>11}  unit"]
        for r in self.table():
            lines.append(f"{r[0]:<10} {r[1]:>11} {r[2]:>10} {r[3]:>11} {r[4]:>11}  {r[5]} {r[6]}".rstrip())
        for c, d in self.residuals.items():
            label, unit, conv = Trace.display(c)
            lines.append(f"residual {c}: rms {conv(d['rms']):.4g} {unit} (initial {conv(d['rms_initial']):.4g}, "
                         f"noise {conv(d['noise']):.4g})")
        lines += [f"warning: {w}" for w in self.warnings]
        return "\n".join(lines)


@dataclass(frozen=True)
class MetricTarget:
    """A reported scalar to fit: ``metric`` of the step response of ``case`` should be ``value``.

    Attributes
    ----------
    metric : str
        One of :data:`~reliefvalve_lti.calibration.METRICS`.
    value : float
        Target [SI of the metric: s, -, Pa].
    sigma : float
        Its uncertainty [same unit], e.g. half a unit of the last printed digit.
    case : str
        Key of the variant in ``cases`` of :func:`fit_metrics` (default ``"default"``).
    """

    metric: str
    value: float
    sigma: float
    case: str = "default"

    def __post_init__(self):
        if self.metric not in METRICS:
            raise ParameterError(f"target metric: {self.metric!r} is not one of {', '.join(METRICS)}")
        if not (math.isfinite(self.value) and math.isfinite(self.sigma) and self.sigma > 0):
            raise ParameterError(f"target {self.metric} ({self.case}): value {self.value!r} must be finite and "
                                 f"sigma {self.sigma!r} positive")


@dataclass(frozen=True)
class MetricFitResult(_FitCore):
    """Result of :func:`fit_metrics` (SI units).

    ``targets``: the :class:`MetricTarget` list; ``achieved`` and ``initial_values``: the
    fitted and starting model values of each target [SI]; ``normalised_residuals``:
    ``(achieved - value) / sigma`` [-]; ``reproduced``: every ``|residual| <= 1``.
    """

    targets: tuple = ()
    achieved: np.ndarray | None = None
    initial_values: np.ndarray | None = None
    cases: dict = field(default_factory=dict)

    @property
    def normalised_residuals(self) -> np.ndarray:
        return np.array([(a - t.value) / t.sigma for a, t in zip(self.achieved, self.targets)])

    @property
    def reproduced(self) -> bool:
        return bool(np.all(np.abs(self.normalised_residuals) <= 1.0))


# -------------------------------------------------------------------------------------------
# helpers
# -------------------------------------------------------------------------------------------
def default_bounds(params, free, span: float = DEFAULT_SPAN) -> dict:
    """Bounds ``{name: (lo, hi)}`` [SI]: ``value / span`` to ``value * span``, within the field's
    plausible range (coefficients at most 1, angles below 90 deg)."""
    out = {}
    for n in free:
        v = getattr(params, n)
        meta = parameter_info(n)
        lo, hi = v / span, v * span
        plo, phi = meta["plausible"]
        if meta["kind"] == "coefficient":
            hi = min(hi, 1.0)
        elif meta["kind"] == "angle":
            hi = min(hi, math.pi / 2 * (1 - 1e-9))
        else:
            lo, hi = max(lo, plo), min(hi, phi)
        out[n] = (lo, hi)
    return out


def noise_level(y) -> float:
    """Noise standard deviation of a sampled signal, from its second differences [unit of y].

    ``1.4826 median|Delta^2 y| / sqrt(6)`` (the median ignores the few large second
    differences at steps and kinks); at least ``1e-6 max|y|``.

    Examples
    --------
    >>> rng = np.random.default_rng(1)
    >>> t = np.linspace(0, 1, 20001)
    >>> round(noise_level(np.sin(3 * t) + 0.01 * rng.standard_normal(t.size)), 3)
    0.01
    """
    y = np.asarray(y, float)
    d2 = y[2:] - 2 * y[1:-1] + y[:-2]
    s = 1.4826 * float(np.median(np.abs(d2))) / math.sqrt(6.0)
    return max(s, 1e-6 * float(np.max(np.abs(y))), 1e-300)


def _check_free(params, free, bounds):
    if isinstance(free, str):
        free = tuple(s.strip() for s in free.split(",") if s.strip())
    free = tuple(resolve_name(n, "free") for n in free)
    if not free:
        raise ParameterError("free: no parameter to fit; name at least one, e.g. free=('V_A', 'E')")
    if len(set(free)) != len(free):
        raise ParameterError(f"free: {list(free)} names a parameter twice")
    b = default_bounds(params, free)
    for k, v in dict(bounds or {}).items():
        name = resolve_name(k, "bounds")
        if name not in free:
            raise ParameterError(f"bounds: {name!r} is not a free parameter ({', '.join(free)})")
        try:
            lo, hi = (float(x) for x in v)
        except (TypeError, ValueError):
            raise ParameterError(f"bounds: {name}={v!r} must be a pair (low, high) in SI") from None
        if not (0 < lo < hi and math.isfinite(hi)):
            raise ParameterError(f"bounds: {name} = ({lo:g}, {hi:g}) must satisfy 0 < low < high")
        b[name] = (lo, hi)
    for n in free:
        v = getattr(params, n)
        lo, hi = b[n]
        if not lo <= v <= hi:
            raise ParameterError(f"bounds: the starting value {n} = {v:g} lies outside its bounds "
                                 f"({lo:g}, {hi:g}) [SI]; start inside them (CLI: --set {n}=...) or widen them")
    return free, b


class _Evaluator:
    """Simulate candidate parameter sets ``theta = ln(values of free)``; counts the runs.

    The one place where the simulated system is chosen and run: today the isolated
    valve (``simulate`` one by one, ``simulate_batch`` for :data:`BATCH_MIN` runs or more);
    a valve in its circuit goes here (same two methods, the circuit's simulation)."""

    def __init__(self, base, free, solver, circuit=None):
        self.base, self.free = base, free
        self.solver = dict(solver or {})
        self.n_sim = 0
        self.line = {} if circuit is None else {"circuit": circuit}     # the simulator's circuit= (None: none)

    def params_at(self, theta, base=None) -> ValveParameters:
        return base_replace(self.base if base is None else base, dict(zip(self.free, np.exp(np.asarray(theta, float)))))

    def batch_at(self, thetas, base=None) -> ParameterBatch:
        thetas = np.atleast_2d(thetas)
        arrays = {n: np.exp(thetas[:, i]) for i, n in enumerate(self.free)}
        return ParameterBatch.from_base(self.base if base is None else base, **arrays)

    def _tol(self):
        return {k: v for k, v in self.solver.items() if k in ("rtol", "atol")}

    def traces(self, thetas, *, model, kind, spec, profile, channels, t, dt_out, strict=False):
        """``(m, len(channels) * len(t))``: the simulated channels at the times ``t``, NaN rows for failures."""
        out = np.full((len(thetas), len(channels) * len(t)), np.nan)
        self.n_sim += len(thetas)
        batch = kind in ("step", "ramp") and self.solver.get("method", "rodas4") == "rodas4"
        if batch and len(thetas) >= BATCH_MIN:
            keep = "p_s" if tuple(channels) == ("p_s",) else "all"
            kw = {k: v for k, v in spec.items() if k != "flow"}
            res = simulate_batch(self.batch_at(thetas), model=model, scenario=kind, keep=keep, on_failure="nan",
                                 flow=spec["flow"], dt_out=dt_out, **self._tol(), **self.line, **kw)
            for i in np.nonzero(res.ok)[0]:
                if keep == "p_s":
                    out[i] = np.interp(t, res.t, res.p_s[i])
                else:
                    r = res[i]
                    out[i] = np.concatenate([np.interp(t, r.t, getattr(r, c)) for c in channels])
            return out
        for i, th in enumerate(thetas):
            try:
                r = simulate(self.params_at(th), model=model, profile=profile, dt_out=dt_out, **self.solver,
                             **self.line)
            except SimulationError:
                if strict:
                    raise
                continue
            out[i] = np.concatenate([np.interp(t, r.t, getattr(r, c)) for c in channels])
        return out

    def metrics(self, thetas, *, base, model, kind, spec, strict=False):
        """``{metric: (m,)}`` step or ramp metrics of :data:`METRICS` (NaN for failed runs)."""
        self.n_sim += len(thetas)
        kw = {k: v for k, v in spec.items() if k != "flow"}
        if len(thetas) >= BATCH_MIN:
            return simulate_batch(self.batch_at(thetas, base), model=model, scenario=kind, keep="none",
                                  on_failure="nan", flow=spec["flow"], **self._tol(), **self.line, **kw).metrics
        rows = {name: np.full(len(thetas), np.nan) for name in METRICS}
        run = simulate_step if kind == "step" else simulate_ramp
        for i, th in enumerate(thetas):
            try:
                r = run(self.params_at(th, base), model=model, flow=spec["flow"], **self._tol(), **self.line, **kw)
            except SimulationError:
                if strict:
                    raise
                continue
            for name in METRICS:
                rows[name][i] = r.metrics[name]
        return rows


def _check_circuit(circuit):
    """None or one :class:`~reliefvalve_lti.circuit.Circuit` (a batch of circuits is not a fit)."""
    if circuit is None:
        return
    if not isinstance(circuit, Circuit):
        raise ParameterError(f"circuit: expected a Circuit or None, got {type(circuit).__name__}")
    if circuit.shape:
        raise ParameterError(f"circuit: expected one circuit, got a batch of shape {circuit.shape}")


def base_replace(base, values) -> ValveParameters:
    """``base`` with ``values`` (SI) replaced; implausible values allowed (the fit's bounds rule)."""
    return base.replace(allow_implausible=True, **{k: float(v) for k, v in values.items()})


def _scenario_spec(scenario, trace, params, flow_default=None):
    """Normalise ``scenario`` into ``("profile", FlowProfile)`` or ``(kind, kwargs)`` for step/ramp."""
    if scenario is None:
        if trace is None or trace.flow is None:
            raise ParameterError("scenario: the trace has no flow column (Q [L/min]); give the scenario, "
                                 "e.g. scenario={'kind': 'step', 't_step': 0.05}")
        return "profile", trace.flow_profile()
    if isinstance(scenario, FlowProfile):
        return "profile", scenario
    if isinstance(scenario, str):
        scenario = {"kind": scenario}
    if not isinstance(scenario, Mapping):
        raise ParameterError(f"scenario: expected a FlowProfile or a dict like {{'kind': 'step'}}, got "
                             f"{type(scenario).__name__}")
    sc = dict(scenario)
    kind = sc.pop("kind", "step")
    allowed = {"step": {"flow", "t_step", "flow_initial", "t_end"},
               "ramp": {"flow", "t_ramp", "t_hold", "flow_initial", "t_start"}}
    if kind not in allowed:
        raise ParameterError(f"scenario: kind {kind!r} is not 'step' or 'ramp'")
    extra = set(sc) - allowed[kind]
    if extra:
        raise ParameterError(f"scenario: unknown option(s) {sorted(extra)} for a {kind}; "
                             f"allowed: {sorted(allowed[kind])}")
    sc["flow"] = resolve_flow(params, flow=sc.get("flow"))
    if kind == "step":
        sc.setdefault("t_step", 0.05)
        if trace is not None:
            sc.setdefault("t_end", float(trace.t[-1]))
        sc.setdefault("t_end", 0.15)
    return kind, sc


def _profile_of(kind, spec):
    if kind == "profile":
        return spec
    if kind == "step":
        return FlowProfile.step(flow=spec["flow"], t_step=spec.get("t_step", 0.05), t_end=spec.get("t_end", 0.15),
                                flow_initial=spec.get("flow_initial", 0.0))
    return FlowProfile.ramp(flow=spec["flow"], t_ramp=spec.get("t_ramp", 1.0), t_hold=spec.get("t_hold", 0.05),
                            flow_initial=spec.get("flow_initial", 0.0), t_start=spec.get("t_start", 0.0))


# -------------------------------------------------------------------------------------------
# the least-squares engine
# -------------------------------------------------------------------------------------------
class _Problem:
    """Residual vector and its Jacobian in ``theta``; many thetas at once through ``many``."""

    def __init__(self, many, n_res):
        self.many = many           # thetas (m, n) -> residuals (m, n_res), NaN rows for failures
        self.n_res = n_res
        self._cache = {}

    def f_many(self, thetas):
        R = self.many(np.atleast_2d(thetas))
        bad = ~np.all(np.isfinite(R), axis=1)
        R[bad] = 1e3      # a failed run: a large, finite penalty the optimiser retreats from
        return R

    def f(self, theta):
        key = np.asarray(theta, float).tobytes()
        if key not in self._cache:
            self._cache = {key: self.f_many(np.asarray(theta, float)[None, :])[0]}
        return self._cache[key]

    def jac(self, theta, h=FD_STEP, central=False):
        theta = np.asarray(theta, float)
        n = len(theta)
        if central:
            pts = np.concatenate([theta + h * np.eye(n), theta - h * np.eye(n)])
            R = self.f_many(pts)
            return ((R[:n] - R[n:]) / (2 * h)).T
        f0 = self.f(theta)
        R = self.f_many(theta + h * np.eye(n))
        return ((R - f0) / h).T


def _solve(problem, theta0, lo, hi, starts, seed, max_nfev):
    """Global stage, then one trust-region fit from the best point found.

    ``starts`` scrambled-Sobol points of the log box are evaluated together with the
    starting point; the local fit (``trf``, ``x_scale="jac"``) starts from the lowest
    cost.  ``ftol = xtol = 1e-6``: the cost is then within ``1e-6`` of its minimum relative
    to itself, far below the change of 0.5 that moves it by one standard deviation."""
    from scipy.optimize import least_squares
    n = len(theta0)
    start = np.asarray(theta0, float)
    if starts:
        from scipy.stats import qmc
        m = 2 ** int(math.ceil(math.log2(max(int(starts), 1))))
        S = qmc.Sobol(d=n, scramble=True, seed=seed).random(m)[:int(starts)]
        pts = np.concatenate([start[None, :], lo + S * (hi - lo)])
        cost = 0.5 * np.sum(problem.f_many(pts) ** 2, axis=1)
        start = pts[int(np.argmin(cost))]
    sol = least_squares(problem.f, np.clip(start, lo, hi), jac=problem.jac, bounds=(lo, hi), method="trf",
                        x_scale="jac", xtol=1e-6, ftol=1e-6, gtol=1e-8, max_nfev=max_nfev)
    return sol, 1 + int(starts or 0)


def _statistics(problem, theta, lo, hi, free, base, initial, n_data, sigma_known, trace_name=""):
    """Estimates, covariance, correlation and warnings at the optimum ``theta``."""
    from scipy.stats import norm, t as student_t
    J = problem.jac(theta, central=True)
    r = problem.f(theta)
    n = len(theta)
    dof = n_data - n
    s2 = float(r @ r) / dof if dof > 0 else 1.0
    scale = max(1.0, s2) if sigma_known else s2
    msgs = []
    JTJ = J.T @ J
    U, sv, Vt = np.linalg.svd(J, full_matrices=False)
    tiny = sv <= sv[0] * 1e-10 if sv.size and sv[0] > 0 else np.ones_like(sv, bool)
    if np.any(tiny):
        cov = np.full((n, n), np.nan)
        se = np.full(n, np.inf)
        weak = [free[int(np.argmax(np.abs(Vt[k])))] for k in np.nonzero(tiny)[0]]
        msgs.append(f"the data do not determine {', '.join(weak)} (J^T J is singular); fix it or add data that see it")
        corr = np.full((n, n), np.nan)
        np.fill_diagonal(corr, 1.0)
    else:
        cov = scale * np.linalg.inv(JTJ)
        se = np.sqrt(np.diag(cov))
        corr = cov / np.outer(se, se)
        corr = 0.5 * (corr + corr.T)
        np.fill_diagonal(corr, 1.0)
    # known sigma (metric targets): normal quantile; sigma estimated from the residuals: Student t
    q = float(norm.ppf(0.975)) if sigma_known else float(student_t.ppf(0.975, max(dof, 1)))
    estimates = {}
    for i, name in enumerate(free):
        v = float(math.exp(theta[i]))
        meta = parameter_info(name)
        on = ""
        if theta[i] - lo[i] < 1e-3:
            on = "lower"
        elif hi[i] - theta[i] < 1e-3:
            on = "upper"
        if on:
            b = math.exp(lo[i] if on == "lower" else hi[i])
            msgs.append(f"{name} ended on its {on} bound ({_in_table_unit(name, b)}); widen the bounds or fix it")
        with np.errstate(over="ignore", invalid="ignore"):
            low, high = v * float(np.exp(-q * se[i])), v * float(np.exp(q * se[i]))
        estimates[name] = Estimate(name=name, value=v, initial=float(getattr(initial, name)),
                                   std_error=float(v * se[i]), low=float(low), high=float(high),
                                   lower_bound=float(math.exp(lo[i])), upper_bound=float(math.exp(hi[i])),
                                   unit=meta["unit"], table_unit=meta["table_unit"], on_bound=on)
    for i, name in enumerate(free):
        if np.isfinite(se[i]) and se[i] > 1.0:
            msgs.append(f"the data hardly determine {name}: its standard error is {se[i]:.3g} in ln({name}) "
                        f"(95 % interval wider than a factor of {math.exp(2 * q):.0f}); fix it or add data that see it")
    for i in range(n):
        for j in range(i + 1, n):
            c = corr[i, j]
            if np.isfinite(c) and abs(c) > CORRELATION_LIMIT:
                msgs.append(f"{free[i]} and {free[j]} are strongly correlated (corr = {c:+.4f}): the data "
                            f"determine mainly a combination of them, and their intervals hold only jointly; fix "
                            f"one, or add a channel or a scenario that sees them differently")
    return estimates, cov, corr, dof, msgs


def _warn_all(msgs):
    for m in msgs:
        warnings.warn(m, CalibrationWarning, stacklevel=3)


# -------------------------------------------------------------------------------------------
# fitting a trace
# -------------------------------------------------------------------------------------------
def calibrate(params=None, trace=None, *, free=("V_A", "E"), bounds=None, scenario=None, weights=None,
              circuit=None, model: str = "original", starts: int | None = None, seed: int = 0,
              solver: Mapping | None = None, max_nfev: int = 60) -> CalibrationResult:
    """Fit free parameters of the valve model to a measured trace (least squares).

    Parameters
    ----------
    params : ValveParameters, optional
        The starting set; its other fields stay fixed.  Default Table 3.
    trace : Trace
        The measurement (:func:`reliefvalve_lti.traces.read_trace`) [SI].
    free : sequence of str or str
        Parameters to fit (``"V_A,E"`` is accepted); default ``("V_A", "E")``.
    bounds : dict, optional
        ``{name: (low, high)}`` [SI]; default :func:`default_bounds` (factor 10 each side).
    scenario : FlowProfile, str or dict, optional
        The input flow: a :class:`~reliefvalve_lti.simulation.FlowProfile`, or
        ``{"kind": "step", "flow": Q, "t_step": T, "flow_initial": Q0}`` [m^3/s, s]
        (``"ramp"``: ``flow, t_ramp, t_hold, t_start, flow_initial``); missing options take
        the simulator's defaults (``flow`` the default operating flow), a step ends at the
        trace's last time.  Default: the trace's flow column.
    weights : dict, optional
        ``{channel: w}`` multiplying the noise-normalised residuals; channels not named are
        dropped.  Default: every measured channel, weight 1.
    circuit : Circuit, optional
        Fit the valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`, one circuit): every
        candidate is simulated fed through the line (see the module docstring).  None (default):
        the isolated valve.
    model : {"original", "contrast"}
        The valve.
    starts : int, optional
        Quasi-random points of the global stage; default ``4 n + 4`` for ``n`` free
        parameters; 0 fits from the starting set only.
    seed : int
        Seed of the global stage.
    solver : dict, optional
        Options of :func:`~reliefvalve_lti.simulation.simulate` (``method, rtol, atol``);
        the default compiled solver runs batches in parallel.
    max_nfev : int
        Iteration limit of each local fit.

    Returns
    -------
    CalibrationResult

    Raises
    ------
    ParameterError
        Bad free names, bounds, weights or scenario; a circuit that is not one Circuit.
    SimulationError
        The starting set cannot be simulated (or bad ``solver`` options).

    Notes
    -----
    A trace that ends in a sustained oscillation (a limit cycle) has a rugged cost: the
    phase of the oscillation drifts with every parameter, so the time-domain residuals
    have many local minima.  Measured on a 30 mL / 1.2 GPa trace ringing at 0.8 kHz with
    2 MPa: 12 and 64 global points end about 160 times above the noise level, 256 points 24
    times.  Fit such a trace on its transient (cut the trace before the oscillation
    settles), or fit its amplitude and frequency with :func:`fit_metrics` (``ripple``,
    ``oscillation_frequency``).

    Examples
    --------
    >>> from reliefvalve_lti import ValveParameters
    >>> from reliefvalve_lti.simulation import simulate_step
    >>> from reliefvalve_lti.traces import Trace
    >>> true = ValveParameters().replace(V_A="0.3 L", E="1.2 GPa")
    >>> tr = Trace.from_simulation(simulate_step(true, model="original", t_end=0.1), ("p_s", "x"),
    ...                            every=10, noise=0.005, seed=1)
    >>> res = calibrate(ValveParameters(), tr, scenario={"kind": "step", "t_step": 0.05})
    >>> [round(v, 2) for v in (res.values["V_A"] * 1e3, res.values["E"] / 1e9)]
    [0.3, 1.2]
    """
    start_time = time.perf_counter()
    _check_circuit(circuit)
    if not isinstance(trace, Trace):
        raise ParameterError(f"trace: expected a Trace (see read_trace), got {type(trace).__name__}")
    if model not in ("original", "contrast"):
        raise ParameterError(f"model: {model!r} is not 'original' or 'contrast'")
    if solver is not None and not isinstance(solver, Mapping):
        raise ParameterError(f"solver: expected a dict of simulate options, got {type(solver).__name__}")
    base = resolve_params(params)
    free, b = _check_free(base, free, bounds)
    channels = _channels(trace, weights)
    kind, spec = _scenario_spec(scenario, trace, base)
    profile = _profile_of(kind, spec)
    if trace.t[0] < float(profile.times[0]) - 1e-12 or trace.t[-1] > profile.t_end * (1 + 1e-9) + 1e-12:
        raise ParameterError(f"scenario: the flow input spans {profile.times[0]:g} to {profile.t_end:g} s, "
                             f"the trace {trace.t[0]:g} to {trace.t[-1]:g} s; the input must cover the trace")
    dt_trace = float(np.min(np.diff(trace.t)))
    span = profile.t_end - float(profile.times[0])
    dt_out = span / max(4, math.ceil(span / min(DEFAULT_DT_OUT, dt_trace)))
    ev = _Evaluator(base, free, solver, circuit)
    sigma = {c: noise_level(trace[c]) for c in channels}
    wts = {c: (1.0 if weights is None else float(weights[c])) for c in channels}
    meas = np.concatenate([trace[c] for c in channels])
    norm = np.concatenate([np.full(len(trace), wts[c] / sigma[c]) for c in channels])

    def responses(thetas):
        return ev.traces(np.atleast_2d(thetas), model=model, kind=kind, spec=spec, profile=profile,
                         channels=channels, t=trace.t, dt_out=dt_out)

    problem = _Problem(lambda th: (responses(th) - meas) * norm, len(meas))
    theta0 = np.log([getattr(base, n) for n in free])
    lo = np.log([b[n][0] for n in free])
    hi = np.log([b[n][1] for n in free])
    n = len(free)
    starts = 4 * n + 4 if starts is None else int(starts)
    # the starting set must simulate (bad solver options or a failing start are reported, not fitted around)
    y0 = ev.traces(theta0[None, :], model=model, kind=kind, spec=spec, profile=profile, channels=channels,
                   t=trace.t, dt_out=dt_out, strict=True)[0]
    cost0 = 0.5 * float(np.sum(((y0 - meas) * norm) ** 2)) if np.all(np.isfinite(y0)) else math.inf
    sol, n_starts = _solve(problem, theta0, lo, hi, starts, seed, max_nfev)
    theta = sol.x
    fitted = ev.params_at(theta)
    estimates, cov, corr, dof, msgs = _statistics(problem, theta, lo, hi, free, base, base, len(meas), False)
    yf = responses(theta[None, :])[0]
    L = len(trace)
    fitted_ch = {c: yf[k * L:(k + 1) * L] for k, c in enumerate(channels)}
    init_ch = {c: y0[k * L:(k + 1) * L] for k, c in enumerate(channels)}
    resid = {c: {"rms": float(np.sqrt(np.mean((fitted_ch[c] - trace[c]) ** 2))),
                 "max": float(np.max(np.abs(fitted_ch[c] - trace[c]))),
                 "rms_initial": float(np.sqrt(np.mean((init_ch[c] - trace[c]) ** 2))),
                 "noise": sigma[c]} for c in channels}
    _warn_all(msgs)
    return CalibrationResult(params=fitted, initial_params=base, free=free, estimates=estimates, correlation=corr,
                             covariance=cov, cost=float(sol.cost), cost_initial=cost0, dof=dof,
                             warnings=tuple(msgs), n_simulations=ev.n_sim, n_starts=n_starts,
                             wall_time=time.perf_counter() - start_time, success=bool(sol.success),
                             message=str(sol.message), residuals=resid, trace=trace, fitted=fitted_ch,
                             initial=init_ch, model=model)


def _channels(trace, weights):
    if weights is None:
        return tuple(trace.names)
    if not isinstance(weights, Mapping):
        raise ParameterError(f"weights: expected a dict {{channel: weight}}, got {type(weights).__name__}")
    out = []
    for c, w in weights.items():
        if c not in CHANNELS:
            raise ParameterError(f"weights: {c!r} is not a channel; expected one of {', '.join(CHANNELS)}")
        if c not in trace.channels:
            raise ParameterError(f"weights: the trace has no channel {c!r} (it has {', '.join(trace.names)})")
        try:
            wf = float(w)
        except (TypeError, ValueError):
            raise ParameterError(f"weights: {c}={w!r} is not a number") from None
        if not (math.isfinite(wf) and wf >= 0):
            raise ParameterError(f"weights: {c}={w!r} must be a finite number >= 0")
        if wf > 0:
            out.append(c)
    if not out:
        raise ParameterError("weights: every channel has weight 0; nothing to fit")
    return tuple(c for c in trace.names if c in out)


# -------------------------------------------------------------------------------------------
# fitting reported metrics
# -------------------------------------------------------------------------------------------
def fit_metrics(params=None, targets: Sequence[MetricTarget] = (), *, free=("V_A", "E"), bounds=None,
                cases: Mapping | None = None, scenario=None, circuit=None, model: str = "original",
                starts: int | None = None, seed: int = 0, solver: Mapping | None = None,
                max_nfev: int = 60) -> MetricFitResult:
    """Fit free parameters so that the step metrics of one or several valve variants hit targets.

    Parameters
    ----------
    params : ValveParameters, optional
        Starting set (default Table 3); shared by every case.
    targets : sequence of MetricTarget
        The reported numbers with their uncertainties [SI].
    free, bounds, circuit, starts, seed, max_nfev :
        As :func:`calibrate`.
    cases : dict, optional
        ``{case: {"model": "contrast", "d_r2": 1.6e-3, ...}}``: each variant's model and the
        fields it changes from ``params`` [SI]; the free parameters are shared by all cases.
        Default one case ``"default"`` of ``model``.
    scenario : dict or str, optional
        The step or ramp of every case (as in :func:`calibrate`); default the 0 -> default
        flow step at 50 ms, 150 ms long.
    solver : dict, optional
        ``rtol, atol`` of :func:`~reliefvalve_lti.simulation.simulate_batch`.

    Returns
    -------
    MetricFitResult

    Examples
    --------
    A reach time of 10.0 ms (+- 0.05 ms) at Table 3's E = 800 MPa needs V_A of about 0.52 L:

    >>> t = MetricTarget("reach_time", 10.0e-3, 0.05e-3)
    >>> res = fit_metrics(None, [t], free=("V_A",), starts=0)
    >>> res.reproduced, round(float(res.values["V_A"]) * 1e3, 2)
    (True, 0.52)
    """
    start_time = time.perf_counter()
    _check_circuit(circuit)
    base = resolve_params(params)
    free, b = _check_free(base, free, bounds)
    targets = tuple(targets)
    if not targets:
        raise ParameterError("targets: give at least one MetricTarget")
    cases = {"default": {"model": model}} if cases is None else {k: dict(v) for k, v in cases.items()}
    for t in targets:
        if t.case not in cases:
            raise ParameterError(f"target {t.metric}: case {t.case!r} is not one of {', '.join(cases)}")
    case_base = {}
    for k, c in cases.items():
        m = c.pop("model", model)
        if m not in ("original", "contrast"):
            raise ParameterError(f"cases: {k!r} has model {m!r}; expected 'original' or 'contrast'")
        clash = set(c) & set(free)
        if clash:
            raise ParameterError(f"cases: {k!r} sets free parameter(s) {sorted(clash)}")
        case_base[k] = (m, base_replace(base, c) if c else base)
    kind, spec = _scenario_spec(scenario if scenario is not None else "step", None, base)
    solver = dict(solver or {})
    ev = _Evaluator(base, free, solver, circuit)
    names = list(cases)
    tv = np.array([t.value for t in targets])
    ts = np.array([t.sigma for t in targets])

    def metrics(thetas, strict=False):
        thetas = np.atleast_2d(thetas)
        vals = {k: ev.metrics(thetas, base=case_base[k][1], model=case_base[k][0], kind=kind, spec=spec,
                              strict=strict) for k in names}
        return np.stack([vals[t.case][t.metric] for t in targets], axis=1)

    problem = _Problem(lambda th: (metrics(th) - tv) / ts, len(targets))
    theta0 = np.log([getattr(base, n) for n in free])
    lo = np.log([b[n][0] for n in free])
    hi = np.log([b[n][1] for n in free])
    n = len(free)
    starts = 4 * n + 4 if starts is None else int(starts)
    m0 = metrics(theta0, strict=True)[0]
    r0 = (m0 - tv) / ts
    cost0 = 0.5 * float(np.sum(r0 ** 2)) if np.all(np.isfinite(r0)) else math.inf
    sol, n_starts = _solve(problem, theta0, lo, hi, starts, seed, max_nfev)
    theta = sol.x
    estimates, cov, corr, dof, msgs = _statistics(problem, theta, lo, hi, free, base, base, len(targets), True)
    achieved = metrics(theta)[0]
    worst = float(np.max(np.abs((achieved - tv) / ts)))
    if not worst <= 1.0:
        msgs.append(f"the targets are not met within their sigma (largest |residual| {worst:.3g} sigma): the "
                    f"fitted set is the best compromise and its intervals describe the curvature there, not "
                    f"an uncertainty of a reproduction")
    _warn_all(msgs)
    return MetricFitResult(params=ev.params_at(theta), initial_params=base, free=free, estimates=estimates,
                           correlation=corr, covariance=cov, cost=float(sol.cost), cost_initial=cost0, dof=dof,
                           warnings=tuple(msgs), n_simulations=ev.n_sim, n_starts=n_starts,
                           wall_time=time.perf_counter() - start_time, success=bool(sol.success),
                           message=str(sol.message), targets=targets, achieved=achieved, initial_values=m0,
                           cases={k: {"model": v[0]} for k, v in case_base.items()})
