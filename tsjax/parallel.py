"""Many devices and many hosts: one mesh over every device, with JAX's own machinery.

A run sees ``jax.devices()`` (all processes' devices once ``initialize`` has joined them)
as one 1-D mesh whose axis is ``data`` (``AXIS``). Training shards its batch on ``data`` and
replicates parameters and optimizer state (GSPMD then reduces gradients and batch-norm
statistics over the global batch); planning shards its trees on ``data``. The arrays a
process feeds in are its own rows of the global batch (``process_rows``), made global by
``jax.make_array_from_process_local_data``; results come back to every process with
``to_host``. Only process 0 writes (``is_main``).

Random numbers do not depend on the sharding: a jitted function draws the same values on
one device and on many (checked in ``tests/test_parallel.py``), with the classic threefry
stream tsjax uses (see ``tsjax/__init__.py``).

On a CPU machine ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` gives N devices,
and processes joined over 127.0.0.1 use gloo collectives, so all of this runs and is tested
on one machine.

Ensembles: the members of an ensemble train side by side, member k on lane k mod L of
``lanes`` (L blocks of every process's devices), data-parallel within its lane. A CPU's
cores can be split into several devices for that alone (``split_cpu``): two programs on the
two devices of a 2-core machine keep the cores busier than one program on both
(``experiments.bench`` measures the quick scorer's training both ways:
``scorer.ensemble_split_speedup``). Such devices share the same cores, so everything else
runs on the first of them: ``mesh`` and ``local_mesh`` then hold one device per process,
and ``ensemble_mesh`` all of them.
"""

from __future__ import annotations

import dataclasses
import os
import re
import socket
import time
from typing import Any

import numpy as np

AXIS = "data"
DEFAULT_TIMEOUT_S = 60  # how long ``initialize`` waits for every process to join
_split = {"cpu": False}  # whether ``split_cpu`` split this process's CPU into devices


class ParallelError(ValueError):
  """A distributed set-up or a batch layout that cannot run; the message is one line."""


@dataclasses.dataclass(frozen=True)
class Distributed:
  """How this process joins the others (``--coordinator --num-processes --process-id``).

  All three None: one process, unless a cluster launcher (SLURM, Open MPI) is detected.
  """
  coordinator: str | None = None      # HOST:PORT of process 0's coordinator service
  num_processes: int | None = None
  process_id: int | None = None
  timeout_s: int = DEFAULT_TIMEOUT_S  # bounded wait for the others, then an error

  def check(self) -> None:
    """Raises ParallelError on a partial or inconsistent set of flags."""
    given = [v is not None for v in (self.coordinator, self.num_processes, self.process_id)]
    if any(given) and not all(given):
      raise ParallelError("--coordinator, --num-processes and --process-id go together "
                          "(or none of them, for one process or a detected cluster)")
    if self.coordinator is not None and not re.fullmatch(r"[^\s:]+:\d+", self.coordinator):
      raise ParallelError(f"--coordinator {self.coordinator!r}: expected HOST:PORT")
    if self.num_processes is not None and self.num_processes < 1:
      raise ParallelError(f"--num-processes {self.num_processes}: expected at least 1")
    if self.process_id is not None and not 0 <= self.process_id < self.num_processes:
      raise ParallelError(f"--process-id {self.process_id} is not in 0..{self.num_processes - 1}"
                          f" (--num-processes {self.num_processes})")
    if self.timeout_s < 1:
      raise ParallelError(f"timeout {self.timeout_s} s: expected at least 1")


def _cluster_detected() -> bool:
  """True under a launcher ``jax.distributed.initialize`` configures on its own."""
  env = os.environ
  return (int(env.get("SLURM_NTASKS", "1") or 1) > 1
          or int(env.get("OMPI_COMM_WORLD_SIZE", "1") or 1) > 1)


def _wait_for(address: str, timeout_s: float) -> bool:
  """True once a TCP connection to HOST:PORT opens, retried until ``timeout_s``."""
  host, port = address.rsplit(":", 1)
  deadline = time.monotonic() + timeout_s
  while True:
    try:
      with socket.create_connection((host, int(port)), timeout=1.0):
        return True
    except OSError:
      if time.monotonic() >= deadline:
        return False
      time.sleep(0.2)


