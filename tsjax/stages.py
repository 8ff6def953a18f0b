"""The main job's stages (``python -m experiments.train``), each resumable::

  data -> scorer [-> scorer_e1 ..] -> scorer_binary -> judge [-> judge_e1 ..] -> policy
       -> evaluation

``run_stages`` runs every stage of a ``Context`` not yet done, saving ``metrics.json``
after each (``tsjax.run``), so a rerun continues where an interrupted one stopped.
``policy`` trains the tidying policy (``tsjax.policy.train_policy``), ``evaluation`` a short
closed-loop run of every method with the tuned search unless the config's ``evaluation`` is
0. Writes ``RUN/scorer.ckpt`` (and its ensemble members), ``RUN/scorer_binary.ckpt``,
``RUN/judge.ckpt``, ``RUN/policy.ckpt``, ``RUN/metrics.json`` (DESIGN.md keys) and the plots
``RUN/scorer_pr.png`` (precision/recall against ξ) and ``RUN/scorer_by_t.png``.

The members of a family (the planner's ``scorer`` and ``scorer_e1`` .., the ``judge`` and
``judge_e1`` ..) train together, one pass over the frames feeding all
(``scorer.fit_ensemble``, side by side on the lanes of ``ctx.ensemble_mesh``, vmapped
within a lane when ``ensemble_step`` is "vmap"); each keeps its stage, checkpoint and
metrics. The frames are streamed from a ``tsjax.data.stream.FrameStore``:
no stage holds the dataset's images in memory.

Many devices and processes: every network trains data-parallel over ``ctx.mesh`` (by
default ``tsjax.parallel.mesh()``, every device of every process), each process reading
its rows of every global batch. Only process 0 writes (the frame sidecar, the policy's
prepared data, checkpoints, ``metrics.json``, plots; the others wait for it at a barrier
and read what it wrote: the run and data folders are one shared file system). With more
than one process the ``evaluation`` stage is not run (``evaluation_skipped``): run
``python -m experiments.evaluate --run RUN`` on the finished run.

Data split of the scorers: within each environment, every ``judge_every``-th training
trajectory (in index order) goes to the judge and the rest to the main and binary scorers
(disjoint parts, every environment in both); the judge has seed + 1; all are validated on
the val split (unseen objects and templates).
"""

from __future__ import annotations

import dataclasses
import os
import time
from typing import Any, Callable, NamedTuple

import jax
import numpy as np

from tsjax import config as config_lib
from tsjax import names, parallel, policy, scorer
from tsjax import run as run_lib
from tsjax.data import generation, schema, store, stream, ttu
from tsjax.data.parts import part_mask

SCORERS = ("scorer", "scorer_ensemble", "scorer_binary", "judge", "judge_ensemble")


