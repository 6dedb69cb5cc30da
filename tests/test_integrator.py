import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax.numerics import driver, health, neighbours
from sph2p_jax.numerics.integrator import (advance, is_euler_step, kick_drift_advance,
                                           symplectic_advance, symplectic_half)
from sph2p_jax.numerics.rhs import Derivatives
from sph2p_jax.physics.state import FLUID, WATER, make_state

from helpers import physics_for, tiny_dam_break


def _single_particle(dtype=jnp.float64):
  return make_state([[0.5, 0.5]], [[1.0, 2.0]], [1000.0], [0.4], [WATER], [FLUID], dtype)


@pytest.mark.parametrize("scheme", ["verlet", "symplectic", "kick_drift"])
def test_free_particle_follows_parabola(scheme):
  """A lone particle under gravity: r(t) = r0 + v0 t + g t^2 / 2 to round-off (the
  kick-drift's velocities are those of half a step before, v^{n+1/2} after step n)."""
  st = _single_particle()
  ph = physics_for(st, two_phase=False, scheme=scheme)
  assert float(ph.cfl) == (0.4 if scheme == "kick_drift" else 0.2)   # config.DEFAULT_CFL
  s = neighbours.make_search(st.kind, [0.0, 0.0], [1.0, 1.0], ph.h, 0.1 * ph.h)
  lim = health.Limits(lo=(-10.0, -10.0), hi=(10.0, 10.0))
  sol = driver.simulate(st, ph, 0.3, search=s, limits=lim, every=0.1, chunk=32,
                        probes={"y": lambda s: s.position[0, 1], "x": lambda s: s.position[0, 0]})
  t = sol.times
  np.testing.assert_allclose(sol.probes["x"], 0.5 + 1.0 * t, rtol=1e-12)
  np.testing.assert_allclose(sol.probes["y"], 0.5 + 2.0 * t - 0.5 * 9.81 * t**2, rtol=1e-12)
  t_v = 0.3 - (0.5 * float(sol.state.dt_prev) if scheme == "kick_drift" else 0.0)
  assert 0.0 < float(sol.state.dt_prev) < 0.01
  np.testing.assert_allclose(np.asarray(sol.state.velocity[0]), [1.0, 2.0 - 9.81 * t_v], rtol=1e-12)
  assert sol.stats.steps > 10  # dt from the force limit sqrt(h/|g|) * cfl


def test_kick_drift_kicks_then_takes_the_density_and_drift_from_the_kick():
  st = _single_particle()
  ph = physics_for(st, two_phase=False, scheme="kick_drift")
  d = Derivatives(jnp.asarray([0.0]), jnp.asarray([[1.0, -1.0]]), jnp.asarray(1.0))
  seen = []
  drho_dt = lambda v: (seen.append(v), 100.0 * v[:, 0])[1]     # depends on the kick
  dt = 0.01
  first, n = kick_drift_advance(st, d, drho_dt, dt, ph)          # step 0: half a kick
  assert int(n) == 0
  np.testing.assert_allclose(first.velocity[0], [1.0 + 0.5 * dt, 2.0 - 0.5 * dt])
  np.testing.assert_allclose(seen[-1], first.velocity)
  assert float(first.density[0]) == pytest.approx(1000.0 + dt * 100.0 * (1.0 + 0.5 * dt))
  np.testing.assert_allclose(first.position[0], np.array([0.5, 0.5]) + dt * first.velocity[0])
  later, _ = kick_drift_advance(st.replace(step=jnp.asarray(5, jnp.int32),
                                           dt_prev=jnp.asarray(0.02)), d, drho_dt, dt, ph)
  np.testing.assert_allclose(later.velocity[0], [1.0 + 0.015, 2.0 - 0.015])   # (0.02 + dt) / 2
  assert float(later.dt_prev) == pytest.approx(dt) and int(later.step) == 6