def initialize(dist: Distributed = Distributed()) -> None:
  """Join the other processes (``jax.distributed.initialize``), before any JAX computation.

  One process (no flags, no detected cluster, or ``num_processes == 1``) does nothing. CPU
  collectives go through gloo, so processes on CPU devices reduce across each other.

  Raises:
    ParallelError: bad flags, or the others did not join within ``dist.timeout_s``.
  """
  dist.check()
  explicit = dist.coordinator is not None
  if explicit and dist.num_processes == 1:
    return
  if not explicit and not _cluster_detected():
    return
  # JAX's client aborts the process when the coordinator never answers: look first.
  if explicit and dist.process_id != 0 and not _wait_for(dist.coordinator, dist.timeout_s):
    raise ParallelError(f"coordinator {dist.coordinator} did not answer within "
                        f"{dist.timeout_s} s (process {dist.process_id} of "
                        f"{dist.num_processes}); start process 0 there first")
  import jax  # pylint: disable=import-outside-toplevel
  jax.config.update("jax_cpu_collectives_implementation", "gloo")
  try:
    if explicit:
      jax.distributed.initialize(dist.coordinator, dist.num_processes, dist.process_id,
                                 initialization_timeout=dist.timeout_s)
    else:
      jax.distributed.initialize(initialization_timeout=dist.timeout_s)
  except Exception as e:  # pylint: disable=broad-except
    where = dist.coordinator or "the detected cluster"
    first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
    raise ParallelError(f"could not join {where} within {dist.timeout_s} s "
                        f"(process {dist.process_id} of {dist.num_processes}): "
                        f"{first[:200]}") from None


def split_cpu(n: int) -> bool:
  """Split this process's CPU into ``n`` JAX devices (``jax_num_cpu_devices``), for
  ensemble members to train side by side (``lanes``). Call it before any JAX operation
  (``initialize`` may follow); once the backend has started, or when ``XLA_FLAGS`` forces
  a device count, the devices stay as they are. GPU and TPU backends are unaffected.
  Returns whether the split was asked for.
  """
  import jax  # pylint: disable=import-outside-toplevel
  if n <= 1 or "xla_force_host_platform_device_count" in os.environ.get("XLA_FLAGS", ""):
    return False  # one device, or devices the user forced: those stay
  try:
    jax.config.update("jax_num_cpu_devices", n)
  except RuntimeError:  # the backend has started: its devices stay
    return False
  _split["cpu"] = True
  return True


def cpu_split() -> bool:
  """Whether this process's devices are CPU cores split by ``split_cpu``."""
  import jax  # pylint: disable=import-outside-toplevel
  return (_split["cpu"] and jax.default_backend() == "cpu"
          and jax.local_device_count() > 1)


def _network_devices() -> list:
  """Every device of every process, or the first of each process's when ``split_cpu``
  split the CPU (those devices share the same cores)."""
  import jax  # pylint: disable=import-outside-toplevel
  if not cpu_split():
    return jax.devices()
  first: dict[int, Any] = {}
  for d in jax.devices():
    first.setdefault(d.process_index, d)
  return [first[p] for p in sorted(first)]


def mesh():
  """The 1-D mesh over every device of every process, axis ``data`` (GSPMD-style, auto
  axis types); one device per process when ``split_cpu`` split the CPU."""
  import jax  # pylint: disable=import-outside-toplevel
  from jax.sharding import AxisType  # pylint: disable=import-outside-toplevel
  devs = _network_devices()
  return jax.make_mesh((len(devs),), (AXIS,), axis_types=(AxisType.Auto,), devices=devs)


def ensemble_mesh():
  """The 1-D mesh over every device of every process, split CPU devices included: what
  an ensemble's members spread over (``lanes``)."""
  import jax  # pylint: disable=import-outside-toplevel
  from jax.sharding import AxisType  # pylint: disable=import-outside-toplevel
  return jax.make_mesh((jax.device_count(),), (AXIS,), axis_types=(AxisType.Auto,))


def lanes(m, members: int) -> list:
  """The meshes ``members`` networks train side by side on: the mesh's devices split into
  L blocks per process (L the largest divisor of each process's devices that is at most
  ``members``), lane j taking block j of every process, in process order. Member k trains
  on lane k mod L. One lane (the mesh itself) for a single network or a one-device mesh.
  """
  from jax.sharding import AxisType, Mesh  # pylint: disable=import-outside-toplevel
  by_process: dict[int, list] = {}
  for d in m.devices.flat:
    by_process.setdefault(d.process_index, []).append(d)
  local = min(len(v) for v in by_process.values())
  n = max(k for k in range(1, max(1, min(members, local)) + 1) if local % k == 0)
  if n == 1:
    return [m]
  per = local // n
  return [Mesh(np.array([d for p in sorted(by_process)
                         for d in by_process[p][j * per:(j + 1) * per]]), (AXIS,),
               axis_types=(AxisType.Auto,))
          for j in range(n)]


