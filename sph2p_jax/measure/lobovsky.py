"""A dam break's wall pressures against a second experiment, Lobovsky et al. (2014): what
``python -m sph2p_jax metrics DIR`` prints and ``plot DIR`` draws (figures/lobovsky.png)
for a run of Zhou's geometry (docs/validation.md, "A second experiment: Lobovsky et al.
(2014)").

Lobovsky's H = 300 mm case is the MARIN case at half scale: a water column 2H long and
H high against the left wall of a tank 5.366 H long (``geometry`` checks a scene for it,
whatever its H). A scene of that shape compares by similarity: p* = p / (rho g H) and
t* = t sqrt(g/H) with the scene's own H, at the pressure probes (points, no face) on the
impact wall at the sensors' heights over H (0.01, 0.1 and 0.267 H: Lobovsky's 3, 30 and
80 mm, where the Zhou scenes' P006, P060 and P stand; ``sensor_probes``). Each probe's
series goes through ``metrics.p_star_metrics`` against the sensor's series, whose points
are averaged in bins of 0.01 t* first (``metrics.binned``: the digitised impact at 3 mm
is a vertical run of ten points at three instants within 0.023 t*, which would otherwise
weigh ten times in an RMSE).
"""
from __future__ import annotations

import os

import numpy as np

from sph2p_jax.io import data, output, spec as spec_mod
from sph2p_jax.measure import metrics

TANK_LENGTH = 1.61 / data.LOBOVSKY_H   # over H: 5.367, as Zhou's 3.22 m / 0.6 m
COLUMN_LENGTH = 2.0                    # over H
SIMILAR = 0.01                         # the relative tolerance of the geometry
SENSOR_TOLERANCE = 0.001 / data.LOBOVSKY_H   # a probe's height over H: within 1 mm of theirs
BIN = 0.01                             # t*, the reference's bins
TABLE_COLUMNS = ("run", "sensor (probe)", "impact t*", "1st peak p* (t*)", "plateau p*",
                 "2nd peak p* (t*)", "RMSE [2.2, 7]", "RMSE [2.2, 5.5]")


def geometry(spec) -> float:
  """The column height H [m] of a scene of Lobovsky's (and Zhou's) shape: one water
  block at the left wall 2H long and H high, in a tank 5.366 H long (within 1 %).
  Raises ValueError saying what differs."""
  sc = spec.scene
  block = metrics.corner_column(spec, "Lobovsky's records")
  h = float(block.size[-1])
  ratios = {"the column's length": (float(block.size[0]) / h, COLUMN_LENGTH),
            "the tank's length": (float(sc.tank[0]) / h, TANK_LENGTH)}
  for what, (got, want) in ratios.items():
    if abs(got / want - 1.0) > SIMILAR:
      raise ValueError(f"{what} is {got:.3f} H (H = {h:g} m, the column's height); "
                       f"Lobovsky's (and Zhou's) is {want:.3f} H")
  return h


def sensor_probes(spec, h: float) -> dict:
  """Lobovsky's data set -> the scene's point pressure probe on the impact wall at its
  height over H (within 1 mm at Lobovsky's scale), for the sensors the scene has."""
  wall = float(spec.scene.tank[0])
  out = {}
  for name, height in data.LOBOVSKY_SENSOR_HEIGHT.items():
    rel = height / data.LOBOVSKY_H
    for p in spec.probes.pressure:
      if (p.diameter == 0 and abs(float(p.point[0]) - wall) < 1e-6
          and abs(float(p.point[-1]) / h - rel) < SENSOR_TOLERANCE):
        out[name] = p.name
        break
  return out


def sensors_of(spec) -> dict:
  """``sensor_probes`` of a scene of the shape, {} for another scene (what ``plot DIR``
  asks before it draws figures/lobovsky.png)."""
  try:
    return sensor_probes(spec, geometry(spec))
  except ValueError:
    return {}


