"""One run of a scene to its directory: the work behind `python -m sph2p_jax run`.

``run(spec, DIR)`` starts a run (a spec.RunSpec, or a config dict); ``resume(DIR)``
continues one from DIR/checkpoint.h5 (checkpoint.py) with DIR/config.toml: probes.csv
and the snapshot files are cut back to the checkpoint's instant and continued
(output.RunWriter), summary.json rewritten. A checkpoint is written every
output.checkpoint_every simulated seconds, and in any case at the end, on Ctrl-C and on
failure (then: the last output instant reached, healthy).
See docs/robustness.md.
"""
from __future__ import annotations

import contextlib
import math
import os
import signal
import sys
import threading
import time
import tomllib
from typing import NamedTuple

import numpy as np

from sph2p_jax import api
from sph2p_jax.numerics import compiler, health, rhs
from sph2p_jax.measure import metrics, probes
from sph2p_jax.io import checkpoint, config as config_mod, output
from sph2p_jax.numerics import driver as simulate_mod
from sph2p_jax.io import scene as scene_mod, spec as spec_mod
from sph2p_jax.io.spec import RunSpec
from sph2p_jax.physics.state import AIR, EXCLUDED, as_built, counts

# What may differ between a checkpoint's config and the resumed run's (DIR/config.toml
# and --set): stepping and stopping choices. Anything else would change the particles,
# the model, the neighbour search or the layout of the output files.
RESUMABLE_SECTIONS = ("time", "health")
RESUMABLE_KEYS = ("output.checkpoint_every",)
# what a state means depends on its scheme (the kick-drift carries the velocity of its
# half step, Verlet the previous step's fields): a resume keeps the scheme it was run with
NOT_RESUMABLE = ("time.scheme",)
STATS_FIELDS = ("steps", "chunks", "reallocations", "rebuilds", "confined", "compile_s",
                "run_s", "reallocation_s")


class RunDirExists(FileExistsError):
  pass


ResumeError = checkpoint.CheckpointError


class RunDirUnusable(ValueError):
  """--out names something that cannot hold a run (a file, a path under a file)."""


def check_dir(out_dir: str, force: bool) -> None:
  """Refuses an --out that cannot take this run, touching nothing: one that holds a run
  (without ``force``: RunDirExists) or that is not a directory (RunDirUnusable)."""
  if os.path.exists(out_dir) and not os.path.isdir(out_dir):
    raise RunDirUnusable(f"--out {out_dir}: is a file, not a directory: choose another "
                         "--out")
  parent = os.path.dirname(os.path.abspath(out_dir))
  while not os.path.exists(parent):
    parent = os.path.dirname(parent)
  if not os.path.isdir(parent):
    raise RunDirUnusable(f"--out {out_dir}: {parent} is a file, not a directory: choose "
                         "another --out")
  if os.path.isdir(out_dir) and os.listdir(out_dir) and not force:
    raise RunDirExists(f"{out_dir} already holds a run; choose another --out or add --force")


def _make_dir(out_dir: str) -> None:
  """out_dir made (check_dir has refused what cannot hold the run)."""
  try:
    os.makedirs(out_dir, exist_ok=True)
  except OSError as err:
    raise RunDirUnusable(f"--out {out_dir}: cannot be made ({err.strerror})") from None


class Built(NamedTuple):
  """What a run steps and reads (``build``): made before its directory is touched."""
  scene: scene_mod.Scene
  search: object                 # neighbours.NeighbourSearch
  probes: dict                   # name -> fn(state), probes.from_config
  started: float                 # time.perf_counter() when the build began


def build(spec: RunSpec) -> Built:
  """The scene, its neighbour search and its probes. run() builds them before it touches
  the run directory, so a scene that fails to build (config.ConfigError, a probe's
  patch) leaves an earlier run there as it was, its checkpoint too."""
  started = time.perf_counter()
  scene = api.build(spec)
  return Built(scene, api.make_search(scene), probes.from_config(spec, scene.physics),
               started)


