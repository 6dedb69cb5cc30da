"""Time integration (paper eq. 12-14, the Symplectic or the kick-drift scheme), as lax.scan
chunks.

Verlet (eq. 12):  v^{n+1} = v^{n-1} + 2 dt a^n,  rho^{n+1} = rho^{n-1} + 2 dt D^n
                  (with a variable step the leap spans dt_{n-1} + dt_n instead of 2 dt,
                  which is eq. 12 when dt is constant and exact for constant rates)
Euler (eq. 13), every ``verlet_steps`` steps (and at step 0):
                  v^{n+1} = v^n + dt a^n,        rho^{n+1} = rho^n + dt D^n
Both:             r^{n+1} = r^n + dt v^n + dt^2 a^n / 2 (+ the particle shift of
                  shifting.py where physics.shifting is on, from the step's rates;
                  then the tank's bound where walls.confine is on, walls.py)
Symplectic (``time.scheme = "symplectic"``; DualSPHysics' Symplectic, the kick-drift-kick
predictor-corrector of Monaghan 2005 / Gomez-Gesteira et al. 2012), two rate evaluations
a step, with rates a^n, D^n at the start and a^{n+1/2}, D^{n+1/2} at the half step:
  predictor       r^{n+1/2} = r^n + dt v^n / 2,  v^{n+1/2} = v^n + dt a^n / 2,
                  rho^{n+1/2} = rho^n + dt D^n / 2
  corrector       v^{n+1} = v^n + dt a^{n+1/2},  rho^{n+1} = rho^n + dt D^{n+1/2},
                  r^{n+1} = r^n + dt (v^n + v^{n+1}) / 2
It has no leapfrog parasitic mode, so a damping term (viscosity, density diffusion) damps
instead of feeding that mode (eq. 12 amplifies it; the Euler step of eq. 13 resets it),
and its stability reaches omega dt < 2 where the leap over 2 dt reaches omega dt < 1.
Kick-drift (``time.scheme = "kick_drift"``; not in the paper), one rate evaluation a step
and a second pass of eq. 3's velocity term (rhs.split_rhs: the density rate at the kicked
velocity, eq. 3 being linear in the velocities):
  kick            v^{n+1/2} = v^{n-1/2} + (dt_{n-1} + dt_n) a^n / 2  (step 0: dt_0 a^0 / 2)
  density, drift  rho^{n+1} = rho^n + dt D(r^n, rho^n, v^{n+1/2}),
                  r^{n+1} = r^n + dt v^{n+1/2}
It reaches omega dt < 2 too, at one evaluation a step, and has no parasitic mode: its
cfl defaults to 0.4 (config.DEFAULT_CFL; docs/stability.md).
dt = cfl * min(dt_f, dt_cv, dt_v) (eq. 14), recomputed every step from the current rates;
it is a traced value, so a changing dt never recompiles. dt is clipped so that a chunk
lands exactly on its target time (the output instants), and it carries no gradient
(``stop_gradient``): the time grid is held fixed with respect to the coefficients.

A chunk runs K steps; once the target time is reached, or a health check has failed,
the remaining steps are skipped (``lax.cond``), so the state of the first failure is kept.
"""
from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
from jax import lax

from sph2p_jax.numerics import compiler, health as health_mod, neighbours
from sph2p_jax.physics import damping, shifting, walls
from sph2p_jax.physics.motion import wall_motion, wall_velocity
from sph2p_jax.physics.params import Physics
from sph2p_jax.numerics.rhs import Derivatives, rhs, split_rhs
from sph2p_jax.physics.state import BOUNDARY, ParticleState, fluid_of


def is_euler_step(step, verlet_steps: int):
  """True on the steps that take the Euler form (eq. 13): step % verlet_steps == 0."""
  return step % verlet_steps == 0


def _shift(state, position, d, velocity, dt, physics):
  """position plus the particle shift of shifting.py (where physics.shifting is on)."""
  if physics.shifting == "none" or d.grad_c is None:
    return position
  return position + shifting.displacement(d.grad_c, d.div_r, d.grad_wall, velocity, dt,
                                          fluid_of(state, physics.shifting), physics)


def _fix_boundary(state, position, velocity, density, physics, dt):
  """Wall particles keep their position and zero velocity (a block of scene.moving moves
  by ``wall_motion`` over dt and takes ``wall_velocity`` at t + dt); their density
  (evolved only under dbc) stays at least rho0."""
  boundary = state.kind == BOUNDARY
  wall_position = state.position + wall_motion(state, dt, physics)
  return (jnp.where(boundary[:, None], wall_position, position),
          jnp.where(boundary[:, None], wall_velocity(state, state.time + dt, physics),
                    velocity),
          jnp.where(boundary, jnp.maximum(density, physics.rho0_water), density))


