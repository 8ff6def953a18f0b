"""Writing photographs and plans: a PNG (``write_png``), the four files of a photograph
folder that ``tsjax.photo`` reads (``write_photo``), and a folder's files moved into place
only once all of them are written (``publish``)."""

from __future__ import annotations

import os
import shutil
import tempfile

import cv2
import numpy as np

from tsjax import camera
from tsjax.photo import CAMERA_FILE, DEPTH_FILE, MASKS_FILE, RGB_FILE


def write_png(path, rgb: np.ndarray) -> None:
  """Write an RGB [H, W, 3] uint8 image as PNG."""
  if not cv2.imwrite(os.fspath(path), np.ascontiguousarray(np.asarray(rgb)[..., ::-1])):
    raise OSError(f"{path}: could not be written")


def write_photo(folder, rgb: np.ndarray, depth: np.ndarray, labels: np.ndarray,
                cam: camera.Camera) -> list[str]:
  """Write a photograph folder's four files into ``folder`` (which must exist). Returns
  their paths."""
  paths = [os.path.join(folder, n) for n in (RGB_FILE, DEPTH_FILE, MASKS_FILE, CAMERA_FILE)]
  write_png(paths[0], rgb)
  np.save(paths[1], np.asarray(depth, np.float32))
  if not cv2.imwrite(paths[2], np.asarray(labels, np.uint16)):
    raise OSError(f"{paths[2]}: could not be written")
  camera.save_camera(cam, paths[3])
  return paths


def publish(make, out) -> list[str]:
  """Run ``make(folder)`` on an empty temporary folder beside ``out``, then move what it
  wrote into ``out`` (created if missing): an error inside ``make`` leaves ``out`` as it
  was. Returns the paths in ``out``."""
  out = os.fspath(out)
  parent = os.path.dirname(os.path.abspath(out))
  os.makedirs(parent, exist_ok=True)
  tmp = tempfile.mkdtemp(prefix=".tmp_", dir=parent)
  umask = os.umask(0)
  os.umask(umask)
  os.chmod(tmp, 0o777 & ~umask)
  try:
    make(tmp)
    if not os.path.exists(out):
      os.rename(tmp, out)
      return sorted(os.path.join(out, f) for f in os.listdir(out))
    written = []
    for f in sorted(os.listdir(tmp)):
      os.replace(os.path.join(tmp, f), os.path.join(out, f))
      written.append(os.path.join(out, f))
    return written
  finally:
    shutil.rmtree(tmp, ignore_errors=True)
