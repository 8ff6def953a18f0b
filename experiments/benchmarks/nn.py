"""Benchmark of tsjax.nn: the scorer's ResNet-18 throughput and the small-map im2col gain.

``run(quick) -> dict`` of flat keys (DESIGN.md, "Benchmark JSON"):
  scorer.infer_img_per_s, scorer.train_img_per_s  (width 64), with scorer.size / batch / width;
  scorer.w32.infer_img_per_s, scorer.w32.train_img_per_s  (width 32);
  nn.im2col_speedup_small_map  (lax conv time / im2col time for a 3x3 conv on a 2x2 map);
  nn.pool_grad_speedup  (a width-16 training step with max pooling differentiated by JAX's
  rules for reduce_window ÷ with ``layers.max_pool``'s own gradient; interleaved rounds,
  the median of their ratios);
  scorer.ensemble_img_per_s, scorer.ensemble_split_img_per_s, scorer.ensemble_split_speedup
  (the quick preset's four planner scorers, width 16, stepped in turn on one CPU device and
  side by side on the CPU split into one device per core, ``tsjax.parallel.split_cpu``;
  each in a fresh process, interleaved rounds, the ratio the median of the rounds');
  nn.huge_pages_speedup, nn.page_faults_per_step.huge_pages, nn.page_faults_per_step.glibc
  (the same ensemble side by side, in fresh processes whose heap is on transparent huge
  pages, as the commands' is, ``tsjax.heap``, and glibc's own: images per second on huge
  pages ÷ without, the median of interleaved rounds, and the page faults per member step of
  each; absent where glibc or the kernel cannot lend huge pages).
A 1-output ResNet-18 at 96x128, batch 32, jitted; compilation and warm-up are excluded and
every timed call ends with block_until_ready. The training step is forward + backward + an
Adam update with train-mode batch norm. ``python -m experiments.benchmarks.nn [--quick]``
prints the dict as JSON.
"""

from __future__ import annotations

import contextlib
import os
import statistics
import subprocess
import sys
import time

import jax
import jax.numpy as jnp

from experiments.benchmarks import cli
from tsjax import heap
from tsjax.nn import layers, optim, resnet

SIZE = (96, 128)
BATCH = 32


def _seconds_per_call(fn, args, iters: int, warmup: int = 2) -> float:
  """Median wall time of ``fn(*args)`` over ``iters`` calls, after ``warmup`` calls."""
  for _ in range(warmup):
    jax.block_until_ready(fn(*args))
  times = []
  for _ in range(iters):
    start = time.perf_counter()
    jax.block_until_ready(fn(*args))
    times.append(time.perf_counter() - start)
  return statistics.median(times)


def _scorer_throughput(width: int, infer_iters: int, train_iters: int) -> tuple[float, float]:
  """(inference, training) images per second of a 1-output ResNet-18 of ``width``."""
  key_init, key_x = jax.random.split(jax.random.PRNGKey(0))
  params, state = resnet.init(key_init, resnet.ResNetConfig(num_outputs=1, width=width))
  x = jax.random.normal(key_x, (BATCH, *SIZE, 3), jnp.float32)
  target = jnp.linspace(0.0, 1.0, BATCH)

  infer = jax.jit(lambda p, s, x: resnet.apply(p, s, x, train=False)[0])
  infer_s = _seconds_per_call(infer, (params, state, x), infer_iters)

  opt = optim.adam(1e-4)

  def loss(p, s, x):
    out, new_s = resnet.apply(p, s, x, train=True)
    return jnp.mean(jnp.square(jax.nn.sigmoid(out[:, 0]) - target)), new_s

  @jax.jit
  def train_step(p, s, o, x):
    (_, new_s), grads = jax.value_and_grad(loss, has_aux=True)(p, s, x)
    updates, o = opt.update(grads, o, p)
    return optim.apply_updates(p, updates), new_s, o

  carry = [params, state, opt.init(params)]

  def step(x):  # feeds each step's output to the next, as training does
    carry[:] = train_step(*carry, x)
    return carry[0]

  train_s = _seconds_per_call(step, (x,), train_iters)
  return BATCH / infer_s, BATCH / train_s


@contextlib.contextmanager
def _pooling(fn):
  """``layers.max_pool`` is ``fn`` while the networks are traced in this block."""
  saved, layers.max_pool = layers.max_pool, fn
  try:
    yield
  finally:
    layers.max_pool = saved


def _pool_grad_speedup(rounds: int, iters: int) -> float:
  """Training-step time with ``layers.max_pool_autodiff`` ÷ with ``layers.max_pool``, a
  width-16 ResNet-18 (the quick scorer's), median over interleaved rounds."""
  ratios = []
  for _ in range(rounds):
    with _pooling(layers.max_pool_autodiff):
      _, autodiff = _scorer_throughput(16, 1, iters)
    _, own = _scorer_throughput(16, 1, iters)
    ratios.append(own / autodiff)
  return statistics.median(ratios)


def _im2col_speedup(iters: int) -> float:
  """lax.conv time / im2col time for a 3x3, 512->512 conv on a [32, 2, 2, 512] map (the
  stage-4 map of a 64x64 input)."""
  kx, kw = jax.random.split(jax.random.PRNGKey(1))
  x = jax.random.normal(kx, (BATCH, 2, 2, 512), jnp.float32)
  w = layers.conv_init(kw, 3, 3, 512, 512)
  direct = jax.jit(lambda w, x: layers.conv2d(w, x, 1, 1, im2col=False))
  im2col = jax.jit(lambda w, x: layers.conv2d(w, x, 1, 1, im2col=True))
  return _seconds_per_call(direct, (w, x), iters) / _seconds_per_call(im2col, (w, x), iters)


