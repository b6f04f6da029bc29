"""Keep freed frame-sized buffers in the process heap instead of handing them back to the system.

Every frame makes a few dozen temporaries of 0.3-2.4 MB (float32 and float64 copies of a 640x480
frame, filter outputs, masks).  glibc's ``malloc`` serves blocks above its mmap threshold by
``mmap`` and returns them by ``munmap`` (or trims the top of the heap once 2x that threshold
is free), so the next frame's temporaries fault their pages in again: on the real-video
benchmark ``monoobs predict`` took about 680 minor page faults a frame, 1.8 ms of system time
(`bench/cli.py`).  :func:`keep_freed_memory` raises both thresholds (``mallopt``), so the
buffers are reused from the heap: the same command then takes about 20 faults a frame.

The heap keeps up to :data:`TRIM_THRESHOLD` of freed memory, which the next frame reuses; peak
memory stays flat in the video's length.  Only glibc has ``mallopt``; elsewhere (musl, macOS,
Windows) this does nothing.  The command line calls it once at start-up, and the workers of
:func:`monoobs.predict.process_pool` in their set-up.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import sys

__all__ = ["MMAP_THRESHOLD", "TRIM_THRESHOLD", "keep_freed_memory"]

#: blocks up to this size come from the heap (glibc's largest allowed value on 64-bit systems)
MMAP_THRESHOLD = 32 * 1024 * 1024
#: free memory at the top of the heap kept before it is trimmed
TRIM_THRESHOLD = 256 * 1024 * 1024

_M_TRIM_THRESHOLD = -1  # glibc's malloc.h
_M_MMAP_THRESHOLD = -3


def keep_freed_memory() -> bool:
    """Set glibc's mmap and trim thresholds for frame-sized temporaries (module docstring).

    Returns
    -------
    bool
        Whether both were set (``False`` off glibc, or if glibc refused a value).
    """
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):  # not glibc (musl has no mallopt)
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    return bool(mallopt(_M_MMAP_THRESHOLD, MMAP_THRESHOLD)) and bool(
        mallopt(_M_TRIM_THRESHOLD, TRIM_THRESHOLD))
