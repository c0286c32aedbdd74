"""``python -m reliefvalve_lti`` runs the CLI."""
import sys

from .cli import main

sys.exit(main())
