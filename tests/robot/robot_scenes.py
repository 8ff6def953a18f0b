"""Scenes and observations shared by the robot tests: box instances, synthetic top-only
segmentation and depth images, and rendered observations."""

import math

import numpy as np

from tsjax import camera
from tsjax.world.scene import Instance, Part, Scene

SIZE = (240, 320)  # fine pixels for the synthetic tests: 2.9 mm per pixel


def box_instance(length, width, height, mass=0.2, category="box"):
  part = Part("box", (length / 2, width / 2, height / 2), (0.0, 0.0, height / 2),
              rgba=(0.8, 0.2, 0.2, 1.0))
  return Instance(category, 0, (part,), mass, (length, width), height)


def synthetic(boxes, size=SIZE):
  """seg and depth of boxes seen from above with their tops only (no sides): pixel (r, c)
  belongs to a box if its ray meets the box's top rectangle. boxes: (x, y, yaw, L, W, h)."""
  rows, cols = np.indices(size)
  seg = np.zeros(size, np.int16)
  depth = np.full(size, camera.HEIGHT, np.float32)
  for i, (x0, y0, yaw, length, width, h) in enumerate(boxes):
    x, y = camera.pixel_to_table_at_height(rows + 0.5, cols + 0.5, h, size)
    t = math.radians(yaw)
    u = (x - x0) * math.cos(t) + (y - y0) * math.sin(t)
    v = -(x - x0) * math.sin(t) + (y - y0) * math.cos(t)
    inside = (np.abs(u) <= length / 2) & (np.abs(v) <= width / 2)
    seg[inside] = i + 1
    depth[inside] = camera.HEIGHT - h
  return seg, depth


def add_disc(seg, depth, x0, y0, r, h, label):
  """Draws the top of an upright cylinder (centre x0, y0, radius r, height h) into seg and
  depth as ``synthetic`` draws boxes, in place."""
  rows, cols = np.indices(seg.shape)
  x, y = camera.pixel_to_table_at_height(rows + 0.5, cols + 0.5, h, seg.shape)
  inside = (x - x0) ** 2 + (y - y0) ** 2 <= r * r
  seg[inside] = label
  depth[inside] = camera.HEIGHT - h


def make_scene(*objs):
  return Scene("mixed", tuple(objs))


def observe(scene):
  from tsjax.render import render
  obs = render(scene)
  return obs.seg, obs.depth
