"""The paper's Table I for a TTU-style dataset: ``python -m experiments.dataset_stats DIR``.

Per environment: object categories and instances that appear, templates used (of those
available), trajectories and frames; and the totals. ``--json`` prints the same as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from tsjax import names
from tsjax.data import schema, store


def compute(data_dir: str) -> dict:
  """{"environments": {env: row}, "total": row, "splits": {...}} where a row holds
  categories, instances, templates, templates_available, trajectories, frames."""
  m = store.read_manifest(data_dir)
  lab = store.load_labels(data_dir)
  t_len = int(m["T"])
  tpl_env = [t["environment"] for t in m["templates"]]

  def row(keep: np.ndarray, envs: set[str]) -> dict:
    cats = lab["categories"][keep]
    ids = lab["instance_ids"][keep]
    real = cats >= 0
    return {
        "categories": int(len(np.unique(cats[real]))),
        "instances": int(len({(int(c), int(i)) for c, i in zip(cats[real], ids[real])})),
        "templates": int(len(np.unique(lab["template"][keep]))),
        "templates_available": sum(e in envs for e in tpl_env),
        "trajectories": int(keep.sum()),
        "frames": int(keep.sum()) * t_len,
    }

  envs = {}
  for k, env in enumerate(names.BASE_ENVIRONMENTS):
    keep = lab["environment"] == k
    if keep.any():
      envs[env] = row(keep, {env})
  total = row(np.ones(len(lab["index"]), bool), set(envs))
  splits = {s: int((lab["split"] == k).sum()) for k, s in enumerate(schema.SPLITS)}
  return {"data_dir": data_dir, "environments": envs, "total": total, "splits": splits}


def format_table(stats: dict) -> str:
  cols = ("categories", "instances", "templates", "trajectories", "frames")
  head = f"{'environment':<12}" + "".join(f"{c:>14}" for c in cols)
  lines = [head, "-" * len(head)]
  for name, r in list(stats["environments"].items()) + [("total", stats["total"])]:
    if name == "total":
      lines.append("-" * len(head))
    cells = [f"{r[c]}" if c != "templates" else f"{r[c]}/{r['templates_available']}"
             for c in cols]
    lines.append(f"{name:<12}" + "".join(f"{v:>14}" for v in cells))
  s = stats["splits"]
  lines.append(f"splits: train {s['train']} trajectories, val {s['val']} (unseen templates "
               f"and instances)")
  return "\n".join(lines)


class _Parser(argparse.ArgumentParser):
  def error(self, message):
    self.exit(2, f"{self.prog}: error: {message}\n")


def main(argv=None) -> int:
  p = _Parser(prog="experiments.dataset_stats", description=__doc__.splitlines()[0])
  p.add_argument("data_dir")
  p.add_argument("--json", action="store_true", help="print JSON instead of a table")
  args = p.parse_args(argv)
  try:
    stats = compute(args.data_dir)
  except schema.DatasetError as e:
    print(f"experiments.dataset_stats: error: {e}", file=sys.stderr)
    return 1
  print(json.dumps(stats, indent=1) if args.json else format_table(stats))
  return 0


if __name__ == "__main__":
  sys.exit(main())
