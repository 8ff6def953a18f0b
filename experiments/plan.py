"""``python -m experiments.plan --run RUN --rgb FILE [--masks FILE|DIR] [--depth FILE]
[--camera FILE] [--method tsmcts] [--search tuned|paper] [--K K] ... [--steps N] [--seed S]
--out DIR``: plan moves on a photograph from disk.

The masks, the depth and the camera default to ``masks.png``, ``depth.npy`` and
``camera.json`` beside the image (``experiments.render`` writes such a folder); masks are
one 16-bit label image (0 background, k = object k) or a folder of one binary PNG per
object. An image from a camera other than the training one is warped onto the training
camera's view of the table plane first (``tsjax.photo``). Writes into DIR ``plan.json``
(``{"score", "objects", "moves", "config", "provenance"}``), ``plan.png`` (the image with
each move drawn as an arrow, and the scores) and ``predicted_K.png`` (the predicted image
after move K); move K + 1 is planned on the state move K predicts. Bad input (a missing or
unreadable file, masks of another size, an empty or overlapping mask, too many objects,
depth of the wrong shape, a bad camera) is one line on stderr and exit status 2, and
nothing is written.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys

from experiments import flags
from tsjax import names


def _dumps(record: dict) -> str:
  """JSON with one entry per line and short lists of numbers on one line."""
  text = json.dumps(record, indent=1)
  flat = lambda m: "[" + re.sub(r",\n\s*", ", ", m.group(1)) + "]"
  return re.sub(r"\[\n\s*([^\[\]{}\n]*(?:,\n\s*[^\[\]{}\n]*)*)\n\s*\]", flat, text) + "\n"


def parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m experiments.plan",
                              description=__doc__.split("\n\n")[0])
  p.add_argument("--run", required=True, help="run folder of experiments.train")
  p.add_argument("--rgb", required=True, help="the colour image (PNG, JPEG, ...)")
  p.add_argument("--masks", default=None, help="a label image or a folder of binary PNGs "
                                               "(default: masks.png beside the image)")
  p.add_argument("--depth", default=None, help=".npy in metres or 16-bit PNG in mm "
                                               "(default: depth.npy beside the image, if any)")
  p.add_argument("--camera", default=None, help="camera JSON (default: camera.json beside "
                                                "the image, if any)")
  p.add_argument("--method", default="tsmcts", choices=names.METHODS)
  p.add_argument("--steps", type=int, default=1, help="moves to plan (default 1)")
  p.add_argument("--seed", type=int, default=0, help="search keys")
  p.add_argument("--out", required=True, help="output folder")
  flags.add_search_flags(p)
  return p


def main(argv=None) -> int:
  args = parser().parse_args(argv)
  plan = flags.checked_plan(args, "plan")
  if plan is None:
    return 2
  if args.steps < 1:
    print(f"plan: --steps must be >= 1, got {args.steps}", file=sys.stderr)
    return 2
  # JAX loads here, once the flags are checked (--help and bad flags need none).
  from tsjax import camera, config, perception, photo  # pylint: disable=import-outside-toplevel
  from tsjax import photo_plan, photo_write  # pylint: disable=import-outside-toplevel
  from tsjax.eval import closed_loop, open_loop  # pylint: disable=import-outside-toplevel
  from tsjax.eval.networks import Networks  # pylint: disable=import-outside-toplevel
  from tsjax.provenance import provenance  # pylint: disable=import-outside-toplevel
  from tsjax.world import spec  # pylint: disable=import-outside-toplevel
  try:  # the files first: a bad one is refused before any network loads
    shot = photo.read_photo(args.rgb, args.masks, args.depth, args.camera,
                            spec.DEFAULT_MAX_OBJECTS)
    nets = Networks(args.run)
    shot = photo.to_view(shot, nets.size)
    out = open_loop.plan_moves(nets, shot.rgb, shot.masks, shot.depth, args.method, plan,
                               args.steps, args.seed)
  except (photo.PhotoError, camera.CameraError, perception.ObservationError,
          *closed_loop.input_errors()) as e:
    print(f"plan: {e}", file=sys.stderr)
    return 2
  cfg = out.config
  notes = list(nets.notes)
  if shot.depth is None and cfg.plan.depth_axis:
    notes.append("no depth: the rotation axes are the masks' ellipses")
  if len(out.actions) < args.steps:
    notes.append(f"no valid move after {len(out.actions)} moves")
  record = photo_plan.plan_record(shot, out.score, out.actions, out.predicted_scores,
                                  cfg.num_bins, cfg.grid)
  record["config"] = {
      "run": os.fspath(args.run), "method": args.method, "steps": args.steps,
      "seed": args.seed, "inputs": shot.files,
      "camera": None if shot.camera is None else camera.camera_to_dict(shot.camera),
      "warped": shot.warped,
      "size": list(nets.size), "num_bins": cfg.num_bins, "grid": list(cfg.grid),
      "plan": config.to_dict(cfg.plan), "notes": notes}
  record["provenance"] = provenance(record["config"], argv, module="experiments.plan")
  source = photo.read_rgb(args.rgb)

  def write(folder):
    with open(os.path.join(folder, "plan.json"), "w", encoding="utf-8") as f:
      f.write(_dumps(record))
    photo_write.write_png(os.path.join(folder, "plan.png"),
                          photo_plan.draw_plan(source, record))
    for k, image in enumerate(out.predicted):
      photo_write.write_png(os.path.join(folder, f"predicted_{k + 1}.png"), image)

  written = photo_write.publish(write, args.out)
  print(f"score {record['score']:.3f} ({len(shot.masks)} objects"
        + (", warped from its camera" if record["config"]["warped"] else "") + ")")
  for k, m in enumerate(record["moves"]):
    to = "" if m["to_table_xy"] is None else f" = table ({m['to_table_xy'][0]:+.3f}, " \
                                             f"{m['to_table_xy'][1]:+.3f}) m"
    print(f"move {k + 1}: object {m['object']} (mask {record['objects'][m['object']]['mask']})"
          f" to pixel ({m['to_pixel'][0]:.1f}, {m['to_pixel'][1]:.1f}){to}, turn "
          f"{m['rotation_deg']:+.1f}°, predicted score {m['predicted_score']:.3f}")
  for note in notes:
    print(f"note: {note}")
  print(f"wrote {len(written)} files to {args.out}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