def _stepped(state, position, velocity, density, dt, physics) -> ParticleState:
  """state at t^n + dt with the new fields (walls fixed), the n level kept as n-1."""
  position, velocity, density = _fix_boundary(state, position, velocity, density, physics,
                                              dt)
  velocity = damping.damp(state, position, velocity, dt, physics)   # scene.damping
  return state.replace(position=position, velocity=velocity, density=density,
                       velocity_prev=state.velocity, density_prev=state.density,
                       time=state.time + dt, step=state.step + 1,
                       dt_prev=jnp.asarray(dt, state.dt_prev.dtype))


def advance(state: ParticleState, d: Derivatives, dt, physics: Physics) -> ParticleState:
  """One Verlet or Euler update of eq. 12-13 with time step dt [s]."""
  euler = is_euler_step(state.step, physics.verlet_steps)
  v_base = jnp.where(euler, state.velocity, state.velocity_prev)
  rho_base = jnp.where(euler, state.density, state.density_prev)
  factor = jnp.where(euler, dt, state.dt_prev + dt)
  velocity = v_base + factor * d.accel
  density = rho_base + factor * d.drho_dt
  position = state.position + dt * state.velocity + 0.5 * dt**2 * d.accel
  position = _shift(state, position, d, state.velocity, dt, physics)
  return _stepped(state, position, velocity, density, dt, physics)


def symplectic_half(state: ParticleState, d: Derivatives, dt, physics: Physics):
  """The predictor: the state at t^n + dt/2 from the rates at t^n."""
  position, velocity, density = _fix_boundary(
      state, state.position + 0.5 * dt * state.velocity,
      state.velocity + 0.5 * dt * d.accel, state.density + 0.5 * dt * d.drho_dt, physics,
      0.5 * dt)
  return state.replace(position=position, velocity=velocity, density=density,
                       time=state.time + 0.5 * dt)


def symplectic_advance(state: ParticleState, half: ParticleState, d_half: Derivatives,
                       dt, physics: Physics) -> ParticleState:
  """The corrector: t^n -> t^n + dt from the rates at the half step."""
  velocity = state.velocity + dt * d_half.accel
  density = state.density + dt * d_half.drho_dt
  position = state.position + 0.5 * dt * (state.velocity + velocity)
  position = _shift(state, position, d_half, half.velocity, dt, physics)
  return _stepped(state, position, velocity, density, dt, physics)


def kick_drift_advance(state: ParticleState, d: Derivatives, drho_dt, dt,
                       physics: Physics) -> tuple[ParticleState, jnp.ndarray]:
  """The kick-drift leapfrog from the rates ``d`` at t^n and the continuity rate
  ``drho_dt(velocity)`` at other velocities (rhs.split_rhs): the kick, then the density and
  the drift from the kicked velocity (velocities live at the half steps),

    v^{n+1/2} = v^{n-1/2} + (dt_{n-1} + dt_n) / 2 a^n   (step 0: v^0 + dt_0 a^0 / 2)
    rho^{n+1} = rho^n + dt_n D(r^n, rho^n, v^{n+1/2})
    r^{n+1}   = r^n + dt_n v^{n+1/2}                     (+ the particle shift)

  exact for a constant acceleration; a particle's velocity is that of t^n - dt_{n-1} / 2.
  Returns (state, n): n [] int32 the particles whose kick into a face walls.confine's
  bound limited (walls.bound_kick; 0 without the bound)."""
  factor = jnp.where(state.step == 0, 0.5 * dt, 0.5 * (state.dt_prev + dt))
  velocity = state.velocity + factor * d.accel       # walls: a = 0, their own velocity
  # the bound (walls.confine) limits the kick into a face to the one that ends the drift
  # on the bound, before the density and the drift use it: a particle held on the bound
  # while the water above kicks it into the wall otherwise reads that kick as the water
  # drawing away from it
  velocity, bounded = walls.bound_kick(state, velocity, dt, physics)
  density = state.density + dt * drho_dt(velocity)
  position = _shift(state, state.position + dt * velocity, d, velocity, dt, physics)
  return _stepped(state, position, velocity, density, dt, physics), bounded


