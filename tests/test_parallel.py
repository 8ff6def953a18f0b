"""tsjax.parallel on forced CPU devices and on two processes joined over gloo."""

import os
import socket
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from tsjax import parallel

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def free_port() -> int:
  with socket.socket() as s:
    s.bind(("127.0.0.1", 0))
    return s.getsockname()[1]


def run_python(code: str, devices: int = 1, args=(), timeout: int = 300, wait=True):
  env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
         "PYTHONPATH": os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")]
                                                 if p])}
  cmd = [sys.executable, "-c", textwrap.dedent(code)] + [str(a) for a in args]
  if not wait:
    return subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True)
  return subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)


FOUR_DEVICES = """
import numpy as np, jax, jax.numpy as jnp
from tsjax import parallel
m = parallel.mesh()
assert parallel.devices(m) == 4 and parallel.record(m) == {"devices": 4, "processes": 1}
assert parallel.describe(m) == "4 devices, 1 process"
x = np.arange(24, dtype=np.float32).reshape(8, 3)
g = parallel.shard(m, x)
assert len(g.sharding.device_set) == 4 and g.addressable_shards[0].data.shape == (2, 3)
assert np.array_equal(parallel.to_host(g), x)
# the same random numbers sharded and not: keys per row, and one key for a sharded output
keys = jax.random.split(jax.random.PRNGKey(3), 8)
draw = jax.jit(jax.vmap(lambda k: jax.random.uniform(k, (5,))))
assert np.array_equal(draw(keys), parallel.to_host(draw(parallel.shard(m, np.asarray(keys)))))
one = lambda k: jax.random.normal(k, (8, 6))
alone = jax.jit(one)(keys[0])
spread = jax.jit(one, out_shardings=parallel.batch_sharding(m))(keys[0])
assert np.array_equal(alone, parallel.to_host(spread))
# a global mean over a sharded batch equals the unsharded one
w = parallel.replicate(m, np.ones((3,), np.float32))
f = jax.jit(lambda w, x: jnp.mean(x @ w))
assert np.allclose(f(w, g), f(np.ones(3, np.float32), x))
try:
  parallel.per_device(6, m)
except parallel.ParallelError as e:
  assert "6" in str(e) and "4 devices" in str(e), e
else:
  raise AssertionError("no error")
assert parallel.per_device(8, m) == 2 and parallel.padded(5, m) == 8
print("ok")
"""


def test_four_forced_devices():
  proc = run_python(FOUR_DEVICES, devices=4)
  assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr[-3000:]


TWO_PROCESSES = """
import sys, numpy as np
from tsjax import parallel
port, pid = sys.argv[1], int(sys.argv[2])
parallel.initialize(parallel.Distributed(f"127.0.0.1:{port}", 2, pid, timeout_s=60))
import jax, jax.numpy as jnp
m = parallel.mesh()
assert parallel.record(m) == {"devices": 2, "processes": 2}, parallel.record(m)
assert parallel.is_main() == (pid == 0)
x = np.arange(12, dtype=np.float32).reshape(4, 3)
rows = parallel.process_rows(4)
assert rows == slice(2 * pid, 2 * pid + 2), rows
g = parallel.shard(m, x[rows])
assert g.shape == (4, 3) and not g.is_fully_addressable
total = jax.jit(jnp.sum, out_shardings=parallel.replicated(m))(g)
assert float(parallel.to_host(total)) == float(x.sum()), total
assert np.array_equal(parallel.to_host(g), x)
w = parallel.replicate(m, np.full((3,), 2.0, np.float32))
y = jax.jit(lambda w, x: x @ w)(w, g)
assert np.array_equal(parallel.to_host(y), x @ np.full(3, 2.0, np.float32))
parallel.barrier("done")
print("ok", pid)
"""


