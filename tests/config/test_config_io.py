"""Setting single config fields by a dotted key (``--set``), and its errors."""

import dataclasses
import subprocess
import sys

import pytest

from tsjax import config as config_lib

ROOT = __file__.rsplit("/tests/", 1)[0]


def test_override_sets_one_nested_field_and_keeps_the_rest():
  base = config_lib.tiny()
  cfg = config_lib.override(base, [("scorer.width", 4)])
  assert cfg.scorer.width == 4 and base.scorer.width == 8  # a new config; the old one kept
  assert cfg.scorer.size == base.scorer.size and cfg.data == base.data
  cfg = config_lib.override(cfg, [("evaluation", 0), ("scorer.size", [32, 64]),
                                  ("data.size", [32, 64])])  # checked together at the end
  assert cfg.evaluation == 0 and cfg.scorer.size == (32, 64) and cfg.data.size == (32, 64)
  with pytest.raises(config_lib.ConfigError, match="differs from data.size"):
    config_lib.override(base, [("scorer.size", [32, 64])])


def test_override_of_a_field_of_an_unset_policy_starts_from_the_given_default():
  base = config_lib.tiny()
  assert base.policy is None
  cfg = config_lib.override(base, [("policy.steps", 20)],
                            {"policy": config_lib.policy_preset("tiny")})
  assert cfg.policy == dataclasses.replace(config_lib.policy_tiny(), steps=20)


@pytest.mark.parametrize("key, value, message", [
    ("scorer.widht", 8, "scorer.widht: unknown key"),
    ("nope", 1, "nope: unknown key"),
    ("scorer.width", "eight", "scorer.width: expected int"),
    ("scorer.lr", True, "scorer.lr: expected a number"),
    ("scorer.width.x", 1, "scorer.width: not a config"),
    ("judge_every.x", 1, "judge_every: not a config"),
    ("scorer.width", -1, "scorer.width: expected a positive integer"),
])
def test_override_names_the_bad_key(key, value, message):
  with pytest.raises(config_lib.ConfigError, match=message):
    config_lib.override(config_lib.tiny(), [(key, value)])


@pytest.mark.parametrize("text, want", [
    ("scorer.width=8", ("scorer.width", 8)), ("scorer.lr=1e-3", ("scorer.lr", 1e-3)),
    ("policy.locate=true", ("policy.locate", True)), ("data.size=[48,64]", ("data.size", [48, 64])),
    ("scorer.schedule=warmup_cosine", ("scorer.schedule", "warmup_cosine")),
    ("judge_ensemble=null", ("judge_ensemble", None)),
])
def test_parse_assignment_reads_json_values(text, want):
  assert config_lib.parse_assignment(text) == want


def test_train_cli_refuses_a_bad_set_with_one_line_and_exit_2(tmp_path):
  out = tmp_path / "run"
  proc = subprocess.run([sys.executable, "-m", "experiments.train", "--preset", "tiny",
                         "--out", str(out), "--set", "scorer.widht=8"],
                        cwd=ROOT, capture_output=True, text=True, timeout=120)
  assert proc.returncode == 2
  assert proc.stderr.strip().splitlines() == [
      proc.stderr.strip()] and "scorer.widht" in proc.stderr
  assert not out.exists()