def test_kick_drift_takes_the_density_from_the_kick_the_bound_leaves():
  """walls.confine under the kick-drift: an air particle on the floor's bound (y = dp / 2)
  kicked down into the floor keeps its tangential kick and loses the one into the wall
  before the density and the drift use it (walls.bound_kick: the density rate is that of
  the velocity the bound leaves, as Verlet's is); a particle whose drift stays inside
  keeps its whole kick; without the bound the kick into the floor reaches the density."""
  from sph2p_jax.physics.state import AIR
  st = make_state([[0.5, 0.01], [0.5, 0.2]], [[1.0, 0.0], [1.0, 0.0]], [1.2, 1.2],
                  [1e-3, 1e-3], [AIR, AIR], [FLUID, FLUID], jnp.float64)
  d = Derivatives(jnp.zeros(2), jnp.asarray([[2.0, -400.0], [2.0, -400.0]]), jnp.asarray(1.0))
  drho_dt = lambda v: -10.0 * v[:, 1]               # a kick down reads as compression
  dt = 1e-3
  out = {}
  for confine in ("air", "none"):
    ph = physics_for(st, dp=0.02, two_phase=True, scheme="kick_drift", confine=confine,
                     tank=[1.0, 0.5])
    out[confine] = kick_drift_advance(st, d, drho_dt, dt, ph)
  (held, n_held), (free, n_free) = out["air"], out["none"]
  assert (int(n_held), int(n_free)) == (1, 0)                   # the kicks it bounded
  kick = 0.5 * dt * np.array([2.0, -400.0])        # step 0: half a kick
  np.testing.assert_allclose(held.velocity[0], [1.0 + kick[0], 0.0])
  assert float(held.density[0]) == pytest.approx(1.2)           # no kick into the floor
  assert float(held.position[0, 1]) == pytest.approx(0.01)      # on the bound
  np.testing.assert_allclose(held.velocity[1], free.velocity[1])   # drifts inside: all kept
  assert float(held.density[1]) == pytest.approx(1.2 + dt * 10.0 * 400.0 * 0.5 * dt)
  assert float(free.density[0]) == pytest.approx(1.2 + dt * 10.0 * 400.0 * 0.5 * dt)
  np.testing.assert_allclose(free.velocity[0], [1.0 + kick[0], kick[1]])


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


def _tiny_scene():
  from sph2p_jax import api
  from sph2p_jax.io import config
  return api.build(config.validate(tiny_dam_break(0.03, numerics={"precision": "float64"})))


def test_rollout_is_the_drivers_time_loop():
  """One rollout of make_step over the output instants gives what the driver's chunks
  give (the same steps, lists and probe), and a bound on the steps an instant too small
  for the run ends it short of its instant instead of overrunning it."""
  from sph2p_jax import api
  from sph2p_jax.numerics import integrator
  from sph2p_jax.measure import probes
  sc = _tiny_scene()
  search = api.make_search(sc)
  probe = probes.from_config(sc.config, sc.physics)["P"]
  sol = driver.simulate(sc.state, sc.physics, 0.03, search=search, limits=sc.limits,
                        every=0.01, probes={"P": probe}, chunk=16)
  assert sol.stats.steps > 30 and sol.stats.chunks > 3        # several chunks an instant
  carry = (sc.state, search.allocate(sc.state.position),
           health.initial(0.0, sc.state.density.dtype))
  step_fn = integrator.make_step(sc.physics, search, sc.limits)
  run = jax.jit(lambda c, length: integrator.rollout(step_fn, c, sol.times, length,
                                                     save=lambda c: probe(c[0])),
                static_argnums=1)
  (st, nb, hl), values = run(carry, sol.stats.steps)
  assert int(hl.cause) == 0 and not neighbours.overflowed(nb)
  assert int(st.step) == sol.stats.steps and float(st.time) == pytest.approx(0.03, abs=1e-12)
  np.testing.assert_allclose(np.asarray(values), sol.probes["P"], rtol=1e-9, atol=1e-6)
  np.testing.assert_allclose(np.asarray(st.position), np.asarray(sol.state.position),
                             rtol=0, atol=1e-12)
  (short, _, _), _ = run(carry, 5)
  assert int(short.step) == 15 and float(short.time) < 0.03       # 5 steps an instant
  assert int(hl.rebuilds) == sol.stats.rebuilds


