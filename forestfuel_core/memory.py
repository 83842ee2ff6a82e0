"""Memory estimates: refuse a step that could not fit, with the figures, before it allocates.

A wrong CRS, a stray point kilometres away or a typo in a frame count turns into a request
for tens of GiB; numpy then dies with a bare MemoryError (or the kernel kills the process)
after minutes of work. Each step that allocates in proportion to its input asks
`require_memory` first, so the user reads what was asked for and what the machine has.
"""

from __future__ import annotations

import os
import resource
from pathlib import Path

from forestfuel_core.errors import InputError

GIB = 1024**3
MEMINFO = Path("/proc/meminfo")
SELF_STATUS = Path("/proc/self/status")


def available_bytes() -> int:
    """Memory this process may still take: MemAvailable from /proc/meminfo (else free
    physical pages), capped by what the address-space limit (RLIMIT_AS) leaves, if set."""
    available = _proc_kib(MEMINFO, "MemAvailable:")
    if available is None:
        available = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    soft, _ = resource.getrlimit(resource.RLIMIT_AS)
    if soft != resource.RLIM_INFINITY:
        available = min(available, max(soft - (_proc_kib(SELF_STATUS, "VmSize:") or 0), 0))
    return int(available)


def _proc_kib(path: Path, key: str) -> int | None:
    """Bytes of the "key: N kB" line of a /proc file, None where there is none."""
    try:
        for line in path.read_text(encoding="ascii").splitlines():
            if line.startswith(key):
                return int(line.split()[1]) * 1024
    except (OSError, ValueError):
        pass
    return None


def grid_bytes(shape: tuple[int, ...], bytes_per_cell: int, layers: int = 1) -> int:
    """Bytes of `layers` arrays of `shape` with `bytes_per_cell` bytes per cell each (sum the
    item sizes of the dtypes a step holds at once for `bytes_per_cell`)."""
    cells = 1
    for n in shape:
        cells *= int(n)
    return cells * int(bytes_per_cell) * int(layers)


def require_memory(
    needed_bytes: int,
    what: str,
    path: str | Path | None = None,
    field: str | None = None,
    hint: str = "",
) -> None:
    """Raise an InputError saying "needs X GiB for `what`; Y GiB available" when the step
    would need more memory than is available; `hint` says what to change."""
    available = available_bytes()
    if needed_bytes <= available:
        return
    message = (
        f"needs {needed_bytes / GIB:,.1f} GiB for {what}; {available / GIB:,.1f} GiB available"
    )
    raise InputError(f"{message}; {hint}" if hint else message, path, field)
