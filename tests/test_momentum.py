"""momentum.py: the pair factor of eq. 5-8 decides its own terms (numbers by hand)."""
import jax
import jax.numpy as jnp
import pytest

from sph2p_jax.physics import eos, momentum
from sph2p_jax.numerics import rhs
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state

from helpers import physics_for


def _sides(phase, kind, velocity, physics_kw=None, density=(1000.0, 1000.0)):
  """(A, B, physics, ur, inv_d, cbar) of the pair (0, 1), 0.01 m apart along x."""
  rho0 = [1.29 if p == AIR else 1000.0 for p in phase]
  dens = [d if p == WATER else 1.29 for d, p in zip(density, phase)]
  st = make_state([[0.0, 0.0], [0.01, 0.0]], velocity, dens,
                  [r * 0.02**2 for r in rho0], phase, kind, jnp.float64)
  ph = physics_for(st, **(physics_kw or {}))
  per = rhs._per_particle(st, eos.particle_fields(st, ph))
  A = jax.tree.map(lambda v: v[0], per)
  B = jax.tree.map(lambda v: v[1], per)
  r = tuple(a - b for a, b in zip(A["x"], B["x"]))
  r2 = sum(x * x for x in r)
  ur = sum((va - vb) * x for va, vb, x in zip(A["v"], B["v"], r))
  return A, B, ph, ur, 1.0 / (r2 + ph.eta2), 0.5 * (A["c0"] + B["c0"])


def test_pressure_and_viscosity_within_water():
  """x = (p_a + p_b) / (rho_a rho_b) + Pi_ab with Pi_ab = -alpha cbar mu / rhobar."""
  A, B, ph, ur, inv_d, cbar = _sides([WATER, WATER], [FLUID, FLUID],
                                     [[1.0, 0.0], [0.0, 0.0]], density=(1001.0, 1000.5))
  x, mu = momentum.pair_factor(A, B, ur, inv_d, cbar, ph)
  # a moves towards b: u_ab . r_ab = -0.01 < 0, an approaching pair
  assert float(ur) == pytest.approx(-0.01)
  mu_hand = float(ph.h) * -0.01 / (1e-4 + float(ph.eta2))
  rhobar = 0.5 * (1001.0 + 1000.5)
  pi = (-float(ph.visc_alpha) * float(cbar) * mu_hand
        + float(ph.visc_beta) * mu_hand**2) / rhobar
  p = float(A["p"]) + float(B["p"])
  assert float(mu) == pytest.approx(mu_hand, rel=1e-12)
  assert float(x) == pytest.approx(p / (1001.0 * 1000.5) + pi, rel=1e-12)


def test_air_water_pair_takes_the_harmonic_viscosity_and_no_gas_correction():
  kw = {"gas_alpha": 1.0, "visc_alpha_air": 0.05}
  A, B, ph, ur, inv_d, cbar = _sides([AIR, WATER], [FLUID, FLUID],
                                     [[1.0, 0.0], [0.0, 0.0]], kw)
  x, mu = momentum.pair_factor(A, B, ur, inv_d, cbar, ph)
  eta_a = 0.05 * float(A["c0"]) * 1.29
  eta_b = float(ph.visc_alpha) * float(B["c0"]) * 1000.0
  linear = 2 * eta_a * eta_b / ((eta_a + eta_b) * 1.29 * 1000.0)
  rhobar = 0.5 * (1.29 + 1000.0)
  pi = -linear * float(mu) + float(ph.visc_beta) * float(mu) ** 2 / rhobar
  p = (float(A["p"]) + float(B["p"])) / (1.29 * 1000.0)
  assert float(x) == pytest.approx(p + pi, rel=1e-12)     # no cohesion across phases
  # symmetric in (a, b): each pair conserves momentum
  x_ba, _ = momentum.pair_factor(B, A, ur, inv_d, cbar, ph)
  assert float(x_ba) == pytest.approx(float(x), rel=1e-12)


def test_gas_pair_gets_the_gas_correction_in_proportion_to_gas_alpha():
  out = []
  for alpha in (0.0, 1.0, 2.0):
    A, B, ph, ur, inv_d, cbar = _sides([AIR, AIR], [FLUID, FLUID],
                                       [[0.0, 0.0], [0.0, 0.0]], {"gas_alpha": alpha})
    out.append((float(momentum.pair_factor(A, B, ur, inv_d, cbar, ph)[0]),
                float(ph.cohesion_pressure)))
  (x0, c0), (x1, c1), (x2, c2) = out
  assert c0 == 0.0 and c1 > 0.0
  assert x1 - x0 == pytest.approx(-2 * c1 / 1.29**2, rel=1e-12)     # eq. 6
  assert x2 - x0 == pytest.approx(2 * (x1 - x0), rel=1e-12)


@pytest.mark.parametrize("slip", ["no_slip", "free_slip"])
def test_wall_slip_keeps_or_drops_the_viscous_term(slip):
  kw = {"wall_model": "dbc", "wall_slip": slip}
  A, B, ph, ur, inv_d, cbar = _sides([WATER, WATER], [FLUID, BOUNDARY],
                                     [[1.0, 0.0], [0.0, 0.0]], kw)
  x, mu = momentum.pair_factor(A, B, ur, inv_d, cbar, ph)
  p = (float(A["p"]) + float(B["p"])) / 1000.0**2
  viscous = float(x) - p
  assert (viscous > 0.0) == (slip == "no_slip")       # approaching: Pi_ab > 0 repels
  if slip == "free_slip":
    assert viscous == pytest.approx(0.0, abs=1e-15)
