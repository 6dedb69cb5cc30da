"""The Python API: load a scene, build it, simulate it, read a run back.

    cfg = load_scene("configs/zhou1999_two_phase.toml", ["scene.dp=0.04"])
    scene = build(cfg)
    sol = simulate(scene, t_end=0.5)          # probes of the scene, every output.every
    sol.probes["P"], sol.times, sol.state
    run = read_run("runs/zhou")               # what `python -m sph2p_jax run` wrote

Pure pieces (rhs, integrator, probes) take and return pytrees; this module only wires
the scene's run spec (``spec.RunSpec``, ``scene.spec``) to them.
"""
from __future__ import annotations

from typing import Callable, Mapping

import numpy as np

from sph2p_jax.io import config as config_mod, scene as scene_mod, spec as spec_mod
from sph2p_jax.io.output import read_run  # noqa: F401
from sph2p_jax.measure import probes as probes_mod
from sph2p_jax.numerics import driver as simulate_mod, neighbours, reductions
from sph2p_jax.physics import walls
from sph2p_jax.physics.state import BOUNDARY


def load_scene(path, overrides=()) -> dict:
  """The validated scene config of a TOML file with ``--set``-style overrides."""
  return config_mod.load_scene(path, overrides)


def build(cfg) -> scene_mod.Scene:
  """Particles, physics and domain of a scene: a config dict (raw or validated: it is
  validated here, which leaves a validated one as it is) or a ``spec.RunSpec``."""
  return scene_mod.build(spec_mod.of(cfg))


def make_search(scene: scene_mod.Scene) -> neighbours.NeighbourSearch:
  """The scene's neighbour search, as ``numerics`` sets it (the skin's default by
  whether the scene has air: ``config.DEFAULT_SKIN``; dense rows as wide as a multiple
  of the pair loop's group where it reads them in groups, reductions.row_groups; under
  walls.model = "mdbc" a row for each wall particle's ghost node, walls.ghost_nodes)."""
  nu = scene.spec.numerics
  return neighbours.make_search(
      scene.state.kind, scene.lo, scene.hi, scene.physics.h, nu.skin * scene.physics.h,
      fmt=nu.neighbour_format, capacity_multiplier=nu.capacity_multiplier,
      method=nu.neighbour_method,
      row_multiple=reductions.row_groups(scene.physics.two_phase) or 1,
      ghosts=_ghost_nodes(scene))


def _ghost_nodes(scene: scene_mod.Scene):
  """[W, d] the ghost nodes of the scene's walls (the particles after its fluid, as
  scene.build orders them) under mdbc; else None. config.validate has checked the list's
  format, and rhs checks the rows it is given."""
  if scene.physics.wall_model != "mdbc":
    return None
  nf = int(np.sum(np.asarray(scene.state.kind) != BOUNDARY))
  wall = np.asarray(scene.state.position, float)[nf:]
  return walls.ghost_nodes(wall, scene.physics.wall_faces)


def simulate(scene: scene_mod.Scene, t_end: float | None = None, *,
             state=None, physics=None, probes: Mapping[str, Callable] | None = None,
             every: float | None = None, on_output=None, runner=None,
             search=None) -> simulate_mod.Solution:
  """Runs ``scene`` (or ``state``/``physics`` replacing its own) to ``t_end``.

  probes defaults to the scene's probes; every to output.every; t_end to time.t_end.
  """
  spec = scene.spec
  physics = physics if physics is not None else scene.physics
  state = state if state is not None else scene.state
  probes = probes if probes is not None else probes_mod.from_config(spec, physics)
  search = search or (runner.search if runner is not None else make_search(scene))
  return simulate_mod.simulate(
      state, physics, spec.time.t_end if t_end is None else t_end,
      search=search, limits=scene.limits,
      every=every or spec.output.every, probes=probes, on_output=on_output,
      chunk=spec.time.chunk, runner=runner)