def local_mesh():
  """The 1-D mesh over this process's own devices, axis ``data``: work that each process
  does apart (``evaluate``'s share of the episodes, ``process_share``); its first device
  alone when ``split_cpu`` split the CPU."""
  import jax  # pylint: disable=import-outside-toplevel
  from jax.sharding import AxisType  # pylint: disable=import-outside-toplevel
  devs = jax.local_devices()[:1] if cpu_split() else jax.local_devices()
  return jax.make_mesh((len(devs),), (AXIS,), axis_types=(AxisType.Auto,), devices=devs)


def spans_processes(m) -> bool:
  """True when the mesh holds devices of more than one process (its global arrays are
  built from each process's block, ``process_rows``)."""
  return len({d.process_index for d in m.devices.flat}) > 1


def process_share(n: int) -> list[int]:
  """The indices of ``n`` items this process takes when the processes split them apart:
  i with i mod processes = this process's index (round robin, so that items sorted by
  kind spread evenly). With one process, all of them."""
  import jax  # pylint: disable=import-outside-toplevel
  return list(range(jax.process_index(), n, jax.process_count()))


def gather_bytes(data: bytes) -> list[bytes]:
  """Every process's ``data``, in process order, on every process (``[data]`` with one
  process). Every process must call it, at the same point."""
  import jax  # pylint: disable=import-outside-toplevel
  if jax.process_count() == 1:
    return [data]
  from jax.experimental import multihost_utils  # pylint: disable=import-outside-toplevel
  sizes = np.asarray(multihost_utils.process_allgather(np.array([len(data)], np.int32)))
  sizes = sizes.reshape(-1)
  buf = np.zeros(max(int(sizes.max()), 1), np.uint8)
  buf[:len(data)] = np.frombuffer(data, np.uint8)
  every = np.asarray(multihost_utils.process_allgather(buf)).reshape(len(sizes), -1)
  return [every[p, :int(sizes[p])].tobytes() for p in range(len(sizes))]


def batch_sharding(m):
  """Leading axis split over ``data``, the rest whole."""
  from jax.sharding import NamedSharding, PartitionSpec  # pylint: disable=import-outside-toplevel
  return NamedSharding(m, PartitionSpec(AXIS))


def replicated(m):
  """A whole copy on every device."""
  from jax.sharding import NamedSharding, PartitionSpec  # pylint: disable=import-outside-toplevel
  return NamedSharding(m, PartitionSpec())


def devices(m) -> int:
  return int(m.devices.size)


def per_device(global_batch: int, m, what: str = "batch") -> int:
  """The per-device share of a global batch.

  Raises:
    ParallelError: ``global_batch`` does not divide over the mesh's devices.
  """
  d = devices(m)
  if global_batch % d:
    raise ParallelError(f"{what} {global_batch} does not divide over {d} devices "
                        f"(choose a multiple of {d})")
  return global_batch // d


