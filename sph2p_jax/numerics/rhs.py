"""The right-hand side: rhs(state, pairs, physics) -> Derivatives. Pure and jittable.

``pairs`` holds particle indices in one of jax-md's layouts; entries equal to N (the
particle count) are padding. "ordered_sparse" ([2, P], jax-md OrderedSparse, the paper's
pair-wise evaluation): every pair appears once and its antisymmetric contribution is
applied to both particles (scatter-adds). "sparse" ([2, P]): both orders, the first index
receives. "dense" ([N, K]): row a lists a's neighbours and rates are row sums, so no
scatter is needed, at the price of evaluating each pair twice (the two-phase loop on the
CPU takes a row's slots in groups of 8: reductions.ROW_LANES).

Walls are fixed particles; what a fluid-wall pair computes is the wall model's
(walls.py: "mirror" and "adami", the generalised wall of Adami et al. 2012 per neighbour
or per wall particle, "mdbc", boundary particles whose density is extrapolated from a
ghost node in the fluid, or "dbc", dynamic boundary particles whose density evolves by
eq. 3 and whose pressure is the water EOS). Walls receive no acceleration. The adami
wall pressure, the mdbc wall density (over the ghost nodes' rows, which the list holds
after the particles' under mdbc) and the "antuono" density gradient (continuity.py) are
sums over the pairs, taken in a pass before the rates.

This module is the pair loop, not the equations: per pair it forms the geometry (r,
kernel gradient, what each side is as the fluid sees it, walls.seen_by_fluid) and asks
continuity.pair_rates (eq. 3-4) and momentum.pair_factor (eq. 5-8) for their terms,
each of which decides which of its terms apply to the pair; the per-particle fields are
eos.particle_fields (eq. 9-11), the time-step limit timestep.py (eq. 14), the fused
reductions reductions.py.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sph2p_jax.physics import continuity, kernel, momentum, motion, shifting, walls
from sph2p_jax.physics.eos import particle_fields
from sph2p_jax.physics.params import Physics
from sph2p_jax.numerics import neighbours
from sph2p_jax.numerics.reductions import grouped, max_of, row_groups, row_sums_and_max
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, ParticleState
from sph2p_jax.numerics.timestep import time_step_limit


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Derivatives:
  """drho_dt [N] kg/m^3/s; accel [N, d] m/s^2 (zero on boundaries); dt_max [] s, the
  stable step before the CFL factor: min(force, acoustic, viscous limits) (eq. 14).
  With particle shifting on (shifting.py), grad_c [N, d] 1/m, the concentration
  gradient, div_r [N], the position divergence, and grad_wall [N, d], the walls' part
  of grad_c; else None."""
  drho_dt: jax.Array
  accel: jax.Array
  dt_max: jax.Array
  grad_c: jax.Array | None = None
  div_r: jax.Array | None = None
  grad_wall: jax.Array | None = None


def rhs(state: ParticleState, pairs: jax.Array, physics: Physics,
        layout: str | bool = "ordered_sparse", fluid_rows: int | None = None) -> Derivatives:
  """Continuity (eq. 3-4) and momentum (eq. 5-8) rates for every particle.

  layout: "ordered_sparse" (pairs [2, P], each pair once, applied to both),
  "sparse" (pairs [2, P], both orders, applied to the first) or "dense" (pairs [N, K],
  row a lists a's neighbours; rates summed along rows, no scatter). True/False stand for
  ordered_sparse/sparse. fluid_rows (dense only; the search's ``fluid_rows``): the
  particles are the fluid's first that many and then the walls', so the pair loop runs
  over the fluid rows alone (a wall's rates are not used but under DBC) and the adami
  wall pressure over the wall rows alone: the same rates, fewer slots.
  """
  layout = _layout(layout)
  fields = particle_fields(state, physics)
  rates, mu_max = pair_sums(state, fields, pairs, physics, layout, fluid_rows)
  return _derivatives(state, fields, rates, mu_max, physics)


def split_rhs(state: ParticleState, pairs: jax.Array, physics: Physics,
              layout: str | bool = "ordered_sparse", fluid_rows: int | None = None):
  """The rates of ``rhs`` and the density rate at other velocities, for the kick-drift
  scheme (integrator.py): (d, drho_dt), d = rhs(state, ...) and drho_dt(velocity) the
  continuity rate [N] (eq. 3-4) at the state's positions and densities with the
  particles' velocities replaced by ``velocity`` [N, d] (walls: theirs as given).

  Eq. 3 is linear in the velocities and eq. 4 does not depend on them, so
  drho_dt(v) = d.drho_dt + (eq. 3 of the velocity change v - state.velocity): one
  pass of rhs and a second pass over the pairs of eq. 3's term alone (positions,
  volumes and the velocity change gathered; the wall model's fields and pass from the
  first). drho_dt(state.velocity) is rhs's rate to round-off (tests/test_rhs.py).
  """
  layout = _layout(layout)
  fields = particle_fields(state, physics)
  per, fluid = _wall_pass(state, fields, pairs, physics, layout, fluid_rows)
  rates, mu_max = _sums(state, per, fluid, pairs, physics, layout)
  d = _derivatives(state, fields, rates, mu_max, physics)

  def drho_dt(velocity):
    dv = velocity - state.velocity
    moved = {**per, "v": tuple(dv[:, i] for i in range(dv.shape[1]))}
    # a barrier, so that XLA does not merge the two passes' gathers of the same fields:
    # merged, they are stored as [rows, K] arrays for both loops to read (measured 2.6x
    # a Verlet step at 35,640 particles, on shared cores; 1.6x with the barrier)
    moved, rows = jax.lax.optimization_barrier((moved, pairs))
    change = _sums(state, moved, fluid, rows, physics, layout, "velocity")[0][:, 0]
    if physics.wall_model != "dbc":
      change = jnp.where(state.kind == FLUID, change, 0.0)
    return d.drho_dt + change
  return d, drho_dt


def _derivatives(state, fields, rates, mu_max, physics: Physics) -> Derivatives:
  """Derivatives from the summed pair rates (pair_sums' columns) and max |mu|."""
  d = state.dim
  drho, acc = rates[:, 0], rates[:, 1:1 + d]
  grad_c = div_r = grad_wall = None
  if physics.shifting != "none":
    grad_c, div_r, grad_wall = (rates[:, 1 + d:1 + 2 * d], rates[:, 1 + 2 * d],
                                rates[:, 2 + 2 * d:2 + 3 * d])
  fluid = state.kind == FLUID
  if physics.wall_model != "dbc":
    drho = jnp.where(fluid, drho, 0.0)     # only dynamic boundaries evolve a density
  acc = jnp.where(fluid[:, None], acc + physics.gravity, 0.0)
  return Derivatives(drho, acc, time_step_limit(state, fields, acc, mu_max, physics),
                     grad_c, div_r, grad_wall)


def wall_values(state: ParticleState, pairs: jax.Array, physics: Physics,
                layout: str | bool = "ordered_sparse",
                fluid_rows: int | None = None) -> tuple[jax.Array, jax.Array]:
  """(density [N] kg/m^3, pressure [N] Pa) of every particle as the pair loop takes them,
  for output (a snapshot's walls; pairs, layout and fluid_rows as ``rhs``).

  A fluid particle's are its own (eq. 9-11). A wall particle's are its wall model's:
  "adami", the wall pressure of eq. 27 from the water within 2 h (two-phase, from the
  air where no water is that near; where neither is, the wall's own EOS pressure), beside
  the wall's own density (the model takes the fluid's density per pair); "mdbc", the
  density extrapolated from its ghost node and its water-EOS pressure; "dbc", its own
  evolved density and pressure. "mirror" mirrors each fluid neighbour's pressure per
  pair, so a wall particle has no one value: its own (rho0, the background pressure).
  """
  fields = particle_fields(state, physics)
  per, _ = _wall_pass(state, fields, pairs, physics, _layout(layout), fluid_rows)
  wall = state.kind == BOUNDARY
  density = jnp.where(wall, per["rho_wall"], state.density) if "rho_wall" in per \
      else state.density
  pressure = fields.pressure
  if "p_wall" in per:
    p_wall = jnp.where(per["has_wall"], per["p_wall"], pressure)
    if "p_wall_air" in per:
      p_wall = jnp.where(per["has_wall"], p_wall,
                         jnp.where(per["has_wall_air"], per["p_wall_air"], pressure))
    pressure = jnp.where(wall, p_wall, pressure)
  return density, pressure


def _layout(layout: str | bool) -> str:
  """A layout's name; True / False stand for ordered_sparse / sparse."""
  if layout is True or layout is False:
    return "ordered_sparse" if layout else "sparse"
  return layout


def _per_particle(state, fields) -> dict:
  """The fields a pair reads, per particle; 1/rho and m/rho here save divisions per pair.

  Vectors are tuples of their components ([N] each): the pair arithmetic is then
  elementwise on [N, K] (or [P]) arrays, which XLA fuses into one loop with the gathers,
  where a reduction over a trailing axis of size d would end a fusion and store its
  operands (measured: the trailing-axis form kept about ten [N, K] intermediates)."""
  inv_rho = 1.0 / state.density
  comp = lambda v: tuple(v[:, i] for i in range(v.shape[1]))
  return {"x": comp(state.position), "v": comp(state.velocity), "rho": state.density,
          "inv_rho": inv_rho, "vol": state.mass * inv_rho,
          "m": state.mass, "p": fields.pressure, "c0": fields.c0, "rho0": fields.rho0,
          "gamma": fields.gamma, "B": fields.B, "bd": state.kind == BOUNDARY,
          "air": state.phase == AIR}


def pair_sums(state, fields, pairs, physics: Physics, layout: str,
              fluid_rows: int | None = None):
  """Summed pair rates [N, 1 + d] (drho/dt, then du/dt without gravity; with shifting
  on, then grad C [d], div r and grad C_wall [d], [N, 2 + 3 d]) and max |mu|
  (fluid_rows as ``rhs``: the wall rows' rates are then 0)."""
  per, fluid = _wall_pass(state, fields, pairs, physics, layout, fluid_rows)
  return _sums(state, per, fluid, pairs, physics, layout)


def _sums(state, per, fluid, pairs, physics: Physics, layout: str, parts: str = "all"):
  """pair_sums over the fields ``per`` (the wall pass taken), of the terms ``parts``:
  "all", or "velocity" (eq. 3's velocity term alone: one column, drho/dt; max |mu| 0)."""
  n = state.n
  per = dict(per)
  if physics.diffusion == "antuono" and parts == "all":   # the renormalised gradient
    per["grad_rho"] = continuity.density_gradient(per, pairs, layout, n, physics,
                                                  rows=fluid)
  take = lambda idx: jax.tree.map(lambda v: v[idx], per)
  if layout == "dense":
    rows = fluid or slice(0, n)
    b = pairs[rows]
    lanes = row_groups(physics.two_phase)
    if lanes:                      # the slots in groups of 8, two-phase (reductions.py)
      b = grouped(b, lanes, n)
    valid = b < n
    A = jax.tree.map(lambda v: v[rows].reshape((-1,) + (1,) * (b.ndim - 1)), per)
    t = _pair_rates(A, take(jnp.where(valid, b, 0)), valid, physics, both=False,
                    parts=parts)
    sums, mu_rows = row_sums_and_max(tuple(t["rates_a"]), t["mu"])
    return neighbours.rows_into(jnp.stack(sums, axis=1), rows, n), max_of(mu_rows)
  a, b = pairs[0], pairs[1]
  valid = (a < n) & (b < n)
  a = jnp.where(valid, a, 0)
  b = jnp.where(valid, b, 0)
  both = layout == "ordered_sparse"
  t = _pair_rates(take(a), take(b), valid, physics, both=both, parts=parts)
  rates = jax.ops.segment_sum(jnp.stack(t["rates_a"], axis=-1), a, num_segments=n)
  if both:
    rates = rates + jax.ops.segment_sum(jnp.stack(t["rates_b"], axis=-1), b, num_segments=n)
  return rates, max_of(t["mu"])


def _wall_pass(state, fields, pairs, physics: Physics, layout: str,
               fluid_rows: int | None):
  """The per-particle fields with the wall model's pass over the pairs taken (adami: the
  wall pressure, mdbc: the wall density: walls.py), and the fluid rows' slice (dense lists
  of the fluid, then the walls; else None)."""
  n = state.n
  fluid = wall = None
  if layout == "dense" and fluid_rows is not None and physics.wall_model != "dbc":
    fluid, wall = slice(0, fluid_rows), slice(fluid_rows, n)
  per = _per_particle(state, fields)
  if motion.accelerates(physics):        # a_w of eq. 27 for the wall pressure (walls.py)
    a_w = motion.wall_acceleration(state, state.time, physics)
    per["aw"] = tuple(a_w[:, i] for i in range(a_w.shape[1]))
  if physics.wall_model == "adami":      # the wall pressure from the fluid (walls.py)
    per.update(walls.adami_pressure(per, pairs, physics, layout, n, rows=wall))
  if physics.wall_model == "mdbc":       # the wall density from the ghost nodes (walls.py)
    if wall is None or pairs.shape[0] != 2 * n - fluid_rows:
      raise ValueError(
          "walls.model = \"mdbc\" needs a dense list of the fluid, then the walls, with "
          f"a row for each wall's ghost node ({n} particles of which "
          f"{fluid_rows} fluid: {2 * n - (fluid_rows or 0)} rows; this list has "
          f"{pairs.shape[0]}, format {layout!r}): make the search with "
          "api.make_search(scene)")
    per.update(walls.mdbc_density(per, pairs, physics, n, fluid_rows))
  return per, fluid


def _pair_rates(A: dict, B: dict, valid, physics: Physics, both: bool,
                parts: str = "all") -> dict:
  """Per-pair rates from the gathered particle fields of a and b (any leading shape);
  parts as ``_sums``."""
  h, eta2 = physics.h, physics.eta2
  bd_a, bd_b = A["bd"], B["bd"]
  r = tuple(xa - xb for xa, xb in zip(A["x"], B["x"]))
  r2 = sum(ri * ri for ri in r)
  # listed pairs reach 2h + skin: the time-step limit must see only those inside 2h
  live = (valid & ~(bd_a & bd_b) & (r2 < (kernel.SUPPORT * h) ** 2)).astype(r2.dtype)
  F = kernel.gradient_factor(r2, h, physics.dim) * live
  if physics.shifting != "none":      # every neighbour in grad C, own phase in div r
    own = ((A["air"] == B["air"]) | bd_a | bd_b).astype(r2.dtype)
    shift_a, shift_b = shifting.pair_terms(A["vol"], B["vol"], F, r, r2, own,
                                           bd_a.astype(r2.dtype), bd_b.astype(r2.dtype))
  g_dot_r = sum(physics.gravity[i] * ri for i, ri in enumerate(r))
  A, B = walls.seen_by_fluid(A, B, g_dot_r, physics)
  u = tuple(va - vb for va, vb in zip(A["v"], B["v"]))
  ur = sum(ui * ri for ui, ri in zip(u, r))
  inv_d = 1.0 / (r2 + eta2)                      # the pair's one division (eq. 4, 8)
  cbar = 0.5 * (A["c0"] + B["c0"])
  if parts == "velocity":          # eq. 3's term of the velocities in A, B["v"] alone
    drho_a, drho_b = continuity.velocity_rates(A, B, F, ur, physics)
    out = {"rates_a": (drho_a,), "mu": jnp.zeros_like(r2)}
    if both:
      out["rates_b"] = (drho_b,)
    return out
  drho_a, drho_b = continuity.pair_rates(A, B, F, ur, r, r2, inv_d, cbar, g_dot_r, physics)
  x, mu = momentum.pair_factor(A, B, ur, inv_d, cbar, physics)
  m_a, m_b = A["m"], B["m"]
  xF = x * F                                     # P_ab grad_a W_ab = xF r, per unit masses
  out = {"rates_a": (drho_a,) + tuple(-m_b * xF * ri for ri in r),
         "mu": jnp.abs(mu) * live}
  if both:
    out["rates_b"] = (drho_b,) + tuple(m_a * xF * ri for ri in r)
  if physics.shifting != "none":
    out["rates_a"] = out["rates_a"] + shift_a
    if both:
      out["rates_b"] = out["rates_b"] + shift_b
  return out
