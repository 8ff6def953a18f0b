"""The shared command-line flags: the hand check's switch reaches the resolved plan, and is
on by default with an arm."""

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


@pytest.mark.parametrize("argv,on", [(("--executor", "panda"), True),
                                     (("--executor", "mujoco"), True),
                                     (("--executor", "teleport"), False),
                                     (("--executor", "panda", "--no-hand-check"), False),
                                     (("--executor", "teleport", "--hand-check"), True)])
def test_an_arm_checks_its_hand_unless_told_not_to(argv, on):
  p = argparse.ArgumentParser()
  flags.add_common(p)
  flags.add_search_flags(p)
  args = p.parse_args(["--run", "r"] + list(argv))
  assert flags.plan_from_args(args).search.hand_check is on
