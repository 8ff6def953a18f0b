"""Command-line flags shared by the entry points, defined once.

``add_search_flags`` gives evaluate, sweep and tidy the same ``--search NAME`` (a named
preset, ``tuned`` by default) and the single flags that each override one field of it;
``plan_from_args`` resolves them into a ``tsjax.config.PlanConfig``; ``add_common`` adds
the closed-loop commands' other shared flags; ``add_compile_cache`` gives every command
that compiles ``--no-compile-cache``, and ``start_compile_cache`` applies it. No JAX is
imported here (``start_compile_cache`` loads it).
"""

from __future__ import annotations

import argparse
import math
import sys

from tsjax import config as config_lib
from tsjax import names
from tsjax.eval import options
from tsjax.eval.errors import EvaluationError

_UNSET = object()  # a single flag not given: the preset's value stands


def _none_or_float(text: str) -> float | None:
  return None if text.strip().lower() in ("none", "xi") else float(text)


# flag -> (dotted PlanConfig field, parser, help). Each overrides that one field.
SEARCH_FLAGS = {
    "--K": ("search.num_simulations", int, "simulations per search"),
    "--C": ("search.num_candidates", int, "candidate actions per node (C < K)"),
    "--W": ("search.leaves_per_step", int,
            "leaves per tree per search step, with a virtual loss (must divide K)"),
    "--root-samples": ("search.root_samples", int,
                       "prior draws scored at each search's root, the best C kept (0: off, "
                       "the paper)"),
    "--clearance": ("search.clearance", int,
                    "pixels every placement keeps free from other objects and the "
                    "workspace's edge (0: the paper's mask-level rule)"),
    "--final-move": ("search.final_move", str,
                     "the move played from each tree: visits (the paper: most visited), "
                     "value (best mean value) or max (first move towards the best state)"),
    "--rollout-steps": ("search.rollout_steps", int, "moves of each rollout (T_rollout)"),
    "--max-batch": ("search.max_batch", int,
                    "the most images one network call inside a search sees (0: no limit); "
                    "bounds the search's memory on an accelerator, the plans are the same"),
    "--c": ("c", float, "UCT exploration constant (Eq. 8)"),
    "--lam": ("lam", float, "λ, the weight of the rollout outcome in a leaf's value (Eq. 9)"),
    "--stop-xi": ("stop_xi", _none_or_float,
                  "stop an episode once its scorer gives this ('xi': at ξ = 0.85, the "
                  "paper); success is still score >= ξ"),
}
# --X / --no-X -> dotted boolean field
SWITCHES = {
    "noop": ("search.allow_noop", "the searches may play a move that leaves its object where "
                                  "it is (same cell and rotation bin)"),
    "depth-axis": ("depth_axis", "each object's rotation axis is its footprint's ellipse (its "
                                 "mask back-projected with depth), for the patches and the "
                                 "arm alike; else the mask's ellipse"),
    "hand-check": ("search.hand_check", "a move is valid only if its object has a feasible "
                                        "grasp where it stands and that grasp's fingers (or "
                                        "suction cup) at the target stay off the other "
                                        "objects' masks"),
}
PRESETS_DEFAULT = "the preset's"
# what a switch defaults to where that is not simply the preset's field
SWITCH_DEFAULTS = {"hand-check": "on when an arm carries out the moves (--executor "
                                 "panda|mujoco), else the preset's"}


def _dest(flag: str) -> str:
  return "plan_" + flag.lstrip("-").replace("-", "_")