def ensemble_rate(devices: int, steps: int, members: int = 4) -> tuple[float, float]:
  """(images per second, page faults per member step) of the quick preset's ``members``
  planner scorers stepped in turn, member k on lane k mod L of the CPU split into
  ``devices`` (1: no split). Must run in a process whose JAX backend has not started."""
  # pylint: disable=import-outside-toplevel
  import resource

  import numpy as np
  from tsjax import config as config_lib
  from tsjax import parallel
  from tsjax.scorer import network

  parallel.split_cpu(devices)
  cfg = config_lib.preset("quick").scorer
  lanes = parallel.lanes(parallel.ensemble_mesh(), members)
  aug = network.Augment(cfg.translate_px, cfg.brightness, cfg.color)
  rng = np.random.default_rng(0)
  ts, batches = [], []
  for k in range(members):
    lane = lanes[k % len(lanes)]
    params, state = network.init(jax.random.PRNGKey(k), cfg)
    ts.append(parallel.replicate(lane, network.TrainState(
        params, state, network.optimizer().init(params))))
    batches.append(parallel.shard(lane, (
        rng.integers(0, 256, (cfg.batch, *cfg.size, 3), dtype=np.uint8),
        rng.integers(-1, 4, (cfg.batch, *cfg.size)).astype(np.int8),
        rng.uniform(size=cfg.batch).astype(np.float32))))
  key, lr = np.asarray(jax.random.PRNGKey(0)), np.float32(cfg.lr)

  def steps_of(n):
    for _ in range(n):
      for k in range(members):
        ts[k], _ = network.train_step(ts[k], *batches[k], key, lr, aug, cfg.dtype)
    jax.block_until_ready(ts)

  steps_of(2)
  faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
  start = time.perf_counter()
  steps_of(steps)
  seconds = time.perf_counter() - start
  faults = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - faults
  return steps * members * cfg.batch / seconds, faults / (steps * members)


def _ensemble_child(devices: int, steps: int, huge_pages: bool) -> tuple[float, float]:
  """``ensemble_rate`` in a fresh process whose heap is on huge pages or, without
  ``huge_pages``, glibc's own."""
  code = (f"from experiments.benchmarks.nn import ensemble_rate; "
          f"print(*ensemble_rate({devices}, {steps}))")
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  env = heap.with_huge_pages(env) if huge_pages else heap.without_huge_pages(env)
  out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                       env=env, check=True)
  rate, faults = out.stdout.strip().splitlines()[-1].split()
  return float(rate), float(faults)


def _ensemble_split(rounds: int, steps: int) -> dict:
  """The ensemble's images per second on one CPU device and on the CPU split into one
  device per core (at most 4), ``rounds`` interleaved rounds of a fresh process each; the
  split one also on glibc's own heap where the commands' is on huge pages."""
  from tsjax import cores  # pylint: disable=import-outside-toplevel
  split = max(2, min(4, cores.local_cores()))
  lent = heap.available()  # the commands' heap: on huge pages where the machine lends them
  one, many, glibc = [], [], []
  for _ in range(rounds):
    one.append(_ensemble_child(1, steps, huge_pages=lent))
    many.append(_ensemble_child(split, steps, huge_pages=lent))
    if lent:
      glibc.append(_ensemble_child(split, steps, huge_pages=False))
  rate = lambda runs: statistics.median(r for r, _ in runs)
  ratio = lambda a, b: statistics.median(y[0] / x[0] for x, y in zip(a, b))
  out = {"scorer.ensemble_img_per_s": rate(one),
         "scorer.ensemble_split_img_per_s": rate(many),
         "scorer.ensemble_split_devices": split,
         "scorer.ensemble_split_speedup": ratio(one, many)}
  if lent:
    out.update({"nn.huge_pages_speedup": ratio(glibc, many),
                "nn.page_faults_per_step.huge_pages": statistics.median(f for _, f in many),
                "nn.page_faults_per_step.glibc": statistics.median(f for _, f in glibc)})
  return out


def run(quick: bool = False) -> dict:
  """The nn figures as a flat dict (see the module docstring)."""
  infer_iters, train_iters, conv_iters = (3, 2, 5) if quick else (10, 5, 20)
  results = {"scorer.size": f"{SIZE[0]}x{SIZE[1]}", "scorer.batch": BATCH, "scorer.width": 64}
  for width, prefix in ((64, "scorer"), (32, "scorer.w32")):
    infer, train = _scorer_throughput(width, infer_iters, train_iters)
    results[f"{prefix}.infer_img_per_s"] = infer
    results[f"{prefix}.train_img_per_s"] = train
  results["nn.im2col_speedup_small_map"] = _im2col_speedup(conv_iters)
  results["nn.pool_grad_speedup"] = _pool_grad_speedup(*((1, 3) if quick else (3, 10)))
  results.update(_ensemble_split(*((1, 5) if quick else (3, 20))))
  return results


def main(argv=None) -> int:
  return cli(run, "nn", argv, "fewer iterations", __doc__.splitlines()[0])


if __name__ == "__main__":
  sys.exit(main())