def run(cfg: RunSpec | dict, out_dir: str, *, progress: bool = True,
        force: bool = False, built: Built | None = None) -> dict:
  """Runs a scene (a RunSpec, or a config dict: validated), writing every output into
  out_dir; returns the summary. built: ``build(spec)`` when the caller made it already.

  Raises health.SimulationUnstable (after writing the summary) or KeyboardInterrupt
  (after closing the files); nothing completed before either is lost, and a checkpoint
  of the last output instant reached is left to resume from.
  """
  spec = spec_mod.of(cfg)                # a bad scene is refused before DIR is touched,
  check_dir(out_dir, force)
  built = built or build(spec)           # and so is one that does not build
  _make_dir(out_dir)
  for stale in (checkpoint.path_in(out_dir), checkpoint.path_in(out_dir) + ".tmp"):
    if os.path.exists(stale):           # --force over an old run: its checkpoint goes
      os.remove(stale)
  return _execute(spec, out_dir, progress, None, built)


def resume(out_dir: str, overrides=(), *, progress: bool = True) -> dict:
  """Continues the run in out_dir from its checkpoint; returns the summary.

  overrides: --set style KEY=VALUE for time.*, health.* and output.checkpoint_every
  (e.g. time.t_end=2.0 to extend a finished run). Raises ResumeError (no or unusable
  checkpoint, a config that would change the run) or config.ConfigError.
  """
  spec, ck = prepare_resume(out_dir, overrides)
  return _execute(spec, out_dir, progress, ck, build(spec))


def resume_prepared(out_dir: str, spec: RunSpec, ck: dict, *, progress: bool = True,
                    built: Built | None = None) -> dict:
  """resume() with what prepare_resume(out_dir, ...) returned (and build(spec))."""
  return _execute(spec, out_dir, progress, ck, built or build(spec))


def _resumable(path: str) -> bool:
  if path in NOT_RESUMABLE:
    return False
  return path.split(".")[0] in RESUMABLE_SECTIONS or path in RESUMABLE_KEYS


def _differences(a, b, prefix=""):
  """Dotted keys where two resolved configs (``RunSpec.to_config()``) differ."""
  if isinstance(a, dict) and isinstance(b, dict):
    out = []
    for k in list(a) + [k for k in b if k not in a]:
      out += _differences(a.get(k), b.get(k), f"{prefix}.{k}" if prefix else k)
    return out
  return [] if a == b else [prefix]


def prepare_resume(out_dir: str, overrides=()) -> tuple[RunSpec, dict]:
  """The spec and the checkpoint (checkpoint.load) of a run to resume; checks both."""
  if not os.path.isdir(out_dir):
    raise ResumeError(f"{out_dir} is not a run directory")
  ck_path = checkpoint.path_in(out_dir)
  if not os.path.exists(ck_path):
    raise ResumeError(f"{out_dir} holds no {checkpoint.NAME} to resume from (a run writes "
                      "one at its end, on Ctrl-C or failure, and every "
                      "output.checkpoint_every s)")
  for text in overrides or ():
    key = config_mod.parse_override(text)[0]
    if not _resumable(".".join(key)):
      raise ResumeError(f"--set {'.'.join(key)}: a resumed run may change only "
                        f"{', '.join(s + '.*' for s in RESUMABLE_SECTIONS)} (not "
                        f"{', '.join(NOT_RESUMABLE)}) and {', '.join(RESUMABLE_KEYS)}")
  spec = spec_mod.load_stored(os.path.join(out_dir, output.CONFIG), overrides)
  ck = checkpoint.load(ck_path)
  try:
    ck_spec = spec_mod.of(config_mod.stored(tomllib.loads(ck["config"])))
  except (tomllib.TOMLDecodeError, config_mod.ConfigError) as err:
    raise ResumeError(f"{ck_path}: its config is invalid: {err}") from None
  bad = [k for k in _differences(ck_spec.to_config(), spec.to_config()) if not _resumable(k)]
  if bad:
    raise ResumeError(f"{out_dir}/config.toml differs from the checkpoint's config in "
                      f"{', '.join(bad)}: resuming would not continue the same run")
  t_end = spec.time.t_end
  # a float32 clock at t_end reads just short of it (0.69999999 of 0.7): the instants'
  # own tolerance, not 1e-9 (before 2026-12-25 a finished float32 run resumed, took no
  # step and wrote its last instant a second time)
  if ck["time"] >= t_end - simulate_mod.reached_tolerance(spec.output.every):
    raise ResumeError(f"{out_dir} already reached t = {ck['time']:g} s (time.t_end = "
                      f"{t_end:g} s): nothing to resume; extend it with --set time.t_end=...")
  return spec, ck


