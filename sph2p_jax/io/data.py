"""The digitised MARIN / Zhou et al. (1999) dam-break measurements shipped with the package,
one converged simulation of the same case to verify the solver against, and the records
of two other dam-break experiments (Lobovsky's wall pressures; surge fronts).

Loaders return time since release [s] and SI values (Pa, m). The Zhou files use the raw
time axis of the digitised figure: ``ZHOU_RELEASE_TIME`` (3.41 s on that axis, found by
aligning the pressure rise with Buchner's P1 at t sqrt(g/H) = 2.5) is subtracted. The
Buchner files are nondimensional (t* = t sqrt(g/H), p* = p / (rho g H), H = 0.6 m).
Each file keeps its source and licence header (data/README.md).

The ``trixi-H400-*`` series are not measurements: TrixiParticles' WCSPH reference run at
H/400 (dp = 1.5 mm) of the same geometry, the wall pressure at four heights on the impact
wall (``REFERENCE_SENSOR_HEIGHT``; P is the 160 mm one). A run of this solver should
approach them as dp falls (code-to-code verification); the experiment is the validation.
``decourcy-H400-P160`` is a second converged simulation at P by another method (De
Courcy et al. 2024, incompressible delta-SPH with shifting, H/400, digitised by the
TrixiParticles authors): ``DECOURCY_P`` names it.

The ``lobovsky-*`` series are a second experiment: Lobovsky et al. (2014), the same
geometry at half scale (``LOBOVSKY_H`` = 0.3 m), the wall pressure at three of its
sensors (``LOBOVSKY_SENSOR_HEIGHT``), nondimensional by their own H; loaded in SI at
that scale (measure/lobovsky.py compares any scene of the geometry by similarity).

The ``martinmoyce-*`` and ``koshizukaoka`` series are a third kind: the surge front of a
column twice as high as wide collapsing onto a dry floor (Martin & Moyce 1952, two column
sizes; Koshizuka & Oka 1996), its distance from the back wall over time, nondimensional
by the column's width a (``FRONT_WIDTH``: T = t sqrt(2g/a), Z = z/a); loaded in SI at
that width (measure/surge.py compares any such column by similarity).
"""
from __future__ import annotations

import dataclasses
import importlib.resources
import math

import numpy as np

ZHOU_RELEASE_TIME = 3.41     # [s] on the Zhou files' raw axis; OpenMPS uses 3.36
H_COLUMN = 0.6               # [m] water column height of the experiment
RHO_WATER = 1000.0           # [kg/m^3] used by the sources' nondimensionalisation
G = 9.81                     # [m/s^2]

FILES = {
  "zhou-P": "zhou1999_pressure_P_openmps.csv",
  "zhou-H1": "zhou1999_waterlevel_H1_openmps.csv",
  "zhou-H2": "zhou1999_waterlevel_H2_openmps.csv",
  "buchner-P1": "buchner2002_pressure_P1_trixiparticles.csv",
  "buchner-P2": "buchner2002_pressure_P2_trixiparticles.csv",
  "trixi-H400-P006": "trixiparticles_wcsph_H400_wall_pressure.csv",
  "trixi-H400-P030": "trixiparticles_wcsph_H400_wall_pressure.csv",
  "trixi-H400-P060": "trixiparticles_wcsph_H400_wall_pressure.csv",
  "trixi-H400-P160": "trixiparticles_wcsph_H400_wall_pressure.csv",
  "decourcy-H400-P160": "decourcy2024_pressure_P160_trixiparticles.csv",
  "lobovsky-S1": "lobovsky2014_pressure_S1_3mm_pysph.csv",
  "lobovsky-S3": "lobovsky2014_pressure_S3_30mm_pysph.csv",
  "lobovsky-S4": "lobovsky2014_pressure_S4_80mm_pysph.csv",
  "martinmoyce-a1.125in": "martinmoyce1952_front_n2_a1.125in_pysph.csv",
  "martinmoyce-a2.25in": "martinmoyce1952_front_n2_a2.25in_pysph.csv",
  "koshizukaoka": "koshizukaoka1996_front_pysph.csv",
}
DECOURCY_P = "decourcy-H400-P160"   # the second simulated reference, at P (160 mm) only
COLUMN = {"trixi-H400-P006": "P1_006mm", "trixi-H400-P030": "P2_030mm",   # of a file with
          "trixi-H400-P060": "P3_060mm", "trixi-H400-P160": "P4_160mm"}   # several series
REFERENCE_SENSOR_HEIGHT = {"trixi-H400-P006": 0.006, "trixi-H400-P030": 0.030,
                           "trixi-H400-P060": 0.060, "trixi-H400-P160": 0.160}
# [m] above the floor, on the impact wall, of the simulated reference's sensors
GAUGE_POSITION = {"zhou-H1": 0.495, "zhou-H2": 0.992}  # [m] from the impact wall
LOBOVSKY_H = 0.3             # [m] the water column of Lobovsky et al. (2014)'s series
LOBOVSKY_SENSOR_HEIGHT = {"lobovsky-S1": 0.003, "lobovsky-S3": 0.030, "lobovsky-S4": 0.080}
# [m] above the floor, on the impact wall (0.01, 0.1 and 0.267 H)
FRONT_WIDTH = {"martinmoyce-a1.125in": 0.028575, "martinmoyce-a2.25in": 0.05715,
               "koshizukaoka": 0.146}
# [m] the width a of the column whose surge front each series follows (height 2a)
FRONT_ASPECT = 2.0           # the columns' height over width (Martin & Moyce's n^2)


