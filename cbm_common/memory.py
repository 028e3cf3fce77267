"""Memory estimates checked before allocating: a declared size that would not fit is refused up front.

Every command that allocates from declared sizes (a ``.POMDP`` file's ``states:``, a grid's
resolution, a simulated duration) estimates the bytes first and compares them with a limit: by
default :data:`DEFAULT_MAX_MEMORY`, raised with ``--max-memory GiB`` where a command offers it, and
never more than the memory available (:func:`available_memory`).
"""

from __future__ import annotations

import os

from cbm_common.errors import InputError

__all__ = ["DEFAULT_MAX_MEMORY", "GIB", "available_memory", "require_memory"]

GIB = 2**30
#: Default limit on one computation's estimated memory (bytes).
DEFAULT_MAX_MEMORY = 4 * GIB


def available_memory() -> int:
    """Bytes of memory available to this process (``MemAvailable`` of /proc/meminfo, else physical)."""
    try:
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return 8 * GIB


def require_memory(needed: float, limit: float | None, field: str, value: object, what: str) -> None:
    """Raise :class:`InputError` naming ``field`` and ``value`` when ``needed`` bytes exceed the limit.

    ``limit=None`` is :data:`DEFAULT_MAX_MEMORY`; the effective limit is never above the available
    memory. ``what`` says what the bytes are for (``"dense T and Z of 100000000 states"``).
    """
    lim = min(DEFAULT_MAX_MEMORY if limit is None else float(limit), float(available_memory()))
    if needed > lim:
        raise InputError(field, value, f"{what} would need about {needed / GIB:.3g} GiB, more than the limit of "
                         f"{lim / GIB:.3g} GiB (raise it with --max-memory where the command has it)")
