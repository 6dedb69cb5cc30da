"""Momentum equation (paper eq. 5-8), per pair, with the gas correction term (eq. 6).

du_a/dt = - sum_b m_b (P_ab + Pi_ab) grad_a W_ab + g                      (eq. 5)

Pressure term P_ab, three forms:
  "interface" (default): (p_a + p_b) / (rho_a rho_b)  (DualSPHysics LiquidGas; bounded
                          for an air particle beside water)
  "printed":             p_a / rho_a^2 + p_b / rho_b^2 (the paper's text)
  "impedance":           2 p*_ab / (rho_a rho_b), with, across phases, the interface
                          pressure of the linearised Riemann problem between the two
                          sides, p*_ab = (Z_a p_b + Z_b p_a) / (Z_a + Z_b), Z = rho c0
                          (the acoustic impedance; SPHinXsys' multiphase Riemann solver
                          without its dissipation term, which the artificial viscosity
                          gives here); within a phase p*_ab = (p_a + p_b) / 2, the
                          "interface" form. Water beside air then meets the air's
                          pressure (Z_water / Z_air = 113 for real air, 775 at equal
                          sound speeds), as at a free surface, and the air meets the
                          water's pressure only through what the water's motion does to
                          the air's density: the air is not blasted by the water's
                          hydrostatic pressure, which a soft air (c_air near c_water)
                          cannot carry under the arithmetic mean.

Gas correction (eq. 6, the momentum form of the cohesion pressure of eq. 11): between two
gas particles the pressure term uses p - p_coh on both sides, which adds
  + 2 p_coh sum_{b gas} m_b / (rho_a rho_b) grad_a W_ab,
an attraction of gas to gas. It is exactly zero at gas_alpha = 0 (p_coh = 0).

Artificial viscosity (Monaghan 1992, eq. 7-8), ``viscosity_form``:
  Pi_ab = (-visc_alpha cbar mu_ab + visc_beta mu_ab^2) / rhobar_ab,
  mu_ab = h u_ab . r_ab / (r_ab^2 + eta^2),
"monaghan" (the paper's, DualSPHysics'): only for approaching pairs, u_ab . r_ab < 0,
else 0. "all_pairs" (the viscous term of delta-SPH, Antuono et al. 2010, Marrone et al.
2011): the linear term for every pair, receding ones too (the quadratic term still only
for approaching pairs). Per pair its power, m_a m_b Pi_ab grad_a W_ab . u_ab, is <= 0
for either sign of u_ab . r_ab: it damps the expansion half of an acoustic wave as the
switched form damps only the compression half, and it is a Newtonian viscosity
nu = visc_alpha h c0 / (2 (d + 2)) with its bulk part (Monaghan 2005), not a shock term.
Between phases (air with water or with a wall) the linear term uses the harmonic mean of
the two sides' dynamic viscosities eta_i = visc_alpha c_i rho_i (Cleary & Monaghan 1999
do the same for conductivities across an interface):
  Pi_ab = -2 eta_a eta_b / ((eta_a + eta_b) rho_a rho_b) mu_ab,
so the interface shear is carried by the less viscous air, as it is physically. With
cbar and rhobar instead (c_air = 12 c_water, rhobar = 500 kg/m^3) an air layer drags the
water with about a third of g (measured on the Zhou scene at dp = 0.03, the choice moves
the impact by under 0.01 s: docs/model.md). Within a phase the two forms coincide up to rho_a != rho_b.
Every term is symmetric in (a, b), so m_a a_a + m_b a_b = 0 for each pair.

Divisions are what a pair costs most on a CPU, so the terms take 1/rho per particle
(inv_rho_a, inv_rho_b) and 1/(r^2 + eta^2) per pair (inv_d, shared with eq. 4) and
multiply; a pair then divides once, by rhobar (twice across phases).
"""
from __future__ import annotations

import jax.numpy as jnp

from sph2p_jax.physics import walls


def pressure_term(p_a, p_b, inv_rho_a, inv_rho_b, form: str, z_a=None, z_b=None,
                  across=None):
  """P_ab of eq. 5 [m^5 / (kg s^2)] in the chosen form, from 1/rho of each side; the
  "impedance" form also takes each side's acoustic impedance z = rho c0 and where the
  pair is across phases (``across``; elsewhere it is the "interface" form)."""
  if form == "interface":
    return (p_a + p_b) * (inv_rho_a * inv_rho_b)
  if form == "printed":
    return p_a * inv_rho_a**2 + p_b * inv_rho_b**2
  if form == "impedance":
    p_star = jnp.where(across, 2.0 * (z_a * p_b + z_b * p_a) / (z_a + z_b), p_a + p_b)
    return p_star * (inv_rho_a * inv_rho_b)
  raise ValueError(f"unknown pressure form {form!r}")


