"""Particle shifting: a small displacement of particles down the gradient of their
concentration, which keeps the particle distribution regular (Lind et al. 2012, in the
form DualSPHysics uses, Skillen et al. 2013):

    delta r_a = - A h |u_a| dt grad C_a,     grad C_a = sum_b V_b grad_a W_ab

with V_b = m_b / rho_b and A = ``shifting_coef`` (DualSPHysics' ShiftCoef -2 is A = 2).
Velocity and density are not corrected for the displacement (as in DualSPHysics).

Which particles shift (``physics.shifting``):
  "none"  no shifting (the paper's model and the default; nothing is compiled).
  "air"   air particles only (DualSPHysics LiquidGas shifts the gas).
  "all"   every fluid particle.

grad C counts every neighbour, fluid of both phases and walls. Near a free surface the
support is truncated and grad C points into the fluid, where the shift would push
particles out of it: as DualSPHysics does, a particle whose position divergence
div r_a = - sum_b V_b r_ab . grad_a W_ab (= d in a full support) is below
FREE_SURFACE_DIV_R[dim] (1.5 in 2-D, 2.75 in 3-D) is not shifted. div r counts the particle's
own phase and the walls only, so the air-water interface is each phase's free surface
and neither phase is shifted across it. Near a wall the shift loses its component
towards the walls (along the walls' part of grad C): a shift carries no velocity, so the
continuity equation builds no pressure against a wall a particle is shifted towards
(with the whole shift, water went 0.39 dp into the impact wall of a small dam break,
where tests/test_walls.py allows 0.25 dp; with no shift at all within 2 h of a wall the
gain on the Zhou pressure was lost).

Known limit (why it is not the default, docs/validation.md): in a two-phase tank at rest
the water where wall, water and air meet is shifted away from the side walls and moves
at 0.028 sqrt(gH) after 1 s (unshifted 0.010).
"""
from __future__ import annotations

import jax.numpy as jnp

from sph2p_jax.physics import choices, kernel

MODES = choices.SHIFTING
FREE_SURFACE_DIV_R = {2: 1.5, 3: 2.75}


def pair_terms(vol_a, vol_b, F, r, r2, own, wall_a, wall_b):
  """The pair's additions to (grad C, div r, grad C_wall) of a and of b.

  F = (dW/dr)/r of the pair (zero outside 2 h), r = x_a - x_b (tuple of components),
  r2 = |r|^2, own: 1 where the pair counts in div r (same phase, or a wall on one side);
  wall_a, wall_b: 1 where that side is a wall (grad C_wall, the walls' part of grad C,
  points towards the walls in the support). grad_a W_ab = F r, grad_b W_ba = -F r."""
  ga = tuple(vol_b * F * ri for ri in r)
  gb = tuple(-vol_a * F * ri for ri in r)
  to_a = ga + (-vol_b * F * r2 * own,) + tuple(g * wall_b for g in ga)
  to_b = gb + (-vol_a * F * r2 * own,) + tuple(g * wall_a for g in gb)
  return to_a, to_b


def displacement(grad_c, div_r, grad_wall, velocity, dt, shifted, physics):
  """delta r [N, d] of the step: - A h |u| dt grad C where ``shifted`` and div r is at
  least the free-surface threshold (else 0), less its component towards the walls
  (along grad_wall), where it has one."""
  speed = kernel.safe_sqrt(jnp.sum(velocity * velocity, axis=1))   # finite gradient at rest
  keep = shifted & (div_r >= FREE_SURFACE_DIV_R[physics.dim])
  dr = -(physics.shifting_coef * physics.h * dt) * speed[:, None] * grad_c
  norm2 = jnp.sum(grad_wall * grad_wall, axis=1, keepdims=True)
  n = grad_wall / kernel.safe_sqrt(norm2)
  towards = jnp.maximum(jnp.sum(dr * n, axis=1, keepdims=True), 0.0)
  dr = jnp.where(norm2 > 0, dr - towards * n, dr)
  return jnp.where(keep[:, None], dr, 0.0)
