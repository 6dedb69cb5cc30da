"""Figures of a run (and optionally a second run beside it), drawn from its output files.

profiles.png   particles at t = 0.3, 0.6, 0.9, 1.2, 1.5 s, coloured by phase and by
               pressure (paper Fig. 4; with --compare, the second run beside the first:
               single- against two-phase, or without against with the gas correction, Fig. 5);
               for water of another depth d the same instants by similarity, times
               sqrt(d / 0.6 m), and the pressure's scale rho g d (Zhou's 5.9 kPa)
pressure.png   gauge pressure at the wall probe against Zhou and Buchner P1 (Fig. 6)
levels.png     water level at each gauge against Zhou (Fig. 7), then the highest water
               of each maxz gauge (probes.maxz: the run-up on the impact wall)
wall_pressure.png  p* over t* at each probe on the impact wall at a height of the
               converged simulation shipped in data (trixi-H400-*: 6, 30, 60, 160 mm),
               against it (code-to-code verification; docs/validation.md)
forces.png     the force at each force probe (probes.force) over t
waves.png      a wavemaker run's level gauges against linear theory's crest and trough
               (measure/waves.py)
lobovsky.png   p* over t* at the probes of a run of Zhou's shape at Lobovsky et al.
               (2014)'s sensor heights over H, against his (measure/lobovsky.py)
surge.png      the surge front of a column twice as high as wide, Z = z/a over T = t
               sqrt(2g/a), against Martin & Moyce's and Koshizuka & Oka's (measure/surge.py)

and the figures of a calibration (``python -m sph2p_jax.calibrate``, cli.py):
calibration.png  the probe before and after the fit against the data
landscape.png    the loss over the gas_alpha candidates and the probe series of each
"""
from __future__ import annotations

import os
import tomllib

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from sph2p_jax import calibrate  # noqa: E402
from sph2p_jax.io import config, data, output  # noqa: E402
from sph2p_jax.io.output import read_run, snapshot_files  # noqa: E402
from sph2p_jax.measure.metrics import (LEVEL_RISE_M, enclosed_void_of, zhou_face_probe,  # noqa: E402
                                       zhou_gauges, zhou_reference_probes)
from sph2p_jax.io.spec import load_stored, of as spec_of  # noqa: E402
from sph2p_jax.measure import lobovsky as lobovsky_mod, surge as surge_mod  # noqa: E402
from sph2p_jax.measure import waves as waves_mod  # noqa: E402

PROFILE_TIMES = (0.3, 0.6, 0.9, 1.2, 1.5)   # [s] the paper's, for Zhou's 0.6 m of water


def _spec(run: dict):
  """The run spec of a run read back (output.read_run): its config.toml, as stored."""
  return spec_of(config.stored(tomllib.loads(run["config"])))


def _label(run: dict, d: str) -> str:
  spec = _spec(run)
  phase = "two-phase" if spec.scene.air else "single-phase"
  return (f"{os.path.basename(os.path.normpath(d))} ({phase}, dp={spec.scene.dp:g}, "
          f"gas_alpha={spec.physics.gas_alpha:g})")


SNAPSHOT_FIGURES = ("profiles.png", "pocket.png")


def without_snapshots(run_dirs) -> list[str]:
  """The run directories among ``run_dirs`` that hold no snapshot (output.snapshots =
  false): the figures of SNAPSHOT_FIGURES are not drawn where one of them is plotted."""
  return [d for d in run_dirs if not snapshot_files(d)]


class PlotError(ValueError):
  """A run directory plot_run cannot draw from (its config.toml not a valid scene, its
  probes.csv without a probe the config names); str() is one line naming the file."""


class Figures(list):
  """plot_run's answer: the paths of the figures drawn, and ``skipped``, figure file name
  -> why it was not drawn (one line each), for the figures a run's analysis could not be
  read for (a wavemaker run too short for its waves)."""

  def __init__(self, paths=(), skipped=None):
    super().__init__(paths)
    self.skipped = dict(skipped or {})