def step(state: ParticleState, nbrs, hl, physics: Physics, search,
         limits: health_mod.Limits, update_lists: bool = True):
  """One time step (eq. 12-14): list update, rates, dt, advance, health record (with
  ``limits.exclude``, the particles that fail the density or domain check excluded first:
  health.exclude).

  Returns (state, nbrs, hl). With ``update_lists=False`` the caller has brought ``nbrs``
  up to date for ``state.position`` (a batch of runs that shares its rebuild decision).
  """
  rebuilt = jnp.asarray(False)
  if update_lists:
    rebuilt = search.needs_rebuild(state.position, nbrs)   # jax-md's own test, counted
    reference = nbrs.reference_position
    nbrs = search.update(state.position, nbrs)
    if limits.exclude:             # a list built afresh lists the excluded again
      nbrs = masked(nbrs, state.kind, search.format,
                    jnp.any(nbrs.reference_position != reference))
  pairs = nbrs.idx
  if physics.scheme == "kick_drift":
    d, drho_dt = split_rhs(state, pairs, physics, search.format, search.fluid_rows)
  else:
    d = rhs(state, pairs, physics, search.format, search.fluid_rows)
  dt_cfl = lax.stop_gradient(physics.cfl * d.dt_max)
  dt = jnp.minimum(dt_cfl, lax.stop_gradient(hl.t_target - state.time))
  if physics.scheme == "kick_drift":
    new, kicks_bounded = kick_drift_advance(state, d, drho_dt, dt, physics)
  elif physics.scheme == "symplectic":
    # the half step uses the lists of t^n: it moves particles by dt v / 2, well inside
    # the skin that the next step's update checks
    half = symplectic_half(state, d, dt, physics)
    new = symplectic_advance(
        state, half, rhs(half, pairs, physics, search.format, search.fluid_rows), dt,
        physics)
  else:
    new = advance(state, d, dt, physics)
  # the tank's bound (walls.confine), after the damping zones' factor (a factor in
  # [0, 1] on the velocity: the order does not change either)
  new, confined = walls.bound(state, new, physics)
  if physics.scheme == "kick_drift":
    confined = confined + kicks_bounded
  if limits.exclude:               # a particle out of its band or the domain: excluded
    new = health_mod.exclude(new, limits, physics)
    nbrs = masked(nbrs, new.kind, search.format, jnp.any(new.kind != state.kind))
  hl = health_mod.check(hl, new, dt_cfl, limits, physics, t_prev=state.time)
  return new, nbrs, hl.replace(rebuilds=hl.rebuilds + rebuilt.astype(jnp.int32),
                               confined=hl.confined + confined)


def masked(nbrs, kind, layout: str, when):
  """``nbrs`` with its pairs of excluded particles made padding
  (neighbours.without_excluded) where ``when`` ([] bool), else as it is (jittable).

  Under ``health.exclude`` the list a step carries holds that mask, so that no pass over
  the pairs sees an excluded particle: it is redone only where the list was built afresh
  (``step``, ``make_batched_step``; the driver's host allocations, driver.Runner.allocate)
  or a particle was excluded, not every step (a gather over every slot: measured 18-27 %
  of a two-phase step, docs/robustness.md)."""
  return dataclasses.replace(nbrs, idx=lax.cond(
      when, lambda idx: neighbours.without_excluded(idx, kind, layout), lambda idx: idx,
      nbrs.idx))


def is_active(state: ParticleState, hl) -> jnp.ndarray:
  """True while a run has not reached its target time and no health check has failed
  (for a batch: while any of its runs has not)."""
  return jnp.any((state.time < hl.t_target) & (hl.cause == 0))


# -- the time loop: a step function of the carry (state, nbrs, hl), and one rollout --

def make_step(physics: Physics, search, limits: health_mod.Limits) -> Callable:
  """step_fn(carry) -> carry, carry = (state, nbrs, hl): one ``step`` of ``physics``."""
  def step_fn(carry):
    return step(*carry, physics, search, limits)
  return step_fn