class _Run:
  """The bookkeeping of one run into its directory (host side), in the order a run
  meets it: ``start`` (the scene's first snapshot), ``on_output`` at every output
  instant (probe row, snapshot, the instant kept for a checkpoint, a periodic
  checkpoint, the progress bar), ``finish`` (the last checkpoint, summary.json).

  ``last`` is the last output instant reached (state, list, health record, counters):
  what a checkpoint saves; ``saved_k`` the instant of the last checkpoint written;
  ``prior`` what the run's earlier parts (before a resume) counted.
  """

  def __init__(self, spec: RunSpec, toml: str, out_dir: str, scene, search, runner,
               writer, prior: dict, saved_k, t_start: float, bar, t_wall: float):
    self.spec, self.toml, self.dir, self.scene, self.search = spec, toml, out_dir, scene, search
    self.runner, self.writer, self.prior, self.bar = runner, writer, prior, bar
    out = spec.output
    self.t_end = spec.time.t_end
    self.every_snap = out.snapshot_stride
    self.snapshots_on, self.ck_every = out.snapshots, out.checkpoint_every
    self.k = saved_k or 0                # output instants completed
    self.saved_k = saved_k
    self.last = None
    self.t_prev = t_start
    self.ck_s, self.ck_n = float(prior["checkpoint_s"]), int(prior["checkpoints"])
    self.ck_bytes = 0
    self.t_wall = t_wall                 # when this part of the run began (perf_counter)
    self.wall_values = {}                # rhs.wall_values compiled, by argument shapes
    self.excluded = list(prior["excluded"])   # health.exclude: one record a particle

  def on_snapshot_grid(self, t: float) -> bool:
    """Whether the output instant t is one of snapshot_every's multiples: by its time,
    not by the rows so far (a run extended past a t_end off the output grid has a row
    at that t_end, which would shift every later snapshot by one row)."""
    every = self.spec.output.every
    n = round(t / every)
    return (abs(t - n * every) <= simulate_mod.reached_tolerance(every)
            and n % self.every_snap == 0)

  def stats_now(self) -> dict:
    """The counters as of now (a checkpoint keeps those of its own instant)."""
    st = self.runner.stats
    return {**{f: getattr(st, f) for f in STATS_FIELDS},
            "wall_s": self.prior["wall_s"] + time.perf_counter() - self.t_wall,
            "resumes": self.prior["resumes"], "checkpoint_s": self.ck_s,
            "checkpoints": self.ck_n, "excluded": list(self.excluded)}

  def save_checkpoint(self) -> None:
    """A checkpoint of the last output instant reached, unless it has one already."""
    if self.last is None or self.saved_k == self.last["k"]:
      return
    t0 = time.perf_counter()
    last = self.last
    stats = {**last["stats"], "checkpoint_s": self.ck_s, "checkpoints": self.ck_n + 1}
    self.ck_bytes = checkpoint.save(
        checkpoint.path_in(self.dir), state=last["state"], nbrs=last["nbrs"],
        health=last["hl"], next_output=last["k"], snapshots=last["snapshots"],
        config_toml=self.toml, stats=stats, search=self.search)
    self.ck_s += time.perf_counter() - t0
    self.ck_n += 1
    self.saved_k = last["k"]

  def start(self, resumed: bool, nbrs) -> None:
    if not resumed and self.snapshots_on:
      self.snapshot(0.0, self.scene.state, nbrs)

  def snapshot(self, t: float, state, nbrs) -> None:
    """The next snapshot of ``state``: the walls' density and pressure are those of the
    wall model over ``nbrs``, the state's list (rhs.wall_values, compiled for each list
    shape it meets; the compile time is the run's stats.compile_s too)."""
    args = (state, nbrs.idx, self.scene.physics)
    key = compiler.signature(args)
    if key not in self.wall_values:
      t0 = time.perf_counter()
      # (under health.exclude the run's list holds the exclusion's mask already:
      # integrator.masked, driver.Runner.allocate)
      self.wall_values[key] = compiler.jit(rhs.wall_values, static_argnums=(3, 4)).lower(
          *args, self.search.format, self.search.fluid_rows).compile()
      self.runner.stats.compile_s += time.perf_counter() - t0
    density, pressure = self.wall_values[key](*args)
    self.writer.snapshot(t, int(state.step), output.snapshot_arrays(
        state, self.scene.physics, density=density, pressure=pressure))

  def note_excluded(self, t: float, state) -> None:
    """Records the particles excluded since the last output instant (health.exclude;
    ``t`` the instant they are first seen at) and says so on stderr."""
    out = np.flatnonzero(np.asarray(state.kind) == EXCLUDED)
    if out.size == len(self.excluded):
      return
    known = {r["id"] for r in self.excluded}
    new = [int(i) for i in out if int(i) not in known]
    causes = health.exclusion_causes(state, new, self.scene.limits, self.scene.physics)
    phase = np.asarray(state.phase)
    for i, cause in zip(new, causes):
      self.excluded.append({"id": i, "by_t_s": round(float(t), 9), "cause": cause,
                            "phase": "air" if phase[i] == AIR else "water"})
    words = sorted(set(causes))
    text = (f"excluded {len(new)} particle(s) by t = {t:.6g} s ({'; '.join(words)}): "
            f"ids {new[:10]}{' ...' if len(new) > 10 else ''}; {len(self.excluded)} in all")
    if self.bar is not None:
      self.bar.write(text, file=sys.stderr)
    else:
      print(text, file=sys.stderr)

  def on_output(self, t, state, values) -> None:
    self.writer.probe_row(t, values)
    if self.scene.limits.exclude:
      self.note_excluded(t, state)
    self.k += 1
    if self.snapshots_on and (self.on_snapshot_grid(t) or t >= self.t_end - 1e-12):
      self.snapshot(t, state, self.runner.nbrs)
    self.last = {"k": self.k, "state": state, "nbrs": self.runner.nbrs,
                 "hl": self.runner.health, "snapshots": len(self.writer.snapshots),
                 "stats": self.stats_now()}
    if self.ck_every > 0 and (math.floor(t / self.ck_every + 1e-9)
                              > math.floor(self.t_prev / self.ck_every + 1e-9)):
      self.save_checkpoint()
    self.t_prev = t
    if self.bar is not None:
      st, n = self.runner.stats, self.scene.state.n
      rate = st.steps / st.run_s if st.run_s else 0.0
      self.bar.n = round(t, 6)
      self.bar.set_postfix_str(f"{rate:,.0f} steps/s, {rate * n / 1e6:.2f} M particle-steps/s")
      self.bar.refresh()

  def finish(self, summary: dict) -> dict:
    """Closes the files, writes the last checkpoint and summary.json (the run's
    counters, and the Zhou metrics from the probe rows in memory); returns the summary."""
    if self.bar is not None:
      self.bar.close()
    self.writer.close()
    try:
      self.save_checkpoint()
    except Exception as err:  # noqa: BLE001 - never hide the run's own outcome
      summary["checkpoint_error"] = f"{type(err).__name__}: {err}"
    st = self.runner.stats
    summary.update({
        "t_end_s": self.t_end, "t_reached_s": self.t_prev,   # its last output instant
        "steps": st.steps, "chunks": st.chunks,
        "neighbour_reallocations": st.reallocations, "neighbour_rebuilds": st.rebuilds,
        "steps_per_rebuild": st.steps / st.rebuilds if st.rebuilds else None,
        "confined_particle_steps": st.confined,
        "compile_s": st.compile_s,
        "run_s": st.run_s,
        "reallocation_s": st.reallocation_s,
        "wall_s": self.prior["wall_s"] + time.perf_counter() - self.t_wall,
        "particle_steps_per_s": st.particle_steps_per_s(self.scene.state.n),
        "checkpoints": self.ck_n, "checkpoint_s": self.ck_s,
        "checkpoint_bytes": self.ck_bytes})
    if self.saved_k is not None:
      summary["checkpoint"] = {"file": checkpoint.NAME, "next_output": self.saved_k}
    if self.prior["resumes"]:
      summary["resumed_from_t"] = self.prior["resumes"]
    if self.scene.limits.exclude:
      summary["excluded"] = excluded_summary(self.excluded)
    try:         # the run's own counters are written whatever the metrics meet
      pname, gauges = metrics.zhou_gauges(self.spec)
      series = self.writer.series()
      times = series.pop("t")
      if len(times) >= 2 and (pname or gauges):
        summary["zhou"] = metrics.scene_zhou_metrics(self.spec, times, series)
    except Exception as err:  # noqa: BLE001 - `python -m sph2p_jax metrics DIR` redoes them
      summary["metrics_error"] = f"{type(err).__name__}: {' '.join(str(err).split())}"
      print(f"warning: the Zhou metrics of {self.dir} failed ({summary['metrics_error']}); "
            f"the run's files and summary are written", file=sys.stderr)
    output.write_summary(self.dir, summary)
    return summary