@dataclasses.dataclass
class Context:
  """What the stages share: the config, the folders, the dataset's labels and its frame
  store (``tsjax.data.stream``; opened on demand, images read as the scorers need them).

  The store's sidecar lives in ``DATA/frames`` when the run makes its own dataset, else in
  ``RUN/frames``: the job writes only into folders it owns.
  """

  config: config_lib.TrainConfig
  data_dir: str
  run_dir: str
  make_data: bool  # generate data_dir if it is missing or unfinished
  progress: bool = True
  mesh: Any = None  # the devices training runs on (None: ``parallel.mesh()``)
  ensemble_mesh: Any = None  # the devices ensembles spread over (None: ``mesh`` if given,
  # else ``parallel.ensemble_mesh()``)
  _labels: dict | None = None
  _store: stream.FrameStore | None = None

  def labels(self) -> dict:
    """The small arrays of every trajectory (``store.load_labels``; no image decoded)."""
    if self._labels is None:
      check_dataset(self.data_dir, self.config)
      self._labels = store.load_labels(self.data_dir)
    return self._labels

  @property
  def frame_dir(self) -> str:
    return os.path.join(self.data_dir if self.make_data else self.run_dir, "frames")

  def frames(self, part: str) -> stream.FrameStore:
    """The rgb and seg frames of ``part`` ("main" / "judge": disjoint parts of the
    training split; "val"), in ``store.frames``' order, with their ψ in memory."""
    if self._store is None:
      check_dataset(self.data_dir, self.config)
      if parallel.is_main():  # the others find its parts current and write nothing
        stream.build_sidecar(self.data_dir, self.frame_dir, ("rgb", "seg"), self.progress)
      parallel.barrier("frame sidecar")
      self._store = stream.FrameStore(self.data_dir, self.frame_dir, ("rgb", "seg"),
                                      self.config.stream.cache_mb << 20, self.progress)
    return self._store.subset(self.part(part))

  def environments(self, part: str) -> np.ndarray:
    """[F] the environment name of every frame of ``part`` (in ``frames``' order)."""
    env = self.labels()["environment"][self.part(part)]
    return np.repeat(np.asarray(names.BASE_ENVIRONMENTS)[env], self.num_frames)

  def part(self, name: str) -> np.ndarray:
    """[n] bool: the trajectories of part ``name`` ("main", "judge" or "val")."""
    labels = self.labels()
    return part_mask(labels["split"], labels["index"], name, self.config.judge_every,
                     labels["environment"])

  def devices(self):
    """The mesh training runs on."""
    if self.mesh is None:
      self.mesh = parallel.mesh()
    return self.mesh

  def ensemble_devices(self):
    """The mesh an ensemble's members spread over (``parallel.lanes``)."""
    if self.ensemble_mesh is None:
      self.ensemble_mesh = self.mesh if self.mesh is not None else parallel.ensemble_mesh()
    return self.ensemble_mesh

  def release(self) -> None:
    """Drop the labels and the frame store (they are reopened on demand)."""
    self._labels, self._store = None, None

  @property
  def num_frames(self) -> int:
    return int(self.labels()["scores"].shape[1])




def check_dataset(data_dir: str, config: config_lib.TrainConfig) -> dict:
  """The manifest of ``data_dir`` if it is a finished dataset of the config's image size.

  Raises:
    DatasetError: missing/empty folder, other schema version, unfinished, other size.
  """
  m = store.read_manifest(data_dir)
  if not m.get("complete", False):
    raise schema.DatasetError(f"{data_dir}: the dataset is unfinished; finish it with "
                              "python -m experiments.generate (same settings)")
  size = tuple(m["image_size"])
  if size != tuple(config.scorer.size):
    raise schema.DatasetError(f"{data_dir}: images are {size[0]}x{size[1]}, the "
                              f"{config.preset} preset needs {config.scorer.size[0]}x"
                              f"{config.scorer.size[1]}")
  return m


# ------------------------------------------------------------------------------ stages


class Stage(NamedTuple):
  """One resumable step of the job: ``run(ctx) -> dict`` becomes ``metrics[name]``."""

  name: str
  run: Callable[[Context], dict]
  available: Callable[[Context], bool] = lambda ctx: True


