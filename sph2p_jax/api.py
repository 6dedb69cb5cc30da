"""The Python API: load a scene, build it, simulate it, read a run back.

    cfg = load_scene("configs/zhou1999_two_phase.toml", ["scene.dp=0.04"])
    scene = build(cfg)
    sol = simulate(scene, t_end=0.5)          # probes of the scene, every output.every
    sol.probes["P"], sol.times, sol.state
    run = read_run("runs/zhou")               # what `python -m sph2p_jax run` wrote

Pure pieces (rhs, integrator, probes) take and return pytrees; this module only wires
the scene's config to them.
"""
from __future__ import annotations

from typing import Callable, Mapping

from sph2p_jax import config as config_mod
from sph2p_jax import neighbours, probes as probes_mod, scene as scene_mod
from sph2p_jax import driver as simulate_mod
from sph2p_jax.output import read_run  # noqa: F401


def load_scene(path, overrides=()) -> dict:
  """The validated scene config of a TOML file with ``--set``-style overrides."""
  return config_mod.load_scene(path, overrides)


def build(cfg: dict) -> scene_mod.Scene:
  """Particles, physics and domain of a config (raw or validated: it is validated
  here, which leaves a validated one as it is)."""
  return scene_mod.build(config_mod.validate(cfg))


DEFAULT_SKIN = {True: 0.1, False: 0.3}   # x h; measured: docs/performance.md


def make_search(scene: scene_mod.Scene) -> neighbours.NeighbourSearch:
  """The scene's neighbour search. The default skin follows the time step: two-phase
  steps are 12x shorter, so a thin skin rebuilds as rarely as a thick one single-phase
  (measured whole runs: two-phase dp=0.04 63.5 s at 0.1 h against 85.1 s at 0.3 h;
  single-phase dp=0.03 13.5 s at 0.1 h against 7.8 s at 0.3 h)."""
  nu = scene.config["numerics"]
  skin = nu["skin"] if nu["skin"] is not None else DEFAULT_SKIN[scene.physics.two_phase]
  return neighbours.make_search(
      scene.state.kind, scene.lo, scene.hi, scene.physics.h, skin * scene.physics.h,
      fmt=nu["neighbour_format"], capacity_multiplier=nu["capacity_multiplier"],
      method=nu["neighbour_method"])


def simulate(scene: scene_mod.Scene, t_end: float | None = None, *,
             state=None, physics=None, probes: Mapping[str, Callable] | None = None,
             every: float | None = None, on_output=None, runner=None,
             search=None) -> simulate_mod.Solution:
  """Runs ``scene`` (or ``state``/``physics`` replacing its own) to ``t_end``.

  probes defaults to the scene's probes; every to output.every; t_end to time.t_end.
  """
  cfg = scene.config
  physics = physics if physics is not None else scene.physics
  state = state if state is not None else scene.state
  probes = probes if probes is not None else probes_mod.from_config(cfg, physics)
  search = search or (runner.search if runner is not None else make_search(scene))
  return simulate_mod.simulate(
      state, physics, cfg["time"]["t_end"] if t_end is None else t_end,
      search=search, limits=scene.limits,
      every=every or cfg["output"]["every"], probes=probes, on_output=on_output,
      chunk=cfg["time"]["chunk"], runner=runner)
