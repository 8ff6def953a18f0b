"""The kit's builders of the dining table: plates, bowls, cups, glasses, forks, knives,
spoons, fruit, pitchers, teapots and drink cans (several also stand on the coffee table or
the desk: each ``Category`` names its environments)."""

from __future__ import annotations

import math

import numpy as np

from tsjax.geometry import quat_axis_angle
from tsjax.world.kit.category import Category, uniform
from tsjax.world.shapes import (box, cyl, ellipsoid, frustum, handle, mesh, prism, ring, shade,
                                sphere)


def _plate(rng, main, accent, v):
  r = uniform(rng, 0.105, 0.135)
  h = uniform(rng, 0.015, 0.022)
  return [
      mesh(frustum(r * 0.72, r, h, n=28), main),
      cyl(r * uniform(rng, 0.6, 0.7), 0.0008, (0, 0, h), accent if v % 2 else shade(main, 0.9)),
  ]


def _bowl(rng, main, accent, v):
  r = uniform(rng, 0.065, 0.09)
  h = uniform(rng, 0.05, 0.075)
  return [
      mesh(frustum(r * uniform(rng, 0.5, 0.6), r, h, n=24), main),
      cyl(r * 0.86, 0.0008, (0, 0, h), accent),
  ]


def _cup(rng, main, accent, v):
  r = uniform(rng, 0.036, 0.045)
  h = uniform(rng, 0.06, 0.1)
  parts = [mesh(frustum(r * uniform(rng, 0.65, 0.8), r, h, n=20), main),
           cyl(r * 0.85, 0.0008, (0, 0, h), accent)]
  if v % 3 != 2:  # teacup with a handle (else a paper cup)
    parts += handle(r * 0.75, r + 0.022, h * 0.3, h * 0.85, 0.008, 0.006, main)
  return parts


def _glass(rng, main, accent, v):
  if v % 3 == 2:  # wine glass: foot, stem and bowl
    r = uniform(rng, 0.036, 0.042)
    stem = uniform(rng, 0.06, 0.08)
    bowl_h = uniform(rng, 0.07, 0.09)
    return [mesh(frustum(r * 0.6, r, bowl_h, n=20, z0=stem + 0.003), main),
            cyl(0.034, 0.0015, (0, 0, 0.0015), main),
            cyl(0.004, stem / 2, (0, 0, stem / 2 + 0.003), main),
            cyl(r * 0.88, 0.0008, (0, 0, stem + 0.003 + bowl_h), accent)]
  r = uniform(rng, 0.032, 0.04)
  h = uniform(rng, 0.1, 0.14)
  return [mesh(frustum(r * uniform(rng, 0.75, 0.9), r, h, n=20), main),
          cyl(r * 0.88, 0.0008, (0, 0, h), accent)]


def _fork(rng, main, accent, v):
  length = uniform(rng, 0.17, 0.2)
  wh = uniform(rng, 0.012, 0.016)
  wide = uniform(rng, 0.024, 0.03)
  t = 0.004
  x0 = -length / 2
  lh, ln, lp = 0.58 * length, 0.08 * length, 0.1 * length
  lt = length - lh - ln - lp
  head = "steel" if v % 3 else main
  parts = [box(lh / 2, wh / 2, t / 2, (x0 + lh / 2, 0, t / 2), main),
           box(ln / 2, wh * 0.35, t / 2, (x0 + lh + ln / 2, 0, t / 2), head),
           box(lp / 2, wide / 2, t / 2, (x0 + lh + ln + lp / 2, 0, t / 2), head)]
  tine = wide / 7
  for k in range(4):
    y = -wide / 2 + tine / 2 + k * 2 * tine
    parts.append(box(lt / 2, tine / 2, t / 2, (length / 2 - lt / 2, y, t / 2), head))
  return parts


