"""Uncertainty of the valve's stability: Latin-hypercube Monte Carlo over the uncertain coefficients.

The paper notes (Sec. 6) that the damping and friction coefficients cannot be
calculated accurately; the discharge and velocity coefficients, the bulk modulus
(entrained air) and the chamber volumes are not known exactly either.  This module
samples them, seeded and reproducibly, and reports for each candidate ``d_r2``:
the probability that the valve is linearly stable, the distributions of the
smallest damping ratio (and, with the nonlinear simulator, of the ripple and the
response time), and which uncertain coefficient matters most.

Uncertain factors
-----------------
Every distribution is a *multiplicative factor* on the base value, so the same
study applies to any parameter set.  The names are parameter fields, plus two
damping factors:

``f_1``, ``f_2``
    scale the damping coefficients ``f_1`` (Eqs. 10-12) and ``f_2`` (Eqs. 16-18) by the
    factor.  They are applied by scaling the two fields that enter *only* the damping,
    ``A_m`` and ``l_1`` (``A_p`` and ``l_2`` for ``f_2``), by the same factor: both
    terms of ``f = mu A_m / delta_1 + C_d1 pi d_1 l_1 sin(alpha) sqrt(2 rho p_s)`` then
    scale exactly, and nothing else in the model changes (the other fields in those
    terms, ``mu``, ``delta``, ``C_d``, ``d``, ``alpha``, also enter the flows or forces).
    A perturbed ``C_d1`` still changes ``f_1`` through its transient-flow-force term,
    as physics demands.

:data:`DEFAULT_DISTRIBUTIONS` (stated assumptions of the toolkit, not from the paper):

=========  =========================  =================================================
factor     distribution of the factor  reason
=========  =========================  =================================================
C_d1 C_d2  uniform 0.9 - 1.1           discharge coefficients of sharp poppet seats
                                        vary with opening and Reynolds number (+-10 %)
C_v1 C_v2  uniform 0.96 - 1.02         velocity coefficients close to 1 (0.94 - 0.9996)
f_1 f_2    log-uniform 0.5 - 2         "cannot be calculated accurately" (Sec. 6)
E          uniform 0.75 - 1.25         entrained air and hose compliance (600-1000 MPa)
V_A V_B    uniform 0.8 - 1.2           chamber volumes known to +-20 %
V_C        uniform 0.8 - 1.2
=========  =========================  =================================================

With ``circuit=`` (the valve fed through an inlet line, :class:`reliefvalve_lti.circuit.Circuit`)
every sample is the coupled valve + line model, and the distributions may also scale the
line's length and bore (:data:`CIRCUIT_FACTORS`); the factor on ``E`` changes the line's wave
speed too, since the oil's bulk modulus enters the line's effective one.

Sampling is a scrambled Latin hypercube (:class:`scipy.stats.qmc.LatinHypercube`) with
the given seed; the same samples are used for every candidate diameter (common
random numbers), so differences between candidates are not sampling noise.  The
sensitivity ranking is the Spearman rank correlation of each factor with the
smallest damping ratio at one candidate (default: the one nearest the base
``d_r2``).
"""
from __future__ import annotations

import warnings
from dataclasses import dataclass, field
from typing import Any, Mapping

import numpy as np

from .export import write_csv
from .errors import ReliefValveError, ParameterError
from .parameters import ValveParameters, ParameterBatch, PARAMETER_NAMES, resolve_name, resolve_params
from .steady_state import resolve_flow
from .study import AXIS_FLOW, CIRCUIT_AXES, LINEAR_CHUNK, axis_values, run_points, study_description
from .export import json_ready

__all__ = ["Uniform", "LogUniform", "Normal", "DEFAULT_DISTRIBUTIONS", "DAMPING_FACTORS", "uncertainty_study",
           "UncertaintyResult", "sample_factors", "apply_factors", "DEFAULT_CANDIDATES", "NONLINEAR_KEYS",
           "CIRCUIT_FACTORS"]

DAMPING_FACTORS = {"f_1": ("A_m", "l_1"), "f_2": ("A_p", "l_2")}
"""Damping scale factors and the fields they scale (both only enter ``f_1`` / ``f_2``)."""

DEFAULT_CANDIDATES = np.array([0.3e-3, 0.4e-3, 0.6e-3, 0.8e-3, 1.2e-3, 1.6e-3])
"""Candidate orifice diameters of the default study [m]."""


