"""The physical and numerical parameters of a run, as a pytree.

Differentiable coefficients (``delta``, ``gas_alpha``, ``visc_alpha``, ...) are leaves,
so ``jax.grad`` reaches them; choices that change the compiled program (dimension, whether
the scene has air, the pressure-term form, ``verlet_steps``, h) are static fields.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sph2p_jax.physics import choices, eos, shifting as shifting_mod, walls
from sph2p_jax.io import config

PRESSURE_FORMS = choices.PRESSURE_FORMS
DIFFUSION_FORMS = choices.DIFFUSION_FORMS


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Physics:
  """Parameters of the right-hand side and the integrator.

  Leaves (floats, [] unless noted):
    gravity [d] m/s^2; rho0_water, rho0_air kg/m^3; gamma_water, gamma_air; B, B_air Pa
    (eq. 10 per phase: equal under the paper's rule, see make_physics); c0_water, c0_air m/s;
    p_background Pa; delta (delta-SPH, eq. 4); gas_alpha (eq. 6/11, dimensionless);
    visc_alpha, visc_beta (Monaghan viscosity, eq. 7-8); visc_alpha_air (alpha between
    air particles, as DualSPHysics LiquidGas gives each phase its own); cfl (eq. 14);
    shifting_coef (A of the particle shift, shifting.py).
  Static:
    dim; h m; two_phase (False: no gas term is compiled); pressure_form
    ("interface": (p_a + p_b)/(rho_a rho_b), "printed": p_a/rho_a^2 + p_b/rho_b^2);
    verlet_steps (an Euler step every so many steps, eq. 13); diffusion ("molteni": the
    paper's eq. 4; "fourtakas": eq. 4 without its hydrostatic part, DualSPHysics' default;
    "antuono": without its linear part, continuity.py);
    wall_model ("mirror", "adami", "mdbc" or "dbc") and wall_slip ("no_slip" or
    "free_slip"), see walls.py; wall_faces (mdbc: the tank's inner sizes as built [d] m,
    +inf above an open top: the faces the ghost nodes mirror across, walls.ghost_nodes);
    dp (the particle spacing, m: the scale of mdbc's condition number);
    shifting ("none", "air" or "all": which fluid particles shift, shifting.py);
    viscosity_form ("monaghan": approaching pairs only; "all_pairs": every pair, the
    viscous term of delta-SPH; momentum.py); scheme ("verlet": eq. 12-13; "symplectic":
    DualSPHysics' Symplectic predictor-corrector; "kick_drift": the velocity kicked,
    then density and positions from the kick; integrator.py); confine ("none", "air"
    or "all": which fluid particles are kept inside confine_lo / confine_hi [d] m, the
    tank's inner faces moved dp / 2 inwards, +inf above an open top; walls.confine).
  """
  gravity: jax.Array
  rho0_water: jax.Array
  rho0_air: jax.Array
  gamma_water: jax.Array
  gamma_air: jax.Array
  B: jax.Array
  B_air: jax.Array
  c0_water: jax.Array
  c0_air: jax.Array
  p_background: jax.Array
  delta: jax.Array
  gas_alpha: jax.Array
  visc_alpha: jax.Array
  visc_alpha_air: jax.Array
  visc_beta: jax.Array
  cfl: jax.Array
  shifting_coef: jax.Array = 2.0
  dim: int = dataclasses.field(metadata=dict(static=True), default=2)
  h: float = dataclasses.field(metadata=dict(static=True), default=0.025)
  two_phase: bool = dataclasses.field(metadata=dict(static=True), default=False)
  pressure_form: str = dataclasses.field(metadata=dict(static=True), default="interface")
  verlet_steps: int = dataclasses.field(metadata=dict(static=True), default=40)
  diffusion: str = dataclasses.field(metadata=dict(static=True), default="fourtakas")
  wall_model: str = dataclasses.field(metadata=dict(static=True), default="mirror")
  wall_slip: str = dataclasses.field(metadata=dict(static=True), default="free_slip")
  shifting: str = dataclasses.field(metadata=dict(static=True), default="none")
  viscosity_form: str = dataclasses.field(metadata=dict(static=True), default="all_pairs")
  scheme: str = dataclasses.field(metadata=dict(static=True), default="verlet")
  confine: str = dataclasses.field(metadata=dict(static=True), default="none")
  confine_lo: tuple = dataclasses.field(metadata=dict(static=True), default=())
  confine_hi: tuple = dataclasses.field(metadata=dict(static=True), default=())
  wall_faces: tuple = dataclasses.field(metadata=dict(static=True), default=())
  dp: float = dataclasses.field(metadata=dict(static=True), default=0.0)
  # scene.moving: one motion.WallMotion per block of wall particles [first, end) that
  # moves over [start, stop) s, linearly or sinusoidally (scene.build, physics/motion.py)
  moving: tuple = dataclasses.field(metadata=dict(static=True), default=())
  # scene.damping: ((limitmin [d], limitmax [d], overlimit, redumax), ...) (damping.py)
  damping: tuple = dataclasses.field(metadata=dict(static=True), default=())

  def replace(self, **changes) -> "Physics":
    return dataclasses.replace(self, **changes)

  @property
  def eta2(self) -> float:
    """eta^2 = 0.01 h^2 (eq. 4, 8) [m^2]."""
    return 0.01 * self.h**2

  @property
  def cohesion_pressure(self):
    """p_coh of eq. 11 [Pa]; zero when gas_alpha = 0."""
    return eos.cohesion_pressure(self.gas_alpha, self.rho0_water,
                                 jnp.linalg.norm(self.gravity), self.h)


def _default(section: str, key: str):
  """A scene key's documented default (config.SCHEMA): the one place defaults live."""
  return config.SCHEMA[section][key].default


def make_physics(*, dim: int, dp: float, gravity, water_depth: float,
                 two_phase: bool, h_factor: float = _default("scene", "h_factor"),
                 u_max: float | None = _default("physics", "u_max"),
                 c_coef: float = _default("physics", "c_coef"),
                 rho0_water: float = _default("physics", "rho0"),
                 rho0_air: float = _default("physics", "rho0_air"),
                 gamma_water: float = _default("physics", "gamma"),
                 gamma_air: float = _default("physics", "gamma_air"),
                 p_background: float = _default("physics", "p_background"),
                 delta: float = _default("physics", "delta"),
                 gas_alpha: float = _default("physics", "gas_alpha"),
                 visc_alpha: float = _default("physics", "visc_alpha"),
                 visc_beta: float = _default("physics", "visc_beta"),
                 visc_alpha_air: float | None = _default("physics", "visc_alpha_air"),
                 c_air_ratio: float | None = _default("physics", "c_air_ratio"),
                 c_air_rule: str | None = _default("physics", "c_air_rule"),
                 p_atm: float = _default("physics", "p_atm"),
                 cfl: float | None = _default("time", "cfl"),
                 pressure_form: str = _default("physics", "pressure_form"),
                 verlet_steps: int = _default("time", "verlet_steps"),
                 diffusion: str = _default("physics", "diffusion"),
                 wall_model: str = _default("walls", "model"),
                 wall_slip: str = _default("walls", "slip"),
                 shifting: str = _default("physics", "shifting"),
                 shifting_coef: float = _default("physics", "shifting_coef"),
                 viscosity_form: str = _default("physics", "viscosity_form"),
                 scheme: str = _default("time", "scheme"),
                 confine: str | None = None,
                 tank=None, lid: bool = _default("scene", "lid"),
                 dtype=jnp.float32) -> Physics:
  """Resolves the rules (h = h_factor dp, c_l, c_g by c_air_rule) into a Physics.

  Every keyword's default is the scene key's (``config.SCHEMA``, docs/configuration.md):
  a Physics made here without a keyword is the physics a scene gets without that key
  (until 2026-12-17, sixth session, h_factor, visc_alpha, viscosity_form and wall_model
  had defaults of their own here: 1.5, 0.1, all_pairs, mirror).

  c_air_rule (the air's sound speed, hence its stiffness B_air = rho0_air c_air^2 /
  gamma_air; docs/model.md, measured in docs/validation.md):
    "equal_b"    the paper's rule, B_air = B_water (eq. 10-11): c_air = 12.45 c_water at
                 the default constants, so the air stiffens with the water's artificial
                 sound speed (604 m/s, 3.3 times real air's stiffness at c_water = 20 sqrt(gL));
    "ideal_gas"  real air: B_air = p_atm, c_air = sqrt(gamma_air p_atm / rho0_air)
                 (331.6 m/s at the defaults), whatever the water's sound speed;
    "ratio"      c_air = c_air_ratio c_water (DualSPHysics LiquidGas' example uses 8;
                 SPHinXsys and TrixiParticles 1).
  None: "ratio" when c_air_ratio is given, else the default "ideal_gas" (the first of
  choices.C_AIR_RULES, as config.validate resolves it for scenes; "equal_b" until
  2026-12-17).

  confine None is the scene key's default ("air") where ``tank`` is given and "none"
  without one (a Physics for a right-hand side alone, with no tank to bound). confine
  "all", "air" in a two-phase scene (in a single-phase one it bounds nothing: the
  Physics of "none"), and wall_model "mdbc", need ``tank``, the inner tank as built [d] m
  (scene.built_tank), and ``lid`` (an open top bounds nothing upwards)."""
  if pressure_form not in PRESSURE_FORMS:
    raise ValueError(f"pressure_form must be one of {PRESSURE_FORMS}, got {pressure_form!r}")
  if diffusion not in DIFFUSION_FORMS:
    raise ValueError(f"diffusion must be one of {DIFFUSION_FORMS}, got {diffusion!r}")
  if viscosity_form not in choices.VISCOSITY_FORMS:
    raise ValueError(f"viscosity_form must be one of {choices.VISCOSITY_FORMS}, "
                     f"got {viscosity_form!r}")
  if scheme not in choices.TIME_SCHEMES:
    raise ValueError(f"scheme must be one of {choices.TIME_SCHEMES}, got {scheme!r}")
  if cfl is None:                    # the scheme's own, as config.resolve_defaults sets it
    cfl = config.DEFAULT_CFL[scheme]
  if wall_model not in walls.MODELS:
    raise ValueError(f"wall_model must be one of {walls.MODELS}, got {wall_model!r}")
  if wall_slip not in walls.SLIPS:
    raise ValueError(f"wall_slip must be one of {walls.SLIPS}, got {wall_slip!r}")
  if shifting not in shifting_mod.MODES:
    raise ValueError(f"shifting must be one of {shifting_mod.MODES}, got {shifting!r}")
  if confine is None:                # the scene key's default where there is a tank to bound
    confine = _default("walls", "confine") if tank is not None else "none"
  if confine not in walls.CONFINE:
    raise ValueError(f"confine must be one of {walls.CONFINE}, got {confine!r}")
  if confine == "air" and not two_phase:
    confine = "none"                 # no air to bound: the physics of confine = "none"
  bounds = walls.confine_bounds(tank, dp, lid, dim) if confine != "none" else ((), ())
  if wall_model == "mdbc" and two_phase:
    raise ValueError(walls.MDBC_SINGLE_PHASE)
  faces = walls.wall_faces(tank, lid, dim) if wall_model == "mdbc" else ()
  if dim not in shifting_mod.FREE_SURFACE_DIV_R:
    raise ValueError(f"dim must be 2 or 3, got {dim}")
  if dp <= 0 or h_factor <= 0:
    raise ValueError("dp and h_factor must be positive")
  gravity = jnp.asarray(gravity, dtype)
  g = float(jnp.linalg.norm(gravity))
  if u_max is None:          # the front speed of a dam break from depth L (Ritter)
    u_max = eos.dam_break_front_speed(g, water_depth)
  c_w = eos.water_sound_speed(g, water_depth, u_max, c_coef)
  if c_w <= 0.0:
    raise ValueError("the water sound speed is zero (no gravity and u_max = 0): "
                     "set physics.u_max to the largest expected speed")
  if c_air_rule is None:
    c_air_rule = choices.C_AIR_RULES[0] if c_air_ratio is None else "ratio"
  if c_air_rule not in choices.C_AIR_RULES:
    raise ValueError(f"c_air_rule must be one of {choices.C_AIR_RULES}, got {c_air_rule!r}")
  if (c_air_rule == "ratio") != (c_air_ratio is not None):
    raise ValueError(f"c_air_ratio is given exactly when c_air_rule is 'ratio' "
                     f"(c_air_rule {c_air_rule!r}, c_air_ratio {c_air_ratio})")
  if c_air_rule == "equal_b":     # the paper's rule: B_air = B_water (eq. 10-11)
    c_a = eos.air_sound_speed(c_w, gamma_water, rho0_water, gamma_air, rho0_air)
  elif c_air_rule == "ideal_gas":
    if p_atm <= 0:
      raise ValueError(f"p_atm must be positive, got {p_atm}")
    c_a = eos.ideal_gas_sound_speed(p_atm, gamma_air, rho0_air)
  elif c_air_ratio > 0:
    c_a = c_air_ratio * c_w
  else:
    raise ValueError(f"c_air_ratio must be positive, got {c_air_ratio}")
  B = eos.stiffness(rho0_water, c_w, gamma_water)
  B_air = eos.stiffness(rho0_air, c_a, gamma_air)
  f = lambda x: jnp.asarray(x, dtype)
  return Physics(
      gravity=gravity, rho0_water=f(rho0_water), rho0_air=f(rho0_air),
      gamma_water=f(gamma_water), gamma_air=f(gamma_air), B=f(B), B_air=f(B_air), c0_water=f(c_w),
      c0_air=f(c_a), p_background=f(p_background), delta=f(delta),
      gas_alpha=f(gas_alpha), visc_alpha=f(visc_alpha),
      visc_alpha_air=f(visc_alpha if visc_alpha_air is None else visc_alpha_air),
      visc_beta=f(visc_beta),
      cfl=f(cfl), shifting_coef=f(shifting_coef), dim=dim,
      h=float(h_factor * dp), dp=float(dp), two_phase=bool(two_phase),
      pressure_form=pressure_form, verlet_steps=int(verlet_steps), diffusion=diffusion,
      wall_model=wall_model, wall_slip=wall_slip, shifting=shifting,
      viscosity_form=viscosity_form, scheme=scheme, confine=confine,
      confine_lo=bounds[0], confine_hi=bounds[1], wall_faces=faces)
