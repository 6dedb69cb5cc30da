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

The volume form of eq. 3 is used for every pair, boundaries included, so a wall particle
feels an approaching air particle as much as a water particle of the same volume.
"""
from __future__ import annotations


def hydrostatic_density_difference(rho0, B, gamma, g_dot_r):
  """rho^H_a - rho^H_b for a pair in hydrostatic balance (Fourtakas et al. 2019).

  p^H_a - p^H_b = rho0 g . r_ab, and rho^H_ab = rho0 [(1 + rho0 g . r_ab / B)^(1/gamma) - 1]
  = rho0^2 g . r_ab / (gamma B) to first order. The first-order form is used: over a
  kernel support x = rho0 g . r_ab / B is about 1e-2, so its relative error
  (1 - 1/gamma) x / 2 is 4.4e-3 at r = 2h (Zhou, dp = 0.03); it is exactly antisymmetric
  and needs no power per pair (which cost 40% of the right-hand side).
  """
  return rho0 * rho0 * g_dot_r / (gamma * B)


def pair_terms(*, rho_a, rho_b, vol_a, vol_b, F, ur, r2, inv_d, cbar, diffuse, delta, h,
               rho_hydro=0.0, rho_hydro_ba=0.0):
  """Density rates that pair (a, b) adds to a and to b [kg/m^3/s].

  F: (dW/dr)/r of the pair; ur = u_ab . r_ab; r2 = |r_ab|^2; inv_d = 1 / (r2 + eta^2)
  (shared with the viscosity, so the pair divides once); diffuse: 1 where eq. 4 applies;
  rho_hydro: the hydrostatic part of rho_a - rho_b, removed from the diffused difference
  (0 for the paper's Molteni-Colagrossi form; see hydrostatic_density_difference), and
  rho_hydro_ba that of rho_b - rho_a.
  """
  s = F * ur                                   # u_ab . grad_a W_ab
  to_a = rho_a * vol_b * s                     # eq. 3, and its mirror for b
  to_b = rho_b * vol_a * s
  k = 2.0 * delta * h * cbar * F * r2 * inv_d * diffuse          # eq. 4
  return (to_a + vol_b * k * (rho_a - rho_b - rho_hydro),
          to_b + vol_a * k * (rho_b - rho_a - rho_hydro_ba))