def reference(name: str) -> tuple[np.ndarray, np.ndarray]:
  """A sensor's series as (t*, p*), its points averaged in bins of ``BIN`` t*."""
  s = data.load(name)
  h = data.column_height(name)
  p_star = s.value / (data.RHO_WATER * data.G * h)
  return metrics.binned(data.nondimensional_time(s.t, h), p_star, BIN)


def experiment() -> dict:
  """Each sensor's own metrics (those that need no reference: its RMSEs are None); its
  second peak over t* in (5, the record's end), as the records end at t* 6.94-6.98,
  short of the 7 that ``metrics.p_star_metrics`` asks of a run."""
  out = {}
  for name in data.LOBOVSKY_SENSOR_HEIGHT:
    t, p = reference(name)
    m = metrics.p_star_metrics(t, p, t, p)
    m["rmse_p_star_2.2_7"] = m["rmse_p_star_2.2_5.5"] = None
    late = np.nonzero(t > metrics.SECOND_PEAK_WINDOW[0])[0]
    k = late[int(np.argmax(p[late]))]
    m["second_peak_p_star"], m["second_peak_t_star"] = float(p[k]), float(t[k])
    out[name] = m
  return out


def run_lobovsky(run_dir: str) -> dict:
  """A run's H, and per Lobovsky sensor the probe read and ``metrics.p_star_metrics``
  against it, with the series (t*, p*) for the figure. Raises ValueError for a scene not
  of the geometry, or one without a probe at any of the sensors' heights."""
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  h = geometry(spec)
  probes_of = sensor_probes(spec, h)
  if not probes_of:
    heights = ", ".join(f"{1000 * v / data.LOBOVSKY_H * h:.1f} mm"
                        for v in data.LOBOVSKY_SENSOR_HEIGHT.values())
    raise ValueError(f"no pressure probe on the impact wall (x = {spec.scene.tank[0]:g} m) "
                     f"at Lobovsky's sensor heights over H ({heights} at H = {h:g} m)")
  probes = output.read_probes(run_dir)
  t_star = data.nondimensional_time(probes["t"], h)
  scale = data.RHO_WATER * data.G * h
  sensors = {}
  for name, probe in probes_of.items():
    rt, rp = reference(name)
    p_star = probes[probe] / scale
    sensors[name] = {"probe": probe, "t_star": t_star, "p_star": p_star,
                     **metrics.p_star_metrics(t_star, p_star, rt, rp)}
  return {"run": os.path.basename(os.path.normpath(run_dir)), "H": h, "dp": spec.scene.dp,
          "air": spec.scene.air, "sensors": sensors}


def _sensor(name: str) -> str:
  """Lobovsky's name of a sensor's data set: "lobovsky-S4" -> "S4"."""
  return name.split("-", 1)[1]


def _row(run: str, sensor: str, m: dict) -> str:
  return "| " + " | ".join([run, sensor, *metrics.p_star_cells(m)]) + " |"


def table(runs: list[dict]) -> list[str]:
  """Markdown lines: a header, the experiment's rows (a sensor each), then a row a run's
  sensor."""
  lines = ["| " + " | ".join(TABLE_COLUMNS) + " |", "|" + "---|" * len(TABLE_COLUMNS)]
  for name, m in experiment().items():
    mm = 1000 * data.LOBOVSKY_SENSOR_HEIGHT[name]
    lines.append(_row("experiment (Lobovsky et al. 2014, H = 0.3 m)",
                      f"{_sensor(name)} ({mm:g} mm)", m))
  for r in runs:
    phase = "two-phase" if r["air"] else "single-phase"
    label = f"{r['run']}: {phase}, H {r['H']:g} m, dp {r['dp']:g} (H/{r['H'] / r['dp']:.0f})"
    for name, m in r["sensors"].items():
      lines.append(_row(label, f"{_sensor(name)} ({m['probe']})", m))
  return lines
