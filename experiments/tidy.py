"""``python -m experiments.tidy --run RUN --scene FILE.json --out DIR [--method tsmcts]
[--search tuned|paper] [--K K] ... [--executor teleport|panda|mujoco] [--seed S]``: tidy
one scene and save its frames (paper Fig. 8).

Writes into DIR: ``step_TT_observed.png`` and ``step_TT_predicted.png`` (scores in the
titles), ``episode.png`` (predicted over observed frames), ``episode.gif`` and
``episode.json``. Bad input (a bad scene file, a folder that is not a run) is one line
on stderr and exit status 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import sys

from experiments import flags
from tsjax import names


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.tidy",
                              description=__doc__.split("\n\n")[0])
  flags.add_common(p)
  p.add_argument("--scene", required=True, help="a scene-spec JSON file")
  p.add_argument("--index", type=int, default=0, help="which scene of the file")
  p.add_argument("--out", required=True, help="output folder")
  p.add_argument("--method", default="tsmcts", choices=names.METHODS)
  flags.add_search_flags(p)
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  plan = flags.checked_plan(args, "tidy")
  if plan is None:
    return 2
  # JAX loads here, once the flags are checked (--help needs none).
  flags.start_compile_cache(args)
  from tsjax.eval import closed_loop, plots  # pylint: disable=import-outside-toplevel
  try:
    episode, notes = closed_loop.tidy_scene(
        args.run, args.scene, method=args.method, plan=plan, max_steps=args.max_steps,
        executor=args.executor, seed=args.seed, index=args.index)
  except closed_loop.input_errors() as e:
    print(f"tidy: {e}", file=sys.stderr)
    return 2
  written = plots.save_episode(episode, args.out, args.method)
  for t, f in enumerate(episode.frames):
    move = "" if f.action is None else f"  -> move {f.action}, predicted ψ={f.predicted_score:.3f}"
    print(f"step {t}: ψ={f.observed_score:.3f} judge={f.judge_score:.3f}{move}")
  outcome = "success" if episode.success else f"failure ({episode.failure or 'not tidy'})"
  print(f"{episode.name}: {outcome} after {episode.steps} steps")
  for note in notes:
    print(f"note: {note}")
  print(f"wrote {len(written)} files to {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
