"""``python -m experiments.render --scene FILE.json [--index I] [--renderer pybullet|mujoco]
[--camera CAMERA.json] [--size H,W] [--no-settle] --out DIR``: a "photograph" of a scene spec.

Writes into DIR ``rgb.png``, ``depth.npy`` (float32 metres along the optical axis, H×W),
``masks.png`` (16-bit labels: 0 background, k = object k of the scene, counted from 1) and
``camera.json`` (the camera used; the training camera at ``--size`` without ``--camera``).
The scene is first settled with physics, as the closed loop settles it before its first
look. Bad input (a bad scene file or camera, a camera that sees past the table) is one line
on stderr and exit status 2, and nothing is written.
"""

from __future__ import annotations

import argparse
import sys

from tsjax import camera


def _size(text: str) -> tuple[int, int]:
  try:
    h, w = (int(v) for v in text.replace("x", ",").split(","))
  except ValueError:
    raise argparse.ArgumentTypeError(f"expected H,W (e.g. 96,128), got {text!r}") from None
  return h, w


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.render",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--scene", required=True, help="a scene-spec JSON file")
  p.add_argument("--index", type=int, default=0, help="which scene of the file")
  p.add_argument("--renderer", default="pybullet", choices=("pybullet", "mujoco"))
  p.add_argument("--camera", default=None, help="a camera JSON file (default: the training "
                                                "camera)")
  p.add_argument("--size", type=_size, default=camera.DEFAULT_SIZE,
                 help="H,W of the training camera's image without --camera (default 96,128)")
  p.add_argument("--no-settle", dest="settle", action="store_false",
                 help="render the poses of the file as they are")
  p.add_argument("--out", required=True, help="output folder")
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  from tsjax import photo_write, render  # pylint: disable=import-outside-toplevel
  from tsjax.world import physics, spec  # pylint: disable=import-outside-toplevel
  try:
    cam = (camera.load_camera(args.camera) if args.camera
           else camera.training_camera(render.check_size(args.size)))
    scenes = spec.load_scenes(args.scene)
    if not 0 <= args.index < len(scenes):
      raise spec.SpecError(f"{args.scene}: no scene {args.index} (it holds {len(scenes)})")
    scene = physics.settle(scenes[args.index]) if args.settle else scenes[args.index]
    # The training camera renders as the closed loop observes (render.render), bit for bit.
    obs = (render.render_camera(scene, cam, args.renderer) if args.camera
           else render.render(scene, cam.size, args.renderer))
  except render.RenderError as e:
    print(f"render: {args.camera or '--size'}: {e}", file=sys.stderr)
    return 2
  except (camera.CameraError, spec.SpecError) as e:
    print(f"render: {e}", file=sys.stderr)
    return 2
  labels = obs.seg.clip(0, None).astype("uint16")  # seg: -1 nothing, 0 table, k object k
  written = photo_write.publish(
      lambda d: photo_write.write_photo(d, obs.rgb, obs.depth, labels, cam), args.out)
  seen = len(set(labels.ravel().tolist()) - {0})
  print(f"{args.scene}#{args.index}: {len(scene.objects)} objects ({seen} in view), "
        f"{cam.height}×{cam.width} by {args.renderer}")
  print(f"wrote {len(written)} files to {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
