"""``python -m experiments.place_check [--executor pybullet|mujoco] [--seed S] [--scenes N]
[--moves M] --out FILE.json``: random pick-and-places beside neighbours, each executed
twice from the same scene, once with ``PlannerConfig(place_check=False)`` and once with
the place check, so the two differ only in the grasp chosen.

Scenes are evaluation scenarios (``tsjax.scenarios``; N per environment, all five). A move
takes a random object next to a random neighbour: the target is 1-6 cm beyond the two
footprints' circumscribed circles, at a random yaw, clear of every other object and
inside the table; that is where a hand that only the object's footprint was checked for
comes down on something. Moves the check leaves alone are executed once and counted for
both. Writes the JSON (per move: the two reports; a summary per condition) atomically and
prints the summary. Needs no trained run.
"""

from __future__ import annotations

import argparse
import json
import math
import sys

import numpy as np

from tsjax import names
from tsjax import robot, scenarios
from tsjax.eval.report import write_atomic
from tsjax.provenance import provenance
from tsjax import camera
from tsjax.render import render

REPORT_KEYS = ("success", "reason", "collision", "grasp_strategy", "position_error",
               "max_displacement")


def radius(obj) -> float:
  """Half the diagonal of an object's footprint, metres."""
  return 0.5 * math.hypot(*obj.instance.footprint)


def draw_move(rng: np.random.Generator, scene, table=(camera.TABLE_X, camera.TABLE_Y),
              tries: int = 200):
  """(object, target x, target y, target yaw) beside a random neighbour, or None."""
  objs = scene.objects
  for _ in range(tries):
    o, j = rng.choice(len(objs), 2, replace=False)
    r_o = radius(objs[o])
    t = rng.uniform(0.0, 2.0 * math.pi)
    d = r_o + radius(objs[j]) + rng.uniform(0.01, 0.06)
    x, y = objs[j].x + d * math.cos(t), objs[j].y + d * math.sin(t)
    inside = (table[0][0] + r_o <= x <= table[0][1] - r_o
              and table[1][0] + r_o <= y <= table[1][1] - r_o)
    clear = all(math.hypot(x - k.x, y - k.y) >= r_o + radius(k) + 0.005
                for i, k in enumerate(objs) if i not in (o, j))
    if inside and clear:
      return int(o), float(x), float(y), float(rng.uniform(0.0, 180.0))
  return None


def _report(rep) -> dict:
  out = {k: getattr(rep, k) for k in REPORT_KEYS}
  return {k: (float(v) if isinstance(v, (float, np.floating)) else v) for k, v in out.items()}


def summarise(records: list[dict], key: str) -> dict:
  """Counts over the moves of one condition (``key``: "off" or "on"): moves, successes,
  collisions, reasons, and the median place error of the successes."""
  reps = [r[key] for r in records]
  ok = [r for r in reps if r["success"]]
  reasons = {}
  for r in reps:
    reasons[r["reason"]] = reasons.get(r["reason"], 0) + 1
  return {"moves": len(reps), "success": len(ok), "collisions": sum(r["collision"] for r in reps),
          "reasons": reasons,
          "median_position_error": float(np.median([r["position_error"] for r in ok]))
          if ok else None}


def run_study(executor: str, seed: int, scenes: int, moves: int, progress: bool = True
              ) -> dict:
  """The paired study (module docstring): {"executor", "seed", "summary", "moves"}."""
  from tqdm import tqdm  # pylint: disable=import-outside-toplevel
  arm = robot.make_executor(executor)
  off = robot.PlannerConfig(place_check=False)
  on = robot.PlannerConfig()
  rng = np.random.default_rng(seed)
  records = []
  bar = tqdm(total=len(names.ENVIRONMENTS) * scenes * moves, desc="moves",
             disable=not progress)
  try:
    for env in names.ENVIRONMENTS:
      for i in range(scenes):
        scene = arm.settle(scenarios.scenario(seed, env, i).scene)
        for _ in range(moves):
          move = draw_move(rng, scene)
          bar.update(1)
          if move is None:
            continue
          obs = render(scene)
          p_off = robot.plan_pick_place(obs.seg, obs.depth, *move, off)
          p_on = robot.plan_pick_place(obs.seg, obs.depth, *move, on)
          _, r_off = arm.execute(scene, p_off)
          changed = p_on.grasp != p_off.grasp
          r_on = arm.execute(scene, p_on)[1] if changed else r_off
          records.append({
              "env": env, "scene": i, "move": list(move), "changed": bool(changed),
              "clearance_off": float(p_off.hand_clearance),
              "clearance_on": float(p_on.hand_clearance),
              "off": _report(r_off), "on": _report(r_on)})
  finally:
    bar.close()
    if hasattr(arm, "close"):
      arm.close()
  summary = {k: summarise(records, k) for k in ("off", "on")}
  summary["changed"] = sum(r["changed"] for r in records)
  summary["blocked_off"] = sum(r["clearance_off"] < 0.0 for r in records)
  summary["blocked_on"] = sum(r["clearance_on"] < 0.0 for r in records)
  return {"executor": executor, "seed": seed, "summary": summary, "moves": records}


def main(argv=None) -> int:
  p = argparse.ArgumentParser(prog="python -m experiments.place_check",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--executor", default="pybullet", choices=("pybullet", "mujoco"))
  p.add_argument("--seed", type=int, default=0)
  p.add_argument("--scenes", type=int, default=2, help="scenes per environment")
  p.add_argument("--moves", type=int, default=4, help="moves per scene")
  p.add_argument("--out", required=True, help="results JSON")
  args = p.parse_args(argv)
  if args.scenes < 1 or args.moves < 1:
    print("place_check: --scenes and --moves must be >= 1", file=sys.stderr)
    return 2
  res = run_study(args.executor, args.seed, args.scenes, args.moves)
  config = {"executor": args.executor, "seed": args.seed, "scenes": args.scenes,
            "moves": args.moves}
  res["provenance"] = provenance(config, argv, module="experiments.place_check")
  write_atomic(args.out, json.dumps(res, indent=1) + "\n")
  print(json.dumps(res["summary"], indent=1))
  return 0


if __name__ == "__main__":
  sys.exit(main())
