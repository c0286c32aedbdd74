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
