"""Host memory of the main job against the dataset's size (``bench --only host_memory``).

Makes 360×480 datasets of ``TRAJECTORIES`` trajectories (PyBullet; more sizes with
``python -m experiments.benchmarks.host_memory --trajectories 32,96,480``) and runs on each
the paper preset with small networks and few steps (``TRAIN_FLAGS``), in a fresh process,
sampling the resident memory of its whole process tree (the job and its generation and
perception workers) every ``PERIOD_S`` and which stage it is in (the stages ``metrics.json``
lists as done). The least-squares slope of the peaks over the frames is what one more frame
costs the host (two sizes: the line through them); the paper's dataset (``PAPER_FRAMES``)
then needs the line's value there. Per stage, the same: the stage that sets the job's peak
(the policy's paper-sized training step) holds buffers that do not depend on the data, and
its peak moves by a few hundred MB from run to run; the other stages' peaks show what the
data costs with less of that noise.

Keys:
  host.peak_rss_bytes.<n>       the tree's peak anonymous resident memory (the processes'
                                sum) on n trajectories: what the job holds
  host.peak_total_rss_bytes.<n> the same with file-backed pages (the memory-mapped policy
                                cache and sidecar as far as they were touched, libraries):
                                page cache the kernel takes back under pressure
  host.peak_main_rss_bytes.<n>  the job's own process alone, all of its RSS (``wait4``'s
                                ``ru_maxrss``)
  host.stage_peak_rss_bytes.<n>.<stage>  host.peak_rss_bytes while that stage ran
  host.frames.<n>               frames of that dataset (n × T)
  host.bytes_per_frame          slope of host.peak_rss_bytes over frames
  host.paper_bytes              what that line gives at PAPER_FRAMES
  host.total_bytes_per_frame, host.total_paper_bytes  the same of the total
  host.stage_bytes_per_frame.<stage>  slope of that stage's peaks over frames
  host.seconds.<n>              the job's wall time
On a CPU the devices' buffers (activations, parameters) are host memory too.
This part is not in the default set (it renders and trains for minutes): name it.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

import numpy as np

TRAJECTORIES = (32, 96)
QUICK_TRAJECTORIES = (8, 24)
SIZE = "360x480"
T = 5
PAPER_FRAMES = 45_000 * T
PERIOD_S = 0.2
TRAIN_FLAGS = ("--preset", "paper", "--set", "scorer.width=8", "--set", "scorer.epochs=1",
               "--set", "policy.width=8", "--set", "policy.steps=20", "--set", "evaluation=0",
               "--no-progress")


def _status_kb(pid: int) -> dict[str, int]:
  """The ``Rss*`` lines of ``/proc/PID/status``, in bytes (empty once the process is gone)."""
  out = {}
  try:
    with open(f"/proc/{pid}/status") as f:
      for line in f:
        if line.startswith("Rss"):
          key, value = line.split(":", 1)
          out[key] = int(value.split()[0]) * 1024
  except OSError:
    pass
  return out


def _tree_rss(pid: int) -> tuple[int, int]:
  """(anonymous, file-backed) resident bytes of ``pid`` and all its descendants (Linux
  ``/proc``). File-backed pages (the memory-mapped policy cache, the libraries) are the
  kernel's page cache, given back under pressure; anonymous ones are what the job holds."""
  children: dict[int, list[int]] = {}
  for name in os.listdir("/proc"):
    if not name.isdigit():
      continue
    try:
      with open(f"/proc/{name}/stat") as f:
        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
    except (OSError, IndexError, ValueError):
      continue
    children.setdefault(ppid, []).append(int(name))
  anon = file = 0
  todo = [pid]
  while todo:
    p = todo.pop()
    st = _status_kb(p)
    anon += st.get("RssAnon", 0) + st.get("RssShmem", 0)
    file += st.get("RssFile", 0)
    todo.extend(children.get(p, []))
  return anon, file


def stages_done(run_dir: str | None) -> int:
  """How many stages ``run_dir/metrics.json`` lists as done (0 before it exists or while it
  is being replaced)."""
  if run_dir is None:
    return 0
  try:
    with open(os.path.join(run_dir, "metrics.json")) as f:
      return len(json.load(f).get("stages_done", []))
  except (OSError, ValueError):
    return 0


def stage_peaks(samples: list[tuple[int, int]], names: list[str]) -> dict[str, int]:
  """[(stages done when sampled, anonymous bytes)] and the stages in the order they ran ->
  {stage: the largest sample taken while it ran}; samples before the first stage is done
  count as the first (the job's start-up with it), those after the last as "end"."""
  out: dict[str, int] = {}
  for done, anon in samples:
    name = names[done] if done < len(names) else "end"
    out[name] = max(out.get(name, 0), anon)
  return out


def fit_line(xs, ys) -> tuple[float, float]:
  """Least-squares (slope, intercept) of ys over xs (two points: the line through them).

  Raises:
    ValueError: fewer than two distinct xs.
  """
  x, y = np.asarray(xs, np.float64), np.asarray(ys, np.float64)
  if len(np.unique(x)) < 2:
    raise ValueError(f"fit_line: need two distinct sizes, got {sorted(set(x.tolist()))}")
  slope = float(np.sum((x - x.mean()) * (y - y.mean())) / np.sum((x - x.mean()) ** 2))
  return slope, float(y.mean() - slope * x.mean())


