"""Suction grasps: the closed fingertips carry a suction cup, pressed on a flat part of an
object's top (plates, books, keyboards, trays: objects no parallel-jaw grasp fits).
``tsjax.robot.grasps`` tries them when its jaw grasps fail, or first for low objects.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

from tsjax.robot.config import PlannerConfig
from tsjax.robot.hand import (FINGERTIP_BELOW_GRASP, PALM_ABOVE_GRASP, hand_windows,
                              under_hand)
from tsjax.robot.types import Grasp


def plan_suction(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
                 yaw_deg: float, config: PlannerConfig = PlannerConfig()) -> Grasp | None:
  """A suction grasp: the closed fingertips, carrying a suction cup, pressed on a flat
  part of the object's top (for objects no parallel-jaw grasp fits: plates, books, trays).

  Candidates are the object's surface points on a ``sample_spacing`` grid. One is
  feasible if the cup seals there: every back-projected surface point within
  ``suction_radius`` of it belongs to the object and lies within ``suction_flatness`` of
  its height; and if the hand fits: nothing under the hand's footprint (turned to
  ``yaw_deg``) stands higher than ``palm_clearance`` below the palm. The cheapest wins,
  with ``sample_grasps``' cost (distance from the centre, ``base_weight`` times distance
  from the robot's base). The grasp point is ``FINGERTIP_BELOW_GRASP`` above the
  fingertips, which go ``suction_press`` below the top.

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    yaw_deg: the hand's closing direction (the fingers are closed; it sets the footprint).
    config: planner constants.

  Returns:
    The grasp (strategy "suction", width 0), or None if no candidate is feasible.
  """
  found = suction_grasps(xy, heights, mask, centre, (yaw_deg,), config)
  return found[0] if found else None


def suction_grasps(xy: np.ndarray, heights: np.ndarray, mask: np.ndarray, centre,
                   yaws_deg: Sequence[float], config: PlannerConfig = PlannerConfig()
                   ) -> list[Grasp]:
  """``plan_suction``'s grasp for each hand yaw that has one (the cup is round: only the
  hand's footprint turns with the yaw).

  Args:
    xy: [H, W_, 2] back-projected table (x, y) of every pixel; heights: [H, W_].
    mask: [H, W_] bool, the object's pixels; centre: its perceived centre (x, y).
    yaws_deg: the hand yaws to try, degrees, in order.
    config: planner constants.

  Returns:
    Suction grasps, in the order of their yaws; empty if none is feasible.
  """
  win = hand_windows(xy, heights, mask, config)
  if win is None:
    return []
  cand, hc, d, hh, obj = win
  disc = np.hypot(d[..., 0], d[..., 1]) <= config.suction_radius
  seals = np.all(~disc | (obj & (np.abs(hh - hc[:, None]) <= config.suction_flatness)), 1)
  tip = hc - config.suction_press
  cost = (np.hypot(cand[:, 0] - centre[0], cand[:, 1] - centre[1])
          + config.base_weight * np.hypot(cand[:, 0] - config.robot_base[0],
                                          cand[:, 1] - config.robot_base[1]))
  found = []
  for yaw in yaws_deg:
    highest = np.where(under_hand(d, yaw), hh, 0.0).max(axis=1)
    ok = seals & (highest <= tip + FINGERTIP_BELOW_GRASP + PALM_ABOVE_GRASP
                  - config.palm_clearance)
    if ok.any():
      i = int(np.argmin(np.where(ok, cost, np.inf)))
      found.append(Grasp(float(cand[i, 0]), float(cand[i, 1]),
                         float(tip[i] + FINGERTIP_BELOW_GRASP), float(yaw % 180.0), 0.0,
                         float(hc[i]), "suction"))
  return found
