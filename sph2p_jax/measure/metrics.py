"""Validation metrics of a Zhou dam-break run against the experiment (host side, NumPy).

Nondimensional, as the literature reports this case (shared definitions, docs/validation.md):
p* = p / (rho g H), t* = t sqrt(g/H), H = 0.6 m, against Buchner's P1.
  impact         the first t* at which p* > 0.1
  first peak     max p* within 0.6 t* after the impact
  plateau        mean p* over t* in [3.5, 5.5]
  second peak    max p* over t* in (5, 7.5)
  RMSE           the run's p* interpolated linearly onto the experiment's t* samples
                 in the window ([2.2, 7] and [2.2, 5.5]), root of the mean squared error
  vs SPH H/400   the same RMSE over [2.2, 7] against the converged simulation shipped in
                 data (``trixi-H400-*``, TrixiParticles' WCSPH at H/400) at each
                 pressure probe on the impact wall at one of its sensor heights (6, 30,
                 60, 160 mm): code-to-code verification, which should fall with dp
In SI (kept for earlier tables): impact at 1 kPa, first peak within 0.15 s, second peak
after t* = 4.5, RMSE [Pa] over t* in [2.2, 7]; RMSE of the level at each gauge [m], and
the instant [s] the wave thrown back from the impact wall lifts the gauge's level over
H / 3 (``LEVEL_RISE_M``), the run's beside the experiment's.
"""
from __future__ import annotations

import numpy as np

from sph2p_jax.io import data
from sph2p_jax.io.spec import RunSpec, of as spec_of
from sph2p_jax.physics.state import AIR, FLUID

IMPACT_THRESHOLD = 1000.0   # [Pa]
RMSE_WINDOW = (2.2, 7.0)    # t sqrt(g/H)
RMSE_WINDOW_SHORT = (2.2, 5.5)
IMPACT_P_STAR = 0.1
FIRST_PEAK_SPAN = 0.6       # t* after the impact
PLATEAU_WINDOW = (3.5, 5.5)
SECOND_PEAK_WINDOW = (5.0, 7.5)
# the wave thrown back from the impact wall at a level gauge: the first instant its level
# exceeds H / 3 (the front's layer stays under 0.14 m at both of Zhou's gauges)
LEVEL_RISE_M = 0.2
# a level gauge's RMSE against Zhou's record: over t = 0 to 1.75 s (the Zhou scenes'
# t_end, t* 7.07: the P window's end and the wave thrown back past both gauges), and only
# for a run that covers it (the record runs to 3.7-4.1 s: an RMSE over whatever span a run
# happened to reach would score a run stopped before the thrown-back wave, the gauges'
# largest error, as a good one)
LEVEL_WINDOW_S = (0.0, 1.75)


def rmse_against(t_sim, v_sim, t_ref, v_ref, window=None):
  """RMSE of the simulation linearly interpolated at the reference instants."""
  t_sim, v_sim = np.asarray(t_sim), np.asarray(v_sim)
  t_ref, v_ref = np.asarray(t_ref), np.asarray(v_ref)
  if t_sim.size < 2:
    return None
  keep = (t_ref >= t_sim.min()) & (t_ref <= t_sim.max())
  if window is not None:
    keep &= (t_ref >= window[0]) & (t_ref <= window[1])
  if keep.sum() < 2:
    return None
  return float(np.sqrt(np.mean((np.interp(t_ref[keep], t_sim, v_sim) - v_ref[keep]) ** 2)))


def p_star_metrics(t_star, p_star, ref_t_star, ref_p_star) -> dict:
  """The nondimensional metrics of the module docstring for one p*(t*) series.

  A metric whose window the run does not cover (or, for the first peak, that has no
  impact) is None; an RMSE window must lie inside the run's span."""
  t, p = np.asarray(t_star, float), np.asarray(p_star, float)
  out = {"impact_t_star": None, "first_peak_p_star": None, "first_peak_t_star": None,
         "plateau_p_star": None, "second_peak_p_star": None, "second_peak_t_star": None,
         "rmse_p_star_2.2_7": None, "rmse_p_star_2.2_5.5": None}
  above = np.nonzero(p > IMPACT_P_STAR)[0]
  if above.size:
    t_imp = float(t[above[0]])
    out["impact_t_star"] = t_imp
    w = (t >= t_imp) & (t <= t_imp + FIRST_PEAK_SPAN)
    k = int(np.argmax(np.where(w, p, -np.inf)))
    out["first_peak_p_star"], out["first_peak_t_star"] = float(p[k]), float(t[k])
  lo, hi = PLATEAU_WINDOW
  if t.size and t.min() <= lo and t.max() >= hi:
    w = (t >= lo) & (t <= hi)
    out["plateau_p_star"] = float(np.mean(p[w]))
  lo, hi = SECOND_PEAK_WINDOW
  w = (t > lo) & (t < hi)
  if w.any() and t.max() >= hi - 0.5:
    k = int(np.argmax(np.where(w, p, -np.inf)))
    out["second_peak_p_star"], out["second_peak_t_star"] = float(p[k]), float(t[k])
  for key, win in (("rmse_p_star_2.2_7", RMSE_WINDOW), ("rmse_p_star_2.2_5.5",
                                                         RMSE_WINDOW_SHORT)):
    if t.size and t.min() <= win[0] and t.max() >= win[1] - 1e-3:
      out[key] = rmse_against(t, p, ref_t_star, ref_p_star, win)
  return out


