"""physics/damping.py: the damping zones of scene.damping (DualSPHysics' Damping)."""
from __future__ import annotations

import os

import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.io import config
from sph2p_jax.physics import damping
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER

from helpers import tiny_dam_break

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_the_factor_rises_as_f_squared_from_limitmin_to_limitmax_and_stops_past_overlimit():
  """A zone from x = 1 to 3 m (overlimit 0.5 m, redumax 10 /s, dt 0.01 s): 1 before x = 1,
  1 - 0.1 f^2 with f = (x - 1) / 2 up to x = 3, 0.9 up to x = 3.5, 1 beyond; along any
  direction (the same zone turned to the diagonal); zones multiply; never below 0."""
  x = np.array([0.5, 1.0, 1.5, 2.0, 3.0, 3.4, 3.6])
  pos = jnp.asarray(np.stack([x, np.full_like(x, 0.2)], axis=1))
  zone = ((1.0, 0.0), (3.0, 0.0), 0.5, 10.0)
  got = np.asarray(damping.factor(pos, 0.01, (zone,)))
  f = np.clip((x - 1.0) / 2.0, 0.0, 1.0)
  want = np.where((x > 1.0) & (x <= 3.5), 1.0 - 0.1 * f ** 2, 1.0)
  np.testing.assert_allclose(got, want, rtol=1e-12)
  assert got[0] == 1.0 and got[-1] == 1.0 and got[4] == pytest.approx(0.9)
  # the same zone along the diagonal: a point s along it gets the same factor
  c = np.sqrt(0.5)
  turned = ((c, c), (3.0 * c, 3.0 * c), 0.5, 10.0)
  diag = jnp.asarray(np.stack([x * c, x * c], axis=1))
  np.testing.assert_allclose(np.asarray(damping.factor(diag, 0.01, (turned,))), want,
                             rtol=1e-12)
  both = np.asarray(damping.factor(pos, 0.01, (zone, zone)))
  np.testing.assert_allclose(both, want ** 2, rtol=1e-12)
  assert np.all(np.asarray(damping.factor(pos, 10.0, (zone,)))[(x > 2.0) & (x < 3.5)] == 0.0)


def test_a_run_damps_the_water_in_its_zone_and_nothing_else():
  """Through the time step (integrator._stepped): the tiny dam break with a zone from
  x = 0.1 m on (the column's front half), redumax 1e4 /s (each step keeps 1 - dt
  redumax of the velocity), leaves the water there near rest at the end, where without
  the zone it moves; the walls stay at rest and the air is not damped; a scene without zones has
  Physics.damping empty."""
  zone = {"limitmin": [0.09, 0.0], "limitmax": [0.1, 0.0], "overlimit": 1.0,
          "redumax": 1e4}
  plain = api.build(tiny_dam_break(0.02))
  damped = api.build(tiny_dam_break(0.02, scene={"damping": [zone]}))
  assert plain.physics.damping == () and len(damped.physics.damping) == 1
  a, b = api.simulate(plain), api.simulate(damped)
  assert int(a.health.cause) == 0 and int(b.health.cause) == 0
  x = np.asarray(b.state.position)
  kind, phase = np.asarray(b.state.kind), np.asarray(b.state.phase)
  water = (kind == FLUID) & (phase == WATER)
  in_zone = water & (x[:, 0] > 0.1)
  va, vb = np.asarray(a.state.velocity), np.asarray(b.state.velocity)
  # a step of dt ~ 2e-5 s keeps 1 - dt 1e4 = 0.8 of it: near rest after ~1,000 steps
  # (measured 0.0015 m/s at most, 0.19 m/s without the zone)
  assert in_zone.sum() > 5
  assert np.abs(vb[in_zone]).max() < 0.02 * np.abs(va[in_zone]).max()
  assert np.abs(va[in_zone]).max() > 0.1                      # it moves without the zone
  assert np.all(vb[kind == BOUNDARY] == 0.0)
  air = (kind == FLUID) & (phase == AIR)
  assert np.abs(vb[air]).max() > 0.0                          # the air is not damped


def test_a_zone_needs_two_points_of_the_scene_s_dimension():
  zhou = os.path.join(ROOT, "configs", "zhou1999_single_phase.toml")
  cfg = config.load_scene(zhou, ["scene.damping=[{limitmin = [2.5, 0.0], limitmax = [3.22, 0.0]}]"])
  assert cfg["scene"]["damping"] == [{"limitmin": [2.5, 0.0], "limitmax": [3.22, 0.0],
                                      "overlimit": 0.0, "redumax": 10.0}]
  for zone, msg in (("{limitmin = [2.5, 0.0], limitmax = [2.5, 0.0]}",
                     "scene.damping[0]: limitmin and limitmax are the same point"),
                    ("{limitmin = [2.5], limitmax = [3.0, 0.0]}",
                     "scene.damping[0].limitmin: must have 2 components"),
                    ("{limitmin = [2.5, 0.0], limitmax = [3.0, 0.0], redumax = 0.0}",
                     "scene.damping[0].redumax: must be greater than 0"),
                    ("{limitmax = [3.0, 0.0]}", "scene.damping[0].limitmin: is required")):
    with pytest.raises(config.ConfigError) as err:
      config.load_scene(zhou, [f"scene.damping=[{zone}]"])
    assert str(err.value).startswith(msg), str(err.value)