def _read(run_dir: str) -> dict:
  """read_run of a run directory that is whole enough to draw: its config.toml a valid
  scene (read as ``metrics DIR`` reads it, spec.load_stored, with its ConfigError's
  message) and its probes.csv a column for every probe the config names; PlotError
  otherwise, before anything is drawn."""
  path = os.path.join(run_dir, output.CONFIG)
  try:
    spec = load_stored(path)
  except config.ConfigError as err:
    message = str(err)
    raise PlotError(message if path in message else f"{path}: {message}") from None
  try:
    run = read_run(run_dir)
  except (OSError, ValueError) as err:       # provenance.json, a snapshot, probes.csv
    raise PlotError(f"{run_dir}: cannot be read ({type(err).__name__}: {err})") from None
  missing = [n for n in calibrate.probe_names(spec) if n not in run["probes"]]
  if missing:
    raise PlotError(f"{os.path.join(run_dir, output.PROBES)} has no column "
                    f"{', '.join(map(repr, missing))}: config.toml names "
                    f"{'that probe' if len(missing) == 1 else 'those probes'}")
  return run


def _draw(files, runs, read, skipped, figure, draw, fig_dir) -> None:
  """``draw(runs, path, analyses)`` into fig_dir/figure, appended to files, of the runs
  whose ``read(d)`` (measure's run_waves, run_lobovsky, run_surge) reads: a compare run
  that does not (too short, of another shape) is left out, as _series leaves out a
  probe it lacks. Nothing drawn where the first run does not: ``skipped[figure]`` is its
  one-line ValueError, the reason ``metrics DIR`` gives as its error."""
  read_runs, analyses = [], []
  for k, (d, run) in enumerate(runs):
    try:
      analyses.append(read(d))
    except ValueError as err:
      if k == 0:
        skipped[figure] = str(err)
        return
      continue
    read_runs.append((d, run))
  files.append(draw(read_runs, os.path.join(fig_dir, figure), analyses))


def plot_run(run_dir: str, compare: str | None = None) -> Figures:
  """Draws the run's figures (and ``compare``'s beside it) into run_dir/figures and
  returns their paths (a list, Figures). The figures read from the snapshots
  (SNAPSHOT_FIGURES) are drawn only where every run holds snapshots; the rest come from
  probes.csv, the compare run's series where it has the probe. A figure whose analysis
  (measure's waves, lobovsky, surge) cannot be read from the run (waves.png of a
  wavemaker run too short for a whole period at a gauge) is not drawn: the answer's
  ``skipped`` maps its file name to the reason, the one line ``metrics DIR`` gives as
  its error (a compare run's that cannot be read is left out of it). Raises PlotError
  (one line naming the file) for a run directory that cannot be drawn from (_read)."""
  runs = [(run_dir, _read(run_dir))]
  if compare:
    runs.append((compare, _read(compare)))
  fig_dir = os.path.join(run_dir, output.FIGURES)
  os.makedirs(fig_dir, exist_ok=True)
  skipped = {}
  snapshots = not without_snapshots([d for d, _ in runs])
  files = [profiles(runs, os.path.join(fig_dir, "profiles.png"))] if snapshots else []
  spec = _spec(runs[0][1])
  pname, gauges = zhou_gauges(spec)
  names = [p.name for p in spec.probes.pressure]
  if pname or names:
    files.append(pressure(runs, pname or names[0], os.path.join(fig_dir, "pressure.png"),
                          zhou=pname is not None, face=zhou_face_probe(spec)))
  levels = [p.name for p in spec.probes.level] + [p.name for p in spec.probes.maxz]
  if levels:
    files.append(level(runs, levels, gauges, os.path.join(fig_dir, "levels.png")))
  refs = zhou_reference_probes(spec)
  if refs:
    files.append(wall_pressure(runs, refs, os.path.join(fig_dir, "wall_pressure.png")))
  if snapshots and any(len(r["snapshots"]) > 1 for _, r in runs):
    files.append(pocket(runs, os.path.join(fig_dir, "pocket.png")))
  forces = [p.name for p in spec.probes.force]
  if forces:
    files.append(force(runs, forces, spec.scene.dim, os.path.join(fig_dir, "forces.png")))
  if waves_mod.paddle(spec) is not None and spec.probes.level:
    _draw(files, runs, waves_mod.run_waves, skipped, "waves.png", waves, fig_dir)
  if lobovsky_mod.sensors_of(spec):
    _draw(files, runs, lobovsky_mod.run_lobovsky, skipped, "lobovsky.png", lobovsky, fig_dir)
  try:
    surge_mod.column(spec)
  except ValueError:                    # not a column twice as high as wide
    pass
  else:
    _draw(files, runs, surge_mod.run_surge, skipped, "surge.png", surge, fig_dir)
  return Figures(files, skipped)


