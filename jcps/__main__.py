"""``python -m jcps``: the ``jcps`` command (``jcps.cli``)."""

import sys

from jcps.cli import main

if __name__ == "__main__":
    sys.exit(main())
