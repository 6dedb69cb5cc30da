"""Scene files: TOML, validated against a schema, with defaults and --set overrides.

Every key, its type, default and range is in ``SCHEMA`` (and docs/configuration.md).
``load_scene(path, overrides)`` returns a plain nested dict with every default filled
in (``resolve_defaults``: those that follow from other keys); any problem raises
``ConfigError`` whose message names the key and what to fix. ``spec.of`` freezes the
result into the typed ``spec.RunSpec`` that the rest of the package reads: change a
scene with overrides (here or ``RunSpec.with_overrides``), not by editing the dict.
"""
from __future__ import annotations

import copy
import difflib
import math
import os
import tomllib
from dataclasses import dataclass
from typing import Any

from sph2p_jax.physics import choices

MAX_PARTICLES_DEFAULT = 20_000_000
BYTES_PER_PARTICLE = 2_000   # state, pair buffers (about 25 pairs x 2 int32 x 2 for
                             # capacity), cell lists and the per-pair temporaries of the rhs


class ConfigError(ValueError):
  """A scene file or override is invalid; str(err) is a one-line message for the user."""

  def __init__(self, key: str, message: str):
    self.key = key
    text = f"{key}: {message}" if key else message
    # one line whatever the input held: control and separator characters are escaped
    text = "".join(c if c.isprintable() else repr(c)[1:-1] for c in text)
    super().__init__(text)


@dataclass(frozen=True)
class Key:
  """One scene key: kind in {float, int, bool, str, vector, table_list}."""
  kind: str
  default: Any = None
  required: bool = False
  lo: float | None = None            # inclusive bounds for numbers (open if None)
  hi: float | None = None
  lo_open: bool = False              # True: value must be > lo
  choices: tuple | None = None
  doc: str = ""
  item: dict | None = None           # schema of each table in a table_list


