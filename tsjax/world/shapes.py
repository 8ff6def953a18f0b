"""The part builders of the object kit: boxes, cylinders, spheres and convex meshes in the
body frame of ``tsjax.world.scene`` (metres), the point sets meshes are made of (rings,
frustums, prisms, rounded rectangles, ellipsoids), and what renderers and physics read from
a part: ``part_points`` (its bounding hull), ``part_volume`` and ``hull_faces``.

Colours are names of ``COLORS`` (the kit's palette and scene specs' ``"color"``) or (r, g,
b) triples in [0, 1]. ``mesh`` parts hold only the points of a convex hull; ``hull_faces``
triangulates them for renderers that need faces.
"""

from __future__ import annotations

import dataclasses
import functools
import math

import numpy as np

from tsjax.geometry import quat_axis_angle, quat_to_matrix
from tsjax.world.scene import Part

Rgba = tuple[float, float, float, float]

# Named colours for scene specs ("color": "red") and the category palettes.
COLORS: dict[str, tuple[float, float, float]] = {
    "white": (0.95, 0.95, 0.93),
    "cream": (0.96, 0.92, 0.80),
    "ivory": (0.98, 0.96, 0.86),
    "black": (0.08, 0.08, 0.09),
    "gray": (0.50, 0.50, 0.52),
    "dark_gray": (0.25, 0.25, 0.27),
    "silver": (0.78, 0.79, 0.81),
    "steel": (0.66, 0.68, 0.71),
    "gold": (0.85, 0.68, 0.25),
    "red": (0.85, 0.12, 0.12),
    "dark_red": (0.55, 0.06, 0.08),
    "pink": (0.95, 0.55, 0.70),
    "orange": (0.98, 0.52, 0.08),
    "yellow": (0.98, 0.86, 0.12),
    "lime": (0.60, 0.85, 0.20),
    "green": (0.15, 0.62, 0.22),
    "dark_green": (0.08, 0.35, 0.15),
    "teal": (0.05, 0.55, 0.55),
    "cyan": (0.30, 0.80, 0.90),
    "light_blue": (0.62, 0.80, 0.95),
    "blue": (0.12, 0.30, 0.85),
    "navy": (0.08, 0.12, 0.40),
    "purple": (0.50, 0.20, 0.65),
    "lavender": (0.75, 0.68, 0.90),
    "brown": (0.45, 0.28, 0.14),
    "wood": (0.62, 0.42, 0.22),
    "beige": (0.85, 0.77, 0.62),
    "cork": (0.74, 0.58, 0.38),
    "mint": (0.66, 0.90, 0.76),
    "peach": (0.98, 0.76, 0.60),
    "coffee": (0.24, 0.13, 0.06),
    "tea": (0.60, 0.35, 0.10),
    "water": (0.80, 0.90, 0.96),
}


class ObjectKitError(ValueError):
  """An unknown category, instance id, split or colour, or a part the kit cannot build."""


def rgba(color: str | tuple[float, ...], alpha: float = 1.0) -> Rgba:
  """A colour (a name of ``COLORS`` or (r, g, b, ...)) as (r, g, b, alpha)."""
  rgb = COLORS[color] if isinstance(color, str) else tuple(color)[:3]
  return (float(rgb[0]), float(rgb[1]), float(rgb[2]), float(alpha))


def shade(color: str | tuple[float, ...], f: float) -> tuple[float, float, float]:
  """Darker (f < 1) or lighter (f > 1, towards white) version of a colour."""
  rgb = np.array(rgba(color)[:3])
  out = rgb * f if f <= 1.0 else rgb + (1.0 - rgb) * (f - 1.0)
  return tuple(float(v) for v in np.clip(out, 0.0, 1.0))


Q_X = quat_axis_angle((0, 1, 0), math.pi / 2)  # turns a part's z axis onto body +x
Q_Y = quat_axis_angle((1, 0, 0), -math.pi / 2)  # turns a part's z axis onto body +y