def test_kick_drift_rollout_is_differentiable_in_its_coefficients():
  """Reverse mode through a kick-drift rollout (two passes a step, the barrier between
  them) with the air bounded (walls.confine = "air", the bound engaged: its limit of the
  kick is continuous, walls.bound_kick) gives the central difference of a pressure probe
  in delta and gas_alpha within what holding the step fixed (stop_gradient, as in every
  scheme) allows. Measured (float64): -1210.9 against -1211.7 in delta, 111.0 against
  109.6 in gas_alpha, the differences the same at eps 1e-4 and 1e-5; the clamp before it
  (the velocity into the face zeroed past the bound) gave differences that jumped with
  eps (-1126 / -1074 / -1208 at 1e-3 / 1e-4 / 1e-5)."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.measure import probes
  from sph2p_jax.numerics import integrator
  sc = api.build(config.validate(tiny_dam_break(
      0.01, numerics={"precision": "float64"}, time={"scheme": "kick_drift"},
      walls={"confine": "air"})))
  search = api.make_search(sc)
  probe = probes.from_config(sc.config, sc.physics)["P"]
  carry = (sc.state, search.allocate(sc.state.position),
           health.initial(0.0, sc.state.density.dtype))

  def p_end(theta):
    ph = sc.physics.replace(delta=theta[0], gas_alpha=theta[1])
    (st, _, hl), values = integrator.rollout(integrator.make_step(ph, search, sc.limits),
                                             carry, np.asarray([0.005, 0.01]), 70,
                                             save=lambda c: probe(c[0]))
    return jnp.sum(values), (hl.cause, hl.confined, st.time)

  theta = jnp.asarray([0.1, 0.5])
  (value, (cause, confined, t)), grad = jax.value_and_grad(p_end, has_aux=True)(theta)
  assert int(cause) == 0 and np.all(np.isfinite(np.asarray(grad)))
  assert float(t) == pytest.approx(0.01, abs=1e-12)      # 70 steps an instant: enough (53)
  assert int(confined) > 100                  # the bound acts (385 particle-steps)
  f = jax.jit(lambda th: p_end(th)[0])
  for i, eps in enumerate((1e-4, 1e-4)):
    e = jnp.zeros(2).at[i].set(eps)
    fd = (float(f(theta + e)) - float(f(theta - e))) / (2 * eps)
    # rel 0.05 as tests/test_calibrate.py: the differences move the step, the gradient
    # holds it (measured 111.0 against 109.6 in gas_alpha, 1.3 %)
    assert float(grad[i]) == pytest.approx(fd, rel=0.05), i
  assert abs(float(grad[0])) > 0.0


def test_rebuilds_are_counted():
  """Health.rebuilds counts the steps whose list was rebuilt: jax-md's skin test taken
  on the host before each step gives the same count, and the driver's stats add up the
  chunks' counts (a thin skin, 0.05 h, so that the first 0.03 s rebuild; rows with room
  for the flow, so that no list overflows: a reallocated list starts a new schedule)."""
  from sph2p_jax import api
  from sph2p_jax.numerics import integrator
  from sph2p_jax.io import config
  sc = api.build(config.validate(tiny_dam_break(
      0.03, numerics={"precision": "float64", "skin": 0.05, "capacity_multiplier": 1.5})))
  search = api.make_search(sc)
  sol = driver.simulate(sc.state, sc.physics, 0.03, search=search, limits=sc.limits,
                        every=0.01, chunk=16)
  one = jax.jit(integrator.make_step(sc.physics, search, sc.limits))
  c = (sc.state, search.allocate(sc.state.position),
       health.initial(0.03, sc.state.density.dtype))
  expected = 0
  for _ in range(sol.stats.steps):
    expected += bool(search.needs_rebuild(c[0].position, c[1]))
    c = one(c)
  assert sol.stats.reallocations == 0 and not neighbours.overflowed(c[1])
  assert 3 <= expected < sol.stats.steps // 4
  assert int(c[2].rebuilds) == int(sol.health.rebuilds) == sol.stats.rebuilds == expected


def test_batched_step_runs_each_member_as_alone():
  """make_batched_step: two members with other coefficients, one rebuild decision, give
  each what its own rollout gives; a member that fails stops while the other goes on."""
  from sph2p_jax import api
  from sph2p_jax.numerics import integrator
  sc = _tiny_scene()
  search = api.make_search(sc)
  times = np.asarray([0.01, 0.02])
  nbrs = search.allocate(sc.state.position)
  hl0 = health.initial(0.0, sc.state.density.dtype)
  alphas = [0.0, 0.5]
  single = []
  for a in alphas:
    ph = sc.physics.replace(gas_alpha=jnp.asarray(a, sc.physics.delta.dtype))
    (st, _, _), _ = integrator.rollout(integrator.make_step(ph, search, sc.limits),
                                       (sc.state, nbrs, hl0), times, 400)
    single.append(st)
  batch = lambda tree: jax.tree.map(lambda *x: jnp.stack(x), *tree)
  physics = batch([sc.physics.replace(gas_alpha=jnp.asarray(a, sc.physics.delta.dtype))
                   for a in alphas])
  carry = (batch([sc.state] * 2), batch([nbrs] * 2), batch([hl0] * 2))
  (st, nb, hl), _ = integrator.rollout(
      integrator.make_batched_step(physics, search, sc.limits), carry, times, 400)
  assert np.all(np.asarray(hl.cause) == 0)
  for i, alone in enumerate(single):
    assert int(st.step[i]) == int(alone.step)
    np.testing.assert_allclose(np.asarray(st.position[i]), np.asarray(alone.position),
                               rtol=0, atol=1e-10)
  assert float(jnp.max(jnp.abs(st.position[0] - st.position[1]))) > 1e-6   # they differ
  # a member whose health record has failed keeps its state; the other runs on
  failed = hl.replace(cause=hl.cause.at[0].set(1))
  (st2, _, _), _ = integrator.rollout(
      integrator.make_batched_step(physics, search, sc.limits), (st, nb, failed),
      np.asarray([0.03]), 400)
  assert int(st2.step[0]) == int(st.step[0]) and float(st2.time[0]) == float(st.time[0])
  assert float(st2.time[1]) == pytest.approx(0.03, abs=1e-12)


def test_a_piston_drives_the_bore_of_shallow_water_theory():
  """A block of scene.moving pushed across its thin side into still water 0.16 m deep at
  0.4 m/s (dp 0.02, 8 particles deep): at x = 1 m the level behind the front stands
  within 5 % of the bore relation's rise (metrics.bore: h1 0.2147 m; measured 1.02 of
  it, the undular bore's mean), and the front runs from x = 0.6 to 1.4 m at the
  theory's speed (1.570 m/s; measured 1.569) within 5 %."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.measure import metrics, probes
  d, U, x = 0.16, 0.4, 1.0
  raw = {"scene": {"dim": 2, "dp": 0.02, "tank": [2.0, 0.32], "air": False,
                   "water": [{"origin": [0.08, 0.0], "size": [1.92, d]}],
                   "moving": [{"origin": [0.0, 0.0], "size": [0.08, 0.32],
                               "velocity": [U, 0.0], "duration": 1.5}]},
         "walls": {"model": "adami", "slip": "free_slip"}, "time": {"t_end": 1.5},
         "physics": {"delta": 0.1, "gas_alpha": 0.0, "visc_alpha": 0.02},
         "probes": {"level": [{"name": "L", "x": x}, {"name": "La", "x": 0.6},
                              {"name": "Lb", "x": 1.4}]},
         "output": {"every": 0.01, "snapshots": False}}
  sc = api.build(config.validate(raw))
  sol = api.simulate(sc, 1.5, probes=probes.from_config(sc.spec, sc.physics), every=0.01)
  assert int(sol.health.cause) == 0
  t, level = sol.times, sol.probes["L"]
  h1, speed = metrics.bore(U, d)
  still = level[t < 0.4].mean()
  assert abs(still - d) < 0.002                       # the gauge reads the still water
  rise = level[(t >= 0.9) & (t <= 1.5)].mean() - still   # before the far wall's echo
  assert abs(rise / (h1 - d) - 1.0) < 0.05, rise
  half = still + 0.5 * (h1 - d)
  ta, tb = (metrics.first_above(t, sol.probes[k], half) for k in ("La", "Lb"))
  assert abs(0.8 / (tb - ta) / speed - 1.0) < 0.05, (ta, tb)
  pos = np.asarray(sol.state.position)
  [(first, end, *_)] = sc.physics.moving
  assert np.allclose(pos[first:end, 0].min(), 0.01 + U * 1.5, atol=1e-4)  # it moved
  water = np.asarray(sol.state.kind) == 0
  assert pos[water, 0].min() > pos[first:end, 0].max()   # no water got behind it


