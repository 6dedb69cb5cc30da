"""The run spec: a validated scene as frozen, typed dataclasses.

``config`` reads and checks a scene file against ``config.SCHEMA`` (types, ranges,
choices, geometry) and resolves every default once (``config.resolve_defaults``);
``of(cfg)`` turns the result into a ``RunSpec``, one frozen dataclass a section, whose
fields are the scene keys (their meaning, default and range: docs/configuration.md,
generated from the schema). Everything downstream of the files (scene building, probes,
the driver's settings, metrics, calibration, the run directory) reads the spec, never
the TOML dict:

    spec = of(load_scene("configs/zhou1999_two_phase.toml", ["scene.dp=0.04"]))
    spec.scene.dp, spec.physics.delta, spec.probes.pressure[0].point
    finer = spec.with_overrides(["scene.dp=0.02"])       # validated again

A spec is hashable (vectors are tuples) and compares by value. ``to_config`` gives back
the TOML-shaped dict (what config.toml holds, ``config.to_toml``); ``of`` of that dict is
the same spec. Fields that stay None: ``physics.u_max`` (None: the front speed of a dam
break from the water depth, 2 sqrt(g L), evaluated by ``params.make_physics`` in the
run's precision) and ``physics.c_air_ratio`` (set exactly when ``c_air_rule`` is
"ratio").
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
from typing import Optional

from sph2p_jax.io import config as config_mod

Vector = tuple[float, ...]


@dataclass(frozen=True)
class WaterBlock:
  origin: Vector               # lower-left corner [m]
  size: Vector                 # extent [m]


@dataclass(frozen=True)
class MovingBlock:
  origin: Vector               # lower-left corner [m] at the start
  size: Vector                 # extent [m]
  velocity: Vector | None      # [m/s] (motion "linear")
  start: float                 # [s]
  duration: float              # [s]
  motion: str                  # "linear" or "sinusoidal" (physics/motion.py)
  amplitude: Vector | None     # [m] (motion "sinusoidal")
  frequency: float | None      # [Hz] (motion "sinusoidal")
  phase: float                 # [rad] (motion "sinusoidal")


@dataclass(frozen=True)
class DampingZone:
  limitmin: Vector             # [m] where the damping starts
  limitmax: Vector             # [m] where it reaches redumax
  overlimit: float             # [m] past limitmax at redumax
  redumax: float               # [1/s]


@dataclass(frozen=True)
class SceneSpec:
  dim: int
  dp: float
  tank: Vector
  gravity: Vector
  air: bool
  lid: bool
  air_top: float | None
  air_spacing: float
  boundary_layers: int
  h_factor: float
  hydrostatic: bool
  water: tuple[WaterBlock, ...]
  moving: tuple[MovingBlock, ...]
  damping: tuple[DampingZone, ...]

  @property
  def up(self) -> int:
    """The vertical axis (the last)."""
    return self.dim - 1

  @property
  def water_depth(self) -> float:
    """The highest top of the water blocks [m] (L of the sound-speed rule, eq. 9)."""
    return max(b.origin[self.up] + b.size[self.up] for b in self.water)

  @property
  def air_height(self) -> float:
    """How high the air fills the tank [m]: ``air_top``, or the tank's height."""
    return self.tank[self.up] if self.air_top is None else self.air_top


@dataclass(frozen=True)
class WallsSpec:
  model: str
  slip: str
  confine: str


@dataclass(frozen=True)
class TimeSpec:
  t_end: float
  cfl: float
  scheme: str
  verlet_steps: int
  chunk: int


@dataclass(frozen=True)
class PhysicsSpec:
  delta: float
  gas_alpha: float
  visc_alpha: float
  visc_alpha_air: float
  visc_beta: float
  rho0: float
  rho0_air: float
  gamma: float
  gamma_air: float
  c_coef: float
  c_air_rule: str
  c_air_ratio: Optional[float]
  p_atm: float
  u_max: Optional[float]
  p_background: float
  pressure_form: str
  viscosity_form: str
  diffusion: str
  shifting: str
  shifting_coef: float


@dataclass(frozen=True)
class NumericsSpec:
  precision: str
  skin: float
  neighbour_format: str
  neighbour_method: str
  capacity_multiplier: float
  max_particles: int


@dataclass(frozen=True)
class PressureProbe:
  name: str
  point: Vector
  method: str
  clip_negative: bool
  diameter: float = 0.0


@dataclass(frozen=True)
class LevelProbe:
  name: str
  x: float
  y: float | None = None       # 3-D: the lateral position (config resolves it mid-tank)


@dataclass(frozen=True)
class MaxZProbe:
  name: str
  point: Vector
  height: float | None
  distlimit: float | None


@dataclass(frozen=True)
class FrontProbe:
  name: str
  min_particles: int


