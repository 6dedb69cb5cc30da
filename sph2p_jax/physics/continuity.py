"""Continuity equation with delta-SPH density diffusion (paper eq. 3-4), per pair.

drho_a/dt = rho_a sum_b V_b u_ab . grad_a W_ab                                  (eq. 3)
          + 2 delta h sum_b V_b cbar_ab (rho_a - rho_b) r_ab . grad_a W_ab / (r_ab^2 + eta^2)   (eq. 4)

with V_b = m_b / rho_b. Eq. 4 is written with m_b (rho_a/rho_b - 1) = V_b (rho_a - rho_b)
and the dot product r_ab . grad_a W_ab that the printed equation drops (Molteni &
Colagrossi 2009). The diffusion term acts only between fluid particles of the same phase:
across the interface the 775:1 density jump is physical, not noise to smooth.

With ``diffusion = "fourtakas"`` (DualSPHysics' default density diffusion, Fourtakas et
al. 2019) the hydrostatic part of the density difference is not diffused, which removes the
spurious flow that eq. 4 drives in a column at rest; "molteni" is the paper's eq. 4.
With ``diffusion = "antuono"`` (the delta-SPH of Antuono et al. 2010 and Marrone et al.
2011) the linear part of the density field is not diffused: rho_a - rho_b is replaced by
    rho_a - rho_b - (grad rho^L_a + grad rho^L_b) . r_ab / 2,
with grad rho^L the renormalised gradient of ``density_gradient``, exact for a linear
field also where the kernel support is cut by a wall or a free surface. Eq. 4 and the
Fourtakas form diffuse a non-hydrostatic gradient there: beside a wall (where no wall
particle takes part in eq. 4) a pressure gradient dp/dn loses density at a rate of
about delta c0 dp/dn / c0^2, whatever h, which in an impact is hundreds of kPa/s.

The volume form of eq. 3 is used for every pair, boundaries included, so a wall particle
feels an approaching air particle as much as a water particle of the same volume.
"""
from __future__ import annotations

import jax.numpy as jnp

from sph2p_jax.physics import kernel
from sph2p_jax.numerics import neighbours


def hydrostatic_density_difference(rho0, B, gamma, g_dot_r):
  """rho^H_a - rho^H_b for a pair in hydrostatic balance (Fourtakas et al. 2019).

  p^H_a - p^H_b = rho0 g . r_ab, and rho^H_ab = rho0 [(1 + rho0 g . r_ab / B)^(1/gamma) - 1]
  = rho0^2 g . r_ab / (gamma B) to first order. The first-order form is used: over a
  kernel support x = rho0 g . r_ab / B is about 1e-2, so its relative error
  (1 - 1/gamma) x / 2 is 4.4e-3 at r = 2h (Zhou, dp = 0.03); it is exactly antisymmetric
  and needs no power per pair (which cost 40% of the right-hand side).
  """
  return rho0 * rho0 * g_dot_r / (gamma * B)


def pair_rates(A: dict, B: dict, F, ur, r: tuple, r2, inv_d, cbar, g_dot_r, physics):
  """Density rates that pair (a, b) adds to a and to b [kg/m^3/s]: eq. 3 for every pair,
  eq. 4 between fluid particles of one phase, with the hydrostatic ("fourtakas") or
  linear ("antuono") part of rho_a - rho_b left undiffused.

  A, B: the two sides' fields as the fluid sees them (rhs._per_particle through
  walls.seen_by_fluid); F, ur, r2, inv_d, cbar as ``pair_terms``; r = x_a - x_b
  (components); g_dot_r = g . r_ab.
  """
  fluid_pair = ~A["bd"] & ~B["bd"]
  if physics.two_phase:
    diffuse = (fluid_pair & (A["air"] == B["air"])).astype(r2.dtype)
  else:
    diffuse = fluid_pair.astype(r2.dtype)
  rho_hydro = rho_hydro_ba = 0.0
  if physics.diffusion == "fourtakas":
    rho_hydro = hydrostatic_density_difference(A["rho0"], A["B"], A["gamma"], g_dot_r)
    rho_hydro_ba = -rho_hydro   # same phase (diffusion acts within a phase only)
  elif physics.diffusion == "antuono":
    rho_hydro = linear_density_difference(A["grad_rho"], B["grad_rho"], r)
    rho_hydro_ba = -rho_hydro
  w_a, w_b = _eq3_weights(A, B, physics)
  return pair_terms(
      rho_a=A["rho"], rho_b=B["rho"], vol_a=A["vol"], vol_b=B["vol"], F=F, ur=ur, r2=r2,
      inv_d=inv_d, cbar=cbar, diffuse=diffuse, delta=physics.delta, h=physics.h,
      rho_hydro=rho_hydro, rho_hydro_ba=rho_hydro_ba, w_a=w_a, w_b=w_b)


