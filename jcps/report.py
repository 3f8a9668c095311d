"""``python -m jcps.report``: the command of ``jcps.paper.report`` (also ``jcps report``)."""

import sys

from jcps.paper.report import *  # noqa: F403  (its public names, for scripts that import jcps.report)
from jcps.paper.report import main

if __name__ == "__main__":
    sys.exit(main())
