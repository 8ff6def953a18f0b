"""Toys shared by the agent's tests: a scorer whose goal is known, a small config, a scene."""

import dataclasses

import jax.numpy as jnp

from tsjax import agent
from tsjax.world import objects
from tsjax.world.scene import PlacedObject, Scene


def left_half_score(rgb, mask):
  """Toy Ψ: the share of object pixels in the image's left half (table y > 0)."""
  del rgb
  w = mask.shape[-1]
  m = mask.astype(jnp.float32)
  return (m * (jnp.arange(w) < w // 2)).sum((-1, -2)) / jnp.maximum(m.sum((-1, -2)), 1.0)


def with_search(config: agent.AgentConfig, **fields) -> agent.AgentConfig:
  """``config`` with fields of its ``plan.search`` replaced."""
  search = dataclasses.replace(config.plan.search, **fields)
  return dataclasses.replace(config, plan=dataclasses.replace(config.plan, search=search))


def with_plan(config: agent.AgentConfig, **fields) -> agent.AgentConfig:
  """``config`` with fields of its ``plan`` (c, lam, stop_xi, depth_axis) replaced."""
  return dataclasses.replace(config, plan=dataclasses.replace(config.plan, **fields))


CFG = with_search(agent.AgentConfig(batch=2, max_objects=3, max_steps=8), num_simulations=32,
                  num_candidates=8)


def two_object_scene(y0=-0.2, y1=-0.2):
  """A mug and a book on the right half (table y < 0), both well inside the table."""
  mug = objects.instances("mug")[0]
  book = objects.instances("book")[0]
  scene = Scene("coffee", (PlacedObject(mug, 0.15, y0, 30.0),
                           PlacedObject(book, -0.1, y1, 70.0)))
  assert agent.failures(scene) == ([], [], [])
  return scene
