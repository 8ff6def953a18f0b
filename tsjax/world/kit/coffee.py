"""The kit's builders of the coffee table: remotes, books, magazines, coasters, candles and
mugs (several also stand elsewhere: each ``Category`` names its environments)."""

from __future__ import annotations

from tsjax.world.kit.category import Category, uniform
from tsjax.world.shapes import box, cyl, handle, shade


def _mug(rng, main, accent, v):
  r = uniform(rng, 0.038, 0.045)
  h = uniform(rng, 0.085, 0.105)
  return [cyl(r, h / 2, (0, 0, h / 2), main),
          cyl(r - 0.004, 0.0008, (0, 0, h), accent)] + handle(
              r - 0.004, r + uniform(rng, 0.024, 0.03), h * 0.2, h * 0.85, 0.012, 0.009, main)


def _remote(rng, main, accent, v):
  length = uniform(rng, 0.16, 0.2)
  w = uniform(rng, 0.04, 0.05)
  h = uniform(rng, 0.018, 0.024)
  parts = [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
           cyl(0.005, 0.001, (length / 2 - 0.015, w / 4, h + 0.001), "red"),
           cyl(0.011, 0.001, (length * 0.12, 0, h + 0.001), accent)]
  for row in range(3):
    for col in (-1, 1):
      parts.append(box(0.005, 0.006, 0.001, (-length * 0.1 - row * 0.018, col * w / 4,
                                             h + 0.001), accent))
  return parts


def _book(rng, main, accent, v):
  length = uniform(rng, 0.2, 0.26)
  w = uniform(rng, 0.14, 0.18)
  h = uniform(rng, 0.02, 0.045)
  return [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          box(length / 2 - 0.003, w / 2 - 0.003, h / 2 - 0.003, (0, 0.003, h / 2), "cream"),
          box(length / 2, 0.008, 0.0006, (0, -w / 2 + 0.008, h + 0.0006), shade(main, 0.6)),
          box(length * 0.3, w * 0.28, 0.0006, (length * 0.1, 0.01, h + 0.0006), accent)]


def _magazine(rng, main, accent, v):
  length = uniform(rng, 0.26, 0.29)
  w = uniform(rng, 0.2, 0.215)
  h = uniform(rng, 0.004, 0.008)
  return [box(length / 2, w / 2, h / 2, (0, 0, h / 2), main),
          box(length * 0.3, w * 0.4, 0.0006, (-length * 0.12, 0, h + 0.0006), accent),
          box(length * 0.07, w * 0.45, 0.0006, (length * 0.38, 0, h + 0.0006), "white")]


def _coaster(rng, main, accent, v):
  h = uniform(rng, 0.004, 0.007)
  if v % 2:
    s = uniform(rng, 0.045, 0.05)
    return [box(s, s, h / 2, (0, 0, h / 2), main),
            box(s * 0.75, s * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]
  r = uniform(rng, 0.045, 0.052)
  return [cyl(r, h / 2, (0, 0, h / 2), main), cyl(r * 0.75, 0.0006, (0, 0, h + 0.0006), accent)]


def _candle(rng, main, accent, v):
  r = uniform(rng, 0.03, 0.04)
  h = uniform(rng, 0.06, 0.12)
  parts = [cyl(r, h / 2, (0, 0, h / 2), main),
           cyl(0.0025, 0.006, (0, 0, h + 0.006), "black")]
  if v % 3 == 1:  # in a jar
    parts.insert(1, cyl(r * 0.85, 0.0008, (0, 0, h), "ivory"))
  return parts


# Each category's environments, palettes (main colours cycled over instances, accents),
# mass range (kg) and builder.
CATEGORIES = (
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
)
