"""Data-parallel training over a mesh: the scorer's ensembles (looped and vmapped) and the
policy on 4 forced CPU devices against one, the command's refusal of a batch that does
not divide, and (slow) the tiny preset through ``experiments.train`` on 4 devices and on 2
processes joined over gloo, killed and resumed."""

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from tests.test_parallel import ROOT, free_port, run_python

# Scorer members (looped and vmapped) trained for a few steps on a 1-device mesh and on the
# 4-device one, in one process (the batches are the same: a global order per seed and
# epoch / step). What training moved the weights by agrees within 1 % (L2, over each
# network): rounding differs (the global means are sums over 4 shards), and Adam scales a
# near-zero gradient's rounding up to a step of lr, so single weights are no measure.
FIT_ON_FOUR = """
import os, tempfile
import numpy as np, jax
from tsjax import parallel, scorer
from tsjax.config import ScorerConfig
from tsjax.data import stream

four = parallel.mesh()
one = jax.make_mesh((1,), (parallel.AXIS,), axis_types=(jax.sharding.AxisType.Auto,),
                    devices=jax.devices()[:1])  # as parallel.mesh() on one device
assert parallel.devices(four) == 4 and parallel.devices(one) == 1

# shard_along: the batch axis of stacked [M, B, ...] arrays split over the devices
x = np.arange(2 * 8 * 3, dtype=np.float32).reshape(2, 8, 3)
g = parallel.shard_along(four, x, 1, 8)
assert g.shape == (2, 8, 3) and g.addressable_shards[0].data.shape == (2, 2, 3)
assert np.array_equal(parallel.to_host(g), x)

leaves = jax.tree_util.tree_leaves

def flat(tree):
  return np.concatenate([np.ravel(np.asarray(x, np.float64)) for x in leaves(tree)])

def agree(one, four, start, what, within=1e-2):
  # ||(four - start) - (one - start)|| <= within * ||one - start||, the move non-zero
  d1, d4 = flat(one) - flat(start), flat(four) - flat(start)
  ratio = np.linalg.norm(d4 - d1) / np.linalg.norm(d1)
  assert np.linalg.norm(d1) > 0 and ratio <= within, (what, ratio)
  print(f"{what}: {ratio:.2e}")

tmp = tempfile.mkdtemp()
rng = np.random.default_rng(0)
F, size = 32, (32, 48)
rgb = rng.integers(0, 256, (F, *size, 3), dtype=np.uint8)
seg = rng.integers(-1, 3, (F, *size)).astype(np.int8)
psi = rng.uniform(size=F).astype(np.float32)
frames = stream.ArrayFrames(rgb, seg, psi)
cfgs = [ScorerConfig(width=4, size=size, lr=3e-3, batch=8, epochs=1, seed=s) for s in (0, 2)]
inits = [scorer.init(jax.random.split(jax.random.PRNGKey(c.seed))[0], c) for c in cfgs]
for vmap in (False, True):
  out = {}
  for name, m in (("one", one), ("four", four)):
    paths = [os.path.join(tmp, f"{name}{vmap}_{k}.ckpt") for k in range(2)]
    out[name] = scorer.fit_ensemble(cfgs, frames, paths, vmap=vmap, progress=False, mesh=m)
    assert all(os.path.exists(p) for p in paths)
  for k in range(2):
    (p1, s1, h1), (p4, s4, h4) = out["one"][k], out["four"][k]
    agree(p1, p4, inits[k][0], f"scorer member {k} vmap={vmap} weights")
    agree(s1, s4, inits[k][1], f"scorer member {k} vmap={vmap} batch-norm statistics")
    np.testing.assert_allclose(h1, h4, rtol=1e-4)
    assert isinstance(leaves(p4)[0], np.ndarray)

print("ok")
"""


def test_scorer_ensembles_on_four_devices_match_one():
  proc = run_python(FIT_ON_FOUR, devices=4, timeout=600)
  assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


def _train(args, devices=1, cwd=None, wait=True, timeout=900):
  """``python -m experiments.train ARGS`` with ``devices`` forced CPU devices."""
  env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
         "PYTHONPATH": os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")]
                                                 if p])}
  cmd = [sys.executable, "-m", "experiments.train"] + [str(a) for a in args]
  if not wait:
    return subprocess.Popen(cmd, env=env, cwd=cwd or ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)
  return subprocess.run(cmd, env=env, cwd=cwd or ROOT, capture_output=True, text=True,
                        timeout=timeout)


