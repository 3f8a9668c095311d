"""``python -m jcps.reproduce``: the command of ``jcps.paper.reproduce``."""

import sys

from jcps.paper.reproduce import *  # noqa: F403  (its public names, for scripts that import jcps.reproduce)
from jcps.paper.reproduce import main

if __name__ == "__main__":
    sys.exit(main())