def test_a_sinusoidal_paddle_makes_the_waves_of_linear_wavemaker_theory():
  """A block of scene.moving with motion = "sinusoidal" (a piston wavemaker's paddle:
  stroke 0.02 m, period 0.85 s, in water 0.15 m deep; dp 0.015, 10 particles deep; the
  Froude-scaled half of configs/piston_waves.toml): 0.5 m out (0.56 wavelength) the
  wave's first harmonic over a period is within 10 % of Biesel's height
  (metrics.piston_waves: 0.0208 m; measured 0.948 of it). Over the run the paddle's
  particles are where s(t) = A sin(omega t) puts them, to 1e-6 m whatever the steps,
  with its velocity A omega cos(omega t); its acceleration enters the right-hand side
  (motion.accelerates; the wall pressure's g - a_w) only in such a scene; no water gets
  behind it."""
  from sph2p_jax import api
  from sph2p_jax.io import config
  from sph2p_jax.measure import metrics, probes
  from sph2p_jax.numerics import rhs as rhs_mod
  from sph2p_jax.physics import eos, motion
  d, A, T, t_end = 0.15, 0.01, 0.85, 3.25
  raw = {"scene": {"dim": 2, "dp": 0.015, "tank": [2.5, 0.24], "air": False, "lid": False,
                   "water": [{"origin": [0.09, 0.0], "size": [2.41, d]}],
                   "moving": [{"origin": [0.03, 0.0], "size": [0.06, 0.24],
                               "motion": "sinusoidal", "amplitude": [A, 0.0],
                               "frequency": 1.0 / T, "duration": 5.0}]},
         "walls": {"model": "adami", "slip": "free_slip"}, "time": {"t_end": t_end},
         "physics": {"delta": 0.1, "gas_alpha": 0.0, "visc_alpha": 0.02},
         "probes": {"level": [{"name": "W", "x": 0.59}]},
         "output": {"every": 0.01, "snapshots": False}}
  sc = api.build(config.validate(raw))
  [m] = sc.physics.moving
  assert m.sinusoidal and motion.accelerates(sc.physics)
  assert not motion.accelerates(api.build(tiny_dam_break(0.1)).physics)
  omega = 2 * np.pi / T
  x0 = np.asarray(sc.state.position[m.first:m.end])
  assert np.allclose(np.asarray(sc.state.velocity[m.first:m.end]), [A * omega, 0.0])
  sol = api.simulate(sc, t_end, probes=probes.from_config(sc.spec, sc.physics), every=0.01)
  assert int(sol.health.cause) == 0
  theory = metrics.piston_waves(2 * A, T, d)
  waves = metrics.wave_height(sol.times, sol.probes["W"], T,
                              (0.5 / theory["cg"] + 2 * T, t_end))
  assert waves["periods"] == 1 and abs(waves["mean"] - d) < 0.002
  assert abs(waves["H1"] / theory["H"] - 1.0) < 0.10, waves
  t = float(sol.state.time)
  pos, vel = np.asarray(sol.state.position), np.asarray(sol.state.velocity)
  assert np.allclose(pos[m.first:m.end] - x0, [A * np.sin(omega * t), 0.0], atol=1e-6)
  assert np.allclose(vel[m.first:m.end], [A * omega * np.cos(omega * t), 0.0], atol=1e-5)
  water = np.asarray(sol.state.kind) == 0
  assert pos[water, 0].min() > pos[m.first:m.end, 0].max()
  # the right-hand side reads a_w = -A omega^2 sin(omega t) on the paddle, 0 elsewhere
  st = sol.state
  per, _ = rhs_mod._wall_pass(st, eos.particle_fields(st, sc.physics),
                              api.make_search(sc).allocate(st.position).idx, sc.physics,
                              "dense", None)
  a_w = np.stack([np.asarray(a) for a in per["aw"]], axis=1)
  assert np.allclose(a_w[m.first:m.end], [-A * omega ** 2 * np.sin(omega * t), 0.0],
                     rtol=1e-5, atol=1e-6)
  assert not np.any(a_w[:m.first])