_VEC = "vector"
SCHEMA: dict[str, dict[str, Key]] = {
  "scene": {
    "dim": Key("int", 2, choices=(2, 3), doc="spatial dimension"),
    "dp": Key("float", required=True, lo=0.0, lo_open=True, hi=1.0,
              doc="initial particle spacing [m]"),
    "tank": Key(_VEC, required=True, doc="inner tank size [m]; walls are built outside"),
    "gravity": Key(_VEC, None, doc="gravity [m/s^2]; default (0, -9.81) or (0, 0, -9.81)"),
    "air": Key("bool", False, doc="true: air fills the rest of the tank (two-phase)"),
    "lid": Key("bool", True, doc="close the tank with a lid of wall particles"),
    "air_top": Key("float", None, lo=0.0, lo_open=True,
                   doc="with air: the air fills the tank up to this height [m] (default: "
                       "the tank's top); above it the tank is empty, the air's surface "
                       "free at zero gauge pressure (an atmosphere above): docs/model.md"),
    "air_spacing": Key("float", 1.0, lo=1.0, hi=2.0,
                       doc="with air: the air's particle spacing in multiples of dp (1: the "
                           "water's lattice; 1.5: 2.25x fewer air particles in 2-D, the same h "
                           "for both phases, at most h_factor / 1.25): docs/model.md"),
    "boundary_layers": Key("int", 4, lo=1, hi=10,
                           doc="layers of wall particles per wall (4: the 2h support "
                               "of h = 2 dp)"),
    "h_factor": Key("float", 2.0, lo=0.5, hi=3.0,
                     doc="h = h_factor * dp (2.0, as Marrone et al. 2011 and "
                         "TrixiParticles; the paper prints 1.25): docs/validation.md"),
    "hydrostatic": Key("bool", True,
                       doc="start densities in hydrostatic balance (else rho0)"),
    "water": Key("table_list", required=True, doc="water blocks", item={
        "origin": Key(_VEC, required=True, doc="lower-left corner [m]"),
        "size": Key(_VEC, required=True, doc="extent [m]")}),
    "moving": Key("table_list", [], doc="blocks of wall particles that move (DualSPHysics' "
                  "mvrect and mvrectsinu), e.g. a gate lifted off a dam-break column, a "
                  "piston pushing the water or a piston wavemaker's paddle", item={
        "origin": Key(_VEC, required=True, doc="lower-left corner at the start [m]"),
        "size": Key(_VEC, required=True, doc="extent [m]; the block's lattice points "
                    "inside the tank become wall particles (no fluid there)"),
        "velocity": Key(_VEC, None,
                        doc="[m/s], constant (motion \"linear\", required there); along "
                            "its faces (a gate lifted) or across them (a piston: "
                            "docs/validation.md, \"A piston's bore\")"),
        "start": Key("float", 0.0, lo=0.0, doc="when it starts moving [s]"),
        "duration": Key("float", required=True, lo=0.0, lo_open=True,
                        doc="how long it moves [s]; then it stays"),
        "motion": Key("str", "linear", choices=choices.MOTIONS,
                      doc="linear: at its velocity (DualSPHysics mvrect); sinusoidal: "
                          "A [sin(2 pi f (t - start) + phase) - sin(phase)] about its "
                          "start (mvrectsinu; a piston wavemaker: docs/validation.md, "
                          "\"A piston's waves\")"),
        "amplitude": Key(_VEC, None, doc="A [m] per axis (motion \"sinusoidal\", "
                                         "required there; the stroke is 2 A)"),
        "frequency": Key("float", None, lo=0.0, lo_open=True, hi=1e3,
                         doc="f [Hz] (motion \"sinusoidal\", required there)"),
        "phase": Key("float", 0.0, lo=-10.0, hi=10.0,
                     doc="[rad] (motion \"sinusoidal\"; 0: it starts at its mean "
                         "position at its highest speed)")}),
    "damping": Key("table_list", [], doc="zones where the water's velocity is damped "
                   "(DualSPHysics' Damping: a wave flume's absorbing end; "
                   "physics/damping.py, docs/validation.md \"A piston's waves\")", item={
        "limitmin": Key(_VEC, required=True, doc="[m] where the damping starts (none "
                        "on its side of the plane through it normal to limitmax - "
                        "limitmin)"),
        "limitmax": Key(_VEC, required=True, doc="[m] where it reaches redumax"),
        "overlimit": Key("float", 0.0, lo=0.0, doc="[m] how far past limitmax it stays "
                         "at redumax (beyond: none)"),
        "redumax": Key("float", 10.0, lo=0.0, lo_open=True, hi=1e4,
                       doc="[1/s] the largest rate: a step multiplies the velocity by "
                           "1 - dt redumax f^2, f rising from 0 to 1 over "
                           "[limitmin, limitmax]")}),
  },
  "walls": {
    "model": Key("str", "adami", choices=choices.WALL_MODELS,
                 doc="how fluid meets the wall particles: the generalised wall of Adami "
                     "et al. 2012 per neighbour (mirror) or as a Shepard sum per wall "
                     "particle and phase (adami), dynamic boundaries (DualSPHysics "
                     "DBC), or modified dynamic boundaries (mdbc, English et al. 2021, "
                     "DualSPHysics Boundary=2; single-phase); see docs/model.md"),
    "slip": Key("str", "free_slip", choices=choices.WALL_SLIPS,
                doc="no_slip: the artificial viscosity acts between fluid and wall; "
                    "free_slip: it does not"),
    "confine": Key("str", "air", choices=choices.WALL_CONFINE,
                   doc="which fluid particles the tank's inner faces bound: a particle "
                       "of that phase (air, or all) nearer a face than dp / 2 is put "
                       "back at dp / 2 and loses its velocity into the wall (under the "
                       "kick-drift its kick into the face is limited so that it arrives "
                       "there; SPHinXsys' static-confinement bounding; summary.json's "
                       "confined_particle_steps counts them); none: the wall model alone "
                       "holds the fluid (the default until 2026-12-25); see docs/model.md"),
  },
  "time": {
    "t_end": Key("float", required=True, lo=0.0, lo_open=True, hi=1e4,
                 doc="simulated duration [s]"),
    "cfl": Key("float", None, lo=0.0, lo_open=True, hi=10.0,
               doc="CFL coefficient (eq. 14) (default by time.scheme: 0.2 verlet and "
                   "symplectic, 0.4 kick_drift)"),
    "scheme": Key("str", "kick_drift", choices=choices.TIME_SCHEMES,
                  doc="time integrator: kick_drift (the velocity kicked, then the "
                      "density and positions from the kicked velocity: one evaluation "
                      "and a pass of eq. 3's velocity term, at twice Verlet's cfl; "
                      "docs/model.md), the paper's Verlet with a periodic Euler step "
                      "(eq. 12-13; the default until 2026-12-25), or DualSPHysics' "
                      "Symplectic (two rate evaluations a step)"),
    "verlet_steps": Key("int", 40, lo=1, hi=100000,
                        doc="an Euler step every so many steps (scheme verlet)"),
    "chunk": Key("int", 64, lo=1, hi=100000, doc="steps per compiled lax.scan chunk"),
  },
  "physics": {
    "delta": Key("float", 0.1, lo=0.0, hi=1.0, doc="delta-SPH coefficient (eq. 4)"),
    "gas_alpha": Key("float", 0.0, lo=0.0, hi=100.0,
                     doc="gas correction coefficient, dimensionless (eq. 6, 11)"),
    "visc_alpha": Key("float", 0.02, lo=0.0, hi=10.0,
                      doc="artificial viscosity alpha (0.02, Marrone et al. 2011)"),
    "visc_alpha_air": Key("float", None, lo=0.0, hi=10.0,
                          doc="artificial viscosity alpha between air particles "
                              "(default: visc_alpha)"),
    "visc_beta": Key("float", 0.0, lo=0.0, hi=10.0, doc="artificial viscosity beta"),
    "rho0": Key("float", 1000.0, lo=0.0, lo_open=True, hi=1e5, doc="water rest density"),
    "rho0_air": Key("float", 1.29, lo=0.0, lo_open=True, hi=1e5, doc="air rest density"),
    "gamma": Key("float", 7.0, lo=1.0, hi=20.0, doc="water polytropic exponent"),
    "gamma_air": Key("float", 1.4, lo=1.0, hi=20.0, doc="air polytropic exponent"),
    "c_coef": Key("float", 10.0, lo=1.0, lo_open=False, hi=1000.0,
                  doc="c_l = c_coef * max(u_max, sqrt(g L)) (the paper's rule: 10)"),
    "c_air_rule": Key("str", None, choices=choices.C_AIR_RULES,
                      doc="the air's sound speed: equal_b (the paper's B_air = B_water), "
                          "ideal_gas (B_air = p_atm, real air), ratio (c_air_ratio); "
                          "default: ratio when c_air_ratio is set, else ideal_gas"),
    "c_air_ratio": Key("float", None, lo=0.0, lo_open=True, hi=100.0,
                       doc="c_air / c_water under c_air_rule = ratio"),
    "p_atm": Key("float", 101325.0, lo=0.0, lo_open=True, hi=1e7,
                 doc="atmospheric pressure [Pa]: the air's stiffness under "
                     "c_air_rule = ideal_gas"),
    "u_max": Key("float", None, lo=0.0, hi=1000.0,
                 doc="expected largest speed [m/s]; default 2 sqrt(g L), the front speed "
                     "of a dam break from the water depth L"),
    "p_background": Key("float", 0.0, lo=-1e7, hi=1e7, doc="background pressure [Pa]"),
    "pressure_form": Key("str", "interface", choices=choices.PRESSURE_FORMS,
                         doc="pressure term of eq. 5; impedance: across phases the "
                             "acoustic-impedance-weighted interface pressure, and eq. 3 "
                             "the matching interface velocity (docs/model.md)"),
    "viscosity_form": Key("str", "monaghan", choices=choices.VISCOSITY_FORMS,
                          doc="artificial viscosity (eq. 7) on approaching pairs only, "
                              "or on all pairs (the viscous term of delta-SPH)"),
    "diffusion": Key("str", "fourtakas", choices=choices.DIFFUSION_FORMS,
                     doc="density diffusion: eq. 4 less its hydrostatic part (Fourtakas), "
                         "eq. 4 (Molteni), or eq. 4 less its linear part (Antuono's "
                         "renormalised delta-SPH); see docs/model.md"),
    "shifting": Key("str", "none", choices=choices.SHIFTING,
                    doc="particle shifting (Lind et al. 2012): which fluid particles "
                        "shift down their concentration gradient"),
    "shifting_coef": Key("float", 2.0, lo=0.0, hi=100.0,
                         doc="A of the shift -A h |u| dt grad C (DualSPHysics ShiftCoef -2)"),
  },
  "numerics": {
    "precision": Key("str", "float32", choices=("float32", "float64")),
    "skin": Key("float", None, lo=0.0, hi=5.0,
                doc="neighbour skin in units of h (default: 0.1 two-phase, 0.3 single-phase)"),
    "neighbour_format": Key("str", "dense",
                            choices=choices.NEIGHBOUR_FORMATS,
                            doc="pair layout (docs/performance.md measures each)"),
    "neighbour_method": Key("str", "auto", choices=choices.NEIGHBOUR_METHODS,
                            doc="auto: all_pairs below 160 particles (not under "
                                "walls.model = mdbc), else sorted_cells "
                                "(particles sorted by cell; dense lists only) for a dense "
                                "list and jax-md's cell_list for a sparse one"),
    "capacity_multiplier": Key("float", 1.1, lo=1.0, hi=10.0,
                               doc="neighbour buffer size over the fullest row (dense; "
                                   "two-phase on the CPU then rounded up to a multiple of "
                                   "8 slots) or the pairs at allocation (docs/performance.md)"),
    "max_particles": Key("int", MAX_PARTICLES_DEFAULT, lo=1, hi=10**10,
                         doc="refuse larger scenes"),
  },
  "probes": {
    "pressure": Key("table_list", [], item={
        "name": Key("str", required=True), "point": Key(_VEC, required=True),
        "method": Key("str", "extrapolated", choices=choices.PRESSURE_METHODS,
                      doc="extrapolated: the fluid pressure carried hydrostatically to "
                          "the point, as a wall sensor reads it (Adami et al. 2012); "
                          "interpolated: kernel interpolation h inside the tank"),
        "clip_negative": Key("bool", False,
                             doc="read each particle's gauge pressure as at least 0 "
                                 "(a wall sensor does not feel the fluid's tension)"),
        "diameter": Key("float", 0.0, lo=0.0, hi=10.0,
                        doc="the sensor's face [m]: a circular transducer of this "
                            "diameter centred at point on a tank wall reads the mean "
                            "pressure over its face; 0: a point")}),
    "level": Key("table_list", [], item={
        "name": Key("str", required=True), "x": Key("float", required=True),
        "y": Key("float", None,
                 doc="3-D only: the gauge's lateral position [m] (default: mid-tank, "
                     "scene.tank[1] / 2)")}),
    "maxz": Key("table_list", [], item={
        "name": Key("str", required=True),
        "point": Key(_VEC, required=True,
                     doc="the foot of a vertical line [m] (its last coordinate the "
                         "height it starts at); probes.csv NAME: the height of the "
                         "highest water particle within distlimit of the line, the foot's "
                         "height where there is none (DualSPHysics' GaugeMaxZ)"),
        "height": Key("float", None, lo=0.0, lo_open=True,
                      doc="the line's length upwards [m]; default to the tank's top"),
        "distlimit": Key("float", None, lo=0.0, lo_open=True, hi=1e3,
                         doc="the largest horizontal distance from the line [m]; "
                             "default 2 dp")}),
    "front": Key("table_list", [], item={
        "name": Key("str", required=True),
        "min_particles": Key("int", 3, lo=1, hi=10**6,
                             doc="a front cell needs this many water particles")}),
    "velocity": Key("table_list", [], item={
        "name": Key("str", required=True),
        "point": Key(_VEC, required=True,
                     doc="the gauge's point [m]; probes.csv gets NAME_velx, NAME_vely "
                         "(and NAME_velz in 3-D): the fluid velocity there, kernel-"
                         "interpolated (DualSPHysics' GaugeVel)")}),
    "force": Key("table_list", [], item={
        "name": Key("str", required=True),
        "start": Key(_VEC, required=True,
                     doc="one end (2-D) or corner (3-D) of a patch on a tank face [m]"),
        "end": Key(_VEC, required=True,
                   doc="the other end or the opposite corner, on the same face [m]"),
        "spacing": Key("float", None, lo=0.0, lo_open=True,
                       doc="sample spacing along the patch [m]; default dp / 2"),
        "clip_negative": Key("bool", True,
                             doc="read each particle's gauge pressure as at least 0 "
                                 "(the wall feels no tension; the default here)")}),
  },
  "output": {
    "every": Key("float", 0.01, lo=0.0, lo_open=True, hi=1e4,
                 doc="probe interval [s]"),
    "snapshot_every": Key("float", 0.05, lo=0.0, lo_open=True, hi=1e4,
                          doc="snapshot interval [s], a multiple of output.every"),
    "snapshots": Key("bool", True, doc="write particle snapshots (snapshots/part_NNNNNN.h5, indexed by results.xdmf)"),
    "checkpoint_every": Key("float", 0.0, lo=0.0, hi=1e4,
                            doc="checkpoint interval [s] (0: only at the end)"),
  },
  "health": {
    "water_band": Key(_VEC, [0.8, 1.25], doc="allowed rho/rho0 of water"),
    "air_band": Key(_VEC, [0.3, 3.0], doc="allowed rho/rho0 of air"),
    "dt_floor": Key("float", 1e-3, lo=0.0, hi=1.0,
                    doc="stop when dt < dt_floor x the first dt"),
    "exclude": Key("bool", False,
                   doc="true: a fluid particle whose density leaves its band or that "
                       "leaves the domain is excluded from the run (frozen, seen by no "
                       "other particle, kind 2 in the snapshots, listed in summary.json: "
                       "DualSPHysics' RhopOut and PartsOut) instead of stopping it"),
    "exclude_max": Key("float", 0.005, lo=0.0, lo_open=True, hi=1.0,
                       doc="with exclude: stop when more than this fraction of the fluid "
                           "particles is excluded"),
  },
}


