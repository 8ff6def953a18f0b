"""The data tests' fixtures: the tiny dataset (``tiny_dataset``), made once per test module,
and its trajectories."""

import pytest

from tiny_dataset import generate
from tsjax.data import store


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
  d = tmp_path_factory.mktemp("ttu") / "ds"
  generate(d)
  return str(d)


@pytest.fixture(scope="module")
def traj(data_dir):  # pylint: disable=redefined-outer-name
  return store.load(data_dir)