def peak_rss(cmd: list[str], cwd: str, env: dict, run_dir: str | None = None) -> dict:
  """Run ``cmd``: the peaks of its process tree's anonymous and total resident memory, of
  the process's own RSS (``wait4``), its seconds, and with ``run_dir`` (a training job's
  run folder) the anonymous peak of each stage (``stage_peaks``).

  Raises:
    RuntimeError: the command failed (its last output lines in the message).
  """
  start = time.perf_counter()
  log = tempfile.TemporaryFile(mode="w+")
  proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
  peak, done = {"anon": 0, "total": 0}, threading.Event()
  samples: list[tuple[int, int]] = []

  def sample():
    while not done.is_set():
      anon, file = _tree_rss(proc.pid)
      peak["anon"] = max(peak["anon"], anon)
      peak["total"] = max(peak["total"], anon + file)
      samples.append((stages_done(run_dir), anon))
      done.wait(PERIOD_S)

  watcher = threading.Thread(target=sample, daemon=True)
  watcher.start()
  _, status, usage = os.wait4(proc.pid, 0)
  done.set()
  watcher.join()
  proc.returncode = os.waitstatus_to_exitcode(status)
  if proc.returncode:
    log.seek(0)
    tail = log.read()[-1500:]
    raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{tail}")
  out = {"anon": peak["anon"], "total": peak["total"], "main": usage.ru_maxrss * 1024,
         "seconds": time.perf_counter() - start}
  if run_dir is not None:
    with open(os.path.join(run_dir, "metrics.json")) as f:
      out["stages"] = stage_peaks(samples, json.load(f)["stages_done"])
  return out


def run(quick: bool = False, trajectories: tuple[int, ...] | None = None,
        malloc_arena_max: int | None = None) -> dict:
  """The keys above. ``malloc_arena_max``: glibc's ``MALLOC_ARENA_MAX`` for the jobs (None:
  the environment's, glibc's default of 8 per core otherwise): one arena keeps freed
  memory from staying behind in the decoding threads' arenas."""
  counts = tuple(trajectories or (QUICK_TRAJECTORIES if quick else TRAJECTORIES))
  if len(set(counts)) < 2 or min(counts) < 1:
    raise ValueError(f"host_memory: need two or more distinct positive sizes, got {counts}")
  root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  env = {**os.environ, "PYTHONPATH": os.pathsep.join(
      [root] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
  if malloc_arena_max is not None:
    env["MALLOC_ARENA_MAX"] = str(malloc_arena_max)
  out: dict = {"host.size": SIZE}
  with tempfile.TemporaryDirectory() as tmp:
    for n in counts:
      data, run_dir = os.path.join(tmp, f"data{n}"), os.path.join(tmp, f"run{n}")
      subprocess.run([sys.executable, "-m", "experiments.generate", "--out", data,
                      "--trajectories", str(n), "--size", SIZE, "--no-progress"],
                     cwd=tmp, env=env, check=True, capture_output=True)
      got = peak_rss(
          [sys.executable, "-m", "experiments.train", "--data", data, "--out", run_dir,
           *TRAIN_FLAGS], tmp, env, run_dir)
      out[f"host.peak_rss_bytes.{n}"] = got["anon"]
      for stage, value in got["stages"].items():
        out[f"host.stage_peak_rss_bytes.{n}.{stage}"] = value
      out[f"host.peak_total_rss_bytes.{n}"] = got["total"]
      out[f"host.peak_main_rss_bytes.{n}"] = got["main"]
      out[f"host.frames.{n}"] = n * T
      out[f"host.seconds.{n}"] = round(got["seconds"], 1)
  frames = [n * T for n in counts]
  for name, key in (("", "peak_rss_bytes"), ("total_", "peak_total_rss_bytes")):
    slope, intercept = fit_line(frames, [out[f"host.{key}.{n}"] for n in counts])
    out[f"host.{name}bytes_per_frame"] = slope
    out[f"host.{name}paper_bytes"] = intercept + slope * PAPER_FRAMES
  prefix = f"host.stage_peak_rss_bytes.{counts[0]}."
  for stage in [k[len(prefix):] for k in out if k.startswith(prefix)]:
    ys = [out.get(f"host.stage_peak_rss_bytes.{n}.{stage}") for n in counts]
    if None not in ys:
      out[f"host.stage_bytes_per_frame.{stage}"] = fit_line(frames, ys)[0]
  out["host.trajectories"] = list(counts)
  out["host.malloc_arena_max"] = env.get("MALLOC_ARENA_MAX")
  out["host.train_flags"] = " ".join(TRAIN_FLAGS)
  return out


def _sizes(text: str) -> tuple[int, ...]:
  try:
    return tuple(int(v) for v in text.split(","))
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected comma-separated trajectory counts, got "
                                     f"{text!r}") from None


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(prog="python -m experiments.benchmarks.host_memory",
                                   description=__doc__.split("\n\n")[0])
  parser.add_argument("--quick", action="store_true",
                      help=f"{QUICK_TRAJECTORIES} trajectories instead of {TRAJECTORIES}")
  parser.add_argument("--trajectories", type=_sizes, default=None,
                      help="comma-separated dataset sizes (two or more), e.g. 32,96,480")
  parser.add_argument("--malloc-arena-max", type=int, default=None,
                      help="glibc's MALLOC_ARENA_MAX for the jobs (default: the environment's)")
  args = parser.parse_args(argv)
  try:
    out = run(quick=args.quick, trajectories=args.trajectories,
              malloc_arena_max=args.malloc_arena_max)
  except ValueError as e:
    raise SystemExit(str(e)) from None
  from tsjax.provenance import provenance  # pylint: disable=import-outside-toplevel
  config = {k: list(v) if isinstance(v, tuple) else v for k, v in vars(args).items()}
  out["provenance"] = provenance(config, sys.argv[1:] if argv is None else argv,
                                 module="experiments.benchmarks.host_memory")
  print(json.dumps(out, sort_keys=True))
  return 0


if __name__ == "__main__":
  sys.exit(main())
