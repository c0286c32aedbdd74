"""Pump flow ripple and the pressure ripple it causes at the valve inlet.

Kinematic flow ripple of an axial piston pump
---------------------------------------------
A swash-plate pump with ``z`` pistons on a pitch radius turning at ``n`` rev/s delivers, from
each piston on its delivery half-stroke, the kinematic flow ``K sin(phi_i)`` (piston
velocity times piston area; ``phi_i = 2 pi n t + 2 pi i / z``).  The mean over a revolution is
``z K / pi``, so ``K = pi V_d n / z`` for the displacement ``V_d`` [m^3/rev]:

    q_p(t) = (pi V_d n / z) sum_i max(0, sin(phi_i))                 (kinematic, no compressibility)

(Ivantysyn & Ivantysynova, *Hydrostatic Pumps and Motors*, 2001, ch. 3).  The ripple is
periodic with period ``1/(z n)`` for an even ``z`` and ``1/(2 z n)`` for an odd ``z`` (the
delivery and suction dead centres interleave), so its harmonics lie at multiples of
``z n`` (even) or ``2 z n`` (odd) [Hz].  Its Fourier coefficients are computed from the
exact waveform by FFT over one period (:meth:`PumpRipple.harmonics`).  Pre-compression
and port-plate effects, which add to the kinematic ripple in real pumps, are left out.

Pressure ripple at the valve inlet
----------------------------------
Each harmonic ``Q_h`` of the pump flow gives the inlet pressure harmonic

    P_h = T(j omega_h) Q_h,   T = Z_v H_21 / (1 + Z_v Y_o)

with ``Z_v`` the valve's input impedance, ``Y_o`` the source admittance and ``H_21`` the
pump-to-port transmission of the line (:mod:`reliefvalve_lti.line`), all exact in the
frequency domain; without a circuit ``T = Z_v`` (isolated valve, lumped ``V_A``).  The
peak-to-peak pressure ripple is that of the periodic signal rebuilt from the harmonics
(magnitudes and phases) over one period.

The time-domain check (:func:`simulate_ripple`) drives the nonlinear simulator (the isolated
valve, or with ``circuit=`` the valve fed through the simulator's modal line) with the same
ripple flow (a :class:`~reliefvalve_lti.simulation.FlowProfile` sampled finely) and reads the
harmonics of the simulated ``p_s`` by FFT over whole ripple periods.  With a line, the lightly
damped line modes excited by the start need a longer ``settle`` (0.25 s for 7.5 m of 16 mm bore
at Table 3: the harmonics then agree with :func:`pressure_ripple` within about 1 %, tested).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .errors import ParameterError
from .parameters import resolve_params
from .steady_state import resolve_flow

__all__ = ["PumpRipple", "RippleSpectrum", "pressure_ripple", "simulate_ripple", "SimulatedRipple"]


@dataclass(frozen=True)
class PumpRipple:
    """Axial piston pump, kinematic flow ripple (module docstring).

    Parameters
    ----------
    pistons : int
        Number of pistons ``z`` [-]. Default 9.
    speed : float
        Shaft speed ``n`` [rev/s]. Default 25 rev/s (1500 rpm).
    displacement : float, optional
        Displacement ``V_d`` [m^3/rev]; default the one giving ``mean_flow``.
    mean_flow : float, optional
        Mean delivery [m^3/s], used when ``displacement`` is None; default the valve's operating flow.

    Examples
    --------
    >>> pump = PumpRipple(pistons=9, speed=25.0, mean_flow=1.5e-3)
    >>> round(pump.fundamental_hz)                 # 2 z n for an odd z [Hz]
    450
    >>> round(pump.displacement * 1e6, 1)          # [cm^3/rev]
    60.0
    """

    pistons: int = 9
    speed: float = 25.0
    displacement: Any = None
    mean_flow: Any = None

    def __post_init__(self):
        if not (isinstance(self.pistons, (int, np.integer)) and self.pistons >= 1):
            raise ParameterError(f"pistons: {self.pistons!r} must be a positive whole number")
        if not (math.isfinite(self.speed) and self.speed > 0):
            raise ParameterError(f"speed: {self.speed!r} rev/s must be positive")
        if self.displacement is None:
            q = resolve_flow(None, self.mean_flow)
            if not (math.isfinite(q) and q > 0):
                raise ParameterError(f"mean_flow: {self.mean_flow!r} m^3/s must be positive")
            object.__setattr__(self, "displacement", float(q) / self.speed)
        elif not (math.isfinite(self.displacement) and self.displacement > 0):
            raise ParameterError(f"displacement: {self.displacement!r} m^3/rev must be positive")
        object.__setattr__(self, "mean_flow", float(self.displacement) * self.speed)

    @property
    def period(self) -> float:
        """Period of the ripple [s]: ``1/(z n)`` (even z) or ``1/(2 z n)`` (odd z)."""
        return 1.0 / (self.pistons * self.speed * (1 if self.pistons % 2 == 0 else 2))

    @property
    def fundamental_hz(self) -> float:
        """Ripple fundamental [Hz]."""
        return 1.0 / self.period

    def flow(self, t):
        """Kinematic delivery ``q_p(t)`` [m^3/s] at times ``t`` [s]."""
        t = np.asarray(t, dtype=float)
        K = math.pi * self.displacement * self.speed / self.pistons
        phi = 2 * math.pi * self.speed * t[..., None] + 2 * math.pi * np.arange(self.pistons) / self.pistons
        return K * np.sum(np.maximum(np.sin(phi), 0.0), axis=-1)

    def harmonics(self, n: int = 5, samples: int = 4096):
        """The first ``n`` harmonics of the flow ripple.

        Returns
        -------
        omega : ndarray
            Angular frequencies ``2 pi k / period`` [rad/s], k = 1..n.
        Q : ndarray of complex
            Complex amplitudes [m^3/s]: ``q_p(t) = mean + sum Re(Q_k exp(j omega_k t))``.
        """
        t = np.arange(samples) * self.period / samples
        c = np.fft.rfft(self.flow(t)) / samples
        k = np.arange(1, n + 1)
        return 2 * math.pi * k / self.period, 2.0 * c[1:n + 1]

    def peak_to_peak(self) -> float:
        """Peak-to-peak flow ripple [m^3/s] (sampled over one period)."""
        q = self.flow(np.linspace(0.0, self.period, 4001))
        return float(q.max() - q.min())


@dataclass(frozen=True)
class RippleSpectrum:
    """Pressure ripple at the valve inlet for one valve model.

    Attributes
    ----------
    omega : ndarray
        Harmonic frequencies [rad/s].
    flow : ndarray of complex
        Pump flow harmonics [m^3/s].
    pressure : ndarray of complex
        Inlet pressure harmonics [Pa] (``p_s = mean + sum Re(P_k exp(j omega_k t))``).
    transfer : ndarray of complex
        ``T(j omega_k)`` [Pa s/m^3].
    peak_to_peak : float
        Peak-to-peak inlet pressure ripple rebuilt from the harmonics [Pa].
    model : str
    pump : PumpRipple
    circuit : Circuit or None
    """

    omega: np.ndarray
    flow: np.ndarray
    pressure: np.ndarray
    transfer: np.ndarray
    peak_to_peak: float
    model: str
    pump: PumpRipple = field(repr=False)
    circuit: Any = field(default=None, repr=False)

    @property
    def amplitudes(self) -> np.ndarray:
        """``|P_k|`` [Pa]."""
        return np.abs(self.pressure)

    def to_csv(self, path=None) -> str:
        """Harmonics as CSV (SI); written atomically to ``path`` if given. Returns the text."""
        from .export import write_csv
        return write_csv(path, {"omega [rad/s]": self.omega, "|Q| [m^3/s]": np.abs(self.flow),
                                "|P| [Pa]": np.abs(self.pressure),
                                "phase P [rad]": np.angle(self.pressure)})

    def plot(self, ax=None, **kwargs):
        """Bar chart of the pressure harmonics (:func:`reliefvalve_lti.plotting.circuit.plot_ripple`)."""
        from .plotting.circuit import plot_ripple
        return plot_ripple([self], ax=ax, **kwargs)


def _periodic_peak_to_peak(omega, P, samples=2048):
    w0 = omega[0]
    t = np.linspace(0.0, 2 * np.pi / w0, samples, endpoint=False)
    x = np.real(np.sum(P[:, None] * np.exp(1j * omega[:, None] * t), axis=0))
    return float(x.max() - x.min())


def pressure_ripple(params=None, *, pump: PumpRipple | None = None, circuit=None, flow=None,
                    model: str = "original", n_harmonics: int = 5) -> RippleSpectrum:
    """Inlet pressure ripple caused by the pump's kinematic flow ripple (module docstring).

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    pump : PumpRipple, optional
        Default ``PumpRipple(mean_flow=flow)`` (9 pistons, 1500 rpm).
    circuit : Circuit, optional
        The line between pump and valve; None for the isolated valve with lumped ``V_A``.
    flow : float, optional
        Operating flow [m^3/s]; default the pump's mean flow.
    model : {"original", "contrast"}
    n_harmonics : int
        Number of harmonics.

    Returns
    -------
    RippleSpectrum
    """
    from .circuit_stability import valve_input_impedance
    if not (isinstance(n_harmonics, (int, np.integer)) and n_harmonics >= 1):
        raise ParameterError(f"n_harmonics: {n_harmonics!r} must be a whole number of harmonics, at least 1")
    p = resolve_params(params)
    pump = PumpRipple(mean_flow=resolve_flow(p, flow)) if pump is None else pump
    q = pump.mean_flow if flow is None else flow
    omega, Q = pump.harmonics(n_harmonics)
    s = 1j * omega
    Zv = valve_input_impedance(s, p, flow=q, model=model)
    if circuit is None:
        T = Zv
    else:
        from .line import hybrid_matrix
        H = hybrid_matrix(s, p, circuit=circuit, flow=q)
        T = Zv * H[..., 1, 0] / (1.0 + Zv * (-H[..., 1, 1]))
    P = T * Q
    return RippleSpectrum(omega=omega, flow=Q, pressure=P, transfer=T, peak_to_peak=_periodic_peak_to_peak(omega, P),
                          model=model, pump=pump, circuit=circuit)


@dataclass(frozen=True)
class SimulatedRipple:
    """Harmonics of the simulated inlet pressure under the ripple flow.

    ``omega`` [rad/s], ``pressure`` complex amplitudes [Pa] (same convention as
    :class:`RippleSpectrum`), ``peak_to_peak`` [Pa] over the analysed periods, ``result``
    the :class:`~reliefvalve_lti.simulation.SimulationResult`.
    """

    omega: np.ndarray
    pressure: np.ndarray
    peak_to_peak: float
    result: Any = field(repr=False)


def simulate_ripple(params=None, *, pump: PumpRipple | None = None, model: str = "original", flow=None,
                    circuit=None, n_harmonics: int = 5, settle: float = 0.04, periods: int = 20,
                    knots_per_period: int = 96, rtol: float = 1e-8) -> SimulatedRipple:
    """Drive the nonlinear simulator with the pump's ripple flow.

    The flow is the kinematic ripple sampled at ``knots_per_period`` points per ripple period
    (piecewise linear, :class:`~reliefvalve_lti.simulation.FlowProfile`); the valve starts at
    its equilibrium at the mean flow, runs ``settle`` [s] and then ``periods`` ripple periods,
    whose ``p_s`` is analysed by FFT.

    Parameters
    ----------
    params : ValveParameters, optional
        Default Table 3.
    pump : PumpRipple, optional
        Default ``PumpRipple(mean_flow=flow)``.
    model : {"original", "contrast"}
    flow : float, optional
        Mean flow [m^3/s] of the default pump; default the valve's rated flow.
    circuit : Circuit, optional
        The line between pump and valve (the simulator's modal line, the ripple flow entering
        at the pump end); None (default) for the isolated valve with lumped ``V_A``.
    n_harmonics : int
        Number of harmonics analysed [-].
    settle : float
        Time simulated before the analysed periods [s].
    periods : int
        Number of analysed ripple periods [-].
    knots_per_period : int
        Knots of the piecewise-linear flow per ripple period [-].
    rtol : float
        Relative tolerance of the simulator [-].
    """
    from .simulation import FlowProfile, simulate
    p = resolve_params(params)
    pump = PumpRipple(mean_flow=resolve_flow(p, flow)) if pump is None else pump
    T = pump.period
    n_settle = int(math.ceil(settle / T))
    n_total = n_settle + periods
    t_end = n_total * T
    tk = np.linspace(0.0, t_end, n_total * knots_per_period + 1)
    qk = pump.flow(tk)
    qk[0] = pump.mean_flow                          # start from the equilibrium at the mean flow
    profile = FlowProfile(tuple(tk), tuple(qk))
    samples_per_period = 4 * knots_per_period
    line = {} if circuit is None else {"circuit": circuit}
    res = simulate(p, model=model, profile=profile, rtol=rtol, dt_out=T / samples_per_period,
                   z0=None, scenario="pump ripple", **line)
    t = res.t
    sel = t >= n_settle * T - 1e-12
    x = res.p_s[sel][: periods * samples_per_period]
    c = np.fft.rfft(x) / len(x)
    k = np.arange(1, n_harmonics + 1) * periods
    omega = 2 * math.pi * np.arange(1, n_harmonics + 1) / T
    return SimulatedRipple(omega=omega, pressure=2.0 * c[k], peak_to_peak=float(x.max() - x.min()), result=res)