def add_search_flags(p: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
  """``--search NAME`` and one flag per overridable field (``skip``: flags the command
  defines otherwise, e.g. the sweep's lists of c, λ and K)."""
  g = p.add_argument_group("search", "how each move is planned: a named preset, then single "
                                     "fields of it")
  g.add_argument("--search", default="tuned", choices=config_lib.SEARCH_PRESETS,
                 help="the search preset (default tuned: the best measured; paper: the "
                      "paper's text and the published code's budget)")
  for flag, (field, kind, text) in SEARCH_FLAGS.items():
    if flag not in skip:
      g.add_argument(flag, type=kind, default=_UNSET, dest=_dest(flag),
                     metavar=flag.lstrip("-").upper().replace("-", "_"),
                     choices=names.FINAL_MOVES if flag == "--final-move" else None,
                     help=f"{text} (default: {PRESETS_DEFAULT})")
  for name, (field, text) in SWITCHES.items():
    g.add_argument(f"--{name}", dest=_dest(name), action="store_true", default=_UNSET,
                   help=f"{text} (default: {SWITCH_DEFAULTS.get(name, PRESETS_DEFAULT)})")
    g.add_argument(f"--no-{name}", dest=_dest(name), action="store_false")


def plan_from_args(args: argparse.Namespace) -> config_lib.PlanConfig:
  """The preset named by ``--search`` with every given single flag applied; with an arm
  executor (``args.executor`` not teleport) the hand check is on unless ``--no-hand-check``
  (with the PyBullet Panda it made more moves go as planned and the teleport loop no worse:
  results/hand_check).

  Raises:
    ConfigError: a value the config refuses (the message names the field).
  """
  assignments = []
  for flag, (field, _, _) in list(SEARCH_FLAGS.items()) + [
      (f"--{n}", (f, None, None)) for n, (f, _) in SWITCHES.items()]:
    value = getattr(args, _dest(flag), _UNSET)
    if value is not _UNSET:
      if isinstance(value, float) and not math.isfinite(value):
        raise config_lib.ConfigError(f"{flag}: expected a finite number, got {value}")
      assignments.append((field, value))
  if (getattr(args, _dest("hand-check"), _UNSET) is _UNSET
      and getattr(args, "executor", "teleport") != "teleport"):
    assignments.append(("search.hand_check", True))  # an arm checks its hand unless told not
  try:
    return config_lib.override(config_lib.search_preset(args.search), assignments)
  except config_lib.ConfigError as e:  # name the flag, not the field
    text = str(e).removeprefix("PlanConfig.")
    for flag, (field, _, _) in SEARCH_FLAGS.items():
      for name in (field, field.rsplit(".", 1)[-1]):
        if text.startswith(name + ":"):
          raise config_lib.ConfigError(flag + text[len(name):]) from None
    raise


def checked_plan(args: argparse.Namespace, prog: str) -> config_lib.PlanConfig | None:
  """``plan_from_args`` checked as a closed loop runs it (``tsjax.eval.options.check_plan``);
  None, with the one-line reason printed on stderr, when it cannot run."""
  try:
    plan = plan_from_args(args)
    options.check_plan(plan)
  except (config_lib.ConfigError, EvaluationError) as e:
    print(f"{prog}: {e}", file=sys.stderr)
    return None
  return plan


def add_compile_cache(p: argparse.ArgumentParser) -> None:
  """``--no-compile-cache``: compile every program afresh (``tsjax.compile_cache``)."""
  p.add_argument("--no-compile-cache", dest="compile_cache", action="store_false",
                 help="neither read nor write JAX's persistent compilation cache (default: "
                      "on, in $TSJAX_COMPILE_CACHE or ~/.cache/tsjax/jax)")


def start_compile_cache(args: argparse.Namespace) -> None:
  """Turn JAX's persistent compilation cache on (or, with ``--no-compile-cache``, off) for
  this process; call once, before anything compiles."""
  from tsjax import compile_cache  # pylint: disable=import-outside-toplevel
  if args.compile_cache:
    compile_cache.enable()
  else:
    compile_cache.disable()


def add_common(p: argparse.ArgumentParser) -> None:
  """Flags every closed-loop command shares: --run, --max-steps, --executor, --seed,
  --no-compile-cache."""
  p.add_argument("--run", required=True, help="run folder of experiments.train")
  p.add_argument("--max-steps", type=int, default=names.MAX_STEPS,
                 help="moves per episode (default %(default)s, the paper's)")
  p.add_argument("--executor", default="teleport", choices=names.EXECUTORS,
                 help="teleport (exact placement), panda (the Franka Panda in PyBullet) or "
                      "mujoco (the Panda in MuJoCo)")
  p.add_argument("--seed", type=int, default=0, help="scenarios and search keys")
  add_compile_cache(p)


def add_distributed(p: argparse.ArgumentParser) -> None:
  """``--coordinator HOST:PORT --num-processes N --process-id I`` (``tsjax.parallel``): join
  N processes with ``jax.distributed``; none of them: one process, or the cluster a launcher
  such as SLURM describes."""
  g = p.add_argument_group("many hosts", "processes joined with jax.distributed; process 0 "
                                         "writes")
  g.add_argument("--coordinator", default=None, metavar="HOST:PORT",
                 help="process 0's address and a free port, the same on every process")
  g.add_argument("--num-processes", type=int, default=None, metavar="N")
  g.add_argument("--process-id", type=int, default=None, metavar="I", help="0 .. N-1")
  g.add_argument("--join-timeout", type=int, default=None, metavar="S",
                 help="seconds to wait for every process to join (default 60)")


def start_distributed(args: argparse.Namespace) -> None:
  """Join the other processes named by ``add_distributed``'s flags; call before any JAX
  computation.

  Raises:
    ParallelError: inconsistent flags, or the others did not join in time (one line).
  """
  from tsjax import parallel  # pylint: disable=import-outside-toplevel
  dist = parallel.Distributed(args.coordinator, args.num_processes, args.process_id,
                              args.join_timeout or parallel.DEFAULT_TIMEOUT_S)
  parallel.initialize(dist)


def joined(args: argparse.Namespace, prog: str) -> bool:
  """``start_distributed``, its error printed as ``prog: message`` (one line on stderr):
  False when the command must exit with status 2."""
  from tsjax.parallel import ParallelError  # pylint: disable=import-outside-toplevel
  try:
    start_distributed(args)
  except ParallelError as e:
    print(f"{prog}: {e}", file=sys.stderr)
    return False
  return True
