"""Checkpoints: any pytree of arrays plus a JSON config in one ``.npz`` file.

Layout of the file: leaf ``i`` (in ``jax.tree_util`` flatten order) is the member
``leaf_{i:05d}``; the member ``__meta__`` holds a JSON string with the format tag, the
config, every leaf's key path / shape / dtype, and the tree's structure (dicts, lists,
tuples, NamedTuples, None), so ``load`` can rebuild the tree without a template.
"""

from __future__ import annotations

import dataclasses
import importlib
import io
import json
import os
import zipfile

import jax
import numpy as np

FORMAT = "tsjax-checkpoint"
VERSION = 1
_META = "__meta__"


class CheckpointError(ValueError):
  """A checkpoint that is missing, unreadable, or not the one the caller expects."""


def _leaf_name(i: int) -> str:
  return f"leaf_{i:05d}"


def _is_namedtuple(x) -> bool:
  return isinstance(x, tuple) and hasattr(x, "_fields")


def _encode(node, path: str = ""):
  """JSON structure of a tree whose leaves have been replaced by their flat indices."""
  if isinstance(node, int) and not isinstance(node, bool):
    return {"leaf": node}
  if node is None:
    return {"none": None}
  if isinstance(node, dict):
    for k in node:
      if not isinstance(k, str):
        raise CheckpointError(f"checkpoint: dict key {k!r} at {path or 'the root'} is not a str")
    return {"dict": {k: _encode(v, f"{path}[{k!r}]") for k, v in node.items()}}
  if _is_namedtuple(node):
    cls = type(node)
    return {"namedtuple": f"{cls.__module__}:{cls.__qualname__}",
            "fields": {f: _encode(getattr(node, f), f"{path}.{f}") for f in node._fields}}
  if isinstance(node, (list, tuple)):
    kind = "list" if isinstance(node, list) else "tuple"
    return {kind: [_encode(v, f"{path}[{i}]") for i, v in enumerate(node)]}
  raise CheckpointError(f"checkpoint: unsupported pytree node {type(node).__name__} at "
                        f"{path or 'the root'} (use dicts, lists, tuples, NamedTuples)")


def _namedtuple_class(name: str, fields):
  """The NamedTuple class ``module:qualname`` if importable with these fields, else None."""
  module, _, qualname = name.partition(":")
  try:
    obj = importlib.import_module(module)
    for part in qualname.split("."):
      obj = getattr(obj, part)
  except (ImportError, AttributeError):
    return None
  return obj if tuple(getattr(obj, "_fields", ())) == tuple(fields) else None


def _decode(enc, leaves):
  """Inverse of ``_encode`` with the leaf indices resolved in ``leaves``."""
  if isinstance(enc, dict) and set(enc) == {"namedtuple", "fields"}:
    fields = {f: _decode(v, leaves) for f, v in enc["fields"].items()}
    cls = _namedtuple_class(enc["namedtuple"], fields)
    return cls(**fields) if cls is not None else fields
  if not isinstance(enc, dict) or len(enc) != 1:
    raise CheckpointError(f"checkpoint: corrupt structure entry {str(enc)[:60]}")
  (kind, value), = enc.items()
  if kind == "leaf":
    return leaves[value]
  if kind == "none":
    return None
  if kind == "dict":
    return {k: _decode(v, leaves) for k, v in value.items()}
  if kind in ("list", "tuple"):
    items = [_decode(v, leaves) for v in value]
    return items if kind == "list" else tuple(items)
  raise CheckpointError(f"checkpoint: corrupt structure entry {str(enc)[:60]}")


def _jsonable(config) -> dict:
  if dataclasses.is_dataclass(config) and not isinstance(config, type):
    config = dataclasses.asdict(config)
  try:
    return json.loads(json.dumps(config))
  except (TypeError, ValueError) as e:
    raise CheckpointError(f"checkpoint: config is not JSON-serialisable ({e})") from None


def save(path: str | os.PathLike, tree, config: dict | None = None) -> None:
  """Write ``tree`` (a pytree of arrays) and ``config`` (JSON-able dict or dataclass) to
  ``path`` atomically (``path.tmp`` then ``os.replace``)."""
  path = os.fspath(path)
  leaves_with_path, treedef = jax.tree_util.tree_flatten_with_path(tree)
  arrays = [np.asarray(leaf) for _, leaf in leaves_with_path]
  meta = {
      "format": FORMAT, "version": VERSION, "config": _jsonable(config or {}),
      "leaves": [{"path": jax.tree_util.keystr(p), "shape": list(a.shape), "dtype": a.dtype.str}
                 for (p, _), a in zip(leaves_with_path, arrays)],
      "structure": _encode(jax.tree_util.tree_unflatten(treedef, range(len(arrays)))),
  }
  members = {_leaf_name(i): a for i, a in enumerate(arrays)}
  members[_META] = np.array(json.dumps(meta))
  tmp = path + ".tmp"
  try:
    with open(tmp, "wb") as f:
      np.savez(f, **members)
    os.replace(tmp, path)
  except BaseException:
    if os.path.exists(tmp):
      os.remove(tmp)
    raise