@dataclass(frozen=True)
class Uniform:
    """Uniform factor on ``[low, high]`` [-]."""

    low: float
    high: float

    def ppf(self, u):
        return self.low + (self.high - self.low) * np.asarray(u)

    def describe(self):
        return f"uniform {self.low:g} - {self.high:g}"


@dataclass(frozen=True)
class LogUniform:
    """Log-uniform factor on ``[low, high]`` [-] (equal odds of halving and doubling)."""

    low: float
    high: float

    def ppf(self, u):
        return self.low * (self.high / self.low) ** np.asarray(u)

    def describe(self):
        return f"log-uniform {self.low:g} - {self.high:g}"


@dataclass(frozen=True)
class Normal:
    """Normal factor, mean ``mean`` and standard deviation ``sd`` [-], truncated to
    ``mean +- 4 sd`` (keeps coefficients positive)."""

    mean: float
    sd: float

    def ppf(self, u):
        from scipy.stats import norm
        u = np.clip(np.asarray(u), norm.cdf(-4), norm.cdf(4))
        return self.mean + self.sd * norm.ppf(u)

    def describe(self):
        return f"normal {self.mean:g} +- {self.sd:g}"


DEFAULT_DISTRIBUTIONS: dict = {
    "C_d1": Uniform(0.9, 1.1), "C_d2": Uniform(0.9, 1.1),
    "C_v1": Uniform(0.96, 1.02), "C_v2": Uniform(0.96, 1.02),
    "f_1": LogUniform(0.5, 2.0), "f_2": LogUniform(0.5, 2.0),
    "E": Uniform(0.75, 1.25),
    "V_A": Uniform(0.8, 1.2), "V_B": Uniform(0.8, 1.2), "V_C": Uniform(0.8, 1.2),
}
"""Default uncertain factors (multiplicative, see the module docstring)."""


CIRCUIT_FACTORS = tuple(CIRCUIT_AXES)
"""Factors on the inlet line of a study with ``circuit=`` (``line_length``, ``line_diameter``):
multiplicative on the circuit's value, like the valve's factors.  The line's wave speed also
follows the factor on ``E`` (the oil's bulk modulus enters the line's effective one)."""


def _check_distributions(dists: Mapping) -> dict:
    out = {}
    for name, d in dists.items():
        if name not in DAMPING_FACTORS and name not in CIRCUIT_FACTORS:
            name = resolve_name(name, "distributions")
            if name == "d_r2":
                raise ParameterError("distributions: d_r2 is the design variable (candidates), not an uncertain factor")
        if not hasattr(d, "ppf"):
            raise ParameterError(f"distributions: {name!r} needs a distribution (Uniform, LogUniform, Normal), got {d!r}")
        out[name] = d
    if not out:
        raise ParameterError("distributions: at least one uncertain factor is needed")
    return out


def sample_factors(distributions: Mapping, samples: int, seed: int) -> np.ndarray:
    """Latin-hypercube factors, shape ``(samples, len(distributions))``, reproducible by ``seed``."""
    from scipy.stats import qmc
    if int(samples) < 2:
        raise ReliefValveError(f"samples: {samples!r} must be at least 2")
    u = qmc.LatinHypercube(d=len(distributions), rng=np.random.default_rng(int(seed))).random(int(samples))
    return np.column_stack([d.ppf(u[:, i]) for i, d in enumerate(distributions.values())])


def apply_factors(base: ValveParameters, names, factors: np.ndarray, extra: Mapping | None = None) -> ParameterBatch:
    """A batch with each named field multiplied by its factor (``f_1``/``f_2`` scale the
    damping fields, see :data:`DAMPING_FACTORS`).  ``extra`` sets further fields (arrays)."""
    factors = np.asarray(factors, dtype=float)
    arrays = {n: np.full(factors.shape[0], getattr(base, n)) for n in PARAMETER_NAMES}
    for i, name in enumerate(names):
        targets = DAMPING_FACTORS.get(name, (name,))
        for t in targets:
            arrays[t] = arrays[t] * factors[:, i]
    for k, v in (extra or {}).items():
        arrays[k] = np.broadcast_to(np.asarray(v, dtype=float), factors.shape[:1]).copy()
    for k in ("C_d1", "C_d2", "C_v1", "C_v2", "C_r1"):
        if np.any(arrays[k] > 1.0):
            raise ParameterError(f"distributions: the factor on {k} gives {float(arrays[k].max()):.4g} > 1; "
                                 f"a coefficient must lie in (0, 1]")
    return ParameterBatch(arrays)


