"""params.make_physics: its defaults are the scene's (config.SCHEMA), resolved in one place."""
import dataclasses
import inspect

import numpy as np

from sph2p_jax.physics import params
from sph2p_jax.io import config, scene


def test_make_physics_without_keywords_is_the_physics_of_a_scene_without_keys():
  cfg = config.validate({"scene": {"dp": 0.05, "tank": [1.0, 0.6], "air": True,
                                   "water": [{"origin": [0.0, 0.0], "size": [0.4, 0.3]}]},
                         "time": {"t_end": 0.1}})
  bare = params.make_physics(dim=2, dp=0.05, gravity=[0.0, -9.81], water_depth=0.3,
                             two_phase=True)
  from_scene = scene.physics_of(cfg)
  # the tank's bound (walls.confine, "air" by default) needs the tank: a Physics made
  # without one bounds nothing, one made with the scene's tank is the scene's
  tanked = params.make_physics(dim=2, dp=0.05, gravity=[0.0, -9.81], water_depth=0.3,
                               two_phase=True, tank=scene.built_tank([1.0, 0.6], 0.05))
  bound = ("confine", "confine_lo", "confine_hi")
  assert (bare.confine, bare.confine_lo, tanked.confine) == ("none", (), "air")
  for field in dataclasses.fields(params.Physics):
    a, b = getattr(bare, field.name), getattr(from_scene, field.name)
    if field.name in bound:
      a = getattr(tanked, field.name)
    assert np.array_equal(np.asarray(a), np.asarray(b)), (field.name, a, b)
  # the four that once had defaults of their own here
  assert bare.h == 2.0 * 0.05 and float(bare.visc_alpha) == np.float32(0.02)
  assert (bare.viscosity_form, bare.wall_model) == ("monaghan", "adami")


def test_every_keyword_default_is_read_from_the_schema():
  names = {"h_factor": ("scene", "h_factor"), "rho0_water": ("physics", "rho0"),
           "gamma_water": ("physics", "gamma"), "cfl": ("time", "cfl"),
           "verlet_steps": ("time", "verlet_steps"), "scheme": ("time", "scheme"),
           "wall_model": ("walls", "model"), "wall_slip": ("walls", "slip"),
           "confine": ("walls", "confine"), "lid": ("scene", "lid")}
  sig = inspect.signature(params.make_physics)
  for name, p in sig.parameters.items():
    # tank: the tank as built (scene.built_tank of the required scene.tank), no default
    # confine: None, the scene's default where a tank is given (the test above)
    if p.default is inspect.Parameter.empty or name in ("dtype", "tank", "confine"):
      continue
    section, key = names.get(name, ("physics", name))
    assert p.default == config.SCHEMA[section][key].default, name
