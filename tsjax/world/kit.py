"""The kit of object categories: one builder per category and the list of categories.

A builder ``(rng, main colour, accent colour, instance id) -> parts`` draws an instance's
sizes from realistic ranges (metres) and returns its parts (``tsjax.world.shapes``), with
``parts[0]`` the main body (``objects.recolor`` repaints every part sharing its colour) and
the footprint's long side along body x. ``CATEGORY_LIST`` gives each category its
environments, palettes, mass range and builder; ``tsjax.world.objects`` draws the instances.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable

import numpy as np

from tsjax.geometry import quat_axis_angle
from tsjax.world.scene import Part
from tsjax.world.shapes import (Q_X, Q_Y, box, cyl, ellipsoid, frustum, handle, mesh, prism,
                                ring, rounded_rect, shade, sphere)


@dataclasses.dataclass(frozen=True)
class Category:
  """A category of the kit: its environments, palette and generator."""

  name: str
  environments: tuple[str, ...]
  palette: tuple[str, ...]  # main colours, cycled over instances
  accents: tuple[str, ...]  # second colours
  mass: tuple[float, float]  # kg range
  generator: Callable[..., list[Part]]
  unseen: bool = False  # the whole category is held out


def _u(rng, a, b) -> float:
  return float(rng.uniform(a, b))


def _plate(rng, main, accent, v):
  r = _u(rng, 0.105, 0.135)
  h = _u(rng, 0.015, 0.022)
  return [
      mesh(frustum(r * 0.72, r, h, n=28), main),
      cyl(r * _u(rng, 0.6, 0.7), 0.0008, (0, 0, h), accent if v % 2 else shade(main, 0.9)),
  ]


def _bowl(rng, main, accent, v):
  r = _u(rng, 0.065, 0.09)
  h = _u(rng, 0.05, 0.075)
  return [
      mesh(frustum(r * _u(rng, 0.5, 0.6), r, h, n=24), main),
      cyl(r * 0.86, 0.0008, (0, 0, h), accent),
  ]


def _cup(rng, main, accent, v):
  r = _u(rng, 0.036, 0.045)
  h = _u(rng, 0.06, 0.1)
  parts = [mesh(frustum(r * _u(rng, 0.65, 0.8), r, h, n=20), main),
           cyl(r * 0.85, 0.0008, (0, 0, h), accent)]
  if v % 3 != 2:  # teacup with a handle (else a paper cup)
    parts += handle(r * 0.75, r + 0.022, h * 0.3, h * 0.85, 0.008, 0.006, main)
  return parts


def _mug(rng, main, accent, v):
  r = _u(rng, 0.038, 0.045)
  h = _u(rng, 0.085, 0.105)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(r - 0.004, 0.0008, (0, 0, h), accent)] + handle(
              r - 0.004, r + _u(rng, 0.024, 0.03), h * 0.2, h * 0.85, 0.012, 0.009, main)


def _glass(rng, main, accent, v):
  if v % 3 == 2:  # wine glass: foot, stem and bowl
    r = _u(rng, 0.036, 0.042)
    stem = _u(rng, 0.06, 0.08)
    bowl_h = _u(rng, 0.07, 0.09)
    return [mesh(frustum(r * 0.6, r, bowl_h, n=20, z0=stem + 0.003), main),
            cyl(0.034, 0.0015, (0, 0, 0.0015), main),
            cyl(0.004, stem / 2, (0, 0, stem / 2 + 0.003), main),
            cyl(r * 0.88, 0.0008, (0, 0, stem + 0.003 + bowl_h), accent)]
  r = _u(rng, 0.032, 0.04)
  h = _u(rng, 0.1, 0.14)
  return [mesh(frustum(r * _u(rng, 0.75, 0.9), r, h, n=20), main),
          cyl(r * 0.88, 0.0008, (0, 0, h), accent)]


def _fork(rng, main, accent, v):
  length = _u(rng, 0.17, 0.2)
  wh = _u(rng, 0.012, 0.016)
  wide = _u(rng, 0.024, 0.03)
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
  length = _u(rng, 0.2, 0.235)
  lh = 0.42 * length
  wh = _u(rng, 0.016, 0.02)
  th = _u(rng, 0.008, 0.012)
  wb = _u(rng, 0.018, 0.024)
  bl = length - lh
  x0 = -length / 2 + lh
  blade = [(0, -wb / 2), (0.7 * bl, -wb / 2), (0.93 * bl, -wb / 4), (bl, wb * 0.3),
           (0.97 * bl, wb / 2), (0, wb / 2)]
  return [box(lh / 2, wh / 2, th / 2, (-length / 2 + lh / 2, 0, th / 2), main),
          mesh(prism(blade, 0.0, 0.002), "steel", pos=(x0, 0, 0))]


def _spoon(rng, main, accent, v):
  length = _u(rng, 0.16, 0.19)
  bl = _u(rng, 0.05, 0.062)
  bw = _u(rng, 0.034, 0.042)
  lh = length - bl * 0.92
  wh = _u(rng, 0.01, 0.014)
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
    r = _u(rng, 0.036, 0.042)
    color = "red" if v == 0 else "lime"
    body = mesh(ellipsoid(r, r, 0.9 * r, z_cut=-0.75), color)
    return [body, cyl(0.003, 0.008, (0, 0, 0.9 * r * 1.75 + 0.004), "brown")]
  if kind == "orange":
    r = _u(rng, 0.035, 0.04)
    return [mesh(ellipsoid(r, r, r, z_cut=-0.8), "orange"),
            cyl(0.004, 0.0015, (0, 0, 1.8 * r), "dark_green")]
  if kind == "lemon":
    rx = _u(rng, 0.042, 0.048)
    return [mesh(ellipsoid(rx, 0.7 * rx, 0.7 * rx, z_cut=-0.8), "yellow"),
            sphere(0.006, (rx - 0.002, 0, 0.56 * rx), "yellow")]
  if kind == "pear":
    r = _u(rng, 0.034, 0.04)
    return [mesh(ellipsoid(r, r, r, z_cut=-0.8), "lime"),
            mesh(ellipsoid(0.62 * r, 0.62 * r, 0.8 * r, z_cut=-1.0, cz=1.8 * r), "lime"),
            cyl(0.003, 0.01, (0, 0, 2.55 * r), "brown")]
  # banana: tapered segments along an arc in the xy plane, resting on flattened undersides
  length = _u(rng, 0.17, 0.2)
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
  r = _u(rng, 0.05, 0.062)
  h = _u(rng, 0.17, 0.21)
  spout = [(-r + 0.01, -0.012), (-r - 0.02, -0.004), (-r - 0.02, 0.004), (-r + 0.01, 0.012)]
  return [mesh(frustum(r, r * _u(rng, 0.85, 1.0), h, n=24), main),
          cyl(r * 0.8, 0.0008, (0, 0, h), accent),
          mesh(prism(spout, h - 0.03, h), main)] + handle(
              r * 0.85, r + 0.035, h * 0.25, h * 0.9, 0.016, 0.012, main)


def _teapot(rng, main, accent, v):
  r = _u(rng, 0.06, 0.072)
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
  r *= _u(rng, 0.98, 1.02)
  h *= _u(rng, 0.98, 1.02)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(r * 0.8, 0.0008, (0, 0, h), "silver"),
          box(0.008, 0.005, 0.0006, (r * 0.35, 0, h + 0.0014), shade("silver", 0.7))]


def _remote(rng, main, accent, v):
  length = _u(rng, 0.16, 0.2)
  w = _u(rng, 0.04, 0.05)
  h = _u(rng, 0.018, 0.024)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
           cyl(0.005, 0.001, (length / 2 - 0.015, w / 4, h + 0.001), "red"),
           cyl(0.011, 0.001, (length * 0.12, 0, h + 0.001), accent)]
  for row in range(3):
    for col in (-1, 1):
      parts.append(box(0.005, 0.006, 0.001, (-length * 0.1 - row * 0.018, col * w / 4,
                                             h + 0.001), accent))
  return parts


def _book(rng, main, accent, v):
  length = _u(rng, 0.2, 0.26)
  w = _u(rng, 0.14, 0.18)
  h = _u(rng, 0.02, 0.045)
  return [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          box(length / 2 - 0.003, w / 2 - 0.003, h / 2 - 0.003, (0, 0.003, h / 2), "cream"),
          box(length / 2, 0.008, 0.0006, (0, -w / 2 + 0.008, h + 0.0006), shade(main, 0.6)),
          box(length * 0.3, w * 0.28, 0.0006, (length * 0.1, 0.01, h + 0.0006), accent)]


def _magazine(rng, main, accent, v):
  length = _u(rng, 0.26, 0.29)
  w = _u(rng, 0.2, 0.215)
  h = _u(rng, 0.004, 0.008)
  return [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          box(length * 0.3, w * 0.4, 0.0006, (-length * 0.12, 0, h + 0.0006), accent),
          box(length * 0.07, w * 0.45, 0.0006, (length * 0.38, 0, h + 0.0006), "white")]


def _coaster(rng, main, accent, v):
  h = _u(rng, 0.004, 0.007)
  if v % 2:
    s = _u(rng, 0.045, 0.05)
    return [box(s, s, h / 2, (0, 0, h / 2), main),
            box(s * 0.75, s * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]
  r = _u(rng, 0.045, 0.052)
  return [cyl(r, h / 2, (0, 0, h / 2), main), cyl(r * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]


def _candle(rng, main, accent, v):
  r = _u(rng, 0.03, 0.04)
  h = _u(rng, 0.06, 0.12)
  parts = [cyl(r, h / 2, (0, 0, h / 2), main),
           cyl(0.0025, 0.006, (0, 0, h + 0.006), "black")]
  if v % 3 == 1:  # in a jar
    parts.insert(1, cyl(r * 0.85, 0.0008, (0, 0, h), "ivory"))
  return parts


def _marker(rng, main, accent, v):
  length = _u(rng, 0.12, 0.14)
  r = _u(rng, 0.008, 0.0105)
  cap = 0.045
  lb = length - cap
  return [cyl(r + 0.0006, cap / 2, (length / 2 - cap / 2, 0, r), main, Q_X),
          cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), accent, Q_X),
          cyl(r * 0.7, 0.003, (-length / 2 + 0.003, 0, r), main, Q_X),
          box(0.015, 0.002, 0.002, (length / 2 - 0.022, 0, 2 * r + 0.0015), main)]


def _stapler(rng, main, accent, v):
  length = _u(rng, 0.13, 0.17)
  w = _u(rng, 0.035, 0.045)
  hb = 0.012
  return [box(length * 0.48, w * 0.42, 0.009, (length * 0.02, 0, hb + 0.003 + 0.009), main),
          box(length / 2, w / 2, hb / 2, (0, 0, hb / 2), accent),
          box(0.012, w * 0.38, 0.0015, (-length / 2 + 0.014, 0, hb + 0.0015), accent),
          box(0.01, w * 0.2, 0.001, (length * 0.4, 0, hb + 0.021 + 0.001), "silver")]


def _scissors(rng, main, accent, v):
  bl = _u(rng, 0.085, 0.11)
  ring_r = _u(rng, 0.017, 0.022)
  ang = math.radians(_u(rng, 6, 10))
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
    r = _u(rng, 0.016, 0.02)
    h = _u(rng, 0.07, 0.09)
    return [cyl(r, h / 2, (0, 0, h / 2), main),
            mesh(frustum(r * 0.8, 0.003, 0.025, n=12, z0=h), accent)]
  r = _u(rng, 0.012, 0.016)
  h = _u(rng, 0.08, 0.1)
  return [cyl(r, h * 0.35, (0, 0, h * 0.35), main),
          cyl(r + 0.0008, h * 0.15, (0, 0, h * 0.85), accent)]


def _laptop(rng, main, accent, v):
  length = _u(rng, 0.3, 0.34)
  depth = _u(rng, 0.2, 0.22)
  screen = _u(rng, 0.19, 0.21)
  tilt = math.radians(_u(rng, 12, 20))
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
  length = _u(rng, 0.3, 0.35)
  w = _u(rng, 0.11, 0.14)
  h = _u(rng, 0.016, 0.022)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  rows = 5
  pitch = (w - 0.016) / (rows + 0.0)
  for k in range(rows):
    y = w / 2 - 0.008 - pitch * (k + 0.5)
    half = length / 2 - 0.01 if k < rows - 1 else length * 0.2
    parts.append(box(half, pitch * 0.38, 0.002, (0, y, h + 0.002), accent))
  return parts


def _mouse(rng, main, accent, v):
  length = _u(rng, 0.1, 0.12)
  w = _u(rng, 0.055, 0.065)
  h = _u(rng, 0.03, 0.04)
  return [mesh(ellipsoid(length / 2, w / 2, h, z_cut=0.0), main),
          cyl(0.006, 0.003, (length * 0.25, 0, h * 0.92), accent, Q_Y),
          box(length * 0.14, 0.0008, 0.002, (length * 0.32, 0, h * 0.78), accent)]


def _pen(rng, main, accent, v):
  length = _u(rng, 0.135, 0.15)
  r = _u(rng, 0.0045, 0.006)
  tip = 0.018
  lb = length - tip
  tip_pts = np.concatenate([ring(r, r, 0.0, 12), ring(0.001, 0.001, tip, 12)])
  tip_pts = tip_pts[:, [2, 1, 0]]  # the cone along +x
  return [cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), main, Q_X),
          mesh(tip_pts, accent, pos=(length / 2 - tip, 0, r)),
          box(0.02, 0.0015, 0.0015, (-length / 2 + 0.03, 0, 2 * r + 0.001), accent)]


def _bottle(rng, main, accent, v):
  r = _u(rng, 0.03, 0.038)
  h = _u(rng, 0.18, 0.24)
  hb = 0.65 * h
  hs = 0.15 * h
  rn = 0.013
  hn = h - hb - hs - 0.015
  return [cyl(r, hb / 2, (0, 0, hb / 2), main),
          mesh(frustum(r, rn, hs, n=20, z0=hb), main),
          cyl(rn, hn / 2, (0, 0, hb + hs + hn / 2), main),
          cyl(rn + 0.0015, 0.0075, (0, 0, h - 0.0075), accent),
          cyl(r + 0.0008, hb * 0.25, (0, 0, hb * 0.55), accent)]


def _soap(rng, main, accent, v):
  length = _u(rng, 0.08, 0.1)
  w = _u(rng, 0.05, 0.06)
  h = _u(rng, 0.022, 0.03)
  return [mesh(prism(rounded_rect(length, w, 0.015), 0.0, h), main),
          mesh(prism(rounded_rect(length * 0.6, w * 0.5, 0.008), h, h + 0.001),
               shade(main, 1.35))]


def _soap_dish(rng, main, accent, v):
  length = _u(rng, 0.12, 0.14)
  w = _u(rng, 0.085, 0.1)
  hb = 0.006
  rim_h = _u(rng, 0.012, 0.018)
  t = 0.005
  parts = [mesh(prism(rounded_rect(length, w, 0.015), 0.0, hb), main),
           box(length / 2 - 0.01, t / 2, rim_h / 2, (0, w / 2 - t / 2, rim_h / 2), main),
           box(length / 2 - 0.01, t / 2, rim_h / 2, (0, -w / 2 + t / 2, rim_h / 2), main),
           box(t / 2, w / 2 - 0.01, rim_h / 2, (length / 2 - t / 2, 0, rim_h / 2), main),
           box(t / 2, w / 2 - 0.01, rim_h / 2, (-length / 2 + t / 2, 0, rim_h / 2), main)]
  for k in (-1, 0, 1):
    parts.append(box(length / 2 - 0.015, 0.003, 0.002, (0, k * w * 0.22, hb + 0.002),
                     accent))
  return parts


def _cleanser(rng, main, accent, v):
  length = _u(rng, 0.085, 0.1)
  w = _u(rng, 0.05, 0.06)
  h = _u(rng, 0.17, 0.2)
  neck_h = 0.02
  head = 0.035
  return [mesh(prism(rounded_rect(length, w, 0.018), 0.0, h), main),
          cyl(0.014, neck_h / 2, (-length * 0.1, 0, h + neck_h / 2), accent),
          box(head / 2 + 0.015, 0.014, 0.015, (-length * 0.1 + 0.01, 0, h + neck_h + 0.015),
              accent),
          box(0.006, 0.008, 0.018, (-length * 0.1 + 0.02, 0, h + neck_h - 0.012), accent),
          box(length * 0.3, 0.0006 + w * 0.0, 0.04, (0, -w / 2 - 0.0006, h * 0.45), "white")]


def _lotion(rng, main, accent, v):
  r = _u(rng, 0.03, 0.035)
  h = _u(rng, 0.13, 0.16)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(0.014, 0.008, (0, 0, h + 0.008), accent),
          cyl(0.004, 0.012, (0, 0, h + 0.028), "white"),
          box(0.02, 0.007, 0.006, (0.014, 0, h + 0.044), "white")]


def _shampoo(rng, main, accent, v):
  length = _u(rng, 0.065, 0.08)
  w = _u(rng, 0.038, 0.045)
  h = _u(rng, 0.16, 0.19)
  cap_h = 0.025
  return [mesh(prism(rounded_rect(length, w, 0.016), 0.0, h), main),
          mesh(prism(rounded_rect(length * 0.55, w * 0.75, 0.01), h, h + cap_h), accent),
          box(0.0006, w * 0.35, h * 0.25, (length / 2 + 0.0006, 0, h * 0.45), "white")]


def _toothpaste(rng, main, accent, v):
  length = _u(rng, 0.15, 0.175)
  w = _u(rng, 0.034, 0.04)
  hgt = _u(rng, 0.026, 0.032)
  cap = 0.016
  body = length - cap
  section = ring(hgt / 2, w / 2, 0.0, 16)[:, [2, 1, 0]]  # yz ellipse at x = 0
  section[:, 2] += hgt / 2
  crimp = np.array([[-body, -0.024, 0.0], [-body, 0.024, 0.0], [-body, -0.024, 0.004],
                    [-body, 0.024, 0.004]])
  pts = np.concatenate([section + np.array([-0.01, 0, 0]), section, crimp])
  return [mesh(pts, main, pos=(length / 2 - cap, 0, 0)),
          cyl(0.011, cap / 2, (length / 2 - cap / 2, 0, hgt / 2), accent, Q_X),
          box(0.004, 0.024, 0.0025, (-length / 2 + 0.004, 0, 0.0025), shade(main, 0.85))]


def _toothbrush(rng, main, accent, v):
  length = _u(rng, 0.17, 0.19)
  lh = 0.68 * length
  ln = 0.17 * length
  lhead = length - lh - ln
  w = _u(rng, 0.011, 0.014)
  x0 = -length / 2
  return [box(lh / 2, w / 2, 0.005, (x0 + lh / 2, 0, 0.005), main),
          box(ln / 2, w * 0.3, 0.003, (x0 + lh + ln / 2, 0, 0.003), main),
          box(lhead / 2, w / 2, 0.003, (length / 2 - lhead / 2, 0, 0.003), main),
          box(lhead / 2 - 0.001, w / 2 - 0.001, 0.005, (length / 2 - lhead / 2, 0, 0.011),
              accent)]


def _razor(rng, main, accent, v):
  lh = _u(rng, 0.11, 0.125)
  r = _u(rng, 0.006, 0.008)
  head_w = _u(rng, 0.036, 0.044)
  hx = 0.008
  return [cyl(r, lh / 2, (-hx - lh / 2 + 0.005, 0, r), main, Q_X),
          box(hx, head_w / 2, 0.006, (0, 0, 0.006), accent),
          box(hx * 0.4, head_w / 2 - 0.002, 0.0008, (0, 0, 0.0128), "silver")]


def _comb(rng, main, accent, v):
  length = _u(rng, 0.15, 0.19)
  spine_w = _u(rng, 0.009, 0.012)
  tooth = _u(rng, 0.018, 0.025)
  t = 0.003
  parts = [box(length / 2, spine_w / 2, t, (0, tooth / 2, t), main)]
  n = 12
  pitch = (length - 0.01) / n
  for k in range(n):
    x = -length / 2 + 0.005 + pitch * (k + 0.5)
    parts.append(box(pitch * 0.25, tooth / 2, t * 0.7,
                     (x, -spine_w / 2 + 0.0005, t * 0.7), main))
  return parts


def _towel(rng, main, accent, v):
  length = _u(rng, 0.2, 0.28)
  w = _u(rng, 0.12, 0.17)
  h = _u(rng, 0.025, 0.045)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  for s in (-1, 1):
    parts.append(box(0.008, w / 2, 0.0006, (s * length * 0.36, 0, h + 0.0006), accent))
  return parts


# The kit. Palettes keep categories apart (a fork is steel, a soap pastel, a book bold).
CATEGORY_LIST = (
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
    Category("remote", ("coffee",), ("black", "dark_gray", "silver", "black", "white", "gray"),
             ("gray", "silver", "dark_gray", "blue", "gray", "white"), (0.1, 0.16), _remote),
    Category("book", ("coffee", "office"), ("navy", "dark_red", "dark_green", "orange", "purple",
                                            "teal"),
             ("gold", "white", "yellow", "black", "cream", "white"), (0.4, 0.9), _book),
    Category("magazine", ("coffee",), ("pink", "cyan", "yellow", "red", "white", "lime"),
             ("blue", "purple", "red", "navy", "orange", "teal"), (0.15, 0.3), _magazine),
    Category("coaster", ("coffee",), ("cork", "black", "wood", "teal", "white", "gray"),
             ("brown", "gray", "cream", "white", "blue", "black"), (0.02, 0.06), _coaster),
    Category("candle", ("coffee", "dining", "bathroom"),
             ("ivory", "red", "lavender", "cream", "dark_green", "peach"),
             ("black",) * 6, (0.15, 0.5), _candle, unseen=True),
    Category("mug", ("coffee", "office"), ("red", "blue", "white", "yellow", "black", "green"),
             ("coffee", "coffee", "tea", "coffee", "white", "coffee"), (0.3, 0.4), _mug),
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
    Category("soap", ("bathroom",), ("pink", "mint", "lavender", "cream", "peach", "light_blue"),
             ("white",) * 6, (0.08, 0.14), _soap),
    Category("soap_dish", ("bathroom",), ("white", "light_blue", "wood", "gray", "mint",
                                          "beige"),
             ("gray", "white", "brown", "white", "teal", "white"), (0.08, 0.2), _soap_dish),
    Category("cleanser", ("bathroom",), ("blue", "green", "yellow", "white", "cyan", "orange"),
             ("white", "white", "red", "blue", "white", "white"), (0.4, 0.8), _cleanser),
    Category("lotion", ("bathroom",), ("cream", "white", "peach", "light_blue", "mint", "pink"),
             ("gold", "silver", "white", "navy", "green", "purple"), (0.2, 0.4), _lotion),
    Category("shampoo", ("bathroom",), ("teal", "purple", "orange", "navy", "lime", "red"),
             ("white", "black", "white", "silver", "green", "white"), (0.3, 0.5), _shampoo),
    Category("toothpaste", ("bathroom",), ("white", "red", "blue", "green", "white", "teal"),
             ("red", "white", "white", "white", "blue", "white"), (0.1, 0.15), _toothpaste),
    Category("toothbrush", ("bathroom",), ("blue", "green", "pink", "white", "purple", "orange"),
             ("white", "white", "white", "blue", "white", "white"), (0.015, 0.025),
             _toothbrush),
    Category("razor", ("bathroom",), ("orange", "blue", "black", "pink", "silver", "green"),
             ("white", "white", "dark_gray", "white", "black", "white"), (0.02, 0.04), _razor,
             unseen=True),
    Category("comb", ("bathroom",), ("black", "brown", "pink", "blue", "gray", "purple"),
             ("black",) * 6, (0.01, 0.03), _comb, unseen=True),
    Category("towel", ("bathroom",), ("white", "light_blue", "pink", "beige", "navy", "mint"),
             ("blue", "white", "white", "brown", "white", "teal"), (0.3, 0.6), _towel),
)