def _first_difference(saved, wanted, where: str = ""):
  """(dotted key, saved value, wanted value) of the first difference of two JSON values,
  or None when they are equal; a key missing on one side reads "<missing>"."""
  if isinstance(saved, dict) and isinstance(wanted, dict):
    for k in sorted(set(saved) | set(wanted)):
      key = f"{where}.{k}" if where else str(k)
      if k not in saved or k not in wanted:
        return key, saved.get(k, "<missing>"), wanted.get(k, "<missing>")
      diff = _first_difference(saved[k], wanted[k], key)
      if diff is not None:
        return diff
    return None
  if isinstance(saved, list) and isinstance(wanted, list) and len(saved) == len(wanted):
    for i, (a, b) in enumerate(zip(saved, wanted)):
      diff = _first_difference(a, b, f"{where}[{i}]")
      if diff is not None:
        return diff
    return None
  return None if saved == wanted else (where or "<root>", saved, wanted)


def _read(path: str, arrays: bool = True) -> tuple[dict, list[np.ndarray]]:
  """(meta, leaves) of a checkpoint; with ``arrays=False`` the leaves stay on disk ([])."""
  if not os.path.exists(path):
    raise CheckpointError(f"checkpoint {path}: no such file")
  try:
    with np.load(path, allow_pickle=False) as npz:
      meta = json.loads(str(npz[_META][()]))
      if meta.get("format") != FORMAT:
        raise CheckpointError(f"checkpoint {path}: not a {FORMAT} file")
      if meta.get("version") != VERSION:
        raise CheckpointError(f"checkpoint {path}: version {meta.get('version')} is not "
                              f"{VERSION}")
      if not arrays:
        return meta, []
      arrays = [npz[_leaf_name(i)] for i in range(len(meta["leaves"]))]
  except CheckpointError:
    raise
  except (OSError, EOFError, KeyError, ValueError, TypeError, zipfile.BadZipFile,
          io.UnsupportedOperation) as e:
    first_line = (str(e).splitlines() or [""])[0]
    raise CheckpointError(f"checkpoint {path}: truncated or corrupt ({type(e).__name__}: "
                          f"{first_line})") from None
  for leaf, a in zip(meta["leaves"], arrays):
    if list(a.shape) != leaf["shape"] or a.dtype.str != leaf["dtype"]:
      raise CheckpointError(f"checkpoint {path}: leaf {leaf['path']} does not match its "
                            f"recorded shape/dtype (corrupt file)")
  return meta, arrays


def read_config(path: str | os.PathLike) -> dict:
  """The config saved with a checkpoint, without reading its arrays.

  Raises:
    CheckpointError: missing file, or not a checkpoint of this format and version.
  """
  return _read(os.fspath(path), arrays=False)[0]["config"]


def load(path: str | os.PathLike, like=None, config: dict | None = None):
  """Read a checkpoint written by ``save``.

  Args:
    path: the file.
    like: optional template pytree; the stored tree must have its structure, leaf shapes
      and dtypes, and is returned with ``like``'s exact node types.
    config: optional expected config; the stored one must equal it.

  Returns:
    (tree, config): the tree's leaves are numpy arrays; without ``like`` NamedTuples are
    rebuilt when their class is importable (else they come back as dicts).

  Raises:
    CheckpointError: missing or truncated/corrupt file, a config that differs from
      ``config`` (naming the first differing key), or a tree that differs from ``like``
      (naming the first differing leaf path).
  """
  path = os.fspath(path)
  meta, arrays = _read(path)
  if config is not None:
    wanted = _jsonable(config)
    diff = _first_difference(meta["config"], wanted)
    if diff is not None:
      key, saved, expected = diff
      raise CheckpointError(f"checkpoint {path}: config differs at {key!r}: saved {saved!r}, "
                            f"expected {expected!r}")
  if like is None:
    return _decode(meta["structure"], arrays), meta["config"]
  like_leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
  saved_paths = [leaf["path"] for leaf in meta["leaves"]]
  for i, (p, leaf) in enumerate(like_leaves):
    name = jax.tree_util.keystr(p)
    if i >= len(saved_paths) or saved_paths[i] != name:
      found = saved_paths[i] if i < len(saved_paths) else "no more leaves"
      raise CheckpointError(f"checkpoint {path}: structure differs at leaf {name} (the "
                            f"checkpoint has {found})")
    want_shape = tuple(getattr(leaf, "shape", np.shape(leaf)))
    want_dtype = np.dtype(getattr(leaf, "dtype", None) or np.result_type(leaf))
    if arrays[i].shape != want_shape or arrays[i].dtype != want_dtype:
      raise CheckpointError(f"checkpoint {path}: leaf {name} is {arrays[i].dtype}"
                            f"{list(arrays[i].shape)}, expected {want_dtype}{list(want_shape)}")
  if len(saved_paths) > len(like_leaves):
    raise CheckpointError(f"checkpoint {path}: structure differs: extra leaf "
                          f"{saved_paths[len(like_leaves)]}")
  try:
    tree = jax.tree_util.tree_unflatten(treedef, arrays)
  except (ValueError, TypeError) as e:
    raise CheckpointError(f"checkpoint {path}: structure differs from like ({e})") from None
  return tree, meta["config"]
