"""The interface mixing index (sph2p_jax/measure/mixing.py), the gas correction's effect on it,
and finite gradients through a stable rollout.

The gas-correction scene: a 0.2 m x 0.2 m block of water released at the top left of a
closed 0.4 m x 0.4 m air-filled box (dp = 0.025 m, 484 particles), which falls, hits the
floor and splashes, trapping air. Measured over 0.4 s, sampled every 0.02 s (mean over
the 20 instants of the combined index; docs/stability.md):

  gas_alpha   float32 combined / air     float64 combined / air
  0           0.0396 / 0.0224            0.0395 / 0.0224
  0.5         0.0328 / 0.0172            0.0316 / 0.0164
  2.0               -                    0.0258 / 0.0070

and at dp = 0.02 (676 particles) 0.0378 -> 0.0292 (float32), 0.0360 -> 0.0295 (float64).
The index at one instant is noisy (a few particles of ~200 air, ~64 water): the final
value is not always ordered (0.047 for both at dp = 0.02 with the block moved off the
wall), which is why the time mean is asserted.
"""
from __future__ import annotations

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api, calibrate
from sph2p_jax.numerics import driver, health, neighbours
from sph2p_jax.measure import mixing
from sph2p_jax.io import config
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER, make_state

from helpers import physics_for, tiny_dam_break

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ZHOU = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
FALLING_BLOCK = {
    "scene": {"dp": 0.025, "tank": [0.4, 0.4], "air": True,
              "water": [{"origin": [0.0, 0.2], "size": [0.2, 0.2]}]},
    "time": {"t_end": 0.2},
    "output": {"every": 0.02, "snapshot_every": 0.02},
}
# Measured (2026-12-17, the defaults): mean mixing index over the 10 instants to 0.2 s
# 0.062 plain against 0.027 with gas_alpha 0.5 (air 0.031 against 0.009); to 0.4 s
# 0.065 against 0.043 (air 0.032 against 0.016), at twice the cost. With real air (the
# default since that day's fifth session) to 0.2 s: 0.067 against 0.027 (air 0.034
# against 0.010), 6,746 and 6,731 steps.


def _lattice(nx, ny, dp):
  g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), indexing="ij"), -1).reshape(-1, 2)
  return (g + 0.5) * dp


def _state(x, phase, kind=None, dtype=jnp.float64):
  n = len(x)
  kind = np.full(n, FLUID) if kind is None else kind
  rho = np.where(phase == AIR, 1.29, 1000.0)
  return make_state(x, np.zeros_like(x), rho, rho * 0.02**2, phase, kind, dtype)


# --- the index itself -------------------------------------------------------------

def test_one_air_particle_inside_water_is_mixed():
  dp = 0.02
  x = _lattice(11, 11, dp)
  centre = 5 * 11 + 5
  phase = np.full(len(x), WATER)
  phase[centre] = AIR
  st = _state(x, phase)
  ph = physics_for(st, dp=dp, two_phase=True)
  m = mixing.mixing_index(st, ph)
  assert float(m.air) == 1.0 and float(m.water) == 0.0
  assert float(m.combined) == pytest.approx(1.0 / len(x))
  mixed = np.asarray(mixing.mixed_particles(st, ph))
  assert np.nonzero(mixed)[0].tolist() == [centre]


def test_flat_interface_is_not_mixing_and_walls_do_not_count():
  dp = 0.02
  x = _lattice(12, 12, dp)
  phase = np.where(x[:, 1] > 6 * dp, AIR, WATER)
  kind = np.where(x[:, 0] < 2 * dp, BOUNDARY, FLUID)     # a wall on the left
  phase = np.where(kind == BOUNDARY, WATER, phase)
  st = _state(x, phase, kind)
  ph = physics_for(st, dp=dp, two_phase=True)
  m = mixing.mixing_index(st, ph)
  assert float(m.air) == 0.0 and float(m.water) == 0.0 and float(m.combined) == 0.0
  live, other = mixing.neighbour_counts(st, ph)
  assert float(jnp.max(live)) <= 28      # fluid within 2h = 3 dp, itself excluded


def test_single_phase_and_empty_phases_give_zero():
  dp = 0.02
  x = _lattice(6, 6, dp)
  st = _state(x, np.full(len(x), WATER))
  m = mixing.mixing_index(st, physics_for(st, dp=dp, two_phase=False))
  assert (float(m.air), float(m.water), float(m.combined)) == (0.0, 0.0, 0.0)


