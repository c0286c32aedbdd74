"""Typed exceptions of reliefvalve_lti.

Every exception a user can provoke with bad input is a subclass of
:class:`ReliefValveError`, itself a :class:`ValueError`.  Its message is one line
that names the culprit (parameter, file or option), the value given and what is
expected; the CLI prints exactly that message and exits with status 2.
"""


class ReliefValveError(ValueError):
    """Base class of every user-facing error of the toolkit."""


class ParameterError(ReliefValveError):
    """A parameter value is missing, unknown, non-finite, out of range or implausible."""


class UnitError(ParameterError):
    """A value carries an unknown unit or a unit of the wrong dimension."""


class ParameterFileError(ReliefValveError):
    """A parameter file is missing, unreadable or malformed."""


class OperatingPointError(ReliefValveError):
    """No steady operating point exists for the requested flow (e.g. zero flow)."""


class MainStageClosedError(OperatingPointError):
    """The main poppet is seated at the requested flow, so an analysis that needs
    the main stage open (linear models, loops, margins) cannot be carried out."""


class SimulationError(ReliefValveError):
    """A nonlinear simulation could not be completed by the solver."""


class OutputError(ReliefValveError):
    """An output file or folder cannot be written."""
