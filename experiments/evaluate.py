"""``python -m experiments.evaluate --run RUN [--env all|coffee,...] [--scenarios N]
[--scenes FILE] [--methods tsmcts,...] [--K K] [--W W] [--executor teleport|panda|mujoco]
[--final-move visits|value|max] [--c C] [--lam L] [--depth-axis] [--seed S] --out FILE.json``:
closed-loop tidying episodes, the paper's Table II (§VI-B).

Writes the results JSON of DESIGN.md to FILE.json and its Markdown table to FILE.md (both
atomically, only once every episode is done) and prints the table. Bad input (an unknown
method or environment, a bad scene file, a folder that is not a run) is one line on
stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import sys

from tsjax import names
from tsjax.eval import options, report


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.evaluate",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--run", required=True, help="run folder of experiments.train")
  p.add_argument("--env", default="all",
                 help="all or a comma-separated list of " + ",".join(names.ENVIRONMENTS))
  p.add_argument("--scenarios", type=int, default=options.DEFAULT_SCENARIOS,
                 help="sampled scenarios per environment (default %(default)s)")
  p.add_argument("--scenes", default=None,
                 help="a scene-spec JSON file to run instead of sampled scenarios")
  p.add_argument("--methods", default="all",
                 help="all or a comma-separated list of " + ",".join(names.METHODS))
  p.add_argument("--K", type=int, default=options.DEFAULT_SIMULATIONS,
                 help="simulations per search (default %(default)s)")
  p.add_argument("--W", type=int, default=1,
                 help="leaves per tree per search step, with a virtual loss (default 1; "
                      "must divide K): W times the images per network call")
  p.add_argument("--batch", type=int, default=options.DEFAULT_BATCH,
                 help="rows of the batched search: episodes planned together, a finished "
                      "one's row taken by the next (default %(default)s)")
  p.add_argument("--max-steps", type=int, default=names.MAX_STEPS)
  p.add_argument("--executor", default="teleport", choices=names.EXECUTORS,
                 help="teleport (exact placement) or panda (PyBullet arm with physics)")
  p.add_argument("--fallback", default=None, choices=("teleport",),
                 help="with an arm: teleport the objects it finds no grasp for, neither "
                      "by the fingers nor by the suction cup at their tips")
  p.add_argument("--clearance", type=int, default=0,
                 help="pixels every placement keeps free from other objects and the "
                      "workspace's edge (default 0, the paper's mask-level rule; 1 covers "
                      "the pixel grid's 6 mm, 2 leaves room for the arm's fingers)")
  p.add_argument("--stop-xi", type=float, default=None,
                 help="stop an episode once its scorer gives this (default: xi = 0.85, "
                      "the paper); success is still score >= xi")
  p.add_argument("--root-samples", type=int, default=0,
                 help="widen each search's root: draw this many prior candidates, keep "
                      "the C whose successors the scorer rates best (default 0: off, the "
                      "paper)")
  p.add_argument("--pessimism", type=float, default=0.0,
                 help="score states by the planner's ensemble mean less this many standard "
                      "deviations of its members (default 0: the mean); 1 with two "
                      "members is the lower score")
  p.add_argument("--no-place-check", dest="place_check", action="store_false",
                 help="arms: take the first grasp even if the hand comes down on another "
                      "object at the place (the ablation of lowlevel.PlannerConfig.place_check)")
  p.add_argument("--no-grasp-retry", dest="grasp_retry", action="store_false",
                 help="arms: plan a grasp that missed an object again for it (the ablation "
                      "of AgentConfig.grasp_retry)")
  p.add_argument("--no-noop", dest="allow_noop", action="store_false",
                 help="the searches may not play a move that leaves its object where it is "
                      "(same cell and rotation bin)")
  p.add_argument("--final-move", default="visits", choices=names.FINAL_MOVES,
                 help="the move played from each searched tree: visits (the paper: the "
                      "most visited root candidate), value (best mean value) or max (the "
                      "first move towards the best state the tree holds)")
  p.add_argument("--c", type=float, default=1.0, help="UCT exploration constant (Eq. 6)")
  p.add_argument("--lam", type=float, default=0.3,
                 help="λ, weight of the rollout outcome in a leaf's value (Eq. 7)")
  p.add_argument("--depth-axis", action="store_true",
                 help="each object's rotation axis is the ellipse of its footprint (its mask "
                      "back-projected with depth), for the patches and the arm alike: no "
                      "perspective skew of tall objects (default: the mask's ellipse)")
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--out", required=True, help="results JSON; the table goes to FILE.md")
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  # JAX loads here, once argparse has checked the flags (--help needs none).
  from tsjax.eval import closed_loop  # pylint: disable=import-outside-toplevel
  try:
    res = closed_loop.evaluate_run(
        args.run, envs=args.env, scenarios=args.scenarios, scenes_file=args.scenes,
        methods=args.methods, simulations=args.K, batch=args.batch,
        max_steps=args.max_steps, executor=args.executor, seed=args.seed, progress=True,
        stop_xi=args.stop_xi, fallback=args.fallback, clearance=args.clearance,
        root_samples=args.root_samples, pessimism=args.pessimism,
        place_check=args.place_check, grasp_retry=args.grasp_retry,
        leaves_per_step=args.W, allow_noop=args.allow_noop, final_move=args.final_move,
        c=args.c, lam=args.lam, depth_axis=args.depth_axis)
  except closed_loop.input_errors() as e:  # SpecError, EvaluationError, RunError, ...
    print(f"evaluate: {e}", file=sys.stderr)
    return 2
  table = report.write_results(args.out, res)
  print(table, end="")
  for note in res.get("notes", []):
    print(f"note: {note}")
  print(f"wrote {args.out} and {report.markdown_path(args.out)}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
