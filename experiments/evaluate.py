"""``python -m experiments.evaluate --run RUN [--env all|coffee,...] [--scenarios N]
[--scenes FILE] [--methods tsmcts,...] [--search tuned|paper] [--K K] ...
[--observer pybullet|mujoco] [--coordinator HOST:PORT --num-processes N --process-id I]
--out FILE.json``: closed-loop tidying episodes, the paper's Table II (§VI-B).

Every search method plans with ``--search`` (default ``tuned``, the best measured setting;
``paper`` the paper's); each single search flag overrides one field of the preset, and the
results JSON records the resolved setting and the command's provenance. ``--observer mujoco``
observes every state through MuJoCo renders while the judge grades the states rendered the
way the run's networks learned (PyBullet for the presets), so it measures the table, not the
renderer; the results' config records both. Each planning call's trees are sharded over
every device (``tsjax.parallel``); with ``--coordinator --num-processes --process-id``
(``jax.distributed``) over every process's devices, each process simulating every episode,
and process 0 alone shows progress and writes: the same results as one process. The
results record ``"parallel": {"devices", "processes"}``. Writes FILE.json
and its Markdown table FILE.md (both atomically, only once every episode is done) and
prints the table. Bad input (an unknown method or environment, a bad scene file, a folder
that is not a run, a search setting that cannot run) is one line on stderr and exit
status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import sys

from experiments import flags
from tsjax import names
from tsjax.eval import options, report
from tsjax.provenance import provenance


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.evaluate",
                              description=__doc__.split("\n\n")[0])
  flags.add_common(p)
  p.add_argument("--env", default="all",
                 help="all or a comma-separated list of " + ",".join(names.ENVIRONMENTS))
  p.add_argument("--scenarios", type=int, default=options.DEFAULT_SCENARIOS,
                 help="sampled scenarios per environment (default %(default)s)")
  p.add_argument("--scenes", default=None,
                 help="a scene-spec JSON file to run instead of sampled scenarios")
  p.add_argument("--methods", default="all",
                 help="all or a comma-separated list of " + ",".join(names.METHODS))
  p.add_argument("--batch", type=int, default=options.DEFAULT_BATCH,
                 help="rows of the batched search: episodes planned together, a finished "
                      "one's row taken by the next (default %(default)s)")
  p.add_argument("--fallback", default=None, choices=("teleport",),
                 help="with an arm: teleport the objects it finds no grasp for")
  p.add_argument("--pessimism", type=float, default=0.0,
                 help="score states by the planner's ensemble mean less this many standard "
                      "deviations of its members (default 0: the mean)")
  p.add_argument("--no-place-check", dest="place_check", action="store_false",
                 help="arms: take the first grasp even if the hand comes down on another "
                      "object at the place")
  p.add_argument("--no-grasp-retry", dest="grasp_retry", action="store_false",
                 help="arms: plan a grasp that missed an object again for it")
  p.add_argument("--observer", default=None, choices=("pybullet", "mujoco"),
                 help="the renderer every state is observed through (default: the one the "
                      "run learned from); the judge grades through the learned one")
  flags.add_search_flags(p)
  flags.add_distributed(p)
  p.add_argument("--out", required=True, help="results JSON; the table goes to FILE.md")
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  plan = flags.checked_plan(args, "evaluate")
  if plan is None:
    return 2
  if not flags.joined(args, "evaluate"):
    return 2
  # JAX loads here, once the flags are checked (--help and bad flags need none).
  flags.start_compile_cache(args)
  from tsjax import parallel  # pylint: disable=import-outside-toplevel
  from tsjax.eval import closed_loop  # pylint: disable=import-outside-toplevel
  try:
    res = closed_loop.evaluate_run(
        args.run, envs=args.env, scenarios=args.scenarios, scenes_file=args.scenes,
        methods=args.methods, plan=plan, batch=args.batch, max_steps=args.max_steps,
        executor=args.executor, seed=args.seed, progress=True, fallback=args.fallback,
        pessimism=args.pessimism, place_check=args.place_check, grasp_retry=args.grasp_retry,
        observer=args.observer)
  except closed_loop.input_errors() as e:  # SpecError, EvaluationError, RunError, ...
    print(f"evaluate: {e}", file=sys.stderr)
    return 2
  if not parallel.is_main():
    return 0
  res["provenance"] = provenance(res["config"], argv, module="experiments.evaluate")
  table = report.write_results(args.out, res)
  print(table, end="")
  for note in res.get("notes", []):
    print(f"note: {note}")
  print(f"wrote {args.out} and {report.markdown_path(args.out)}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
