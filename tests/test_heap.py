"""tsjax.heap: the commands' heap keeps the pages of large buffers between jitted calls."""

import os
import subprocess
import sys

import pytest

from tsjax import heap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A command's process: importing ``experiments`` sets the heap; then 30 jitted calls, each
# returning a 64 MB array (above glibc's largest mmap threshold) that is dropped before the
# next; the page faults and the growth of the resident memory over the last ten.
_CHILD = """
import resource
import experiments
import jax, jax.numpy as jnp
f = jax.jit(lambda x: x * 2.0)
x = jnp.ones((16 * 1024 * 1024,), jnp.float32)
rss = lambda: int(open("/proc/self/statm").read().split()[1]) * 4096
for i in range(30):
  if i == 20:
    faults, resident = resource.getrusage(resource.RUSAGE_SELF).ru_minflt, rss()
  y = f(x).block_until_ready()
  del y
print(experiments.HEAP_RETAINED, resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults,
      rss() - resident)
"""


def _faults(**env) -> tuple[bool, int, int]:
  base = {k: v for k, v in os.environ.items() if k not in heap.GLIBC_ENV and k != heap.ENV}
  out = subprocess.run([sys.executable, "-c", _CHILD], capture_output=True, text=True,
                       cwd=ROOT, env={**base, "PYTHONPATH": ROOT, **env}, timeout=300)
  assert out.returncode == 0, out.stderr[-2000:]
  retained, faults, grown = out.stdout.split()
  return retained == "True", int(faults), int(grown)


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's heap")
def test_the_commands_heap_reuses_the_pages_glibc_maps_afresh_each_call():
  """With glibc's own heap each call faults its 64 MB output in again (16,384 pages, fewer
  with huge pages). With the commands' heap, once it holds enough freed buffers (about a
  dozen here), the calls reuse their pages: no faults, and it grows no more."""
  retained, kept, grown = _faults()
  glibc, fresh, _ = _faults(TSJAX_MALLOC="glibc")
  assert retained and not glibc
  assert fresh > 10 * 2000, fresh  # at least 8 MB of fresh pages a call
  assert kept < fresh / 20, (kept, fresh)
  assert grown < 16 << 20, grown  # less than a quarter of one call's output


def test_a_heap_chosen_by_the_user_is_left_as_it_is():
  assert heap.chosen_elsewhere({"TSJAX_MALLOC": "glibc"})
  assert heap.chosen_elsewhere({"MALLOC_ARENA_MAX": "4"})
  assert heap.chosen_elsewhere({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"})
  assert not heap.chosen_elsewhere({"TSJAX_MALLOC": "", "PATH": "/bin"})
  retained, _, _ = _faults(MALLOC_ARENA_MAX="2")
  assert not retained
