"""The stable time step, eq. 14, before the CFL factor (integrator.py applies it)."""
from __future__ import annotations

import jax.numpy as jnp

from sph2p_jax.physics.params import Physics
from sph2p_jax.numerics.reductions import max_of
from sph2p_jax.physics.state import FLUID


def time_step_limit(state, fields, accel, mu_max, physics: Physics):
  """min(dt_f, dt_cv, dt_v) over fluid particles (eq. 14, before the CFL factor).

  dt_f = min_a sqrt(h / |f_a|); dt_cv = h / (max_a c_a + max_ab |mu_ab|), the acoustic
  limit as DualSPHysics evaluates it (largest sound speed and largest viscous rate over
  all pairs: no per-particle reduction needed); dt_v = 0.125 h^2 / nu with
  nu = visc_alpha h c0 / (2 (d + 2)), the kinematic viscosity of Monaghan's term.
  """
  h = physics.h
  fluid = state.kind == FLUID
  big = jnp.asarray(jnp.finfo(state.density.dtype).max, state.density.dtype)
  a_norm = jnp.sqrt(sum(accel[:, i] ** 2 for i in range(accel.shape[1])))
  # min_a sqrt(h / |f_a|) = sqrt(h / max_a |f_a|)
  dt_f = jnp.sqrt(h / jnp.maximum(max_of(jnp.where(fluid, a_norm, 0.0)), 1e-30))
  c_max = max_of(jnp.where(fluid, fields.sound_speed, 0.0))
  dt_cv = h / (c_max + jnp.maximum(mu_max, 0.0))
  c_max = max_of(jnp.where(fluid, fields.c0, 0.0))
  nu = physics.visc_alpha * h * c_max / (2.0 * (physics.dim + 2))
  dt_v = jnp.where(nu > 0, 0.125 * h**2 / jnp.maximum(nu, 1e-30), big)
  return jnp.minimum(jnp.minimum(dt_f, dt_cv), dt_v)
