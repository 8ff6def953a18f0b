"""Write a TTU-style dataset (paper §III): ``python -m experiments.generate --out DIR``.

  --env all|coffee|dining|office|bathroom   (all: the four environments in turn by index)
  --trajectories N (800)   --renderer pybullet|mujoco   --seed S (0)   --workers K (1)
  --size 96x128            --shard-size n (32)          --preview (writes DIR/preview.png)

A folder that already holds the same dataset, partly or wholly, is finished, not redone.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

from tsjax import names
from tsjax.data import preview, ttu


class _Parser(argparse.ArgumentParser):
  def error(self, message):  # one line, exit 2
    self.exit(2, f"{self.prog}: error: {message}\n")


def _size(text: str) -> tuple[int, int]:
  try:
    h, w = (int(v) for v in text.lower().split("x"))
  except ValueError:
    raise argparse.ArgumentTypeError(f"size must look like 96x128, got {text!r}") from None
  return h, w


def parse_args(argv=None) -> argparse.Namespace:
  p = _Parser(prog="experiments.generate", description=__doc__.splitlines()[0])
  p.add_argument("--out", required=True, help="dataset folder")
  p.add_argument("--env", default="all", choices=("all",) + names.BASE_ENVIRONMENTS)
  p.add_argument("--trajectories", type=int, default=ttu.DEFAULT_TRAJECTORIES)
  p.add_argument("--renderer", default="pybullet", choices=ttu.RENDERERS)
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--workers", type=int, default=1)
  p.add_argument("--size", type=_size, default=(96, 128), help="HxW, 3:4 (default 96x128)")
  p.add_argument("--shard-size", type=int, default=ttu.DEFAULT_SHARD_SIZE)
  p.add_argument("--preview", action="store_true", help="also write DIR/preview.png")
  p.add_argument("--no-progress", action="store_true", help="no progress bar")
  return p.parse_args(argv)


def main(argv=None) -> int:
  args = parse_args(argv)
  t0 = time.perf_counter()
  try:
    m = ttu.generate(args.out, env=args.env, trajectories=args.trajectories,
                     renderer=args.renderer, seed=args.seed, size=args.size,
                     workers=args.workers, shard_size=args.shard_size,
                     progress=not args.no_progress)
    if args.preview:
      preview.preview(args.out, os.path.join(args.out, "preview.png"))
  except ValueError as e:  # DatasetError and the kit's / renderer's bad-input errors
    print(f"experiments.generate: error: {e}", file=sys.stderr)
    return 1
  except KeyboardInterrupt:
    print(f"experiments.generate: interrupted; the whole shards in {args.out} are kept, "
          f"rerun the same command to finish", file=sys.stderr)
    return 130
  seconds = time.perf_counter() - t0
  n = m["settings"]["trajectories"]
  frames = n * m["T"]
  counts = m.get("counts", {})
  per_env = ", ".join(f"{e} {sum(c.values())}" for e, c in counts.items() if sum(c.values()))
  val = sum(c.get("val", 0) for c in counts.values())
  print(f"wrote {n} trajectories ({frames} frames, {val} val) to {args.out} in "
        f"{seconds:.1f} s [{per_env}]")
  return 0


if __name__ == "__main__":
  sys.exit(main())
