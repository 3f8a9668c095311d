"""``python -m jcps.figures``: the command of ``jcps.paper.figures`` (also ``jcps figures``)."""

import sys

from jcps.paper.figures import *  # noqa: F403  (its public names, for scripts that import jcps.figures)
from jcps.paper.figures import main

if __name__ == "__main__":
    sys.exit(main())