def _suggest(name: str, valid) -> str:
  close = difflib.get_close_matches(name, list(valid), n=1)
  return f" (did you mean '{close[0]}'?)" if close else f" (valid: {', '.join(sorted(valid))})"


def _number(key: str, value, spec: Key, integer: bool):
  if isinstance(value, bool) or not isinstance(value, (int, float)):
    raise ConfigError(key, f"must be {'an integer' if integer else 'a number'}, "
                           f"got {type(value).__name__} {value!r}")
  if integer and not isinstance(value, int):
    raise ConfigError(key, f"must be an integer, got {value!r}")
  try:
    finite = math.isfinite(value)
  except OverflowError:
    finite = False
  if not finite:
    shown = value if isinstance(value, float) else f"an integer of {len(str(value))} digits"
    raise ConfigError(key, f"must be finite, got {shown}")
  if spec.lo is not None and (value < spec.lo or (spec.lo_open and value <= spec.lo)):
    word = "greater than" if spec.lo_open else "at least"
    raise ConfigError(key, f"must be {word} {spec.lo:g}, got {value!r}")
  if spec.hi is not None and value > spec.hi:
    raise ConfigError(key, f"must be at most {spec.hi:g}, got {value!r}")
  if spec.choices is not None and value not in spec.choices:
    raise ConfigError(key, f"must be one of {list(spec.choices)}, got {value!r}")
  return int(value) if integer else float(value)


def _value(key: str, value, spec: Key):
  if spec.kind == "float":
    return _number(key, value, spec, integer=False)
  if spec.kind == "int":
    return _number(key, value, spec, integer=True)
  if spec.kind == "bool":
    if not isinstance(value, bool):
      raise ConfigError(key, f"must be true or false, got {value!r}")
    return value
  if spec.kind == "str":
    if not isinstance(value, str):
      raise ConfigError(key, f"must be a string, got {type(value).__name__}")
    if spec.choices is not None and value not in spec.choices:
      raise ConfigError(key, f"must be one of {list(spec.choices)}, got {value!r}")
    return value
  if spec.kind == _VEC:
    if not isinstance(value, list) or not value:
      raise ConfigError(key, f"must be a list of numbers, got {value!r}")
    return [_number(f"{key}[{i}]", v, Key("float"), integer=False)
            for i, v in enumerate(value)]
  if spec.kind == "table_list":
    if not isinstance(value, list) or not all(isinstance(t, dict) for t in value):
      raise ConfigError(key, "must be a list of tables ([[...]] in TOML)")
    return [_table(f"{key}[{i}]", t, spec.item) for i, t in enumerate(value)]
  raise AssertionError(spec.kind)