@pytest.mark.parametrize("key,value", [("scorer.batch", 6), ("policy.batch", 2)])
def test_a_batch_that_does_not_divide_the_devices_is_refused(tmp_path, key, value):
  out = tmp_path / "run"
  proc = _train(["--preset", "tiny", "--out", out, "--data", tmp_path / "data",
                 "--set", f"{key}={value}", "--no-progress"], devices=4, cwd=tmp_path)
  assert proc.returncode == 2, proc.stderr[-2000:]
  lines = proc.stderr.strip().splitlines()
  assert len(lines) == 1 and f"{key} {value} does not divide over 4 devices" in lines[0], lines
  assert os.listdir(tmp_path) == [], os.listdir(tmp_path)  # nothing written


# ------------------------------------------------------------------ slow: the command


def _two_processes(args, wait=True, timeout=900):
  port = free_port()
  procs = [_train(list(args) + ["--coordinator", f"127.0.0.1:{port}", "--num-processes", 2,
                                "--process-id", i], wait=False) for i in range(2)]
  if not wait:
    return procs
  outs = [p.communicate(timeout=timeout) for p in procs]
  return [(p.returncode, o, e) for p, (o, e) in zip(procs, outs)]


def _metrics(run):
  with open(os.path.join(run, "metrics.json")) as f:
    return json.load(f)


@pytest.fixture(scope="module")
def tiny_data(tmp_path_factory):
  base = tmp_path_factory.mktemp("dp")
  data = str(base / "data")
  proc = subprocess.run([sys.executable, "-m", "experiments.generate", "--out", data,
                         "--trajectories", "12", "--size", "48x64", "--no-progress"],
                        cwd=ROOT, capture_output=True, text=True, timeout=600,
                        env={**os.environ, "PYTHONPATH": ROOT})
  assert proc.returncode == 0, proc.stderr[-2000:]
  return base, data


SETS = ["--set", "policy.steps=24", "--set", "policy.checkpoint_every=2"]
FORWARD = ("v_loss", "v", "q", "log_prob")  # the policy's step metrics of its start state
NETWORKS = ("scorer", "scorer_binary", "judge")


@pytest.mark.slow
def test_tiny_preset_on_four_devices_and_two_processes_matches_one_device(tiny_data):
  """Every scorer's val MSE within 0.2 % (relative) of the one-device run on the same
  data; the policy's first step (the same rows gathered by every process) computes V(s),
  Q(s, a) and log pi(a|s) within 1e-4 of it (relative), the losses after V's update within
  1e-3, and its val imitation rates are within one transition of it (later losses are not
  compared: see POLICY_STEP_ON_FOUR); the metrics name the mesh used; the second process
  prints nothing and the closing evaluation is left to experiments.evaluate."""
  base, data = tiny_data
  runs = {k: str(base / k) for k in ("one", "four", "two")}
  common = ["--preset", "tiny", "--data", data, "--no-progress"] + SETS
  proc = _train(common + ["--out", runs["one"]])
  assert proc.returncode == 0, proc.stderr[-3000:]
  assert "1 device, 1 process" in proc.stdout
  proc = _train(common + ["--out", runs["four"]], devices=4)
  assert proc.returncode == 0, proc.stderr[-3000:]
  assert "4 devices, 1 process" in proc.stdout
  (rc0, out0, err0), (rc1, out1, err1) = _two_processes(common + ["--out", runs["two"],
                                                                  "--set", "evaluation=1"])
  assert rc0 == 0 and rc1 == 0, (err0[-2000:], err1[-2000:])
  assert "2 devices, 2 processes" in out0 and "experiments.evaluate" in out0
  assert not [l for l in out1.splitlines() if not l.startswith("[Gloo]")], out1  # gloo's own
  ref = _metrics(runs["one"])
  assert ref["parallel"] == {"devices": 1, "processes": 1}
  for name, want in (("four", {"devices": 4, "processes": 1}),
                     ("two", {"devices": 2, "processes": 2})):
    got = _metrics(runs[name])
    assert got["finished"] and got["parallel"] == want, (name, got.get("parallel"))
    assert "evaluation" not in got["stages_done"]
    for net in NETWORKS:
      a, b = ref[net]["val_mse"], got[net]["val_mse"]
      assert abs(b - a) <= 2e-3 * a, (name, net, a, b)
    first, first_ref = got["policy"]["first_losses"], ref["policy"]["first_losses"]
    assert set(first) == set(first_ref) >= set(FORWARD), (name, sorted(first))
    for k, a in first_ref.items():  # measured within 1.4e-5
      assert abs(first[k] - a) <= (1e-4 if k in FORWARD else 1e-3) * abs(a), (name, k, a)
    one_transition = 1.0 / ref["policy"]["val_transitions"]
    for k in ("top1", "top5", "object_top1"):
      a, b = ref["policy"][k], got["policy"][k]
      assert abs(b - a) <= one_transition + 1e-9, (name, k, a, b)
    assert got["policy"]["steps"] == 24
    assert sorted(os.listdir(runs[name])) == sorted(os.listdir(runs["one"]))


