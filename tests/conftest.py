import os

os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

from reliefvalve_lti import ValveParameters


@pytest.fixture(scope="session")
def table3():
    """The paper's Table 3 parameter set."""
    return ValveParameters()