def data_stage(ctx: Context) -> dict:
  """Make (or finish) the dataset when it is the run's own, then check it."""
  d = ctx.config.data
  if ctx.make_data:
    kwargs = dict(env=d.env, trajectories=_num_trajectories(d), renderer=d.renderer,
                  seed=d.seed, size=d.size)
    wanted = ttu.check_config(ttu.GenerateConfig(**kwargs)).settings()
    manifest = os.path.join(ctx.data_dir, schema.MANIFEST)
    existing = store.read_manifest(ctx.data_dir) if os.path.exists(manifest) else {}
    if parallel.is_main() and not (existing.get("complete")
                                   and existing.get("settings") == wanted):
      generation.generate(ctx.data_dir, workers=d.workers, progress=ctx.progress, **kwargs)
    parallel.barrier("dataset")  # made by process 0 alone
  m = check_dataset(ctx.data_dir, ctx.config)
  labels = ctx.labels()
  masks = {p: ctx.part(p) for p in ("main", "judge", "val")}
  parts = {p: int(mask.sum()) for p, mask in masks.items()}
  parts_by_env = {names.BASE_ENVIRONMENTS[int(e)]: {
      p: int((masks[p] & (labels["environment"] == e)).sum()) for p in ("main", "judge")}
      for e in np.unique(labels["environment"])}
  return {"dir": ctx.data_dir, "renderer": m.get("renderer"), "image_size": m["image_size"],
          "trajectories": int(len(labels["index"])), "T": ctx.num_frames,
          "trajectories_by_part": parts, "trajectories_by_part_and_env": parts_by_env,
          "counts": m.get("counts")}


def _num_trajectories(d: config_lib.DataConfig) -> int:
  return 4 * d.trajectories_per_env if d.env == "all" else d.trajectories_per_env


def family_members(config: config_lib.TrainConfig, family: str
                   ) -> list[tuple[str, config_lib.ScorerConfig]]:
  """[(stage and checkpoint name, recipe)] of every member of ``family`` ("scorer": the
  planner's Ψθ, or "judge")."""
  recipe = config.member if family == "scorer" else config.judge_member
  first = config.scorer if family == "scorer" else config.judge()
  return [(family, first)] + [(member_name(family, k), recipe(k))
                              for k in range(1, config.members(family))]


def _fit(ctx: Context, name: str, part: str, cfg: config_lib.ScorerConfig,
         family: str | None) -> tuple[dict, dict, list, list]:
  """Train scorer ``name`` (with every unfinished member of its ``family``, in one pass
  over the frames); (params, state, train loss per epoch, names trained together)."""
  frames = ctx.frames(part)
  members = family_members(ctx.config, family) if family else [(name, cfg)]
  results = scorer.fit_ensemble([c for _, c in members], frames,
                                [os.path.join(ctx.run_dir, f"{n}.ckpt") for n, _ in members],
                                [n for n, _ in members],
                                vmap=ctx.config.ensemble_step == "vmap",
                                stream_config=ctx.config.stream, progress=ctx.progress,
                                mesh=ctx.ensemble_devices() if len(members) > 1
                                else ctx.devices())
  k = [n for n, _ in members].index(name)
  return (*results[k], [n for n, _ in members])


def scorer_stage(name: str, part: str, recipe: Callable[[config_lib.TrainConfig],
                                                         config_lib.ScorerConfig],
                 family: str | None = None) -> Stage:
  """A stage that trains one scorer on ``part`` and validates it on the val split; a
  member of ``family`` trains together with the family's other unfinished members (the
  first of their stages to run trains them all, the others find them finished)."""

  def run(ctx: Context) -> dict:
    cfg = recipe(ctx.config)
    t0 = time.perf_counter()
    params, state, history, together = _fit(ctx, name, part, cfg, family)
    t_train = time.perf_counter() - t0
    val = ctx.frames("val")
    scores = scorer.predict(params, state, val, batch=cfg.eval_batch, progress=ctx.progress,
                            desc=f"{name} val", stream_config=ctx.config.stream,
                            dtype=cfg.dtype)
    res = scorer.evaluate(scores, val.psi, binary=cfg.binary, num_frames=ctx.num_frames,
                          groups=ctx.environments("val"))
    res.update(train_frames=int(len(ctx.frames(part))), train_loss=history,
               train_seconds=round(t_train, 1),
               val_seconds=round(time.perf_counter() - t0 - t_train, 1))
    if len(together) > 1:
      res["trained_with"] = together
    return res

  return Stage(name, run)


def member_name(family: str, k: int) -> str:
  """Stage (and checkpoint) name of member k >= 1 of ``family`` ("scorer" or "judge");
  ``tsjax.eval.networks`` loads ``{family}_e{k}.ckpt``."""
  return f"{family}_e{k}"


