"""The procedural object kit: parametric categories of tabletop objects built from primitives.

Every category is a generator ``(rng, instance_id) -> parts, mass`` whose parts live in the
body frame of ``tsjax.world.scene`` (origin at the centre of the footprint on the table, z up,
long footprint axis along +x). ``instances(category)`` draws a fixed, deterministic list of
instances (seeded by a CRC32 of the category name, so every process sees the same kit), and
marks the held-out ones ``unseen`` (the validation split and the paper's Mixed evaluation,
§VI-A): about 20 % of each category's instances, and every instance of ``UNSEEN_CATEGORIES``.

Conventions that other modules rely on:
  * ``parts[0]`` is the body's main part; ``recolor`` repaints every part sharing its colour.
  * Sizes are realistic metres; every footprint is at most ``MAX_FOOTPRINT`` long, and the
    footprint's long side is along body x.
  * ``mesh`` parts hold only the points of a convex hull; ``hull_faces`` triangulates them
    for renderers that need faces.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import zlib
from typing import Callable

import numpy as np

from tsjax import names
from tsjax.geometry import quat_axis_angle, quat_to_matrix
from tsjax.world.scene import Instance, Part

MAX_FOOTPRINT = 0.36  # metres, longest allowed footprint side
MAX_PARTS = 16  # parts per body (PyBullet's limit for one compound shape)
INSTANCES_PER_CATEGORY = 6
UNSEEN_FRACTION = 0.2  # share of each category's instances held out
UNSEEN_CATEGORIES = ("razor", "comb", "candle")  # whole categories held out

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
  """An unknown category, instance id or split."""


# ----------------------------------------------------------------------------------------
# Geometry helpers (all in the body frame, metres).


def _rgba(color: str | tuple[float, ...], alpha: float = 1.0) -> Rgba:
  rgb = COLORS[color] if isinstance(color, str) else tuple(color)[:3]
  return (float(rgb[0]), float(rgb[1]), float(rgb[2]), float(alpha))


def _shade(color: str | tuple[float, ...], f: float) -> tuple[float, float, float]:
  """Darker (f < 1) or lighter (f > 1, towards white) version of a colour."""
  rgb = np.array(_rgba(color)[:3])
  out = rgb * f if f <= 1.0 else rgb + (1.0 - rgb) * (f - 1.0)
  return tuple(float(v) for v in np.clip(out, 0.0, 1.0))


Q_X = quat_axis_angle((0, 1, 0), math.pi / 2)  # turns a part's z axis onto body +x
Q_Y = quat_axis_angle((1, 0, 0), -math.pi / 2)  # turns a part's z axis onto body +y


def _box(hx, hy, hz, pos, color, quat=(0.0, 0.0, 0.0, 1.0)) -> Part:
  return Part("box", (float(hx), float(hy), float(hz)), _f3(pos), tuple(quat), _rgba(color))


def _cyl(r, hl, pos, color, quat=(0.0, 0.0, 0.0, 1.0)) -> Part:
  return Part("cylinder", (float(r), float(hl)), _f3(pos), tuple(quat), _rgba(color))


def _sphere(r, pos, color) -> Part:
  return Part("sphere", (float(r),), _f3(pos), (0.0, 0.0, 0.0, 1.0), _rgba(color))


def _mesh(vertices, color, pos=(0.0, 0.0, 0.0)) -> Part:
  v = np.asarray(vertices, float)
  verts = tuple((round(float(a), 6), round(float(b), 6), round(float(c), 6)) for a, b, c in v)
  return Part("mesh", (), _f3(pos), (0.0, 0.0, 0.0, 1.0), _rgba(color), verts)


def _f3(p) -> tuple[float, float, float]:
  return (float(p[0]), float(p[1]), float(p[2]))


def _ring(rx, ry, z, n, cx=0.0, cy=0.0) -> np.ndarray:
  t = np.linspace(0.0, 2 * math.pi, n, endpoint=False)
  return np.stack([cx + rx * np.cos(t), cy + ry * np.sin(t), np.full(n, z)], axis=1)


def _frustum(r_bot, r_top, h, n=20, sy=1.0, z0=0.0) -> np.ndarray:
  """Points of a (possibly elliptic, sy = ry/rx) truncated cone from z0 to z0 + h."""
  return np.concatenate([_ring(r_bot, r_bot * sy, z0, n), _ring(r_top, r_top * sy, z0 + h, n)])


def _prism(polygon_xy, z0, z1) -> np.ndarray:
  """Points of a vertical prism over a convex polygon [(x, y), ...]."""
  p = np.asarray(polygon_xy, float)
  lo = np.concatenate([p, np.full((len(p), 1), z0)], axis=1)
  hi = np.concatenate([p, np.full((len(p), 1), z1)], axis=1)
  return np.concatenate([lo, hi])


def _rounded_rect(lx, ly, r, n=4) -> np.ndarray:
  """Convex polygon of a rectangle with full sides (lx, ly) and corner radius r."""
  r = min(r, lx / 2 - 1e-4, ly / 2 - 1e-4)
  pts = []
  for cx, cy, a0 in ((lx / 2 - r, ly / 2 - r, 0.0), (-lx / 2 + r, ly / 2 - r, 90.0),
                     (-lx / 2 + r, -ly / 2 + r, 180.0), (lx / 2 - r, -ly / 2 + r, 270.0)):
    for k in range(n + 1):
      a = math.radians(a0 + 90.0 * k / n)
      pts.append((cx + r * math.cos(a), cy + r * math.sin(a)))
  return np.array(pts)


def _ellipsoid(rx, ry, rz, z_cut=-1.0, n_lat=7, n_lon=16, cz=None) -> np.ndarray:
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


def _handle(x_in, x_out, z_lo, z_hi, width, bar, color) -> list[Part]:
  """A C-shaped handle on the +x side: two arms from x_in to x_out and an upright grip."""
  hw = width / 2
  arm = bar / 2
  return [
      _box((x_out - x_in) / 2, hw, arm, ((x_in + x_out) / 2, 0, z_hi - arm), color),
      _box((x_out - x_in) / 2, hw, arm, ((x_in + x_out) / 2, 0, z_lo + arm), color),
      _box(arm, hw, (z_hi - z_lo) / 2, (x_out - arm, 0, (z_lo + z_hi) / 2), color),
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
    ring = _ring(r, r, 0.0, 24)[:, :2]
    local = np.concatenate([np.c_[ring, np.full(24, -hl)], np.c_[ring, np.full(24, hl)]])
    if part.kind == "capsule":
      local = np.concatenate([local, [[0, 0, -hl - r], [0, 0, hl + r]],
                              _ellipsoid(r, r, r, z_cut=-1.0, cz=hl),
                              _ellipsoid(r, r, r, z_cut=-1.0, cz=-hl)])
  elif part.kind == "sphere":
    r = part.size[0]
    local = _ellipsoid(r, r, r, z_cut=-1.0, n_lat=8, n_lon=16, cz=0.0)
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


def _translate(part: Part, d) -> Part:
  return dataclasses.replace(part, pos=tuple(float(a + b) for a, b in zip(part.pos, d)))


def _finish(category: str, instance_id: int, parts: list[Part], mass: float,
            unseen: bool) -> Instance:
  """Recentre the parts on their footprint (z = 0 at the bottom) and fill in the sizes."""
  if len(parts) > MAX_PARTS:
    raise ObjectKitError(f"{category} #{instance_id} has {len(parts)} parts (max {MAX_PARTS})")
  pts = np.concatenate([part_points(p) for p in parts])
  lo, hi = pts.min(0), pts.max(0)
  shift = (-(lo[0] + hi[0]) / 2, -(lo[1] + hi[1]) / 2, -lo[2])
  parts = tuple(_translate(p, shift) for p in parts)
  ext = hi - lo
  return Instance(category=category, instance_id=instance_id, parts=parts,
                  mass=round(float(mass), 4),
                  footprint=(round(float(ext[0]), 5), round(float(ext[1]), 5)),
                  height=round(float(ext[2]), 5), unseen=unseen)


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


# ----------------------------------------------------------------------------------------
# Category generators: (rng, main colour, accent colour, instance id) -> parts, parts[0] the
# main body. Sizes are drawn from realistic ranges (metres).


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
      _mesh(_frustum(r * 0.72, r, h, n=28), main),
      _cyl(r * _u(rng, 0.6, 0.7), 0.0008, (0, 0, h), accent if v % 2 else _shade(main, 0.9)),
  ]


def _bowl(rng, main, accent, v):
  r = _u(rng, 0.065, 0.09)
  h = _u(rng, 0.05, 0.075)
  return [
      _mesh(_frustum(r * _u(rng, 0.5, 0.6), r, h, n=24), main),
      _cyl(r * 0.86, 0.0008, (0, 0, h), accent),
  ]


def _cup(rng, main, accent, v):
  r = _u(rng, 0.036, 0.045)
  h = _u(rng, 0.06, 0.1)
  parts = [_mesh(_frustum(r * _u(rng, 0.65, 0.8), r, h, n=20), main),
           _cyl(r * 0.85, 0.0008, (0, 0, h), accent)]
  if v % 3 != 2:  # teacup with a handle (else a paper cup)
    parts += _handle(r * 0.75, r + 0.022, h * 0.3, h * 0.85, 0.008, 0.006, main)
  return parts


def _mug(rng, main, accent, v):
  r = _u(rng, 0.038, 0.045)
  h = _u(rng, 0.085, 0.105)
  return [_cyl(r, h / 2, (0, 0, h / 2), main),
          _cyl(r - 0.004, 0.0008, (0, 0, h), accent)] + _handle(
              r - 0.004, r + _u(rng, 0.024, 0.03), h * 0.2, h * 0.85, 0.012, 0.009, main)


def _glass(rng, main, accent, v):
  if v % 3 == 2:  # wine glass: foot, stem and bowl
    r = _u(rng, 0.036, 0.042)
    stem = _u(rng, 0.06, 0.08)
    bowl_h = _u(rng, 0.07, 0.09)
    return [_mesh(_frustum(r * 0.6, r, bowl_h, n=20, z0=stem + 0.003), main),
            _cyl(0.034, 0.0015, (0, 0, 0.0015), main),
            _cyl(0.004, stem / 2, (0, 0, stem / 2 + 0.003), main),
            _cyl(r * 0.88, 0.0008, (0, 0, stem + 0.003 + bowl_h), accent)]
  r = _u(rng, 0.032, 0.04)
  h = _u(rng, 0.1, 0.14)
  return [_mesh(_frustum(r * _u(rng, 0.75, 0.9), r, h, n=20), main),
          _cyl(r * 0.88, 0.0008, (0, 0, h), accent)]


def _fork(rng, main, accent, v):
  length = _u(rng, 0.17, 0.2)
  wh = _u(rng, 0.012, 0.016)
  wide = _u(rng, 0.024, 0.03)
  t = 0.004
  x0 = -length / 2
  lh, ln, lp = 0.58 * length, 0.08 * length, 0.1 * length
  lt = length - lh - ln - lp
  head = "steel" if v % 3 else main
  parts = [_box(lh / 2, wh / 2, t / 2, (x0 + lh / 2, 0, t / 2), main),
           _box(ln / 2, wh * 0.35, t / 2, (x0 + lh + ln / 2, 0, t / 2), head),
           _box(lp / 2, wide / 2, t / 2, (x0 + lh + ln + lp / 2, 0, t / 2), head)]
  tine = wide / 7
  for k in range(4):
    y = -wide / 2 + tine / 2 + k * 2 * tine
    parts.append(_box(lt / 2, tine / 2, t / 2, (length / 2 - lt / 2, y, t / 2), head))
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
  return [_box(lh / 2, wh / 2, th / 2, (-length / 2 + lh / 2, 0, th / 2), main),
          _mesh(_prism(blade, 0.0, 0.002), "steel", pos=(x0, 0, 0))]


def _spoon(rng, main, accent, v):
  length = _u(rng, 0.16, 0.19)
  bl = _u(rng, 0.05, 0.062)
  bw = _u(rng, 0.034, 0.042)
  lh = length - bl * 0.92
  wh = _u(rng, 0.01, 0.014)
  t = 0.004
  head = "steel" if v % 3 else main
  bowl = np.concatenate([_ring(bl / 2 * 0.75, bw / 2 * 0.75, 0.0, 16),
                         _ring(bl / 2, bw / 2, 0.009, 16)])
  return [_box(lh / 2, wh / 2, t / 2, (-length / 2 + lh / 2, 0, t / 2), main),
          _mesh(bowl, head, pos=(length / 2 - bl / 2, 0, 0))]


_FRUITS = ("apple", "orange", "banana", "lemon", "pear", "apple")


def _fruit(rng, main, accent, v):
  kind = _FRUITS[v % len(_FRUITS)]
  if kind == "apple":
    r = _u(rng, 0.036, 0.042)
    color = "red" if v == 0 else "lime"
    body = _mesh(_ellipsoid(r, r, 0.9 * r, z_cut=-0.75), color)
    return [body, _cyl(0.003, 0.008, (0, 0, 0.9 * r * 1.75 + 0.004), "brown")]
  if kind == "orange":
    r = _u(rng, 0.035, 0.04)
    return [_mesh(_ellipsoid(r, r, r, z_cut=-0.8), "orange"),
            _cyl(0.004, 0.0015, (0, 0, 1.8 * r), "dark_green")]
  if kind == "lemon":
    rx = _u(rng, 0.042, 0.048)
    return [_mesh(_ellipsoid(rx, 0.7 * rx, 0.7 * rx, z_cut=-0.8), "yellow"),
            _sphere(0.006, (rx - 0.002, 0, 0.56 * rx), "yellow")]
  if kind == "pear":
    r = _u(rng, 0.034, 0.04)
    return [_mesh(_ellipsoid(r, r, r, z_cut=-0.8), "lime"),
            _mesh(_ellipsoid(0.62 * r, 0.62 * r, 0.8 * r, z_cut=-1.0, cz=1.8 * r), "lime"),
            _cyl(0.003, 0.01, (0, 0, 2.55 * r), "brown")]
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
    parts.append(_mesh(np.array(pts), "yellow"))
  parts[0], parts[2] = parts[2], parts[0]
  for j in (0, 5):
    parts.append(_sphere(0.005, (centers[j][0], centers[j][1], thick[j]), "brown"))
  return parts


def _pitcher(rng, main, accent, v):
  r = _u(rng, 0.05, 0.062)
  h = _u(rng, 0.17, 0.21)
  spout = [(-r + 0.01, -0.012), (-r - 0.02, -0.004), (-r - 0.02, 0.004), (-r + 0.01, 0.012)]
  return [_mesh(_frustum(r, r * _u(rng, 0.85, 1.0), h, n=24), main),
          _cyl(r * 0.8, 0.0008, (0, 0, h), accent),
          _mesh(_prism(spout, h - 0.03, h), main)] + _handle(
              r * 0.85, r + 0.035, h * 0.25, h * 0.9, 0.016, 0.012, main)


def _teapot(rng, main, accent, v):
  r = _u(rng, 0.06, 0.072)
  rz = 0.75 * r
  hb = 2 * rz * 0.9
  spout_len = 0.07
  ang = math.radians(45)
  spout_quat = quat_axis_angle((0, 1, 0), -ang)  # z axis -> (-sin, 0, cos)
  sx = -r - spout_len / 2 * math.sin(ang) + 0.012
  return [_mesh(_ellipsoid(r, r, rz, z_cut=-0.8), main),
          _cyl(0.45 * r, 0.006, (0, 0, hb + 0.004), accent),
          _sphere(0.011, (0, 0, hb + 0.014), accent),
          _cyl(0.01, spout_len / 2, (sx, 0, rz * 0.8 + spout_len / 2 * math.cos(ang)), main,
               spout_quat)] + _handle(r * 0.8, r + 0.04, rz * 0.4, rz * 1.5, 0.014, 0.011, main)


def _can_drink(rng, main, accent, v):
  r, h = ((0.033, 0.122), (0.029, 0.155), (0.033, 0.1))[v % 3]
  r *= _u(rng, 0.98, 1.02)
  h *= _u(rng, 0.98, 1.02)
  return [_cyl(r, h / 2, (0, 0, h / 2), main),
          _cyl(r * 0.8, 0.0008, (0, 0, h), "silver"),
          _box(0.008, 0.005, 0.0006, (r * 0.35, 0, h + 0.0014), _shade("silver", 0.7))]


def _remote(rng, main, accent, v):
  length = _u(rng, 0.16, 0.2)
  w = _u(rng, 0.04, 0.05)
  h = _u(rng, 0.018, 0.024)
  parts = [_box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
           _cyl(0.005, 0.001, (length / 2 - 0.015, w / 4, h + 0.001), "red"),
           _cyl(0.011, 0.001, (length * 0.12, 0, h + 0.001), accent)]
  for row in range(3):
    for col in (-1, 1):
      parts.append(_box(0.005, 0.006, 0.001, (-length * 0.1 - row * 0.018, col * w / 4,
                                               h + 0.001), accent))
  return parts


def _book(rng, main, accent, v):
  length = _u(rng, 0.2, 0.26)
  w = _u(rng, 0.14, 0.18)
  h = _u(rng, 0.02, 0.045)
  return [_box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          _box(length / 2 - 0.003, w / 2 - 0.003, h / 2 - 0.003, (0, 0.003, h / 2), "cream"),
          _box(length / 2, 0.008, 0.0006, (0, -w / 2 + 0.008, h + 0.0006), _shade(main, 0.6)),
          _box(length * 0.3, w * 0.28, 0.0006, (length * 0.1, 0.01, h + 0.0006), accent)]


def _magazine(rng, main, accent, v):
  length = _u(rng, 0.26, 0.29)
  w = _u(rng, 0.2, 0.215)
  h = _u(rng, 0.004, 0.008)
  return [_box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          _box(length * 0.3, w * 0.4, 0.0006, (-length * 0.12, 0, h + 0.0006), accent),
          _box(length * 0.07, w * 0.45, 0.0006, (length * 0.38, 0, h + 0.0006), "white")]


def _coaster(rng, main, accent, v):
  h = _u(rng, 0.004, 0.007)
  if v % 2:
    s = _u(rng, 0.045, 0.05)
    return [_box(s, s, h / 2, (0, 0, h / 2), main),
            _box(s * 0.75, s * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]
  r = _u(rng, 0.045, 0.052)
  return [_cyl(r, h / 2, (0, 0, h / 2), main), _cyl(r * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]


def _candle(rng, main, accent, v):
  r = _u(rng, 0.03, 0.04)
  h = _u(rng, 0.06, 0.12)
  parts = [_cyl(r, h / 2, (0, 0, h / 2), main),
           _cyl(0.0025, 0.006, (0, 0, h + 0.006), "black")]
  if v % 3 == 1:  # in a jar
    parts.insert(1, _cyl(r * 0.85, 0.0008, (0, 0, h), "ivory"))
  return parts


def _marker(rng, main, accent, v):
  length = _u(rng, 0.12, 0.14)
  r = _u(rng, 0.008, 0.0105)
  cap = 0.045
  lb = length - cap
  return [_cyl(r + 0.0006, cap / 2, (length / 2 - cap / 2, 0, r), main, Q_X),
          _cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), accent, Q_X),
          _cyl(r * 0.7, 0.003, (-length / 2 + 0.003, 0, r), main, Q_X),
          _box(0.015, 0.002, 0.002, (length / 2 - 0.022, 0, 2 * r + 0.0015), main)]


def _stapler(rng, main, accent, v):
  length = _u(rng, 0.13, 0.17)
  w = _u(rng, 0.035, 0.045)
  hb = 0.012
  return [_box(length * 0.48, w * 0.42, 0.009, (length * 0.02, 0, hb + 0.003 + 0.009), main),
          _box(length / 2, w / 2, hb / 2, (0, 0, hb / 2), accent),
          _box(0.012, w * 0.38, 0.0015, (-length / 2 + 0.014, 0, hb + 0.0015), accent),
          _box(0.01, w * 0.2, 0.001, (length * 0.4, 0, hb + 0.021 + 0.001), "silver")]


def _scissors(rng, main, accent, v):
  bl = _u(rng, 0.085, 0.11)
  ring_r = _u(rng, 0.017, 0.022)
  ang = math.radians(_u(rng, 6, 10))
  ring_x = -0.035 - ring_r
  parts = []
  for side in (1, -1):
    cy = side * (ring_r + 0.003)
    for k in range(6):  # hexagonal finger rings (a body has at most MAX_PARTS parts)
      a = 2 * math.pi * (k + 0.5) / 6
      seg = 2 * ring_r * math.sin(math.pi / 6)
      parts.append(_box(seg / 2 + 0.0015, 0.0025, 0.003,
                        (ring_x + ring_r * math.cos(a), cy + ring_r * math.sin(a), 0.003),
                        main, quat_axis_angle((0, 0, 1), a + math.pi / 2)))
    arm_len = 0.035 - ring_r * 0.2
    parts.append(_box(arm_len / 2, 0.003, 0.003,
                      (-arm_len / 2, side * 0.006, 0.003), main, quat_axis_angle((0, 0, 1), -side * 0.25)))
  blade = [(-0.004, -0.006), (0, -0.007), (bl, -0.001), (bl, 0.001), (0, 0.007),
           (-0.004, 0.006)]
  for side, z0 in ((1, 0.0), (-1, 0.002)):
    pts = _prism(blade, z0, z0 + 0.002)
    rot = np.array([[math.cos(side * ang), -math.sin(side * ang)],
                    [math.sin(side * ang), math.cos(side * ang)]])
    pts[:, :2] = pts[:, :2] @ rot.T
    parts.append(_mesh(pts, "steel"))
  return parts


def _glue(rng, main, accent, v):
  if v % 3 == 2:  # glue bottle with a nozzle
    r = _u(rng, 0.016, 0.02)
    h = _u(rng, 0.07, 0.09)
    return [_cyl(r, h / 2, (0, 0, h / 2), main),
            _mesh(_frustum(r * 0.8, 0.003, 0.025, n=12, z0=h), accent)]
  r = _u(rng, 0.012, 0.016)
  h = _u(rng, 0.08, 0.1)
  return [_cyl(r, h * 0.35, (0, 0, h * 0.35), main),
          _cyl(r + 0.0008, h * 0.15, (0, 0, h * 0.85), accent)]


def _laptop(rng, main, accent, v):
  length = _u(rng, 0.3, 0.34)
  depth = _u(rng, 0.2, 0.22)
  screen = _u(rng, 0.19, 0.21)
  tilt = math.radians(_u(rng, 12, 20))
  hb = 0.018
  q = quat_axis_angle((1, 0, 0), tilt)
  cy = -depth / 2 - screen / 2 * math.sin(tilt)
  cz = hb + screen / 2 * math.cos(tilt)
  return [_box(length / 2, depth / 2, hb / 2, (0, 0, hb / 2), main),
          _box(length / 2 - 0.01, 0.004, screen / 2, (0, cy, cz), main, q),
          _box(length / 2 - 0.025, depth * 0.22, 0.0006, (0, -depth * 0.12, hb + 0.0006),
               "black"),
          _box(0.04, depth * 0.13, 0.0006, (0, depth * 0.3, hb + 0.0006), _shade(main, 0.8))]


def _keyboard(rng, main, accent, v):
  length = _u(rng, 0.3, 0.35)
  w = _u(rng, 0.11, 0.14)
  h = _u(rng, 0.016, 0.022)
  parts = [_box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  rows = 5
  pitch = (w - 0.016) / (rows + 0.0)
  for k in range(rows):
    y = w / 2 - 0.008 - pitch * (k + 0.5)
    half = length / 2 - 0.01 if k < rows - 1 else length * 0.2
    parts.append(_box(half, pitch * 0.38, 0.002, (0, y, h + 0.002), accent))
  return parts


def _mouse(rng, main, accent, v):
  length = _u(rng, 0.1, 0.12)
  w = _u(rng, 0.055, 0.065)
  h = _u(rng, 0.03, 0.04)
  return [_mesh(_ellipsoid(length / 2, w / 2, h, z_cut=0.0), main),
          _cyl(0.006, 0.003, (length * 0.25, 0, h * 0.92), accent, Q_Y),
          _box(length * 0.14, 0.0008, 0.002, (length * 0.32, 0, h * 0.78), accent)]


def _pen(rng, main, accent, v):
  length = _u(rng, 0.135, 0.15)
  r = _u(rng, 0.0045, 0.006)
  tip = 0.018
  lb = length - tip
  tip_pts = np.concatenate([_ring(r, r, 0.0, 12), _ring(0.001, 0.001, tip, 12)])
  tip_pts = tip_pts[:, [2, 1, 0]]  # the cone along +x
  return [_cyl(r, lb / 2, (-length / 2 + lb / 2, 0, r), main, Q_X),
          _mesh(tip_pts, accent, pos=(length / 2 - tip, 0, r)),
          _box(0.02, 0.0015, 0.0015, (-length / 2 + 0.03, 0, 2 * r + 0.001), accent)]


def _bottle(rng, main, accent, v):
  r = _u(rng, 0.03, 0.038)
  h = _u(rng, 0.18, 0.24)
  hb = 0.65 * h
  hs = 0.15 * h
  rn = 0.013
  hn = h - hb - hs - 0.015
  return [_cyl(r, hb / 2, (0, 0, hb / 2), main),
          _mesh(_frustum(r, rn, hs, n=20, z0=hb), main),
          _cyl(rn, hn / 2, (0, 0, hb + hs + hn / 2), main),
          _cyl(rn + 0.0015, 0.0075, (0, 0, h - 0.0075), accent),
          _cyl(r + 0.0008, hb * 0.25, (0, 0, hb * 0.55), accent)]


def _soap(rng, main, accent, v):
  length = _u(rng, 0.08, 0.1)
  w = _u(rng, 0.05, 0.06)
  h = _u(rng, 0.022, 0.03)
  return [_mesh(_prism(_rounded_rect(length, w, 0.015), 0.0, h), main),
          _mesh(_prism(_rounded_rect(length * 0.6, w * 0.5, 0.008), h, h + 0.001),
                _shade(main, 1.35))]


def _soap_dish(rng, main, accent, v):
  length = _u(rng, 0.12, 0.14)
  w = _u(rng, 0.085, 0.1)
  hb = 0.006
  rim_h = _u(rng, 0.012, 0.018)
  t = 0.005
  parts = [_mesh(_prism(_rounded_rect(length, w, 0.015), 0.0, hb), main),
           _box(length / 2 - 0.01, t / 2, rim_h / 2, (0, w / 2 - t / 2, rim_h / 2), main),
           _box(length / 2 - 0.01, t / 2, rim_h / 2, (0, -w / 2 + t / 2, rim_h / 2), main),
           _box(t / 2, w / 2 - 0.01, rim_h / 2, (length / 2 - t / 2, 0, rim_h / 2), main),
           _box(t / 2, w / 2 - 0.01, rim_h / 2, (-length / 2 + t / 2, 0, rim_h / 2), main)]
  for k in (-1, 0, 1):
    parts.append(_box(length / 2 - 0.015, 0.003, 0.002, (0, k * w * 0.22, hb + 0.002),
                      accent))
  return parts


def _cleanser(rng, main, accent, v):
  length = _u(rng, 0.085, 0.1)
  w = _u(rng, 0.05, 0.06)
  h = _u(rng, 0.17, 0.2)
  neck_h = 0.02
  head = 0.035
  return [_mesh(_prism(_rounded_rect(length, w, 0.018), 0.0, h), main),
          _cyl(0.014, neck_h / 2, (-length * 0.1, 0, h + neck_h / 2), accent),
          _box(head / 2 + 0.015, 0.014, 0.015, (-length * 0.1 + 0.01, 0, h + neck_h + 0.015),
               accent),
          _box(0.006, 0.008, 0.018, (-length * 0.1 + 0.02, 0, h + neck_h - 0.012), accent),
          _box(length * 0.3, 0.0006 + w * 0.0, 0.04, (0, -w / 2 - 0.0006, h * 0.45), "white")]


def _lotion(rng, main, accent, v):
  r = _u(rng, 0.03, 0.035)
  h = _u(rng, 0.13, 0.16)
  return [_cyl(r, h / 2, (0, 0, h / 2), main),
          _cyl(0.014, 0.008, (0, 0, h + 0.008), accent),
          _cyl(0.004, 0.012, (0, 0, h + 0.028), "white"),
          _box(0.02, 0.007, 0.006, (0.014, 0, h + 0.044), "white")]


def _shampoo(rng, main, accent, v):
  length = _u(rng, 0.065, 0.08)
  w = _u(rng, 0.038, 0.045)
  h = _u(rng, 0.16, 0.19)
  cap_h = 0.025
  return [_mesh(_prism(_rounded_rect(length, w, 0.016), 0.0, h), main),
          _mesh(_prism(_rounded_rect(length * 0.55, w * 0.75, 0.01), h, h + cap_h), accent),
          _box(0.0006, w * 0.35, h * 0.25, (length / 2 + 0.0006, 0, h * 0.45), "white")]


def _toothpaste(rng, main, accent, v):
  length = _u(rng, 0.15, 0.175)
  w = _u(rng, 0.034, 0.04)
  hgt = _u(rng, 0.026, 0.032)
  cap = 0.016
  body = length - cap
  ring = _ring(hgt / 2, w / 2, 0.0, 16)[:, [2, 1, 0]]  # yz ellipse at x = 0
  ring[:, 2] += hgt / 2
  crimp = np.array([[-body, -0.024, 0.0], [-body, 0.024, 0.0], [-body, -0.024, 0.004],
                    [-body, 0.024, 0.004]])
  pts = np.concatenate([ring + np.array([-0.01, 0, 0]), ring, crimp])
  return [_mesh(pts, main, pos=(length / 2 - cap, 0, 0)),
          _cyl(0.011, cap / 2, (length / 2 - cap / 2, 0, hgt / 2), accent, Q_X),
          _box(0.004, 0.024, 0.0025, (-length / 2 + 0.004, 0, 0.0025), _shade(main, 0.85))]


def _toothbrush(rng, main, accent, v):
  length = _u(rng, 0.17, 0.19)
  lh = 0.68 * length
  ln = 0.17 * length
  lhead = length - lh - ln
  w = _u(rng, 0.011, 0.014)
  x0 = -length / 2
  return [_box(lh / 2, w / 2, 0.005, (x0 + lh / 2, 0, 0.005), main),
          _box(ln / 2, w * 0.3, 0.003, (x0 + lh + ln / 2, 0, 0.003), main),
          _box(lhead / 2, w / 2, 0.003, (length / 2 - lhead / 2, 0, 0.003), main),
          _box(lhead / 2 - 0.001, w / 2 - 0.001, 0.005, (length / 2 - lhead / 2, 0, 0.011),
               accent)]


def _razor(rng, main, accent, v):
  lh = _u(rng, 0.11, 0.125)
  r = _u(rng, 0.006, 0.008)
  head_w = _u(rng, 0.036, 0.044)
  hx = 0.008
  return [_cyl(r, lh / 2, (-hx - lh / 2 + 0.005, 0, r), main, Q_X),
          _box(hx, head_w / 2, 0.006, (0, 0, 0.006), accent),
          _box(hx * 0.4, head_w / 2 - 0.002, 0.0008, (0, 0, 0.0128), "silver")]


def _comb(rng, main, accent, v):
  length = _u(rng, 0.15, 0.19)
  spine_w = _u(rng, 0.009, 0.012)
  tooth = _u(rng, 0.018, 0.025)
  t = 0.003
  parts = [_box(length / 2, spine_w / 2, t, (0, tooth / 2, t), main)]
  n = 12
  pitch = (length - 0.01) / n
  for k in range(n):
    x = -length / 2 + 0.005 + pitch * (k + 0.5)
    parts.append(_box(pitch * 0.25, tooth / 2, t * 0.7,
                      (x, -spine_w / 2 + 0.0005, t * 0.7), main))
  return parts


def _towel(rng, main, accent, v):
  length = _u(rng, 0.2, 0.28)
  w = _u(rng, 0.12, 0.17)
  h = _u(rng, 0.025, 0.045)
  parts = [_box(length / 2, w / 2, h / 2, (0, 0, h / 2), main)]
  for s in (-1, 1):
    parts.append(_box(0.008, w / 2, 0.0006, (s * length * 0.36, 0, h + 0.0006), accent))
  return parts


# The kit. Palettes keep categories apart (a fork is steel, a soap pastel, a book bold).
_CATEGORY_LIST = (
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

CATEGORIES: dict[str, Category] = {c.name: c for c in _CATEGORY_LIST}
CATEGORY_NAMES: tuple[str, ...] = tuple(CATEGORIES)  # fixed order: the catalog's index
ENVIRONMENTS: dict[str, tuple[str, ...]] = {
    env: tuple(c.name for c in _CATEGORY_LIST if env in c.environments)
    for env in names.BASE_ENVIRONMENTS
}
ENVIRONMENTS["mixed"] = CATEGORY_NAMES


def _seed(category: str) -> int:
  return zlib.crc32(category.encode("utf-8"))


def _unseen_ids(category: Category, n: int) -> frozenset[int]:
  if category.unseen:
    return frozenset(range(n))
  k = max(1, round(UNSEEN_FRACTION * n))
  order = np.random.default_rng(_seed(category.name) + 1).permutation(n)
  return frozenset(int(i) for i in order[:k])


def _category(name: str) -> Category:
  try:
    return CATEGORIES[name]
  except (KeyError, TypeError):
    raise ObjectKitError(f"unknown category {name!r}") from None


@functools.lru_cache(maxsize=None)
def instances(category: str) -> tuple[Instance, ...]:
  """The fixed, deterministic list of instances of a category."""
  cat = _category(category)
  rng = np.random.default_rng(_seed(category))
  unseen = _unseen_ids(cat, INSTANCES_PER_CATEGORY)
  out = []
  for i in range(INSTANCES_PER_CATEGORY):
    main = cat.palette[i % len(cat.palette)]
    accent = cat.accents[i % len(cat.accents)]
    parts = cat.generator(rng, main, accent, i)
    mass = _u(rng, *cat.mass)
    out.append(_finish(category, i, parts, mass, i in unseen))
  return tuple(out)


def get_instance(category: str, instance_id: int) -> Instance:
  """Instance ``instance_id`` of a category; raises ObjectKitError if there is none."""
  insts = instances(category)
  if not isinstance(instance_id, (int, np.integer)) or not 0 <= instance_id < len(insts):
    raise ObjectKitError(f"category {category!r} has no instance {instance_id!r} "
                         f"(ids 0..{len(insts) - 1})")
  return insts[int(instance_id)]


def split_instances(category: str, split: str = "train") -> tuple[Instance, ...]:
  """The instances of one split: "train" (seen), "unseen" (held out) or "any"."""
  insts = instances(category)
  if split == "any":
    return insts
  if split == "train":
    return tuple(i for i in insts if not i.unseen)
  if split == "unseen":
    return tuple(i for i in insts if i.unseen)
  raise ObjectKitError(f"unknown split {split!r} (train, unseen or any)")


def sample_instance(rng: np.random.Generator, category: str, split: str = "train") -> Instance:
  """A uniformly drawn instance of a category from one split (consumes one draw of rng)."""
  pool = split_instances(category, split)
  if not pool:
    raise ObjectKitError(f"category {category!r} has no {split!r} instances")
  return pool[int(rng.integers(len(pool)))]


def categories_for(environment: str, split: str = "train") -> tuple[str, ...]:
  """Categories of an environment that have instances in ``split``."""
  if environment not in ENVIRONMENTS:
    raise ObjectKitError(f"unknown environment {environment!r} "
                         f"(one of {', '.join(ENVIRONMENTS)})")
  return tuple(c for c in ENVIRONMENTS[environment] if split_instances(c, split))


def recolor(instance: Instance, color: str | tuple[float, float, float]) -> Instance:
  """The instance with its main colour (that of ``parts[0]``) replaced by ``color``
  (a name of ``COLORS`` or an (r, g, b) triple in [0, 1])."""
  if isinstance(color, str):
    if color not in COLORS:
      raise ObjectKitError(f"unknown colour {color!r}")
    rgba = _rgba(color)
  else:
    rgb = tuple(float(c) for c in color)
    if len(rgb) != 3 or not all(0.0 <= c <= 1.0 for c in rgb):
      raise ObjectKitError(f"a colour must be a name or [r, g, b] in [0, 1], got {color!r}")
    rgba = rgb + (1.0,)
  main = instance.parts[0].rgba
  parts = tuple(dataclasses.replace(p, rgba=rgba) if p.rgba == main else p
                for p in instance.parts)
  return dataclasses.replace(instance, parts=parts)


def scale_instance(instance: Instance, s: float) -> Instance:
  """The instance scaled uniformly by ``s`` about its origin (mass by s³)."""
  s = float(s)
  if not s > 0.0:
    raise ObjectKitError(f"scale must be positive, got {s}")

  def scale(p: Part) -> Part:
    pos = tuple(c * s for c in p.pos)
    size = tuple(c * s for c in p.size)
    verts = tuple(tuple(c * s for c in v) for v in p.vertices)
    return dataclasses.replace(p, pos=pos, size=size, vertices=verts)

  return dataclasses.replace(
      instance, parts=tuple(scale(p) for p in instance.parts),
      mass=instance.mass * s ** 3,
      footprint=(instance.footprint[0] * s, instance.footprint[1] * s),
      height=instance.height * s)


def catalog() -> list[dict]:
  """JSON-able description of the kit, one entry per category in ``CATEGORY_NAMES`` order
  (the dataset stores categories as indices into this list)."""
  out = []
  for name in CATEGORY_NAMES:
    cat = CATEGORIES[name]
    out.append({
        "name": name,
        "environments": list(cat.environments),
        "unseen": cat.unseen,
        "instances": [{
            "instance_id": inst.instance_id,
            "unseen": inst.unseen,
            "footprint": [inst.footprint[0], inst.footprint[1]],
            "height": inst.height,
            "mass": inst.mass,
            "num_parts": len(inst.parts),
        } for inst in instances(name)],
    })
  return out