@dataclasses.dataclass(frozen=True)
class Series:
  """A measured series: t [s] since release, value in SI (Pa or m), header lines."""
  name: str
  t: np.ndarray
  value: np.ndarray
  unit: str
  header: tuple


class DataError(FileNotFoundError):
  """A data set is unknown or its file is missing or malformed."""


def _read(path_or_name: str):
  """(column names, values [rows, columns], "#" header lines, each row's line number in
  the file) of a shipped name (FILES) or a CSV path: its first line that is neither
  blank nor a comment names the columns, every later one is a row of as many numbers.
  The last line is dropped when it ends the file without a newline and is not such a
  row: a run's probes.csv grows by one flushed row at a time, and a kill leaves at most
  that line cut short, which its readers skip (io/output.py). Any other row of another
  width or not numeric is refused with its line number (DataError)."""
  if path_or_name in FILES:
    ref = importlib.resources.files("sph2p_jax.io") / "data" / FILES[path_or_name]
    try:
      text = ref.read_text()
    except FileNotFoundError:
      raise DataError(f"shipped data file {FILES[path_or_name]} is missing from the "
                      "installed package: reinstall sph2p_jax") from None
  else:
    try:
      with open(path_or_name) as f:
        text = f.read()
    except OSError as err:
      raise DataError(f"cannot read data file {path_or_name}: {err.strerror}") from None
  lines = text.splitlines()
  header = tuple(l for l in lines if l.startswith("#"))
  rows = [(n, l) for n, l in enumerate(lines, 1) if l.strip() and not l.startswith("#")]
  if not rows:
    raise DataError(f"{path_or_name}: no data rows")
  (names_line, first), rows = rows[0], rows[1:]
  names = [c.strip() for c in first.split(",")]
  parsed = [(n, _numbers(l, len(names))) for n, l in rows]
  if parsed and parsed[-1][1] is None and not text.endswith(("\n", "\r")):
    parsed, rows = parsed[:-1], rows[:-1]             # cut short by a kill: skipped
  for (n, values), (_, line) in zip(parsed, rows):
    if values is None:
      cells = line.split(",")
      if len(cells) != len(names):
        raise DataError(f"{path_or_name}: line {n} has {len(cells)} values where the "
                        f"header (line {names_line}) has {len(names)} columns {names}")
      raise DataError(f"{path_or_name}: line {n}: non-numeric data row {line.strip()!r}")
  if len(parsed) < 2:
    raise DataError(f"{path_or_name}: needs at least two data rows")
  return (names, np.array([v for _, v in parsed], float), header,
          np.array([n for n, _ in parsed]))


def _numbers(line: str, width: int):
  """The floats of a CSV row of ``width`` cells; None where it is not one."""
  cells = line.split(",")
  if len(cells) != width:
    return None
  try:
    return [float(c) for c in cells]
  except ValueError:
    return None


def load(name: str) -> Series:
  """A shipped series by name (see FILES), in time since release [s] and SI units."""
  if name not in FILES:
    raise DataError(f"unknown data set {name!r}; choose one of {sorted(FILES)}")
  names, v, header, _ = _read(name)
  if name in COLUMN:
    v = v[:, [0, names.index(COLUMN[name])]]
  if name.startswith("zhou"):
    t = v[:, 0] - ZHOU_RELEASE_TIME
    unit = "Pa" if name == "zhou-P" else "m"
    keep = t >= 0.0
    return Series(name, t[keep], v[keep, 1], unit, header)
  if name in FRONT_WIDTH:
    a = FRONT_WIDTH[name]
    return Series(name, v[:, 0] / math.sqrt(2.0 * G / a), v[:, 1] * a, "m", header)
  h = column_height(name)
  return Series(name, v[:, 0] * math.sqrt(h / G), v[:, 1] * RHO_WATER * G * h, "Pa", header)


def column_height(name: str) -> float:
  """The water column's height H [m] of a shipped series' experiment (its nondimensional
  file's scale): Lobovsky's 0.3 m, else the MARIN case's 0.6 m."""
  return LOBOVSKY_H if name in LOBOVSKY_SENSOR_HEIGHT else H_COLUMN


def load_csv(path: str, column: str, finite: bool = False) -> Series:
  """A series from a CSV with a ``t`` column [s] (for example a run's probes.csv).

  finite: refuse (DataError, with the first line where it is not) a t or a value of
  ``column`` that is not a finite number (nan, inf), as data to fit must be. Not by
  default: a run's probes.csv may hold NaN in one probe's column, which matters only
  to a reader of that column.
  """
  names, v, header, line = _read(path)
  if "t" not in names:
    raise DataError(f"{path}: no 't' column (columns: {names})")
  if column not in names:
    raise DataError(f"{path}: no column {column!r} (columns: {names})")
  t, value = v[:, names.index("t")], v[:, names.index(column)]
  if finite:
    for name, x in (("t", t), (column, value)):
      bad = ~np.isfinite(x)
      if bad.any():
        i = int(np.argmax(bad))
        at = (f"at t = {t[i]:.6g} s (line {line[i]})" if name != "t" and np.isfinite(t[i])
              else f"at line {line[i]}")
        raise DataError(f"{path}: column {name!r} is not finite ({x[i]}) {at}: the data "
                        "to fit must be finite numbers; fix or remove that row")
  return Series(column, t, value, "", header)


def nondimensional_time(t, h: float = H_COLUMN):
  """t* = t sqrt(g/H) (H: the MARIN column's unless given)."""
  return np.asarray(t) * math.sqrt(G / h)