def _table(prefix: str, table, schema: dict[str, Key]) -> dict:
  if not isinstance(table, dict):
    raise ConfigError(prefix, f"must be a table, got {type(table).__name__}")
  for name in table:
    if name not in schema:
      raise ConfigError(f"{prefix}.{name}", "unknown key" + _suggest(name, schema))
  out = {}
  for name, spec in schema.items():
    key = f"{prefix}.{name}"
    if name in table and not (table[name] is None and spec.default is None):
      out[name] = _value(key, table[name], spec)
    elif spec.required:
      raise ConfigError(key, f"is required ({spec.doc or spec.kind})")
    else:
      out[name] = copy.deepcopy(spec.default)
  return out


def validate(raw: dict) -> dict:
  """Checks a raw scene dict and returns it with every default filled in.

  Idempotent: a validated config validates to itself (a key whose default is None may
  hold None, which TOML cannot write), so a caller need not know whether a dict was
  validated before (api.build validates what it is given)."""
  if not isinstance(raw, dict):
    raise ConfigError("", "a scene must be a TOML table")
  for section in raw:
    if section not in SCHEMA:
      raise ConfigError(section, "unknown section" + _suggest(section, SCHEMA))
  cfg = {}
  for section, schema in SCHEMA.items():
    if section == "scene" and section not in raw:
      raise ConfigError("scene", "section [scene] is required")
    if section == "time" and section not in raw:
      raise ConfigError("time", "section [time] is required (with t_end)")
    cfg[section] = _table(section, raw.get(section, {}), schema)
  _check_geometry(cfg)
  resolve_defaults(cfg)
  _check_sound_speed(cfg)
  _check_neighbours(cfg)
  _check_air_top(cfg)
  _check_air_spacing(cfg)
  _check_mdbc(cfg)
  _check_moving(cfg)
  _check_damping(cfg)
  return cfg


def _check_moving(cfg: dict) -> None:
  """scene.moving: each block holds lattice points, is the kernel's support (2 h) thick
  along each axis it moves on, lies in the tank from its start to its stop and holds no
  water at the start (it may move along its faces, a gate lifted,
  or across them, a piston: measured in 2-D for a vertical gate and a horizontal piston,
  docs/validation.md; other directions and 3-D are taken unmeasured); mdbc's ghost
  nodes mirror the tank's faces only."""
  sc = cfg["scene"]
  dim, dp, tank = sc["dim"], sc["dp"], sc["tank"]
  eps = face_tolerance(tank)
  for m, block in enumerate(sc["moving"]):
    key = f"scene.moving[{m}]"
    sinusoidal = block["motion"] == "sinusoidal"
    needs = ("amplitude", "frequency") if sinusoidal else ("velocity",)
    for name in needs:
      if block[name] is None:
        raise ConfigError(f"{key}.{name}", f"is required for motion = "
                                           f"\"{block['motion']}\"")
    for name in ("velocity", "amplitude", "frequency"):
      if name not in needs and block[name] is not None:
        other = "linear" if name == "velocity" else "sinusoidal"
        raise ConfigError(f"{key}.{name}", f"belongs to motion = \"{other}\", and "
                                           f"this block's is \"{block['motion']}\": "
                                           f"remove it or set motion = \"{other}\"")
    for name in ("origin", "size") + needs[:1]:
      _check_vector(f"{key}.{name}", block[name], dim)
    o, s = (list(map(float, block[k])) for k in ("origin", "size"))
    if min(s) < dp:
      raise ConfigError(f"{key}.size", f"{s} m: every side must be at least dp = "
                                       f"{dp:g} m (the block holds lattice points)")
    moves = block["amplitude"] if sinusoidal else block["velocity"]
    support = 2.0 * sc["h_factor"] * dp
    for i in range(dim):
      if float(moves[i]) != 0.0 and s[i] < support * (1.0 - 1e-9):
        raise ConfigError(f"{key}.size", f"{s[i]:g} m along axis {i}, which it moves "
                          f"along, is {s[i] / dp:g} dp: the fluid it pushes needs the "
                          f"kernel's support of wall behind the face, 2 h = {support:g} "
                          f"m (a wavemaker's paddle 2 dp thick made waves of 0.36 of "
                          f"linear theory's height, 4 dp thick 0.94: docs/model.md, "
                          f"\"Moving walls\"): make it at least {support:g} m thick "
                          f"there, or dp at most {s[i] / (2.0 * sc['h_factor']):g} m")
    if sinusoidal:
      low, high = _excursion(list(map(float, block["amplitude"])),
                            2.0 * math.pi * block["frequency"], block["phase"],
                            block["duration"])
    else:
      v = list(map(float, block["velocity"]))
      low = [min(0.0, vi * block["duration"]) for vi in v]
      high = [max(0.0, vi * block["duration"]) for vi in v]
    for i in range(dim):
      lo, hi = o[i] + low[i], o[i] + high[i] + s[i]
      if lo < -eps or hi > tank[i] + eps:
        raise ConfigError(key, f"leaves the tank: axis {i} spans [{lo:g}, {hi:g}] m "
                               f"from its start to its stop, the tank [0, {tank[i]:g}] m")
    for b, w in enumerate(sc["water"]):
      wo, ws = w["origin"], w["size"]
      if all(o[i] < wo[i] + ws[i] - eps and wo[i] < o[i] + s[i] - eps for i in range(dim)):
        raise ConfigError(key, f"overlaps scene.water[{b}] at the start: a moving block "
                               "holds no water")
  if sc["moving"] and cfg["walls"]["model"] == "mdbc":
    raise ConfigError("walls.model", "mdbc's ghost nodes mirror the tank's faces only: "
                      "set walls.model = \"adami\" for a scene with scene.moving")


def _check_damping(cfg: dict) -> None:
  """scene.damping: each zone's two points have the scene's dimension and differ."""
  dim = cfg["scene"]["dim"]
  for z, zone in enumerate(cfg["scene"]["damping"]):
    key = f"scene.damping[{z}]"
    for name in ("limitmin", "limitmax"):
      _check_vector(f"{key}.{name}", zone[name], dim)
    if math.dist(zone["limitmin"], zone["limitmax"]) <= 0.0:
      raise ConfigError(key, "limitmin and limitmax are the same point: the damping "
                             "rises from the first to the second, so they must differ")


def _excursion(amplitude, omega: float, phase: float, duration: float):
  """(lo, hi) per axis of s(t) over [0, duration] for a sinusoidal block (the extremes of
  A_i [sin(theta) - sin(phase)] for theta in [phase, phase + omega duration], the s(t)
  of physics/motion.py): how far the block goes either way from its start."""
  a, b = phase, phase + omega * duration
  sines = [math.sin(a), math.sin(b)]
  if b - a >= 2.0 * math.pi:                      # a whole period holds both extremes
    sines += [1.0, -1.0]                          # (not counted one by one: a long
  else:                                           # duration would take that long)
    k = math.ceil((a - math.pi / 2) / math.pi)
    while math.pi / 2 + k * math.pi <= b:         # the sine's extremes inside [a, b]
      sines.append(math.sin(math.pi / 2 + k * math.pi))
      k += 1
  s = [v - math.sin(phase) for v in sines]
  return ([min(A * v for v in s) for A in amplitude],
          [max(A * v for v in s) for A in amplitude])


