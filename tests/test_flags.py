"""The shared command-line flags: the hand check's switch reaches the resolved plan."""

import argparse

import pytest

from experiments import flags
from tsjax import config as config_lib


def _plan(*argv):
  p = argparse.ArgumentParser()
  flags.add_search_flags(p)
  return flags.plan_from_args(p.parse_args(list(argv)))


@pytest.mark.parametrize("argv,on", [((), False), (("--hand-check",), True),
                                     (("--search", "paper", "--hand-check"), True),
                                     (("--hand-check", "--no-hand-check"), False)])
def test_hand_check_switch(argv, on):
  plan = _plan(*argv)
  assert plan.search.hand_check is on
  assert config_lib.to_dict(plan)["search"]["hand_check"] is on  # as results record it
