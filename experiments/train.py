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

Many devices and hosts: every network trains data-parallel over all devices
(``tsjax.parallel.mesh``; the global batches are the preset's, and one that does not
divide over the devices is refused, exit status 2), and an ensemble's members train side
by side, each on its share of them (``tsjax.parallel.lanes``); on a CPU the cores are split
into devices for that (``--set cpu_devices=N``; default one per core, at most the
ensemble's size). ``--coordinator HOST:PORT
--num-processes N --process-id I`` joins N processes (the same command on each; a SLURM
or Open MPI launch is detected without them); each reads its rows of every batch and
process 0 alone writes. With N > 1 the dataset must exist (``--data``, made by
``experiments.generate``), the data and run folders must be one shared file system, and
the closing evaluation is skipped (run ``experiments.evaluate --run RUN`` afterwards). A
run killed on any process resumes when the same commands are rerun on all of them.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys

from experiments import flags
from tsjax import config as config_lib
from tsjax import cores, parallel
from tsjax import run as run_lib
from tsjax import scorer
from tsjax.data import schema
from tsjax.nn import checkpoint
from tsjax.stages import Context, check_dataset, evaluation_skipped, run_stages, summary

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
  flags.add_distributed(p)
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


def check_layout(config: config_lib.TrainConfig, mesh, data_given: bool) -> str:
  """The start-up line naming the mesh and each global batch's share per device.

  Raises:
    ParallelError: a global batch does not divide over the mesh's devices, or several
      processes would have to make the dataset.
  """
  policy = config.policy or config_lib.policy_preset(config.preset)
  scorer_share = parallel.per_device(config.scorer.batch, mesh, "scorer.batch")
  policy_share = parallel.per_device(policy.batch, mesh, "policy.batch")
  processes = parallel.record(mesh)["processes"]
  if processes > 1 and not data_given:
    raise parallel.ParallelError(f"{processes} processes train on an existing dataset: "
                                 "make it with python -m experiments.generate, then pass "
                                 "--data DIR")
  split = (f"; ensembles side by side on {parallel.devices(parallel.ensemble_mesh())} CPU "
           "devices" if parallel.cpu_split() else "")
  return (f"experiments.train: preset {config.preset} on {parallel.describe(mesh)}; batches "
          f"scorer {config.scorer.batch} ({scorer_share} per device), policy "
          f"{policy.batch} ({policy_share} per device){split}")


def _open(run_dir: str, config: config_lib.TrainConfig, resume: bool) -> dict:
  """``run_lib.open_run`` on every process: each checks the folder first (all see it
  unwritten, so all refuse alike), then process 0 creates what a new run needs."""
  opened = lambda write: run_lib.open_run(run_dir, config_lib.to_dict(config), resume=resume,
                                          normalize=lambda d: comparable(d, config),
                                          write=write)
  metrics = opened(False)
  parallel.barrier("run folder checked")
  if parallel.is_main():
    metrics = opened(True)
  parallel.barrier("run folder opened")
  return metrics


def main(argv=None) -> int:
  args = parse_args(argv)
  try:
    config = configure(args)
  except (config_lib.ConfigError, config_lib.PolicyError) as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 2
  try:
    parallel.split_cpu(config.split_cpu_into(cores.local_cores()))  # before JAX starts
    flags.start_distributed(args)
    mesh = parallel.mesh()
    layout = check_layout(config, mesh, args.data is not None)
  except parallel.ParallelError as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 2
  flags.start_compile_cache(args)
  main_process = parallel.is_main()
  try:
    data_dir = args.data or os.path.join("data", args.preset)
    run_dir = args.out or os.path.join("runs", args.preset)
    if args.data is not None:
      check_dataset(args.data, config)  # before anything is written
    metrics = _open(run_dir, config, args.resume)
    if main_process:
      print(layout, flush=True)
      if evaluation_skipped(config):
        print(f"experiments.train: the closing evaluation is skipped on "
              f"{parallel.describe(mesh)}; run python -m experiments.evaluate --run "
              f"{run_dir} once training has finished", flush=True)
    metrics.update(preset=config.preset, config=config_lib.to_dict(config))
    ctx = Context(config, data_dir, run_dir, make_data=args.data is None,
                  progress=not args.no_progress and main_process, mesh=mesh,
                  ensemble_mesh=parallel.ensemble_mesh())
    metrics = run_stages(ctx, metrics)
  except parallel.ParallelError as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 2
  except _ERRORS as e:
    print(f"experiments.train: error: {e}", file=sys.stderr)
    return 1
  except KeyboardInterrupt:
    print("experiments.train: interrupted; rerun the same command to resume",
          file=sys.stderr)
    return 130
  if main_process:
    print(summary(metrics))
    print(f"run folder: {run_dir} (metrics.json, scorer_pr.png, scorer_by_t.png)")
  return 0


if __name__ == "__main__":
  sys.exit(main())