def box(hx, hy, hz, pos, color, quat=(0.0, 0.0, 0.0, 1.0)) -> Part:
  """A box of half extents (hx, hy, hz) centred at ``pos``, turned by ``quat``."""
  return Part("box", (float(hx), float(hy), float(hz)), _f3(pos), tuple(quat), rgba(color))


def cyl(r, hl, pos, color, quat=(0.0, 0.0, 0.0, 1.0)) -> Part:
  """A cylinder of radius r and half length hl along its z axis, centred at ``pos``."""
  return Part("cylinder", (float(r), float(hl)), _f3(pos), tuple(quat), rgba(color))


def sphere(r, pos, color) -> Part:
  """A sphere of radius r centred at ``pos``."""
  return Part("sphere", (float(r),), _f3(pos), (0.0, 0.0, 0.0, 1.0), rgba(color))


def mesh(vertices, color, pos=(0.0, 0.0, 0.0)) -> Part:
  """The convex hull of points [V, 3] (rounded to the micrometre), offset by ``pos``."""
  v = np.asarray(vertices, float)
  verts = tuple((round(float(a), 6), round(float(b), 6), round(float(c), 6)) for a, b, c in v)
  return Part("mesh", (), _f3(pos), (0.0, 0.0, 0.0, 1.0), rgba(color), verts)


def _f3(p) -> tuple[float, float, float]:
  return (float(p[0]), float(p[1]), float(p[2]))


def ring(rx, ry, z, n, cx=0.0, cy=0.0) -> np.ndarray:
  """n points [n, 3] of an ellipse of radii (rx, ry) about (cx, cy) at height z."""
  t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
  return np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t), np.full(n, z)], axis=1)


def frustum(r_bot, r_top, h, n=20, sy=1.0, z0=0.0) -> np.ndarray:
  """Points of a (possibly elliptic, sy = ry/rx) truncated cone from z0 to z0 + h."""
  return np.concatenate([ring(r_bot, r_bot * sy, z0, n), ring(r_top, r_top * sy, z0 + h, n)])


def prism(polygon_xy, z0, z1) -> np.ndarray:
  """Points of a vertical prism over a convex polygon [(x, y), ...]."""
  p = np.asarray(polygon_xy, float)
  lo = np.concatenate([p, np.full((len(p), 1), z0)], axis=1)
  hi = np.concatenate([p, np.full((len(p), 1), z1)], axis=1)
  return np.concatenate([lo, hi])


def rounded_rect(lx, ly, r, n=4) -> np.ndarray:
  """Convex polygon of a rectangle with full sides (lx, ly) and corner radius r."""
  r = min(r, lx / 2 - 1e-4, ly / 2 - 1e-4)
  pts = []
  for cx, cy, a0 in ((lx / 2 - r, ly / 2 - r, 0.0), (-lx / 2 + r, ly / 2 - r, 90.0),
                     (-lx / 2 + r, -ly / 2 + r, 180.0), (lx / 2 - r, -ly / 2 + r, 270.0)):
    for k in range(n + 1):
      a = math.radians(a0 + 90.0 * k / n)
      pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
  return np.array(pts)


def ellipsoid(rx, ry, rz, z_cut=-1.0, n_lat=7, n_lon=16, cz=None) -> np.ndarray:
  """Points of an ellipsoid (centre at height cz, default rz·(-z_cut)) whose part below
  z_cut·rz (relative to the centre) is sliced off flat, so it stands on a face."""
  pts = []
  for i in range(n_lat + 1):
    phi = -math.pi / 2 + math.pi * i / n_lat
    s = max(math.sin(phi), z_cut)
    c = math.sqrt(max(0.0, 1.0 - s * s))
    for j in range(n_lon):
      t = 2 * math.pi * j / n_lon
      pts.append((rx * c * math.cos(t), ry * c * math.sin(t), rz * s))
  # The flat cut face.
  c = math.sqrt(max(0.0, 1.0 - z_cut * z_cut))
  for j in range(n_lon):
    t = 2 * math.pi * j / n_lon
    pts.append((rx * c * math.cos(t), ry * c * math.sin(t), rz * z_cut))
  p = np.array(pts)
  p[:, 2] += rz * (-z_cut) if cz is None else cz
  return p