def surge(runs, path, analyses=None) -> str:
  """surge.png: Z = z/a over T = t sqrt(2g/a) of each run's front (measure/surge.py),
  against the three records and shallow-water theory's front from the column's face;
  ``analyses``: each run's run_surge where already read."""
  if analyses is None:
    analyses = [surge_mod.run_surge(d) for d, _ in runs]
  fig, ax = plt.subplots(figsize=(7, 4))
  for name, marker in zip(data.FRONT_WIDTH, "os^"):
    T, Z = surge_mod.reference(name)
    ax.plot(T, Z, marker, mfc="none", c="k", ms=4,
            label=f"{name} (a = {1000 * data.FRONT_WIDTH[name]:.1f} mm)")
  t_end = 0.0
  for (d, run), r in zip(runs, analyses):
    ax.plot(r["T"], r["Z"], lw=1.2, label=f"{_label(run, d)}, {r['probe']}")
    t_end = max(t_end, float(r["T"].max()))
  ax.plot([0, t_end], [1, 1 + surge_mod.RITTER_SPEED * t_end], "k:", lw=0.8,
          label="shallow water (Ritter): Z = 1 + 2 T")
  ax.set_xlabel("T = t sqrt(2 g / a)")
  ax.set_ylabel("Z = z / a (front from the back wall)")
  ax.legend(fontsize=7)
  ax.grid(alpha=0.3)
  return _save(fig, path)


def lobovsky(runs, path, analyses=None) -> str:
  """lobovsky.png: a panel a Lobovsky sensor, p* over t* of each run (of the shape; by
  similarity, with its own H) at the probe at that height over H, against his points;
  ``analyses``: each run's run_lobovsky where already read."""
  if analyses is None:
    analyses = [lobovsky_mod.run_lobovsky(d) for d, _ in runs]
  analyses = [(d, run, a) for (d, run), a in zip(runs, analyses)]
  names = [n for n in data.LOBOVSKY_SENSOR_HEIGHT
           if any(n in a["sensors"] for _, _, a in analyses)]

  def draw(ax, name):
    s = data.load(name)
    h = data.column_height(name)
    ax.plot(data.nondimensional_time(s.t, h), s.value / (data.RHO_WATER * data.G * h), "k.",
            ms=3, label=f"Lobovsky et al. 2014 ({1000 * data.LOBOVSKY_SENSOR_HEIGHT[name]:g} "
                        f"mm of H = {h:g} m)")
    for d, run, a in analyses:
      if name in a["sensors"]:
        m = a["sensors"][name]
        ax.plot(m["t_star"], m["p_star"], lw=1, label=f"{_label(run, d)}, {m['probe']}")
  return _p_star_panels(names, draw, lambda name: (
      f"p* at {data.LOBOVSKY_SENSOR_HEIGHT[name] / data.LOBOVSKY_H:.3g} H"), path)


def _p_star_panels(names, draw, ylabel, path) -> str:
  """One panel a name, p* over t* in [2, 7] (the metrics' windows): ``draw(ax, name)``
  plots each; ylabel(name)."""
  fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.2 * len(names)), squeeze=False,
                           sharex=True)
  for ax, name in zip(axes[:, 0], names):
    draw(ax, name)
    ax.set_ylabel(ylabel(name))
    ax.set_xlim(2.0, 7.0)
    ax.legend(fontsize=6)
    ax.grid(alpha=0.3)
  axes[-1, 0].set_xlabel("t sqrt(g/H)")
  return _save(fig, path)


