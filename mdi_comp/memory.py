"""How much memory a run may still take, and the check that refuses a buffer before it is made.

A resolution or a depth count that would not fit gets one error line naming the flag, before any
large allocation (the ``Bad input`` rule: no partial output)."""

from __future__ import annotations

import os

from .errors import MdiCompError


def available_memory() -> int:
    """Bytes this process may still allocate (MemAvailable, else physical memory)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):  # pragma: no cover
        return 1 << 62


def check_memory(flag: str, value: str, nbytes: int) -> None:
    """Refuse, before allocating, a buffer that would not fit in memory."""
    avail = available_memory()
    if nbytes > avail:
        raise MdiCompError(f"{flag} {value}: needs about {nbytes / 2**30:.1f} GiB, "
                           f"{avail / 2**30:.1f} GiB available")
