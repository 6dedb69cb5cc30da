"""The Python API: docs/api.md's examples run as written, and the API's pytrees in and out."""
from __future__ import annotations

import dataclasses
import os
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import build, load_scene, simulate
from sph2p_jax.numerics import driver
from sph2p_jax.measure import probes
from sph2p_jax.physics.params import Physics
from sph2p_jax.physics.state import FLUID, WATER, ParticleState

from helpers import PROBE_P, tiny_dam_break

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "api.md")
BLOCK = re.compile(r"^```python[ \t]*\n(.*?)^```[ \t]*$", re.S | re.M)

TINY = tiny_dam_break(0.025, probes={"pressure": [PROBE_P], "level": [{"name": "L", "x": 0.08}],
                                     "front": [{"name": "front"}]})


def python_blocks(path=DOC):
  """(first line number, source) of every ```python block of a Markdown file."""
  text = open(path).read()
  return [(text.count("\n", 0, m.start(1)) + 1, m.group(1)) for m in BLOCK.finditer(text)]


@pytest.fixture(scope="module")
def doc_namespace():
  """docs/api.md's python blocks run in order in one namespace, from the repository root."""
  blocks = python_blocks()
  assert len(blocks) >= 6, "docs/api.md lost its examples"
  ns = {"__name__": "docs_api"}
  cwd = os.getcwd()
  os.chdir(ROOT)
  try:
    for line, src in blocks:
      # pad so a traceback's line numbers are those of docs/api.md
      code = compile("\n" * (line - 1) + src, DOC, "exec")
      exec(code, ns)
  finally:
    os.chdir(cwd)
  return ns


def test_docs_examples_run(doc_namespace):
  ns = doc_namespace
  for name in ("cfg", "scene", "sol", "more", "r", "problem", "dloss_dalpha", "dvalue"):
    assert name in ns, f"docs/api.md no longer defines {name}"
  assert np.isfinite(ns["dloss_dalpha"]) and np.isfinite(float(ns["dvalue"]))


def test_docs_run_directory_matches_simulate(doc_namespace):
  """read_run gives back the series a run wrote; same scene, same probe values."""
  ns = doc_namespace
  r, sol = ns["r"], ns["sol"]
  np.testing.assert_allclose(r["probes"]["t"], sol.times, atol=1e-9)
  for name in ("P", "H1", "S1", "front"):
    np.testing.assert_allclose(r["probes"][name], sol.probes[name], rtol=1e-5, atol=1e-3)
  assert r["snapshots"][0]["time"] == 0.0
  assert r["snapshots"][-1]["position"].shape == np.asarray(ns["scene"].state.position).shape


def test_blocks_are_found_in_order():
  blocks = python_blocks()
  lines = [line for line, _ in blocks]
  assert lines == sorted(lines)
  text = open(DOC).read().splitlines()
  for line, src in blocks:
    assert text[line - 2].startswith("```python")
    assert text[line - 1] == src.splitlines()[0]


def test_state_and_physics_are_pytrees():
  scene = build(TINY)
  state, physics = scene.state, scene.physics
  leaves, treedef = jax.tree_util.tree_flatten(state)
  fields = [f.name for f in dataclasses.fields(ParticleState)]
  assert len(leaves) == len(fields) and all(isinstance(x, jax.Array) for x in leaves)
  n = state.n
  for name, x in zip(fields, leaves):        # leaves come in field order
    assert x is getattr(state, name)
    if name in ("time", "step", "dt_prev"):
      assert x.shape == (), name
    else:
      assert x.shape[0] == n, name
  again = jax.tree_util.tree_unflatten(treedef, leaves)
  assert isinstance(again, ParticleState) and again.n == n
  # through jit and tree_map, structure kept
  out = jax.jit(lambda s: s.replace(position=s.position * 1.0))(state)
  assert jax.tree_util.tree_structure(out) == treedef
  doubled = jax.tree_util.tree_map(lambda x: x * 2 if x.dtype == state.density.dtype else x,
                                   state)
  np.testing.assert_allclose(np.asarray(doubled.mass), 2 * np.asarray(state.mass))
  # Physics: coefficients are leaves (gradients reach them), choices are static
  pl, pdef = jax.tree_util.tree_flatten(physics)
  static = [f.name for f in dataclasses.fields(Physics) if f.metadata.get("static")]
  assert {"dim", "h", "two_phase"} <= set(static)
  assert len(pl) == len(dataclasses.fields(Physics)) - len(static)
  assert any(x is physics.gas_alpha for x in pl) and any(x is physics.delta for x in pl)
  assert jax.tree_util.tree_unflatten(pdef, pl).two_phase is True
  g = jax.grad(lambda ph: ph.gas_alpha * 2.0 + ph.delta)(physics)
  assert isinstance(g, Physics) and float(g.gas_alpha) == 2.0 and float(g.delta) == 1.0
  # counts are consistent with the lattice
  kind, phase = np.asarray(state.kind), np.asarray(state.phase)
  assert ((kind == FLUID) & (phase == WATER)).sum() == 4 * 5


def test_simulate_returns_probe_arrays_of_the_expected_length():
  scene = build(TINY)
  calls = []

  def n_fast(state):   # a custom probe: fluid particles faster than 1 cm/s
    speed = jnp.sqrt(jnp.sum(state.velocity**2, axis=-1))
    return jnp.sum((state.kind == FLUID) & (speed > 0.01))

  my = {**probes.from_config(scene.config, scene.physics), "n_fast": n_fast}
  sol = simulate(scene, probes=my, on_output=lambda t, s, v: calls.append((t, sorted(v))))
  expected = driver.output_times(0.0, 0.025, 0.01)
  np.testing.assert_allclose(expected, [0.01, 0.02, 0.025])
  np.testing.assert_allclose(sol.times, expected)
  assert set(sol.probes) == {"P", "L", "front", "n_fast"}
  for name, series in sol.probes.items():
    assert isinstance(series, np.ndarray) and series.shape == (3,), name
    assert np.all(np.isfinite(series)), name
  assert [t for t, _ in calls] == pytest.approx(list(expected))
  assert all(names == sorted(my) for _, names in calls)
  # the state comes back as the same pytree, advanced to t_end
  assert jax.tree_util.tree_structure(sol.state) == jax.tree_util.tree_structure(scene.state)
  assert float(sol.state.time) == pytest.approx(0.025, abs=1e-6)
  assert sol.stats.steps > 0 and int(sol.health.cause) == 0
  # the water column's level near the left wall is close to its height, 0.2 m
  assert 0.12 < sol.probes["L"][-1] < 0.26


def test_load_scene_overrides(tmp_path):
  cfg = load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"),
                   ["scene.dp=0.06", "time.t_end=0.01", "numerics.precision=float64"])
  assert cfg["scene"]["dp"] == 0.06 and cfg["time"]["t_end"] == 0.01
  assert cfg["numerics"]["precision"] == "float64" and cfg["scene"]["air"] is False
  from sph2p_jax.io.config import ConfigError
  with pytest.raises(ConfigError, match="scene.dpp"):
    load_scene(os.path.join(ROOT, "configs", "zhou1999_single_phase.toml"), ["scene.dpp=1"])