def waves(runs, path, analyses=None) -> str:
  """waves.png: each level gauge of a wavemaker run (and the --compare run) against
  linear theory's crest and trough, d +- H / 2 (measure/waves.py), with the window its
  height is read over; ``analyses``: each run's run_waves where already read."""
  if analyses is None:
    analyses = [waves_mod.run_waves(d) for d, _ in runs]
  first = analyses[0]["gauges"]

  def theory(ax, name):
    for k, a in enumerate(analyses):
      if name in a["gauges"]:
        for sign in (1, -1):
          ax.axhline(a["depth"] + sign * a["theory"]["H"] / 2, c="k", ls=":", lw=0.8,
                     label="linear theory: d +- H/2" if k == 0 and sign == 1 else None)
        for j, edge in enumerate(a["gauges"][name]["window"]):
          ax.axvline(edge, c="0.5", ls="--", lw=0.6,
                     label="the height's window" if k == 0 and j == 0 else None)
  return _series(runs, list(first),
                 lambda name: f"level {name} [m], {first[name]['x_from_paddle']:.2f} m out",
                 path, reference=theory)


def pocket(runs, path) -> str:
  """The pocket under the plunging wave over t: the area the water and the walls close
  off from the air above (``mixing.enclosed_void_area``, read from the water alone, so
  single-phase too), from each run's snapshots."""
  fig, ax = plt.subplots(figsize=(7, 3.4))
  for d, run in runs:
    sc = _spec(run).scene
    snaps = run["snapshots"]
    ax.plot([s["time"] for s in snaps], [enclosed_void_of(s, sc) for s in snaps],
            "-o", ms=2.5, lw=1.2, label=_label(run, d))
  ax.set_xlabel("t [s]")
  ax.set_ylabel("enclosed pocket [m^2]" if runs and _spec(runs[0][1]).scene.dim == 2
                else "enclosed pocket [m^3]")
  ax.legend(fontsize=7)
  ax.grid(alpha=0.3)
  return _save(fig, path)


def profile_times(depth: float, last: float) -> list:
  """The paper's instants (``PROFILE_TIMES``) for water ``depth`` [m] deep by Froude
  similarity with Zhou's 0.6 m (times sqrt(depth / 0.6)), those up to ``last`` [s]."""
  scale = np.sqrt(depth / data.H_COLUMN)
  return [float(t * scale) for t in PROFILE_TIMES if t * scale <= last + 1e-9]


def profiles(runs, path) -> str:
  """profiles.png: the phases and the pressure at a few instants, each run (3-D: the
  slice one dp thick across the tank's middle)."""
  depth = _spec(runs[0][1]).scene.water_depth
  last = max((s["time"] for _, r in runs for s in r["snapshots"]), default=0.0)
  times = profile_times(depth, last) or [None]
  p_max = data.RHO_WATER * data.G * depth / 1e3     # [kPa]
  cols = 2 * len(runs)
  fig, axes = plt.subplots(len(times), cols, figsize=(4.2 * cols, 1.9 * len(times) + 0.6),
                           squeeze=False)
  scenes = [_spec(run).scene for _, run in runs]
  for row, t in enumerate(times):
    for k, (d, run) in enumerate(runs):
      snaps = run["snapshots"]
      s = (snaps[-1] if t is None else
           min(snaps, key=lambda s: abs(s["time"] - t)))
      x, kind, phase = s["position"], s["kind"], s["phase"]
      fluid, wall = kind == 0, kind == 1          # an excluded particle (2): neither
      where = ""
      sc3 = scenes[k]
      if sc3.dim == 3:      # a slice one dp thick across the tank's middle (not every
        y_mid = float(sc3.tank[1]) / 2.0          # row drawn over the others)
        band = np.abs(x[:, 1] - y_mid) <= sc3.dp / 2.0
        fluid, wall = fluid & band, wall & band
        where = f", y = {y_mid:.3g} +- dp/2"
      ax = axes[row, 2 * k]
      ax.scatter(x[wall, 0], x[wall, -1], s=0.3, c="0.5")
      ax.scatter(x[fluid, 0], x[fluid, -1], s=0.3,
                 c=np.where(phase[fluid] == 0, "tab:blue", "tab:orange"))
      ax.set_title(f"{_label(run, d) if row == 0 else ''}\nt = {s['time']:.2f} s, phase"
                   f"{where}", fontsize=7)
      ax = axes[row, 2 * k + 1]
      sc = ax.scatter(x[fluid, 0], x[fluid, -1], s=0.3, c=s["pressure"][fluid] / 1e3,
                      cmap="viridis", vmin=0, vmax=p_max)
      ax.set_title(f"t = {s['time']:.2f} s, pressure [kPa]{where}", fontsize=7)
      fig.colorbar(sc, ax=ax, fraction=0.03)
      for a in axes[row, 2 * k: 2 * k + 2]:
        a.set_aspect("equal")
        a.tick_params(labelsize=6)
  fig.tight_layout()
  fig.savefig(path, dpi=130)
  plt.close(fig)
  return path


