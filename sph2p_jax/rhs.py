"""The right-hand side: rhs(state, pairs, physics) -> Derivatives. Pure and jittable.

``pairs`` holds particle indices in one of jax-md's layouts; entries equal to N (the
particle count) are padding. "ordered_sparse" ([2, P], jax-md OrderedSparse, the paper's
pair-wise evaluation): every pair appears once and its antisymmetric contribution is
applied to both particles (scatter-adds). "sparse" ([2, P]): both orders, the first index
receives. "dense" ([N, K]): row a lists a's neighbours and rates are row sums, so no
scatter is needed, at the price of evaluating each pair twice.

Walls are fixed particles; what a fluid-wall pair computes is the wall model's
(walls.py: "mirror" and "adami", the generalised wall of Adami et al. 2012 per neighbour
or per wall particle, or "dbc", dynamic boundary particles whose density evolves by eq. 3
and whose pressure is the water EOS). Walls receive no acceleration. The adami wall
pressure and the "antuono" density gradient (continuity.py) are sums over the pairs,
taken in a pass before the rates.
"""
from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from sph2p_jax import continuity, eos, kernel, momentum, shifting, walls
from sph2p_jax.params import Physics
from sph2p_jax.state import AIR, BOUNDARY, FLUID, ParticleState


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


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class ParticleFields:
  """Per-particle EOS quantities: rest density, gamma, c0, B [Pa], pressure [Pa], sound
  speed [m/s]."""
  rho0: jax.Array
  gamma: jax.Array
  c0: jax.Array
  B: jax.Array
  pressure: jax.Array
  sound_speed: jax.Array


def particle_fields(state: ParticleState, physics: Physics) -> ParticleFields:
  """EOS per particle (eq. 9-11, without the cohesion constant, which acts in pairs)."""
  boundary = state.kind == BOUNDARY
  if physics.two_phase:
    air = (state.phase == AIR) & ~boundary
    rho0 = jnp.where(air, physics.rho0_air, physics.rho0_water)
    gamma = jnp.where(air, physics.gamma_air, physics.gamma_water)
    c0 = jnp.where(air, physics.c0_air, physics.c0_water)
    B = jnp.where(air, physics.B_air, physics.B)
  else:
    rho0, gamma, c0 = physics.rho0_water, physics.gamma_water, physics.c0_water
    B = physics.B
  density = jnp.where(boundary, jnp.maximum(state.density, physics.rho0_water),
                      state.density)
  p = eos.tait_pressure(density, rho0, B, gamma, physics.p_background)
  c = eos.sound_speed(density, rho0, B, gamma)
  shape = state.density.shape
  return ParticleFields(jnp.broadcast_to(rho0, shape), jnp.broadcast_to(gamma, shape),
                        jnp.broadcast_to(c0, shape), jnp.broadcast_to(B, shape), p, c)


def rhs(state: ParticleState, pairs: jax.Array, physics: Physics,
        layout: str | bool = "ordered_sparse") -> Derivatives:
  """Continuity (eq. 3-4) and momentum (eq. 5-8) rates for every particle.

  layout: "ordered_sparse" (pairs [2, P], each pair once, applied to both),
  "sparse" (pairs [2, P], both orders, applied to the first) or "dense" (pairs [N, K],
  row a lists a's neighbours; rates summed along rows, no scatter). True/False stand for
  ordered_sparse/sparse.
  """
  if layout is True or layout is False:
    layout = "ordered_sparse" if layout else "sparse"
  fields = particle_fields(state, physics)
  rates, mu_max = pair_sums(state, fields, pairs, physics, layout)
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


def pair_sums(state, fields, pairs, physics: Physics, layout: str):
  """Summed pair rates [N, 1 + d] (drho/dt, then du/dt without gravity; with shifting
  on, then grad C [d], div r and grad C_wall [d], [N, 2 + 3 d]) and max |mu|."""
  n = state.n
  per = _per_particle(state, fields)
  if physics.wall_model == "adami":      # the wall pressure from the fluid (walls.py)
    per.update(walls.adami_pressure(per, pairs, physics, layout, n))
  if physics.diffusion == "antuono":     # the renormalised density gradient
    per["grad_rho"] = continuity.density_gradient(per, pairs, layout, n, physics)
  take = lambda idx: jax.tree.map(lambda v: v[idx], per)
  if layout == "dense":
    b = pairs
    valid = b < n
    A = jax.tree.map(lambda v: v[:, None], per)
    t = _pair_rates(A, take(jnp.where(valid, b, 0)), valid, physics, both=False)
    sums, mu_rows = row_sums_and_max(tuple(t["rates_a"]), t["mu"])
    return jnp.stack(sums, axis=1), max_of(mu_rows)
  a, b = pairs[0], pairs[1]
  valid = (a < n) & (b < n)
  a = jnp.where(valid, a, 0)
  b = jnp.where(valid, b, 0)
  both = layout == "ordered_sparse"
  t = _pair_rates(take(a), take(b), valid, physics, both=both)
  rates = jax.ops.segment_sum(jnp.stack(t["rates_a"], axis=-1), a, num_segments=n)
  if both:
    rates = rates + jax.ops.segment_sum(jnp.stack(t["rates_b"], axis=-1), b, num_segments=n)
  return rates, max_of(t["mu"])