def padded(n: int, m) -> int:
  """``n`` rounded up to a multiple of the mesh's device count."""
  d = devices(m)
  return -(-n // d) * d


def pad_rows(tree: Any, n: int) -> Any:
  """Every leaf's leading axis padded to ``n`` rows by repeating its last row (so padding
  is a valid example whose results are dropped). numpy leaves stay numpy."""
  import jax  # pylint: disable=import-outside-toplevel
  import jax.numpy as jnp  # pylint: disable=import-outside-toplevel

  def one(x):
    extra = n - x.shape[0]
    if extra < 0:
      raise ValueError(f"pad_rows: {x.shape[0]} rows are more than {n}")
    if extra == 0:
      return x
    xp = np if isinstance(x, np.ndarray) else jnp
    return xp.concatenate([x, xp.repeat(x[-1:], extra, axis=0)], axis=0)

  return jax.tree_util.tree_map(one, tree)


def process_rows(n: int) -> slice:
  """This process's rows of a global batch of ``n`` sharded on ``data`` over the mesh of
  ``mesh()``: the processes' devices come in process order, so each process holds one
  contiguous block of n / processes rows."""
  import jax  # pylint: disable=import-outside-toplevel
  p, i = jax.process_count(), jax.process_index()
  if n % p:
    raise ParallelError(f"batch {n} does not divide over {p} processes")
  return slice(i * n // p, (i + 1) * n // p)


def shard(m, tree: Any, global_rows: int | None = None) -> Any:
  """Global arrays sharded on ``data`` from this process's rows (``process_rows``) of
  every leaf; with one process, the whole batch. ``global_rows``: the global leading size
  (default: the local size × processes)."""
  import jax  # pylint: disable=import-outside-toplevel
  sh = batch_sharding(m)

  def one(x):
    x = np.asarray(x)
    rows = global_rows if global_rows is not None else x.shape[0] * jax.process_count()
    return jax.make_array_from_process_local_data(sh, x, (rows,) + x.shape[1:])

  return jax.tree_util.tree_map(one, tree)


def replicate(m, tree: Any) -> Any:
  """Every leaf copied whole onto every device of the mesh (each process passes the same
  values)."""
  import jax  # pylint: disable=import-outside-toplevel
  sh = replicated(m)

  def one(x):
    x = np.asarray(x)
    return jax.make_array_from_callback(x.shape, sh, lambda idx: x[idx])

  return jax.tree_util.tree_map(one, tree)


def to_host(tree: Any) -> Any:
  """numpy copies of (possibly sharded, possibly other processes') arrays, on every
  process."""
  import jax  # pylint: disable=import-outside-toplevel
  from jax.experimental import multihost_utils  # pylint: disable=import-outside-toplevel
  if jax.process_count() == 1:
    return jax.tree_util.tree_map(np.asarray, tree)

  def one(x):
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
      return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(x)

  return jax.tree_util.tree_map(one, tree)


def is_main() -> bool:
  """True on the process that writes checkpoints, metrics, results and progress bars."""
  import jax  # pylint: disable=import-outside-toplevel
  return jax.process_index() == 0


def barrier(name: str) -> None:
  """Every process waits here for the others (nothing with one process)."""
  import jax  # pylint: disable=import-outside-toplevel
  if jax.process_count() > 1:
    from jax.experimental import multihost_utils  # pylint: disable=import-outside-toplevel
    multihost_utils.sync_global_devices(name)


def record(m=None) -> dict:
  """``{"devices", "processes"}`` of the mesh actually used, for metrics and results; a
  process's own mesh (``local_mesh``) counts the devices of every process, since each
  process has one of the same size."""
  import jax  # pylint: disable=import-outside-toplevel
  if m is None:
    d = jax.device_count()
  else:
    d = devices(m) * (1 if spans_processes(m) else jax.process_count())
  out = {"devices": d, "processes": jax.process_count()}
  if cpu_split():
    out["split_cpu_devices"] = jax.local_device_count()  # per process, for ensembles
  return out


def describe(m=None) -> str:
  """The progress line's words for the mesh: '4 devices, 2 processes'."""
  r = record(m)
  d, p = r["devices"], r["processes"]
  return f"{d} device{'s' * (d != 1)}, {p} process{'es' * (p != 1)}"


def shard_along(m, tree: Any, axis: int, global_size: int) -> Any:
  """Global arrays split over ``data`` along ``axis`` (the others whole), from this
  process's block of that axis (``process_rows(global_size)``) of every leaf: e.g. a
  stacked ensemble's batches [M, B / processes, ...] -> [M, B, ...] sharded on B."""
  import jax  # pylint: disable=import-outside-toplevel
  from jax.sharding import NamedSharding, PartitionSpec  # pylint: disable=import-outside-toplevel
  sh = NamedSharding(m, PartitionSpec(*([None] * axis + [AXIS])))

  def one(x):
    x = np.asarray(x)
    shape = x.shape[:axis] + (global_size,) + x.shape[axis + 1:]
    return jax.make_array_from_process_local_data(sh, x, shape)

  return jax.tree_util.tree_map(one, tree)


def same_everywhere(data: bytes) -> bool:
  """True when every process passes the same bytes (compared by their SHA-256; with one
  process, True). Every process must call it, at the same point."""
  import hashlib  # pylint: disable=import-outside-toplevel
  import jax  # pylint: disable=import-outside-toplevel
  if jax.process_count() == 1:
    return True
  from jax.experimental import multihost_utils  # pylint: disable=import-outside-toplevel
  digest = np.frombuffer(hashlib.sha256(data).digest(), np.uint8)
  every = np.asarray(multihost_utils.process_allgather(digest))  # [processes, 32]
  return bool((every == every[:1]).all())
