"""glibc's heap for the commands: one arena that keeps the memory it frees.

XLA's CPU runtime allocates the temporaries of every jitted call afresh; the quick scorer's
training step takes two of 58 and 64 MB. That is above glibc's largest mmap threshold
(32 MB), so by default each step maps new pages, faults them in (about 16,000 page faults a
step) and unmaps them again; the threads' own arenas could not hold them either (their heaps
stop at 64 MB). ``retain`` makes every thread allocate from the main heap, never from mmap,
and never trim it: once the heap holds the freed buffers, the calls reuse pages that are
already mapped. ``experiments.bench`` reports the speed-up (``nn.heap_retain_speedup``) and
both heaps' page faults a step.

The cost is memory: the process keeps its largest heap until it exits, and until freed
buffers next to each other merge, an aligned request can find none that fits (a 64 MB
output called again and again: the heap held about a dozen before they were reused).
"""

from __future__ import annotations

import ctypes
import os
import sys

ENV = "TSJAX_MALLOC"  # "glibc": leave glibc's own settings
# glibc's own variables: a user who sets any of them has chosen the heap, and keeps it.
GLIBC_ENV = ("MALLOC_ARENA_MAX", "MALLOC_MMAP_MAX_", "MALLOC_MMAP_THRESHOLD_",
             "MALLOC_TRIM_THRESHOLD_", "MALLOC_TOP_PAD_", "GLIBC_TUNABLES")
# mallopt's parameters (malloc.h)
M_TRIM_THRESHOLD, M_MMAP_MAX, M_ARENA_MAX = -1, -4, -8
SETTINGS = ((M_ARENA_MAX, 1), (M_MMAP_MAX, 0), (M_TRIM_THRESHOLD, 2**31 - 1))


def chosen_elsewhere(environ=None) -> bool:
  """Whether the heap is left as it is: ``$TSJAX_MALLOC`` is ``glibc`` or one of glibc's own
  heap variables (``GLIBC_ENV``) is set."""
  environ = os.environ if environ is None else environ
  return environ.get(ENV) == "glibc" or any(k in environ for k in GLIBC_ENV)


def retain() -> bool:
  """Set glibc's heap to one arena that keeps what it frees: ``mallopt`` of
  ``SETTINGS``: one arena, no mmap, no trimming below 2 GB. Threads that have not
  allocated yet use it. Call it first thing in a process, before JAX starts its threads.

  Returns:
    Whether the settings were made. They are not made where ``chosen_elsewhere`` says so,
    or where the C library is not glibc.
  """
  if chosen_elsewhere() or not sys.platform.startswith("linux"):
    return False
  try:
    libc = ctypes.CDLL("libc.so.6")
  except OSError:
    return False
  mallopt = getattr(libc, "mallopt", None)
  if mallopt is None or not hasattr(libc, "gnu_get_libc_version"):
    return False
  mallopt.argtypes, mallopt.restype = (ctypes.c_int, ctypes.c_int), ctypes.c_int
  return all(mallopt(param, value) == 1 for param, value in SETTINGS)
