"""Physics helpers on PyBullet DIRECT: settle a scene, find overlapping objects.

``settle`` is what makes a generated scene physically plausible: every object is dropped from
``DROP`` above its resting height at its (x, y, yaw) and simulated until all are at rest (or a
step budget runs out); the returned scene has z and the full orientation filled in.
Footprints (``footprint_polygon``) are the instance's footprint rectangle rotated by its yaw;
they serve the cheap 2-D overlap tests (a scene spec's start, a scenario's draw). Whether an
object is off the table is ``tsjax.world.bounds.off_workspace``, on its true shape;
``off_table`` is that rule, by the name tests/render/test_render.py calls.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pybullet as pb

from tsjax.geometry import yaw_from_quat
from tsjax.render import pybullet as rpb
from tsjax.world.scene import PlacedObject, Scene

DROP = 0.002  # metres above the resting height an object is released from
TIME_STEP = 1.0 / 240.0
MAX_STEPS = 120  # default step budget of settle (0.5 s)
CHECK_EVERY = 4  # steps between rest checks
REST_LINEAR = 0.005  # m/s: below this (and REST_ANGULAR) a body is at rest
REST_ANGULAR = 0.05  # rad/s
TOUCH_TOL = 1e-3  # metres of penetration still counted as resting contact, not overlap
FRICTION = 0.7


def footprint_polygon(placed: PlacedObject, margin: float = 0.0) -> np.ndarray:
  """[4, 2] corners (x, y, counter-clockwise) of the object's footprint rectangle on the
  table, grown by ``margin`` on every side."""
  lx, ly = placed.instance.footprint
  hx, hy = lx / 2 + margin, ly / 2 + margin
  yaw = math.radians(placed.yaw if placed.quat is None else yaw_from_quat(placed.quat))
  c, s = math.cos(yaw), math.sin(yaw)
  local = np.array([[hx, hy], [-hx, hy], [-hx, -hy], [hx, -hy]])
  return local @ np.array([[c, s], [-s, c]]) + np.array([placed.x, placed.y])


def polygons_intersect(a: np.ndarray, b: np.ndarray) -> bool:
  """Whether two convex polygons [K, 2] overlap with positive area (separating axis test;
  polygons that only touch along an edge do not intersect)."""
  for poly in (a, b):
    edges = np.roll(poly, -1, axis=0) - poly
    normals = np.stack([-edges[:, 1], edges[:, 0]], axis=1)
    pa, pb_ = a @ normals.T, b @ normals.T  # [K, E] projections
    if np.any((pa.max(0) <= pb_.min(0) + 1e-12) | (pb_.max(0) <= pa.min(0) + 1e-12)):
      return False
  return True


def footprint_overlaps(scene: Scene, margin: float = 0.0) -> list[tuple[int, int]]:
  """Pairs (i, j), i < j, whose footprint rectangles (grown by margin / 2 each) intersect."""
  polys = [footprint_polygon(o, margin / 2) for o in scene.objects]
  return [(i, j) for i in range(len(polys)) for j in range(i + 1, len(polys))
          if polygons_intersect(polys[i], polys[j])]


class World:
  """A PyBullet DIRECT client with the table, reused across calls (shapes are cached)."""

  def __init__(self, table_z: float = 0.0):
    self.table_z = float(table_z)
    self.client = pb.connect(pb.DIRECT)
    self._setup()

  def _setup(self) -> None:
    c = self.client
    pb.setGravity(0, 0, -9.81, physicsClientId=c)
    pb.setPhysicsEngineParameter(fixedTimeStep=TIME_STEP, numSolverIterations=20,
                                 numSubSteps=0, physicsClientId=c)
    self.table, self.floor = rpb.build_table(c, self.table_z)
    self._pool: dict = {}
    pb.changeDynamics(self.table, -1, lateralFriction=FRICTION, physicsClientId=c)

  def _load(self, scene: Scene, lift: float) -> list[int]:
    """Bodies of the scene's objects at their poses (raised by ``lift``), taken from the
    pool of parked bodies (built once per instance and use within a scene)."""
    c = self.client
    if rpb.cached_shapes(c) > rpb.MAX_CACHED_SHAPES:
      pb.resetSimulation(physicsClientId=c)
      rpb.forget_client(c)
      self._setup()
    used: dict = {}
    bodies = []
    for obj in scene.objects:
      inst = obj.instance
      pool = self._pool.setdefault(inst, [])
      k = used.get(inst, 0)
      used[inst] = k + 1
      if k == len(pool):
        body = rpb.build_body(c, obj, self.table_z, visual=False, maximal=True)
        pb.changeDynamics(body, -1, lateralFriction=FRICTION, rollingFriction=1e-4,
                          spinningFriction=1e-3, physicsClientId=c)
        self._clear([body])  # new bodies take the same path as reused ones (determinism)
        pool.append(body)
      body = pool[k]
      pos, quat = rpb.pose_of(obj, self.table_z + lift)
      pb.changeDynamics(body, -1, mass=inst.mass, physicsClientId=c)
      pb.resetBasePositionAndOrientation(body, pos, quat, physicsClientId=c)
      pb.resetBaseVelocity(body, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), physicsClientId=c)
      bodies.append(body)
    return bodies

  def _clear(self, bodies: list[int]) -> None:
    """Park bodies: static (mass 0), each in its own slot far from the table."""
    for body in bodies:
      pb.changeDynamics(body, -1, mass=0.0, physicsClientId=self.client)
      slot = (100.0 + body % 64, 100.0 + body // 64, 0.0)
      pb.resetBasePositionAndOrientation(body, slot, (0, 0, 0, 1), physicsClientId=self.client)
    # Drop the parked bodies' contact pairs now, so no stale contact warm-starts the next
    # scene (Bullet's solver order still depends on history at the 1e-6 level; a fresh
    # World replays a sequence of calls bit for bit).
    pb.performCollisionDetection(physicsClientId=self.client)

  def settle(self, scene: Scene, steps: int = MAX_STEPS) -> Scene:
    """Drop every object from ``DROP`` above its pose and simulate until all rest.

    Args:
      scene: objects at (x, y, yaw); z is the resting height of the body origin (0 on the
        table, higher for an object placed on another); a given quat is kept as the start.
      steps: the step budget (of ``TIME_STEP`` seconds).

    Returns:
      The scene with every object's x, y, z, yaw and quat as simulated.
    """
    c = self.client
    bodies = self._load(scene, DROP)
    try:
      for step in range(1, int(steps) + 1):
        pb.stepSimulation(physicsClientId=c)
        if step % CHECK_EVERY == 0 and step >= 8 and self._at_rest(bodies):
          break
      objects = []
      for obj, body in zip(scene.objects, bodies):
        pos, quat = pb.getBasePositionAndOrientation(body, physicsClientId=c)
        objects.append(dataclasses.replace(
            obj, x=float(pos[0]), y=float(pos[1]), z=float(pos[2]) - self.table_z,
            yaw=yaw_from_quat(quat), quat=tuple(float(q) for q in quat)))
    finally:
      self._clear(bodies)
    return dataclasses.replace(scene, objects=tuple(objects))

  def _at_rest(self, bodies: list[int]) -> bool:
    for body in bodies:
      lin, ang = pb.getBaseVelocity(body, physicsClientId=self.client)
      if (lin[0] ** 2 + lin[1] ** 2 + lin[2] ** 2 > REST_LINEAR ** 2
          or ang[0] ** 2 + ang[1] ** 2 + ang[2] ** 2 > REST_ANGULAR ** 2):
        return False
    return True

  def overlapping_pairs(self, scene: Scene, margin: float = 0.0) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, of objects closer than ``margin`` metres at their poses as given
    (bodies penetrating by more than ``TOUCH_TOL`` when margin = 0). A 2-D AABB check
    skips far pairs before PyBullet's closest-points query."""
    c = self.client
    bodies = self._load(scene, 0.0)
    try:
      boxes = [pb.getAABB(b, physicsClientId=c) for b in bodies]
      pairs = []
      for i in range(len(bodies)):
        for j in range(i + 1, len(bodies)):
          (a0, a1), (b0, b1) = boxes[i], boxes[j]
          if (a0[0] > b1[0] + margin or b0[0] > a1[0] + margin or a0[1] > b1[1] + margin
              or b0[1] > a1[1] + margin):
            continue
          pts = pb.getClosestPoints(bodies[i], bodies[j], distance=margin,
                                    physicsClientId=c)
          if any(p[8] < margin - TOUCH_TOL * (margin <= 0.0) for p in pts):
            pairs.append((i, j))
    finally:
      self._clear(bodies)
    return pairs

  def close(self) -> None:
    if self.client is not None and pb.isConnected(self.client):
      rpb.forget_client(self.client)
      pb.disconnect(self.client)
    self.client = None


_WORLD: World | None = None


def _world() -> World:
  global _WORLD
  if _WORLD is None:
    _WORLD = World()
  return _WORLD


def settle(scene: Scene, steps: int = MAX_STEPS) -> Scene:
  """``World.settle`` on the process-wide world (see there)."""
  return _world().settle(scene, steps)


def overlapping_pairs(scene: Scene, margin: float = 0.0) -> list[tuple[int, int]]:
  """``World.overlapping_pairs`` on the process-wide world (see there)."""
  return _world().overlapping_pairs(scene, margin)