@pytest.mark.slow
def test_a_killed_process_leaves_a_run_that_resumes_to_completion(tiny_data):
  """Process 1 of a 2-process run is killed once the policy has a checkpoint; process 0
  stops too (it is killed if it has not after 30 s); the same two commands rerun finish
  the run, with the policy trained to its last step."""
  base, data = tiny_data
  run = str(base / "killed")
  args = ["--preset", "tiny", "--data", data, "--no-progress", "--out", run] + SETS
  procs = _two_processes(args, wait=False)
  deadline = time.monotonic() + 900
  ckpt = os.path.join(run, "policy.ckpt")
  while not os.path.exists(ckpt):
    assert time.monotonic() < deadline and procs[0].poll() is None, procs[0].stderr.read()
    time.sleep(0.2)
  procs[1].send_signal(signal.SIGKILL)
  try:
    procs[0].wait(timeout=30)
  except subprocess.TimeoutExpired:
    procs[0].send_signal(signal.SIGKILL)
  for p in procs:
    p.communicate()
  assert not _metrics(run)["finished"]
  (rc0, _, err0), (rc1, _, err1) = _two_processes(args)
  assert rc0 == 0 and rc1 == 0, (err0[-2000:], err1[-2000:])
  got = _metrics(run)
  assert got["finished"] and got["policy"]["steps"] == 24
  for net in NETWORKS:
    assert 0.0 <= got[net]["val_mse"] <= 1.0


# One IQL step from the same state and batch on a 1-device mesh and on the 4-device one,
# with plain SGD in place of AdamW, so that each network moves by -lr times its loss's
# gradient (V's, pi's, Q's: eqs. 5-7). The step is one function on any mesh: the composited
# images are bitwise equal and it draws no random numbers; only float32 rounding differs
# (the global batch's sums are taken over 4 shards). How much: in float32 the critic's
# gradient on one device is itself 2e-3 (L2, relative) from its float64 value, its patch
# encoder's last batch norms normalising over 4 values a channel; the two meshes' moves
# differ by 1.1e-3 (actor, critic) and 6e-5 (V), one device on the batch's rows reversed
# by 3e-4, 5e-4 and 3e-5; in float64 1 and 4 devices agree within 1e-7. A shard's own
# mean or statistics in place of the global batch's would be off by tens of percent.
# AdamW and longer runs are not compared weight by weight: Adam's first step is the sign
# of each gradient, a rounding-level one's included, and the tiny IQL step amplifies a
# perturbation about tenfold a step, so after 3-4 steps the losses differ as they do
# between one device and itself on the rows reversed.
POLICY_STEP_ON_FOUR = """
import os, sys, tempfile, dataclasses
import numpy as np, jax
sys.path.insert(0, os.path.join(sys.argv[1], "tests", "policy"))
from tsjax import parallel
from tsjax.nn import optim
from tsjax.policy import cache as cache_lib, iql, train as policy_train
from policy_cases import CFG, fake_trajectories, write_dataset

four = parallel.mesh()
one = jax.make_mesh((1,), (parallel.AXIS,), axis_types=(jax.sharding.AxisType.Auto,),
                    devices=jax.devices()[:1])
iql._optimizer = lambda config: optim.sgd(config.lr)  # each update is -lr * gradient
cfg = dataclasses.replace(CFG, steps=1)
tmp = tempfile.mkdtemp()
data_dir = write_dataset(os.path.join(tmp, "ds"), fake_trajectories(n=6, t=3, varied=True),
                         [0, 0, 0, 0, 0, 1])
data = cache_lib.prepare_data(data_dir, cfg, "main", os.path.join(tmp, "cache"), progress=False)
key = jax.random.PRNGKey(0)
start = iql.init(key, cfg)
(s1, m1), (s4, m4) = (policy_train.fit(cfg, data, None, key, progress=False, mesh=m)
                      for m in (one, four))
m1, m4 = m1[0], m4[0]
leaves = jax.tree_util.tree_leaves
flat = lambda t: np.concatenate([np.ravel(np.asarray(x, np.float64)) for x in leaves(t)])

def agree(a, b, s, what, within):
  # ||(b - s) - (a - s)|| <= within * ||a - s||, the move non-zero
  d1, d4 = flat(a) - flat(s), flat(b) - flat(s)
  ratio = np.linalg.norm(d4 - d1) / np.linalg.norm(d1)
  assert np.linalg.norm(d1) > 0 and ratio <= within, (what, ratio)
  print(f"{what}: {ratio:.2e}")

for net in ("actor", "critic", "value"):
  a, b, s = (getattr(x, net) for x in (s1, s4, start))
  agree(a.params, b.params, s.params, f"{net} weights (-lr * gradient)", 3e-3)
  agree(a.bn, b.bn, s.bn, f"{net} batch-norm statistics", 1e-4)
agree(s1.target, s4.target, start.target, "target critic (Polyak step)", 3e-3)
# what the step computes from the start state alone: V(s), Q(s, a), log pi(a|s)
for k in ("v_loss", "v", "q", "log_prob"):
  np.testing.assert_allclose(m1[k], m4[k], rtol=2e-4, err_msg=k)
print("ok")
"""