def _check_sound_speed(cfg: dict) -> None:
  """The water's sound speed c_coef max(u_max, sqrt(g L)) (params.make_physics) must not
  be zero: a scene without gravity needs the speed it expects, physics.u_max > 0."""
  u_max = cfg["physics"]["u_max"]
  if math.hypot(*cfg["scene"]["gravity"]) == 0.0 and not (u_max is not None and u_max > 0):
    raise ConfigError("physics.u_max", "the water's sound speed c_coef max(u_max, sqrt(g "
                      "L)) is zero: scene.gravity is zero, so set physics.u_max to the "
                      "largest speed the flow is expected to reach [m/s]")


def _check_neighbours(cfg: dict) -> None:
  """numerics.neighbour_method sorted_cells builds dense lists only."""
  nu = cfg["numerics"]
  if nu["neighbour_method"] == "sorted_cells" and nu["neighbour_format"] != "dense":
    raise ConfigError("numerics.neighbour_method", "sorted_cells builds dense lists only, "
                      f"and numerics.neighbour_format is {nu['neighbour_format']!r}: set "
                      "numerics.neighbour_format = \"dense\" or numerics.neighbour_method "
                      "= \"cell_list\"")


def _check_mdbc(cfg: dict) -> None:
  """walls.model = "mdbc" is single-phase and needs the sorted_cells dense list, which
  holds its ghost nodes' rows (walls.py)."""
  if cfg["walls"]["model"] != "mdbc":
    return
  if cfg["scene"]["air"]:
    raise ConfigError("walls.model", "mdbc is single-phase (a dam break's two-phase front "
                      "is drawn into its walls, docs/model.md): set walls.model = "
                      "\"adami\" for a scene with air, or scene.air = false")
  nu = cfg["numerics"]
  if nu["neighbour_format"] != "dense" or nu["neighbour_method"] not in ("auto",
                                                                         "sorted_cells"):
    raise ConfigError("walls.model", "mdbc's ghost nodes need the sorted_cells dense "
                      "list: set numerics.neighbour_format = \"dense\" and "
                      "numerics.neighbour_method = \"auto\" (they are "
                      f"{nu['neighbour_format']!r} and {nu['neighbour_method']!r})")


AIR_TOP_MAX_RATIO = 1.0   # c_air / c_water at most, for an air with a free surface


def _check_air_top(cfg: dict) -> None:
  """An air that fills the tank only up to ``scene.air_top`` has a free surface, held at
  zero gauge pressure by nothing but its own weight: it stays put only in an air as soft
  as the water. Measured (a 0.3 m tank at rest, 0.3 m of water, the air to 0.36 m, dp
  0.025, 0.7 s; tests/test_hydrostatic.py): at c_air = c_water the air's surface moved
  at most 9 mm and the water held its hydrostatic pressure as with a full tank of air
  (95th percentile 1.3 %); at 2 and 4 c_water the air moved 31 and 73 mm, and real air
  (c_air_rule ideal_gas) moved 63 mm and left the water's pressure 9.6 % off."""
  sc, ph = cfg["scene"], cfg["physics"]
  if sc.get("air_top") is None:
    return
  if ph["c_air_rule"] != "ratio" or ph["c_air_ratio"] > AIR_TOP_MAX_RATIO:
    shown = (f"c_air_ratio = {ph['c_air_ratio']:g}" if ph["c_air_rule"] == "ratio"
             else f"c_air_rule = {ph['c_air_rule']!r}")
    raise ConfigError("scene.air_top", f"an air with a free surface needs c_air at most "
                      f"{AIR_TOP_MAX_RATIO:g} c_water (physics.c_air_ratio), not "
                      f"{shown}: its surface does not stay put in a stiffer air; use "
                      "configs/fragments/soft_air.toml, or leave scene.air_top unset")


AIR_SPACING_MIN_H = 1.25   # h over the air's spacing at least this (Wendland: h / dx >= 1.2)


def _check_air_spacing(cfg: dict) -> None:
  """A coarser air lattice (``scene.air_spacing`` > 1) needs air, and enough air
  neighbours within the one h of both phases: h / (air_spacing dp) >= AIR_SPACING_MIN_H
  (at the default h = 2 dp, air_spacing at most 1.6)."""
  sc = cfg["scene"]
  spacing = sc["air_spacing"]
  if spacing == 1.0:
    return
  if not sc["air"]:
    raise ConfigError("scene.air_spacing", "sets the air's lattice: it needs scene.air = true")
  top = sc["h_factor"] / AIR_SPACING_MIN_H
  if spacing > top * (1 + 1e-9):
    raise ConfigError("scene.air_spacing", f"{spacing:g} leaves h = {sc['h_factor']:g} dp "
                      f"under {AIR_SPACING_MIN_H:g} air spacings: at most {top:g} with "
                      f"scene.h_factor = {sc['h_factor']:g}")


DEFAULT_C_AIR_RULE = choices.C_AIR_RULES[0]
DEFAULT_SKIN = {True: 0.1, False: 0.3}   # x h, two-phase / single-phase: docs/performance.md
# time.cfl by time.scheme: each about half the smallest that failed on the Zhou scenes
# (docs/stability.md, "Where each method fails")
DEFAULT_CFL = {"verlet": 0.2, "symplectic": 0.2, "kick_drift": 0.4}


def resolve_defaults(cfg: dict) -> None:
  """The defaults that follow from other keys, resolved in one place (in cfg):
  scene.gravity (0, -9.81) or (0, 0, -9.81) by scene.dim; physics.c_air_rule (below);
  physics.visc_alpha_air = physics.visc_alpha; time.cfl by time.scheme (DEFAULT_CFL);
  a 3-D level gauge's y mid-tank; numerics.skin by whether the scene has
  air (DEFAULT_SKIN: two-phase steps are about 6x shorter, so a thin skin rebuilds as
  rarely as a thick one single-phase; measured whole runs: two-phase dp 0.04 63.5 s at
  0.1 h against 85.1 s at 0.3 h, single-phase dp 0.03 13.5 s at 0.1 h against 7.8 s at
  0.3 h). physics.u_max stays None when unset: the rule 2 sqrt(g L) is evaluated by
  params.make_physics in the run's precision. A resolved config resolves to itself."""
  sc, ph, nu = cfg["scene"], cfg["physics"], cfg["numerics"]
  if sc["gravity"] is None:
    sc["gravity"] = [0.0] * (sc["dim"] - 1) + [-9.81]
  _resolve_air_rule(ph)
  if ph["visc_alpha_air"] is None:
    ph["visc_alpha_air"] = ph["visc_alpha"]
  if nu["skin"] is None:
    nu["skin"] = DEFAULT_SKIN[sc["air"]]
  if sc["dim"] == 3:
    for p in cfg["probes"]["level"]:
      if p["y"] is None:
        p["y"] = sc["tank"][1] / 2.0
  if cfg["time"]["cfl"] is None:
    cfg["time"]["cfl"] = DEFAULT_CFL[cfg["time"]["scheme"]]


