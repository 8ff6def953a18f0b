"""Run folders: create, resume or refuse; atomic JSON writes; ``metrics.json``.

A run folder holds ``config.json`` (the ``TrainConfig`` it was made with), ``metrics.json``
(one key per finished stage, ``"seconds"``, ``"stages_done"`` and ``"finished"``),
checkpoints and plots. A folder is never overwritten silently: opening one that holds a
finished run, a run of another config, or something that is not a run is a ``RunError``.
"""

from __future__ import annotations

import json
import math
import os
from typing import Any, Callable, Mapping

CONFIG = "config.json"
METRICS = "metrics.json"


class RunError(ValueError):
  """The run folder cannot be used as asked; the message says why and what to do."""


def write_json(path: str, obj: Any) -> None:
  """Write ``obj`` as JSON to ``path`` atomically (``path.tmp`` then ``os.replace``).

  Non-finite floats become null so the file is always valid JSON.
  """
  tmp = path + ".tmp"
  with open(tmp, "w") as f:
    json.dump(_finite(obj), f, indent=2, sort_keys=False, allow_nan=False)
    f.write("\n")
  os.replace(tmp, path)


def read_json(path: str) -> Any:
  """Read a JSON file; a missing or malformed file is a ``RunError`` naming it."""
  try:
    with open(path) as f:
      return json.load(f)
  except FileNotFoundError:
    raise RunError(f"{path}: no such file") from None
  except json.JSONDecodeError as e:
    raise RunError(f"{path}: not valid JSON ({e.msg}, line {e.lineno})") from None


def _finite(obj):
  if isinstance(obj, float):
    return obj if math.isfinite(obj) else None
  if isinstance(obj, Mapping):
    return {str(k): _finite(v) for k, v in obj.items()}
  if isinstance(obj, (list, tuple)):
    return [_finite(v) for v in obj]
  if hasattr(obj, "item") and getattr(obj, "shape", None) == ():  # numpy / jax scalars
    return _finite(obj.item())
  return obj


def _first_difference(a, b, where: str = "") -> str | None:
  """The dotted key where two JSON values first differ, or None when they are equal."""
  if isinstance(a, Mapping) and isinstance(b, Mapping):
    for k in list(a) + [k for k in b if k not in a]:
      if k not in a or k not in b:
        return f"{where}{k}"
      d = _first_difference(a[k], b[k], f"{where}{k}.")
      if d is not None:
        return d
    return None
  return None if a == b else where.rstrip(".") or "(root)"


def open_run(run_dir: str, config: Mapping, resume: bool = False,
             normalize: Callable[[Mapping], Mapping] | None = None,
             write: bool = True) -> dict:
  """Create a new run folder, or reopen an unfinished one made with the same config.

  Args:
    run_dir: the folder.
    config: the run's config as a JSON-able dict (``tsjax.config.to_dict``).
    resume: also reopen a finished run (its missing stages, if any, then run).
    normalize: the stored config -> the form of ``config`` before they are compared
      (``to_dict(from_dict(d))`` fills in a key added since the run was made with its
      default, so that it is no difference); a stored config it refuses (ValueError) is
      another config.
    write: create a new run's folder and ``config.json``; False checks the same and
      writes nothing (a process other than 0 of a distributed run).

  Returns:
    The metrics so far (``{}`` for a new run).

  Raises:
    RunError: the folder holds something else than a run, a run of another config, or a
      finished run while ``resume`` is False.
  """
  config = json.loads(json.dumps(config))
  config_path = os.path.join(run_dir, CONFIG)
  if os.path.isdir(run_dir) and os.listdir(run_dir):
    if not os.path.exists(config_path):
      raise RunError(f"{run_dir} exists and is not a run folder (no {CONFIG}); "
                     "choose another --out")
    stored = read_json(config_path)
    if normalize is not None:
      try:
        stored = json.loads(json.dumps(normalize(stored)))
      except ValueError as e:
        raise RunError(f"{run_dir} holds a run with another config ({e}); choose another "
                       "--out") from e
    diff = _first_difference(stored, config)
    if diff is not None:
      raise RunError(f"{run_dir} holds a run with another config (differs at {diff!r}); "
                     "choose another --out")
    metrics = load_metrics(run_dir)
    if metrics.get("finished") and not resume:
      raise RunError(f"{run_dir} holds a finished run; pass --resume to reopen it or "
                     "choose another --out")
    return metrics
  if os.path.exists(run_dir) and not os.path.isdir(run_dir):
    raise RunError(f"{run_dir} exists and is not a folder")
  if write:
    os.makedirs(run_dir, exist_ok=True)
    write_json(config_path, config)
  return {}


def load_metrics(run_dir: str) -> dict:
  """The run's metrics so far (``{}`` when it has none yet)."""
  path = os.path.join(run_dir, METRICS)
  if not os.path.exists(path):
    return {}
  metrics = read_json(path)
  if not isinstance(metrics, dict):
    raise RunError(f"{path}: expected a JSON object")
  return metrics


def save_metrics(run_dir: str, metrics: Mapping) -> None:
  """Write ``metrics.json`` atomically."""
  write_json(os.path.join(run_dir, METRICS), metrics)
