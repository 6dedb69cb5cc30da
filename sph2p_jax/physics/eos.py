"""Equation of state (paper eq. 9-11): Tait per phase, sound speeds, and the inverse.

p = B [(rho/rho0)^gamma - 1] + p_b, with B = rho0 c0^2 / gamma          (eq. 9-10)
gas: p = B [(rho/rho0)^gamma - 1] + p_b - p_coh                           (eq. 11)

The cohesion pressure p_coh of eq. 11 is the constant that the gas momentum correction
(eq. 6, see momentum.py) subtracts between gas particles; it is a function of the dimensionless
coefficient ``gas_alpha`` (DualSPHysics LiquidGas' MPCoefficient) only:
p_coh = gas_alpha * 1.5 * rho0_water * |g| * h  [Pa].  gas_alpha = 0 gives p_coh = 0.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sph2p_jax.physics.state import AIR, BOUNDARY, ParticleState


def tait_pressure(density, rho0, B, gamma, p_background=0.0):
  """p(rho) of eq. 9 [Pa]."""
  return B * ((density / rho0) ** gamma - 1.0) + p_background


def density_from_pressure(pressure, rho0, B, gamma, p_background=0.0):
  """The inverse of eq. 9: rho(p) [kg/m^3]; used to start a scene in hydrostatic balance."""
  return rho0 * ((pressure - p_background) / B + 1.0) ** (1.0 / gamma)


def sound_speed(density, rho0, B, gamma):
  """c_s = sqrt(dp/drho) = sqrt(gamma B / rho0 (rho/rho0)^(gamma-1)) [m/s]."""
  return jnp.sqrt(gamma * B / rho0 * (density / rho0) ** (gamma - 1.0))


def stiffness(rho0, c0, gamma):
  """B = rho0 c0^2 / gamma [Pa] (eq. 10)."""
  return rho0 * c0**2 / gamma


def dam_break_front_speed(gravity: float, depth: float) -> float:
  """U = 2 sqrt(g L) [m/s]: the front of water released from depth L onto a dry floor
  (Ritter 1892), the fastest a flow driven by its own depth gets; the default U_max of
  the paper's sound-speed rule (c_l = 10 U_max = 20 sqrt(g L), DualSPHysics'
  CoefSound 20)."""
  return 2.0 * (abs(gravity) * depth) ** 0.5


def water_sound_speed(gravity: float, depth: float, u_max: float = 0.0,
                      coef: float = 10.0) -> float:
  """The paper's rule c_l = coef * max(U_max, sqrt(g L)), L the water depth [m/s]."""
  return coef * max(u_max, (abs(gravity) * depth) ** 0.5)


def air_sound_speed(c_water: float, gamma_water: float, rho0_water: float,
                    gamma_air: float, rho0_air: float) -> float:
  """c_g = sqrt(c_l^2 gamma_g rho0_l / (gamma_l rho0_g)): the rule that makes B equal."""
  return (c_water**2 * gamma_air * rho0_water / (gamma_water * rho0_air)) ** 0.5


def ideal_gas_sound_speed(p_atm: float, gamma_air: float, rho0_air: float) -> float:
  """c_g = sqrt(gamma_g p_atm / rho0_g): an ideal gas at rest at p_atm, compressed
  isentropically. With B_g = rho0_g c_g^2 / gamma_g = p_atm the Tait form p - p_atm =
  p_atm ((rho/rho0)^gamma - 1) is the adiabatic ideal gas exactly (331.6 m/s at 1.29
  kg/m^3, gamma 1.4, 101,325 Pa)."""
  return (gamma_air * p_atm / rho0_air) ** 0.5


def cohesion_pressure(gas_alpha, rho0_water, gravity_norm, h):
  """p_coh = 1.5 gas_alpha rho0_w |g| h [Pa]: the constant of eq. 11 (see module doc)."""
  return 1.5 * gas_alpha * rho0_water * gravity_norm * h


# -- per particle ------------------------------------------------------------------

@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ParticleFields:
  """Per-particle EOS quantities: rest density, gamma, c0, B [Pa], pressure [Pa], sound
  speed [m/s]."""
  rho0: jax.Array
  gamma: jax.Array
  c0: jax.Array
  B: jax.Array
  pressure: jax.Array
  sound_speed: jax.Array


def particle_fields(state: ParticleState, physics) -> ParticleFields:
  """The equation of state of every particle (eq. 9-11, without the cohesion constant,
  which acts in pairs): each phase's constants, and the pressure and sound speed of its
  density (a wall particle's density floored at the water's rho0). physics: a
  params.Physics (which imports this module for its constants)."""
  boundary = state.kind == BOUNDARY
  if physics.two_phase:
    air = (state.phase == AIR) & ~boundary
    rho0 = jnp.where(air, physics.rho0_air, physics.rho0_water)
    gamma = jnp.where(air, physics.gamma_air, physics.gamma_water)
    c0 = jnp.where(air, physics.c0_air, physics.c0_water)
    B = jnp.where(air, physics.B_air, physics.B)
  else:
    rho0, gamma, c0 = physics.rho0_water, physics.gamma_water, physics.c0_water
    B = physics.B
  density = jnp.where(boundary, jnp.maximum(state.density, physics.rho0_water),
                      state.density)
  p = tait_pressure(density, rho0, B, gamma, physics.p_background)
  c = sound_speed(density, rho0, B, gamma)
  shape = state.density.shape
  return ParticleFields(jnp.broadcast_to(rho0, shape), jnp.broadcast_to(gamma, shape),
                        jnp.broadcast_to(c0, shape), jnp.broadcast_to(B, shape), p, c)
