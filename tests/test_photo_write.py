"""Writing photographs and plans (``tsjax.photo_write``): a folder published only whole."""

import os

import pytest

from tsjax import photo_write


def test_publish_leaves_out_untouched_when_making_fails(tmp_path):
  out = tmp_path / "out"

  def fail(folder):
    (open(os.path.join(folder, "half.json"), "w")).close()
    raise RuntimeError("disk full")

  with pytest.raises(RuntimeError):
    photo_write.publish(fail, out)
  assert not out.exists() and os.listdir(tmp_path) == []
  out.mkdir()
  (out / "keep.txt").write_text("x")
  photo_write.publish(lambda d: open(os.path.join(d, "plan.json"), "w").close(), out)
  assert sorted(os.listdir(out)) == ["keep.txt", "plan.json"]
