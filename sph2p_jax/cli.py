"""Command line: `python -m sph2p_jax run SCENE.toml` and `python -m sph2p_jax plot DIR`.

Exit codes: 0 done; 2 bad input (one line, no traceback); 3 the simulation became
unstable (diagnostic printed, outputs kept); 130 interrupted (outputs kept).
"""
from __future__ import annotations

import argparse
import os
import sys


def _parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m sph2p_jax",
                              description="Two-phase SPH dam breaks in JAX.")
  sub = p.add_subparsers(dest="command", required=True)
  r = sub.add_parser("run", help="run a scene file")
  r.add_argument("scene", help="scene TOML file")
  r.add_argument("--out", help="run directory (default runs/<scene name>)")
  r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                 help="override a key, value read as TOML (repeatable)")
  r.add_argument("--force", action="store_true", help="overwrite an existing run directory")
  r.add_argument("--no-progress", action="store_true", help="no progress bar")
  pl = sub.add_parser("plot", help="draw the figures of a run into DIR/figures")
  pl.add_argument("dir")
  pl.add_argument("--compare", help="a second run directory drawn beside the first")
  return p


def _error(message: str) -> int:
  print(f"error: {message}", file=sys.stderr)
  return 2


def main(argv=None) -> int:
  args = _parser().parse_args(argv)
  if args.command == "run":
    return _run(args)
  return _plot(args)


def _run(args) -> int:
  from sph2p_jax import config
  try:
    cfg = config.load_scene(args.scene, args.set)
  except config.ConfigError as err:
    return _error(str(err))
  out = args.out or os.path.join("runs", os.path.splitext(os.path.basename(args.scene))[0])
  from sph2p_jax import health, run
  try:
    summary = run.run(cfg, out, progress=not args.no_progress, force=args.force)
  except run.RunDirExists as err:
    return _error(str(err))
  except health.SimulationUnstable as err:
    print(f"unstable: {err}; outputs up to then are in {out}", file=sys.stderr)
    return 3
  except KeyboardInterrupt:
    print(f"interrupted: outputs up to now are in {out}", file=sys.stderr)
    return 130
  except MemoryError:
    return _error("out of memory: raise scene.dp")
  print(f"done: {summary['steps']} steps in {summary['run_s']:.1f} s "
        f"(+{summary['compile_s']:.1f} s compile), "
        f"{summary['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s; outputs in {out}")
  return 0


def _plot(args) -> int:
  from sph2p_jax import plots
  for d in [args.dir] + ([args.compare] if args.compare else []):
    if not os.path.exists(os.path.join(d, "results.h5")):
      return _error(f"{d} holds no results.h5: is it a run directory?")
  files = plots.plot_run(args.dir, compare=args.compare)
  print("wrote " + ", ".join(files))
  return 0


if __name__ == "__main__":
  sys.exit(main())
