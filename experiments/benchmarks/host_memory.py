"""Host memory of the main job against the dataset's size (``bench --only host``).

Makes two 360×480 datasets (``TRAJECTORIES`` trajectories, PyBullet) and runs on each the
paper preset with small networks and few steps (``TRAIN_FLAGS``), in a fresh process,
sampling the resident memory of its whole process tree (the job and its generation and
perception workers) every ``PERIOD_S``. The slope between the two runs is what one more
frame costs the host; the paper's dataset (``PAPER_FRAMES``) then needs the intercept plus
slope × frames.

Keys:
  host.peak_rss_bytes.<n>       the tree's peak anonymous resident memory (the processes'
                                sum) on n trajectories: what the job holds
  host.peak_total_rss_bytes.<n> the same with file-backed pages (the memory-mapped policy
                                cache and sidecar as far as they were touched, libraries):
                                page cache the kernel takes back under pressure
  host.peak_main_rss_bytes.<n>  the job's own process alone, all of its RSS (``wait4``'s
                                ``ru_maxrss``)
  host.frames.<n>               frames of that dataset (n × T)
  host.bytes_per_frame          slope of host.peak_rss_bytes over frames
  host.paper_bytes              what that line gives at PAPER_FRAMES
  host.total_bytes_per_frame, host.total_paper_bytes  the same of the total
  host.seconds.<n>              the job's wall time
On a CPU the devices' buffers (activations, parameters) are host memory too.
This part is not in the default set (it renders and trains for minutes): name it.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import threading
import time

from experiments.benchmarks import cli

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


def peak_rss(cmd: list[str], cwd: str, env: dict) -> dict:
  """Run ``cmd``: the peaks of its process tree's anonymous and total resident memory, of
  the process's own RSS (``wait4``), and its seconds.

  Raises:
    RuntimeError: the command failed (its last output lines in the message).
  """
  start = time.perf_counter()
  log = tempfile.TemporaryFile(mode="w+")
  proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
  peak, done = {"anon": 0, "total": 0}, threading.Event()

  def sample():
    while not done.is_set():
      anon, file = _tree_rss(proc.pid)
      peak["anon"] = max(peak["anon"], anon)
      peak["total"] = max(peak["total"], anon + file)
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
  return {"anon": peak["anon"], "total": peak["total"], "main": usage.ru_maxrss * 1024,
          "seconds": time.perf_counter() - start}


def run(quick: bool = False) -> dict:
  counts = QUICK_TRAJECTORIES if quick else TRAJECTORIES
  root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  env = {**os.environ, "PYTHONPATH": os.pathsep.join(
      [root] + [p for p in [os.environ.get("PYTHONPATH")] if p])}
  out: dict = {"host.size": SIZE}
  with tempfile.TemporaryDirectory() as tmp:
    for n in counts:
      data, run_dir = os.path.join(tmp, f"data{n}"), os.path.join(tmp, f"run{n}")
      subprocess.run([sys.executable, "-m", "experiments.generate", "--out", data,
                      "--trajectories", str(n), "--size", SIZE, "--no-progress"],
                     cwd=tmp, env=env, check=True, capture_output=True)
      got = peak_rss(
          [sys.executable, "-m", "experiments.train", "--data", data, "--out", run_dir,
           *TRAIN_FLAGS], tmp, env)
      out[f"host.peak_rss_bytes.{n}"] = got["anon"]
      out[f"host.peak_total_rss_bytes.{n}"] = got["total"]
      out[f"host.peak_main_rss_bytes.{n}"] = got["main"]
      out[f"host.frames.{n}"] = n * T
      out[f"host.seconds.{n}"] = round(got["seconds"], 1)
  a, b = counts
  for name, key in (("", "peak_rss_bytes"), ("total_", "peak_total_rss_bytes")):
    slope = (out[f"host.{key}.{b}"] - out[f"host.{key}.{a}"]) / ((b - a) * T)
    out[f"host.{name}bytes_per_frame"] = slope
    out[f"host.{name}paper_bytes"] = out[f"host.{key}.{a}"] + slope * (PAPER_FRAMES - a * T)
  out["host.train_flags"] = " ".join(TRAIN_FLAGS)
  return out


def main(argv=None) -> int:
  return cli(run, "host_memory", argv, f"{QUICK_TRAJECTORIES} trajectories instead of "
             f"{TRAJECTORIES}")


if __name__ == "__main__":
  sys.exit(main())
