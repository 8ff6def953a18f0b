"""A category of the object kit (``Category``) and the draw its builders size parts with."""

from __future__ import annotations

import dataclasses
from typing import Callable

from tsjax.world.scene import Part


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


def uniform(rng, a, b) -> float:
  """One size drawn from U(a, b) (metres) with the instance's generator ``rng``."""
  return float(rng.uniform(a, b))
