"""JAX's persistent compilation cache: programs compiled once are kept on disk, so a later
process (another evaluation, a resumed training run) loads them instead of compiling again.

The commands that compile call ``enable()`` once at start-up (``--no-compile-cache``:
``disable()``). The folder is ``$TSJAX_COMPILE_CACHE`` if set, else
``$XDG_CACHE_HOME/tsjax/jax``, else ``~/.cache/tsjax/jax`` (``default_dir``). Every program
is kept, whatever its compile time and size: the search's and the networks' programs, and
also the small ones of eager array operations (on 2 CPU cores those save about a second of
a warm evaluation's start).
A cache entry is keyed by the program, the JAX version, the device and the XLA flags, so a
folder may be shared by runs of other settings; entries run code, so share it only with
users you trust.
"""

from __future__ import annotations

import os

import jax
from jax.experimental.compilation_cache import compilation_cache

ENV = "TSJAX_COMPILE_CACHE"
MIN_COMPILE_SECONDS = 0.0  # JAX's default, 1 s, skips the faster-compiling programs


def default_dir() -> str:
  """The cache folder: ``$TSJAX_COMPILE_CACHE``, else ``$XDG_CACHE_HOME/tsjax/jax``, else
  ``~/.cache/tsjax/jax``."""
  if os.environ.get(ENV):
    return os.path.abspath(os.path.expanduser(os.environ[ENV]))
  base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
  return os.path.join(os.path.abspath(base), "tsjax", "jax")


def enable(path: str | None = None, min_compile_seconds: float = MIN_COMPILE_SECONDS) -> str:
  """Keep compiled programs in ``path`` (None: ``default_dir()``) and look them up there
  before compiling; returns the folder. It applies to the programs compiled after the
  call, so the commands make it first.

  Args:
    path: the cache folder, made if missing.
    min_compile_seconds: programs that compile faster than this are not written.
  """
  path = os.path.abspath(path or default_dir())
  os.makedirs(path, exist_ok=True)
  compilation_cache.reset_cache()  # JAX opens the folder at the next compilation
  jax.config.update("jax_enable_compilation_cache", True)
  jax.config.update("jax_compilation_cache_dir", path)
  jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
  jax.config.update("jax_persistent_cache_min_entry_size_bytes", -1)  # any size is kept
  return path


def disable() -> None:
  """Neither read nor write the persistent cache in this process (also when JAX's own
  ``JAX_COMPILATION_CACHE_DIR`` is set)."""
  compilation_cache.reset_cache()
  jax.config.update("jax_enable_compilation_cache", False)
