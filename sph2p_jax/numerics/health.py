"""Health checks carried through the rollout, so that no run fails silently.

Every step sets a cause bit when:
  NONFINITE    a position, velocity or density is NaN or Inf;
  DENSITY      a fluid density leaves its band: rho/rho0 outside [rho_min, rho_max] of
               its phase (defaults: water 0.8-1.25, air 0.3-3.0; see Limits);
  OUTSIDE      a fluid particle is outside the domain (the tank plus its wall layers);
  DT_COLLAPSE  the CFL time step falls below ``dt_floor`` x the first step's value;
  EXCLUDED_MAX more than ``exclude_max`` of the fluid particles have been excluded.
The first failing step, its time and cause are kept, and the integrator stops stepping,
so the state at hand is the state of the failure.

With ``Limits.exclude`` (the scene's ``health.exclude``) a fluid particle that fails the
DENSITY or OUTSIDE check is excluded instead (``exclude``: DualSPHysics' excluded
particles, RhopOut and PartsOut): its kind becomes EXCLUDED, its velocity zero, its
density and position stay those it failed with, and the search's lists no longer hand it
to any pass over the pairs (neighbours.without_excluded), so it neither moves nor acts;
the run stops (EXCLUDED_MAX) once more than ``exclude_max`` of the fluid is out. A
non-finite value always stops the run. Neighbour overflow is checked by the
driver after each chunk (it is recoverable: the chunk is redone with a larger list).
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from sph2p_jax.physics.state import AIR, BOUNDARY, EXCLUDED, FLUID

NONFINITE, DENSITY, OUTSIDE, DT_COLLAPSE, NEIGHBOUR_OVERFLOW, EXCLUDED_MAX = 1, 2, 4, 8, 16, 32
CAUSES = {NONFINITE: "non-finite value (NaN/Inf)", DENSITY: "density outside its band",
          OUTSIDE: "particle outside the domain", DT_COLLAPSE: "time step collapsed",
          NEIGHBOUR_OVERFLOW: "neighbour list overflow",
          EXCLUDED_MAX: "more fluid particles excluded than health.exclude_max allows"}


@dataclasses.dataclass(frozen=True)
class Limits:
  """Thresholds (static). lo/hi [d]: domain corners [m]; bands are rho/rho0 ratios;
  exclude: a particle out of its band or the domain is excluded, not a stop; exclude_max:
  the fraction of the fluid particles that may be excluded before the run stops."""
  lo: tuple
  hi: tuple
  water_band: tuple = (0.8, 1.25)
  air_band: tuple = (0.3, 3.0)
  dt_floor: float = 1e-3
  exclude: bool = False
  exclude_max: float = 0.005


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Health:
  """Carried through the scan: t_target [] s; dt_first [] s (0 until the first step);
  dt_min [] s; cause [] int32 bitmask of the first failure (0: healthy);
  bad_step [] int32; bad_time [] s; rebuilds [] int32: neighbour-list rebuilds made
  by the steps this record has followed (a counter for the cost of a run, not a
  check); confined [] int32: the particle-steps in which walls.confine put a particle
  back at its bound or, under the kick-drift, limited its kick into a face (a counter
  of how often the bound acted, resting contact included, not a check)."""
  t_target: jax.Array
  dt_first: jax.Array
  dt_min: jax.Array
  cause: jax.Array
  bad_step: jax.Array
  bad_time: jax.Array
  rebuilds: jax.Array
  confined: jax.Array

  def replace(self, **changes) -> "Health":
    return dataclasses.replace(self, **changes)


def initial(t_target, dtype=jnp.float32) -> Health:
  z = jnp.asarray(0.0, dtype)
  return Health(jnp.asarray(t_target, dtype), z, jnp.asarray(jnp.inf, dtype),
                jnp.asarray(0, jnp.int32), jnp.asarray(-1, jnp.int32), z,
                jnp.asarray(0, jnp.int32), jnp.asarray(0, jnp.int32))


def failing(state, limits: Limits, physics):
  """Per-particle cause bits [N] int32 for a state (jittable)."""
  fluid = state.kind == FLUID
  finite = (jnp.all(jnp.isfinite(state.position), axis=-1)
            & jnp.all(jnp.isfinite(state.velocity), axis=-1)
            & jnp.isfinite(state.density))
  if physics.two_phase:
    air = state.phase == AIR
    rho0 = jnp.where(air, physics.rho0_air, physics.rho0_water)
    lo_b = jnp.where(air, limits.air_band[0], limits.water_band[0])
    hi_b = jnp.where(air, limits.air_band[1], limits.water_band[1])
  else:
    rho0, (lo_b, hi_b) = physics.rho0_water, limits.water_band
  ratio = state.density / rho0
  bad_rho = fluid & ((ratio < lo_b) | (ratio > hi_b))
  lo = jnp.asarray(limits.lo, state.position.dtype)
  hi = jnp.asarray(limits.hi, state.position.dtype)
  outside = fluid & jnp.any((state.position < lo) | (state.position > hi), axis=-1)
  return (jnp.where(finite, 0, NONFINITE) + jnp.where(bad_rho, DENSITY, 0)
          + jnp.where(outside, OUTSIDE, 0)).astype(jnp.int32)


def exclude(state, limits: Limits, physics):
  """``state`` with every fluid particle that fails the DENSITY or OUTSIDE check (and
  holds no non-finite value) excluded: kind EXCLUDED, both velocity levels zero, both
  density levels the one it failed with, its position kept (jittable)."""
  bits = failing(state, limits, physics)
  out = ((bits & (DENSITY | OUTSIDE)) != 0) & ((bits & NONFINITE) == 0)
  zero = lambda v: jnp.where(out[:, None], 0.0, v)
  return state.replace(kind=jnp.where(out, EXCLUDED, state.kind).astype(state.kind.dtype),
                       velocity=zero(state.velocity), velocity_prev=zero(state.velocity_prev),
                       density_prev=jnp.where(out, state.density, state.density_prev))


def too_many_excluded(state, limits: Limits):
  """[] bool: more than ``exclude_max`` of the fluid particles (the excluded counted)
  are excluded (jittable)."""
  n_out = jnp.sum(state.kind == EXCLUDED)
  n_fluid = jnp.sum(state.kind != BOUNDARY)
  return n_out > limits.exclude_max * n_fluid


def check(hl: Health, state, dt_cfl, limits: Limits, physics, t_prev=None) -> Health:
  """Updates the record after one step (jittable). t_prev: the time before the step,
  reported when the step's own time is not finite (a NaN dt)."""
  dt_first = jnp.where(hl.dt_first > 0, hl.dt_first, dt_cfl)
  bits = failing(state, limits, physics)
  cause = sum(jnp.where(jnp.any((bits & bit) != 0), bit, 0)
              for bit in (NONFINITE, DENSITY, OUTSIDE))
  cause = cause | jnp.where(dt_cfl < limits.dt_floor * dt_first, DT_COLLAPSE, 0)
  if limits.exclude:
    cause = cause | jnp.where(too_many_excluded(state, limits), EXCLUDED_MAX, 0)
  cause = cause | jnp.where(jnp.isfinite(dt_cfl), 0, NONFINITE)
  first = (hl.cause == 0) & (cause != 0)
  return hl.replace(
      dt_first=dt_first, dt_min=jnp.minimum(hl.dt_min, dt_cfl),
      cause=jnp.where(hl.cause == 0, cause, hl.cause).astype(jnp.int32),
      bad_step=jnp.where(first, state.step, hl.bad_step),
      bad_time=jnp.where(first, state.time if t_prev is None else
                         jnp.where(jnp.isfinite(state.time), state.time, t_prev), hl.bad_time))


