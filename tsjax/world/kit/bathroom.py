"""The kit's builders of the bathroom: soaps, soap dishes, cleansers, lotions, shampoos,
toothpaste, toothbrushes, razors, combs and towels."""

from __future__ import annotations

import numpy as np

from tsjax.world.kit.category import Category, uniform
from tsjax.world.shapes import Q_X, box, cyl, mesh, prism, ring, rounded_rect, shade


def _soap(rng, main, accent, v):
  length = uniform(rng, 0.08, 0.1)
  w = uniform(rng, 0.05, 0.06)
  h = uniform(rng, 0.022, 0.03)
  return [mesh(prism(rounded_rect(length, w, 0.015), 0.0, h), main),
          mesh(prism(rounded_rect(length * 0.6, w * 0.5, 0.008), h, h + 0.001),
               shade(main, 1.35))]


def _soap_dish(rng, main, accent, v):
  length = uniform(rng, 0.12, 0.14)
  w = uniform(rng, 0.085, 0.1)
  hb = 0.006
  rim_h = uniform(rng, 0.012, 0.018)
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
  length = uniform(rng, 0.085, 0.1)
  w = uniform(rng, 0.05, 0.06)
  h = uniform(rng, 0.17, 0.2)
  neck_h = 0.02
  head = 0.035
  return [mesh(prism(rounded_rect(length, w, 0.018), 0.0, h), main),
          cyl(0.014, neck_h / 2, (-length * 0.1, 0, h + neck_h / 2), accent),
          box(head / 2 + 0.015, 0.014, 0.015, (-length * 0.1 + 0.01, 0, h + neck_h + 0.015),
              accent),
          box(0.006, 0.008, 0.018, (-length * 0.1 + 0.02, 0, h + neck_h - 0.012), accent),
          box(length * 0.3, 0.0006 + w * 0.0, 0.04, (0, -w / 2 - 0.0006, h * 0.45), "white")]


def _lotion(rng, main, accent, v):
  r = uniform(rng, 0.03, 0.035)
  h = uniform(rng, 0.13, 0.16)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(0.014, 0.008, (0, 0, h + 0.008), accent),
          cyl(0.004, 0.012, (0, 0, h + 0.028), "white"),
          box(0.02, 0.007, 0.006, (0.014, 0, h + 0.044), "white")]


def _shampoo(rng, main, accent, v):
  length = uniform(rng, 0.065, 0.08)
  w = uniform(rng, 0.038, 0.045)
  h = uniform(rng, 0.16, 0.19)
  cap_h = 0.025
  return [mesh(prism(rounded_rect(length, w, 0.016), 0.0, h), main),
          mesh(prism(rounded_rect(length * 0.55, w * 0.75, 0.01), h, h + cap_h), accent),
          box(0.0006, w * 0.35, h * 0.25, (length / 2 + 0.0006, 0, h * 0.45), "white")]


def _toothpaste(rng, main, accent, v):
  length = uniform(rng, 0.15, 0.175)
  w = uniform(rng, 0.034, 0.04)
  hgt = uniform(rng, 0.026, 0.032)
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
  length = uniform(rng, 0.17, 0.19)
  lh = 0.68 * length
  ln = 0.17 * length
  lhead = length - lh - ln
  w = uniform(rng, 0.011, 0.014)
  x0 = -length / 2
  return [box(lh / 2, w / 2, 0.005, (x0 + lh / 2, 0, 0.005), main),
          box(ln / 2, w * 0.3, 0.003, (x0 + lh + ln / 2, 0, 0.003), main),
          box(lhead / 2, w / 2, 0.003, (length / 2 - lhead / 2, 0, 0.003), main),
          box(lhead / 2 - 0.001, w / 2 - 0.001, 0.005, (length / 2 - lhead / 2, 0, 0.011),
              accent)]


def _razor(rng, main, accent, v):
  lh = uniform(rng, 0.11, 0.125)
  r = uniform(rng, 0.006, 0.008)
  head_w = uniform(rng, 0.036, 0.044)
  hx = 0.008
  return [cyl(r, lh / 2, (-hx - lh / 2 + 0.005, 0, r), main, Q_X),
          box(hx, head_w / 2, 0.006, (0, 0, 0.006), accent),
          box(hx * 0.4, head_w / 2 - 0.002, 0.0008, (0, 0, 0.0128), "silver")]


def _comb(rng, main, accent, v):
  length = uniform(rng, 0.15, 0.19)
  spine_w = uniform(rng, 0.009, 0.012)
  tooth = uniform(rng, 0.018, 0.025)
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
  length = uniform(rng, 0.2, 0.28)
  w = uniform(rng, 0.12, 0.17)
  h = uniform(rng, 0.025, 0.045)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  for s in (-1, 1):
    parts.append(box(0.008, w / 2, 0.0006, (s * length * 0.36, 0, h + 0.0006), accent))
  return parts


# Each category's environments, palettes (main colours cycled over instances, accents),
# mass range (kg) and builder.
CATEGORIES = (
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