@pytest.mark.parametrize("fmt", ["dense", "sparse", "ordered_sparse"])
def test_neighbour_list_layouts_match_all_pairs(fmt):
  """Random phases on the Zhou lattice (1380 particles): every layout counts the same."""
  cfg = config.load_scene(ZHOU, ["scene.dp=0.06", f'numerics.neighbour_format="{fmt}"'])
  sc = api.build(cfg)
  rng = np.random.default_rng(0)
  phase = np.where(np.asarray(sc.state.kind) == FLUID, rng.integers(0, 2, sc.state.n), WATER)
  st = sc.state.replace(phase=jnp.asarray(phase, jnp.int8))
  search = api.make_search(sc)
  nbrs = search.allocate(st.position)
  assert not neighbours.overflowed(nbrs)
  fn = jax.jit(mixing.mixing_index, static_argnames="layout")
  listed = fn(st, sc.physics, nbrs.idx, layout=fmt)
  full = mixing.mixing_index(st, sc.physics)
  for a, b in zip(listed, full):
    assert float(a) == float(b)
  assert 0.2 < float(full.combined) < 0.8


def test_clean_initial_zhou_state_barely_mixes():
  sc = api.build(config.load_scene(ZHOU, ["scene.dp=0.06"]))
  m = mixing.mixing_index_of(sc.state, sc.physics)
  assert float(m.air) == 0.0
  # only the column's top-right corner and, at h = 2 dp, its two neighbours along the
  # edges (3 of 20 x 10 water particles) see more air than water within 2h
  assert float(m.water) == pytest.approx(3 / 200, abs=1e-6)


def test_all_pairs_refuses_large_scenes():
  n = mixing.ALL_PAIRS_MAX + 1
  st = _state(np.zeros((n, 2)), np.full(n, WATER))
  with pytest.raises(ValueError, match="neighbour list"):
    mixing.mixing_index(st, physics_for(st, two_phase=False))
  with pytest.raises(ValueError, match="neighbour search"):
    mixing.mixing_index_of(st, physics_for(st, two_phase=False))


# --- the gas correction mixes less -------------------------------------------------

@pytest.fixture(scope="module")
def falling_block_runs():
  """The falling block with gas_alpha 0 and 0.5: one scene, one runner (its compiled
  chunk takes the physics as an argument, so the second run does not compile)."""
  sc = api.build(config.validate(FALLING_BLOCK))
  runner = driver.Runner(sc.physics, api.make_search(sc), sc.limits,
                         sc.config["time"]["chunk"])
  runs = {}
  for ga in (0.0, 0.5):
    ph = sc.physics.replace(gas_alpha=jnp.asarray(ga, sc.dtype))
    probe = {"combined": lambda s, ph=ph: mixing.mixing_index(s, ph).combined,
             "air": lambda s, ph=ph: mixing.mixing_index(s, ph).air}
    # raises SimulationUnstable if unhealthy
    runs[ga] = api.simulate(sc, physics=ph, probes=probe, runner=runner)
  return runs


def test_gas_correction_reduces_mixing(falling_block_runs):
  plain, corrected = falling_block_runs[0.0], falling_block_runs[0.5]
  assert int(plain.health.cause) == 0 and int(corrected.health.cause) == 0
  np.testing.assert_allclose(plain.times, corrected.times)
  assert len(plain.times) == 10
  # the same duration in about the same steps (the CFL step is the acoustic one)
  steps0, steps1 = int(plain.state.step), int(corrected.state.step)
  assert abs(steps0 - steps1) < 0.02 * steps0
  mix0, mix1 = (float(np.mean(s.probes["combined"])) for s in (plain, corrected))
  air0, air1 = (float(np.mean(s.probes["air"])) for s in (plain, corrected))
  assert mix1 < 0.75 * mix0, (mix0, mix1)
  assert air1 < 0.6 * air0, (air0, air1)
  # the splash does mix: well above the clean start (0.012 of the fluid)
  assert mix0 > 0.025 and float(plain.probes["combined"][0]) < 0.02


# --- gradients ----------------------------------------------------------------------

def test_stable_rollout_has_finite_gradients():
  """float32, the corrected model: d loss / d (gas_alpha, delta) through 0.03 s."""
  cfg = config.validate(tiny_dam_break(0.03, physics={"gas_alpha": 0.5}))
  pb = calibrate.Problem(cfg, "P", [0.01, 0.02, 0.03], [50.0, 100.0, 150.0], None,
                         ("gas_alpha", "delta"))
  theta = jnp.asarray([calibrate.to_unconstrained("gas_alpha", 0.5),
                       calibrate.to_unconstrained("delta", 0.1)], jnp.float32)
  loss, grad, values = pb.value_and_grad(theta)     # raises SimulationUnstable if unhealthy
  assert np.isfinite(loss) and loss > 0
  assert values.shape == (3,) and np.all(np.isfinite(values))
  assert grad.shape == (2,) and np.all(np.isfinite(grad)), grad
  assert np.any(grad != 0.0), grad


# --- density diffusion against the Euler interval --------------------------------------