@pytest.mark.slow
def test_one_policy_step_on_four_devices_matches_one():
  proc = run_python(POLICY_STEP_ON_FOUR, devices=4, args=[ROOT], timeout=900)
  assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]


# Split CPU cores: three members (looped) on the two devices of a split CPU train side by
# side, member k on device k mod 2, each with bitwise the weights ``fit`` gives it alone on
# one device; single networks and the planner's meshes keep the first device only. Vmapped,
# the lane of two stacks them and the lane of one steps its member alone.
SPLIT = """
import os, tempfile
import numpy as np, jax
from tsjax import parallel, scorer
from tsjax.config import ScorerConfig
from tsjax.data import stream

assert parallel.split_cpu(2) and parallel.cpu_split()
assert not parallel.split_cpu(3)  # the backend has started: its devices stay
assert jax.local_device_count() == 2
assert parallel.devices(parallel.mesh()) == 1 and parallel.devices(parallel.local_mesh()) == 1
every = parallel.ensemble_mesh()
assert parallel.devices(every) == 2 and parallel.record(parallel.mesh())["split_cpu_devices"] == 2
lanes = parallel.lanes(every, 3)
assert [[d.id for d in l.devices.flat] for l in lanes] == [[0], [1]]
assert parallel.lanes(every, 1) == [every]

tmp = tempfile.mkdtemp()
rng = np.random.default_rng(0)
F, size = 32, (32, 48)
frames = stream.ArrayFrames(rng.integers(0, 256, (F, *size, 3), dtype=np.uint8),
                            rng.integers(-1, 3, (F, *size)).astype(np.int8),
                            rng.uniform(size=F).astype(np.float32))
cfgs = [ScorerConfig(width=4, size=size, lr=3e-3, batch=8, epochs=2, seed=s) for s in (0, 2, 4)]
flat = lambda t: np.concatenate([np.ravel(x) for x in jax.tree_util.tree_leaves(t)])
alone = [scorer.fit(c, frames, ckpt_path=os.path.join(tmp, f"alone{k}.ckpt"), progress=False)
         for k, c in enumerate(cfgs)]
side = scorer.fit_ensemble(cfgs, frames, [os.path.join(tmp, f"side{k}.ckpt") for k in range(3)],
                           vmap=False, progress=False)
for (p1, s1, h1), (p2, s2, h2) in zip(alone, side):
  assert np.array_equal(flat(p1), flat(p2)) and np.array_equal(flat(s1), flat(s2))
  assert h1 == h2
stacked = scorer.fit_ensemble(cfgs, frames,
                              [os.path.join(tmp, f"stacked{k}.ckpt") for k in range(3)],
                              vmap=True, progress=False)
for k, ((p1, _, h1), (p2, _, h2)) in enumerate(zip(alone, stacked)):
  if k == 1:  # alone on its lane: its own train_step
    assert np.array_equal(flat(p1), flat(p2)), k
  np.testing.assert_allclose(h1, h2, rtol=1e-3)
print("ok")
"""


def test_ensemble_members_on_split_cpu_devices_keep_the_weights_of_one_alone():
  env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
  env["PYTHONPATH"] = os.pathsep.join([ROOT] + [p for p in [os.environ.get("PYTHONPATH")]
                                               if p])
  proc = subprocess.run([sys.executable, "-c", SPLIT], env=env, capture_output=True,
                        text=True, timeout=600)
  assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), proc.stderr[-3000:]
