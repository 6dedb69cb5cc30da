"""Command line: `python -m sph2p_jax run SCENE.toml`, `run --resume DIR`, `plot DIR`,
`metrics DIR...` (the Zhou validation table).

Exit codes: 0 done; 2 bad input (one line, no traceback); 3 the simulation became
unstable (diagnostic printed, outputs kept); 130 interrupted by Ctrl-C or SIGTERM
(outputs and a checkpoint kept).
`run --resume DIR` continues the run in DIR from DIR/checkpoint.h5 with DIR/config.toml
(docs/robustness.md); --set may then change only time.*, health.* and
output.checkpoint_every, e.g. --set time.t_end=2.0 to extend a finished run.
"""
from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading


def _parser() -> argparse.ArgumentParser:
  p = argparse.ArgumentParser(prog="python -m sph2p_jax",
                              description="Two-phase SPH dam breaks in JAX.")
  sub = p.add_subparsers(dest="command", required=True)
  r = sub.add_parser("run", help="run a scene file")
  r.add_argument("scene", nargs="?", help="scene TOML file (not with --resume)")
  r.add_argument("--resume", metavar="DIR",
                 help="continue the run in DIR from DIR/checkpoint.h5 (with DIR/config.toml)")
  r.add_argument("--out", help="run directory (default runs/<scene name>)")
  r.add_argument("--with", dest="fragments", action="append", default=[], metavar="FILE",
                 help="a TOML fragment laid over the scene before --set, e.g. the "
                      "calibrated.toml that calibrate writes (repeatable)")
  r.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                 help="override a key, value read as TOML (repeatable)")
  r.add_argument("--force", action="store_true", help="overwrite an existing run directory")
  r.add_argument("--no-progress", action="store_true", help="no progress bar")
  pl = sub.add_parser("plot", help="draw the figures of a run into DIR/figures")
  pl.add_argument("dir")
  pl.add_argument("--compare", help="a second run directory drawn beside the first")
  m = sub.add_parser("metrics", help="the Zhou validation metrics of run directories, "
                                     "one markdown table row each (docs/validation.md)")
  m.add_argument("dirs", nargs="+", metavar="DIR")
  return p


def _one_line(message: str) -> str:
  """A message on one line: line breaks and other control characters escaped."""
  return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in message)


def _error(message: str) -> int:
  print(f"error: {_one_line(message)}", file=sys.stderr)
  return 2


def main(argv=None) -> int:
  args = _parser().parse_args(argv)
  if args.command == "run":
    return _run(args)
  if args.command == "metrics":
    return _metrics(args)
  return _plot(args)


def _run(args) -> int:
  from sph2p_jax import config
  if args.resume is not None:
    if args.scene is not None:
      return _error("give a SCENE file or --resume DIR, not both (a resumed run uses "
                    "DIR/config.toml)")
    if args.out is not None and os.path.abspath(args.out) != os.path.abspath(args.resume):
      return _error("--out has no meaning with --resume: the run continues in its "
                    "own directory")
    if args.fragments:
      return _error("--with has no meaning with --resume: the run keeps its own scene")
    if args.force:
      return _error("--force has no meaning with --resume: the run directory is "
                    "continued, not overwritten")
    out = args.resume
  elif args.scene is None:
    return _error("a SCENE file is required (or --resume DIR)")
  else:
    out = args.out or os.path.join("runs", os.path.splitext(os.path.basename(args.scene))[0])
  from sph2p_jax import health, run
  try:
    if args.resume is not None:
      cfg, ck = run.prepare_resume(out, args.set)
    else:
      cfg, ck = config.load_scene(args.scene, args.set, args.fragments), None
  except (run.ResumeError, config.ConfigError) as err:
    return _error(str(err))
  except Exception as err:  # noqa: BLE001 - a scene that crashes the checks is still input
    where = args.scene if args.resume is None else os.path.join(out, "config.toml")
    return _error(f"{where}: the scene could not be checked ({type(err).__name__}: "
                  f"{' '.join(str(err).split())}); this is a bug of sph2p_jax, please "
                  "report it with the file")
  try:
    with _sigterm_interrupts():
      if ck is not None:
        summary = run.resume_prepared(out, cfg, ck, progress=not args.no_progress)
      else:
        summary = run.run(cfg, out, progress=not args.no_progress, force=args.force)
  except (run.RunDirExists, run.ResumeError, config.ConfigError) as err:
    return _error(str(err))
  except health.SimulationUnstable as err:
    print(f"unstable: {err}; outputs up to then are in {out}", file=sys.stderr)
    return 3
  except KeyboardInterrupt:
    print(f"interrupted: outputs up to now are in {out}; continue with "
          f"python -m sph2p_jax run --resume {out}", file=sys.stderr)
    return 130
  except MemoryError:
    return _error("out of memory: raise scene.dp")
  resumed = summary.get("resumed_from_t")
  print(f"done: {summary['steps']} steps in {summary['run_s']:.1f} s "
        f"(+{summary['compile_s']:.1f} s compile), "
        f"{summary['particle_steps_per_s'] / 1e6:.2f} M particle-steps/s"
        + (f", resumed at t = {resumed[-1]:g} s" if resumed else "")
        + f"; outputs in {out}")
  return 0


@contextlib.contextmanager
def _sigterm_interrupts():
  """SIGTERM (a batch scheduler's stop, `kill PID`) ends the run as Ctrl-C does: the
  files are closed and a checkpoint of the last output instant is written."""
  if threading.current_thread() is not threading.main_thread():
    yield
    return

  def handler(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")

  previous = signal.signal(signal.SIGTERM, handler)
  try:
    yield
  finally:
    signal.signal(signal.SIGTERM, previous)


def _plot(args) -> int:
  from sph2p_jax import output, plots
  for d in [args.dir] + ([args.compare] if args.compare else []):
    try:
      output.require_run_dir(d)
    except FileNotFoundError as err:
      return _error(str(err))
  files = plots.plot_run(args.dir, compare=args.compare)
  print("wrote " + ", ".join(files))
  return 0


def _metrics(args) -> int:
  from sph2p_jax import config, metrics, output
  rows = []
  for d in args.dirs:
    try:
      output.require_run_dir(d)
      rows.append(metrics.run_table_row(d))
    except (FileNotFoundError, config.ConfigError) as err:
      return _error(f"{d}: {err}")
  print("| " + " | ".join(metrics.TABLE_COLUMNS) + " |")
  print("|" + "---|" * len(metrics.TABLE_COLUMNS))
  for row in rows:
    print("| " + " | ".join(row) + " |")
  return 0


if __name__ == "__main__":
  sys.exit(main())
