"""``python -m experiments.sweep --run RUN --c 0.5,1,2 --lam 0,0.3,1 --K 16,64
[--scenarios N] [--env E] [--method tsmcts] [--stop-xi X] [--root-samples S]
[--clearance PX] [--final-move visits|value|max] [--depth-axis] --out FILE.json``: batched
planning sweeps.

For each K, every (c, λ) setting tidies the same scenarios, all settings × scenarios as
one batch of episodes: one vmapped search call per planning step, c and λ per tree.
Writes FILE.json (success and tidiness per setting) and one heatmap per K,
``FILE_K<K>.png`` (success rate and tidiness over c × λ). Bad input is one line on
stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys

from tsjax import names
from tsjax.eval import options, report


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.sweep",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--run", required=True, help="run folder of experiments.train")
  p.add_argument("--c", default="0.5,1,2", help="UCT exploration constants")
  p.add_argument("--lam", default="0,0.3,1", help="λ values (weight of the rollout)")
  p.add_argument("--K", default="16,64", help="simulations per search")
  p.add_argument("--scenarios", type=int, default=1, help="scenarios per environment")
  p.add_argument("--env", default="all")
  p.add_argument("--method", default="tsmcts")
  p.add_argument("--max-steps", type=int, default=names.MAX_STEPS)
  p.add_argument("--executor", default="teleport", choices=names.EXECUTORS)
  p.add_argument("--stop-xi", type=float, default=None,
                 help="stop an episode once its scorer gives this (default: xi = 0.85)")
  p.add_argument("--root-samples", type=int, default=0,
                 help="prior draws scored at each search's root (default 0: off)")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--clearance", type=int, default=0,
                 help="pixels every placement keeps free (as experiments.evaluate; default 0)")
  p.add_argument("--final-move", default="visits", choices=names.FINAL_MOVES,
                 help="the move played from each searched tree (as experiments.evaluate)")
  p.add_argument("--depth-axis", action="store_true",
                 help="rotation axes from the objects' footprints (as experiments.evaluate)")
  p.add_argument("--out", required=True)
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  # JAX loads here, once argparse has checked the flags (--help needs none).
  from tsjax.eval import closed_loop, plots, sweep  # pylint: disable=import-outside-toplevel
  try:
    cs = options.parse_floats(args.c, "c")
    lams = options.parse_floats(args.lam, "lam")
    ks = options.parse_ints(args.K, "K", minimum=2)
    res = sweep.sweep_run(args.run, cs, lams, ks, envs=args.env, scenarios=args.scenarios,
                          method=args.method, max_steps=args.max_steps,
                          executor=args.executor, seed=args.seed, progress=True,
                          stop_xi=args.stop_xi, root_samples=args.root_samples,
                          clearance=args.clearance, final_move=args.final_move,
                          depth_axis=args.depth_axis)
  except closed_loop.input_errors() as e:
    print(f"sweep: {e}", file=sys.stderr)
    return 2
  report.write_atomic(args.out, json.dumps(res, indent=1) + "\n")
  pngs = plots.plot_sweep(res, args.out)
  print(f"{'K':>4} {'c':>6} {'lam':>5} {'success':>8} {'tidiness':>8}")
  for r in res["settings"]:
    tid = "–" if r["tidiness"] is None else f"{r['tidiness']:.3f}"
    print(f"{r['K']:>4} {r['c']:>6g} {r['lam']:>5g} {100 * r['success_rate']:>7.1f}% {tid:>8}")
  for note in res["notes"]:
    print(f"note: {note}")
  print(f"wrote {args.out} and {', '.join(pngs)}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
