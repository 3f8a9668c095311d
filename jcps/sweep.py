"""``python -m jcps.sweep``: the command of ``jcps.experiment.sweep`` (also ``jcps sweep``)."""

import sys

from jcps.experiment.sweep import *  # noqa: F403  (its public names, for scripts that import jcps.sweep)
from jcps.experiment.sweep import main

if __name__ == "__main__":
    sys.exit(main())
