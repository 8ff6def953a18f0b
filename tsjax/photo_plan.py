"""A plan on a photograph: the ``objects`` and ``moves`` of ``plan.json`` in the input
image's pixels and on the table (``plan_record``), and ``plan.png``, the moves drawn on the
image (``draw_plan``); the photograph is ``tsjax.photo``'s, in the networks' view."""

from __future__ import annotations

import cv2
import numpy as np

from tsjax import camera, ellipse
from tsjax.photo import Photo, to_input_pixels


def _xy(photo: Photo, row, col, size) -> list | None:
  if photo.camera is None:
    return None
  x, y = camera.pixel_to_table(row, col, size)
  return [round(float(x), 4), round(float(y), 4)]


def _uv(photo: Photo, row, col) -> list:
  u, v = to_input_pixels(photo, row, col)
  return [round(float(u), 2), round(float(v), 2)]


def plan_record(photo: Photo, score: float, actions, predicted_scores, num_bins: int,
                grid: tuple[int, int]) -> dict:
  """The ``objects`` and ``moves`` of ``plan.json`` (DESIGN.md, ``experiments.plan``).

  An object's ``pixel`` is its mask's centroid and a move's ``to_pixel`` its cell's centre,
  as OpenCV pixels (u, v) of the input image (mapped back through the table plane);
  ``table_xy`` and ``to_table_xy`` the same points on the table in metres, when the camera
  is known (else None). ``yaw_deg`` is the major axis of the object's ellipse (its
  footprint's with depth) from the table's +x towards +y, in [0, 180); ``rotation_deg`` the
  turn about z (counter-clockwise seen from above, in (-90, 90]) that puts it at the move's
  rotation bin (``ellipse.axis_rotation``).
  """
  size = photo.rgb.shape[:2]
  objects, yaws = [], []
  for k, mask in enumerate(photo.masks):
    e = ellipse.fit_ellipse(mask, photo.depth)
    yaws.append(e.major_yaw_deg)
    objects.append({"mask": photo.mask_names[k], "pixel": _uv(photo, *e.center),
                    "table_xy": _xy(photo, *e.center, size),
                    "yaw_deg": round(float(e.major_yaw_deg), 2)})
  moves = []
  for (obj, row, col, rot), psi in zip(actions, predicted_scores):
    r, c = camera.cell_center_pixel(row, col, size, grid)
    target = float(camera.bin_angle_deg(rot, num_bins))
    moves.append({"object": int(obj), "cell": [int(row), int(col)], "bin": int(rot),
                  "to_pixel": _uv(photo, r, c), "to_table_xy": _xy(photo, r, c, size),
                  "rotation_deg": round(ellipse.axis_rotation(yaws[obj], target), 2),
                  "predicted_score": round(float(psi), 4)})
    yaws[obj] = target
  return {"score": round(float(score), 4), "objects": objects, "moves": moves}


def draw_plan(rgb: np.ndarray, record: dict, min_width: int = 640) -> np.ndarray:
  """The input image [H, W, 3] uint8 (enlarged to at least ``min_width`` columns) with each
  move of a ``plan_record`` drawn as a numbered arrow from the object to its place, and the
  scores along the top. Returns [H', W', 3] uint8."""
  s = max(1, int(np.ceil(min_width / rgb.shape[1])))
  out = np.ascontiguousarray(cv2.resize(rgb, None, fx=s, fy=s,
                                        interpolation=cv2.INTER_NEAREST)[..., ::-1])
  where = {}  # object -> its current pixel
  for k, m in enumerate(record["moves"]):
    a = where.get(m["object"], record["objects"][m["object"]]["pixel"])
    b = m["to_pixel"]
    p = tuple(int(round((v + 0.5) * s)) for v in a)
    q = tuple(int(round((v + 0.5) * s)) for v in b)
    cv2.arrowedLine(out, p, q, (0, 0, 0), 5, cv2.LINE_AA, tipLength=0.15)
    cv2.arrowedLine(out, p, q, (40, 220, 255), 2, cv2.LINE_AA, tipLength=0.15)
    cv2.putText(out, str(k + 1), (q[0] + 6, q[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                (0, 0, 0), 4, cv2.LINE_AA)
    cv2.putText(out, str(k + 1), (q[0] + 6, q[1] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.8,
                (255, 255, 255), 2, cv2.LINE_AA)
    where[m["object"]] = b
  text = "score " + " -> ".join([f"{record['score']:.3f}"] +
                                [f"{m['predicted_score']:.3f}" for m in record["moves"]])
  cv2.putText(out, text, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 0), 4, cv2.LINE_AA)
  cv2.putText(out, text, (10, 30), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (255, 255, 255), 2,
              cv2.LINE_AA)
  return np.ascontiguousarray(out[..., ::-1])