def interface_weights(z_a, z_b, across):
  """(w_a, w_b): eq. 3's weights of pair (a, b) under the "impedance" pressure form
  (momentum.py). Across phases each side's density follows its velocity relative to
  the interface velocity of the linearised Riemann problem, u* = (Z_a u_a + Z_b u_b) /
  (Z_a + Z_b) along the pair, so rho_a V_b (u_a - u_b) . grad W takes w_a = 2 Z_b / (Z_a
  + Z_b) and b's w_b = 2 Z_a / (Z_a + Z_b): water beside air keeps its density as at a
  free surface (w about 0.003 for real air), the air is compressed by the water's
  approach (w about 2). With the momentum form's p* = (Z_b p_a + Z_a p_b) / (Z_a + Z_b)
  the pair's pressure work equals its internal-energy change, as the "interface" form's
  does: p_a w_a + p_b w_b = 2 p*. Within a phase both are 1."""
  z_sum = z_a + z_b
  return (jnp.where(across, 2.0 * z_b / z_sum, 1.0),
          jnp.where(across, 2.0 * z_a / z_sum, 1.0))


def velocity_rates(A: dict, B: dict, F, ur, physics):
  """Eq. 3's term alone, the part of ``pair_rates`` linear in the velocities (eq. 4 does
  not depend on them): for ur = u_ab . r_ab of a velocity change, the change of the
  density rates (rhs.split_rhs, the kick-drift scheme's density from the kicked
  velocity). A, B, F as ``pair_rates``."""
  w_a, w_b = _eq3_weights(A, B, physics)
  return eq3_terms(A["rho"], B["rho"], A["vol"], B["vol"], F * ur, w_a, w_b)


def _eq3_weights(A: dict, B: dict, physics):
  """Eq. 3's weights w_a, w_b of the pair: 1, but under the "impedance" pressure form
  across phases (``interface_weights``)."""
  if physics.two_phase and physics.pressure_form == "impedance":
    return interface_weights(A["rho"] * A["c0"], B["rho"] * B["c0"], A["air"] != B["air"])
  return 1.0, 1.0


def eq3_terms(rho_a, rho_b, vol_a, vol_b, s, w_a=1.0, w_b=1.0):
  """Eq. 3 for the pair and its mirror, s = u_ab . grad_a W_ab; w_a, w_b as
  ``pair_terms``."""
  to_a = rho_a * vol_b * s
  to_b = rho_b * vol_a * s
  if not (isinstance(w_a, float) and w_a == 1.0 and w_b == 1.0):
    to_a, to_b = to_a * w_a, to_b * w_b
  return to_a, to_b


