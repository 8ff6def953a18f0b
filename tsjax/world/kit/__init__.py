"""The kit of object categories: one builder per category and the list of categories.

A builder ``(rng, main colour, accent colour, instance id) -> parts`` draws an instance's
sizes from realistic ranges (metres, ``category.uniform``) and returns its parts
(``tsjax.world.shapes``), with ``parts[0]`` the main body (``objects.recolor`` repaints every
part sharing its colour) and the footprint's long side along body x. The builders live with
the environment they first serve (``dining``, ``coffee``, ``office``, ``bathroom``); each
module's ``CATEGORIES`` gives its categories their environments, palettes, mass range and
builder (``category.Category``). Palettes keep categories apart (a fork is steel, a soap
pastel, a book bold). ``CATEGORY_LIST`` is the kit in its fixed order (the catalog's index);
``tsjax.world.objects`` draws the instances.
"""

from __future__ import annotations

from tsjax.world.kit import bathroom, coffee, dining, office

CATEGORY_LIST = dining.CATEGORIES + coffee.CATEGORIES + office.CATEGORIES + bathroom.CATEGORIES