def ensemble_stage(family: str) -> Stage:
  """The val metrics of the mean of ``family`` and its members (the planner's Ψθ, or the
  judge); the val frames are decoded once for all members."""

  def run(ctx: Context) -> dict:
    names = [n for n, _ in family_members(ctx.config, family)]
    val = ctx.frames("val")
    members = [scorer.load(os.path.join(ctx.run_dir, f"{n}.ckpt"))[:2] for n in names]
    scores = np.mean(scorer.predict_members(members, val, ctx.config.scorer.eval_batch,
                                            ctx.progress, desc=f"{family} ensemble val",
                                            stream_config=ctx.config.stream,
                                            dtype=ctx.config.scorer.dtype), axis=0)
    res = scorer.evaluate(scores, val.psi, binary=False, num_frames=ctx.num_frames,
                          groups=ctx.environments("val"))
    res["members"] = names
    return res

  return Stage(f"{family}_ensemble", run, lambda ctx: ctx.config.members(family) > 1)


def member_stages(family: str, part: str, recipe) -> tuple[Stage, ...]:
  """The stages of members 1 .. MAX_ENSEMBLE - 1 of ``family`` (each runs when the
  config's ensemble is larger than its k)."""
  return tuple(
      scorer_stage(member_name(family, k), part, lambda c, k=k: recipe(c, k),
                   family)._replace(available=lambda ctx, k=k: ctx.config.members(family) > k)
      for k in range(1, config_lib.MAX_ENSEMBLE))


def policy_stage(ctx: Context) -> dict:
  """IQL policy (``tsjax.policy.train_policy``) on the main part of the same dataset, the
  one the planner's scorers train on."""
  ctx.release()  # train_policy reads the dataset itself
  cfg = ctx.config.policy
  if cfg is None:
    cfg = config_lib.policy_preset(ctx.config.preset)
  key = jax.random.PRNGKey(cfg.seed)
  res = policy.train_policy(cfg, ctx.data_dir, ctx.run_dir, key, progress=ctx.progress,
                            judge_every=ctx.config.judge_every, mesh=ctx.devices())
  return {**res, "config": config_lib.to_dict(cfg)}


def _evaluation_scenarios(config: config_lib.TrainConfig) -> int:
  """Scenarios per environment of the closing evaluation: ``config.evaluation`` (an int;
  None means 1, 0 skips the stage)."""
  return 1 if config.evaluation is None else int(config.evaluation)


def evaluation_skipped(config: config_lib.TrainConfig) -> bool:
  """Whether the closing evaluation is configured but not run here: with more than one
  process (the closed loop runs on one; ``experiments.evaluate`` runs it afterwards)."""
  return _evaluation_scenarios(config) > 0 and jax.process_count() > 1


def evaluation_stage(ctx: Context) -> dict:
  """A short closed-loop evaluation (``tsjax.eval.short_evaluation``, the ``tuned`` search):
  every method on every environment, graded by the run's scorers and its independent
  judge."""
  from tsjax.eval import closed_loop  # pylint: disable=import-outside-toplevel (JAX, sims)
  ctx.release()
  return closed_loop.short_evaluation(ctx.run_dir, seed=ctx.config.scorer.seed,
                                      scenarios=_evaluation_scenarios(ctx.config))


STAGES: tuple[Stage, ...] = (
    Stage("data", data_stage),
    scorer_stage("scorer", "main", lambda c: c.scorer, "scorer"),
    *member_stages("scorer", "main", lambda c, k: c.member(k)),
    ensemble_stage("scorer"),
    scorer_stage("scorer_binary", "main", lambda c: c.binary()),
    scorer_stage("judge", "judge", lambda c: c.judge(), "judge"),
    *member_stages("judge", "judge", lambda c, k: c.judge_member(k)),
    ensemble_stage("judge"),
    Stage("policy", policy_stage),
    Stage("evaluation", evaluation_stage,
          lambda ctx: _evaluation_scenarios(ctx.config) > 0
          and not evaluation_skipped(ctx.config)),
)