def pair_factor(A: dict, B: dict, ur, inv_d, cbar, physics):
  """(x, mu) of pair (a, b): its acceleration of a is -m_b x grad_a W_ab (eq. 5), with
  x = P_ab + Pi_ab (the viscous term kept or dropped for fluid-wall pairs by walls.slip)
  + the gas correction between gas particles (eq. 6); mu_ab of eq. 8.

  A, B: the two sides' fields as the fluid sees them (rhs._per_particle through
  walls.seen_by_fluid); ur = u_ab . r_ab; inv_d = 1 / (r_ab^2 + eta^2); cbar the mean of
  the two sides' c0. Two-phase, each side's alpha is its phase's (visc_alpha_air for
  air) and a pair across phases takes the harmonic-mean form (module doc).
  """
  bd_a, bd_b = A["bd"], B["bd"]
  inv_a, inv_b = A["inv_rho"], B["inv_rho"]
  rho_a, rho_b = A["rho"], B["rho"]
  if physics.pressure_form == "impedance":
    across = (A["air"] != B["air"]) if physics.two_phase else False
    x = pressure_term(A["p"], B["p"], inv_a, inv_b, "impedance", rho_a * A["c0"],
                      rho_b * B["c0"], across)
  else:
    x = pressure_term(A["p"], B["p"], inv_a, inv_b, physics.pressure_form)
  if physics.two_phase:
    alpha_a = jnp.where(A["air"], physics.visc_alpha_air, physics.visc_alpha)
    alpha_b = jnp.where(B["air"], physics.visc_alpha_air, physics.visc_alpha)
    linear = jnp.where(A["air"] != B["air"],
                       interphase_coefficient(alpha_a, alpha_b, A["c0"], B["c0"], rho_a,
                                              rho_b, inv_a, inv_b),
                       same_phase_coefficient(alpha_a, cbar, rho_a, rho_b))
  else:
    linear = same_phase_coefficient(physics.visc_alpha, cbar, rho_a, rho_b)
  pi, mu = viscosity_term(ur=ur, inv_d=inv_d, linear=linear, rho_a=rho_a, rho_b=rho_b,
                          visc_beta=physics.visc_beta, h=physics.h,
                          form=physics.viscosity_form)
  x = x + walls.slip(pi, ~bd_a & ~bd_b, physics)
  if physics.two_phase:
    gas_gas = (A["air"] & B["air"] & ~(bd_a & bd_b)).astype(ur.dtype)
    x = x + cohesion_term(physics.cohesion_pressure, inv_a, inv_b, gas_gas)
  return x, mu


def same_phase_coefficient(visc_alpha, cbar, rho_a, rho_b):
  """visc_alpha cbar / rhobar: the linear coefficient of eq. 7 within a phase."""
  return visc_alpha * cbar * (2.0 / (rho_a + rho_b))


def interphase_coefficient(alpha_a, alpha_b, c_a, c_b, rho_a, rho_b, inv_rho_a,
                           inv_rho_b):
  """2 eta_a eta_b / ((eta_a + eta_b) rho_a rho_b), eta_i = alpha_i c_i rho_i: the linear
  coefficient of eq. 7 across phases (module doc); 0 when both alphas are 0."""
  eta_a, eta_b = alpha_a * c_a * rho_a, alpha_b * c_b * rho_b
  eta_sum = eta_a + eta_b
  return (jnp.where(eta_sum > 0, 2.0 * eta_a * eta_b, 0.0) * (inv_rho_a * inv_rho_b)
          / jnp.where(eta_sum > 0, eta_sum, 1.0))


def viscosity_term(*, ur, inv_d, linear, rho_a, rho_b, visc_beta, h, form="monaghan"):
  """Pi_ab of eq. 7 and mu_ab of eq. 8 (mu is also what the acoustic time step needs).

  inv_d = 1 / (r_ab^2 + eta^2); linear: the coefficient of -mu_ab (``same_phase_coefficient``
  or ``interphase_coefficient``). form: "monaghan" (approaching pairs only) or
  "all_pairs" (the linear term for every pair; the quadratic one still only approaching).
  """
  mu = h * ur * inv_d
  approaching = ur < 0.0
  quadratic = visc_beta * mu**2 * (2.0 / (rho_a + rho_b))
  if form == "monaghan":
    return jnp.where(approaching, -linear * mu + quadratic, 0.0), mu
  if form == "all_pairs":
    return -linear * mu + jnp.where(approaching, quadratic, 0.0), mu
  raise ValueError(f"unknown viscosity form {form!r}")


def cohesion_term(p_coh, inv_rho_a, inv_rho_b, gas_gas):
  """The eq. 6 correction folded into P_ab: -2 p_coh / (rho_a rho_b) for gas-gas pairs."""
  return -2.0 * p_coh * (inv_rho_a * inv_rho_b) * gas_gas
