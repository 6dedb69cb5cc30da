"""Scene building: a run spec (spec.RunSpec) -> particles, parameters and domain (host side).

Fluid particles sit on the lattice (k + 1/2) dp inside the tank [0, tank]; water fills
the water blocks, air (when ``scene.air``) the rest up to ``scene.air_top`` (the tank's
top unless set; above it the tank is empty). The tank is built on whole spacings
(``built_tank``: each side rounded to a multiple of dp, as DualSPHysics' and
TrixiParticles' lattices do; Zhou at dp = 0.03 is 3.21 x 0.99 m), and the probes put a
sensor that the scene sets on a tank wall on the wall that is built (probes.py). Walls
are ``boundary_layers`` layers of wall particles outside the tank on every side (the top
too when ``scene.lid``), then the lattice points inside each block of ``scene.moving``
(wall particles that move: physics/motion.py; ``Physics.moving`` holds their index
ranges). Masses are rho0 dp^dim of the particle's phase (walls: water's rho0).
With ``scene.hydrostatic`` densities start in hydrostatic balance via the inverse EOS:
water p = rho_w |g| (S(x) - y) + rho_a |g| (H - S(x)) with S(x) the top of the water
column at x, air p = rho_a |g| (H - y) (H the air's height: ``scene.air_top`` or the
tank's); walls take the water formula at the nearest point of the tank, clipped at zero.
"""
from __future__ import annotations

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics import eos, motion
from sph2p_jax.physics.motion import WallMotion
from sph2p_jax.io import spec as spec_mod
from sph2p_jax.numerics.health import Limits
from sph2p_jax.physics.params import Physics, make_physics
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, ParticleState, make_state


@dataclasses.dataclass(frozen=True)
class Scene:
  """Everything a run needs: the initial state, the physics, the domain and the spec."""
  state: ParticleState
  physics: Physics
  limits: Limits
  lo: np.ndarray          # domain corners (tank plus wall layers) [m]
  hi: np.ndarray
  spec: spec_mod.RunSpec

  @property
  def dtype(self):
    return self.state.density.dtype

  @property
  def config(self) -> dict:
    """The scene as its TOML-shaped dict (``spec.to_config()``, a fresh copy)."""
    return self.spec.to_config()


def _lattice(counts):
  axes = [np.arange(c) for c in counts]
  grid = np.meshgrid(*axes, indexing="ij")
  return np.stack([g.ravel() for g in grid], axis=-1)


def _water_top(x, blocks, up: int):
  """S(x): the highest top of the water blocks covering x along the other axes."""
  top = np.zeros(x.shape[0])
  for b in blocks:
    o, s = np.asarray(b.origin), np.asarray(b.size)
    inside = np.ones(x.shape[0], bool)
    for i in range(x.shape[1]):
      if i != up:
        inside &= (x[:, i] >= o[i] - 1e-12) & (x[:, i] <= o[i] + s[i] + 1e-12)
    top = np.where(inside, np.maximum(top, o[up] + s[up]), top)
  return top


def _spacings(tank, dp) -> np.ndarray:
  return np.maximum(np.round(np.asarray(tank, float) / dp).astype(int), 1)


def built_tank(tank, dp: float) -> np.ndarray:
  """The inner tank size [m] that the lattice builds: each side the nearest whole
  number of spacings dp (at least one)."""
  return _spacings(tank, dp) * dp


def air_spacings(tank, dp: float, spacing: float) -> np.ndarray:
  """The air lattice's spacing along each axis [m] (``scene.air_spacing``): each side of
  the built tank ``tank`` in whole spacings of about ``spacing`` dp (at 1.0, dp)."""
  tank = np.asarray(tank, float)
  if spacing == 1.0:
    return np.full(tank.shape, float(dp))
  return tank / _spacings(tank, spacing * dp)


def air_volume(cfg) -> float:
  """The volume [m^d] an air particle stands for at rest (m / rho0): dp^d, or its cell
  of the coarser air lattice of ``scene.air_spacing``."""
  sc = spec_mod.of(cfg).scene
  if sc.air_spacing == 1.0:
    return float(sc.dp) ** sc.dim
  return float(np.prod(air_spacings(built_tank(sc.tank, sc.dp), sc.dp, sc.air_spacing)))


