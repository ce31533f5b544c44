"""Freed message buffers stay in the process for the next message instead of going back to the kernel.

A hop of an image allocates buffers of its size on each side (Fast DDS's sample, the serialized message
rcl takes into, the Python bytes), and frees them. By default glibc hands a freed block of a few MB back
to the kernel (its dynamic mmap threshold, then the trim of the heap's top), so the next frame's buffer
is faulted in and zeroed again page by page: that, not the copies, is most of a hop's CPU. With both
thresholds fixed above an image's size the blocks stay in the heap and are reused.
"""
from __future__ import annotations

import ctypes

# mallopt parameters (malloc.h)
M_TRIM_THRESHOLD = -1
M_MMAP_THRESHOLD = -3
# Blocks up to this size come from the heap (glibc's largest allowed value on 64-bit: HEAP_MAX_SIZE / 2).
MMAP_THRESHOLD_BYTES = 32 * 1024 * 1024
# Free memory at the heap's top is returned to the kernel only beyond this: room for a few frames' buffers.
TRIM_THRESHOLD_BYTES = 128 * 1024 * 1024


def keep_freed_memory() -> bool:
    """Set glibc's thresholds for this process; False where the C library has no mallopt (nothing changed)."""
    mallopt = getattr(ctypes.CDLL(None), 'mallopt', None)
    if mallopt is None:
        return False
    return bool(mallopt(M_MMAP_THRESHOLD, MMAP_THRESHOLD_BYTES)) and bool(
        mallopt(M_TRIM_THRESHOLD, TRIM_THRESHOLD_BYTES))