def pressure_metrics(t, p) -> dict:
  """SI and nondimensional metrics of the pressure p [Pa] at P over t [s]."""
  t, p = np.asarray(t), np.asarray(p)
  out = {"impact_time_s": None, "first_peak_Pa": None, "first_peak_time_s": None,
         "second_peak_Pa": None, "second_peak_time_s": None, "rmse_buchner_P1_Pa": None}
  above = np.nonzero(p >= IMPACT_THRESHOLD)[0]
  if above.size:
    t_imp = float(t[above[0]])
    out["impact_time_s"] = t_imp
    w = (t >= t_imp) & (t <= t_imp + 0.15)
    k = np.argmax(np.where(w, p, -np.inf))
    out["first_peak_Pa"], out["first_peak_time_s"] = float(p[k]), float(t[k])
  late = t >= 4.5 / np.sqrt(data.G / data.H_COLUMN)
  if late.any():
    k = np.argmax(np.where(late, p, -np.inf))
    out["second_peak_Pa"], out["second_peak_time_s"] = float(p[k]), float(t[k])
  ref = data.load("buchner-P1")
  window = tuple(w / np.sqrt(data.G / data.H_COLUMN) for w in RMSE_WINDOW)
  # as the p* RMSEs: None for a run that does not cover the window (a run stopped early
  # would otherwise be scored over the part of it that it has)
  if t.size and t.min() <= window[0] and t.max() >= window[1] - 1e-3 / np.sqrt(
      data.G / data.H_COLUMN):
    out["rmse_buchner_P1_Pa"] = rmse_against(t, p, ref.t, ref.value, window)
  scale_p = data.RHO_WATER * data.G * data.H_COLUMN
  out.update(p_star_metrics(data.nondimensional_time(t), p / scale_p,
                            data.nondimensional_time(ref.t), ref.value / scale_p))
  return out


ZHOU_TANK_LENGTH = 3.22      # [m]
ZHOU_P_HEIGHT = 0.16         # [m] above the floor, on the impact wall
BUCHNER_P2_HEIGHT = 0.584    # [m] Buchner's P2, on the impact wall (0.16 + 0.424)


def p2_metrics(t, p) -> dict:
  """RMSE of p* at Buchner's P2 against his data over t* in RMSE_WINDOW (the data start
  at t* 3.07: the water reaches 0.584 m later)."""
  return {"rmse_p_star_2.2_7": reference_rmse(t, p, "buchner-P2")}


# a digitised simulated reference whose points lie unevenly (data.DECOURCY_P: 38 % of
# them in t* 6-6.5) is compared averaged in bins of this width of t*, so that each
# stretch of the record weighs by its length, as the uniform references' samples do
BINNED_REFERENCE = {data.DECOURCY_P: 0.01}


def binned(t, v, width: float):
  """(t, v) averaged in bins [k width, (k + 1) width): the mean t and v of each
  non-empty bin, in order."""
  t, v = np.asarray(t, float), np.asarray(v, float)
  k = np.floor(t / width).astype(np.int64)
  keys, inv = np.unique(k, return_inverse=True)
  count = np.bincount(inv, minlength=keys.size)
  return (np.bincount(inv, t, keys.size) / count, np.bincount(inv, v, keys.size) / count)


def reference_rmse(t, p, name: str) -> float | None:
  """RMSE of p* at a probe against the shipped pressure series ``name`` (data: Buchner's
  P2, the simulated references ``trixi-H400-*`` and ``decourcy-H400-P160``) over t* in
  RMSE_WINDOW, at the series' own samples (a ``BINNED_REFERENCE``'s bin means); None
  where the run does not cover the window."""
  ref = data.load(name)
  scale = data.RHO_WATER * data.G * data.H_COLUMN
  ts, rs = data.nondimensional_time(np.asarray(t)), data.nondimensional_time(ref.t)
  if not ts.size or ts.min() > RMSE_WINDOW[0] or ts.max() < RMSE_WINDOW[1] - 1e-3:
    return None
  rv = ref.value / scale
  if name in BINNED_REFERENCE:
    rs, rv = binned(rs, rv, BINNED_REFERENCE[name])
  return rmse_against(ts, np.asarray(p) / scale, rs, rv, RMSE_WINDOW)


