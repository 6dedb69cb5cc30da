"""Command line: `python -m sph2p_jax run SCENE.toml`, `run --resume DIR`, `plot DIR`,
`metrics DIR...` (the Zhou validation table; by the scene, or --against, a wavemaker's
waves, Lobovsky's wall sensors or a column's surge front), `measure DIR [--with
FRAGMENT]` (probes read on a run's snapshots), `calibrate SCENE.toml --data ...` (the
same as `python -m sph2p_jax.calibrate`, docs/calibration.md).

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
import math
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
                                     "one markdown table row each (docs/validation.md); "
                                     "of wavemaker runs, their waves against linear theory; "
                                     "of runs of Lobovsky et al.'s scene, its wall sensors; "
                                     "of a column twice as high as wide, its surge front")
  m.add_argument("dirs", nargs="+", metavar="DIR")
  m.add_argument("--against", choices=AGAINST, default=AGAINST[0],
                 help="the experiment: auto (the default) reads a wavemaker's waves, a "
                      "Zhou tank (3.22 m) against Zhou and Buchner and another tank of "
                      "Zhou's shape against Lobovsky et al. (2014); lobovsky reads any "
                      "scene of that shape against Lobovsky by similarity (the Zhou "
                      "scenes' P006, P060 and P at his 3, 30 and 80 mm); surge reads a "
                      "column twice as high as wide (the default for one) against Martin "
                      "& Moyce's and Koshizuka & Oka's surge fronts")
  m.add_argument("--windows", metavar="T0,T1,...",
                 help="instead: the RMSE of p* at P against Buchner's P1 over each window "
                      "between these t* edges and over the whole (docs/validation.md); "
                      "with --probe H1 or S1, that level gauge's RMSE [m] against Zhou's")
  m.add_argument("--probe", metavar="NAME",
                 help="read this pressure probe as the one at P (for example P_D90, the "
                      "sensor face of the Zhou scenes); with --windows also a level gauge "
                      "at Zhou's H1 / S1")
  ms = sub.add_parser("measure", help="probes read on a run's snapshots after the run "
                                      "(DualSPHysics' MeasureTool): DIR/measure.csv")
  ms.add_argument("dir")
  ms.add_argument("--with", dest="fragments", action="append", default=[],
                  metavar="FRAGMENT", help="a TOML fragment of [[probes.*]] tables: its "
                  "probes of a kind replace the run's of that kind")
  ms.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                  help="a probes key, as run's --set")
  ms.add_argument("--out", help="the CSV to write (default DIR/measure.csv)")
  ms.add_argument("--force", action="store_true", help="replace an existing --out file")
  sub.add_parser("calibrate", help="fit gas_alpha (and delta) to a pressure series: "
                                   "calibrate --help (docs/calibration.md)")
  return p


def _one_line(message: str) -> str:
  """A message on one line: line breaks and other control characters escaped."""
  return "".join(c if c.isprintable() or c == " " else repr(c)[1:-1] for c in message)


class _ForwardProgress:
  """calibrate.Problem.progress for the command line: the forward runs' simulated time,
  printed at most every ``every`` seconds of wall time (a landscape at dp 0.04 is one
  call of 15-25 minutes)."""

  def __init__(self, t_end: float, every: float = 60.0, log=print):
    self.t_end, self.every, self.log = float(t_end), float(every), log
    self.last_t, self.t0, self.shown = math.inf, 0.0, 0.0

  def __call__(self, t):
    import time
    t, now = float(t), time.monotonic()
    if t < self.last_t:                                   # a new batch starts
      self.t0 = self.shown = now
    self.last_t = t
    if now - self.shown >= self.every:
      self.shown = now
      self.log(f"  forward runs at t = {t:.4g} of {self.t_end:.4g} s "
               f"({t / self.t_end:.0%}) after {(now - self.t0) / 60:.1f} min")


def _error(message: str) -> int:
  print(f"error: {_one_line(message)}", file=sys.stderr)
  return 2


def main(argv=None) -> int:
  argv = sys.argv[1:] if argv is None else list(argv)
  if argv[:1] == ["calibrate"]:        # its own parser: calibrate_main
    return calibrate_main(argv[1:])
  args = _parser().parse_args(argv)
  if args.command == "run":
    return _run(args)
  if args.command == "metrics":
    return _metrics(args)
  if args.command == "measure":
    return _measure(args)
  return _plot(args)


def _measure(args) -> int:
  from sph2p_jax.io import config, output
  from sph2p_jax.measure import post
  out = args.out or os.path.join(args.dir, post.MEASURE)
  try:
    output.require_run_dir(args.dir)            # before --out's checks, which name it
    post.check_out(args.dir, out, args.force)
    table = post.measure(args.dir, args.fragments, args.set)
    output.write_table(out, table)
  except (OSError, ValueError, config.ConfigError) as err:
    return _error(str(err))
  print(f"{len(table) - 1} probes at {len(table['t'])} snapshots -> {out}")
  return 0


def _run(args) -> int:
  from sph2p_jax.io import config, spec as spec_mod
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
  from sph2p_jax import run
  from sph2p_jax.numerics import health
  try:
    if args.resume is not None:
      spec, ck = run.prepare_resume(out, args.set)
    else:
      spec, ck = spec_mod.load(args.scene, args.set, args.fragments), None
      run.check_dir(out, args.force)
    config.check_memory(spec)
    built = run.build(spec)          # before the run directory is touched
  except (run.ResumeError, run.RunDirExists, run.RunDirUnusable, config.ConfigError) as err:
    return _error(str(err))
  except MemoryError:
    return _error("out of memory: raise scene.dp")
  except Exception as err:  # noqa: BLE001 - a scene that crashes the checks is still input
    where = args.scene if args.resume is None else os.path.join(out, "config.toml")
    return _error(f"{where}: the scene could not be checked ({type(err).__name__}: "
                  f"{' '.join(str(err).split())}); this is a bug of sph2p_jax, please "
                  "report it with the file")
  try:
    with _sigterm_interrupts():
      if ck is not None:
        summary = run.resume_prepared(out, spec, ck, progress=not args.no_progress,
                                      built=built)
      else:
        summary = run.run(spec, out, progress=not args.no_progress, force=args.force,
                          built=built)
  except (run.RunDirExists, run.RunDirUnusable, run.ResumeError, config.ConfigError) as err:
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
        + (f", {summary['confined_particle_steps']} particle-steps put back at the tank's "
           f"bound (walls.confine)" if summary.get("confined_particle_steps") else "")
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
  from sph2p_jax import plots
  from sph2p_jax.io import output
  for d in [args.dir] + ([args.compare] if args.compare else []):
    try:
      output.require_run_dir(d)
    except FileNotFoundError as err:
      return _error(str(err))
  try:
    files = plots.plot_run(args.dir, compare=args.compare)
  except plots.PlotError as err:
    return _error(str(err))
  print("wrote " + ", ".join(files))
  for name, why in files.skipped.items():
    print(f"not drawn: {name} ({why})", file=sys.stderr)
  bare = plots.without_snapshots([args.dir] + ([args.compare] if args.compare else []))
  if bare:
    print(f"not drawn: {' and '.join(plots.SNAPSHOT_FIGURES)} ({' and '.join(bare)} "
          f"{'holds' if len(bare) == 1 else 'hold'} no snapshots: output.snapshots was "
          "off, or the run stopped before its first)", file=sys.stderr)
  return 0


AGAINST = ("auto", "zhou", "lobovsky", "surge")


def _experiment_of(spec, against: str) -> str:
  """Which table ``metrics`` prints for a run: "waves" (a wavemaker's), "bore" (a
  piston's, with level gauges), "zhou", "lobovsky" or "surge" (a column twice as high as
  wide: its front); ``against`` as --against. Raises ValueError for --against lobovsky or
  surge on a scene not of the shape (lobovsky.geometry, surge.column say how)."""
  from sph2p_jax.measure import bore, lobovsky, metrics, surge, waves
  shape = {"lobovsky": lobovsky.geometry, "surge": surge.column}
  if against in shape:
    shape[against](spec)
    return against
  if against == "zhou":
    return "zhou"
  if waves.paddle(spec) is not None:
    return "waves"
  if bore.piston(spec) is not None and spec.probes.level:
    return "bore"
  if abs(float(spec.scene.tank[0]) - metrics.ZHOU_TANK_LENGTH) > 1e-6:
    for kind, check in shape.items():
      try:
        check(spec)
        return kind
      except ValueError:
        pass
  return "zhou"


def _metrics(args) -> int:
  from sph2p_jax.measure import bore, lobovsky, metrics, surge, waves
  from sph2p_jax.io import config, output, spec as spec_mod
  if args.windows is not None:
    try:
      try:
        edges = [float(e) for e in args.windows.split(",")]
      except ValueError:
        raise metrics.WindowError(f"not numbers: {args.windows!r}") from None
      for d in args.dirs:
        output.require_run_dir(d)
      lines = metrics.window_table(args.dirs, edges, args.probe)
    except metrics.WindowError as err:
      return _error(f"--windows: {err}")
    except (FileNotFoundError, ValueError, config.ConfigError) as err:
      return _error(str(err))
    print("\n".join(lines))
    return 0
  kinds = []
  for d in args.dirs:
    try:
      output.require_run_dir(d)
      kinds.append(_experiment_of(spec_mod.load_stored(os.path.join(d, output.CONFIG)),
                                  args.against))
    except (FileNotFoundError, ValueError, config.ConfigError) as err:
      return _error(f"{d}: {err}")
  if len(set(kinds)) > 1:
    return _error("these runs mix scenes of different tables ("
                  + ", ".join(f"{d}: {k}" for d, k in zip(args.dirs, kinds))
                  + "): give each kind its own command")
  if kinds[0] != "zhou":
    table, read = {"waves": (waves.table, waves.run_waves),        # measure/waves.py
                   "bore": (bore.table, bore.run_bore),            # measure/bore.py
                   "lobovsky": (lobovsky.table, lobovsky.run_lobovsky),
                   "surge": (surge.table, surge.run_surge)}[kinds[0]]
    try:
      print("\n".join(table([read(d) for d in args.dirs])))
    except (FileNotFoundError, ValueError) as err:
      return _error(str(err))
    return 0
  rows = []
  for d in args.dirs:
    try:
      rows.append(metrics.run_table_row(d, args.probe))
    except (FileNotFoundError, ValueError, config.ConfigError) as err:
      return _error(f"{d}: {err}")
  print("| " + " | ".join(metrics.TABLE_COLUMNS) + " |")
  print("|" + "---|" * len(metrics.TABLE_COLUMNS))
  for row in rows:
    print("| " + " | ".join(row) + " |")
  return 0


def calibrate_main(argv=None) -> int:
  """`python -m sph2p_jax.calibrate` (also `python -m sph2p_jax calibrate`): a
  calibration.staged_fit of a scene against a pressure series, its report and figures."""
  import jax.numpy as jnp
  import numpy as np
  from sph2p_jax.numerics import health
  from sph2p_jax import plots
  from sph2p_jax.io import config as config_mod, data as data_mod, spec as spec_mod
  from sph2p_jax.calibrate import (PARAMS, REFINEMENTS, Problem, Remembered,
                                   note_reproducibility, probe_kind, probe_names,
                                   probe_unit, reference, reference_unit, staged_fit,
                                   to_unconstrained)
  from sph2p_jax.io.evaluations import EvaluationsError
  ap = argparse.ArgumentParser(prog="python -m sph2p_jax.calibrate",
                               description="Fit gas_alpha (and delta) to a pressure series.")
  ap.add_argument("scene")
  ap.add_argument("--data", required=True, help="zhou-P, buchner-P1 (Pa), zhou-H1, zhou-H2 (m) or a "
                  "CSV (t, PROBE)")
  ap.add_argument("--params", default="gas_alpha", help="gas_alpha[,delta]")
  ap.add_argument("--probe", default="P")
  ap.add_argument("--window", help="T0,T1 [s]")
  ap.add_argument("--iters", type=int, default=20)
  ap.add_argument("--lr", type=float, default=0.2)
  ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
  ap.add_argument("--landscape", metavar="A1,A2,...",
                  help="first evaluate the loss at these gas_alpha values (other parameters "
                       "at their start) as one jax.vmap: landscape.csv, landscape.png; the "
                       "gradient stage starts from its best point when that beats the start")
  ap.add_argument("--refine", default=REFINEMENTS[0], choices=REFINEMENTS,
                  help="the stage after the landscape: Adam on the gradient (--iters, --lr) "
                       "or zoom: --levels successive landscapes around its best point, each "
                       "half as wide (with delta too: one parameter after the other; "
                       "docs/calibration.md)")
  ap.add_argument("--levels", type=int, default=4, help="zoom levels (--refine zoom)")
  ap.add_argument("--zoom-width", metavar="NAME=W,...",
                  help="the zoom's first half-widths (default: gas_alpha the landscape's "
                       "spacing at its best point, delta its start value)")
  ap.add_argument("--out", default="runs/calibration",
                  help="the report, figures and evaluations.csv: every forward run, kept "
                       "as it ends; the same calibration started again with this --out "
                       "(after a kill, or with more --levels) does not run them again")
  args = ap.parse_args(argv)
  try:
    spec = spec_mod.load(args.scene, args.set)
    config_mod.check_memory(spec)
    params = tuple(p.strip() for p in args.params.split(",") if p.strip())
    bad = [p for p in params if p not in PARAMS]
    if bad or not params:
      raise config_mod.ConfigError("--params", f"choose from {list(PARAMS)}, got {args.params!r}")
    window = None
    if args.window:
      try:
        window = tuple(float(v) for v in args.window.split(","))
        assert len(window) == 2 and window[0] < window[1]
      except (ValueError, AssertionError):
        raise config_mod.ConfigError("--window", f"must read T0,T1 with T0 < T1, got {args.window!r}") from None
    landscape = None
    if args.landscape:
      try:
        landscape = [float(v) for v in args.landscape.split(",")]
        assert landscape and min(landscape) >= 0
      except (ValueError, AssertionError):
        raise config_mod.ConfigError("--landscape", "must read A1,A2,... with gas_alpha "
                                     f"values >= 0, got {args.landscape!r}") from None
      if "gas_alpha" not in params:
        raise config_mod.ConfigError("--landscape", "scans gas_alpha: add it to --params")
    if not 1 <= args.iters <= 100000:
      raise config_mod.ConfigError("--iters", f"the gradient stage's Adam steps: must be 1 "
                                   f"to 100000, got {args.iters}")
    if not (math.isfinite(args.lr) and args.lr > 0):
      raise config_mod.ConfigError("--lr", f"Adam's learning rate: must be a positive "
                                   f"number, got {args.lr}")
    if os.path.exists(args.out) and not os.path.isdir(args.out):
      raise config_mod.ConfigError("--out", f"{args.out} is a file, not a directory: "
                                   "choose another --out")
    widths = None
    if args.refine == "zoom":
      if landscape is None:
        raise config_mod.ConfigError("--refine", "zoom refines from a landscape over "
                                     "gas_alpha: give --landscape A1,A2,...")
      if not 1 <= args.levels <= 50:
        raise config_mod.ConfigError("--levels", f"must be 1 to 50, got {args.levels}")
    if args.zoom_width:
      if args.refine != "zoom":
        raise config_mod.ConfigError("--zoom-width", "is the zoom's: add --refine zoom")
      try:
        widths = {k.strip(): float(v) for k, v in
                  (item.split("=") for item in args.zoom_width.split(","))}
        assert all(k in params and math.isfinite(v) and v > 0 for k, v in widths.items())
      except (ValueError, AssertionError):
        raise config_mod.ConfigError("--zoom-width", f"must read NAME=W,... with NAME among "
                                     f"--params {list(params)} and W > 0, got "
                                     f"{args.zoom_width!r}") from None
    t_ref, p_ref = reference(args.data, args.probe)
    if probe_kind(spec, args.probe) is None:
      raise config_mod.ConfigError("--probe", f"{args.probe!r} is not a probe of the scene "
                                   f"(its probes: {probe_names(spec)})")
    unit, data_unit = probe_unit(spec, args.probe), reference_unit(args.data)
    if data_unit is not None and data_unit != unit:
      raise config_mod.ConfigError("--data", f"{args.data} is a series in {data_unit} and "
                                   f"probe {args.probe!r} reads {unit}: choose a probe in "
                                   f"{data_unit} (--probe) or data in {unit} (a CSV)")
    if not spec.scene.air and "gas_alpha" in params:
      raise config_mod.ConfigError("scene.air", "gas_alpha acts on air: calibrate a two-phase scene")
    problem = Problem(spec, args.probe, t_ref, p_ref, window, params)
  except (config_mod.ConfigError, data_mod.DataError, ValueError) as err:
    return _error(str(err))
  except health.SimulationUnstable as err:
    print(f"unstable: the scene as given, the fit's start, fails in the forward run that "
          f"sizes the calibration's steps: {err}; start from values at which `python -m "
          f"sph2p_jax run {' '.join([args.scene] + [f'--set {kv}' for kv in args.set])}` "
          "completes", file=sys.stderr)
    return 3
  try:
    os.makedirs(args.out, exist_ok=True)
  except OSError as err:
    return _error(f"--out {args.out}: cannot be made ({err.strerror})")
  try:      # forward runs on file in DIR (a calibration started again) are not run again
    remembered = Remembered(problem, args.out)
  except EvaluationsError as err:
    return _error(str(err))
  problem.progress = _ForwardProgress(problem.times[-1], log=lambda m: print(m, flush=True))
  if remembered.file.known:
    print(f"{len(remembered.file.known)} forward runs on file in {remembered.file.path}: "
          "not run again")
  start = {n: getattr(spec.physics, n) for n in params}
  if "gas_alpha" in start and start["gas_alpha"] <= 0:
    start["gas_alpha"] = 0.5
  print(f"calibrating {params} from {start} against {args.data} ({len(problem.t_ref)} points), "
        f"{problem.steps_per_interval} steps per {spec.output.every} s interval")
  try:
    lands = None
    if landscape is not None:
      cand, (losses, series) = _calibration_landscape(remembered, start, landscape, args.out)
      lands = (cand, losses)
    before = None
    if args.refine == "zoom":         # forward only: the zoom takes no gradient
      loss0, series0, _ = remembered.landscape([[start[n] for n in params]])
      if np.isfinite(loss0[0]):
        before = (float(loss0[0]), None, series0[0])
    if before is None:
      before = problem.value_and_grad(jnp.asarray([to_unconstrained(n, start[n])
                                                   for n in params]))
  except health.SimulationUnstable as err:
    if lands is None or not np.isfinite(lands[1]).any():
      print(f"unstable: {err}", file=sys.stderr)
      return 3
    before = None
  try:
    result = staged_fit(remembered, start, args.iters, args.lr, landscape=lands,
                        refine=args.refine, levels=args.levels, widths=widths,
                        start_loss=None if before is None or args.refine != "zoom"
                        else before[0])
  except health.SimulationUnstable as err:
    print(f"unstable: {err}", file=sys.stderr)
    return 3
  best = result.best
  if result.best_from == "landscape":
    after = series[result.landscape["best_index"]]
  elif result.best_from == "zoom":              # a forward run, no gradient needed
    after = problem.landscape([[best[n] for n in params]])[1][0]
    note_reproducibility(result, float(problem.loss_of_series(jnp.asarray(after)))
                         if np.isfinite(after).all() else math.inf)
  else:
    after = problem.value_and_grad(jnp.asarray([to_unconstrained(n, best[n]) for n in params]))[2]
  plots.calibration_fit(problem.t_ref, problem.p_ref, problem.times,
                        None if before is None else before[2], after, start, best,
                        problem.probe_name, os.path.join(args.out, "calibration.png"),
                        unit=problem.unit)
  write_calibration_report(result, args.out, args.data, probe=args.probe, window=window)
  return 0


def write_calibration_report(result, out: str, data: str, log=print, **about):
  """DIR/history.csv, summary.json and calibrated.toml of a ``calibrate.staged_fit``
  (a ``calibrate.Calibration``); prints them.

  summary.json: ``Calibration.summary()`` (both stages' best points, the one chosen, the
  reliability with its warnings) after ``data`` and ``about`` (probe, window).
  calibrated.toml names both stages' best points and the warnings in its comments.
  """
  import csv
  import json
  from sph2p_jax.calibrate import finite_or_none
  os.makedirs(out, exist_ok=True)
  with open(os.path.join(out, "history.csv"), "w", newline="") as f:
    w = csv.DictWriter(f, fieldnames=list(result.history[0]))
    w.writeheader()
    w.writerows(result.history)
  with open(os.path.join(out, "summary.json"), "w") as f:
    json.dump(finite_or_none({"data": data, **about}) | result.summary(), f, indent=1)
    f.write("\n")
  land, best, warnings = result.landscape, result.best, result.reliability["warnings"]
  stages = ((f"landscape best {land['best']} loss {land['best_loss']:.6g}; " if land else "")
            + f"{'zoom' if result.refine == 'zoom' else 'gradient fit'} "
            f"(from the {result.fit_start_from} {result.fit_start}) best "
            f"{result.fit_best} loss {result.fit_best_loss:.6g}")
  with open(os.path.join(out, "calibrated.toml"), "w") as f:
    f.write(f"# fitted by sph2p_jax.calibrate against {data}: loss {result.best_loss:.6g} "
            f"(start {result.start_loss:.6g}), the best point of the {result.best_from}\n"
            f"# {stages}\n")
    f.writelines(f"# warning: {line}\n" for line in warnings)
    f.write(f"# use: python -m sph2p_jax run SCENE.toml --with "
            f"{os.path.join(out, 'calibrated.toml')}\n[physics]\n")
    f.writelines(f"{n} = {best[n]!r}\n" for n in result.params)
  _print_calibration_reliability(result, log)
  log(stages)
  log(f"best {best} ({result.best_from}): loss {result.start_loss:.6g} -> "
      f"{result.best_loss:.6g}; wrote {out}/calibrated.toml, summary.json, history.csv")


def _print_calibration_reliability(result, log=print):
  rel = result.reliability
  for n, g in rel["gradient"].items():
    if len(g["last"]) > 1:
      log(f"reliability: d loss/d {n} over the last {len(g['last'])} iterates: "
          f"{g['min']:.3g} to {g['max']:.3g}, mean {g['mean']:.3g}, std {g['std']:.3g}, "
          f"{g['sign_changes']} sign changes")
  c = rel["consistency"]
  if c is not None:
    log(f"reliability: loss changes between them {c['loss_change_rms']:.3g} (RMS), as the "
        f"gradients predict them {c['predicted_change_rms']:.3g}, error "
        + ("not judged (the loss hardly changed)" if c["ratio"] is None
           else f"{c['ratio']:.3g} x the change"))
  for n, it in rel["iterates"].items():
    log(f"reliability: last three iterates of {n} spread {it['spread']:.1%}")
  if "loss_range" in rel:
    rng = rel["loss_range"]
    log(f"reliability: loss {rng['min']:.4g} to {rng['max']:.4g} over {rng['points']} points "
        f"({rng['relative']:.1%} of the largest)"
        + ("" if rng["judged"] else ", too close together to judge flatness"))
  r = rel.get("reproducibility")
  if r is not None:
    log(f"reliability: the best point's loss {r['loss_in_batch']:.6g} in its batch, "
        f"{r['loss_alone']:.6g} run on its own (spread {r['spread']:.3g}"
        + (f"; the zoom's gain over the landscape {r['zoom_gain']:.3g})" if "zoom_gain" in r
           else ")"))
  for line in rel["warnings"]:
    log(f"warning: {line}")


def _calibration_landscape(problem, start, values, out):
  """The loss over gas_alpha candidates (one vmapped run): landscape.csv,
  landscape_series.csv, landscape.png."""
  import csv
  import time
  import numpy as np
  from sph2p_jax import plots
  cand = np.array([[a if n == "gas_alpha" else start[n] for n in problem.params]
                   for a in values])
  t0 = time.perf_counter()
  losses, series, how = problem.landscape(cand)
  wall = time.perf_counter() - t0
  ref = series[int(np.argmin(values))]
  rms = np.sqrt(np.nanmean((series - ref) ** 2, axis=1))
  with open(os.path.join(out, "landscape.csv"), "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["gas_alpha", "loss", f"rms_change_of_probe_{problem.unit.replace('/', '_per_')}"])
    w.writerows([[a, float(l), float(r)] for a, l, r in zip(values, losses, rms)])
  with open(os.path.join(out, "landscape_series.csv"), "w", newline="") as f:
    w = csv.writer(f)
    w.writerow(["t"] + [f"{problem.probe_name}_gas_alpha={a:g}" for a in values])
    w.writerows([[t, *map(float, col)] for t, col in zip(problem.times, series.T)])
  print(f"landscape ({how}, {wall:.1f} s):")
  for a, l, r in zip(values, losses, rms):
    change = f"{r:.0f}" if problem.unit == "Pa" else f"{r:.4g}"
    print(f"  gas_alpha={a:.4g}  loss={l:.6g}  probe change {change} {problem.unit} rms")
  plots.calibration_landscape(values, losses, problem.t_ref, problem.p_ref, problem.times,
                              series, problem.probe_name, how,
                              os.path.join(out, "landscape.png"), unit=problem.unit)
  return cand, (losses, series)


if __name__ == "__main__":
  sys.exit(main())