def _knife(rng, main, accent, v):
  length = uniform(rng, 0.2, 0.235)
  lh = 0.42 * length
  wh = uniform(rng, 0.016, 0.02)
  th = uniform(rng, 0.008, 0.012)
  wb = uniform(rng, 0.018, 0.024)
  bl = length - lh
  x0 = -length / 2 + lh
  blade = [(0, -wb / 2), (0.7 * bl, -wb / 2), (0.93 * bl, -wb / 4), (bl, wb * 0.3),
           (0.97 * bl, wb / 2), (0, wb / 2)]
  return [box(lh / 2, wh / 2, th / 2, (-length / 2 + lh / 2, 0, th / 2), main),
          mesh(prism(blade, 0.0, 0.002), "steel", pos=(x0, 0, 0))]


def _spoon(rng, main, accent, v):
  length = uniform(rng, 0.16, 0.19)
  bl = uniform(rng, 0.05, 0.062)
  bw = uniform(rng, 0.034, 0.042)
  lh = length - bl * 0.92
  wh = uniform(rng, 0.01, 0.014)
  t = 0.004
  head = "steel" if v % 3 else main
  bowl = np.concatenate([ring(bl / 2 * 0.75, bw / 2 * 0.75, 0.0, 16),
                         ring(bl / 2, bw / 2, 0.009, 16)])
  return [box(lh / 2, wh / 2, t / 2, (-length / 2 + lh / 2, 0, t / 2), main),
          mesh(bowl, head, pos=(length / 2 - bl / 2, 0, 0))]


_FRUITS = ("apple", "orange", "banana", "lemon", "pear", "apple")


def _fruit(rng, main, accent, v):
  kind = _FRUITS[v % len(_FRUITS)]
  if kind == "apple":
    r = uniform(rng, 0.036, 0.042)
    color = "red" if v == 0 else "lime"
    body = mesh(ellipsoid(r, r, 0.9 * r, z_cut=-0.75), color)
    return [body, cyl(0.003, 0.008, (0, 0, 0.9 * r * 1.75 + 0.004), "brown")]
  if kind == "orange":
    r = uniform(rng, 0.035, 0.04)
    return [mesh(ellipsoid(r, r, r, z_cut=-0.8), "orange"),
            cyl(0.004, 0.0015, (0, 0, 1.8 * r), "dark_green")]
  if kind == "lemon":
    rx = uniform(rng, 0.042, 0.048)
    return [mesh(ellipsoid(rx, 0.7 * rx, 0.7 * rx, z_cut=-0.8), "yellow"),
            sphere(0.006, (rx - 0.002, 0, 0.56 * rx), "yellow")]
  if kind == "pear":
    r = uniform(rng, 0.034, 0.04)
    return [mesh(ellipsoid(r, r, r, z_cut=-0.8), "lime"),
            mesh(ellipsoid(0.62 * r, 0.62 * r, 0.8 * r, z_cut=-1.0, cz=1.8 * r), "lime"),
            cyl(0.003, 0.01, (0, 0, 2.55 * r), "brown")]
  # banana: tapered segments along an arc in the xy plane, resting on flattened undersides
  length = uniform(rng, 0.17, 0.2)
  radius = length / 1.3  # of the arc
  angles = np.linspace(-0.65, 0.65, 6)
  thick = np.array([0.010, 0.016, 0.019, 0.019, 0.015, 0.009])
  centers = np.stack([radius * np.sin(angles), radius * (1 - np.cos(angles))], axis=1)
  parts = []
  for k in range(5):
    pts = []
    for j in (k, k + 1):
      tangent = np.array([math.cos(angles[j]), math.sin(angles[j])])
      normal = np.array([-tangent[1], tangent[0]])
      for t in np.linspace(0, 2 * math.pi, 10, endpoint=False):
        xy = centers[j] + normal * thick[j] * math.cos(t)
        z = thick[j] + thick[j] * math.sin(t) * 0.9
        pts.append((xy[0], xy[1], max(z, 0.3 * thick[j])))
    parts.append(mesh(np.array(pts), "yellow"))
  parts[0], parts[2] = parts[2], parts[0]
  for j in (0, 5):
    parts.append(sphere(0.005, (centers[j][0], centers[j][1], thick[j]), "brown"))
  return parts


