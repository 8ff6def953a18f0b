"""Configs to and from JSON, and single fields set by a dotted key (``--set KEY=VALUE``)."""

from __future__ import annotations

import dataclasses
import json
import types
import typing
from typing import Any, Mapping

from tsjax.config.base import ConfigError
from tsjax.config.train import TrainConfig


def to_dict(config) -> dict:
  """A JSON-able dict of a config dataclass (tuples become lists)."""

  def plain(v):
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
      return {f.name: plain(getattr(v, f.name)) for f in dataclasses.fields(v)}
    if isinstance(v, (tuple, list)):
      return [plain(x) for x in v]
    if isinstance(v, Mapping):
      return {str(k): plain(x) for k, x in v.items()}
    return v

  return plain(config)


def from_dict(d: Mapping, cls: type = TrainConfig):
  """Rebuild a config of type ``cls`` from ``to_dict``'s output.

  Raises:
    ConfigError: on an unknown key or a value of the wrong type (the message names it).
  """
  return _build(cls, d, cls.__name__)


def _build(cls, d, where: str):
  if not isinstance(d, Mapping):
    raise ConfigError(f"{where}: expected an object, got {type(d).__name__}")
  names = [f.name for f in dataclasses.fields(cls)]
  unknown = [k for k in d if k not in names]
  if unknown:
    raise ConfigError(f"{where}: unknown key {unknown[0]!r}")
  hints = typing.get_type_hints(cls)
  kwargs = {name: _coerce(hints[name], d[name], f"{where}.{name}") for name in names
            if name in d}
  return cls(**kwargs)


def _coerce(hint, value, where: str):
  if hint is Any:
    return value
  if isinstance(hint, type) and dataclasses.is_dataclass(hint):
    return _build(hint, value, where)
  origin = typing.get_origin(hint)
  if origin in (typing.Union, types.UnionType):
    if value is None and type(None) in typing.get_args(hint):
      return None
    hint = next(a for a in typing.get_args(hint) if a is not type(None))
    return _coerce(hint, value, where)
  if origin is tuple:
    if not isinstance(value, (list, tuple)):
      raise ConfigError(f"{where}: expected a list, got {type(value).__name__}")
    args = typing.get_args(hint)
    if len(args) == 2 and args[1] is Ellipsis:
      args = (args[0],) * len(value)
    if len(args) != len(value):
      raise ConfigError(f"{where}: expected {len(args)} values, got {len(value)}")
    return tuple(_coerce(a, v, f"{where}[{i}]") for i, (a, v) in enumerate(zip(args, value)))
  if hint is float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
      raise ConfigError(f"{where}: expected a number, got {value!r}")
    return float(value)
  if hint in (int, bool, str):
    if type(value) is not hint:
      raise ConfigError(f"{where}: expected {hint.__name__}, got {value!r}")
    return value
  return value


def parse_assignment(text: str) -> tuple[str, Any]:
  """``"KEY=VALUE"`` -> (KEY, VALUE), VALUE read as JSON where it is JSON (``8``, ``1e-3``,
  ``true``, ``null``, ``[96, 128]``) and as a plain string otherwise (``warmup_cosine``)."""
  key, eq, raw = text.partition("=")
  if not eq or not key.strip():
    raise ConfigError(f"--set {text!r}: expected KEY=VALUE (e.g. scorer.width=8)")
  try:
    value = json.loads(raw)
  except json.JSONDecodeError:
    value = raw
  return key.strip(), value


def override(config, assignments, defaults: Mapping[str, Any] | None = None):
  """The config with fields set by dotted keys, ``[("scorer.width", 8), ...]`` in order,
  each value checked against its field's type as ``from_dict`` does, and the whole config
  checked once at the end (so ``scorer.size`` and ``data.size`` can change together).
  ``defaults`` maps a top-level key whose config is None (e.g. ``"policy"``) to the config
  whose fields are then set.

  Raises:
    ConfigError: an unknown key or a value of the wrong type (the message names the key).
  """
  d, where = to_dict(config), type(config).__name__
  for key, value in assignments:
    parts = key.split(".")
    node = d
    for k, part in enumerate(parts):
      if not isinstance(node, dict):
        raise ConfigError(f"{'.'.join(parts[:k])}: not a config with fields "
                          f"(set {'.'.join(parts[:k])}=VALUE instead)")
      if part not in node:
        raise ConfigError(f"{'.'.join(parts[:k + 1])}: unknown key (known here: "
                          f"{', '.join(sorted(node))})")
      if k == len(parts) - 1:
        node[part] = value
      else:
        if node[part] is None and k == 0 and defaults and part in defaults:
          node[part] = to_dict(defaults[part])
        node = node[part]
  return _build(type(config), d, where)