def pair_terms(*, rho_a, rho_b, vol_a, vol_b, F, ur, r2, inv_d, cbar, diffuse, delta, h,
               rho_hydro=0.0, rho_hydro_ba=0.0, w_a=1.0, w_b=1.0):
  """Density rates that pair (a, b) adds to a and to b [kg/m^3/s].

  F: (dW/dr)/r of the pair; ur = u_ab . r_ab; r2 = |r_ab|^2; inv_d = 1 / (r2 + eta^2)
  (shared with the viscosity, so the pair divides once); diffuse: 1 where eq. 4 applies;
  rho_hydro: the hydrostatic part of rho_a - rho_b, removed from the diffused difference
  (0 for the paper's Molteni-Colagrossi form; see hydrostatic_density_difference), and
  rho_hydro_ba that of rho_b - rho_a; w_a, w_b: eq. 3's weights (``interface_weights``;
  1 but under the "impedance" pressure form across phases).
  """
  to_a, to_b = eq3_terms(rho_a, rho_b, vol_a, vol_b, F * ur, w_a, w_b)   # eq. 3
  k = 2.0 * delta * h * cbar * F * r2 * inv_d * diffuse          # eq. 4
  return (to_a + vol_b * k * (rho_a - rho_b - rho_hydro),
          to_b + vol_a * k * (rho_b - rho_a - rho_hydro_ba))


def density_gradient(per: dict, pairs, layout: str, n: int, physics,
                     rows: slice | None = None) -> tuple:
  """grad rho^L [d components, each [N]] for the "antuono" diffusion: the renormalised
  gradient L_a sum_b V_b (rho_b - rho_a) grad_a W_ab, L_a = [sum_b V_b (x_b - x_a)
  (x) grad_a W_ab]^-1, over the fluid neighbours of a's own phase within 2 h (walls take
  no part, so L completes a support that a wall or a free surface cuts). Where that
  matrix is nearly singular (det < DET_MIN: a particle with few neighbours) the
  gradient is 0 and the pair diffuses as in eq. 4."""
  d = physics.dim
  ij = [(i, j) for i in range(d) for j in range(i, d)]

  def sums(A, B, valid):
    r = tuple(xa - xb for xa, xb in zip(A["x"], B["x"]))
    r2 = sum(ri * ri for ri in r)
    same = valid & ~A["bd"] & ~B["bd"] & (A["air"] == B["air"])
    F = kernel.gradient_factor(r2, physics.h, physics.dim) * (
        same & (r2 < (kernel.SUPPORT * physics.h) ** 2))
    VF = B["vol"] * F
    g = [VF * (B["rho"] - A["rho"]) * ri for ri in r]
    M = [-VF * r[i] * r[j] for i, j in ij]
    return g + M

  tot = neighbours.reduce_pairs(per, pairs, layout, n, sums, rows=rows)  # rows: the fluid's
  g, m = tot[:d], dict(zip(ij, tot[d:]))
  M = lambda i, j: m[(min(i, j), max(i, j))]
  if d == 1:
    det = M(0, 0)
    inv = [[jnp.ones_like(det)]]
  elif d == 2:
    det = M(0, 0) * M(1, 1) - M(0, 1) ** 2
    inv = [[M(1, 1), -M(0, 1)], [-M(0, 1), M(0, 0)]]
  else:
    cof = lambda i, j: (M((i + 1) % 3, (j + 1) % 3) * M((i + 2) % 3, (j + 2) % 3)
                        - M((i + 1) % 3, (j + 2) % 3) * M((i + 2) % 3, (j + 1) % 3))
    inv = [[cof(j, i) for j in range(3)] for i in range(3)]
    det = sum(M(0, j) * cof(0, j) for j in range(3))
  ok = det > DET_MIN
  scale = jnp.where(ok, 1.0 / jnp.where(ok, det, 1.0), 0.0)
  return tuple(scale * sum(inv[i][j] * g[j] for j in range(d)) for i in range(d))


DET_MIN = 0.05   # det of the renormalisation matrix (1 with a full kernel support)


def linear_density_difference(grad_a: tuple, grad_b: tuple, r: tuple):
  """(grad rho^L_a + grad rho^L_b) . r_ab / 2: the part of rho_a - rho_b that the
  "antuono" diffusion leaves alone (antisymmetric in a, b)."""
  return 0.5 * sum((ga + gb) * ri for ga, gb, ri in zip(grad_a, grad_b, r))
