"""The main job: ``python -m experiments.train [--data DIR] [--out RUN] [--preset P] [--seed S]
[--set KEY=VALUE ...] [--resume]``.

With no arguments: the quick preset, the dataset ``data/quick`` (generated if missing or
unfinished) and the run folder ``runs/quick``. Stages, each resumable (a rerun continues an
unfinished run where it stopped; a finished run is refused unless ``--resume`` or another
``--out`` is given)::

  data -> scorer -> scorer_binary -> judge -> policy -> evaluation

The stages are ``tsjax.stages``'s (``policy`` trains the tidying policy, ``evaluation`` a
short closed-loop run of every method with the tuned search unless the config's
``evaluation`` is 0, as in the tiny preset). ``--set KEY=VALUE`` sets one field of the
preset's typed config by its dotted key; an unknown key or a wrong type is a one-line error
naming it, exit status 2.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from experiments import flags
from tsjax import config as config_lib
from tsjax import run as run_lib
from tsjax import scorer
from tsjax.data import schema
from tsjax.nn import checkpoint
from tsjax.stages import Context, check_dataset, run_stages, summary

_ERRORS = (schema.DatasetError, run_lib.RunError, config_lib.ConfigError,
           checkpoint.CheckpointError, scorer.TrainingDiverged, config_lib.PolicyError)


class _Parser(argparse.ArgumentParser):
  def error(self, message):  # one line, exit 2
    self.exit(2, f"{self.prog}: error: {message}\n")


def parse_args(argv=None) -> argparse.Namespace:
  p = _Parser(prog="experiments.train", description=__doc__.splitlines()[0])
  p.add_argument("--preset", default="quick", choices=config_lib.PRESETS)
  p.add_argument("--data", default=None,
                 help="an existing dataset folder (default data/PRESET, made if missing)")
  p.add_argument("--out", default=None, help="run folder (default runs/PRESET)")
  p.add_argument("--seed", type=int, default=None, help="training seed (default: preset's)")
  p.add_argument("--resume", action="store_true",
                 help="reopen a finished run (its missing stages run)")
  p.add_argument("--no-progress", action="store_true", help="no progress bars")
  flags.add_compile_cache(p)
  p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", dest="overrides",
                 help="set one field of the preset's config by its dotted key, the value as "
                      "JSON where it is JSON (repeatable; e.g. --set scorer.width=8 --set "
                      "policy.steps=20 --set evaluation=0)")
  return p.parse_args(argv)


def configure(args: argparse.Namespace) -> config_lib.TrainConfig:
  """The preset's config with ``--seed`` and every ``--set KEY=VALUE`` applied in order.

  Raises:
    ConfigError, PolicyError: a malformed assignment, an unknown key or a bad value.
  """
  config = config_lib.preset(args.preset)
  if args.seed is not None:
    config = config_lib.with_seed(config, args.seed)
  assignments = [config_lib.parse_assignment(text) for text in args.overrides]
  return config_lib.override(config, assignments,
                             {"policy": config_lib.policy_preset(config.preset)})


def comparable(stored: dict, config: config_lib.TrainConfig) -> dict:
  """A run folder's stored config in the form ``open_run`` compares with ``config``: typed
  (a key it lacks takes its default) and with ``config``'s ``data.workers``, which changes
  none of the dataset's bytes (so a run resumes on a machine of other cores)."""
  old = config_lib.from_dict(stored)
  data = dataclasses.replace(old.data, workers=config.data.workers)
  return config_lib.to_dict(dataclasses.replace(old, data=data))


def main(argv=None) -> int:
  args = parse_args(argv)
  try:
    config = configure(args)
  except (config_lib.ConfigError, config_lib.PolicyError) as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 2
  flags.start_compile_cache(args)
  try:
    data_dir = args.data or os.path.join("data", args.preset)
    run_dir = args.out or os.path.join("runs", args.preset)
    if args.data is not None:
      check_dataset(args.data, config)  # before anything is written
    metrics = run_lib.open_run(
        run_dir, config_lib.to_dict(config), resume=args.resume,
        normalize=lambda d: comparable(d, config))
    metrics.update(preset=config.preset, config=config_lib.to_dict(config))
    ctx = Context(config, data_dir, run_dir, make_data=args.data is None,
                  progress=not args.no_progress)
    metrics = run_stages(ctx, metrics)
  except _ERRORS as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 1
  except KeyboardInterrupt:
    print("experiments.train: interrupted; rerun the same command to resume",
          file=sys.stderr)
    return 130
  print(summary(metrics))
  print(f"run folder: {run_dir} (metrics.json, scorer_pr.png, scorer_by_t.png)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
