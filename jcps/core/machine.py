"""What this machine offers: the host memory a run may take (shared by the sweep's and
the Learner's size checks). Plain standard library."""

from __future__ import annotations

import os


def host_memory() -> tuple[int | None, str]:
    """(bytes free for a run on this host, where the figure comes from): the
    environment variable ``JCPS_MEMORY_BYTES`` where set (a budget of your own), else
    Linux's MemAvailable (free memory and the page cache the kernel can drop), else
    ``SC_PAGE_SIZE * SC_AVPHYS_PAGES`` (free pages only); (None, why) where unknown.
    Raises ValueError for a ``JCPS_MEMORY_BYTES`` that is not a number."""
    given = os.environ.get("JCPS_MEMORY_BYTES")
    if given:
        try:
            return int(float(given)), "JCPS_MEMORY_BYTES"
        except ValueError:
            raise ValueError(
                f"JCPS_MEMORY_BYTES must be a number of bytes, got {given!r}"
            ) from None
    try:
        with open("/proc/meminfo") as lines:
            for line in lines:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024, "MemAvailable in /proc/meminfo"
    except (OSError, ValueError, IndexError):
        pass
    try:
        free = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
        return int(free), "free pages (SC_AVPHYS_PAGES)"
    except (ValueError, OSError, AttributeError):
        return None, "unknown on this platform"
