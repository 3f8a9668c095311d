"""``python -m jcps.core.pubsve``: build PUBSVE's native CPU kernel (unless a build of
it is cached), check it against the XLA loop and say whether it is on; the exit
status is 0 where it is."""

from __future__ import annotations

import sys

from jcps.core.pubsve import sor_native


def main() -> int:
    why = sor_native._load()
    print("native SOR kernel:", "on" if why is None else f"off ({why})")
    return 0 if why is None else 1


if __name__ == "__main__":
    sys.exit(main())