def corner_column(spec: RunSpec, records: str):
  """The scene's water column as the other dam-break records have it: one water block,
  at the tank's left corner; raises ValueError saying what differs (``records`` names
  the records in the message)."""
  sc = spec.scene
  if len(sc.water) != 1:
    raise ValueError(f"the scene has {len(sc.water)} water blocks; {records} are of one "
                     "column at the tank's left wall")
  block = sc.water[0]
  if any(abs(float(o)) > 1e-9 for o in block.origin):
    raise ValueError(f"the water column starts at {list(block.origin)}; {records}' "
                     "columns stand at the tank's left corner [0, 0]")
  if sc.dim == 3 and abs(float(block.size[1]) - float(sc.tank[1])) > 1e-9:
    raise ValueError(f"the water column is {float(block.size[1]):g} m wide in a tank "
                     f"{float(sc.tank[1]):g} m wide; {records}' columns span the tank's "
                     "width (a narrower column's front is another flow)")
  return block


def _impact_wall_probes(spec: RunSpec, faces: bool = False) -> dict:
  """Pressure probe name -> height [m] of each point probe (``faces``: each probe with a
  sensor face, probes.pressure[].diameter > 0) on the impact wall (x = tank length) of a
  Zhou-like tank, in the scene's order; {} for another tank."""
  tank = spec.scene.tank
  if abs(tank[0] - ZHOU_TANK_LENGTH) > 1e-6:
    return {}
  return {p.name: p.point[-1] for p in spec.probes.pressure
          if abs(p.point[0] - tank[0]) < 1e-6 and (p.diameter > 0) == faces}


def _probe_at(spec: RunSpec, height: float, faces: bool = False) -> str | None:
  """The first point probe (``faces``: probe with a face) on the impact wall at
  ``height`` (within 1 mm), if any."""
  return next((n for n, y in _impact_wall_probes(spec, faces).items()
               if abs(y - height) < 1e-3), None)


def zhou_face_probe(cfg: RunSpec | dict) -> str | None:
  """The first pressure probe with a sensor face centred at P, if any: its metrics go
  beside the point probe's (``zhou_metrics``), which stays the one compared first."""
  return _probe_at(spec_of(cfg), ZHOU_P_HEIGHT, faces=True)


def zhou_reference_probes(cfg: RunSpec | dict) -> dict:
  """Pressure probes on the impact wall of a Zhou-like tank at a sensor height of the
  simulated reference: probe name -> reference data set (``data.REFERENCE_SENSOR_HEIGHT``).
  cfg: a RunSpec or a config dict (validated), as every scene argument here."""
  return {n: ds for n, y in _impact_wall_probes(spec_of(cfg)).items()
          for ds, height in data.REFERENCE_SENSOR_HEIGHT.items() if abs(y - height) < 1e-3}


def zhou_p2_probe(cfg: RunSpec | dict) -> str | None:
  """The pressure probe at Buchner's P2 (on the impact wall, 0.584 m up), if any."""
  return _probe_at(spec_of(cfg), BUCHNER_P2_HEIGHT)


def zhou_gauges(cfg: RunSpec | dict) -> tuple[str | None, dict]:
  """Which probes compare with which Zhou data set (by position), for a Zhou-like tank:
  (the pressure probe at P or None, level probe name -> data set)."""
  spec = spec_of(cfg)
  tank = spec.scene.tank
  if abs(tank[0] - ZHOU_TANK_LENGTH) > 1e-6:
    return None, {}
  gauges = {}
  for p in spec.probes.level:
    for ds, dist in data.GAUGE_POSITION.items():
      if abs(tank[0] - p.x - dist) < 1e-3:
        gauges[p.name] = ds
  return _probe_at(spec, ZHOU_P_HEIGHT), gauges


def zhou_metrics(times, series: dict, pressure_probe: str | None,
                 gauges: dict, p2_probe: str | None = None,
                 references: dict | None = None, face_probe: str | None = None) -> dict:
  """Metrics for the probes present; gauges maps probe name -> data set (zhou-H1/H2);
  p2_probe, the probe at Buchner's P2 (``zhou_p2_probe``); references, probe name ->
  simulated reference (``zhou_reference_probes``), reported under "vs_sph_H400" as the
  RMSE of p* over t* in RMSE_WINDOW keyed by the reference's name; with them, the
  probe at P against the second simulated reference (``data.DECOURCY_P``); face_probe,
  a probe with a sensor face at P (``zhou_face_probe``), under "pressure_face" with the
  point probe's metrics."""
  out = {}
  if face_probe and face_probe in series:
    out["pressure_face"] = {"probe": face_probe,
                            **pressure_metrics(times, series[face_probe])}
  if references:
    out["vs_sph_H400"] = {ds: reference_rmse(times, series[name], ds)
                          for name, ds in references.items() if name in series}
    if pressure_probe and pressure_probe in series:
      out["vs_sph_H400"][data.DECOURCY_P] = reference_rmse(times, series[pressure_probe],
                                                           data.DECOURCY_P)
  if pressure_probe and pressure_probe in series:
    out["pressure"] = pressure_metrics(times, series[pressure_probe])
  if p2_probe and p2_probe in series:
    out["pressure_P2"] = p2_metrics(times, series[p2_probe])
  for name, ds in gauges.items():
    if name in series:
      out[f"rmse_level_{name}_m"] = level_rmse(times, series[name], ds)
      out[f"level_rise_{name}_s"] = first_above(times, series[name], LEVEL_RISE_M)
  return out