@dataclass
class UncertaintyResult:
    """Monte Carlo results per candidate orifice diameter.

    Attributes
    ----------
    d_r2 : ndarray, shape (k,)
        Candidate diameters [m].
    names : list of str
        Uncertain factors.
    factors : ndarray, shape (n, len(names))
        The sampled factors (the same for every candidate).
    metrics : dict of ndarray, shape (k, n)
        ``min_damping`` [-], ``max_real_part`` [rad/s] (worst case over ``flows``), and
        with the simulator (:data:`~reliefvalve_lti.uncertainty.NONLINEAR_KEYS`) ``ripple`` [Pa], ``reach_time``,
        ``settling_time`` [s], ``dominant_frequency`` [rad/s], ``main_seat_impacts``,
        ``pilot_seat_impacts`` [count] and ``chatter`` [1.0 or 0.0] of the step response.
    flows : ndarray
        Flows at which each sample is evaluated [m^3/s].
    seed : int
    distributions : dict
    params : ValveParameters
        The nominal parameter set.
    circuit : Circuit or None
        The circuit of a study of the valve in its circuit (None: the isolated valve).
    """

    d_r2: np.ndarray
    names: list
    factors: np.ndarray
    metrics: dict
    flows: np.ndarray
    seed: int
    distributions: dict = field(repr=False, default_factory=dict)
    params: ValveParameters = field(default_factory=ValveParameters, repr=False)
    circuit: Any = field(default=None, repr=False)

    @property
    def n_samples(self) -> int:
        return int(self.factors.shape[0])

    @property
    def stable(self) -> np.ndarray:
        """(k, n) booleans: linearly stable at every flow."""
        with np.errstate(invalid="ignore"):
            return np.asarray(self.metrics["max_real_part"] < 0)

    def probability_stable(self, z: float = 1.959964):
        """Probability of linear stability per candidate with the Wilson score interval.

        Returns ``(p, low, high)`` arrays of shape (k,)."""
        n = self.n_samples
        p = self.stable.mean(axis=1)
        return (p,) + _wilson(p, n, z)

    def probability(self, metric: str, threshold: float, above: bool = True) -> np.ndarray:
        """Fraction of samples with ``metric >= threshold`` (``above``) or ``<= threshold``, per candidate."""
        v = self.metrics[metric]
        with np.errstate(invalid="ignore"):
            return np.mean(v >= threshold if above else v <= threshold, axis=1)

    def probability_chatter(self, z: float = 1.959964):
        """Probability that the valve chatters after the step (the ``chatter`` metric of the
        simulator), per candidate, with the Wilson score interval over the completed runs.

        Returns ``(p, low, high)`` arrays of shape (k,); needs a study with ``nonlinear=True``."""
        if "chatter" not in self.metrics:
            raise ReliefValveError("probability_chatter: the study has no simulated step responses "
                                   "(run uncertainty_study(..., nonlinear=True))")
        c = self.metrics["chatter"]
        n = np.maximum(np.isfinite(c).sum(axis=1), 1)            # the completed runs (failed: NaN)
        p = (c == 1.0).sum(axis=1) / n
        return (p,) + _wilson(p, n, z)

    def quantiles(self, metric: str, q=(0.05, 0.5, 0.95)) -> np.ndarray:
        """Quantiles of ``metric`` per candidate, shape (k, len(q)) (NaN where no sample has a value,
        e.g. ``dominant_frequency`` without ripple)."""
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)        # all-NaN candidates give NaN
            return np.nanquantile(self.metrics[metric], q, axis=1).T

    def sensitivity_d_r2(self) -> float:
        """The candidate used for the sensitivity ranking: nearest the base d_r2 [m]."""
        return float(self.d_r2[int(np.argmin(np.abs(self.d_r2 - self.params.d_r2)))])

    def sensitivity(self, metric: str = "min_damping", d_r2: float | None = None) -> list:
        """Spearman rank correlation of each factor with ``metric`` at one candidate,
        sorted by decreasing magnitude: ``[(name, rho), ...]``."""
        from scipy.stats import spearmanr
        d = self.sensitivity_d_r2() if d_r2 is None else d_r2
        k = int(np.argmin(np.abs(self.d_r2 - d)))
        y = self.metrics[metric][k]
        ok = np.isfinite(y)
        out = []
        for i, name in enumerate(self.names):
            if np.ptp(y[ok]) == 0:
                rho = 0.0
            else:
                rho = float(spearmanr(self.factors[ok, i], y[ok]).statistic)
            out.append((name, rho))
        return sorted(out, key=lambda t: -abs(t[1]))

    def plot(self, ax=None, **kw):
        """Draw the study (see :func:`reliefvalve_lti.plotting.design.plot_uncertainty`); ``ax`` is a
        sequence of axes or None.  Returns ``(axes, drawn)``."""
        from .plotting.design import plot_uncertainty
        return plot_uncertainty(self, ax=ax, **kw)

    def _chatter_dict(self) -> dict:
        if "chatter" not in self.metrics:
            return {}
        p, lo, hi = self.probability_chatter()
        return {"probability_chatter": p.tolist(), "probability_chatter_interval": [lo.tolist(), hi.tolist()]}

    @json_ready
    def to_dict(self) -> dict:
        p, lo, hi = self.probability_stable()
        out = {"d_r2": self.d_r2.tolist(), "names": list(self.names), "seed": self.seed,
               "n_samples": self.n_samples, "flows": self.flows.tolist(),
               "distributions": {k: d.describe() for k, d in self.distributions.items()},
               "probability_stable": p.tolist(), "probability_stable_interval": [lo.tolist(), hi.tolist()],
               **self._chatter_dict(),
               "quantiles": {m: {"q": [0.05, 0.5, 0.95], "values": self.quantiles(m).tolist()}
                             for m in self.metrics},
               "sensitivity": {"metric": "min_damping", "d_r2": self.sensitivity_d_r2(),
                               "ranking": self.sensitivity()},
               "factors": self.factors.tolist(),
               "metrics": {k: v.tolist() for k, v in self.metrics.items()},
               "units": {"d_r2": "m", "flows": "m^3/s", "min_damping": "1", "max_real_part": "rad/s",
                         "ripple": "Pa", "reach_time": "s", "settling_time": "s", "dominant_frequency": "rad/s",
                         "main_seat_impacts": "count", "pilot_seat_impacts": "count", "chatter": "1"}}
        if self.circuit is not None:
            out["circuit"] = self.circuit.to_dict()
        return out

    def to_csv(self, path=None) -> str:
        """One row per (candidate, sample): d_r2, factors, metrics (SI)."""
        k, n = self.metrics["min_damping"].shape
        cols = {"d_r2": np.repeat(self.d_r2, n), "sample": np.tile(np.arange(n), k)}
        for i, name in enumerate(self.names):
            cols[f"factor_{name}"] = np.tile(self.factors[:, i], k)
        for m, v in self.metrics.items():
            cols[m] = v.ravel()
        return write_csv(path, cols)