def _resolve_air_rule(ph: dict) -> None:
  """physics.c_air_rule resolved once: "ratio" when only c_air_ratio is given, else the
  default; a ratio without the ratio rule (or the rule without a ratio) is refused."""
  rule, ratio = ph["c_air_rule"], ph["c_air_ratio"]
  if rule is None:
    rule = "ratio" if ratio is not None else DEFAULT_C_AIR_RULE
  if rule == "ratio" and ratio is None:
    raise ConfigError("physics.c_air_ratio", "c_air_rule = 'ratio' needs c_air_ratio "
                      "(c_air / c_water, for example 8)")
  if rule != "ratio" and ratio is not None:
    raise ConfigError("physics.c_air_ratio", f"applies only with c_air_rule = 'ratio' "
                      f"(c_air_rule is {rule!r}): remove one of the two")
  ph["c_air_rule"] = rule


FACE_TOLERANCE = 1e-9     # of the tank's largest size (at least 1 m): a coordinate this
                          # near a face of the tank lies on it


def face_tolerance(tank) -> float:
  """How near [m] a coordinate must be to a face of ``tank`` to lie on it (the one
  tolerance of the config's checks and the probes' placing)."""
  return FACE_TOLERANCE * max(max(float(t) for t in tank), 1.0)


def faces_of(point, tank) -> list[tuple[int, float]]:
  """The faces of the tank [0, tank] that ``point`` lies on (within ``face_tolerance``),
  as (axis, side) with side 0.0 or the tank's size along that axis."""
  eps = face_tolerance(tank)
  return [(i, side) for i, v in enumerate(point) for side in (0.0, float(tank[i]))
          if abs(v - side) <= eps]


FORCE_PATCH_MAX_POINTS = 10**6   # a force probe's samples (probes.patch_points)


def _check_force_patch(p: dict, tank, dim: int, eps: float, lid: bool, dp: float) -> None:
  """A force probe's patch lies on one face of the tank (the top only under a lid),
  inside it, is not empty, and its spacing samples it at most FORCE_PATCH_MAX_POINTS
  times."""
  key = f"probes.force[{p['name']}]"
  for end in ("start", "end"):
    _check_vector(f"{key}.{end}", p[end], dim)
    for i, v in enumerate(p[end]):
      if v < -eps or v > tank[i] + eps:
        raise ConfigError(f"{key}.{end}",
                          f"component {i} = {v:g} m is outside the tank [0, {tank[i]:g}] m")
  faces = sorted(i for i, _ in set(faces_of(p["start"], tank)) & set(faces_of(p["end"], tank)))
  if not faces:
    raise ConfigError(key, "start and end must lie on one face of the tank (one coordinate "
                           "equal to 0 or the tank's size in both; got "
                           f"{list(p['start'])} and {list(p['end'])})")
  if not lid and faces == [dim - 1] and abs(p["start"][-1] - tank[-1]) <= eps:
    raise ConfigError(key, "lies on the tank's top, which has no wall with scene.lid = "
                           "false: put it on a wall, or set scene.lid = true")
  if any(abs(p["end"][i] - p["start"][i]) <= eps for i in range(dim) if i != faces[0]):
    raise ConfigError(key, "the patch is empty: start and end must differ along every axis "
                           "of the face")
  spacing = p["spacing"] or dp / 2.0
  points = math.prod(math.ceil(abs(p["end"][i] - p["start"][i]) / spacing - 1e-9)
                     for i in range(dim) if i != faces[0])
  if points > FORCE_PATCH_MAX_POINTS:
    raise ConfigError(f"{key}.spacing", f"{spacing:g} m samples the patch at {points:.3g} "
                      f"points, more than {FORCE_PATCH_MAX_POINTS:.0e}: make it larger (the "
                      "default, dp / 2, reads the wall particles' pressure at their own "
                      "spacing)")


def _check_sensor_face(p: dict, tank, eps: float) -> None:
  """A pressure probe with a face (diameter > 0) sits on one wall of the tank, and its
  face lies on that wall."""
  key = f"probes.pressure[{p['name']}].diameter"
  axes = [i for i, _ in faces_of(p["point"], tank)]
  if len(axes) != 1:
    where = "on no wall" if not axes else "on a corner of the tank"
    raise ConfigError(key, f"a sensor face needs its point on one wall of the tank (one "
                           f"coordinate 0 or the tank's size); {list(p['point'])} is "
                           f"{where}: move the point, or set diameter = 0 for a point")
  r = p["diameter"] / 2
  for i, v in enumerate(p["point"]):
    if i != axes[0] and (v - r < -eps or v + r > tank[i] + eps):
      raise ConfigError(key, f"the face of {p['diameter']:g} m at {list(p['point'])} reaches "
                             f"past the wall's edge along axis {i} (the tank spans "
                             f"[0, {tank[i]:g}] m): make it smaller or move the point")


def _check_point_in_tank(key: str, point, tank, dim: int, eps: float) -> None:
  _check_vector(key, point, dim)
  for i, v in enumerate(point):
    if v < -eps or v > tank[i] + eps:
      raise ConfigError(key, f"component {i} = {v:g} m is outside the tank [0, {tank[i]:g}] m")


def velocity_columns(name: str, dim: int) -> list[str]:
  """The probes.csv columns of velocity gauge ``name``: one a component."""
  return [f"{name}_vel{c}" for c in "xyz"[:dim]]


def _check_vector(key: str, vec, dim: int):
  if len(vec) != dim:
    raise ConfigError(key, f"must have {dim} components (scene.dim = {dim}), got {len(vec)}")