def bore(speed: float, depth: float, g: float = 9.81) -> tuple[float, float]:
  """(h1 [m], W [m/s]): the bore that a piston pushed at ``speed`` [m/s] into still water
  ``depth`` [m] deep drives, in shallow-water theory (mass and momentum across the
  front: h1 (W - U) = d W, U = (h1 - d) sqrt(g (h1 + d) / (2 h1 d))); h1 the depth
  behind the front, W the front's speed. The reference of configs/piston_bore.toml."""
  if speed <= 0 or depth <= 0:
    raise ValueError(f"a bore needs a piston speed and a depth > 0, got {speed}, {depth}")
  f = lambda h: (h - depth) * np.sqrt(g * (h + depth) / (2.0 * h * depth)) - speed
  lo, hi = depth, depth * 2.0
  while f(hi) < 0:
    hi *= 2.0
  for _ in range(200):                 # bisection: f increases with h
    mid = 0.5 * (lo + hi)
    lo, hi = (mid, hi) if f(mid) < 0 else (lo, mid)
  h1 = 0.5 * (lo + hi)
  return h1, h1 * speed / (h1 - depth)


def piston_waves(stroke: float, period: float, depth: float, g: float = 9.81) -> dict:
  """The regular waves that a piston paddle moved sinusoidally (stroke S = 2 A [m],
  ``period`` T [s]) makes in water ``depth`` d [m] deep, by linear wavemaker theory
  (Biesel's transfer function; Dean & Dalrymple 1991, eq. 6.18):
      H / S = 2 (cosh 2kd - 1) / (sinh 2kd + 2kd),   omega^2 = g k tanh(kd)
  Returns {"H": wave height [m], "k" [1/m], "L": wavelength [m], "c": phase speed
  [m/s], "cg": group velocity [m/s], "kd", "H_over_S"}. The reference of
  configs/piston_waves.toml."""
  if stroke <= 0 or period <= 0 or depth <= 0:
    raise ValueError(f"piston waves need a stroke, a period and a depth > 0, got "
                     f"{stroke}, {period}, {depth}")
  omega = 2.0 * np.pi / period
  lo, hi = 0.0, max(omega ** 2 / g, omega / np.sqrt(g * depth)) * 2.0
  for _ in range(200):                 # bisection: omega^2 - g k tanh(kd) falls with k
    mid = 0.5 * (lo + hi)
    lo, hi = (mid, hi) if g * mid * np.tanh(mid * depth) < omega ** 2 else (lo, mid)
  k = 0.5 * (lo + hi)
  kd = k * depth
  ratio = 2.0 * (np.cosh(2 * kd) - 1.0) / (np.sinh(2 * kd) + 2 * kd)
  c = omega / k
  return {"H": float(ratio * stroke), "k": float(k), "L": float(2 * np.pi / k),
          "c": float(c), "cg": float(0.5 * c * (1.0 + 2 * kd / np.sinh(2 * kd))),
          "kd": float(kd), "H_over_S": float(ratio)}


def wave_height(t, eta, period: float, window: tuple[float, float]) -> dict:
  """A regular wave's height from a level series eta(t) [m] over ``window`` [s] (cut to
  whole periods from its start): the least-squares fit of a mean and the first two
  harmonics of 2 pi / period, eta = a0 + sum_n [a_n cos(n omega t) + b_n sin(n omega t)].
  Returns {"H1": 2 |first harmonic| [m] (what linear theory's H is), "H2": 2 |second
  harmonic| [m], "mean": a0 [m], "crest_trough": the mean of each period's max - min
  [m], "periods": how many whole periods were fitted}. Raises ValueError for a window
  shorter than one period or one the series does not cover."""
  t, eta = np.asarray(t, float), np.asarray(eta, float)
  t0, t1 = map(float, window)
  n = int(np.floor((t1 - t0) / period + 1e-9))
  if n < 1 or t0 < t[0] - 1e-9 or t0 + n * period > t[-1] + 1e-9:
    raise ValueError(f"window {window} s holds no whole period of {period} s inside the "
                     f"series [{t[0]:g}, {t[-1]:g}] s")
  t1 = t0 + n * period
  keep = (t >= t0 - 1e-9) & (t < t1 - 1e-9)
  tt, ee = t[keep], eta[keep]
  w = 2.0 * np.pi / period
  basis = np.stack([np.ones_like(tt), np.cos(w * tt), np.sin(w * tt),
                    np.cos(2 * w * tt), np.sin(2 * w * tt)], axis=1)
  coef, *_ = np.linalg.lstsq(basis, ee, rcond=None)
  per = [ee[(tt >= t0 + i * period - 1e-9) & (tt < t0 + (i + 1) * period - 1e-9)]
         for i in range(n)]
  return {"H1": float(2 * np.hypot(coef[1], coef[2])),
          "H2": float(2 * np.hypot(coef[3], coef[4])), "mean": float(coef[0]),
          "crest_trough": float(np.mean([p.max() - p.min() for p in per])),
          "periods": n}