NONLINEAR_KEYS = ("ripple", "reach_time", "settling_time", "dominant_frequency", "main_seat_impacts",
                  "pilot_seat_impacts", "chatter")
"""Step-response metrics a study with ``nonlinear=True`` keeps per sample (see
:data:`reliefvalve_lti.batch.NONLINEAR_METRICS`)."""


def _wilson(p, n, z):
    p = np.asarray(p, dtype=float)
    den = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    # the interval holds p (at p = 0 or 1 the rounding of centre -+ half may miss it by an ulp)
    return np.minimum(np.clip(centre - half, 0, 1), p), np.maximum(np.clip(centre + half, 0, 1), p)


def uncertainty_study(params=None, *, d_r2=None, samples: int = 256, seed: int = 0,
                      distributions: Mapping | None = None, flows=None, nonlinear: bool = False,
                      sim_flow=None, sim_options: dict | None = None, circuit=None, executor=None, client=None,
                      results_file=None, progress: bool | None = None,
                      chunk_size: int | None = None) -> UncertaintyResult:
    """Latin-hypercube Monte Carlo of the valve's stability for candidate orifice diameters.

    Parameters
    ----------
    params : ValveParameters, optional
        Nominal parameter set, default Table 3.
    d_r2 : array_like, optional
        Candidate diameters [m] (or strings with units); default :data:`DEFAULT_CANDIDATES`.
    samples : int
        Number of samples (the same samples for every candidate).
    seed : int
        Seed of the Latin hypercube; the same seed gives the same result.
    distributions : mapping, optional
        ``{factor name: Uniform/LogUniform/Normal}``; default :data:`DEFAULT_DISTRIBUTIONS`.
    flows : array_like, optional
        Flows [m^3/s]; each sample's metrics are the worst case over them.  Default: the
        operating flow (90 L/min).
    nonlinear : bool
        Also simulate each sample's step response 0 -> ``sim_flow`` (ripple, reach and
        settling time).
    sim_flow : float, optional
        Final flow of the simulated step [m^3/s], default the operating flow (90 L/min).
    sim_options : dict, optional
        Passed to the simulator.
    circuit : Circuit, optional
        The valve in its circuit (:class:`reliefvalve_lti.circuit.Circuit`, scalar fields): each
        sample's metrics are then those of the coupled valve + line model (and, with
        ``nonlinear``, of the valve simulated behind its line); ``V_A`` is the valve's own inlet
        chamber.  ``distributions`` may then also hold factors on the line
        (:data:`~reliefvalve_lti.uncertainty.CIRCUIT_FACTORS`).  None: the isolated valve.
    executor, client, results_file, progress, chunk_size
        See :func:`reliefvalve_lti.study.run_points`.

    Returns
    -------
    UncertaintyResult
    """
    base = resolve_params(params)
    q_op = float(resolve_flow(base))
    sim_flow = resolve_flow(base, sim_flow)
    dists = _check_distributions(DEFAULT_DISTRIBUTIONS if distributions is None else distributions)
    cands = DEFAULT_CANDIDATES if d_r2 is None else d_r2
    _, cands = axis_values("d_r2", cands, "d_r2")
    flows = np.array([q_op]) if flows is None else axis_values(AXIS_FLOW, flows, "flows")[1]
    names = list(dists)
    on_line = [nm for nm in names if nm in CIRCUIT_FACTORS]
    if on_line and circuit is None:
        raise ParameterError(f"distributions: {on_line[0]} is a factor on the inlet line; it needs circuit=")
    if circuit is not None and circuit.shape != ():
        raise ParameterError("circuit: an uncertainty study takes one circuit (scalar fields); vary the line "
                             "through distributions (line_length, line_diameter)")
    factors = sample_factors(dists, samples, seed)
    n, k, m = factors.shape[0], cands.size, flows.size
    valve = [i for i, nm in enumerate(names) if nm not in CIRCUIT_FACTORS]
    batch = apply_factors(base, [names[i] for i in valve], np.tile(factors[:, valve], (k, 1)),
                          extra={"d_r2": np.repeat(cands, n)})
    # points ordered (candidate, sample, flow)
    varied = {nm: a for nm, a in batch.to_dict().items() if np.any(a != getattr(base, nm)) or nm == "d_r2"}
    for nm in on_line:                          # the line's factors: circuit axes of the points
        varied[nm] = np.tile(float(getattr(circuit, nm)) * factors[:, names.index(nm)], k)
    fields = {nm: np.repeat(a, m) for nm, a in varied.items()}
    fl = np.tile(flows, k * n)
    extra = {"seed": int(seed), "samples": int(n), "sim_flow": float(sim_flow),
             "distributions": {k_: d.describe() for k_, d in dists.items()}}
    line = {}
    if circuit is not None:
        line = {"circuit": circuit.to_dict()}
        extra.update(line)
    study = study_description("uncertainty", base, [["d_r2", cands], [AXIS_FLOW, flows]], flow=q_op,
                              model="original", extra=extra)
    res = run_points(base, fields=fields, flows=fl, task="linear", model="original", options=dict(line),
                     executor=executor, client=client, results_file=None if nonlinear else results_file,
                     study=study, progress=progress, desc="uncertainty (linear)",
                     chunk_size=chunk_size or LINEAR_CHUNK)
    metrics = {}
    with np.errstate(invalid="ignore"):
        z = res["min_damping"].reshape(k, n, m)
        r = res["max_real_part"].reshape(k, n, m)
        metrics["min_damping"] = np.where(np.isnan(z).any(axis=2), np.nan, np.nanmin(z, axis=2) if m else z)
        metrics["max_real_part"] = np.where(np.isnan(r).any(axis=2), np.nan, np.nanmax(r, axis=2) if m else r)
    if nonlinear:
        _, sf = axis_values(AXIS_FLOW, sim_flow, "sim_flow")
        nl = run_points(base, fields=varied, flows=np.full(k * n, sf[0]), task="nonlinear", model="original",
                        options={"sim_options": sim_options, **line}, executor=executor, client=client,
                        results_file=results_file, study=dict(study, part="nonlinear"), progress=progress,
                        desc="uncertainty (nonlinear)", chunk_size=chunk_size)
        for key in NONLINEAR_KEYS:
            metrics[key] = nl[key].reshape(k, n)
    return UncertaintyResult(d_r2=cands, names=names, factors=factors, metrics=metrics, flows=flows,
                             seed=int(seed), distributions=dists, params=base, circuit=circuit)