def pressure(runs, name, path, zhou: bool, face: str | None = None) -> str:
  """The pressure at probe ``name`` over t, each run that has it (a compare run may not);
  ``face``, a probe with a sensor face at the same point, dashed beside it."""
  fig, ax = plt.subplots(figsize=(7, 3.8))
  if zhou:
    z, b = data.load("zhou-P"), data.load("buchner-P1")
    ax.plot(z.t, z.value / 1e3, ".", ms=2.5, c="0.4", label="Zhou et al. 1999 (P)")
    ax.plot(b.t, b.value / 1e3, "k-", lw=1, label="Buchner 2002 (P1)")
  for d, run in runs:
    pr = run["probes"]
    if name not in pr:
      continue
    line, = ax.plot(pr["t"], pr[name] / 1e3, lw=1.2, label=_label(run, d))
    if face and face in pr:          # a darker shade: it lies on the point's line
      dark = 0.55 * np.asarray(matplotlib.colors.to_rgb(line.get_color()))
      ax.plot(pr["t"], pr[face] / 1e3, "--", lw=0.9, c=tuple(dark),
              label=f"{_label(run, d)}, {face} (sensor face)")
  ax.set_xlabel("t [s]")
  ax.set_ylabel(f"gauge pressure at {name} [kPa]")
  ax.legend(fontsize=7)
  ax.grid(alpha=0.3)
  return _save(fig, path)


def _series(runs, names, ylabel, path, scale: float = 1.0, reference=None) -> str:
  """One panel a probe over t: each run that has the probe (its values times ``scale``),
  after ``reference(ax, name)`` where given (the measurements); ylabel(name)."""
  fig, axes = plt.subplots(len(names), 1, figsize=(7, 2.8 * len(names)), squeeze=False)
  for ax, name in zip(axes[:, 0], names):
    if reference is not None:
      reference(ax, name)
    for d, run in runs:
      if name in run["probes"]:
        ax.plot(run["probes"]["t"], run["probes"][name] * scale, lw=1.2, label=_label(run, d))
    ax.set_ylabel(ylabel(name))
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
  axes[-1, 0].set_xlabel("t [s]")
  fig.tight_layout()
  fig.savefig(path, dpi=130)
  plt.close(fig)
  return path


def level(runs, names, gauges, path) -> str:
  """levels.png: each level gauge (against Zhou's where it stands at one of his), then
  each maxz gauge (probes.maxz: the highest water over its line)."""
  levels = {p.name for _, run in runs for p in _spec(run).probes.level}

  def zhou(ax, name):
    if name in gauges:
      ref = data.load(gauges[name])
      ax.plot(ref.t, ref.value, ".", ms=3, c="0.3",
              label=f"Zhou et al. 1999 ({data.GAUGE_POSITION[gauges[name]]} m from wall)")
      # the level over which metrics times the wave thrown back from the impact wall
      ax.axhline(LEVEL_RISE_M, ls=":", lw=0.8, c="0.5",
                 label="H/3: the wave thrown back (metrics' level rise)")
  return _series(runs, names, lambda name: (f"level {name} [m]" if name in levels
                                            else f"highest water {name} [m]"),
                 path, reference=zhou)