def air_lattice(tank, dp: float, spacing: float, air_height: float, solid) -> np.ndarray:
  """The air's own lattice (``scene.air_spacing`` > 1): positions [M, d].

  Along each axis the built tank's side ``tank[i]`` in whole spacings
  (``air_spacings``: s_i = tank[i] / round(tank[i] / (spacing dp))), so that the air
  meets every tank face as the water's lattice does (half a spacing inside); points (k + 1/2) s_i below ``air_height``, kept
  where they stand at least dp from every point of ``solid`` (the water's and the moving
  blocks' lattice points): no air particle starts nearer the water than in the one
  lattice of air_spacing 1, and where the two lattices do not line up the nearest air
  stands up to one air spacing farther off (1-2.5 dp at air_spacing 1.5, against the
  (1 + air_spacing) / 2 = 1.25 dp of lattices that line up)."""
  from scipy.spatial import cKDTree
  pos = (_lattice(_spacings(tank, spacing * dp)) + 0.5) * air_spacings(tank, dp, spacing)
  pos = pos[pos[:, -1] < air_height]
  if len(solid):
    dist, _ = cKDTree(np.asarray(solid, float)).query(pos)
    pos = pos[dist >= dp * (1 - 1e-9)]
  return pos


def physics_of(cfg, dtype=jnp.float32) -> Physics:
  """The Physics of a scene (a RunSpec or a config dict; ``params.make_physics`` with the
  scene's keys): what ``build`` runs with, also for host-side readers of a run directory
  that need its coefficients (reference sound speeds, stiffnesses) without building its
  particles."""
  spec = spec_mod.of(cfg)
  sc, ph, tm, wl = spec.scene, spec.physics, spec.time, spec.walls
  return make_physics(
      dim=sc.dim, dp=sc.dp, gravity=np.asarray(sc.gravity, float),
      water_depth=sc.water_depth, two_phase=sc.air,
      h_factor=sc.h_factor, u_max=ph.u_max, c_coef=ph.c_coef,
      rho0_water=ph.rho0, rho0_air=ph.rho0_air, gamma_water=ph.gamma,
      gamma_air=ph.gamma_air, p_background=ph.p_background, delta=ph.delta,
      gas_alpha=ph.gas_alpha, visc_alpha=ph.visc_alpha, visc_beta=ph.visc_beta,
      visc_alpha_air=ph.visc_alpha_air, c_air_ratio=ph.c_air_ratio,
      c_air_rule=ph.c_air_rule, p_atm=ph.p_atm,
      cfl=tm.cfl, pressure_form=ph.pressure_form,
      verlet_steps=tm.verlet_steps, diffusion=ph.diffusion,
      wall_model=wl.model, wall_slip=wl.slip,
      shifting=ph.shifting, shifting_coef=ph.shifting_coef,
      viscosity_form=ph.viscosity_form, scheme=tm.scheme, confine=wl.confine,
      tank=built_tank(sc.tank, sc.dp), lid=sc.lid, dtype=dtype)


def precision(numerics: spec_mod.NumericsSpec):
  """The dtype of ``numerics.precision``. float64 turns on jax's process-wide
  ``jax_enable_x64`` (jax makes no float64 array without it), and it stays on for the
  rest of the process: the one global switch, named here because jax offers no other."""
  if numerics.precision == "float64":
    jax.config.update("jax_enable_x64", True)
    return jnp.float64
  return jnp.float32