@dataclass(frozen=True)
class ForceProbe:
  name: str
  start: Vector
  end: Vector
  spacing: float | None
  clip_negative: bool


@dataclass(frozen=True)
class VelocityProbe:
  name: str
  point: Vector


@dataclass(frozen=True)
class ProbesSpec:
  pressure: tuple[PressureProbe, ...]
  level: tuple[LevelProbe, ...]
  maxz: tuple[MaxZProbe, ...]
  front: tuple[FrontProbe, ...]
  velocity: tuple[VelocityProbe, ...]
  force: tuple[ForceProbe, ...]


@dataclass(frozen=True)
class OutputSpec:
  every: float
  snapshot_every: float
  snapshots: bool
  checkpoint_every: float

  @property
  def snapshot_stride(self) -> int:
    """Probe rows between snapshots (snapshot_every is a whole multiple of every)."""
    return max(int(round(self.snapshot_every / self.every)), 1)


@dataclass(frozen=True)
class HealthSpec:
  water_band: Vector
  air_band: Vector
  dt_floor: float
  exclude: bool
  exclude_max: float


# section -> its class, and table-list key -> its item class, in the schema's order
SECTIONS = {"scene": SceneSpec, "walls": WallsSpec, "time": TimeSpec,
            "physics": PhysicsSpec, "numerics": NumericsSpec, "probes": ProbesSpec,
            "output": OutputSpec, "health": HealthSpec}
ITEMS = {("scene", "water"): WaterBlock, ("scene", "moving"): MovingBlock,
         ("scene", "damping"): DampingZone,
         ("probes", "pressure"): PressureProbe, ("probes", "level"): LevelProbe,
         ("probes", "maxz"): MaxZProbe, ("probes", "front"): FrontProbe,
         ("probes", "velocity"): VelocityProbe, ("probes", "force"): ForceProbe}


@dataclass(frozen=True)
class RunSpec:
  """A validated scene, every default resolved: one field a section of the scene file.
  ``source`` is the scene as ``of`` was given it, kept for ``with_overrides``; it takes
  no part in comparing or hashing specs. (From ``load`` or a raw dict it is the scene
  as written; from a validated dict, such as ``config.load_scene``'s, its filled-in
  defaults count as given.)"""
  scene: SceneSpec
  walls: WallsSpec
  time: TimeSpec
  physics: PhysicsSpec
  numerics: NumericsSpec
  probes: ProbesSpec
  output: OutputSpec
  health: HealthSpec
  source: dict = dataclasses.field(default=None, compare=False, hash=False, repr=False)

  def to_config(self) -> dict:
    """The TOML-shaped dict of this spec (lists for vectors, lists of tables)."""
    return {name: _to_plain(getattr(self, name)) for name in SECTIONS}

  def to_toml(self) -> str:
    """What a run directory's config.toml holds (every key, resolved)."""
    return config_mod.to_toml(self.to_config())

  def with_overrides(self, overrides) -> "RunSpec":
    """This spec with ``--set``-style overrides (``["scene.dp=0.02", ...]``), validated.
    They are laid over the scene as it was given, so the defaults that follow other
    keys follow the new values (``physics.visc_alpha=0.05`` moves an unset
    visc_alpha_air with it; ``scene.air=false`` the skin)."""
    base = self.source if self.source is not None else self.to_config()
    return of(config_mod.apply_overrides(base, overrides))


def _to_plain(value):
  if dataclasses.is_dataclass(value):
    return {f.name: _to_plain(getattr(value, f.name)) for f in dataclasses.fields(value)}
  if isinstance(value, tuple):
    return [_to_plain(v) for v in value]
  return value


def _frozen(section: str, key: str, value):
  item = ITEMS.get((section, key))
  if item is not None:
    return tuple(item(**{k: _frozen(section, k, v) for k, v in table.items()})
                 for table in value)
  if isinstance(value, list):
    return tuple(value)
  return value


def _section(name: str, table: dict):
  return SECTIONS[name](**{k: _frozen(name, k, v) for k, v in table.items()})


def of(cfg) -> RunSpec:
  """The RunSpec of a scene: a RunSpec is returned as it is; a dict (raw, or validated
  by ``config.validate``, which leaves a validated one as it is) is validated and
  frozen. Raises config.ConfigError."""
  if isinstance(cfg, RunSpec):
    return cfg
  valid = config_mod.validate(cfg)
  return RunSpec(**{name: _section(name, valid[name]) for name in SECTIONS},
                 source=copy.deepcopy(cfg))


def load(path, overrides=(), fragments=()) -> RunSpec:
  """``config.load_scene`` as a spec (kept as written, for ``with_overrides``)."""
  return of(config_mod.read_scene(path, overrides, fragments))


def load_stored(path, overrides=()) -> RunSpec:
  """``config.load_stored`` (a run directory's config.toml) as a spec."""
  return of(config_mod.load_stored(path, overrides))
