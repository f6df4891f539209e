"""pyfrc's built-in robot tests (what `python -m robotpy add-tests` writes)."""

from pyfrc.tests import *  # noqa: F403
