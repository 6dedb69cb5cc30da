"""Damping zones (scene.damping; DualSPHysics' Damping, not in the paper): the water's
velocity damped towards rest where a wave flume ends, so that the waves run out instead of
coming back from its end wall.

A zone from limitmin to limitmax (points [d] m) damps each water particle by its distance
s along n = (limitmax - limitmin) / |limitmax - limitmin| past the plane through
limitmin normal to n: f = s / |limitmax - limitmin| rising from 0 to 1 (1 up to
``overlimit`` m past limitmax; none before limitmin or further on), and each step
multiplies its velocity by

    max(1 - dt redumax f^2, 0)

(redumax [1/s]; the gentle start, f^2, lets a wave enter the zone without being
reflected by it). The wall particles and the air are not damped (the air is not a
scene's wave).
"""
from __future__ import annotations

import math

import jax.numpy as jnp

from sph2p_jax.physics.state import AIR, FLUID


def factor(position, dt, zones):
  """The factor [N] each zone's damping multiplies a velocity by over a step of dt, the
  zones' product (1 outside every zone)."""
  out = jnp.ones(position.shape[:1], position.dtype)
  for lo, hi, over, redumax in zones:
    length = math.dist(lo, hi)
    n = [(b - a) / length for a, b in zip(lo, hi)]
    s = sum((position[:, i] - lo[i]) * n[i] for i in range(len(lo)))
    f = jnp.clip(s / length, 0.0, 1.0)
    inside = (s > 0.0) & (s <= length + over)
    out = out * jnp.where(inside, jnp.maximum(1.0 - dt * redumax * f * f, 0.0), 1.0)
  return out


def damp(state, position, velocity, dt, physics):
  """``velocity`` [N, d] damped by ``factor`` at ``position`` for the water (fluid
  particles of the water phase); unchanged where the scene has no zone."""
  if not physics.damping:
    return velocity
  water = (state.kind == FLUID) & (state.phase != AIR)
  k = factor(position, dt, physics.damping)
  return jnp.where(water[:, None], velocity * k[:, None], velocity)