def _execute(spec: RunSpec, out_dir: str, progress: bool, ck: dict | None,
             built: Built) -> dict:
  """A run (ck None) or the rest of one (ck: its checkpoint) into out_dir."""
  scene, search, probe_fns, t_wall = built
  toml = spec.to_toml()
  runner = simulate_mod.Runner(scene.physics, search, scene.limits, spec.time.chunk)
  prior = {"wall_s": 0.0, "resumes": [], "checkpoint_s": 0.0, "checkpoints": 0,
           "excluded": []}
  if ck is None:
    state, nbrs, hl, saved_k = scene.state, None, None, None
    writer = output.RunWriter(out_dir, probe_fns, toml, scene.state.dim)
  else:
    state, nbrs, hl = _resumed_state(ck, scene, search)
    saved_k = ck["next_output"]
    for name in STATS_FIELDS:
      if name in ck["stats"]:
        setattr(runner.stats, name, type(getattr(runner.stats, name))(ck["stats"][name]))
    prior = {name: ck["stats"].get(name, value) for name, value in prior.items()}
    prior["resumes"] = list(prior["resumes"]) + [ck["time"]]
    try:
      writer = output.RunWriter(out_dir, probe_fns, toml, scene.state.dim,
                                resume=(saved_k, ck["snapshots"], float(ck["time"])))
    except output.RunFilesError as err:
      raise ResumeError(str(err)) from None
  t_end = spec.time.t_end
  session = _Run(spec, toml, out_dir, scene, search, runner, writer, prior, saved_k,
                 float(state.time), _progress(t_end, progress, float(state.time)), t_wall)
  summary = {"status": "running", "particles": counts(scene.state),
             "neighbour_method": search.method,
             "tank_built_m": [round(float(v), 12) for v in
                              scene_mod.built_tank(spec.scene.tank, spec.scene.dp)]}
  if nbrs is None:                     # the list of t = 0, for its snapshot's walls too
    nbrs = runner.allocate(state)
  session.start(resumed=ck is not None, nbrs=nbrs)
  try:
    simulate_mod.simulate(state, scene.physics, t_end, search=search, limits=scene.limits,
                          every=spec.output.every, probes=probe_fns,
                          on_output=session.on_output, chunk=spec.time.chunk,
                          runner=runner, nbrs=nbrs, health=hl)
    summary["status"] = "completed"
  except health.SimulationUnstable as err:
    summary["status"] = "unstable"
    summary["diagnostic"] = err.diagnostic
    if scene.limits.exclude and err.state is not None:   # those since the last instant
      session.note_excluded(err.diagnostic["time"], err.state)
    raise
  except KeyboardInterrupt:
    summary["status"] = "interrupted"
    raise
  finally:
    with _signals_deferred():    # the final checkpoint and summary.json, whole
      session.finish(summary)
  return summary


