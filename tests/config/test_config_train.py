import dataclasses
import json

import pytest

from tsjax import config as config_lib
from tsjax.config import ConfigError, IQLConfig, PolicyError, ScorerConfig, TrainConfig


@pytest.mark.parametrize("name", config_lib.PRESETS)
def test_round_trip_through_json(name):
  cfg = config_lib.preset(name)
  text = json.dumps(config_lib.to_dict(cfg))
  back = config_lib.from_dict(json.loads(text))
  assert back == cfg and isinstance(back.scorer.size, tuple)
  assert config_lib.from_dict(config_lib.to_dict(cfg.scorer), ScorerConfig) == cfg.scorer


def test_presets_are_distinct_typed_configs():
  quick, paper, tiny = config_lib.quick(), config_lib.paper(), config_lib.tiny()
  for cfg, name in ((quick, "quick"), (paper, "paper"), (tiny, "tiny")):
    assert isinstance(cfg, TrainConfig) and isinstance(cfg.scorer, ScorerConfig)
    assert cfg.preset == name and cfg.data.size == cfg.scorer.size
  assert len({quick, paper, tiny}) == 3
  assert config_lib.quick() is not quick and config_lib.quick() == quick  # fresh each call
  # The published recipe (paper §VI-A / the published code).
  s = paper.scorer
  assert (s.width, s.size, s.lr, s.batch, s.epochs, s.schedule) == (
      64, (360, 480), 1e-4, 16, 10, "constant")
  assert 4 * paper.data.trajectories_per_env == 45000
  assert quick.scorer.size == (96, 128) and quick.scorer.width in (16, 32)
  assert tiny.scorer.width == 8 and tiny.scorer.epochs == 1


def test_configs_are_frozen():
  cfg = config_lib.quick()
  with pytest.raises(dataclasses.FrozenInstanceError):
    cfg.scorer.width = 3  # type: ignore[misc]


def test_derived_scorers():
  cfg = config_lib.quick()
  assert cfg.binary() == dataclasses.replace(cfg.scorer, binary=True)
  assert cfg.judge() == dataclasses.replace(cfg.scorer, seed=cfg.scorer.seed + 1)
  seeded = config_lib.with_seed(cfg, 7)
  assert seeded.scorer.seed == 7 and seeded.data == cfg.data


def test_bad_values_and_files_are_refused_by_name():
  with pytest.raises(ConfigError, match="scorer.width"):
    ScorerConfig(width=0)
  with pytest.raises(ConfigError, match="scorer.schedule"):
    ScorerConfig(schedule="linear")
  with pytest.raises(ConfigError, match="differs from data.size"):
    TrainConfig(scorer=ScorerConfig(size=(96, 128)))
  d = config_lib.to_dict(config_lib.tiny())
  with pytest.raises(ConfigError, match="unknown key 'widht'"):
    config_lib.from_dict({**d, "scorer": {**d["scorer"], "widht": 3}})
  with pytest.raises(ConfigError, match=r"TrainConfig.scorer.batch: expected int"):
    config_lib.from_dict({**d, "scorer": {**d["scorer"], "batch": "8"}})
  with pytest.raises(ConfigError, match=r"scorer.size: expected 2 values"):
    config_lib.from_dict({**d, "scorer": {**d["scorer"], "size": [48, 64, 3]}})
  with pytest.raises(ConfigError, match="unknown preset"):
    config_lib.preset("huge")


def test_policy_slot_round_trip():
  cfg = dataclasses.replace(config_lib.tiny(), policy=config_lib.policy_tiny())
  back = config_lib.from_dict(json.loads(json.dumps(config_lib.to_dict(cfg))))
  assert back == cfg and isinstance(back.policy, IQLConfig)
  assert isinstance(back.policy.grid, tuple)
  assert config_lib.from_dict(config_lib.to_dict(config_lib.tiny())).policy is None
  d = config_lib.to_dict(cfg)
  with pytest.raises(ConfigError, match="TrainConfig.policy: unknown key 'gama'"):
    config_lib.from_dict({**d, "policy": {**d["policy"], "gama": 0.9}})
  with pytest.raises(ConfigError, match=r"TrainConfig.policy.batch: expected int"):
    config_lib.from_dict({**d, "policy": {**d["policy"], "batch": "4"}})


def test_policy_presets():
  quick, paper, tiny = (config_lib.policy_quick(), config_lib.policy_paper(),
                        config_lib.policy_tiny())
  assert len({quick, paper, tiny, IQLConfig()}) == 4
  for name, cfg in (("quick", quick), ("paper", paper), ("tiny", tiny)):
    assert config_lib.policy_preset(name) == cfg
  assert config_lib.policy_preset("custom") == IQLConfig()  # no preset: the published values
  # The published recipe (paper §V-A: tau 0.7, beta 3; ResNet-18s of width 64, Adam 1e-4).
  assert (paper.tau, paper.beta, paper.width, paper.lr, paper.batch) == (0.7, 3.0, 64, 1e-4, 16)


def test_policy_config_errors_name_the_field():
  with pytest.raises(PolicyError, match="trunk_stride"):
    IQLConfig(trunk_stride=12)
  with pytest.raises(PolicyError, match="tau"):
    IQLConfig(tau=1.5)


def test_data_workers_default_to_every_core_and_are_not_a_runs_identity():
  from experiments import train
  assert config_lib.quick().data.workers is None and config_lib.paper().data.workers is None
  four = config_lib.override(config_lib.quick(), [("data.workers", 4)])
  assert four.data.workers == 4
  for bad in (0, -2, "2", 1.5):
    with pytest.raises(ConfigError, match="data.workers"):
      config_lib.override(config_lib.quick(), [("data.workers", bad)])
  stored = config_lib.to_dict(four)  # the run was made with 4 workers
  assert train.comparable(stored, config_lib.quick()) == config_lib.to_dict(config_lib.quick())
  seeded = config_lib.to_dict(config_lib.with_seed(four, 5))
  assert train.comparable(seeded, config_lib.quick()) != config_lib.to_dict(config_lib.quick())
