"""``python -m experiments.bench [--json] [--quick] [--only PART,...] [--preset P]``: the
performance figures of DESIGN.md, measured in one run.

Each part lives in ``experiments/benchmarks/<part>.py`` and exposes ``run(quick) -> dict``
of flat keys; a part whose module is not there yet is skipped. ``--preset paper`` (or
``quick``, ``tiny``) measures instead what one device does at that preset's scale
(``experiments/benchmarks/scale.py``: the scorer's and the policy's training and inference,
the search's simulations per second, the planning memory per tree, the device's peak
memory), the figures to record when a GPU is at hand.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
import time

from experiments import flags

PARTS = ("nn", "dataset", "search", "policy", "memory")
OPTIONAL_PARTS = ("host_memory",)  # run only when named: minutes of rendering and training
SCALE_PRESETS = ("paper", "quick", "tiny")


def _parts(only: str | None) -> tuple[str, ...]:
  if not only:
    return PARTS
  names = tuple(p.strip() for p in only.split(",") if p.strip())
  unknown = [p for p in names if p not in PARTS + OPTIONAL_PARTS]
  if unknown:
    raise SystemExit(f"bench: unknown part {unknown[0]!r} "
                     f"(known: {', '.join(PARTS + OPTIONAL_PARTS)})")
  return names


def main(argv=None) -> int:
  parser = argparse.ArgumentParser(prog="python -m experiments.bench", description=__doc__)
  parser.add_argument("--json", action="store_true", help="print one flat JSON object")
  parser.add_argument("--quick", action="store_true", help="fewer iterations per figure")
  parser.add_argument("--only", default=None, help="comma-separated parts: " + ",".join(PARTS)
                      + " (default), or " + ",".join(OPTIONAL_PARTS))
  parser.add_argument("--preset", default=None, choices=SCALE_PRESETS,
                      help="measure one device at this preset's scale instead of the parts")
  flags.add_compile_cache(parser)
  args = parser.parse_args(argv)
  flags.start_compile_cache(args)
  results: dict = {}
  if args.preset is not None:
    from experiments.benchmarks import scale  # pylint: disable=import-outside-toplevel
    print(f"[bench] scale at the {args.preset} preset ...", file=sys.stderr)
    results.update(scale.run(quick=args.quick, preset=args.preset))
  for part in () if args.preset is not None else _parts(args.only):
    try:
      module = importlib.import_module(f"experiments.benchmarks.{part}")
    except ModuleNotFoundError as e:
      if e.name and e.name.startswith("experiments.benchmarks"):
        print(f"[bench] {part}: not available yet, skipped", file=sys.stderr)
        continue
      raise
    start = time.perf_counter()
    print(f"[bench] {part} ...", file=sys.stderr)
    results.update(module.run(quick=args.quick))
    print(f"[bench] {part} done in {time.perf_counter() - start:.1f} s", file=sys.stderr)
  if args.json:
    from tsjax.provenance import provenance  # pylint: disable=import-outside-toplevel
    results["provenance"] = provenance(vars(args), sys.argv[1:] if argv is None else argv,
                                       module="experiments.bench")
    print(json.dumps(results, sort_keys=True))
  else:
    width = max((len(k) for k in results), default=0)
    for key in sorted(results):
      value = results[key]
      text = f"{value:.4g}" if isinstance(value, float) else str(value)
      print(f"{key:<{width}}  {text}")
  return 0


if __name__ == "__main__":
  sys.exit(main())
