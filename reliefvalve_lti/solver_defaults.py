"""Default settings of the nonlinear solvers, in a module that imports nothing.

:mod:`reliefvalve_lti.simulation` (through its ``solvers`` module) is the home of these
names for users (``reliefvalve_lti.simulation.DEFAULT_RTOL`` is this module's value);
they live here so that the command line can show them in its help without loading the
simulator and numpy.
"""

__all__ = ["METHODS", "DEFAULT_RTOL", "DEFAULT_ATOL", "DEFAULT_DT_FIXED"]

METHODS = ("rodas4", "LSODA", "Radau", "BDF", "fixed-rk")
"""Integration methods (see :mod:`reliefvalve_lti.simulation.solvers`)."""

DEFAULT_RTOL = 1e-6
"""Default relative tolerance of the adaptive methods."""

DEFAULT_ATOL = 1e-6
"""Default absolute tolerance, relative to ``reliefvalve_lti.simulation.STATE_SCALE``."""

DEFAULT_DT_FIXED = 1e-6
"""Step of ``method="fixed-rk"``, the paper's 1e-6 s (Sec. 5.1) [s]."""
