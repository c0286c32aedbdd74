"""reliefvalve_lti: classical control-theory analysis of a pilot-operated relief valve.

Reproduces and extends Yin, Wang, Fu, Jian, "Effect of Dynamic Pressure Feedback
Orifice on Stability of Cartridge-Type Hydraulic Pilot-Operated Relief Valve":
steady state (Eqs. 1-7), symbolic linearisation (Tables 1-2), linear models
(Eqs. 19-27), frequency-domain analysis (Eqs. 28-49), nonlinear simulation
(Eqs. 8-18) and design exploration.  SI units throughout.

The public names below are loaded on first access (PEP 562, as scipy does), so
``import reliefvalve_lti`` is cheap and a command pays only for the modules it uses.
"""
import importlib
import importlib.util
import sys
import types

__version__ = "0.1.0"

# -- public names, by the submodule that defines them (each part adds its own lines) --
_SUBMODULE_NAMES = {
    "errors": ["ReliefValveError", "ParameterError", "UnitError", "ParameterFileError",
               "OperatingPointError", "MainStageClosedError", "SimulationError", "OutputError"],
    "parameters": ["ValveParameters", "ParameterBatch", "PARAMETER_NAMES"],
    "steady_state": ["operating_point", "OperatingPoint", "static_characteristic", "StaticCharacteristic",
                     "cracking_pressures", "CrackingPressures", "SmallOpeningWarning", "RATED_FLOW"],
    "coefficients": ["coefficients", "Coefficients"],
    "linear_model": ["state_space", "state_matrices", "poles", "MODELS"],
    "nonlinear_model": ["rhs", "jacobian", "equilibrium_state"],
    "simulation": ["simulate", "simulate_step", "simulate_ramp", "simulate_batch", "simulate_line",
                   "SimulationResult", "BatchResult", "FlowProfile", "step_metrics"],
    "block_diagram": ["block_diagram", "BlockDiagram"],
    "loops": ["loop_transfer_functions", "loop_coefficients", "approximate_loops", "approximation_errors",
              "assumption_checks", "bode_data", "LOOP_NAMES"],
    "margins": ["all_margins", "stability_analysis", "loop_analysis", "coupled_analysis", "StabilityAnalysis",
                "transmission_zeros", "pole_modes", "bandwidth", "immunity", "min_damping", "qualities",
                "NOISE_BAND", "closed_loop_metrics", "ClosedLoopMetrics"],
    "locus": ["parameter_locus", "ParameterLocus"],
    "normalisation": ["normalisation_roots", "classify", "condition_thresholds", "dr2_ranges",
                      "dr2_for_ratio", "normalisation_curves"],
    "stability_map": ["linear_stability_map", "LinearStabilityMap", "nonlinear_stability_map",
                      "NonlinearStabilityMap"],
    "sweep": ["parameter_sweep", "orifice_tradeoff", "SweepResult"],
    "hysteresis": ["hysteresis_sweep", "hysteresis_sweeps", "HysteresisResult"],
    "recommend": ["recommend", "Recommendation", "OrificeChoice"],
    "uncertainty": ["uncertainty_study", "UncertaintyResult"],
    "modes": ["modes", "Modes", "participation_factors"],
    "circuit": ["Circuit"],
    "circuit_stability": ["circuit_stability", "CircuitStability"],
    "ripple": ["PumpRipple", "pressure_ripple", "RippleSpectrum"],
    "traces": ["read_trace", "Trace", "TraceError"],
    "valve_report": ["valve_report", "ValveReport"],
    "explorer": ["explorer_app", "Explorer"],
    "calibration": ["calibrate", "CalibrationResult", "fit_metrics", "MetricTarget", "MetricFitResult",
                    "CalibrationWarning"],
}

_WHERE = {name: module for module, names in _SUBMODULE_NAMES.items() for name in names}

__all__ = list(_WHERE)

# Public functions that bear the name of their own module (``coefficients.coefficients``,
# ``block_diagram.block_diagram``): the package attribute is the function, as it was when
# the package imported everything eagerly.
_SAME_NAME = frozenset(n for n, m in _WHERE.items() if n == m)


class _Package(types.ModuleType):
    """The package module.  After loading a submodule, the import system binds it to its name
    in the package; for the names of :data:`_SAME_NAME` the function is bound instead."""

    def __setattr__(self, name, value):
        if name in _SAME_NAME and isinstance(value, types.ModuleType):
            value = getattr(value, name)
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package


def __getattr__(name):
    """Load a public name, or a submodule, on first access (PEP 562)."""
    if name in _WHERE:
        value = getattr(importlib.import_module(f"{__name__}.{_WHERE[name]}"), name)
    elif not name.startswith("__") and importlib.util.find_spec(f"{__name__}.{name}") is not None:
        value = importlib.import_module(f"{__name__}.{name}")
    else:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    globals()[name] = value
    return value


def __dir__():
    import pkgutil
    submodules = [m.name for m in pkgutil.iter_modules(__path__)]
    return sorted(set(globals()) | set(__all__) | set(submodules))
