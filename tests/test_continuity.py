"""continuity.py: the pair rates of eq. 3-4 decide where the diffusion acts."""
import jax
import jax.numpy as jnp
import pytest

from sph2p_jax.physics import continuity, eos, kernel
from sph2p_jax.numerics import rhs
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state

from helpers import physics_for


def _rates(phase, kind, density, position=((0.0, 0.0), (0.01, 0.0)), **kw):
  """(drho_a, drho_b, the pair's eq. 3 terms alone, physics) of particles at rest."""
  rho0 = [1.29 if p == AIR else 1000.0 for p in phase]
  st = make_state(position, [[0.0, 0.0]] * 2, density, [r * 0.02**2 for r in rho0],
                  phase, kind, jnp.float64)
  ph = physics_for(st, **kw)
  per = rhs._per_particle(st, eos.particle_fields(st, ph))
  A = jax.tree.map(lambda v: v[0], per)
  B = jax.tree.map(lambda v: v[1], per)
  r = tuple(a - b for a, b in zip(A["x"], B["x"]))
  r2 = sum(x * x for x in r)
  F = kernel.gradient_factor(r2, ph.h, ph.dim)
  g_dot_r = sum(ph.gravity[i] * ri for i, ri in enumerate(r))
  cbar = 0.5 * (A["c0"] + B["c0"])
  out = continuity.pair_rates(A, B, F, 0.0, r, r2, 1.0 / (r2 + ph.eta2), cbar, g_dot_r, ph)
  k = 2 * float(ph.delta) * float(ph.h) * float(cbar) * float(F) * float(r2 / (r2 + ph.eta2))
  return float(out[0]), float(out[1]), k, A, B


def test_diffusion_acts_between_water_particles_as_eq_4():
  a, b, k, A, B = _rates([WATER, WATER], [FLUID, FLUID], [1002.0, 1000.0],
                         diffusion="molteni")
  assert a == pytest.approx(float(B["vol"]) * k * 2.0, rel=1e-12)
  assert b == pytest.approx(float(A["vol"]) * k * -2.0, rel=1e-12)
  assert a < 0.0 < b                  # the denser particle loses density (F < 0)


@pytest.mark.parametrize("phase, kind", [([AIR, WATER], [FLUID, FLUID]),
                                         ([WATER, WATER], [FLUID, BOUNDARY])])
def test_no_diffusion_across_the_interface_or_with_a_wall(phase, kind):
  dens = [1.29 if p == AIR else 1002.0 for p in phase]
  a, b, _, _, _ = _rates(phase, kind, dens, diffusion="molteni", wall_model="dbc")
  assert a == 0.0 and b == 0.0        # at rest eq. 3 adds nothing either


def test_fourtakas_leaves_the_hydrostatic_difference_alone():
  """Two water particles one above the other at hydrostatic densities: eq. 4 diffuses
  their difference, the Fourtakas form (to first order) does not."""
  ph0 = physics_for(make_state([[0.0, 0.0]], [[0.0, 0.0]], [1000.0], [0.4], [WATER],
                               [FLUID], jnp.float64))
  dz = 0.01
  drho = 1000.0**2 * 9.81 * dz / (float(ph0.gamma_water) * float(ph0.B))   # first order
  pos = ((0.0, 0.0), (0.0, dz))                     # a below b
  dens = [1000.0 + drho, 1000.0]
  plain, _, _, _, _ = _rates([WATER, WATER], [FLUID, FLUID], dens, pos, diffusion="molteni")
  hydro, _, _, _, _ = _rates([WATER, WATER], [FLUID, FLUID], dens, pos,
                             diffusion="fourtakas")
  assert abs(plain) > 1e-3
  assert abs(hydro) < 1e-6 * abs(plain)          # round-off of rho_a - rho_b
