"""The named search presets: what each one sets, and the rules of a planning config."""

import math

import pytest

from tsjax import config as config_lib


def test_tuned_is_the_measured_best_setting():
  p = config_lib.search_preset("tuned")
  s = p.search
  assert (s.num_simulations, s.num_candidates, s.root_samples, s.clearance, s.final_move) == (
      128, 8, 128, 1, "max")
  assert (p.c, p.lam, p.stop_xi, p.depth_axis) == (1.0, 0.0, 0.95, True)


def test_paper_follows_the_text_and_the_published_code():
  p = config_lib.search_preset("paper")
  assert p.lam == 0.3 and p.search.final_move == "visits"  # §V-C
  assert p.stop_xi is None and not p.depth_axis
  assert p.search.clearance == 0 and p.search.root_samples == 0
  # The published code's exploration term sqrt(c)·sqrt(2 ln N / n) with c = 20.
  assert p.c == pytest.approx(math.sqrt(20.0))
  assert p.search.num_simulations == 5000 and p.search.max_depth == 7


def test_unknown_preset_and_bad_values_are_refused():
  with pytest.raises(config_lib.ConfigError, match="unknown search preset 'best'"):
    config_lib.search_preset("best")
  with pytest.raises(config_lib.SearchConfigError, match="lam"):
    config_lib.PlanConfig(lam=1.5)
  with pytest.raises(config_lib.SearchConfigError, match="stop_xi"):
    config_lib.PlanConfig(stop_xi=0.5)


def test_a_preset_field_is_overridden_by_its_dotted_key():
  p = config_lib.override(config_lib.search_tuned(), [("search.num_simulations", 64)])
  assert p.search.num_simulations == 64 and p.search.root_samples == 128
  assert config_lib.from_dict(config_lib.to_dict(p), config_lib.PlanConfig) == p