@contextlib.contextmanager
def _signals_deferred():
  """Ctrl-C and SIGTERM wait while the block runs (the run's final checkpoint, metrics
  and summary.json: a stop there left a checkpoint.h5.tmp and no checkpoint, or no
  summary, so a finished run could not be resumed nor its summary written); a signal
  that arrives is noted on stderr and dropped, the run ending as it was (completed, or
  the interruption already on its way). SIGKILL is not held (output.py's .tmp files
  cover it). Outside the main thread signals do not reach Python: nothing to hold."""
  if threading.current_thread() is not threading.main_thread():
    yield
    return
  got = []
  held = (signal.SIGINT, signal.SIGTERM)
  previous = {s: signal.signal(s, lambda signum, frame: got.append(signum)) for s in held}
  try:
    yield
  finally:
    for s, handler in previous.items():     # None: a handler not set from Python
      signal.signal(s, signal.SIG_DFL if handler is None else handler)
    if got:
      print(f"signal {got[0]} arrived while the run's last files were written: they were "
            "finished first", file=sys.stderr)


def _resumed_state(ck: dict, scene, search):
  """(state, neighbour list, health record) of a checkpoint, checked against the scene."""
  state = checkpoint.to_state(ck)
  for name in ("kind", "phase", "mass"):
    mine, theirs = np.asarray(getattr(state, name)), np.asarray(getattr(scene.state, name))
    if name == "kind":                                   # an excluded particle was fluid
      mine = as_built(mine)
    if not np.array_equal(mine, theirs):
      raise ResumeError(f"the checkpoint's particles ({state.n}) are not the scene's "
                        f"({scene.state.n}): its {name} differs")
  n_out = int(np.sum(np.asarray(state.kind) == EXCLUDED))
  if n_out and not scene.limits.exclude:
    raise ResumeError(f"the checkpoint holds {n_out} excluded particle(s) "
                      "(health.exclude = true): resume with --set health.exclude=true, "
                      "or the particles would act again, frozen where they were excluded")
  return state, checkpoint.to_neighbours(ck, search), checkpoint.to_health(ck)


def excluded_summary(records: list, listed: int = 100) -> dict:
  """summary.json's "excluded" (health.exclude): how many, by cause and phase, the first
  instant one was seen at, and the first ``listed`` records (id, by_t_s, cause, phase)."""
  by_cause, by_phase = {}, {}
  for r in records:
    by_cause[r["cause"]] = by_cause.get(r["cause"], 0) + 1
    by_phase[r["phase"]] = by_phase.get(r["phase"], 0) + 1
  return {"count": len(records), "by_cause": by_cause, "by_phase": by_phase,
          "first_by_t_s": min((r["by_t_s"] for r in records), default=None),
          "particles": records[:listed]}


def _progress(t_end: float, enabled: bool, t_start: float = 0.0):
  if not enabled:
    return None
  try:
    from tqdm import tqdm
  except ImportError:
    return None
  return tqdm(total=t_end, initial=round(t_start, 6), unit="s sim", bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} s "
              "[{elapsed}<{remaining}{postfix}]", file=sys.stderr, dynamic_ncols=True)
