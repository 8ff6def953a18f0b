"""``python -m experiments.sweep --run RUN --c 0.5,1,2 --lam 0,0.3,1 --K 16,64
[--scenarios N] [--env E] [--method tsmcts] [--search tuned|paper] [...]
[--coordinator HOST:PORT --num-processes N --process-id I] --out FILE.json``:
batched planning sweeps.

Every (K, c, λ) setting tidies the same scenarios, all settings × scenarios as one batch
of episodes: one search call per planning step, K, c and λ per tree (each K's episodes
are those of a sweep of that K alone), its trees sharded over every device and, with
``--coordinator --num-processes --process-id``, every process's (process 0 writes). The
other search settings are ``--search``'s (default ``tuned``) with the same single flags as
``experiments.evaluate``. Writes FILE.json (success and tidiness per setting, the resolved
setting and the command's provenance) and one heatmap per K, ``FILE_K<K>.png``. Bad input
is one line on stderr and exit status 2; nothing is written.
"""

from __future__ import annotations

import argparse
import json
import sys

from experiments import flags
from tsjax import config as config_lib
from tsjax import names
from tsjax.eval import options, report
from tsjax.eval.errors import EvaluationError
from tsjax.provenance import provenance


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.sweep",
                              description=__doc__.split("\n\n")[0])
  flags.add_common(p)
  p.add_argument("--c", default="0.5,1,2", help="UCT exploration constants (Eq. 8)")
  p.add_argument("--lam", default="0,0.3,1", help="λ values, the rollout's weight (Eq. 9)")
  p.add_argument("--K", default="16,64", help="simulations per search")
  p.add_argument("--scenarios", type=int, default=1, help="scenarios per environment")
  p.add_argument("--env", default="all",
                 help="all or a comma-separated list of " + ",".join(names.ENVIRONMENTS))
  p.add_argument("--method", default="tsmcts",
                 help="a method that searches: " + ", ".join(names.SEARCH_METHODS))
  flags.add_search_flags(p, skip=("--c", "--lam", "--K"))
  flags.add_distributed(p)
  p.add_argument("--out", required=True)
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  try:
    plan = flags.plan_from_args(args)
    cs = options.parse_floats(args.c, "c")
    lams = options.parse_floats(args.lam, "lam")
    ks = options.parse_ints(args.K, "K", minimum=2)
  except (config_lib.ConfigError, EvaluationError) as e:
    print(f"sweep: {e}", file=sys.stderr)
    return 2
  if not flags.joined(args, "sweep"):
    return 2
  # JAX loads here, once the flags are checked (--help needs none).
  flags.start_compile_cache(args)
  from tsjax import parallel  # pylint: disable=import-outside-toplevel
  from tsjax.eval import closed_loop, plots, sweep  # pylint: disable=import-outside-toplevel
  try:
    res = sweep.sweep_run(args.run, cs, lams, ks, envs=args.env, scenarios=args.scenarios,
                          method=args.method, max_steps=args.max_steps,
                          executor=args.executor, seed=args.seed, progress=True, plan=plan)
  except closed_loop.input_errors() as e:
    print(f"sweep: {e}", file=sys.stderr)
    return 2
  if not parallel.is_main():
    return 0
  res["provenance"] = provenance(res["config"], argv, module="experiments.sweep")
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