def describe(cause: int) -> str:
  names = [text for bit, text in CAUSES.items() if cause & bit]
  return ", ".join(names) if names else "healthy"


# Limits measured on the shipped scenes (docs/stability.md), named by ``advice``
DELTA_LIMIT_VERLET = 0.1    # the largest delta measured to run with verlet_steps > 10
# the largest cfl measured to run the Zhou scenes, by time.scheme (the Symplectic scheme
# ran two-phase at 0.4-0.5 with spurious pressure spikes and failed at 0.6)
CFL_LIMIT = {"verlet": 0.2, "symplectic": 0.2, "kick_drift": 0.7}


LONE_PARTICLES = 3   # failing particles up to this many are a lone drop's (``advice``)


def advice(cause: int, physics, limits: Limits | None = None,
           failing_count: int | None = None) -> list:
  """What to change after a failed check, from the limits measured in docs/stability.md
  (host-side, physics unbatched; [] when the run was inside them). cause: the bits;
  limits and failing_count (how many particles failed): for the advice on excluding."""
  delta, cfl = float(physics.delta), float(physics.cfl)
  out = []
  if (limits is not None and not limits.exclude and failing_count is not None
      and 0 < failing_count <= LONE_PARTICLES and cause & (DENSITY | OUTSIDE)
      and not cause & NONFINITE):
    out.append(f"{failing_count} particle(s) failed alone (a drop thrown off the flow?): "
               "health.exclude = true takes such particles out of the run and goes on, "
               "as DualSPHysics excludes them (RhopOut, PartsOut); summary.json lists "
               "them")
  if limits is not None and cause & EXCLUDED_MAX:
    out.append(f"more than health.exclude_max = {limits.exclude_max:g} of the fluid was "
               "excluded: the flow itself has left its band or the tank, not a lone "
               "drop; look at the excluded particles (kind 2 in the snapshots) before "
               "raising it")
  if (cause & DENSITY and physics.scheme == "verlet" and physics.verlet_steps > 10
      and delta > DELTA_LIMIT_VERLET * (1 + 1e-6)):   # float32's 0.1 is 0.1000000015
    out.append(f"physics.delta = {delta:.4g} is above {DELTA_LIMIT_VERLET:g}, the largest "
               "measured to run with an Euler step every 40 Verlet steps (this run: every "
               f"{physics.verlet_steps}; every 10 runs 0.25): the leapfrog amplifies the "
               "density diffusion (docs/stability.md, \"Density diffusion against the "
               "Euler interval\"); lower physics.delta, or set time.verlet_steps = 10, "
               "time.scheme = \"symplectic\" or time.scheme = \"kick_drift\"")
  limit = CFL_LIMIT[physics.scheme]
  if cause and cfl > limit * (1 + 1e-6):
    out.append(f"time.cfl = {cfl:.4g} is above {limit:g}, the largest measured to run "
               f"the Zhou scenes with time.scheme = \"{physics.scheme}\" "
               "(docs/stability.md, \"Where each method fails\"): lower time.cfl")
  return out


