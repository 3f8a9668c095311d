"""``python -m jcps.core.pubsve``: build PUBSVE's native CPU kernel (unless the cache
holds a build whose SHA-256 digest a passed check recorded; a warning says why a cached
build is refused and built again), check it against the XLA loop and say whether it is
on; the exit status is 0 where it is, 1 where it is off (never a traceback for a
compiler that cannot be parsed, found or run)."""

from __future__ import annotations

import sys

from jcps.core.pubsve import sor_native


def main() -> int:
    why = sor_native._load()
    print("native SOR kernel:", "on" if why is None else f"off ({why})")
    return 0 if why is None else 1


if __name__ == "__main__":
    sys.exit(main())
