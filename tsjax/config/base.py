"""The config error and the checks every config shares."""

from __future__ import annotations

SCHEDULES = ("constant", "warmup_cosine")
RENDERERS = ("pybullet", "mujoco")
DTYPES = ("float32", "bfloat16")  # compute dtypes of the networks; parameters stay float32


class ConfigError(ValueError):
  """A config value or a config file is not valid; the message names the key."""


def _check(ok: bool, message: str) -> None:
  if not ok:
    raise ConfigError(message)


def _check_size(size, where: str) -> None:
  _check(isinstance(size, tuple) and len(size) == 2
         and all(isinstance(v, int) and v >= 32 for v in size),
         f"{where}: expected (H, W), two integers >= 32, got {size!r}")
