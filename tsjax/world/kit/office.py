"""The kit's builders of the office desk: markers, staplers, scissors, glue, laptops,
keyboards, mice, pens and bottles (bottles also stand on the dining table: each
``Category`` names its environments)."""

from __future__ import annotations

import math

import numpy as np

from tsjax.geometry import quat_axis_angle
from tsjax.world.kit.category import Category, uniform
from tsjax.world.shapes import Q_X, Q_Y, box, cyl, ellipsoid, frustum, mesh, prism, ring, shade


def _marker(rng, main, accent, v):
  length = uniform(rng, 0.12, 0.14)
  r = uniform(rng, 0.008, 0.0105)
  cap = 0.045
  lb = length - cap
  return [cyl(r + 0.0006, cap / 2, (length / 2 - cap / 2, 0, r), main, Q_X),
          cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), accent, Q_X),
          cyl(r * 0.7, 0.003, (-length / 2 + 0.003, 0, r), main, Q_X),
          box(0.015, 0.002, 0.002, (length / 2 - 0.022, 0, 2 * r + 0.0015), main)]


def _stapler(rng, main, accent, v):
  length = uniform(rng, 0.13, 0.17)
  w = uniform(rng, 0.035, 0.045)
  hb = 0.012
  return [box(length * 0.48, w * 0.42, 0.009, (length * 0.02, 0, hb + 0.003 + 0.009), main),
          box(length / 2, w / 2, hb / 2, (0, 0, hb / 2), accent),
          box(0.012, w * 0.38, 0.0015, (-length / 2 + 0.014, 0, hb + 0.0015), accent),
          box(0.01, w * 0.2, 0.001, (length * 0.4, 0, hb + 0.021 + 0.001), "silver")]


def _scissors(rng, main, accent, v):
  bl = uniform(rng, 0.085, 0.11)
  ring_r = uniform(rng, 0.017, 0.022)
  ang = math.radians(uniform(rng, 6, 10))
  ring_x = -0.035 - ring_r
  parts = []
  for side in (1, -1):
    cy = side * (ring_r + 0.003)
    for k in range(6):  # hexagonal finger rings (a body has at most objects.MAX_PARTS parts)
      a = 2 * math.pi * (k + 0.5) / 6
      seg = 2 * ring_r * math.sin(math.pi / 6)
      parts.append(box(seg / 2 + 0.0015, 0.0025, 0.003,
                       (ring_x + ring_r * math.cos(a), cy + ring_r * math.sin(a), 0.003),
                       main, quat_axis_angle((0, 0, 1), a + math.pi / 2)))
    arm_len = 0.035 - ring_r * 0.2
    parts.append(box(arm_len / 2, 0.003, 0.003, (-arm_len / 2, side * 0.006, 0.003), main,
                     quat_axis_angle((0, 0, 1), -side * 0.25)))
  blade = [(-0.004, -0.006), (0, -0.007), (bl, -0.001), (bl, 0.001), (0, 0.007),
           (-0.004, 0.006)]
  for side, z0 in ((1, 0.0), (-1, 0.002)):
    pts = prism(blade, z0, z0 + 0.002)
    rot = np.array([[math.cos(side * ang), -math.sin(side * ang)],
                    [math.sin(side * ang), math.cos(side * ang)]])
    pts[:, :2] = pts[:, :2] @ rot.T
    parts.append(mesh(pts, "steel"))
  return parts


def _glue(rng, main, accent, v):
  if v % 3 == 2:  # glue bottle with a nozzle
    r = uniform(rng, 0.016, 0.02)
    h = uniform(rng, 0.07, 0.09)
    return [cyl(r, h / 2, (0, 0, h / 2), main),
            mesh(frustum(r * 0.8, 0.003, 0.025, n=12, z0=h), accent)]
  r = uniform(rng, 0.012, 0.016)
  h = uniform(rng, 0.08, 0.1)
  return [cyl(r, h * 0.35, (0, 0, h * 0.35), main),
          cyl(r + 0.0008, h * 0.15, (0, 0, h * 0.85), accent)]


def _laptop(rng, main, accent, v):
  length = uniform(rng, 0.3, 0.34)
  depth = uniform(rng, 0.2, 0.22)
  screen = uniform(rng, 0.19, 0.21)
  tilt = math.radians(uniform(rng, 12, 20))
  hb = 0.018
  q = quat_axis_angle((1, 0, 0), tilt)
  cy = -depth / 2 - screen / 2 * math.sin(tilt)
  cz = hb + screen / 2 * math.cos(tilt)
  return [box(length / 2, depth / 2, hb / 2, (0, 0, hb / 2), main),
          box(length / 2 - 0.01, 0.004, screen / 2, (0, cy, cz), main, q),
          box(length / 2 - 0.025, depth * 0.22, 0.0006, (0, -depth * 0.12, hb + 0.0006),
              "black"),
          box(0.04, depth * 0.13, 0.0006, (0, depth * 0.3, hb + 0.0006), shade(main, 0.8))]


