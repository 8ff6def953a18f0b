"""The CPU cores this process may run on: the default number of worker processes of the
dataset's generation (``tsjax.data.generation``) and of the policy's preparation
(``tsjax.policy.cache``)."""

from __future__ import annotations

import os


def local_cores() -> int:
  """The CPU cores this process may run on: its affinity mask where the OS has one (a
  batch scheduler's or ``taskset``'s limit), else every core of the machine."""
  if hasattr(os, "sched_getaffinity"):
    return max(1, len(os.sched_getaffinity(0)))
  return os.cpu_count() or 1