def _pitcher(rng, main, accent, v):
  r = uniform(rng, 0.05, 0.062)
  h = uniform(rng, 0.17, 0.21)
  spout = [(-r + 0.01, -0.012), (-r - 0.02, -0.004), (-r - 0.02, 0.004), (-r + 0.01, 0.012)]
  return [mesh(frustum(r, r * uniform(rng, 0.85, 1.0), h, n=24), main),
          cyl(r * 0.8, 0.0008, (0, 0, h), accent),
          mesh(prism(spout, h - 0.03, h), main)] + handle(
              r * 0.85, r + 0.035, h * 0.25, h * 0.9, 0.016, 0.012, main)


def _teapot(rng, main, accent, v):
  r = uniform(rng, 0.06, 0.072)
  rz = 0.75 * r
  hb = 2 * rz * 0.9
  spout_len = 0.07
  ang = math.radians(45)
  spout_quat = quat_axis_angle((0, 1, 0), -ang)  # z axis -> (-sin, 0, cos)
  sx = -r - spout_len / 2 * math.sin(ang) + 0.012
  return [mesh(ellipsoid(r, r, rz, z_cut=-0.8), main),
          cyl(0.45 * r, 0.006, (0, 0, hb + 0.004), accent),
          sphere(0.011, (0, 0, hb + 0.014), accent),
          cyl(0.01, spout_len / 2, (sx, 0, rz * 0.8 + spout_len / 2 * math.cos(ang)), main,
              spout_quat)] + handle(r * 0.8, r + 0.04, rz * 0.4, rz * 1.5, 0.014, 0.011, main)


def _can_drink(rng, main, accent, v):
  r, h = ((0.033, 0.122), (0.029, 0.155), (0.033, 0.1))[v % 3]
  r *= uniform(rng, 0.98, 1.02)
  h *= uniform(rng, 0.98, 1.02)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(r * 0.8, 0.0008, (0, 0, h), "silver"),
          box(0.008, 0.005, 0.0006, (r * 0.35, 0, h + 0.0014), shade("silver", 0.7))]


# Each category's environments, palettes (main colours cycled over instances, accents),
# mass range (kg) and builder.
CATEGORIES = (
    Category("plate", ("dining",), ("white", "cream", "light_blue", "mint", "beige", "white"),
             ("blue", "gold", "green", "red", "brown", "navy"), (0.3, 0.6), _plate),
    Category("bowl", ("dining", "coffee"), ("white", "red", "blue", "cream", "green", "black"),
             ("cream", "white", "light_blue", "brown", "mint", "gray"), (0.2, 0.45), _bowl),
    Category("cup", ("dining", "coffee", "office"),
             ("white", "light_blue", "pink", "cream", "yellow", "teal"),
             ("coffee", "tea", "coffee", "tea", "coffee", "water"), (0.1, 0.25), _cup),
    Category("glass", ("dining", "coffee"),
             ("water", "light_blue", "mint", "silver", "lavender", "water"),
             ("white", "water", "white", "water", "white", "orange"), (0.15, 0.3), _glass),
    Category("fork", ("dining",), ("steel", "black", "gold", "white", "wood", "steel"),
             ("steel",) * 6, (0.03, 0.05), _fork),
    Category("knife", ("dining",), ("black", "wood", "steel", "white", "brown", "dark_gray"),
             ("steel",) * 6, (0.05, 0.09), _knife),
    Category("spoon", ("dining",), ("steel", "gold", "black", "white", "wood", "steel"),
             ("steel",) * 6, (0.03, 0.05), _spoon),
    Category("fruit", ("dining",), ("red", "orange", "yellow", "yellow", "lime", "lime"),
             ("brown",) * 6, (0.1, 0.2), _fruit),
    Category("pitcher", ("dining",), ("white", "blue", "water", "cream", "teal", "red"),
             ("water", "white", "white", "water", "white", "orange"), (0.5, 0.9), _pitcher),
    Category("teapot", ("dining", "coffee"), ("white", "brown", "blue", "green", "red", "black"),
             ("gold", "cream", "white", "cream", "white", "dark_gray"), (0.5, 0.9), _teapot),
    Category("can_drink", ("dining", "coffee", "office"),
             ("red", "blue", "green", "silver", "orange", "purple"),
             ("white", "silver", "yellow", "blue", "white", "yellow"), (0.33, 0.4), _can_drink),
)