def first_above(t, v, threshold: float) -> float | None:
  """The first t [s] at which v exceeds threshold (None if it never does)."""
  above = np.nonzero(np.asarray(v) > threshold)[0]
  return float(np.asarray(t)[above[0]]) if above.size else None


TABLE_COLUMNS = ("run", "impact t*", "1st peak p* (t*)", "plateau p*", "2nd peak p* (t*)",
                 "RMSE [2.2, 7]", "RMSE [2.2, 5.5]", "RMSE P2 [2.2, 7]", "RMSE H1 [m]",
                 "RMSE S1 [m]", "level over H/3 at H1 / S1 [s] (experiment)",
                 "vs SPH H/400: P (6 / 30 / 60 mm)",
                 "max entrapped air [m^2; m^3 in 3-D] (t)",
                 "max enclosed void [m^2; m^3 in 3-D] (t)",
                 "air: max Mach, max density change",
                 "highest water [m] (t)",
                 "fluid into the walls [dp] (t), past the first layer",
                 "wall s / sim s")


def scene_zhou_metrics(cfg: RunSpec | dict, times, series: dict,
                       at_p: str | None = None) -> dict:
  """``zhou_metrics`` of a run's series with the scene's own probes (``zhou_gauges``,
  ``zhou_p2_probe``, ``zhou_reference_probes``): what run.py's summary.json and
  ``run_metrics`` both report. ``at_p``: another pressure probe of the scene read as
  the one at P (the metrics at P and the simulated references at P's height), for
  example one with a sensor face."""
  spec = spec_of(cfg)
  pname, gauges = zhou_gauges(spec)
  refs = zhou_reference_probes(spec)
  if at_p is not None:
    names = [p.name for p in spec.probes.pressure]
    if at_p not in names:
      level = (f"; {at_p} is a level gauge, compared by window of t* (metrics --windows "
               f"... --probe {at_p})" if at_p in gauges else "")
      raise ValueError(f"no pressure probe {at_p!r} in the scene (its pressure probes: "
                       f"{', '.join(names) or 'none'}){level}")
    refs = {(at_p if n == pname else n): ds for n, ds in refs.items()}
    pname = at_p
  return zhou_metrics(times, series, pname, gauges, zhou_p2_probe(spec), refs,
                      None if at_p else zhou_face_probe(spec))


def run_metrics(run_dir: str, at_p: str | None = None) -> dict:
  """The metrics of one run directory, from its probes.csv (Zhou metrics, as
  ``zhou_metrics``; ``at_p``, the probe read as P's: ``scene_zhou_metrics``), its
  snapshots (the largest entrapped-air area and its time; the pocket as the water
  encloses it, ``mixing.enclosed_void_area``, at each snapshot: "enclosed_void" [[t s,
  m^2], ...], single-phase too, and its largest; the keys say m2, and in 3-D they hold
  volumes, m^3) and its summary.json (status, wall seconds per simulated second over the
  time reached, dp, whether air is modelled)."""
  import os
  from sph2p_jax.measure import mixing
  from sph2p_jax.io import output, spec as spec_mod
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  sc = spec.scene
  probes = output.read_probes(run_dir)
  series = {k: v for k, v in probes.items() if k != "t"}
  name = os.path.basename(os.path.normpath(run_dir))
  out = {"run": name if at_p is None else f"{name} ({at_p})", "dp": sc.dp,
         "air": sc.air, "gauges": zhou_gauges(spec)[1],
         **scene_zhou_metrics(spec, probes["t"], series, at_p)}
  area, top = (None, None), (None, None)
  air = {"mach": None, "density_change": None}
  physics = None
  from sph2p_jax.io.scene import air_volume, built_tank, physics_of
  if sc.air:
    physics = physics_of(spec)
    cell = air_volume(spec)
  built = built_tank(sc.tank, sc.dp)
  deep, past = (None, None), None
  void = []
  for _, path in output.snapshot_files(run_dir):
    snap = output.read_snapshot(path)
    void.append([snap["time"], enclosed_void_of(snap, sc)])
    y = highest_water(snap, up=sc.up)
    if y is not None and (top[0] is None or y > top[0]):
      top = (y, snap["time"])
    if physics is not None:
      a = mixing.entrapped_air_area(snap["position"], snap["phase"], snap["kind"], sc.dp,
                                    volume=cell)
      if area[0] is None or a > area[0]:
        area = (a, snap["time"])
      for key, value in air_compression(snap, physics).items():
        if value is not None and (air[key] is None or value > air[key]):
          air[key] = value
    d, n = into_walls(snap, built, sc.dp, sc.lid, up=sc.up)
    if d is not None:
      if deep[0] is None or d > deep[0]:
        deep = (d, snap["time"])
      past = max(past or 0, n)
  out["into_walls_max_dp"] = None if deep[0] is None else deep[0] / sc.dp
  out["into_walls_max_t_s"] = deep[1]
  out["into_walls_past_first_layer_max"] = past
  out["entrapped_air_max_m2"], out["entrapped_air_max_t_s"] = area
  out["enclosed_void"] = void
  big = max(void, key=lambda tv: tv[1]) if void else (None, None)
  out["enclosed_void_max_m2"], out["enclosed_void_max_t_s"] = big[1], big[0]
  out["highest_water_m"], out["highest_water_t_s"] = top
  out["tank_height_m"] = sc.tank[-1]
  out["air_mach_max"], out["air_density_change_max"] = air["mach"], air["density_change"]
  out["status"], out["wall_s_per_sim_s"] = None, None
  s = output.read_summary(run_dir)
  if s is not None:
    out["status"] = s.get("status")
    # over the time the run reached (an interrupted run's last output instant; the
    # summaries before 2026-12-25, fortieth session, hold t_end only)
    t = s.get("t_reached_s", s.get("t_end_s"))
    if s.get("wall_s") and t:
      out["wall_s_per_sim_s"] = s["wall_s"] / t
  return out


