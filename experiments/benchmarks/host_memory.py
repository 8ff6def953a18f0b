"""Host memory of the main job against the dataset's size (``bench --only host``).

Makes two 360×480 datasets (``TRAJECTORIES`` trajectories, PyBullet) and runs on each the
paper preset with small networks and few steps (``TRAIN_FLAGS``), in a fresh process,
sampling the resident memory of its whole process tree (the job and its generation and
perception workers) every ``PERIOD_S``. The slope between the two runs is what one more
frame costs the host; the paper's dataset (``PAPER_FRAMES``) then needs the intercept plus
slope × frames.

Keys:
  host.peak_rss_bytes.<n>       the tree's peak RSS (the processes' sum; pages they share
                                are counted in each) on n trajectories
  host.peak_main_rss_bytes.<n>  the job's own process alone (``wait4``'s ``ru_maxrss``)
  host.frames.<n>               frames of that dataset (n × T)
  host.bytes_per_frame          slope of host.peak_rss_bytes over frames
  host.paper_bytes              intercept + slope × PAPER_FRAMES
  host.seconds.<n>              the job's wall time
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


def _tree_rss(pid: int) -> int:
  """Resident bytes of ``pid`` and all its descendants (Linux ``/proc``)."""
  children: dict[int, list[int]] = {}
  rss: dict[int, int] = {}
  for name in os.listdir("/proc"):
    if not name.isdigit():
      continue
    try:
      with open(f"/proc/{name}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    except OSError:
      continue
    p, ppid = int(name), int(fields[1])
    children.setdefault(ppid, []).append(p)
    rss[p] = int(fields[21]) * os.sysconf("SC_PAGE_SIZE")
  total, todo = 0, [pid]
  while todo:
    p = todo.pop()
    total += rss.get(p, 0)
    todo.extend(children.get(p, []))
  return total


def peak_rss(cmd: list[str], cwd: str, env: dict) -> tuple[int, int, float]:
  """Run ``cmd``; (peak RSS of its process tree, peak RSS of the process itself, seconds).

  Raises:
    RuntimeError: the command failed (its last output lines in the message).
  """
  start = time.perf_counter()
  log = tempfile.TemporaryFile(mode="w+")
  proc = subprocess.Popen(cmd, cwd=cwd, env=env, stdout=log, stderr=subprocess.STDOUT)
  peak, done = [0], threading.Event()

  def sample():
    while not done.is_set():
      peak[0] = max(peak[0], _tree_rss(proc.pid))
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
  return peak[0], usage.ru_maxrss * 1024, time.perf_counter() - start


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
      tree, main, seconds = peak_rss(
          [sys.executable, "-m", "experiments.train", "--data", data, "--out", run_dir,
           *TRAIN_FLAGS], tmp, env)
      out[f"host.peak_rss_bytes.{n}"] = tree
      out[f"host.peak_main_rss_bytes.{n}"] = main
      out[f"host.frames.{n}"] = n * T
      out[f"host.seconds.{n}"] = round(seconds, 1)
  a, b = counts
  slope = (out[f"host.peak_rss_bytes.{b}"] - out[f"host.peak_rss_bytes.{a}"]) / ((b - a) * T)
  intercept = out[f"host.peak_rss_bytes.{a}"] - slope * a * T
  out["host.bytes_per_frame"] = slope
  out["host.paper_bytes"] = intercept + slope * PAPER_FRAMES
  out["host.train_flags"] = " ".join(TRAIN_FLAGS)
  return out


def main(argv=None) -> int:
  return cli(run, "host_memory", argv, f"{QUICK_TRAJECTORIES} trajectories instead of "
             f"{TRAJECTORIES}")


if __name__ == "__main__":
  sys.exit(main())