def _delta_run(delta, verlet_steps, scheme="verlet"):
  raw = tiny_dam_break(0.03, scene={"dp": 0.02}, probes={}, physics={"delta": delta},
                       time={"verlet_steps": verlet_steps, "scheme": scheme})
  return api.simulate(api.build(config.validate(raw)), 0.03, every=0.01)


def test_delta_above_its_limit_fails_with_verlet_40_and_runs_with_10():
  """Leapfrog (eq. 12) amplifies a diffusion term; the Euler step (eq. 13) resets it. With
  an Euler step every 40 steps the two-phase start fails at delta = 0.15 within 0.01 s
  (measured limit about 0.1, docs/stability.md); every 10 steps it runs."""
  with pytest.raises(health.SimulationUnstable) as err:
    _delta_run(0.15, 40)
  assert err.value.diagnostic["time"] < 0.01 and "density" in err.value.diagnostic["cause"]
  ok = _delta_run(0.15, 10)
  assert len(ok.times) == 3


def test_symplectic_scheme_runs_delta_where_verlet_fails():
  """The Symplectic scheme has no leapfrog parasitic mode for the diffusion term to feed:
  the two-phase start that fails at delta = 0.15 with Verlet every 40 steps (above) runs
  at twice that delta."""
  ok = _delta_run(0.3, 40, scheme="symplectic")
  assert len(ok.times) == 3 and int(ok.health.cause) == 0


def _cfl_run(cfl, scheme):
  raw = tiny_dam_break(0.03, scene={"dp": 0.02}, probes={},
                       time={"scheme": scheme, **({} if cfl is None else {"cfl": cfl})})
  scene = api.build(config.validate(raw))
  assert float(scene.physics.cfl) == pytest.approx(cfl or config.DEFAULT_CFL[scheme])
  return api.simulate(scene, 0.03, every=0.01)


def test_kick_drift_runs_at_twice_the_verlet_step_and_the_diffusion_verlet_cannot():
  """The kick-drift leapfrog resolves the acoustic (and the air-water interface's) mode up
  to omega dt < 2 where the leap of eq. 12 over 2 dt reaches omega dt < 1, and it has no
  parasitic mode for the diffusion to feed: the tiny two-phase dam break that Verlet
  cannot run at cfl 0.4 runs with it (its default), and with delta 0.3 (Verlet every 40
  steps fails at 0.15, above). The Zhou scenes: docs/stability.md."""
  with pytest.raises(health.SimulationUnstable) as err:
    _cfl_run(0.4, "verlet")
  assert "density" in err.value.diagnostic["cause"]
  ok = _cfl_run(None, "kick_drift")
  assert len(ok.times) == 3 and int(ok.health.cause) == 0
  ok = _delta_run(0.3, 40, scheme="kick_drift")
  assert len(ok.times) == 3 and int(ok.health.cause) == 0


# --- a soft air (c_air = c_water) and the interface pressure ---------------------------

def _soft_air_run(form, t_end):
  raw = tiny_dam_break(t_end, every=0.05, scene={"dp": 0.02}, probes={},
                       physics={"c_air_ratio": 1.0, "pressure_form": form})
  return api.simulate(api.build(config.validate(raw)), t_end, every=0.05)


def test_soft_air_runs_with_the_impedance_form_and_not_with_the_mean():
  """With c_air = c_water (B_air = 2.2 kPa, SPHinXsys' and TrixiParticles' choice) the
  arithmetic-mean pressure term drives the air at the column's face with half the
  water's hydrostatic pressure: the tiny dam break leaves the air's density band within
  0.05 s (0.035 s under the kick-drift with the air bounded, the defaults; 0.005 s under
  Verlet unbounded; the Zhou scene at dp 0.03 in 130 steps, docs/validation.md). With the
  impedance form (momentum.py, continuity.interface_weights) it runs past the impact on
  the far wall, the air's density within 10 % of rho0 and the water's within 1 %."""
  with pytest.raises(health.SimulationUnstable) as err:
    _soft_air_run("interface", 0.3)
  assert err.value.diagnostic["time"] < 0.05 and "density" in err.value.diagnostic["cause"]
  ok = _soft_air_run("impedance", 0.3)
  assert len(ok.times) == 6 and int(ok.health.cause) == 0
  st = ok.state
  fluid = np.asarray(st.kind) == FLUID
  air = fluid & (np.asarray(st.phase) == AIR)
  water = fluid & ~air
  x, rho = np.asarray(st.position), np.asarray(st.density)
  assert x[water, 0].max() > 0.44          # the front has reached the wall at 0.48 m
  # measured 2.2 % and 0.36 % at 0.3 s
  assert np.all(np.abs(rho[air] / 1.29 - 1) < 0.1), np.abs(rho[air] / 1.29 - 1).max()
  assert np.all(np.abs(rho[water] / 1000.0 - 1) < 0.01)
