import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import driver, health, neighbours
from sph2p_jax.integrator import (advance, is_euler_step, symplectic_advance,
                                  symplectic_half)
from sph2p_jax.rhs import Derivatives
from sph2p_jax.state import FLUID, WATER, make_state

from helpers import physics_for


def _single_particle(dtype=jnp.float64):
  return make_state([[0.5, 0.5]], [[1.0, 2.0]], [1000.0], [0.4], [WATER], [FLUID], dtype)


@pytest.mark.parametrize("scheme", ["verlet", "symplectic"])
def test_free_particle_follows_parabola(scheme):
  """A lone particle under gravity: r(t) = r0 + v0 t + g t^2 / 2 to round-off."""
  st = _single_particle()
  ph = physics_for(st, two_phase=False, scheme=scheme)
  s = neighbours.make_search(st.kind, [0.0, 0.0], [1.0, 1.0], ph.h, 0.1 * ph.h)
  lim = health.Limits(lo=(-10.0, -10.0), hi=(10.0, 10.0))
  sol = driver.simulate(st, ph, 0.3, search=s, limits=lim, every=0.1, chunk=32,
                        probes={"y": lambda s: s.position[0, 1], "x": lambda s: s.position[0, 0]})
  t = sol.times
  np.testing.assert_allclose(sol.probes["x"], 0.5 + 1.0 * t, rtol=1e-12)
  np.testing.assert_allclose(sol.probes["y"], 0.5 + 2.0 * t - 0.5 * 9.81 * t**2, rtol=1e-12)
  np.testing.assert_allclose(np.asarray(sol.state.velocity[0]), [1.0, 2.0 - 9.81 * 0.3], rtol=1e-12)
  assert sol.stats.steps > 10  # dt from the force limit sqrt(h/|g|) * cfl


def test_euler_step_fires_every_verlet_steps():
  steps = np.arange(0, 200)
  fired = np.asarray(is_euler_step(jnp.asarray(steps), 40))
  assert np.array_equal(np.nonzero(fired)[0], [0, 40, 80, 120, 160])


def test_verlet_and_euler_forms():
  st = _single_particle()
  ph = physics_for(st, two_phase=False, verlet_steps=3)
  st = st.replace(velocity_prev=jnp.asarray([[0.0, 0.0]]), density_prev=jnp.asarray([990.0]),
                  step=jnp.asarray(1, jnp.int32), dt_prev=jnp.asarray(0.01))
  d = Derivatives(jnp.asarray([10.0]), jnp.asarray([[1.0, -1.0]]), jnp.asarray(1.0))
  dt = 0.01
  verlet = advance(st, d, dt, ph)               # step 1: Verlet, from the n-1 level
  np.testing.assert_allclose(verlet.velocity[0], [0.0 + 2 * dt, 0.0 - 2 * dt])
  assert float(verlet.density[0]) == pytest.approx(990.0 + 2 * dt * 10.0)
  euler = advance(st.replace(step=jnp.asarray(3, jnp.int32)), d, dt, ph)  # step 3: Euler
  np.testing.assert_allclose(euler.velocity[0], [1.0 + dt, 2.0 - dt])
  assert float(euler.density[0]) == pytest.approx(1000.0 + dt * 10.0)
  for s in (verlet, euler):
    np.testing.assert_allclose(s.position[0], [0.5 + dt * 1 + 0.5 * dt**2, 0.5 + dt * 2 - 0.5 * dt**2])
    np.testing.assert_allclose(s.velocity_prev, st.velocity)


def test_chunks_land_on_output_times():
  st = _single_particle()
  ph = physics_for(st, two_phase=False)
  s = neighbours.make_search(st.kind, [0.0, 0.0], [1.0, 1.0], ph.h, 0.1 * ph.h)
  lim = health.Limits(lo=(-10.0, -10.0), hi=(10.0, 10.0))
  seen = []
  driver.simulate(st, ph, 0.05, search=s, limits=lim, every=0.0125,
                  on_output=lambda t, state, v: seen.append((t, float(state.time))))
  assert [round(t, 10) for t, _ in seen] == [0.0125, 0.025, 0.0375, 0.05]
  assert all(abs(a - b) < 1e-12 for a, b in seen)


def test_symplectic_predictor_and_corrector():
  """The predictor moves to t + dt/2 with the rates of t; the corrector kicks the
  velocity and density by dt times the half-step rates and drifts by the mean velocity."""
  st = _single_particle()
  ph = physics_for(st, two_phase=False, scheme="symplectic")
  dt = 0.01
  d0 = Derivatives(jnp.asarray([10.0]), jnp.asarray([[1.0, -1.0]]), jnp.asarray(1.0))
  half = symplectic_half(st, d0, dt, ph)
  np.testing.assert_allclose(half.position[0], [0.5 + 0.5 * dt * 1.0, 0.5 + 0.5 * dt * 2.0])
  np.testing.assert_allclose(half.velocity[0], [1.0 + 0.5 * dt, 2.0 - 0.5 * dt])
  assert float(half.density[0]) == pytest.approx(1000.0 + 0.5 * dt * 10.0)
  assert float(half.time) == pytest.approx(0.5 * dt) and int(half.step) == 0
  d1 = Derivatives(jnp.asarray([-4.0]), jnp.asarray([[3.0, 0.0]]), jnp.asarray(1.0))
  new = symplectic_advance(st, half, d1, dt, ph)
  v1 = np.array([1.0 + 3.0 * dt, 2.0])
  np.testing.assert_allclose(new.velocity[0], v1)
  np.testing.assert_allclose(new.position[0], np.array([0.5, 0.5]) + 0.5 * dt * (
      np.array([1.0, 2.0]) + v1))
  assert float(new.density[0]) == pytest.approx(1000.0 - 4.0 * dt)
  assert float(new.time) == pytest.approx(dt) and int(new.step) == 1
  np.testing.assert_allclose(new.velocity_prev, st.velocity)