def enclosed_void_of(snap: dict, scene) -> float:
  """The pocket a snapshot's water and walls enclose [m^2 in 2-D, m^3 in 3-D]
  (``mixing.enclosed_void_area``, open to the tank's top as built). scene: spec.Scene."""
  from sph2p_jax.measure import mixing
  from sph2p_jax.io.scene import built_tank
  top = built_tank(scene.tank, scene.dp)[scene.up]
  return mixing.enclosed_void_area(snap["position"], snap["phase"], snap["kind"], scene.dp,
                                   up=scene.up, top=top)


def highest_water(snap: dict, up: int = -1) -> float | None:
  """The height [m] of the highest water particle of a snapshot (the run-up jet's tip
  in a dam break; issue: the jet must not reach the lid), None without water."""
  water = (np.asarray(snap["kind"]) == FLUID) & (np.asarray(snap["phase"]) != AIR)
  if not water.any():
    return None
  return float(np.asarray(snap["position"], float)[water, up].max())


def into_walls(snap: dict, tank, dp: float, lid: bool = True, up: int = -1):
  """How far the fluid of a snapshot has gone into the walls: (the largest distance [m]
  of a fluid particle beyond the tank's inner faces, floored at 0; how many fluid
  particles lie more than dp / 2 beyond them, among the first layer of wall particles or
  deeper), (None, None) without fluid. ``tank`` is the tank as built (scene.built_tank);
  the top counts only with a lid. At rest the lattice sits dp / 2 inside: (0, 0)."""
  fluid = np.asarray(snap["kind"]) == FLUID
  if not fluid.any():
    return None, None
  x = np.asarray(snap["position"], float)[fluid]
  tank = np.asarray(tank, float)
  dim = x.shape[1]
  up = up % dim
  beyond = [-x[:, i] for i in range(dim)]
  beyond += [x[:, i] - tank[i] for i in range(dim) if i != up or lid]
  depth = np.max(np.stack(beyond), axis=0)
  return float(max(depth.max(), 0.0)), int(np.sum(depth > 0.5 * dp))


def air_compression(snap: dict, physics) -> dict:
  """How far the air of a snapshot is from the weakly compressible regime its sound speed
  assumes: ``mach`` = max |u| / c0_air and ``density_change`` = max |rho / rho0_air - 1|
  over the air particles (None without air). WCSPH holds the density within about 1 %
  by a Mach number of 0.1 or less (Monaghan 1994); a soft air (``physics.c_air_rule``
  "ratio" with a small ``c_air_ratio``) that moves at a Mach number near 1 is no longer
  the model it claims to be (docs/validation.md, "The air's sound speed")."""
  air = (np.asarray(snap["kind"]) == FLUID) & (np.asarray(snap["phase"]) == AIR)
  if not air.any():
    return {"mach": None, "density_change": None}
  u = np.linalg.norm(np.asarray(snap["velocity"], float)[air], axis=1)
  rho = np.asarray(snap["density"], float)[air]
  return {"mach": float(u.max() / float(physics.c0_air)),
          "density_change": float(np.abs(rho / float(physics.rho0_air) - 1.0).max())}


class WindowError(ValueError):
  """The t* edges of ``window_table`` are not usable."""


def _windows(edges) -> list:
  """Each window between consecutive edges, then the whole [edges[0], edges[-1]]."""
  return list(zip(edges[:-1], edges[1:])) + [(edges[0], edges[-1])]