def _check_geometry(cfg: dict) -> None:
  sc = cfg["scene"]
  dim, dp = sc["dim"], sc["dp"]
  _check_vector("scene.tank", sc["tank"], dim)
  if sc["gravity"] is not None:
    _check_vector("scene.gravity", sc["gravity"], dim)
  tank = sc["tank"]
  for i, t in enumerate(tank):
    if t < 3 * dp * (1.0 - 1e-9):      # 0.3 m at dp 0.1 is 3 dp, whatever 3 * 0.1 rounds to
      raise ConfigError(f"scene.tank[{i}]", f"must be at least 3 dp = {3 * dp:g} m, got {t:g}")
  if not sc["water"]:
    raise ConfigError("scene.water", "needs at least one water block")
  top = sc.get("air_top")
  if top is not None:
    if not sc["air"]:
      raise ConfigError("scene.air_top", "sets how high the air fills the tank: it needs "
                                         "scene.air = true")
    if top > tank[-1] * (1 + 1e-9):
      raise ConfigError("scene.air_top", f"{top:g} m is above the tank's top "
                                         f"({tank[-1]:g} m): leave it unset to fill the tank")
    if top < 2 * dp:
      raise ConfigError("scene.air_top", f"{top:g} m holds less than two layers of air at "
                                         f"dp = {dp:g} m")
  eps = face_tolerance(tank)
  for b, block in enumerate(sc["water"]):
    key = f"scene.water[{b}]"
    _check_vector(f"{key}.origin", block["origin"], dim)
    _check_vector(f"{key}.size", block["size"], dim)
    for i in range(dim):
      o, s = block["origin"][i], block["size"][i]
      if s < dp:
        raise ConfigError(f"{key}.size[{i}]",
                          f"{s:g} m is thinner than dp = {dp:g} m: the block holds no particle")
      if o < -eps or o + s > tank[i] + eps:
        raise ConfigError(key, f"lies outside the tank: axis {i} spans [{o:g}, {o + s:g}] m, "
                               f"the tank [0, {tank[i]:g}] m")
  for kind in ("pressure", "velocity", "maxz"):
    for p in cfg["probes"][kind]:
      _check_point_in_tank(f"probes.{kind}[{p['name']}].point", p["point"], tank, dim, eps)
  for p in cfg["probes"]["pressure"]:
    if p["diameter"] > 0:
      _check_sensor_face(p, tank, eps)
  for p in cfg["probes"]["level"]:
    if not -eps <= p["x"] <= tank[0] + eps:
      raise ConfigError(f"probes.level[{p['name']}].x",
                        f"{p['x']:g} m is outside the tank [0, {tank[0]:g}] m")
    if p["y"] is not None and dim == 2:
      raise ConfigError(f"probes.level[{p['name']}].y", "is a 3-D gauge's lateral "
                        "position: a 2-D gauge is the vertical line at x; remove it")
    if p["y"] is not None and not -eps <= p["y"] <= tank[1] + eps:
      raise ConfigError(f"probes.level[{p['name']}].y",
                        f"{p['y']:g} m is outside the tank [0, {tank[1]:g}] m")
  for p in cfg["probes"]["force"]:
    _check_force_patch(p, tank, dim, eps, sc["lid"], dp)
  names = [p["name"] for kind in ("pressure", "level", "maxz", "front", "force", "velocity")
           for p in cfg["probes"][kind]]
  names += [c for p in cfg["probes"]["velocity"] for c in velocity_columns(p["name"], dim)]
  for name in names:
    if names.count(name) > 1:
      raise ConfigError("probes", f"probe name {name!r} is used twice")
    if name == "t" or not name.replace("_", "").replace("-", "").isalnum():
      raise ConfigError("probes", f"probe name {name!r} must be letters, digits, _ or - (not 't')")
  for name in ("water_band", "air_band"):
    band = cfg["health"][name]
    if len(band) != 2 or not 0 < band[0] < 1 < band[1]:
      raise ConfigError(f"health.{name}", f"must be [lo, hi] with 0 < lo < 1 < hi, got {band}")
  out = cfg["output"]
  ratio = out["snapshot_every"] / out["every"]
  if not math.isfinite(ratio) or ratio > 1e9:
    raise ConfigError("output.every", f"{out['every']:g} s is too small beside "
                                      f"output.snapshot_every = {out['snapshot_every']:g} s")
  if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
    raise ConfigError("output.snapshot_every",
                      f"must be a whole multiple of output.every = {out['every']:g} s")
  n = estimate_particles(cfg)
  if n > cfg["numerics"]["max_particles"]:
    raise _too_large(cfg, n, None)


def check_memory(cfg: dict, available: int | None = None) -> None:
  """Refuses (ConfigError on scene.dp) a validated scene whose particles would take more
  than 80 % of this machine's available memory (``available`` bytes; default: what the
  machine has now). The command lines call it before building a scene; ``validate``
  does not, so that a config validates the same on every machine. cfg: a validated
  config dict or a spec.RunSpec."""
  cfg = _as_dict(cfg)
  avail = _available_memory() if available is None else available
  n = estimate_particles(cfg)
  if avail and float(min(n, 10**30)) * BYTES_PER_PARTICLE > 0.8 * avail:
    raise _too_large(cfg, n, avail)


def _too_large(cfg: dict, n: int, avail: int | None) -> ConfigError:
  mem = float(min(n, 10**30)) * BYTES_PER_PARTICLE
  shown = f"{n:,}" if n < 10**30 else "more than 10^30"
  gib = f"{mem / 2**30:.1f}" if mem < 1e15 else f"{mem / 2**30:.2g}"
  limit = (f"this machine can hold ({avail / 2**30:.1f} GiB available)" if avail is not None
           else f"numerics.max_particles = {cfg['numerics']['max_particles']:,} allows")
  return ConfigError("scene.dp", f"dp = {cfg['scene']['dp']:g} m gives about {shown} "
                                 f"particles (about {gib} GiB), more than {limit}: "
                                 "raise dp")


def _as_dict(cfg) -> dict:
  """A validated config dict, also of a spec.RunSpec (which this module cannot import)."""
  return cfg.to_config() if hasattr(cfg, "to_config") else cfg


