"""Planning from photographs on disk through a camera that is not the training one
(``experiments.photo_check``): sampled scenarios rendered through a moved camera, written as
photograph folders (``tsjax.photo``), read back, warped onto the training view and planned
one move each, as ``experiments.plan`` plans a photograph."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Sequence

import numpy as np
from tqdm.auto import tqdm

from tsjax import camera, names, photo, photo_plan, photo_write, render
from tsjax import config as config_lib
from tsjax.config import PlanConfig
from tsjax.eval.closed_loop import sampled_episodes
from tsjax.eval.errors import EvaluationError
from tsjax.eval.metrics import wilson_ci
from tsjax.eval.networks import Networks, check_run_dir
from tsjax.eval.open_loop import plan_moves
from tsjax.eval.options import check_known, check_plan, parse_names
from tsjax.world import spec


def on_table(xy: Sequence[float] | None, table_x=camera.TABLE_X, table_y=camera.TABLE_Y) -> bool:
  """True when a table point (metres) lies on the workspace; False for None (no camera)."""
  if xy is None:
    return False
  return bool(table_x[0] <= xy[0] <= table_x[1] and table_y[0] <= xy[1] <= table_y[1])


def plan_photo_folder(nets: Networks, folder: str, method: str, plan: PlanConfig, seed: int,
                      max_objects: int) -> dict:
  """One move planned on the photograph folder ``folder`` (``photo.read_photo`` of its
  files, ``photo.to_view``): ``{"score", "predicted_score", "raised", "on_table",
  "warped", "move"}`` (``move`` the ``photo_plan.plan_record`` entry, None when no move is
  valid)."""
  shot = photo.read_photo(os.path.join(folder, photo.RGB_FILE), max_objects=max_objects)
  shot = photo.to_view(shot, nets.size)
  out = plan_moves(nets, shot.rgb, shot.masks, shot.depth, method, plan, 1, seed,
                   max_objects=max_objects)
  cfg = out.config
  record = photo_plan.plan_record(shot, out.score, out.actions, out.predicted_scores,
                                  cfg.num_bins, cfg.grid)
  move = record["moves"][0] if record["moves"] else None
  predicted = None if move is None else move["predicted_score"]
  return {"score": record["score"], "predicted_score": predicted,
          "raised": predicted is not None and predicted > record["score"],
          "on_table": move is not None and on_table(move["to_table_xy"]),
          "warped": bool(shot.warped), "move": move}


def moved_camera_check(run_dir: str, envs: str | Sequence[str] = "all", scenarios: int = 4,
                       seed: int = 0, plan: PlanConfig | None = None, method: str = "tsmcts",
                       renderer: str = "mujoco", shift=(0.02, 0.0, 0.0),
                       roll_deg: float = 3.0, scale: float = 2.0, progress: bool = True,
                       networks: Networks | None = None) -> dict:
  """Scenarios photographed through the training camera moved by ``shift`` (metres),
  turned ``roll_deg`` about its axis and with ``scale`` times its pixels, by ``renderer``,
  each planned one move from its files (``plan_photo_folder``, planned by ``plan``; None:
  the ``tuned`` preset).

  Returns:
    ``{"scenes": [{"scene", "env", "objects", "score", "predicted_score", "raised",
    "on_table", "warped", "move"}], "raised_rate", "raised_ci", "on_table_rate",
    "all_on_table", "config", "notes"}``; ``raised``: the first move's predicted score
    exceeds the planner's score of the photograph; ``on_table``: its target lies on the
    workspace.

  Raises:
    EvaluationError (and the run's errors) on bad input, before anything is rendered.
  """
  plan = plan or config_lib.search_tuned()
  env_list = parse_names(envs, names.ENVIRONMENTS, "environment")
  if scenarios < 1:
    raise EvaluationError(f"--scenarios must be >= 1, got {scenarios}")
  check_known(renderer, render.BACKENDS, "renderer")
  check_known(method, names.METHODS, "method")
  check_plan(plan)
  check_run_dir(run_dir)
  nets = networks or Networks(run_dir)
  cam = camera.moved(camera.training_camera(nets.size), shift, roll_deg, scale)
  episodes = sampled_episodes(env_list, scenarios, seed)
  max_objects = max(spec.DEFAULT_MAX_OBJECTS, max(len(e.scene.objects) for e in episodes))
  rows = []
  bar = tqdm(episodes, desc=f"photographs ({renderer}, moved camera)", unit="scene",
             leave=False, disable=not progress)
  for e in bar:
    obs = render.render_camera(e.scene, cam, renderer)
    labels = obs.seg.clip(0, None).astype(np.uint16)  # -1 nothing, 0 table, k object k
    with tempfile.TemporaryDirectory(prefix="photo_") as folder:
      photo_write.write_photo(folder, obs.rgb, obs.depth, labels, cam)
      got = plan_photo_folder(nets, folder, method, plan, seed, max_objects)
    rows.append({"scene": e.name, "env": e.env, "objects": len(e.scene.objects), **got})
  k, n = sum(r["raised"] for r in rows), len(rows)
  lo, hi = wilson_ci(k, n)
  config = {"run": os.fspath(run_dir), "envs": list(env_list), "scenarios": scenarios,
            "seed": seed, "method": method, "renderer": renderer,
            "camera": {"shift_m": [float(v) for v in shift], "roll_deg": float(roll_deg),
                       "scale": float(scale), "size": [int(cam.height), int(cam.width)]},
            "plan": config_lib.to_dict(plan)}
  return {"scenes": rows, "raised_rate": k / n, "raised_ci": [lo, hi],
          "on_table_rate": sum(r["on_table"] for r in rows) / n,
          "all_on_table": all(r["on_table"] for r in rows), "config": config,
          "notes": list(nets.notes)}
