"""``python -m experiments.photo_check --run RUN [--env all] [--scenarios N] [--seed S]
[--renderer mujoco|pybullet] [--shift X,Y,Z] [--roll DEG] [--scale S] [--search tuned] ...
--out FILE.json``: planning from photographs taken by another camera.

Sampled scenarios (N per environment) are photographed by ``--renderer`` through the
training camera moved by ``--shift`` metres, turned ``--roll`` degrees about its axis and
with ``--scale`` times its pixels (default: MuJoCo, 2 cm, 3°, twice the pixels), written as
photograph folders, read back and planned one move each as ``experiments.plan`` plans a
photograph (``tsjax.eval.photos``). Writes FILE.json: per scene the planner's score of the
photograph, the first move's predicted score, whether it raised the score and whether its
target lies on the table, and the rates. Bad input is one line on stderr and exit status 2;
nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys

from experiments import flags
from tsjax import names
from tsjax.eval import report
from tsjax.eval.errors import EvaluationError
from tsjax.provenance import provenance


def _triple(text: str) -> tuple[float, float, float]:
  try:
    x, y, z = (float(v) for v in text.split(","))
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected X,Y,Z in metres, got {text!r}") from None
  return x, y, z


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.photo_check",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--run", required=True, help="run folder of experiments.train")
  p.add_argument("--env", default="all",
                 help="all or a comma-separated list of " + ",".join(names.ENVIRONMENTS))
  p.add_argument("--scenarios", type=int, default=4, help="per environment (default 4)")
  p.add_argument("--seed", type=int, default=0, help="scenarios and search keys")
  p.add_argument("--method", default="tsmcts", choices=names.METHODS)
  p.add_argument("--renderer", default="mujoco", choices=("pybullet", "mujoco"))
  p.add_argument("--shift", type=_triple, default=(0.02, 0.0, 0.0),
                 help="camera shift in the table frame, metres (default 0.02,0,0)")
  p.add_argument("--roll", type=float, default=3.0, help="turn about the optical axis, degrees")
  p.add_argument("--scale", type=float, default=2.0, help="times the training camera's pixels")
  flags.add_search_flags(p)
  flags.add_compile_cache(p)
  p.add_argument("--out", required=True, help="results JSON")
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  plan = flags.checked_plan(args, "photo_check")
  if plan is None:
    return 2
  flags.start_compile_cache(args)
  from tsjax import camera, perception, photo  # pylint: disable=import-outside-toplevel
  from tsjax.eval import closed_loop, photos  # pylint: disable=import-outside-toplevel
  try:
    res = photos.moved_camera_check(
        args.run, envs=args.env, scenarios=args.scenarios, seed=args.seed, plan=plan,
        method=args.method, renderer=args.renderer, shift=args.shift, roll_deg=args.roll,
        scale=args.scale)
  except (EvaluationError, photo.PhotoError, camera.CameraError, perception.ObservationError,
          *closed_loop.input_errors()) as e:
    print(f"photo_check: {e}", file=sys.stderr)
    return 2
  res["provenance"] = provenance(res["config"], argv, module="experiments.photo_check")
  report.write_atomic(args.out, json.dumps(res, indent=1) + "\n")
  n = len(res["scenes"])
  lo, hi = res["raised_ci"]
  print(f"first move raised the score on {sum(r['raised'] for r in res['scenes'])}/{n} "
        f"photographs ({100 * res['raised_rate']:.1f} %, 95 % CI {100 * lo:.1f}–{100 * hi:.1f} %); "
        f"targets on the table {sum(r['on_table'] for r in res['scenes'])}/{n}")
  for note in res["notes"]:
    print(f"note: {note}")
  print(f"wrote {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