def _keyboard(rng, main, accent, v):
  length = uniform(rng, 0.3, 0.35)
  w = uniform(rng, 0.11, 0.14)
  h = uniform(rng, 0.016, 0.022)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  rows = 5
  pitch = (w - 0.016) / (rows + 0.0)
  for k in range(rows):
    y = w / 2 - 0.008 - pitch * (k + 0.5)
    half = length / 2 - 0.01 if k < rows - 1 else length * 0.2
    parts.append(box(half, pitch * 0.38, 0.002, (0, y, h + 0.002), accent))
  return parts


def _mouse(rng, main, accent, v):
  length = uniform(rng, 0.1, 0.12)
  w = uniform(rng, 0.055, 0.065)
  h = uniform(rng, 0.03, 0.04)
  return [mesh(ellipsoid(length / 2, w / 2, h, z_cut=0.0), main),
          cyl(0.006, 0.003, (length * 0.25, 0, h * 0.92), accent, Q_Y),
          box(length * 0.14, 0.0008, 0.002, (length * 0.32, 0, h * 0.78), accent)]


def _pen(rng, main, accent, v):
  length = uniform(rng, 0.135, 0.15)
  r = uniform(rng, 0.0045, 0.006)
  tip = 0.018
  lb = length - tip
  tip_pts = np.concatenate([ring(r, r, 0.0, 12), ring(0.001, 0.001, tip, 12)])
  tip_pts = tip_pts[:, [2, 1, 0]]  # the cone along +x
  return [cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), main, Q_X),
          mesh(tip_pts, accent, pos=(length / 2 - tip, 0, r)),
          box(0.02, 0.0015, 0.0015, (-length / 2 + 0.03, 0, 2 * r + 0.001), accent)]


def _bottle(rng, main, accent, v):
  r = uniform(rng, 0.03, 0.038)
  h = uniform(rng, 0.18, 0.24)
  hb = 0.65 * h
  hs = 0.15 * h
  rn = 0.013
  hn = h - hb - hs - 0.015
  return [cyl(r, hb / 2, (0, 0, hb / 2), main),
          mesh(frustum(r, rn, hs, n=20, z0=hb), main),
          cyl(rn, hn / 2, (0, 0, hb + hs + hn / 2), main),
          cyl(rn + 0.0015, 0.0075, (0, 0, h - 0.0075), accent),
          cyl(r + 0.0008, hb * 0.25, (0, 0, hb * 0.55), accent)]


# Each category's environments, palettes (main colours cycled over instances, accents),
# mass range (kg) and builder.
CATEGORIES = (
    Category("marker", ("office",), ("black", "red", "blue", "green", "orange", "purple"),
             ("white", "white", "gray", "white", "white", "gray"), (0.012, 0.02), _marker),
    Category("stapler", ("office",), ("red", "black", "blue", "silver", "dark_gray", "teal"),
             ("black", "dark_gray", "black", "black", "black", "dark_gray"), (0.15, 0.3),
             _stapler),
    Category("scissors", ("office",), ("orange", "black", "red", "blue", "green", "purple"),
             ("steel",) * 6, (0.05, 0.1), _scissors),
    Category("glue", ("office",), ("purple", "white", "yellow", "white", "lime", "orange"),
             ("white", "purple", "blue", "orange", "white", "red"), (0.02, 0.05), _glue),
    Category("laptop", ("office",), ("silver", "dark_gray", "black", "silver", "gray", "white"),
             ("black",) * 6, (1.2, 2.0), _laptop),
    Category("keyboard", ("office",), ("black", "white", "dark_gray", "silver", "black",
                                       "gray"),
             ("dark_gray", "silver", "black", "white", "gray", "white"), (0.4, 0.7), _keyboard),
    Category("mouse", ("office",), ("black", "white", "gray", "blue", "red", "silver"),
             ("dark_gray", "gray", "black", "black", "black", "dark_gray"), (0.07, 0.11),
             _mouse),
    Category("pen", ("office",), ("blue", "black", "red", "silver", "green", "white"),
             ("silver", "silver", "black", "gold", "silver", "blue"), (0.008, 0.02), _pen),
    Category("bottle", ("dining", "office"),
             ("water", "green", "blue", "dark_red", "light_blue", "orange"),
             ("white", "gold", "white", "cream", "navy", "white"), (0.3, 0.6), _bottle),
)