# -------------------------------------------------------------------------------- driver


def write_plots(run_dir: str, metrics: dict) -> None:
  """``scorer_pr.png`` and ``scorer_by_t.png`` of the scorers in ``metrics`` (process 0
  only)."""
  if not parallel.is_main():
    return
  results = {n: metrics[n] for n in SCORERS if n in metrics and "pr_curve" in metrics[n]}
  if results:
    scorer.plot_precision_recall(results, os.path.join(run_dir, "scorer_pr.png"))
    scorer.plot_score_by_t(results, os.path.join(run_dir, "scorer_by_t.png"))


def _save(ctx: Context, metrics: dict, name: str) -> None:
  """``metrics.json`` written by process 0, every process waiting until it is."""
  if parallel.is_main():
    run_lib.save_metrics(ctx.run_dir, metrics)
  parallel.barrier(f"metrics {name}")


def run_stages(ctx: Context, metrics: dict, stages=STAGES) -> dict:
  """Run every available stage not yet done (``data`` always: it checks the dataset),
  saving ``metrics.json`` after each; wall seconds per stage and in total (resumed runs
  included). Every process runs every stage (their steps are collective); process 0
  writes. ``metrics["parallel"]`` is ``parallel.record`` of the mesh."""
  t_start = time.perf_counter()
  seconds = metrics.setdefault("seconds", {})
  before = seconds.get("total", 0.0)
  done = metrics.setdefault("stages_done", [])
  load = metrics.setdefault("load_average", {})
  load.setdefault("start", round(os.getloadavg()[0], 2))
  active = [s for s in stages if s.available(ctx)]
  metrics["finished"] = False
  metrics["parallel"] = parallel.record(ctx.devices())
  for stage in active:
    if stage.name in done and stage.name != "data":
      continue
    t0 = time.perf_counter()
    metrics[stage.name] = stage.run(ctx)
    if stage.name not in done:
      seconds[stage.name] = round(time.perf_counter() - t0, 1)
      done.append(stage.name)
    load[stage.name] = round(os.getloadavg()[0], 2)
    if stage.name in SCORERS:
      write_plots(ctx.run_dir, metrics)
    seconds["total"] = round(before + time.perf_counter() - t_start, 1)
    _save(ctx, metrics, stage.name)
  seconds["total"] = round(before + time.perf_counter() - t_start, 1)
  metrics["finished"] = all(s.name in done for s in active)
  _save(ctx, metrics, "finished")
  return metrics


def summary(metrics: dict) -> str:
  lines = [scorer.SUMMARY_HEADER + "   seconds"]
  for name in SCORERS:
    if name in metrics:
      lines.append(scorer.summary_row(name, metrics[name], metrics["seconds"].get(name)))
  if "policy" in metrics:
    p = metrics["policy"]
    lines.append("policy         " + "  ".join(f"{k} {p[k]:.3f}" for k in
                                               ("top1", "top5", "chance_top5", "object_top1")
                                               if isinstance(p.get(k), (int, float))))
  for method, by_env in (metrics.get("evaluation") or {}).items():
    rates = [v["success_rate"] for v in by_env.values() if isinstance(v, dict)]
    judged = [v["judge_success_rate"] for v in by_env.values() if isinstance(v, dict)]
    if rates:
      lines.append(f"eval {method:<15} success {np.mean(rates):.2f}  "
                   f"judge {np.mean(judged):.2f}  ({len(rates)} environments)")
  s = metrics["seconds"]
  lines.append("seconds: " + ", ".join(f"{k} {v}" for k, v in s.items()))
  return "\n".join(lines)
