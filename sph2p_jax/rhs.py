"""The right-hand side: rhs(state, pairs, physics) -> Derivatives. Pure and jittable.

``pairs`` is an int array [2, P] of particle indices in jax-md's sparse layout; entries
equal to N (the particle count) are padding. With ``each_pair_once=True`` (jax-md
OrderedSparse, the paper's pair-wise evaluation) every pair appears once and its
antisymmetric contribution is applied to both particles; with False (jax-md Sparse) every
pair appears in both orders and only the first index receives.

Walls are dynamic boundary particles: they receive density rates (eq. 3, volume form)
from fluid of both phases, take their pressure from the water EOS with the density
floored at rho0_water, and receive no acceleration.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sph2p_jax import continuity, eos, kernel, momentum
from sph2p_jax.params import Physics
from sph2p_jax.state import AIR, BOUNDARY, FLUID, ParticleState


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Derivatives:
  """drho_dt [N] kg/m^3/s; accel [N, d] m/s^2 (zero on boundaries); dt_max [] s, the
  stable step before the CFL factor: min(force, acoustic, viscous limits) (eq. 14)."""
  drho_dt: jax.Array
  accel: jax.Array
  dt_max: jax.Array


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ParticleFields:
  """Per-particle EOS quantities: rest density, gamma, c0, pressure [Pa], sound speed [m/s]."""
  rho0: jax.Array
  gamma: jax.Array
  c0: jax.Array
  pressure: jax.Array
  sound_speed: jax.Array


def particle_fields(state: ParticleState, physics: Physics) -> ParticleFields:
  """EOS per particle (eq. 9-11, without the cohesion constant, which acts in pairs)."""
  boundary = state.kind == BOUNDARY
  if physics.two_phase:
    air = (state.phase == AIR) & ~boundary
    rho0 = jnp.where(air, physics.rho0_air, physics.rho0_water)
    gamma = jnp.where(air, physics.gamma_air, physics.gamma_water)
    c0 = jnp.where(air, physics.c0_air, physics.c0_water)
  else:
    rho0, gamma, c0 = physics.rho0_water, physics.gamma_water, physics.c0_water
  density = jnp.where(boundary, jnp.maximum(state.density, physics.rho0_water),
                      state.density)
  p = eos.tait_pressure(density, rho0, physics.B, gamma, physics.p_background)
  c = eos.sound_speed(density, rho0, physics.B, gamma)
  shape = state.density.shape
  return ParticleFields(jnp.broadcast_to(rho0, shape), jnp.broadcast_to(gamma, shape),
                        jnp.broadcast_to(c0, shape), p, c)


def rhs(state: ParticleState, pairs: jax.Array, physics: Physics,
        each_pair_once: bool = True) -> Derivatives:
  """Continuity (eq. 3-4) and momentum (eq. 5-8) rates for every particle."""
  n, h, eta2 = state.n, physics.h, physics.eta2
  fields = particle_fields(state, physics)
  a, b = pairs[0], pairs[1]
  valid = (a < n) & (b < n)
  a = jnp.where(valid, a, 0)
  b = jnp.where(valid, b, 0)
  boundary = state.kind == BOUNDARY
  bd_a, bd_b = boundary[a], boundary[b]
  live = (valid & ~(bd_a & bd_b)).astype(state.density.dtype)

  r = state.position[a] - state.position[b]
  r2 = jnp.sum(r * r, axis=-1)
  F = kernel.gradient_factor(r2, h, physics.dim) * live
  u = state.velocity[a] - state.velocity[b]
  ur = jnp.sum(u * r, axis=-1)
  rho_a, rho_b = state.density[a], state.density[b]
  m_a, m_b = state.mass[a], state.mass[b]
  vol_a, vol_b = m_a / rho_a, m_b / rho_b
  cbar = 0.5 * (fields.c0[a] + fields.c0[b])
  fluid_pair = ~bd_a & ~bd_b
  if physics.two_phase:
    same_phase = state.phase[a] == state.phase[b]
    gas_gas = (fluid_pair & same_phase & (state.phase[a] == AIR)).astype(r2.dtype)
    diffuse = (fluid_pair & same_phase).astype(r2.dtype)
  else:
    diffuse = fluid_pair.astype(r2.dtype)

  rho_hydro = rho_hydro_ba = 0.0
  if physics.diffusion == "fourtakas":
    g_dot_r = r @ physics.gravity
    rho_hydro = continuity.hydrostatic_density_difference(
        fields.rho0[a], physics.B, fields.gamma[a], g_dot_r)
    rho_hydro_ba = continuity.hydrostatic_density_difference(
        fields.rho0[b], physics.B, fields.gamma[b], -g_dot_r)
  drho_a, drho_b = continuity.pair_terms(
      rho_a=rho_a, rho_b=rho_b, vol_a=vol_a, vol_b=vol_b, F=F, ur=ur, r2=r2,
      cbar=cbar, diffuse=diffuse, delta=physics.delta, h=h, eta2=eta2,
      rho_hydro=rho_hydro, rho_hydro_ba=rho_hydro_ba)

  x = momentum.pressure_term(fields.pressure[a], fields.pressure[b], rho_a, rho_b,
                             physics.pressure_form)
  pi, mu = momentum.viscosity_term(ur=ur, r2=r2, cbar=cbar, rho_a=rho_a, rho_b=rho_b,
                                   visc_alpha=physics.visc_alpha,
                                   visc_beta=physics.visc_beta, h=h, eta2=eta2)
  x = x + pi
  if physics.two_phase:
    x = x + momentum.cohesion_term(physics.cohesion_pressure, rho_a, rho_b, gas_gas)
  f = (x * F)[:, None] * r                       # P_ab grad_a W_ab, per unit masses
  acc_a = -m_b[:, None] * f
  mu_abs = jnp.abs(mu) * live

  seg = lambda v, idx: jax.ops.segment_sum(v, idx, num_segments=n)
  drho = seg(drho_a, a)
  acc = seg(acc_a, a)
  mu_max = jax.ops.segment_max(mu_abs, a, num_segments=n)
  if each_pair_once:
    drho = drho + seg(drho_b, b)
    acc = acc + seg(m_a[:, None] * f, b)
    mu_max = jnp.maximum(mu_max, jax.ops.segment_max(mu_abs, b, num_segments=n))

  fluid = state.kind == FLUID
  acc = jnp.where(fluid[:, None], acc + physics.gravity, 0.0)
  return Derivatives(drho, acc, time_step_limit(state, fields, acc, mu_max, physics))


def time_step_limit(state, fields, accel, mu_max, physics: Physics):
  """min(dt_f, dt_cv, dt_v) over fluid particles (eq. 14, before the CFL factor).

  dt_f = sqrt(h / |f_a|); dt_cv = h / (c_a + max_b |mu_ab|) (DualSPHysics' acoustic
  limit); dt_v = 0.125 h^2 / nu with nu = visc_alpha h c0 / (2 (d + 2)), the kinematic
  viscosity equivalent to Monaghan's term.
  """
  h = physics.h
  fluid = state.kind == FLUID
  big = jnp.asarray(jnp.finfo(state.density.dtype).max, state.density.dtype)
  a_norm = jnp.sqrt(jnp.sum(accel * accel, axis=-1))
  dt_f = jnp.min(jnp.where(fluid, jnp.sqrt(h / jnp.maximum(a_norm, 1e-30)), big))
  mu_max = jnp.maximum(mu_max, 0.0)  # segment_max fills particles without pairs with -inf
  dt_cv = jnp.min(jnp.where(fluid, h / (fields.sound_speed + mu_max), big))
  c_max = jnp.max(jnp.where(fluid, fields.c0, 0.0))
  nu = physics.visc_alpha * h * c_max / (2.0 * (physics.dim + 2))
  dt_v = jnp.where(nu > 0, 0.125 * h**2 / jnp.maximum(nu, 1e-30), big)
  return jnp.minimum(jnp.minimum(dt_f, dt_cv), dt_v)
