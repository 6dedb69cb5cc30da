"""Particle shifting (shifting.py): the concentration gradient, the free-surface cut-off,
which particles shift, and that a shift regularises a disturbed lattice."""
import jax.numpy as jnp
import numpy as np
import pytest

from helpers import physics_for
from sph2p_jax.numerics import integrator, rhs as rhs_mod
from sph2p_jax.physics.state import AIR, FLUID, WATER, make_state

DP = 0.02


def _lattice(n=12, moved=None, phase_of=None, speed=0.0):
  grid = np.stack(np.meshgrid(np.arange(n), np.arange(n), indexing="ij"), -1).reshape(-1, 2)
  x = (grid + 0.5) * DP
  if moved is not None:
    k, dx = moved
    x[k] += dx
  phase = np.full(len(x), WATER) if phase_of is None else phase_of(x)
  rho = np.where(phase == AIR, 1.29, 1000.0)
  v = np.zeros_like(x)
  v[:, 0] = speed
  return make_state(x, v, rho, rho * DP**2, phase, np.full(len(x), FLUID), jnp.float64)


def _all_pairs(n):
  i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
  keep = i != j
  return jnp.asarray(np.stack([i[keep], j[keep]]))


def _rates(state, **kw):
  physics = physics_for(state, dp=DP, **kw)
  return rhs_mod.rhs(state, _all_pairs(state.n), physics, "sparse"), physics


def test_full_support_has_no_gradient_and_div_r_equal_to_the_dimension():
  state = _lattice()
  d, _ = _rates(state, shifting="all", two_phase=False)
  div = np.asarray(d.div_r).reshape(12, 12)
  grad = np.asarray(d.grad_c).reshape(12, 12, 2)
  assert div[6, 6] == pytest.approx(2.0, abs=0.01)
  assert np.abs(grad[6, 6]).max() < 1e-10
  # the free surface: a truncated support, grad C into the fluid, div r below 1.5
  assert div[0, 6] < 1.5 and div[0, 0] < 1.0
  assert grad[0, 6, 0] > 10.0


def test_layouts_agree():
  state = _lattice(moved=(6 * 12 + 6, [0.3 * DP, -0.2 * DP]))
  physics = physics_for(state, dp=DP, shifting="all", two_phase=False)
  pairs = _all_pairs(state.n)
  once = pairs[:, pairs[0] < pairs[1]]
  a = rhs_mod.rhs(state, pairs, physics, "sparse")
  b = rhs_mod.rhs(state, once, physics, "ordered_sparse")
  np.testing.assert_allclose(a.grad_c, b.grad_c, atol=1e-9)
  np.testing.assert_allclose(a.div_r, b.div_r, atol=1e-12)


def test_a_displaced_particle_is_shifted_back_towards_its_site():
  k = 6 * 12 + 6
  offset = np.array([0.3 * DP, -0.2 * DP])
  state = _lattice(moved=(k, offset), speed=1.0)
  d, physics = _rates(state, shifting="all", two_phase=False)
  dt = 1e-4
  dr = np.asarray(integrator.advance(state, d, dt, physics).position
                  - integrator.advance(state, d, dt, physics.replace(shifting="none")).position)
  # the shift points back to the lattice site, and its size is A h |u| dt |grad C|
  cos = dr[k] @ -offset / (np.linalg.norm(dr[k]) * np.linalg.norm(offset))
  assert cos > 0.95
  expected = 2.0 * physics.h * 1.0 * dt * np.linalg.norm(np.asarray(d.grad_c[k]))
  assert np.linalg.norm(dr[k]) == pytest.approx(expected, rel=1e-9)
  # particles at the free surface (div r < 1.5) do not move
  surface = np.asarray(d.div_r) < 1.5
  assert surface.sum() >= 44 and np.abs(dr[surface]).max() == 0.0


def test_air_mode_shifts_air_only():
  k_air, k_water = 9 * 12 + 9, 3 * 12 + 3
  state = _lattice(moved=(k_air, [0.3 * DP, 0.0]), speed=1.0,
                   phase_of=lambda x: np.where(x[:, 1] > 6 * DP, AIR, WATER))
  x = np.asarray(state.position).copy()
  x[k_water] += [0.3 * DP, 0.0]
  state = state.replace(position=jnp.asarray(x))
  d, physics = _rates(state, shifting="air")
  new = integrator.advance(state, d, 1e-4, physics).position
  plain = integrator.advance(state, d, 1e-4, physics.replace(shifting="none")).position
  moved = np.abs(np.asarray(new - plain)).max(axis=1) > 0
  assert moved[k_air]
  assert not moved[np.asarray(state.phase) == WATER].any()


def test_off_compiles_nothing_extra():
  d, _ = _rates(_lattice(), shifting="none", two_phase=False)
  assert d.grad_c is None and d.div_r is None


def test_bad_mode_is_refused():
  with pytest.raises(ValueError, match="shifting must be one of"):
    physics_for(_lattice(), dp=DP, shifting="water", two_phase=False)


def test_no_shift_towards_a_wall():
  """A shift carries no velocity, so no pressure resists one towards a wall: near a wall
  the shift keeps only its components along and away from it (tests/test_walls.py:
  water kept inside)."""
  from sph2p_jax.physics.state import BOUNDARY
  state = _lattice(speed=1.0)
  x = np.asarray(state.position).copy()
  k_near, k_far = 2 * 12 + 6, 8 * 12 + 6
  x[k_near] += [0.3 * DP, 0.2 * DP]        # beside the wall: its way back points at it
  x[k_far] += [0.3 * DP, 0.2 * DP]
  kind = np.where(x[:, 0] < DP, BOUNDARY, FLUID)      # the first column is a wall
  state = state.replace(position=jnp.asarray(x), kind=jnp.asarray(kind, state.kind.dtype))
  d, physics = _rates(state, shifting="all", two_phase=False)
  dr = np.asarray(integrator.advance(state, d, 1e-4, physics).position
                  - integrator.advance(state, d, 1e-4, physics.replace(shifting="none")).position)
  near = np.linalg.norm(np.asarray(d.grad_wall), axis=1) > 0
  assert near[k_near] and not near[k_far]
  gw = np.asarray(d.grad_wall)[near]
  towards = np.sum(dr[near] * gw, axis=1) / np.linalg.norm(gw, axis=1)
  assert towards.max() <= 1e-15                      # nothing moves towards the walls
  assert abs(dr[k_near, 0]) < 1e-3 * abs(dr[k_near, 1]) and dr[k_near, 1] < 0.0  # along the wall
  assert dr[k_far, 0] < 0.0 and dr[k_far, 1] < 0.0     # away from walls: the whole shift
