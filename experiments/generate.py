"""Write a TTU-style dataset (paper §III): ``python -m experiments.generate --out DIR``.

  --env all|coffee|dining|office|bathroom   (all: the four environments in turn by index)
  --trajectories N (800)   --renderer pybullet|mujoco   --seed S (0)   --size 96x128
  --workers K (every core this process may use)   --shard-size n (32)
  --part I/N               only part I of N (1-based) of the shards, e.g. one per host
  --merge DIR              merge the parts in DIR (folders of parts copied together)
  --preview                also write DIR/preview.png

A folder that already holds the same dataset, partly or wholly, is finished, not redone.
Parts (``--part 1/4`` .. ``--part 4/4``, the same other flags) may run at once in one shared
folder: the last to finish writes ``manifest.json``, the bytes one process writes.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from tsjax import names
from tsjax.data import generation, preview, ttu


class _Parser(argparse.ArgumentParser):
  def error(self, message):  # one line, exit 2
    self.exit(2, f"{self.prog}: error: {message}\n")


def _size(text: str) -> tuple[int, int]:
  try:
    h, w = (int(v) for v in text.lower().split("x"))
  except ValueError:
    raise argparse.ArgumentTypeError(f"size must look like 96x128, got {text!r}") from None
  return h, w


def _part(text: str) -> tuple[int, int]:
  """``"I/N"`` -> (I, N), part I of N, 1-based."""
  try:
    i, n = (int(v) for v in text.split("/"))
  except ValueError:
    raise argparse.ArgumentTypeError(f"part must look like I/N (e.g. 1/4), got {text!r}"
                                     ) from None
  if not 1 <= i <= n:
    raise argparse.ArgumentTypeError(f"part {text}: expected I/N with 1 <= I <= N "
                                     f"(parts are numbered from 1)")
  return i, n


def parse_args(argv=None) -> argparse.Namespace:
  p = _Parser(prog="experiments.generate", description=__doc__.splitlines()[0])
  p.add_argument("--out", default=None, help="dataset folder")
  p.add_argument("--env", default="all", choices=("all",) + names.BASE_ENVIRONMENTS)
  p.add_argument("--trajectories", type=int, default=ttu.DEFAULT_TRAJECTORIES)
  p.add_argument("--renderer", default="pybullet", choices=ttu.RENDERERS)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--workers", type=int, default=None,
                 help="rendering processes (default: every core this process may use)")
  p.add_argument("--size", type=_size, default=(96, 128), help="HxW, 3:4 (default 96x128)")
  p.add_argument("--shard-size", type=int, default=ttu.DEFAULT_SHARD_SIZE)
  p.add_argument("--part", type=_part, default=None, metavar="I/N",
                 help="make only part I of N (1-based) of the shards; the N parts, run with "
                      "the same other flags, make one dataset")
  p.add_argument("--merge", default=None, metavar="DIR",
                 help="write DIR/manifest.json from the parts in DIR (their folders copied "
                      "together); no other flag")
  p.add_argument("--preview", action="store_true", help="also write DIR/preview.png")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  args = p.parse_args(argv)
  if (args.out is None) == (args.merge is None):
    p.error("give --out DIR (to generate) or --merge DIR (to merge parts), not both")
  if args.merge is not None and args.part is not None:
    p.error("--merge takes no --part: it merges every part in DIR")
  return args


def _summary(m: dict, out: str, seconds: float) -> str:
  if "part" in m:  # a part, and other parts' shards are still missing
    i, n = m["part"]
    return (f"wrote part {i}/{n} ({len(m['shards'])} shards) to {out} in {seconds:.1f} s; "
            f"the last part to finish writes manifest.json")
  n = m["settings"]["trajectories"]
  frames = n * m["T"]
  counts = m.get("counts", {})
  per_env = ", ".join(f"{e} {sum(c.values())}" for e, c in counts.items() if sum(c.values()))
  val = sum(c.get("val", 0) for c in counts.values())
  return (f"wrote {n} trajectories ({frames} frames, {val} val) to {out} in "
          f"{seconds:.1f} s [{per_env}]")


def main(argv=None) -> int:
  args = parse_args(argv)
  t0 = time.perf_counter()
  out = args.out or args.merge
  try:
    if args.merge is not None:
      m = generation.merge(args.merge)
    else:
      m = generation.generate(args.out, env=args.env, trajectories=args.trajectories,
                              renderer=args.renderer, seed=args.seed, size=args.size,
                              workers=args.workers, shard_size=args.shard_size,
                              part=args.part, progress=not args.no_progress)
    if args.preview and "part" not in m:
      preview.preview(out, os.path.join(out, "preview.png"))
  except ValueError as e:  # DatasetError and the kit's / renderer's bad-input errors
    print(f"experiments.generate: error: {e}", file=sys.stderr)
    return 2
  except KeyboardInterrupt:
    print(f"experiments.generate: interrupted; the whole shards in {out} are kept, "
          f"rerun the same command to finish", file=sys.stderr)
    return 130
  print(_summary(m, out, time.perf_counter() - t0))
  return 0


if __name__ == "__main__":
  sys.exit(main())
