"""JAX's persistent compilation cache: its folder, the commands' flag, and a second process
finding the first one's programs."""

import os
import subprocess
import sys

import jax
import pytest

from experiments import bench, evaluate, flags, sweep, tidy, train
from tsjax import compile_cache

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# Compiles one program with the cache in argv[1] (min_compile_seconds argv[2], "off": the
# cache disabled) and prints how many compilations were cache hits.
_PROGRAM = """
import sys
import jax, jax.numpy as jnp
from tsjax import compile_cache
hits = []
jax.monitoring.register_event_listener(
    lambda name, **kw: hits.append(name) if name == "/jax/compilation_cache/cache_hits"
    else None)
if sys.argv[2] == "off":
  compile_cache.disable()
else:
  compile_cache.enable(sys.argv[1], min_compile_seconds=float(sys.argv[2]))
f = jax.jit(lambda x: jnp.tanh(x @ x.T).sum(axis=0) * 3.0 + jnp.cumsum(x, axis=1)[0])
print(float(f(jnp.arange(64.0).reshape(8, 8) / 64).sum()), len(hits))
"""


def _run(*args: str, env=None) -> tuple[float, int]:
  path = os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p])
  proc = subprocess.run([sys.executable, "-c", _PROGRAM, *args], capture_output=True,
                        text=True, timeout=300, cwd=ROOT,
                        env={**os.environ, "PYTHONPATH": path, **(env or {})})
  assert proc.returncode == 0, proc.stderr[-2000:]
  value, hits = proc.stdout.split()
  return float(value), int(hits)


@pytest.fixture
def restore_jax_cache_config():
  """This process's cache settings as they were before the test."""
  names = ("jax_enable_compilation_cache", "jax_compilation_cache_dir",
           "jax_persistent_cache_min_compile_time_secs",
           "jax_persistent_cache_min_entry_size_bytes")
  before = {n: getattr(jax.config, n) for n in names}
  yield
  for n, v in before.items():
    jax.config.update(n, v)
  from jax.experimental.compilation_cache import compilation_cache
  compilation_cache.reset_cache()


def test_a_second_process_loads_the_first_ones_programs(tmp_path):
  cache = tmp_path / "cache"
  first, hits_first = _run(str(cache), "0")
  assert hits_first == 0 and os.listdir(cache)  # compiled, and written
  second, hits_second = _run(str(cache), "0")
  assert hits_second >= 1 and second == first  # loaded, and the same program
  entries = sorted(os.listdir(cache))
  _, hits_off = _run(str(cache), "off")
  assert hits_off == 0 and sorted(os.listdir(cache)) == entries


def test_the_folder_and_its_overrides(monkeypatch, tmp_path):
  monkeypatch.delenv(compile_cache.ENV, raising=False)
  monkeypatch.setenv("HOME", str(tmp_path / "home"))
  monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
  assert compile_cache.default_dir() == str(tmp_path / "home" / ".cache" / "tsjax" / "jax")
  monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
  assert compile_cache.default_dir() == str(tmp_path / "xdg" / "tsjax" / "jax")
  monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "mine"))
  assert compile_cache.default_dir() == str(tmp_path / "mine")


def test_the_flag_turns_the_cache_on_and_off(monkeypatch, tmp_path, restore_jax_cache_config):
  monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "flag"))
  args = evaluate.parser().parse_args(["--run", "r", "--out", "o.json"])
  flags.start_compile_cache(args)
  assert jax.config.jax_enable_compilation_cache
  assert jax.config.jax_compilation_cache_dir == str(tmp_path / "flag")
  assert jax.config.jax_persistent_cache_min_compile_time_secs == (
      compile_cache.MIN_COMPILE_SECONDS)
  assert (tmp_path / "flag").is_dir()
  args = evaluate.parser().parse_args(["--run", "r", "--out", "o.json",
                                       "--no-compile-cache"])
  flags.start_compile_cache(args)
  assert not jax.config.jax_enable_compilation_cache


@pytest.mark.parametrize("command", [train, evaluate, sweep, tidy, bench],
                         ids=lambda m: m.__name__.rsplit(".", 1)[-1])
def test_every_command_that_compiles_has_the_flag(command, capsys):
  with pytest.raises(SystemExit) as e:
    command.main(["--help"])
  assert e.value.code == 0 and "--no-compile-cache" in capsys.readouterr().out


@pytest.mark.slow
def test_a_second_evaluation_hits_the_cache_and_starts_faster(tmp_path):
  """One move of one scene at K = 32 with an untrained tiny run, twice in fresh processes:
  the second loads its programs (JAX logs each hit) and takes less wall time."""
  import time
  from tsjax.eval import networks
  run = networks.untrained_run(str(tmp_path / "run"))
  path = os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")] if p])
  env = {**os.environ, "PYTHONPATH": path, compile_cache.ENV: str(tmp_path / "cache"),
         "JAX_LOG_COMPILES": "1"}
  seconds, hits = [], []
  for k in range(2):
    t0 = time.perf_counter()
    proc = subprocess.run(
        [sys.executable, "-m", "experiments.evaluate", "--run", run, "--env", "dining",
         "--scenarios", "1", "--methods", "tsmcts", "--K", "32", "--max-steps", "1",
         "--out", str(tmp_path / f"e{k}.json")], capture_output=True, text=True,
        timeout=900, cwd=ROOT, env=env)
    seconds.append(time.perf_counter() - t0)
    assert proc.returncode == 0, proc.stderr[-2000:]
    hits.append(proc.stderr.count("Persistent compilation cache hit"))
  assert hits[0] == 0 and hits[1] >= 1
  assert seconds[1] < seconds[0]