def _window_rmses(ts, v, rs, rv, edges) -> list:
  """rmse_against over each of ``_windows(edges)`` (the t* of the run ts, of the
  reference rs); None where the run does not cover a window (within 1e-3 t* at either
  end, and a window from the release, t* <= 0, from its first row: probes.csv starts one
  output interval in)."""
  if ts.size < 2:
    return [None] * len(_windows(edges))
  lo, hi = ts.min(), ts.max()
  start = lambda a: lo <= a + 1e-3 or (a <= 0.0 and lo <= ts[1] - ts[0] + 1e-3)
  return [rmse_against(ts, v, rs, rv, w) if start(w[0]) and hi >= w[1] - 1e-3 else None
          for w in _windows(edges)]


def window_rmse(t, p, edges) -> list:
  """The RMSE of p* at P against Buchner's P1 over each window [edges[i], edges[i + 1]]
  of t* and over [edges[0], edges[-1]] (t [s], p [Pa]; None where the run does not
  cover a window): where in the record two runs part."""
  ref = data.load("buchner-P1")
  scale = data.RHO_WATER * data.G * data.H_COLUMN
  return _window_rmses(data.nondimensional_time(np.asarray(t)), np.asarray(p) / scale,
                       data.nondimensional_time(ref.t), ref.value / scale, edges)


def level_window_rmse(t, level, data_set: str, edges) -> list:
  """The RMSE [m] of a level gauge's reading against Zhou's gauge ``data_set``
  (zhou-H1 / zhou-H2) over each window of t* as ``window_rmse`` (t [s], level [m])."""
  ref = data.load(data_set)
  return _window_rmses(data.nondimensional_time(np.asarray(t)), np.asarray(level),
                       data.nondimensional_time(ref.t), ref.value, edges)


def level_rmse(t, level, data_set: str) -> float | None:
  """The RMSE [m] of a level gauge's reading against Zhou's gauge ``data_set`` over
  ``LEVEL_WINDOW_S`` (t [s], level [m]); None for a run that does not cover it."""
  w = data.nondimensional_time(np.asarray(LEVEL_WINDOW_S, float))
  return level_window_rmse(t, level, data_set, [float(w[0]), float(w[1])])[0]


def _window_series(run_dir: str, name: str | None):
  """(label suffix, data set, t [s], values) of what ``window_table`` reads in a run
  directory: the pressure probe at P (``name`` None), another pressure probe read as
  P's, or a level gauge at one of Zhou's gauge positions (``zhou_gauges``)."""
  import os
  from sph2p_jax.io import output, spec as spec_mod
  spec = spec_mod.load_stored(os.path.join(run_dir, output.CONFIG))
  pname, gauges = zhou_gauges(spec)
  probes = output.read_probes(run_dir)
  if name is not None and name in gauges:
    if name not in probes:
      raise ValueError(f"{run_dir}: no column {name!r} in its probes.csv")
    return f" ({name})", gauges[name], probes["t"], probes[name]
  if name is None and pname is None:
    raise ValueError(f"{run_dir}: the scene has no pressure probe at P (a Zhou tank's impact "
                     f"wall, {ZHOU_P_HEIGHT} m up)")
  pname = pname if name is None else name
  if pname not in probes or pname not in [p.name for p in spec.probes.pressure]:
    level = f"; its level gauges at Zhou's: {', '.join(gauges)}" if gauges else ""
    raise ValueError(f"{run_dir}: no pressure probe {pname!r} in the run (its pressure "
                     f"probes: {', '.join(p.name for p in spec.probes.pressure) or 'none'}"
                     f"{level})")
  return ("" if name is None else f" ({name})"), "buchner-P1", probes["t"], probes[pname]


def window_table(run_dirs, edges, at_p: str | None = None) -> list[str]:
  """``window_rmse`` of each run directory's probe at P as a markdown table (lines): a
  column per window, headed by its t* and the count of the reference's samples in it.
  ``at_p``: that pressure probe instead, or a level gauge at one of Zhou's positions
  (H1, S1), read against Zhou's gauge there in m (``level_window_rmse``); every run
  must then compare it with the same data set."""
  import os
  edges = [float(e) for e in edges]
  if len(edges) < 2 or not all(np.isfinite(edges)) or any(
      b <= a for a, b in zip(edges[:-1], edges[1:])):
    raise WindowError(f"windows need at least two finite, increasing t* edges, got {edges}")
  series = [_window_series(d, at_p) for d in run_dirs]
  sets = {s[1] for s in series}
  if len(sets) > 1:
    raise ValueError(f"{at_p!r} is compared with different data sets in these runs "
                     f"({', '.join(sorted(sets))}): give runs of one tank")
  [ds] = sets
  rs = data.nondimensional_time(data.load(ds).t)
  head = [f"[{a:g}, {b:g}] ({int(np.sum((rs >= a) & (rs <= b)))})" for a, b in _windows(edges)]
  lines = ["| run | " + " | ".join(head) + " |", "|" + "---|" * (len(head) + 1)]
  for d, (suffix, ds, t, v) in zip(run_dirs, series):
    vals = (window_rmse(t, v, edges) if ds == "buchner-P1"
            else level_window_rmse(t, v, ds, edges))
    label = os.path.basename(os.path.normpath(d)) + suffix
    lines.append(f"| {label} | "
                 + " | ".join("-" if v is None else f"{v:.3f}" for v in vals) + " |")
  return lines