@jax.custom_jvp
def row_sums_and_max(cols: tuple, mu):
  """(row sums of each [N, K] array in cols, row max of mu [N, K]) in one reduction.

  One variadic ``lax.reduce`` instead of a sum per column and a max: XLA on CPU then
  evaluates the whole pair chain in one fused kernel over the rows, where separate
  reductions made it store the gathered fields and intermediates as [N, K] arrays and
  recompute the chain for the max (measured 2.3x on a float64 step, 1.7x float32
  two-phase; docs/performance.md). Derivatives: the sums are linear; the max carries
  none (it only sets the time step, which is held fixed, ``stop_gradient``).
  """
  zero = jnp.zeros((), mu.dtype)

  def combine(xs, ys):
    return (tuple(x + y for x, y in zip(xs[:-1], ys[:-1]))
            + (jnp.maximum(xs[-1], ys[-1]),))

  out = jax.lax.reduce(tuple(cols) + (mu,), (zero,) * (len(cols) + 1), combine, (1,))
  return tuple(out[:-1]), out[-1]


@row_sums_and_max.defjvp
def _row_sums_and_max_jvp(primals, tangents):
  cols, mu = primals
  dcols, _ = tangents
  sums, mu_rows = row_sums_and_max(cols, mu)
  return (sums, mu_rows), (tuple(jnp.sum(d, axis=1) for d in dcols),
                           jnp.zeros_like(mu_rows))


def max_of(x, initial=0.0):
  """max(initial, max(x)) of a 1-D array, as a row reduction over blocks of 128.

  XLA on CPU rewrites a long reduction into a reduce-window tree that costs about 0.2 ms
  per call at 7,000 elements; reducing the rows of a [n/128, 128] view is fused and
  vectorised."""
  x = jnp.ravel(x)
  pad = (-x.size) % 128
  x = jnp.concatenate([x, jnp.full((pad,), initial, x.dtype)]) if pad else x
  return jnp.max(jnp.max(x.reshape(-1, 128), axis=1, initial=initial), initial=initial)


def _pair_rates(A: dict, B: dict, valid, physics: Physics, both: bool) -> dict:
  """Per-pair rates from the gathered particle fields of a and b (any leading shape)."""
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
  rho_a, rho_b = A["rho"], B["rho"]
  inv_a, inv_b = A["inv_rho"], B["inv_rho"]
  m_a, m_b = A["m"], B["m"]
  vol_a, vol_b = A["vol"], B["vol"]
  inv_d = 1.0 / (r2 + eta2)                      # the pair's one division (eq. 4, 8)
  cbar = 0.5 * (A["c0"] + B["c0"])
  fluid_pair = ~bd_a & ~bd_b
  if physics.two_phase:
    same_phase = A["air"] == B["air"]
    # gas with gas, the mirror copy of a gas particle included (dbc walls are water)
    gas_gas = (A["air"] & B["air"] & ~(bd_a & bd_b)).astype(r2.dtype)
    diffuse = (fluid_pair & same_phase).astype(r2.dtype)
  else:
    diffuse = fluid_pair.astype(r2.dtype)

  rho_hydro = rho_hydro_ba = 0.0
  if physics.diffusion == "fourtakas":
    rho_hydro = continuity.hydrostatic_density_difference(
        A["rho0"], A["B"], A["gamma"], g_dot_r)
    rho_hydro_ba = -rho_hydro   # same phase (diffusion acts within a phase only)
  elif physics.diffusion == "antuono":
    rho_hydro = continuity.linear_density_difference(A["grad_rho"], B["grad_rho"], r)
    rho_hydro_ba = -rho_hydro
  drho_a, drho_b = continuity.pair_terms(
      rho_a=rho_a, rho_b=rho_b, vol_a=vol_a, vol_b=vol_b, F=F, ur=ur, r2=r2, inv_d=inv_d,
      cbar=cbar, diffuse=diffuse, delta=physics.delta, h=h,
      rho_hydro=rho_hydro, rho_hydro_ba=rho_hydro_ba)

  x = momentum.pressure_term(A["p"], B["p"], inv_a, inv_b, physics.pressure_form)
  if physics.two_phase:
    alpha_a = jnp.where(A["air"], physics.visc_alpha_air, physics.visc_alpha)
    alpha_b = jnp.where(B["air"], physics.visc_alpha_air, physics.visc_alpha)
    pi, mu = momentum.viscosity_term(
        ur=ur, inv_d=inv_d, cbar=cbar, rho_a=rho_a, rho_b=rho_b, visc_alpha=alpha_a,
        visc_beta=physics.visc_beta, h=h, inv_rho_a=inv_a, inv_rho_b=inv_b,
        c_a=A["c0"], c_b=B["c0"], mixed=A["air"] != B["air"], alpha_a=alpha_a,
        alpha_b=alpha_b, form=physics.viscosity_form)
  else:
    pi, mu = momentum.viscosity_term(ur=ur, inv_d=inv_d, cbar=cbar, rho_a=rho_a,
                                     rho_b=rho_b, visc_alpha=physics.visc_alpha,
                                     visc_beta=physics.visc_beta, h=h,
                                     form=physics.viscosity_form)
  x = x + walls.slip(pi, fluid_pair, physics)
  if physics.two_phase:
    x = x + momentum.cohesion_term(physics.cohesion_pressure, inv_a, inv_b, gas_gas)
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
