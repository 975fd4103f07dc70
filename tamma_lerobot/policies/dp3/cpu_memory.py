"""Keep freed large blocks in glibc's heap so PyTorch CPU training stops page-faulting every step.

glibc serves allocations above its mmap threshold with fresh mmaps and returns them on free, so
each training step of DP3's point encoder (activations of ~130k points x 256 channels) touches
about 1 GB of brand-new pages. Measured on a 2-core CPU: a batch-128 Simple DP3 step drops
from 1.05-1.27 s to 0.64-0.78 s. The cost is that the process keeps its peak heap.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging
import sys

_M_TRIM_THRESHOLD = -1
_M_TOP_PAD = -2
_M_MMAP_MAX = -4
_done = False


def keep_freed_memory_for_reuse() -> bool:
    """Apply once per process; returns whether glibc accepted the settings."""
    global _done
    if _done or not sys.platform.startswith("linux"):
        return _done
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        ok = (
            libc.mallopt(_M_MMAP_MAX, 0) == 1
            and libc.mallopt(_M_TRIM_THRESHOLD, 1 << 30) == 1
            and libc.mallopt(_M_TOP_PAD, 256 << 20) == 1
        )
    except (OSError, AttributeError):  # not glibc (musl, macOS)
        ok = False
    if not ok:
        logging.getLogger(__name__).debug("mallopt unavailable; CPU training may page-fault more")
    _done = ok
    return ok