def handle(x_in, x_out, z_lo, z_hi, width, bar, color) -> list[Part]:
  """A C-shaped handle on the +x side: two arms from x_in to x_out and an upright grip."""
  hw = width / 2
  arm = bar / 2
  return [
      box((x_out - x_in) / 2, hw, arm, ((x_in + x_out) / 2, 0, z_hi - arm), color),
      box((x_out - x_in) / 2, hw, arm, ((x_in + x_out) / 2, 0, z_lo + arm), color),
      box(arm, hw, (z_hi - z_lo) / 2, (x_out - arm, 0, (z_lo + z_hi) / 2), color),
  ]


def part_points(part: Part) -> np.ndarray:
  """Points whose convex hull bounds the part, in the body frame (for AABBs)."""
  rot = quat_to_matrix(part.quat)
  if part.kind == "box":
    hx, hy, hz = part.size
    local = np.array([[sx * hx, sy * hy, sz * hz] for sx in (-1, 1) for sy in (-1, 1)
                      for sz in (-1, 1)])
  elif part.kind in ("cylinder", "capsule"):
    r, hl = part.size
    circle = ring(r, r, 0.0, 24)[:, :2]
    local = np.concatenate([np.c_[circle, np.full(24, -hl)], np.c_[circle, np.full(24, hl)]])
    if part.kind == "capsule":
      local = np.concatenate([local, [[0, 0, -hl - r], [0, 0, hl + r]],
                              ellipsoid(r, r, r, z_cut=-1.0, cz=hl),
                              ellipsoid(r, r, r, z_cut=-1.0, cz=-hl)])
  elif part.kind == "sphere":
    r = part.size[0]
    local = ellipsoid(r, r, r, z_cut=-1.0, n_lat=8, n_lon=16, cz=0.0)
  elif part.kind == "mesh":
    local = np.asarray(part.vertices, float)
  else:
    raise ObjectKitError(f"unknown part kind {part.kind!r}")
  return local @ rot.T + np.asarray(part.pos)


def part_volume(part: Part) -> float:
  """Volume of a part in cubic metres (a mesh: 0.6 of its bounding box)."""
  if part.kind == "box":
    return 8.0 * part.size[0] * part.size[1] * part.size[2]
  if part.kind == "cylinder":
    return math.pi * part.size[0] ** 2 * 2 * part.size[1]
  if part.kind == "capsule":
    r, hl = part.size
    return math.pi * r * r * 2 * hl + 4.0 / 3.0 * math.pi * r ** 3
  if part.kind == "sphere":
    return 4.0 / 3.0 * math.pi * part.size[0] ** 3
  p = np.asarray(part.vertices)
  return float(np.prod(p.max(0) - p.min(0))) * 0.6


def translate(part: Part, d) -> Part:
  """The part moved by d (x, y, z)."""
  return dataclasses.replace(part, pos=tuple(float(a + b) for a, b in zip(part.pos, d)))


def hull_faces(vertices) -> np.ndarray:
  """Triangles [F, 3] (indices into ``vertices``, counter-clockwise seen from outside) of the
  convex hull of a point set [V, 3] (Qhull through scipy, a dependency of jax). Interior
  points are not referenced by any face."""
  return _hull_faces_cached(tuple(tuple(float(c) for c in v) for v in vertices))


@functools.lru_cache(maxsize=4096)
def _hull_faces_cached(vertices: tuple) -> np.ndarray:
  from scipy.spatial import ConvexHull, QhullError

  p = np.asarray(vertices, float)
  try:
    hull = ConvexHull(p)
  except (QhullError, ValueError) as e:
    raise ObjectKitError(f"hull_faces: degenerate point set ({e.__class__.__name__})") from None
  faces = hull.simplices.copy()
  a, b, c = p[faces[:, 0]], p[faces[:, 1]], p[faces[:, 2]]
  flip = (np.cross(b - a, c - a) * hull.equations[:, :3]).sum(1) < 0
  faces[flip] = faces[flip][:, ::-1]
  return faces.astype(np.int32)
