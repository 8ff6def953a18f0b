"""glibc's heap for the commands: transparent huge pages under the memory it maps.

XLA's CPU runtime allocates the temporaries of every jitted call afresh; the quick scorer's
training step takes two, of 58 and 64 MB. That is above glibc's largest mmap threshold
(32 MB), so each step maps new memory, faults it in 4 KB at a time (about 16,000 page faults
a step) and unmaps it again. glibc 2.35 and later can ask the kernel for transparent huge
pages on the memory it maps (its tunable ``glibc.malloc.hugetlb=1``), which faults the same
memory in 2 MB at a time. glibc reads its tunables when a process starts, so a command sets
the tunable by executing itself again once, before anything else has run (``reexec``, which
importing ``experiments`` calls under ``python -m experiments.<name>``). Child processes
inherit it.

``TSJAX_HUGE_PAGES=0`` leaves the heap as it is, as does a ``GLIBC_TUNABLES`` that already
sets the tunable, a C library other than glibc 2.35+, or a kernel whose transparent huge
pages are off. ``experiments.bench`` reports the speed-up (``nn.huge_pages_speedup``) and
the page faults a step with and without.
"""

from __future__ import annotations

import os
import sys
from typing import Mapping

ENV = "TSJAX_HUGE_PAGES"  # "0": leave glibc's heap as it is
TUNABLES = "GLIBC_TUNABLES"
TUNABLE = "glibc.malloc.hugetlb"
THP_ENABLED = "/sys/kernel/mm/transparent_hugepage/enabled"
MIN_GLIBC = (2, 35)  # the first glibc with glibc.malloc.hugetlb


def glibc_version() -> tuple[int, int] | None:
  """(major, minor) of the running glibc, or None where the C library is another."""
  try:
    name, version = os.confstr("CS_GNU_LIBC_VERSION").split()
    major, minor = version.split(".")[:2]
    return (int(major), int(minor)) if name == "glibc" else None
  except (AttributeError, ValueError, OSError):
    return None


def thp_mode(path: str = THP_ENABLED) -> str | None:
  """The kernel's transparent-huge-page mode (``always``, ``madvise``, ``never``), the word
  in brackets of ``path``; None where it cannot be read."""
  try:
    with open(path, encoding="ascii") as f:
      words = f.read().split()
  except OSError:
    return None
  chosen = [w[1:-1] for w in words if w.startswith("[") and w.endswith("]")]
  return chosen[0] if chosen else None


def set_by_environment(environ: Mapping[str, str]) -> bool:
  """Whether ``environ`` has already chosen: the tunable is in ``GLIBC_TUNABLES``, or
  ``TSJAX_HUGE_PAGES`` is ``0``."""
  return environ.get(ENV) == "0" or TUNABLE in environ.get(TUNABLES, "")


def wanted(environ: Mapping[str, str], glibc: tuple[int, int] | None,
           thp: str | None) -> bool:
  """Whether a command started with ``environ`` should execute itself again with huge pages:
  the environment has not chosen, glibc knows the tunable and the kernel lends the pages."""
  return (not set_by_environment(environ) and glibc is not None and glibc >= MIN_GLIBC
          and thp in ("always", "madvise"))


def available() -> bool:
  """Whether this machine can lend huge pages to a process started now: glibc knows the
  tunable and the kernel's transparent huge pages are on (``wanted`` of an empty
  environment)."""
  return wanted({}, glibc_version(), thp_mode())


def _other_tunables(environ: Mapping[str, str]) -> list[str]:
  """The colon-separated entries of ``GLIBC_TUNABLES`` other than the hugetlb one."""
  return [t for t in environ.get(TUNABLES, "").split(":") if t and not t.startswith(TUNABLE)]


def with_huge_pages(environ: Mapping[str, str]) -> dict[str, str]:
  """A copy of ``environ`` whose ``GLIBC_TUNABLES`` sets ``glibc.malloc.hugetlb=1`` beside
  its other tunables (an opt-out ``TSJAX_HUGE_PAGES`` dropped)."""
  env = {k: v for k, v in environ.items() if k != ENV}
  return {**env, TUNABLES: ":".join(_other_tunables(environ) + [f"{TUNABLE}=1"])}


def without_huge_pages(environ: Mapping[str, str]) -> dict[str, str]:
  """A copy of ``environ`` in which a process keeps glibc's own heap: no hugetlb tunable
  and ``TSJAX_HUGE_PAGES=0``."""
  env = {k: v for k, v in environ.items() if k != TUNABLES}
  tunables = _other_tunables(environ)
  if tunables:
    env[TUNABLES] = ":".join(tunables)
  return {**env, ENV: "0"}


def reexec() -> None:
  """Execute this ``python -m`` command again with huge pages where ``wanted``; otherwise
  return. Call it first thing, before any thread starts or anything is printed: the process
  is replaced, with the same interpreter, flags and arguments."""
  if sys.argv[:1] != ["-m"] or not hasattr(sys, "orig_argv"):
    return  # not a module being started with -m: a test, a notebook, a library user
  if not wanted(os.environ, glibc_version(), thp_mode()):
    return
  try:
    os.execve(sys.executable, [sys.executable, *sys.orig_argv[1:]],
              with_huge_pages(os.environ))
  except OSError:
    return  # the command runs as it is