def make_batched_step(physics: Physics, search, limits: health_mod.Limits) -> Callable:
  """The step of a batch of runs: carry leaves and ``physics`` have a leading axis C.

  One vmapped ``step`` of every member, with one neighbour-rebuild decision for the
  batch (neighbours.NeighbourSearch.needs_rebuild: every member's list is rebuilt when
  any particle of any member has moved beyond half the skin; under a plain vmap
  jax-md's test is a select and every member would rebuild at every step, and a list
  rebuilt early is still exact); a member that has reached its target or failed a health
  check keeps its state while the others go on. Under ``health.exclude`` each member
  goes on with the list its step returns, whose pairs of a particle it excluded are
  padding from that step on (``masked``), as in one run.
  """
  vstep = jax.vmap(lambda st, nb, hl, ph: step(st, nb, hl, ph, search, limits,
                                               update_lists=False))
  vrebuild = jax.vmap(search.rebuild)

  def step_fn(carry):
    st, nb, hl = carry
    rebuilt = search.needs_rebuild(st.position, nb)
    nb = lax.cond(rebuilt, vrebuild, lambda pos, nb: nb, st.position, nb)
    if limits.exclude:             # the rebuilt lists list the excluded again
      nb = jax.vmap(lambda n, k: masked(n, k, search.format, rebuilt))(nb, st.kind)
    active = jax.vmap(is_active)(st, hl)
    new_st, new_nb, new_hl = vstep(st, nb, hl, physics)
    new_hl = new_hl.replace(rebuilds=new_hl.rebuilds + rebuilt.astype(jnp.int32))
    keep = lambda new, old: jnp.where(
        active.reshape(active.shape + (1,) * (new.ndim - 1)), new, old)
    if limits.exclude:             # a member's step masks the pairs of what it excluded
      nb = jax.tree.map(keep, new_nb, nb)
    return jax.tree.map(keep, new_st, st), nb, jax.tree.map(keep, new_hl, hl)

  return step_fn


def steps(step_fn: Callable, carry, length: int, checkpoint: bool = False):
  """``length`` calls of ``step_fn`` in one lax.scan, each skipped (``lax.cond``) once
  ``is_active`` is false, so the state of a first failure is kept. With ``checkpoint``
  each step is a ``jax.checkpoint``: reverse mode keeps one carry per step instead of
  every pair intermediate."""
  if checkpoint:
    step_fn = jax.checkpoint(step_fn)

  def body(carry, _):
    return lax.cond(is_active(carry[0], carry[2]), step_fn, lambda c: c, carry), None

  return lax.scan(body, carry, None, length=length)[0]


def rollout(step_fn: Callable, carry, times, length: int, save: Callable | None = None,
            checkpoint: bool = False):
  """The package's time loop: for each instant t of ``times`` [T], the health record's
  target becomes t, up to ``length`` steps of ``step_fn`` run (``steps``: the last step
  lands on t, the rest are skipped), and ``save(carry)`` records what the caller asks
  for (any pytree, stacked over the instants; the driver's probes, calibration's probe
  series). Pure: jit, vmap or differentiate it as you need.

  Returns (carry, saved). ``length`` bounds the steps per instant: a run that needs more
  ends short of its instant (``state.time < t``), which the caller checks at every
  instant, not only the last (save the time beside what it records: a run short of one
  instant can reach the later ones with the steps it has to spare there; the driver
  calls it again from there, calibration grows ``length``). With ``checkpoint`` every
  interval and every step is a ``jax.checkpoint``: reverse mode stores one carry per
  instant and one per step of the interval being replayed (memory grows with T + length,
  not T x length x pairs).
  """
  save = save or (lambda carry: ())

  def interval(carry, t):
    state, nbrs, hl = carry
    hl = hl.replace(t_target=jnp.broadcast_to(t, jnp.shape(hl.t_target)).astype(
        hl.t_target.dtype))
    carry = steps(step_fn, (state, nbrs, hl), length, checkpoint)
    return carry, save(carry)

  if checkpoint:
    interval = jax.checkpoint(interval)
  return lax.scan(interval, carry, jnp.asarray(times))


def run_steps(state: ParticleState, nbrs, hl, physics: Physics, search,
              limits: health_mod.Limits, length: int, checkpoint_steps: bool = False):
  """``length`` steps of one lax.scan towards ``hl.t_target`` (``steps`` of
  ``make_step``; pure: jit or differentiate it as you need). Returns (state, nbrs, hl)."""
  return steps(make_step(physics, search, limits), (state, nbrs, hl), length,
               checkpoint_steps)


def make_chunk(search, length: int, limits: health_mod.Limits) -> Callable:
  """chunk(state, nbrs, hl, physics) -> (state, nbrs, hl): a ``rollout`` of at most
  ``length`` steps to the one instant hl.t_target, jitted (the driver calls it until
  the instant is reached).

  The physics is an argument, not a constant of the compiled code: one executable serves
  every set of coefficients (gas_alpha, delta, visc_alpha, cfl, ...) with the same static
  fields (dim, h, wall model, ...), which are part of its pytree structure.
  """

  @compiler.jit
  def chunk(state, nbrs, hl, physics):
    carry, _ = rollout(make_step(physics, search, limits), (state, nbrs, hl),
                       jnp.reshape(hl.t_target, (1,)), length)
    return carry

  return chunk
