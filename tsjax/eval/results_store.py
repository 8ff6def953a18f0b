"""The results folder read for RESULTS.md: its JSON files (each read once), its experiments'
``experiment.toml`` in order, the file patterns of a setting and its episodes. The format of
``experiment.toml`` is described in ``tsjax.eval.results_md``. No JAX.
"""

from __future__ import annotations

import json
import os
import re
import tomllib

from tsjax import names
from tsjax.eval.errors import EvaluationError

EXPERIMENT = "experiment.toml"  # per experiment folder: its title, description, settings, tables
_RANGE = re.compile(r"\{(\d+)\.\.(\d+)\}")


def expand(pattern: str) -> list[str]:
  """``"tuned/seed{15..17}.json"`` -> the three paths, in order (ranges may repeat)."""
  m = _RANGE.search(pattern)
  if not m:
    return [pattern]
  lo, hi = int(m.group(1)), int(m.group(2))
  if hi < lo:
    raise EvaluationError(f"bad range {m.group(0)} in {pattern!r}")
  return [p for i in range(lo, hi + 1)
          for p in expand(pattern[:m.start()] + str(i) + pattern[m.end():])]


class Store:
  """The results folder: its JSON files read once, its experiments in order."""

  def __init__(self, root: str):
    self.root = root
    self._files: dict[str, dict] = {}

  def load(self, rel: str) -> dict:
    """The JSON at ``rel`` under the root."""
    if rel not in self._files:
      path = os.path.join(self.root, rel)
      if not os.path.isfile(path):
        raise EvaluationError(f"no results file {path}")
      with open(path) as f:
        self._files[rel] = json.load(f)
    return self._files[rel]

  def experiments(self) -> list[dict]:
    """Every ``<folder>/experiment.toml``, with its ``folder``, by ``order`` then folder."""
    found = []
    for name in sorted(os.listdir(self.root)):
      path = os.path.join(self.root, name, EXPERIMENT)
      if os.path.isfile(path):
        with open(path, "rb") as f:
          try:
            found.append(dict(tomllib.load(f), folder=name))
          except tomllib.TOMLDecodeError as e:
            raise EvaluationError(f"{path}: not valid TOML ({e})") from None
    return sorted(found, key=lambda e: (e.get("order", 1000), e["folder"]))


def setting_files(setting: dict) -> list[str]:
  """A setting's file paths under the results folder, its patterns expanded in order."""
  return [p for pattern in setting.get("files", []) for p in expand(pattern)]


def episodes(store: Store, setting: dict) -> dict[tuple[str, str], dict]:
  """{(env, scene): episode} of one setting, each episode with its file's ξ and stop ξ."""
  method, envs = setting.get("method", "tsmcts"), setting.get("envs")
  out: dict[tuple[str, str], dict] = {}
  for rel in setting_files(setting):
    res = store.load(rel)
    cfg = res.get("config", {})
    xi = cfg.get("xi") or cfg.get("plan", {}).get("search", {}).get("xi") or names.XI
    stop = cfg.get("stop") or cfg.get("stop_xi") or xi  # the evaluation records either
    for e in res["episodes"]:
      if e["method"] != method or (envs and e["env"] not in envs):
        continue
      key = (e["env"], e["scene"])
      if key in out:
        raise EvaluationError(f"setting {setting['name']!r}: scene {key} twice ({rel})")
      out[key] = dict(e, xi=xi, stop_xi=stop)
  if not out:
    raise EvaluationError(f"setting {setting['name']!r}: no {method} episodes")
  return out
