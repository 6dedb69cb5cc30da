"""Equation of state (paper eq. 9-11): Tait per phase, sound speeds, and the inverse.

p = B [(rho/rho0)^gamma - 1] + p_b, with B = rho0 c0^2 / gamma          (eq. 9-10)
gas: p = B [(rho/rho0)^gamma - 1] + p_b - p_coh                           (eq. 11)

The cohesion pressure p_coh of eq. 11 is the constant that the gas momentum correction
(eq. 6, see rhs.py) subtracts between gas particles; it is a function of the dimensionless
coefficient ``gas_alpha`` (DualSPHysics LiquidGas' MPCoefficient) only:
p_coh = gas_alpha * 1.5 * rho0_water * |g| * h  [Pa].  gas_alpha = 0 gives p_coh = 0.
"""
from __future__ import annotations

import jax.numpy as jnp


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