def estimate_particles(cfg) -> int:
  """Particles in the scene (fluid lattice plus wall layers), computed without
  allocating; cfg a validated config dict or a spec.RunSpec."""
  sc = _as_dict(cfg)["scene"]
  dp, layers = sc["dp"], sc["boundary_layers"]
  inner = 1
  outer = 1
  for t in sc["tank"]:
    ratio = t / dp
    if not math.isfinite(ratio) or ratio > 1e12:
      return 10**30          # beyond any machine: refused with its estimate
    k = max(int(round(ratio)), 1)
    inner *= k
    outer *= k + 2 * layers
  water = sum(math.prod(max(int(round(min(s / dp, 1e12))), 1) for s in block["size"])
              for block in sc["water"])
  fluid = min(inner, water)
  if sc["air"]:
    fluid = inner
    top = sc.get("air_top")
    if top is not None:                   # the lattice below the air's top, and the water above it
      rows = max(int(round(min(sc["tank"][-1] / dp, 1e12))), 1)
      above = sum(math.prod(max(int(round(s / dp)), 1) for s in block["size"][:-1])
                  * max(int(round((block["origin"][-1] + block["size"][-1]
                                   - max(block["origin"][-1], top)) / dp)), 0)
                  for block in sc["water"])
      fluid = min(inner, inner // rows * int(round(top / dp)) + above)
  return int(fluid + (outer - inner))


def _available_memory() -> int | None:
  try:
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_AVPHYS_PAGES")
  except (ValueError, OSError, AttributeError):
    return None


def parse_override(text: str) -> tuple[list[str], Any]:
  """'section.key=VALUE' -> (['section', 'key'], value), VALUE read as a TOML value."""
  if "=" not in text:
    raise ConfigError(text, "an override must read KEY=VALUE, e.g. scene.dp=0.03")
  key, value = text.split("=", 1)
  path = key.strip().split(".")
  if len(path) < 2 or not all(path):
    raise ConfigError(key, "an override key must be section.key, e.g. scene.dp")
  try:
    parsed = tomllib.loads(f"v = {value.strip()}")["v"]
  except RecursionError:
    raise ConfigError(key, "the override value is nested too deeply") from None
  except tomllib.TOMLDecodeError:
    parsed = value.strip()  # a bare word is a string: --set numerics.precision=float64
  return path, parsed


def apply_overrides(raw: dict, overrides) -> dict:
  try:
    raw = copy.deepcopy(raw)
  except RecursionError:
    raise ConfigError("", "the scene is nested too deeply") from None
  for text in overrides or ():
    path, value = parse_override(text)
    node = raw
    for part in path[:-1]:
      node = node.setdefault(part, {})
      if not isinstance(node, dict):
        raise ConfigError(".".join(path), f"'{part}' is not a table")
    node[path[-1]] = value
  return raw


def read_toml(path, what: str = "scene file") -> dict:
  """The TOML file ``path`` as a dict; raises ConfigError naming it as ``what``."""
  path = os.fspath(path)
  if not os.path.exists(path):
    raise ConfigError("", f"{what} not found: {path}")
  if os.path.isdir(path):
    raise ConfigError("", f"{what} is a directory: {path}")
  try:
    with open(path, "rb") as f:
      return tomllib.load(f)
  except tomllib.TOMLDecodeError as err:
    raise ConfigError("", f"{path} is not valid TOML: {err}") from None
  except (OSError, UnicodeDecodeError) as err:
    raise ConfigError("", f"cannot read {path}: {err}") from None
  except RecursionError:
    raise ConfigError("", f"{path} is nested too deeply") from None


MAX_TABLE_DEPTH = 8        # a fragment's tables: the scene's keys lie two or three deep


def merge_fragment(raw: dict, fragment: dict, source: str = "fragment") -> dict:
  """The scene with a TOML fragment's keys laid over it, table by table (a fragment such
  as calibrate's ``calibrated.toml``, ``[physics] gas_alpha = ...``)."""
  out = copy.deepcopy(raw)

  def lay(node, frag, prefix):
    if prefix.count(".") > MAX_TABLE_DEPTH:        # no scene key lies that deep
      raise ConfigError(prefix.split(".")[0], f"{source}: tables nested more than "
                        f"{MAX_TABLE_DEPTH} deep ({prefix[:60]}...): no scene key lies "
                        "that deep")
    for key, value in frag.items():
      if isinstance(value, dict):
        if key in node and not isinstance(node[key], dict):
          raise ConfigError(prefix + key, f"{source}: '{key}' is a table there, not in the scene")
        lay(node.setdefault(key, {}), value, prefix + key + ".")
      elif isinstance(node.get(key), dict):
        raise ConfigError(prefix + key, f"{source}: '{key}' is a table in the scene, "
                          f"not a value")
      else:
        node[key] = copy.deepcopy(value)

  lay(out, fragment, "")
  return out


def read_scene(path, overrides=(), fragments=()) -> dict:
  """Reads a scene file and lays the fragment files over it, then the overrides: the
  scene as given, not yet validated; raises ConfigError."""
  raw = read_toml(path)
  for frag in fragments or ():
    raw = merge_fragment(raw, read_toml(frag, "fragment file"), os.fspath(frag))
  return apply_overrides(raw, overrides)


def load_scene(path, overrides=(), fragments=()) -> dict:
  """``read_scene``, validated; raises ConfigError."""
  return validate(read_scene(path, overrides, fragments))


def stored(raw: dict) -> dict:
  """A config that a run stored (DIR/config.toml, a checkpoint's), as the code that wrote
  it ran it: ``to_toml`` writes every resolved key, so a key missing there predates the
  key, and the run had the value it implied then, not today's default. Returns the raw
  dict completed with those values (validate it as any other)."""
  out = copy.deepcopy(raw)
  ph = out.get("physics")
  if isinstance(ph, dict) and "c_air_rule" not in ph and ph.get("c_air_ratio") is None:
    ph["c_air_rule"] = "equal_b"     # the only air before c_air_rule (2026-12-17)
  sc, pr = out.get("scene"), out.get("probes")
  if isinstance(sc, dict) and sc.get("dim") == 3 and isinstance(pr, dict):
    for p in pr.get("level", []) if isinstance(pr.get("level"), list) else []:
      if isinstance(p, dict) and "y" not in p:
        p["y"] = 0.0                 # a 3-D gauge stood at y = 0 before level.y (2026-12-25)
  return out


def load_stored(path, overrides=()) -> dict:
  """``load_scene`` for a run directory's config.toml (see ``stored``)."""
  return validate(apply_overrides(stored(read_toml(path)), overrides))


def to_toml(cfg: dict) -> str:
  """The resolved scene as TOML text (what config.toml holds)."""
  lines = []

  def fmt(v):
    if isinstance(v, bool):
      return "true" if v else "false"
    if isinstance(v, str):
      return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, float):
      return repr(v)
    if isinstance(v, list):
      return "[" + ", ".join(fmt(x) for x in v) + "]"
    return str(v)

  for section, table in cfg.items():
    scalars = {k: v for k, v in table.items()
               if not (isinstance(v, list) and v and isinstance(v[0], dict))}
    lists = {k: v for k, v in table.items() if k not in scalars}
    lines.append(f"[{section}]")
    for k, v in scalars.items():
      if v is None or (isinstance(v, list) and not v and SCHEMA[section][k].kind == "table_list"):
        continue
      lines.append(f"{k} = {fmt(v)}")
    lines.append("")
    for k, items in lists.items():
      for item in items:
        lines.append(f"[[{section}.{k}]]")
        lines += [f"{ik} = {fmt(iv)}" for ik, iv in item.items() if iv is not None]
        lines.append("")
  return "\n".join(lines)


def schema_markdown() -> str:
  """docs/configuration.md's key tables, generated from SCHEMA (a test keeps them equal)."""
  def rng(k: Key) -> str:
    if k.choices:
      return " / ".join(str(c) for c in k.choices)
    if k.lo is None and k.hi is None:
      return ""
    lo = "" if k.lo is None else (f"> {k.lo:g}" if k.lo_open else f">= {k.lo:g}")
    hi = "" if k.hi is None else f"<= {k.hi:g}"
    return ", ".join(x for x in (lo, hi) if x)

  def default(k: Key) -> str:
    if k.required:
      return "required"
    if k.default is None:
      return "(see text)"
    if isinstance(k.default, bool):
      return "true" if k.default else "false"
    return f"`{k.default!r}`" if not isinstance(k.default, str) else f'`"{k.default}"`'

  lines = []
  for section, keys in SCHEMA.items():
    lines += [f"### [{section}]", "", "| key | type | default | range | meaning |",
              "|---|---|---|---|---|"]
    for name, k in keys.items():
      lines.append(f"| `{name}` | {k.kind} | {default(k)} | {rng(k)} | {k.doc} |")
      for iname, ik in (k.item or {}).items():
        lines.append(f"| `{name}[].{iname}` | {ik.kind} | {default(ik)} | {rng(ik)} | {ik.doc} |")
    lines.append("")
  return "\n".join(lines)
