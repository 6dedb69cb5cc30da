"""The run spec: frozen typed sections that mirror config.SCHEMA, defaults resolved once,
the TOML round trip, and no module downstream of the files reading the scene dict."""
from __future__ import annotations

import ast
import dataclasses
import os
import tomllib

import pytest

from sph2p_jax.io import config, spec
from tests.helpers import tiny_dam_break

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")
SCENES = ("zhou1999_two_phase.toml", "zhou1999_single_phase.toml")


def test_sections_and_fields_are_the_schema():
  """Every scene key is a field of its section's class, in the schema's order, and
  nothing else is: a key added to the schema without a field (or the reverse) fails."""
  assert list(spec.SECTIONS) == list(config.SCHEMA)
  assert [f.name for f in dataclasses.fields(spec.RunSpec)] == list(config.SCHEMA) + ["source"]
  for section, cls in spec.SECTIONS.items():
    assert [f.name for f in dataclasses.fields(cls)] == list(config.SCHEMA[section]), section
    for key, k in config.SCHEMA[section].items():
      if k.kind == "table_list":
        item = spec.ITEMS[(section, key)]
        assert [f.name for f in dataclasses.fields(item)] == list(k.item), (section, key)
  assert set(spec.ITEMS) == {(s, k) for s, keys in config.SCHEMA.items()
                             for k, v in keys.items() if v.kind == "table_list"}


@pytest.mark.parametrize("scene", SCENES)
def test_round_trip_and_frozen(scene):
  s = spec.load(os.path.join(CONFIGS, scene))
  assert spec.of(s) is s
  assert spec.of(s.to_config()) == s
  assert spec.of(config.stored(tomllib.loads(s.to_toml()))) == s     # what config.toml holds
  assert hash(s) == hash(spec.of(s.to_config()))
  assert isinstance(s.scene.tank, tuple) and isinstance(s.probes.pressure[0].point, tuple)
  with pytest.raises(dataclasses.FrozenInstanceError):
    s.physics.delta = 0.5
  first = s.to_config()
  first["physics"]["delta"] = 0.5                  # a copy: the spec does not change
  assert s.physics.delta == 0.1


def test_defaults_that_follow_other_keys_are_resolved_once():
  """scene.gravity by dim, numerics.skin by air, physics.visc_alpha_air by visc_alpha,
  physics.c_air_rule by c_air_ratio (config.resolve_defaults); given values are kept."""
  two = spec.of(tiny_dam_break(0.1))
  one = spec.of(tiny_dam_break(0.1, scene={"air": False}))
  assert two.scene.gravity == (0.0, -9.81)
  assert (two.numerics.skin, one.numerics.skin) == (0.1, 0.3)
  assert two.physics.visc_alpha_air == two.physics.visc_alpha == 0.02
  assert two.physics.c_air_rule == "ideal_gas" and two.physics.c_air_ratio is None
  assert two.physics.u_max is None              # the rule 2 sqrt(g L), in make_physics
  set_ = spec.of(tiny_dam_break(0.1, physics={"visc_alpha": 0.05, "c_air_ratio": 8.0},
                                numerics={"skin": 0.2}))
  assert set_.physics.visc_alpha_air == 0.05     # follows visc_alpha when unset
  assert (set_.physics.c_air_rule, set_.physics.c_air_ratio) == ("ratio", 8.0)
  assert set_.numerics.skin == 0.2
  own = spec.of(tiny_dam_break(0.1, physics={"visc_alpha_air": 0.01}))
  assert own.physics.visc_alpha_air == 0.01 and own.physics.visc_alpha == 0.02
  three = spec.of({**tiny_dam_break(0.1), "scene": {
      "dim": 3, "dp": 0.04, "tank": [0.48, 0.2, 0.32], "air": False,
      "water": [{"origin": [0, 0, 0], "size": [0.16, 0.2, 0.2]}]},
      "probes": {}})
  assert three.scene.gravity == (0.0, 0.0, -9.81) and three.scene.up == 2


def test_with_overrides_validates():
  s = spec.of(tiny_dam_break(0.1))
  finer = s.with_overrides(["scene.dp=0.02", "physics.delta=0.05"])
  assert (finer.scene.dp, finer.physics.delta) == (0.02, 0.05)
  assert (s.scene.dp, s.physics.delta) == (0.04, 0.1)
  # the defaults that follow other keys follow the overrides (laid over the scene as given)
  assert s.with_overrides(["physics.visc_alpha=0.05"]).physics.visc_alpha_air == 0.05
  assert s.with_overrides(["scene.air=false"]).numerics.skin == 0.3
  kept = spec.of(tiny_dam_break(0.1, physics={"visc_alpha_air": 0.01}))
  assert kept.with_overrides(["physics.visc_alpha=0.05"]).physics.visc_alpha_air == 0.01
  from_file = spec.load(os.path.join(CONFIGS, SCENES[0]))            # as written, too
  assert from_file.with_overrides(["scene.air=false"]).numerics.skin == 0.3
  assert from_file == spec.of(config.load_scene(os.path.join(CONFIGS, SCENES[0])))
  with pytest.raises(config.ConfigError, match="scene.dpp: unknown key"):
    s.with_overrides(["scene.dpp=0.02"])
  with pytest.raises(config.ConfigError, match="physics.delta: must be at most 1"):
    s.with_overrides(["physics.delta=2"])


def test_derived_fields():
  s = spec.load(os.path.join(CONFIGS, SCENES[0]))
  assert s.scene.water_depth == 0.6
  assert s.output.snapshot_stride == 10          # 0.05 s snapshots, 0.005 s probe rows


# Modules that read the scene file's dict: the schema's and the spec's. Every other module
# of the package reads the RunSpec (issue 15: nothing downstream reads the raw dict).
DICT_READERS = {"config.py", "spec.py"}


# Section names that are no other dict's key in the package ("time", "health" and
# "probes" are also keys of a checkpoint, a snapshot and output.read_run's dict): a
# subscript by one of these is a scene read.
SECTION_ONLY = {"scene", "walls", "physics", "numerics", "output"}


def _scene_reads(source: str) -> list:
  """Line numbers of cfg["scene"]-style subscripts (a section name above) and of
  X["time"]["t_end"]-style ones (any section, then one of its keys)."""
  lines = []
  for node in ast.walk(ast.parse(source)):
    if not (isinstance(node, ast.Subscript) and isinstance(node.slice, ast.Constant)):
      continue
    key, inner = node.slice.value, node.value
    if key in SECTION_ONLY:
      lines.append(node.lineno)
    elif (isinstance(inner, ast.Subscript) and isinstance(inner.slice, ast.Constant)
          and inner.slice.value in config.SCHEMA
          and key in config.SCHEMA[inner.slice.value]):
      lines.append(node.lineno)
  return lines


def test_the_scene_read_finder_finds_them():
  src = ('sc = cfg["scene"]\nt = cfg["time"]["t_end"]\nok = ck["time"]\n'
         'ok2 = f["health"]["rebuilds"]\nbad = c["health"]["dt_floor"]\n')
  assert _scene_reads(src) == [1, 2, 5]


def test_no_module_downstream_indexes_a_scene_section():
  """No cfg["scene"], cfg["time"]["t_end"], ... outside config.py and spec.py."""
  pkg = os.path.join(ROOT, "sph2p_jax")
  found = []
  for name in sorted(os.listdir(pkg)):
    if name.endswith(".py") and name not in DICT_READERS:
      with open(os.path.join(pkg, name)) as f:
        found += [f"{name}:{n}" for n in _scene_reads(f.read())]
  assert found == []