def force(runs, names, dim: int, path) -> str:
  """Each force probe over t [kN/m in 2-D, kN in 3-D]."""
  unit = "kN/m" if dim == 2 else "kN"
  return _series(runs, names, lambda name: f"force {name} [{unit}]", path, scale=1e-3)


def wall_pressure(runs, refs: dict, path) -> str:
  """p* over t* at each probe with a simulated reference (probe name -> data set), lowest
  sensor first, against the reference; each run's where it has the probe (as _series)."""
  scale = data.RHO_WATER * data.G * data.H_COLUMN
  names = sorted(refs, key=lambda n: data.REFERENCE_SENSOR_HEIGHT[refs[n]])

  def draw(ax, name):
    ref = data.load(refs[name])
    mm = 1000 * data.REFERENCE_SENSOR_HEIGHT[refs[name]]
    ax.plot(data.nondimensional_time(ref.t), ref.value / scale, "k-", lw=1,
            label=f"TrixiParticles WCSPH H/400 ({mm:.0f} mm)")
    if refs[name] == "trixi-H400-P160":   # P: the second reference, another method
      dc = data.load(data.DECOURCY_P)       # digitised points: drawn as points
      ax.plot(data.nondimensional_time(dc.t), dc.value / scale, "k.", ms=2,
              label="De Courcy et al. 2024, incompressible delta-SPH H/400")
    for d, run in runs:
      pr = run["probes"]
      if name in pr:
        ax.plot(data.nondimensional_time(pr["t"]), pr[name] / scale, lw=1,
                label=_label(run, d))
  return _p_star_panels(names, draw, lambda name: f"p* at {name}", path)


def calibration_fit(t_ref, p_ref, times, before, after, start, best, probe, path,
                    unit: str = "Pa") -> str:
  """The probe before (None: the start was unstable) and after a fit, and the data
  (unit: the probe's, calibrate.probe_scale)."""
  fig, ax = plt.subplots(figsize=(7, 3.6))
  series = ([] if before is None else [(before, f"before {start}")]) + [(after, f"after {best}")]
  _probe_against_data(ax, t_ref, p_ref, times, series, probe, fontsize=7, unit=unit)
  return _save(fig, path)


def calibration_landscape(values, losses, t_ref, p_ref, times, series, probe, how,
                          path, unit: str = "Pa") -> str:
  """The loss at each gas_alpha candidate, and each candidate's probe series."""
  fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(10, 3.6))
  ax1.plot(values, losses, "o-")
  ax1.set_xlabel("gas_alpha")
  ax1.set_ylabel("loss")
  ax1.set_title(f"loss landscape ({how})", fontsize=8)
  _probe_against_data(ax2, t_ref, p_ref, times,
                      [(sr, f"gas_alpha={a:.3g}") for a, sr in zip(values, series)], probe,
                      fontsize=6, unit=unit)
  return _save(fig, path)


# a probe's unit -> (factor, the unit drawn): pressures and forces in thousands
_DRAWN = {"Pa": (1e-3, "kPa"), "N/m": (1e-3, "kN/m"), "N": (1e-3, "kN"), "m": (1.0, "m")}


def _probe_against_data(ax, t_ref, p_ref, times, series, probe, fontsize, unit="Pa"):
  """The data as dots and each (values [unit], label) of series as a line (kPa for
  pressures, kN/m or kN for forces, m for levels and fronts)."""
  k, drawn = _DRAWN[unit]
  ax.plot(t_ref, np.asarray(p_ref) * k, "k.", ms=3, label="data")
  for values, label in series:
    ax.plot(times, np.asarray(values) * k, lw=1, label=label)
  ax.set_xlabel("t [s]")
  ax.set_ylabel(f"{probe} [{drawn}]")
  ax.legend(fontsize=fontsize)


def _save(fig, path) -> str:
  fig.tight_layout()
  fig.savefig(path, dpi=130)
  plt.close(fig)
  return path