def offending_particles(state, limits: Limits, physics, max_ids: int = 10):
  """(ids of the first ``max_ids`` particles that fail a check, how many fail)
  (host-side)."""
  failed = np.flatnonzero(np.asarray(failing(state, limits, physics)))
  return failed[:max_ids].tolist(), int(failed.size)


def exclusion_causes(state, ids, limits: Limits, physics) -> list:
  """What excluded each particle of ``ids`` (host-side): the words of the checks its
  frozen density and position fail ("density outside its band", "particle outside the
  domain")."""
  ids = np.asarray(ids, int)
  kind = np.asarray(state.kind).copy()
  kind[ids] = FLUID                  # its frozen values, checked as the fluid's
  bits = np.asarray(failing(state.replace(kind=jnp.asarray(kind)), limits, physics))
  return [describe(int(bits[i]) & (DENSITY | OUTSIDE)) for i in ids]


class SimulationUnstable(RuntimeError):
  """Raised when a health check fails; ``diagnostic`` holds time, step, cause and ids;
  ``state`` the state of the failure where the raiser had it (the driver's), else None."""

  def __init__(self, diagnostic: dict, state=None):
    self.diagnostic = diagnostic
    self.state = state
    d = diagnostic
    # a differentiated rollout (calibrate) keeps neither its step count nor the ids
    # (driver.failure's step -1, no particles): said so, not printed as "step -1"
    step = (f"step {d['step']}" if d["step"] >= 0 else
            "step and particles not recorded in a differentiated rollout")
    super().__init__(
        f"simulation unstable at t = {d['time']:.6g} s ({step}): {d['cause']}"
        + (f"; particles {d['particles']}" if d["particles"] else "")
        + "".join(f"; {line}" for line in d.get("advice", ())))