def _area(value: float) -> str:
  """A pocket's size [m^2, m^3 in 3-D] in the table: four decimals, or four digits where
  four decimals would print a 3-D pocket (under 5e-5 m^3) as 0."""
  return f"{value:.4f}" if value == 0.0 or abs(value) >= 1e-3 else f"{value:.3e}"


def _rise_cell(m: dict) -> str:
  """The column "level over H/3 at H1 / S1": the run's instants, the experiment's
  after them ("-" for a gauge the run lacks or whose level never reaches H / 3)."""
  pairs = [(name, ds) for ds in ("zhou-H1", "zhou-H2") for name, d in m["gauges"].items()
           if d == ds and f"level_rise_{name}_s" in m][:2]
  if not pairs:
    return "-"
  fmt = lambda v: "-" if v is None else f"{v:.3f}"
  return (" / ".join(fmt(m[f"level_rise_{n}_s"]) for n, _ in pairs) + " ("
          + " / ".join(fmt(level_rise_experiment(ds)) for _, ds in pairs) + ")")


def level_rise_experiment(data_set: str) -> float | None:
  """The instant [s] Zhou's gauge ``data_set`` (zhou-H1 / zhou-H2) reads over H / 3, by
  the rule a run's level_rise_* is read with (``first_above``, its digitised samples)."""
  ref = data.load(data_set)
  return first_above(ref.t, ref.value, LEVEL_RISE_M)


def p_star_cells(p: dict) -> list[str]:
  """The table cells of ``p_star_metrics``' dict (the Zhou table's and the Lobovsky
  table's): impact t*, first peak p* (t*), plateau p*, second peak p* (t*), RMSE over
  [2.2, 7] and [2.2, 5.5]; "-" where a metric is None (or absent)."""
  fmt = lambda v, f=".3f": "-" if v is None else format(v, f)
  pair = lambda a, b: "-" if p.get(a) is None else f"{p[a]:.2f} ({p[b]:.2f})"
  return [fmt(p.get("impact_t_star"), ".2f"), pair("first_peak_p_star", "first_peak_t_star"),
          fmt(p.get("plateau_p_star"), ".2f"), pair("second_peak_p_star", "second_peak_t_star"),
          fmt(p.get("rmse_p_star_2.2_7")), fmt(p.get("rmse_p_star_2.2_5.5"))]


def run_table_row(run_dir: str, at_p: str | None = None) -> list[str]:
  """One row of docs/validation.md's table (TABLE_COLUMNS) for a run directory (``at_p``:
  ``run_metrics``)."""
  m = run_metrics(run_dir, at_p)
  p = m.get("pressure", {})
  fmt = lambda v, f=".3f": "-" if v is None else format(v, f)
  level = {ds: m.get(f"rmse_level_{name}_m") for name, ds in m["gauges"].items()}
  area = m["entrapped_air_max_m2"]
  ref = m.get("vs_sph_H400", {})
  low = [ref.get(f"trixi-H400-P{mm}") for mm in ("006", "030", "060")]
  vs_sph = fmt(ref.get("trixi-H400-P160"))
  if any(v is not None for v in low):
    vs_sph += " (" + " / ".join(fmt(v) for v in low) + ")"
  cost = "-"
  if m["wall_s_per_sim_s"] is not None:
    cost = f"{m['wall_s_per_sim_s']:.0f}" + ("" if m["status"] == "completed"
                                             else f" ({m['status']})")
  return [m["run"], *p_star_cells(p),
          fmt(m.get("pressure_P2", {}).get("rmse_p_star_2.2_7")), fmt(level.get("zhou-H1")),
          fmt(level.get("zhou-H2")), _rise_cell(m), vs_sph,
          "-" if area is None else f"{_area(area)} ({m['entrapped_air_max_t_s']:.2f} s)",
          "-" if m["enclosed_void_max_m2"] is None
          else f"{_area(m['enclosed_void_max_m2'])} ({m['enclosed_void_max_t_s']:.2f} s)",
          "-" if m["air_mach_max"] is None
          else f"{m['air_mach_max']:.2f}, {m['air_density_change_max']:.3f}",
          "-" if m["highest_water_m"] is None
          else f"{m['highest_water_m']:.2f} ({m['highest_water_t_s']:.2f} s)",
          "-" if m["into_walls_max_dp"] is None
          else f"{m['into_walls_max_dp']:.2f} ({m['into_walls_max_t_s']:.2f} s), "
               f"{m['into_walls_past_first_layer_max']}", cost]
