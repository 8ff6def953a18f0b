"""One rendering interface over two simulators: PyBullet's TinyRenderer and MuJoCo offscreen.

Both backends frame the scene with the single camera of ``tsjax.camera`` (straight
down from ``camera.HEIGHT`` above the table, row 0 = far edge +x, column 0 = left +y) and
return the same ``Observation``. Each backend has a reusable ``Renderer``; ``render`` keeps
one per (backend, size) so that repeated calls do not reconnect or recreate GL contexts.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from tsjax import camera
from tsjax.world.scene import Scene

BACKENDS = ("pybullet", "mujoco")
TABLE_HALF = (0.45, 0.6, 0.02)  # table box half extents (x, y, z), metres; covers the view
TABLE_RGBA = (0.76, 0.60, 0.42, 1.0)  # plain light wood
FLOOR_RGBA = (0.35, 0.35, 0.38, 1.0)
TABLE_HEIGHT = 0.75  # table top above the floor, metres


class Observation(NamedTuple):
  """One rendered view of a scene."""

  rgb: np.ndarray  # [H, W_, 3] uint8
  depth: np.ndarray  # [H, W_] float32, metres along the optical axis (z-distance)
  seg: np.ndarray  # [H, W_] int16: -1 nothing, 0 table, i + 1 object i of scene.objects


class RenderError(ValueError):
  """Bad rendering request: unknown backend or an image size that is not 3:4."""


def check_size(size) -> tuple[int, int]:
  """(H, W) with H, W positive and the camera's 3:4 aspect."""
  try:
    h, w = (int(s) for s in size)
  except (TypeError, ValueError):
    raise RenderError(f"size must be (H, W), got {size!r}") from None
  if h <= 0 or w <= 0 or 4 * h != 3 * w:
    raise RenderError(f"image size {(h, w)} must be positive with H:W = 3:4 "
                      f"(e.g. {camera.DEFAULT_SIZE} or (360, 480))")
  return h, w


_RENDERERS: dict = {}


def get_renderer(backend: str = "pybullet", size=camera.DEFAULT_SIZE):
  """The process-wide reusable renderer of a backend and image size."""
  size = check_size(size)
  key = (backend, size)
  if key not in _RENDERERS:
    if backend == "pybullet":
      from tsjax.render import pybullet as backend_module
    elif backend == "mujoco":
      from tsjax.render import mujoco as backend_module
    else:
      raise RenderError(f"unknown render backend {backend!r} (one of {', '.join(BACKENDS)})")
    _RENDERERS[key] = backend_module.Renderer(size)
  return _RENDERERS[key]


def render(scene: Scene, size=camera.DEFAULT_SIZE, backend: str = "pybullet") -> Observation:
  """Render ``scene`` from the top-down camera.

  Args:
    scene: objects with poses in the table frame (z = 0 is the table top).
    size: (H, W) with a 3:4 aspect; (96, 128) by default, (360, 480) for the paper.
    backend: "pybullet" (TinyRenderer, CPU) or "mujoco" (OpenGL offscreen; set MUJOCO_GL=egl
      on a headless machine).

  Returns:
    Observation(rgb [H,W,3] uint8, depth [H,W] float32 metres, seg [H,W] int16).
  """
  return get_renderer(backend, size).render(scene)


def render_camera(scene: Scene, cam: camera.Camera, backend: str = "pybullet") -> Observation:
  """Render ``scene`` through any pinhole ``cam`` (a ``tsjax.camera.Camera``, e.g. from a
  camera JSON) with a renderer of its own, closed afterwards.

  Returns:
    Observation at ``cam.size``; depth is the z-distance along ``cam``'s optical axis.

  Raises:
    RenderError: an unknown backend, or a camera that sees past the table's edge.
  """
  if backend == "pybullet":
    from tsjax.render import pybullet as backend_module
  elif backend == "mujoco":
    from tsjax.render import mujoco as backend_module
  else:
    raise RenderError(f"unknown render backend {backend!r} (one of {', '.join(BACKENDS)})")
  renderer = backend_module.Renderer(cam.size, cam=cam)
  try:
    obs = renderer.render(scene)
  finally:
    renderer.close()
  if (obs.seg < 0).any():  # the floor, past the table's edge
    raise RenderError("the camera sees past the table's edge (the table must fill its view)")
  return obs


__all__ = ["BACKENDS", "Observation", "RenderError", "check_size", "get_renderer", "render",
           "render_camera"]
