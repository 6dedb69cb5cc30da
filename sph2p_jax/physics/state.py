"""The particle state: a pytree of arrays, one row per particle.

Fields (N particles, d dimensions, dtype float32 unless float64 is chosen):

  position        [N, d] m       r^n
  velocity        [N, d] m/s     v^n
  density         [N]    kg/m^3  rho^n
  velocity_prev   [N, d] m/s     v^{n-1}, the Verlet scheme's previous level (eq. 12)
  density_prev    [N]    kg/m^3  rho^{n-1}
  mass            [N]    kg (per unit depth^(3-d))
  phase           [N]    int8    WATER = 0 or AIR = 1 (boundary particles: WATER)
  kind            [N]    int8    FLUID = 0, BOUNDARY = 1 or EXCLUDED = 2
  time            []     s       simulated time t^n
  step            []     int32   steps taken; the Euler step fires when step % verlet_steps == 0
  dt_prev         []     s       the previous step's dt (the Verlet leap spans dt_prev + dt)

Boundary particles are DualSPHysics' dynamic boundary particles: they keep their
position and zero velocity, and only their density evolves. An excluded particle is a
fluid particle taken out of the run (``health.exclude``: its density left its band or it
left the domain; DualSPHysics' excluded particles, RhopOut and PartsOut): it keeps its
last position and phase, its velocity is zero, and no other particle sees it.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

WATER, AIR = 0, 1
FLUID, BOUNDARY, EXCLUDED = 0, 1, 2


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ParticleState:
  """Particle arrays and the clock; see the module docstring for shapes and units."""
  position: jax.Array
  velocity: jax.Array
  density: jax.Array
  velocity_prev: jax.Array
  density_prev: jax.Array
  mass: jax.Array
  phase: jax.Array
  kind: jax.Array
  time: jax.Array
  step: jax.Array
  dt_prev: jax.Array

  @property
  def n(self) -> int:
    return self.position.shape[0]

  @property
  def dim(self) -> int:
    return self.position.shape[1]

  def replace(self, **changes) -> "ParticleState":
    return dataclasses.replace(self, **changes)


def make_state(position, velocity, density, mass, phase, kind, dtype=jnp.float32,
               time: float = 0.0) -> ParticleState:
  """Builds a state with both Verlet levels equal (the first step is an Euler step)."""
  position = jnp.asarray(np.asarray(position), dtype)
  velocity = jnp.asarray(np.asarray(velocity), dtype)
  density = jnp.asarray(np.asarray(density), dtype)
  n = position.shape[0]
  for name, arr in (("velocity", velocity), ("density", density)):
    if arr.shape[0] != n:
      raise ValueError(f"{name} has {arr.shape[0]} rows, position has {n}")
  return ParticleState(
      position=position, velocity=velocity, density=density,
      velocity_prev=velocity, density_prev=density,
      mass=jnp.asarray(np.asarray(mass), dtype),
      phase=jnp.asarray(np.asarray(phase), jnp.int8),
      kind=jnp.asarray(np.asarray(kind), jnp.int8),
      time=jnp.asarray(time, dtype), step=jnp.asarray(0, jnp.int32),
      dt_prev=jnp.asarray(0.0, dtype))


def counts(state: ParticleState) -> dict:
  """Particle counts by kind and phase (host-side, for summaries)."""
  kind = np.asarray(state.kind)
  phase = np.asarray(state.phase)
  fluid = kind == FLUID
  out = {"total": int(kind.size), "boundary": int((kind == BOUNDARY).sum()),
         "water": int((fluid & (phase == WATER)).sum()),
         "air": int((fluid & (phase == AIR)).sum())}
  if np.any(kind == EXCLUDED):
    out["excluded"] = int((kind == EXCLUDED).sum())
  return out


def as_built(kind):
  """A kind array [N] (NumPy) as the scene built it: an excluded particle (EXCLUDED) was
  a fluid one. For checking a checkpoint's or a snapshot's particles against the scene's."""
  kind = np.asarray(kind)
  return np.where(kind == EXCLUDED, FLUID, kind).astype(kind.dtype)


def fluid_of(state: ParticleState, which: str):
  """[N] bool: the fluid particles that an option naming "air" or "all" chooses (the
  particle shift's ``physics.shifting``, the tank's bound ``walls.confine``)."""
  chosen = state.kind == FLUID
  return chosen & (state.phase == AIR) if which == "air" else chosen
