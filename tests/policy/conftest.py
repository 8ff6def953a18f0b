"""The policy tests' fixtures: the dataset of ``policy_cases.SPLIT``, made once per test
module, and its trajectories."""

import pytest

from policy_cases import SPLIT, fake_trajectories, write_dataset


@pytest.fixture(scope="module")
def dataset(tmp_path_factory):
  traj = fake_trajectories(n=4, t=3)
  return write_dataset(str(tmp_path_factory.mktemp("ds") / "ds"), traj, SPLIT), traj
