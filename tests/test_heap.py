"""tsjax.heap: commands run with glibc's heap on transparent huge pages."""

import os
import shutil
import subprocess
import sys

import pytest

from tsjax import heap

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# A command: 30 jitted calls, each returning a 64 MB array (above glibc's largest mmap
# threshold) that is dropped before the next; the page faults over the last ten.
_PROBE = """
import os, resource
import jax, jax.numpy as jnp
f = jax.jit(lambda x: x * 2.0)
x = jnp.ones((16 * 1024 * 1024,), jnp.float32)
for i in range(30):
  if i == 20:
    faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
  f(x).block_until_ready()
print(repr(os.environ.get("GLIBC_TUNABLES")), os.environ.get("TSJAX_HUGE_PAGES"),
      resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults)
"""


def _command(tmp_path, **env):
  """``python -m experiments.probe`` with this checkout's ``experiments/__init__.py`` (the
  probe module lives in a copy of the package) -> (GLIBC_TUNABLES, TSJAX_HUGE_PAGES, faults
  over ten calls)."""
  pkg = tmp_path / "experiments"
  pkg.mkdir(exist_ok=True)
  shutil.copy(os.path.join(ROOT, "experiments", "__init__.py"), pkg / "__init__.py")
  (pkg / "probe.py").write_text(_PROBE)
  base = {k: v for k, v in os.environ.items() if k not in (heap.ENV, heap.TUNABLES)}
  path = os.pathsep.join([str(tmp_path), ROOT])
  out = subprocess.run([sys.executable, "-m", "experiments.probe"], capture_output=True,
                       text=True, cwd=tmp_path, timeout=300,
                       env={**base, "PYTHONPATH": path, **env})
  assert out.returncode == 0, out.stderr[-2000:]
  tunables, opt_out, faults = out.stdout.split()
  return eval(tunables), opt_out, int(faults)  # pylint: disable=eval-used


_LENT = heap.available()


@pytest.mark.skipif(not _LENT, reason="needs glibc >= 2.35 and transparent huge pages")
def test_a_command_runs_again_on_huge_pages_and_faults_its_buffers_in_far_fewer_pages(
    tmp_path):
  """Each call's 64 MB output is 16,384 pages of 4 KB: glibc's own heap faults them all in
  again each call; on huge pages it is 32 of 2 MB (more where the kernel has none free)."""
  tunables, _, huge = _command(tmp_path)
  assert tunables == "glibc.malloc.hugetlb=1"
  _, opt_out, small = _command(tmp_path, TSJAX_HUGE_PAGES="0")
  assert opt_out == "0"
  assert small > 10 * 8000, small  # at least half the output's pages, each call
  assert huge < small / 10, (huge, small)


@pytest.mark.skipif(not _LENT, reason="needs glibc >= 2.35 and transparent huge pages")
def test_a_command_keeps_the_tunables_the_user_set(tmp_path):
  tunables, _, _ = _command(tmp_path, GLIBC_TUNABLES="glibc.malloc.arena_max=2")
  assert tunables == "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"
  tunables, _, _ = _command(tmp_path, GLIBC_TUNABLES="glibc.malloc.hugetlb=0")
  assert tunables == "glibc.malloc.hugetlb=0"  # the user's choice, not executed again


def test_wanted_only_where_glibc_and_the_kernel_can_and_the_user_has_not_chosen():
  assert heap.wanted({}, (2, 36), "madvise") and heap.wanted({}, (2, 35), "always")
  assert not heap.wanted({}, (2, 34), "madvise")
  assert not heap.wanted({}, None, "madvise")
  assert not heap.wanted({}, (2, 36), "never") and not heap.wanted({}, (2, 36), None)
  assert not heap.wanted({"TSJAX_HUGE_PAGES": "0"}, (2, 36), "madvise")
  assert not heap.wanted({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=0"}, (2, 36), "madvise")
  assert heap.wanted({"GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}, (2, 36), "madvise")


def test_the_environments_with_and_without_huge_pages():
  env = {"PATH": "/bin", "GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}
  on = heap.with_huge_pages(env)
  assert on == {"PATH": "/bin",
                "GLIBC_TUNABLES": "glibc.malloc.arena_max=2:glibc.malloc.hugetlb=1"}
  assert heap.with_huge_pages({})["GLIBC_TUNABLES"] == "glibc.malloc.hugetlb=1"
  assert heap.with_huge_pages(heap.without_huge_pages(on)) == on
  assert heap.without_huge_pages(on) == {**env, "TSJAX_HUGE_PAGES": "0"}
  assert heap.without_huge_pages({"GLIBC_TUNABLES": "glibc.malloc.hugetlb=1"}) == {
      "TSJAX_HUGE_PAGES": "0"}
  assert env == {"PATH": "/bin", "GLIBC_TUNABLES": "glibc.malloc.arena_max=2"}  # not edited


def test_thp_mode_reads_the_bracketed_word(tmp_path):
  path = tmp_path / "enabled"
  path.write_text("always [madvise] never\n")
  assert heap.thp_mode(str(path)) == "madvise"
  path.write_text("[never]\n")
  assert heap.thp_mode(str(path)) == "never"
  assert heap.thp_mode(str(tmp_path / "missing")) is None


def test_importing_experiments_outside_a_command_leaves_the_process_as_it_is():
  code = "import os, experiments; print(repr(os.environ.get('GLIBC_TUNABLES')))"
  base = {k: v for k, v in os.environ.items() if k not in (heap.ENV, heap.TUNABLES)}
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       cwd=ROOT, env={**base, "PYTHONPATH": ROOT}, timeout=120)
  assert out.returncode == 0, out.stderr[-2000:]
  assert out.stdout.split() == ["None"]