def test_two_processes_over_gloo():
  port = free_port()
  procs = [run_python(TWO_PROCESSES, args=(port, i), wait=False) for i in range(2)]
  outs = [p.communicate(timeout=300) for p in procs]
  for i, (p, (out, err)) in enumerate(zip(procs, outs)):
    assert p.returncode == 0 and out.strip().splitlines()[-1] == f"ok {i}", err[-3000:]


NO_COORDINATOR = """
import sys
from tsjax import parallel
try:
  parallel.initialize(parallel.Distributed(f"127.0.0.1:{sys.argv[1]}", 2, 1, timeout_s=3))
except parallel.ParallelError as e:
  print(e)
  sys.exit(2)
"""


def test_a_coordinator_that_never_answers_is_a_bounded_one_line_error():
  proc = run_python(NO_COORDINATOR, args=(free_port(),), timeout=120)
  assert proc.returncode == 2, (proc.stdout, proc.stderr[-2000:])
  line = proc.stdout.strip()
  assert "\n" not in line and "within 3 s" in line and "127.0.0.1" in line, line


@pytest.mark.parametrize("dist, words", [
    (parallel.Distributed("127.0.0.1:1234", 2, None), "go together"),
    (parallel.Distributed(None, 2, 0), "go together"),
    (parallel.Distributed("127.0.0.1:1234", 2, 2), "--process-id 2 is not in 0..1"),
    (parallel.Distributed("127.0.0.1:1234", 0, 0), "--num-processes 0"),
    (parallel.Distributed("localhost", 2, 0), "HOST:PORT"),
])
def test_bad_flags_are_refused_before_anything_starts(dist, words):
  with pytest.raises(parallel.ParallelError, match=words.replace(".", r"\.")):
    parallel.initialize(dist)


def test_one_process_needs_no_coordinator():
  parallel.initialize(parallel.Distributed("127.0.0.1:1", 1, 0))  # returns at once
  parallel.initialize()


def test_pad_rows_repeats_the_last_row():
  x = {"a": np.arange(6).reshape(3, 2), "b": np.arange(3)}
  p = parallel.pad_rows(x, 5)
  assert p["a"].tolist() == [[0, 1], [2, 3], [4, 5], [4, 5], [4, 5]]
  assert p["b"].tolist() == [0, 1, 2, 2, 2]
  with pytest.raises(ValueError, match="3 rows are more than 2"):
    parallel.pad_rows(x, 2)


SAME_EVERYWHERE = """
import sys
from tsjax import parallel
port, pid = sys.argv[1], int(sys.argv[2])
parallel.initialize(parallel.Distributed(f"127.0.0.1:{port}", 2, pid, timeout_s=60))
assert parallel.same_everywhere(b"the same records")
assert not parallel.same_everywhere(f"process {pid}'s records".encode())
mine = b"x" * (3 + 5 * pid)  # sizes differ
assert parallel.gather_bytes(mine) == [b"xxx", b"x" * 8]
assert parallel.gather_bytes(b"" if pid else b"only 0") == [b"only 0", b""]
assert parallel.process_share(5) == ([0, 2, 4] if pid == 0 else [1, 3])
local = parallel.local_mesh()
assert not parallel.spans_processes(local) and parallel.spans_processes(parallel.mesh())
assert parallel.record(local) == parallel.record(parallel.mesh()) == {"devices": 2,
                                                                       "processes": 2}
print("ok", pid)
"""


def test_processes_compare_and_gather_bytes():
  """same_everywhere, gather_bytes, process_share and local_mesh on 2 processes (and one)."""
  assert parallel.same_everywhere(b"one process")
  assert parallel.gather_bytes(b"one process") == [b"one process"]
  assert parallel.process_share(3) == [0, 1, 2]
  port = free_port()
  procs = [run_python(SAME_EVERYWHERE, args=(port, i), wait=False) for i in range(2)]
  outs = [p.communicate(timeout=300) for p in procs]
  for i, (p, (out, err)) in enumerate(zip(procs, outs)):
    assert p.returncode == 0 and out.strip().splitlines()[-1] == f"ok {i}", err[-3000:]