def build(cfg) -> Scene:
  """Particles, Physics and Limits of a scene (a RunSpec, or a config dict: validated)."""
  spec = spec_mod.of(cfg)
  sc, ph = spec.scene, spec.physics
  dim, dp, layers = sc.dim, sc.dp, sc.boundary_layers
  tank = np.asarray(sc.tank, float)
  up = dim - 1
  n_in = _spacings(tank, dp)
  pos_in = (_lattice(n_in) + 0.5) * dp

  in_water = np.zeros(pos_in.shape[0], bool)
  for b in sc.water:
    o, s = np.asarray(b.origin), np.asarray(b.size)
    in_water |= np.all((pos_in > o - 1e-9 * dp) & (pos_in < o + s + 1e-9 * dp), axis=1)
  # scene.moving: the lattice points inside each block are its wall particles
  block_of = np.full(pos_in.shape[0], -1)
  for m, mb in enumerate(sc.moving):
    o, s = np.asarray(mb.origin), np.asarray(mb.size)
    inside = np.all((pos_in > o - 1e-9 * dp) & (pos_in < o + s + 1e-9 * dp), axis=1)
    block_of = np.where(inside & (block_of < 0), m, block_of)
  in_water &= block_of < 0
  air_height = sc.air_height
  in_air = (~in_water) & (pos_in[:, up] < air_height) if sc.air else np.zeros_like(in_water)
  in_air &= block_of < 0
  air_cell = air_volume(spec)          # an air particle's volume at rest
  if sc.air and sc.air_spacing != 1.0:
    air_pos = air_lattice(n_in * dp, dp, sc.air_spacing, air_height,
                          pos_in[in_water | (block_of >= 0)])
    fluid_pos = np.concatenate([pos_in[in_water], air_pos])
    fluid_phase = np.concatenate([np.full(int(in_water.sum()), WATER),
                                  np.full(len(air_pos), AIR)])
    order = np.lexsort(fluid_pos.T[::-1])   # the lattice's order, first axis slowest
    fluid_pos, fluid_phase = fluid_pos[order], fluid_phase[order]
  else:
    fluid_keep = in_water | in_air
    fluid_pos = pos_in[fluid_keep]
    fluid_phase = np.where(in_water[fluid_keep], WATER, AIR)

  n_out = n_in + 2 * layers
  k = _lattice(n_out) - layers
  wall_pos = (k + 0.5) * dp
  outside = np.any((k < 0) | (k >= n_in), axis=1)
  if not sc.lid:
    outside &= k[:, up] < n_in[up]
  wall_pos = wall_pos[outside]
  # after the tank's walls, block by block (Physics.moving holds each block's range)
  moving, first = [], fluid_pos.shape[0] + wall_pos.shape[0]
  for m, mb in enumerate(sc.moving):
    count = int(np.sum(block_of == m))
    span = (first, first + count)
    times = (float(mb.start), float(mb.start + mb.duration))
    if mb.motion == "sinusoidal":
      moving.append(WallMotion(*span, (), *times, tuple(float(a) for a in mb.amplitude),
                               2.0 * math.pi * float(mb.frequency), float(mb.phase)))
    else:
      moving.append(WallMotion(*span, tuple(float(v) for v in mb.velocity), *times))
    first += count
  wall_pos = np.concatenate([wall_pos] + [pos_in[block_of == m] for m in range(len(moving))])

  position = np.concatenate([fluid_pos, wall_pos])
  n_f, n_w = fluid_pos.shape[0], wall_pos.shape[0]
  phase = np.concatenate([fluid_phase, np.full(n_w, WATER)]).astype(np.int8)
  kind = np.concatenate([np.full(n_f, FLUID), np.full(n_w, BOUNDARY)]).astype(np.int8)

  g = float(np.linalg.norm(np.asarray(sc.gravity, float)))
  dtype = precision(spec.numerics)
  damping = tuple((tuple(map(float, z.limitmin)), tuple(map(float, z.limitmax)),
                   float(z.overlimit), float(z.redumax)) for z in sc.damping)
  physics = physics_of(spec, dtype).replace(moving=tuple(moving), damping=damping)

  rho_w, rho_a = ph.rho0, ph.rho0_air
  height = air_height                 # the air's free surface (the tank's top when full)
  density = np.full(position.shape[0], rho_w)
  density[:n_f][fluid_phase == AIR] = rho_a
  if sc.hydrostatic:
    clipped = np.clip(position, 0.0, tank)
    top = _water_top(clipped, sc.water, up)
    air_above = rho_a * g * np.maximum(height - top, 0.0) if sc.air else 0.0
    p_water = np.maximum(rho_w * g * (top - position[:, up]), 0.0) + air_above
    p_air = rho_a * g * np.maximum(height - position[:, up], 0.0)
    is_air = (kind == FLUID) & (phase == AIR)
    p = np.where(is_air, p_air, p_water)
    rho0 = np.where(is_air, rho_a, rho_w)
    gamma = np.where(is_air, ph.gamma_air, ph.gamma)
    B = np.where(is_air, float(physics.B_air), float(physics.B))
    density = np.asarray(eos.density_from_pressure(p + ph.p_background, rho0, B, gamma,
                                                   ph.p_background))
    # dynamic boundaries start at their hydrostatic density; mirror walls keep rho0
    # (their density is not used, and their volume is mass / rho0)
    wall_rho = np.maximum(density, rho_w) if physics.wall_model == "dbc" else rho_w
    density = np.where(kind == BOUNDARY, wall_rho, density)
  mass = np.where((kind == FLUID) & (phase == AIR), rho_a * air_cell, rho_w * dp**dim)
  state = make_state(position, np.zeros_like(position), density, mass, phase, kind, dtype)
  if moving:                  # a block moving from t = 0 starts with its velocity
    vel = motion.wall_velocity(state, state.time, physics)
    state = state.replace(velocity=vel, velocity_prev=vel)

  lo = np.full(dim, -layers * dp)
  hi = tank + layers * dp
  if not sc.lid:
    hi = hi.copy()
    hi[up] = 2.0 * tank[up]
  hc = spec.health
  limits = Limits(lo=tuple(lo.tolist()), hi=tuple(hi.tolist()),
                  water_band=tuple(hc.water_band), air_band=tuple(hc.air_band),
                  dt_floor=hc.dt_floor, exclude=hc.exclude, exclude_max=hc.exclude_max)
  return Scene(state, physics, limits, lo, hi, spec)
