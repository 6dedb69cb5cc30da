"""Moving walls: blocks of wall particles that follow a prescribed motion (scene.moving).

DualSPHysics' two rectilinear motions (``choices.MOTIONS``), per block of wall particles [first, end) over
[start, stop) s (after ``stop`` the block stays where it is, at rest):

linear      (mvrect) at a constant velocity U:  s(t) = U (t - start)
sinusoidal  (mvrectsinu) about its start:       s(t) = A [sin(omega (t - start) + phi) - sin(phi)]
            with amplitude A [d] m, omega = 2 pi f and phase phi; its velocity is
            A omega cos(omega (t - start) + phi) and its acceleration
            -A omega^2 sin(omega (t - start) + phi) (a piston wavemaker's paddle).

A block displaces by s(t + dt) - s(t) over a step (``wall_motion``, with the clock
clipped to [start, stop)), so its position follows s(t) of the clock, whatever the
steps, and takes ``wall_velocity`` (the continuity equation's u_w, the no-slip
viscosity's wall velocity). ``wall_acceleration`` is a_w of the wall pressure of Adami et
al. (2012, eq. 27), p_w = p_f + rho_f (g - a_w) . (x_w - x_f): walls.py subtracts it
where a scene has a sinusoidal block (``accelerates``); a linear block's a_w is 0 while
it moves (its start and stop are impulsive, and not in a_w).
"""
from __future__ import annotations

from typing import NamedTuple

import jax.numpy as jnp


class WallMotion(NamedTuple):
  """One block of ``Physics.moving`` (static: hashable floats and tuples).

  first, end: its wall particles [first, end); start, stop [s]; linear: velocity [d]
  m/s (amplitude (), omega 0); sinusoidal: amplitude [d] m, omega [rad/s], phase [rad]
  (velocity ())."""
  first: int
  end: int
  velocity: tuple
  start: float
  stop: float
  amplitude: tuple = ()
  omega: float = 0.0
  phase: float = 0.0

  @property
  def sinusoidal(self) -> bool:
    return self.omega > 0.0


def _blocks(state, physics):
  """(mask [N], WallMotion) of each block of ``scene.moving``."""
  index = jnp.arange(state.position.shape[0])
  for m in physics.moving:
    m = WallMotion(*m)
    yield (index >= m.first) & (index < m.end), m


def accelerates(physics) -> bool:
  """Whether a block of the scene has an acceleration while it moves (a sinusoidal one):
  static, so scenes without one compile the programs they compiled before."""
  return any(WallMotion(*m).sinusoidal for m in physics.moving)


def _angle(m: WallMotion, t):
  """omega (t - start) + phase, the clock clipped to [start, stop)."""
  return m.omega * (jnp.clip(t, m.start, m.stop) - m.start) + m.phase


def wall_motion(state, dt, physics):
  """The displacement [N, d] of the wall particles over [t, t + dt): s(t + dt) - s(t) of
  each block of ``scene.moving`` (the part of the interval inside its [start, stop));
  every other particle 0."""
  shift = jnp.zeros_like(state.position)
  t = state.time
  dtype = state.position.dtype
  for block, m in _blocks(state, physics):
    if m.sinusoidal:
      # sin(b) - sin(a) = 2 cos((a + b) / 2) sin((b - a) / 2): no cancellation of two
      # sines for a step's small displacement
      a, b = _angle(m, t), _angle(m, t + dt)
      step = 2.0 * jnp.cos(0.5 * (a + b)) * jnp.sin(0.5 * (b - a))
      delta = jnp.asarray(m.amplitude, dtype) * step
    else:
      span = jnp.clip(jnp.minimum(t + dt, m.stop) - jnp.maximum(t, m.start), 0.0, None)
      delta = jnp.asarray(m.velocity, dtype) * span
    shift = shift + jnp.where(block[:, None], delta, 0.0)
  return shift


def wall_velocity(state, t, physics):
  """The velocity [N, d] of the wall particles at time t: a block of ``scene.moving``
  its s'(t) inside its [start, stop), every other particle 0."""
  out = jnp.zeros_like(state.position)
  dtype = state.position.dtype
  for block, m in _blocks(state, physics):
    on = block & (t >= m.start) & (t < m.stop)
    if m.sinusoidal:
      vel = jnp.asarray(m.amplitude, dtype) * m.omega * jnp.cos(_angle(m, t))
    else:
      vel = jnp.asarray(m.velocity, dtype)
    out = out + jnp.where(on[:, None], vel, 0.0)
  return out


def wall_acceleration(state, t, physics):
  """The acceleration a_w [N, d] of the wall particles at time t: a sinusoidal block's
  -A omega^2 sin(omega (t - start) + phase) inside its [start, stop), else 0."""
  out = jnp.zeros_like(state.position)
  dtype = state.position.dtype
  for block, m in _blocks(state, physics):
    if m.sinusoidal:
      on = block & (t >= m.start) & (t < m.stop)
      acc = -jnp.asarray(m.amplitude, dtype) * m.omega ** 2 * jnp.sin(_angle(m, t))
      out = out + jnp.where(on[:, None], acc, 0.0)
  return out