def test_a_moving_block_moves_by_its_velocity_over_the_part_of_a_step_in_its_motion():
  """motion.wall_motion: a block of scene.moving moves by velocity x the part of
  [t, t + dt) inside [start, stop); the tank's walls and the fluid do not; a dam break
  behind a lifted gate keeps its water behind the gate above the gate's bottom."""
  from sph2p_jax import api
  from sph2p_jax.physics.motion import wall_motion, wall_velocity
  from helpers import tiny_dam_break
  gate = {"origin": [0.16, 0.0], "size": [0.08, 0.24], "velocity": [0.0, 0.5],
          "start": 0.01, "duration": 0.1}
  sc = api.build(tiny_dam_break(0.06, every=0.02, scene={"moving": [gate]}))
  [(first, end, *_)] = sc.physics.moving
  at = lambda t, dt: np.asarray(wall_motion(sc.state.replace(time=jnp.asarray(t)), dt,
                                            sc.physics))
  for t, dt, moved in ((0.0, 0.005, 0.0), (0.008, 0.004, 0.002), (0.05, 0.01, 0.01),
                       (0.105, 0.01, 0.005), (0.2, 0.01, 0.0)):
    d = at(t, dt)
    assert np.allclose(d[first:end], [0.0, 0.5 * moved], atol=1e-7), (t, dt)
    assert not np.any(d[:first])
  # its velocity (what the fluid meets: continuity's u_w) inside [start, stop) only
  vel = lambda t: np.asarray(wall_velocity(sc.state, jnp.asarray(t), sc.physics))
  for t, v in ((0.0, 0.0), (0.01, 0.5), (0.1, 0.5), (0.11, 0.0)):
    assert np.allclose(vel(t)[first:end], [0.0, v]) and not np.any(vel(t)[:first]), t
  # to 0.2 s: the gate's lowest row rises from 0.02 to 0.07 m over [0.01, 0.11) s; the
  # water passes under it only, and its front is held back against the same dam break
  # without a gate (0.330 m at 0.2 s against 0.301 m)
  sc = api.build(tiny_dam_break(0.2, every=0.05, scene={"moving": [gate]}))
  sol, free = api.simulate(sc), api.simulate(api.build(tiny_dam_break(0.2, every=0.05)))
  assert int(sol.health.cause) == 0
  pos, kind = np.asarray(sol.state.position), np.asarray(sol.state.kind)
  assert np.allclose(pos[first:end, 1].min(), 0.07, atol=1e-5)
  water = (kind == 0) & (np.asarray(sol.state.phase) == 0)
  beyond = water & (pos[:, 0] > 0.18)             # past the gate's first column
  assert beyond.sum() >= 2 and np.all(pos[beyond, 1] < 0.07), "water passed over the gate"
  front = lambda st: float(np.max(np.asarray(st.position)[
      (np.asarray(st.kind) == 0) & (np.asarray(st.phase) == 0), 0]))
  assert front(free.state) - front(sol.state) > 0.02
