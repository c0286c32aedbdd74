"""reliefvalve_lti: classical control-theory analysis of a pilot-operated relief valve.

Reproduces and extends Yin, Wang, Fu, Jian, "Effect of Dynamic Pressure Feedback
Orifice on Stability of Cartridge-Type Hydraulic Pilot-Operated Relief Valve":
steady state (Eqs. 1-7), symbolic linearisation (Tables 1-2), linear models
(Eqs. 19-27), frequency-domain analysis (Eqs. 28-49), nonlinear simulation
(Eqs. 8-18) and design exploration.  SI units throughout.
"""
__version__ = "0.1.0"

from .errors import (ReliefValveError, ParameterError, UnitError, ParameterFileError,
                     OperatingPointError, MainStageClosedError, SimulationError, OutputError)
from .parameters import ValveParameters, ParameterBatch, PARAMETER_NAMES
from .steady_state import (operating_point, OperatingPoint, static_characteristic, StaticCharacteristic,
                           cracking_pressures, CrackingPressures, SmallOpeningWarning, RATED_FLOW)
from .coefficients import coefficients, Coefficients
from .linear_model import state_space, state_matrices, poles, MODELS
from .nonlinear_model import rhs, jacobian, equilibrium_state

# -- public names of the other parts (each part appends its own import lines below) --
from .simulation import (simulate, simulate_step, simulate_ramp, simulate_batch, SimulationResult,
                         BatchResult, FlowProfile, response_metrics)
from .block_diagram import block_diagram, BlockDiagram
from .loops import (loop_transfer_functions, loop_coefficients, approximate_loops, approximation_errors,
                    assumption_checks, bode_data, LOOP_NAMES)
from .margins import (all_margins, stability_analysis, loop_analysis, coupled_analysis, StabilityAnalysis,
                      transmission_zeros, pole_modes, bandwidth, immunity, min_damping, qualities, IMMUNITY_BAND)
from .locus import parameter_locus, ParameterLocus
from .normalisation import normalisation_roots, classify, condition_thresholds, dr2_ranges, normalisation_curves
from .stability_map import linear_stability_map, LinearStabilityMap, nonlinear_stability_map, NonlinearStabilityMap
from .design import parameter_sweep, orifice_tradeoff, SweepResult, recommend, Recommendation
from .uncertainty import uncertainty_study, UncertaintyResult
from .traces import read_trace, Trace, TraceError
from .calibration import calibrate, CalibrationResult, fit_metrics, MetricTarget, MetricFitResult, CalibrationWarning
