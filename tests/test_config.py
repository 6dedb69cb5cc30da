"""Scene files: schema validation messages, defaults, --set overrides, to_toml round trip."""
from __future__ import annotations

import copy
import math
import os
import re
import tomllib

import pytest

from sph2p_jax import api
from sph2p_jax.io import config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ZHOU = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")

# A small, valid two-phase scene written as TOML text; the bad scenes below edit it.
GOOD = """\
[scene]
dim = 2
dp = 0.03
tank = [3.22, 1.0]
air = true

[[scene.water]]
origin = [0.0, 0.0]
size = [1.2, 0.6]

[time]
t_end = 0.5

[[probes.pressure]]
name = "P"
point = [3.22, 0.16]

[[probes.level]]
name = "H1"
x = 2.725

[[probes.front]]
name = "front"

[output]
every = 0.005
snapshot_every = 0.05
"""


def _write(tmp_path, text, name="scene.toml"):
  path = tmp_path / name
  path.write_text(text)
  return str(path)


def _error(tmp_path, text, overrides=()) -> config.ConfigError:
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(_write(tmp_path, text), overrides)
  msg = str(info.value)
  assert "\n" not in msg, f"a ConfigError must be one line: {msg!r}"
  return info.value


def _raw():
  return tomllib.loads(GOOD)


def _validate_error(raw) -> str:
  with pytest.raises(config.ConfigError) as info:
    config.validate(raw)
  return str(info.value)


# --------------------------------------------------------------------------- bad scenes

def test_good_scene_is_valid(tmp_path):
  cfg = config.load_scene(_write(tmp_path, GOOD))
  assert cfg["scene"]["dp"] == 0.03
  assert cfg["scene"]["water"] == [{"origin": [0.0, 0.0], "size": [1.2, 0.6]}]


def test_unknown_key_suggests_nearest_name(tmp_path):
  err = _error(tmp_path, GOOD.replace("dp = 0.03", "dp = 0.03\ndpp = 0.03"))
  assert str(err) == "scene.dpp: unknown key (did you mean 'dp'?)"
  assert err.key == "scene.dpp"


def test_unknown_key_in_a_water_block_suggests_origin(tmp_path):
  err = _error(tmp_path, GOOD.replace("origin = [0.0, 0.0]", "orign = [0.0, 0.0]"))
  assert str(err).startswith("scene.water[0].orign: unknown key")
  assert "did you mean 'origin'" in str(err)


def test_unknown_key_without_close_match_lists_valid_keys():
  raw = _raw()
  raw["probes"]["front"][0]["zzzz"] = 1
  msg = _validate_error(raw)
  assert msg == "probes.front[0].zzzz: unknown key (valid: min_particles, name)"


def test_unknown_section_suggests_nearest_section(tmp_path):
  err = _error(tmp_path, GOOD + "\n[physic]\ndelta = 0.1\n")
  assert str(err) == "physic: unknown section (did you mean 'physics'?)"


def test_wrong_type_string_for_number(tmp_path):
  err = _error(tmp_path, GOOD.replace("dp = 0.03", 'dp = "a"'))
  assert str(err) == "scene.dp: must be a number, got str 'a'"


def test_wrong_type_bool_for_number_is_refused():
  raw = _raw()
  raw["time"]["t_end"] = True
  assert _validate_error(raw) == "time.t_end: must be a number, got bool True"


@pytest.mark.parametrize("dp", ["0.0", "-0.03"])
def test_non_positive_dp(tmp_path, dp):
  err = _error(tmp_path, GOOD.replace("dp = 0.03", f"dp = {dp}"))
  assert str(err) == f"scene.dp: must be greater than 0, got {float(dp)!r}"


def test_dp_above_upper_bound():
  raw = _raw()
  raw["scene"]["dp"] = 2.0
  assert _validate_error(raw) == "scene.dp: must be at most 1, got 2.0"


def test_water_block_outside_the_tank(tmp_path):
  err = _error(tmp_path, GOOD.replace("origin = [0.0, 0.0]", "origin = [2.5, 0.0]"))
  assert str(err) == ("scene.water[0]: lies outside the tank: axis 0 spans [2.5, 3.7] m, "
                      "the tank [0, 3.22] m")


def test_water_block_negative_origin_is_outside():
  raw = _raw()
  raw["scene"]["water"][0]["origin"] = [0.0, -0.1]
  assert "lies outside the tank: axis 1 spans [-0.1, 0.5] m" in _validate_error(raw)


def test_water_block_thinner_than_dp(tmp_path):
  err = _error(tmp_path, GOOD.replace("size = [1.2, 0.6]", "size = [1.2, 0.01]"))
  assert str(err) == ("scene.water[0].size[1]: 0.01 m is thinner than dp = 0.03 m: "
                      "the block holds no particle")


def test_pressure_probe_outside_the_tank(tmp_path):
  err = _error(tmp_path, GOOD.replace("point = [3.22, 0.16]", "point = [4.0, 0.16]"))
  assert str(err) == ("probes.pressure[P].point: component 0 = 4 m is outside the tank "
                      "[0, 3.22] m")


def test_level_probe_outside_the_tank(tmp_path):
  err = _error(tmp_path, GOOD.replace("x = 2.725", "x = -0.5"))
  assert str(err) == "probes.level[H1].x: -0.5 m is outside the tank [0, 3.22] m"


def test_missing_required_key_tank(tmp_path):
  err = _error(tmp_path, GOOD.replace("tank = [3.22, 1.0]\n", ""))
  assert str(err).startswith("scene.tank: is required")
  assert err.key == "scene.tank"


def test_missing_required_key_in_a_probe():
  raw = _raw()
  del raw["probes"]["level"][0]["x"]
  assert _validate_error(raw) == "probes.level[0].x: is required (float)"


def test_missing_time_section():
  raw = _raw()
  del raw["time"]
  assert _validate_error(raw) == "time: section [time] is required (with t_end)"


def test_missing_water_blocks():
  raw = _raw()
  raw["scene"]["water"] = []
  assert _validate_error(raw) == "scene.water: needs at least one water block"


def test_water_as_a_single_table_is_refused(tmp_path):
  text = GOOD.replace("[[scene.water]]", "[scene.water]")
  err = _error(tmp_path, text)
  assert str(err) == "scene.water: must be a list of tables ([[...]] in TOML)"


def test_wrong_vector_length(tmp_path):
  err = _error(tmp_path, GOOD.replace("tank = [3.22, 1.0]", "tank = [3.22, 1.0, 0.5]"))
  assert str(err) == "scene.tank: must have 2 components (scene.dim = 2), got 3"


def test_wrong_gravity_length():
  raw = _raw()
  raw["scene"]["gravity"] = [0.0, 0.0, -9.81]
  assert _validate_error(raw) == "scene.gravity: must have 2 components (scene.dim = 2), got 3"


def test_vector_component_type_names_the_index():
  raw = _raw()
  raw["scene"]["tank"] = [3.22, "x"]
  assert _validate_error(raw) == "scene.tank[1]: must be a number, got str 'x'"


def test_tank_smaller_than_three_dp():
  raw = _raw()
  raw["scene"]["tank"] = [3.22, 0.05]
  raw["scene"]["water"][0]["size"] = [1.2, 0.04]
  assert _validate_error(raw) == "scene.tank[1]: must be at least 3 dp = 0.09 m, got 0.05"
  # exactly 3 dp is enough, whatever 3 * dp rounds to (3 * 0.1 = 0.30000000000000004)
  for dp, side in ((0.1, 0.3), (0.07, 0.21)):
    raw = _raw()
    raw["scene"].update(dp=dp, tank=[3.22, side], air=False)
    raw["scene"]["water"][0]["size"] = [1.2, side]
    raw["probes"] = {}
    assert config.validate(raw)["scene"]["tank"] == [3.22, side]


def test_a_scene_without_gravity_needs_u_max():
  """The water's sound speed c_coef max(u_max, sqrt(g L)) is zero without gravity and
  u_max: refused at validation (it was a ValueError when the scene was built, after the
  run directory had been prepared)."""
  raw = _raw()
  raw["scene"]["gravity"] = [0.0, 0.0]
  assert _validate_error(copy.deepcopy(raw)).startswith(
      "physics.u_max: the water's sound speed c_coef max(u_max, sqrt(g L)) is zero")
  raw["physics"] = {"u_max": 0.0}
  assert _validate_error(copy.deepcopy(raw)).startswith("physics.u_max: ")
  raw["physics"] = {"u_max": 2.0}
  config.validate(raw)


def test_sorted_cells_with_a_sparse_format_is_refused_at_validation():
  raw = _raw()
  raw["numerics"] = {"neighbour_method": "sorted_cells", "neighbour_format": "sparse"}
  assert _validate_error(raw).startswith(
      "numerics.neighbour_method: sorted_cells builds dense lists only, and "
      "numerics.neighbour_format is 'sparse'")


def test_mdbc_in_a_scene_of_fewer_than_160_particles_builds_its_sorted_cells_list():
  """neighbour_method auto picks all_pairs below 160 particles, but mdbc's ghost nodes
  need the sorted_cells list: auto takes it for them (a 144-particle mdbc scene failed
  to build)."""
  from sph2p_jax import api
  raw = tomllib.loads(GOOD)
  raw["scene"].update(dp=0.1, tank=[0.4, 0.4], air=False)
  raw["scene"]["water"][0].update(size=[0.2, 0.2])
  raw["walls"] = {"model": "mdbc"}
  raw["probes"] = {}
  scene = api.build(config.validate(raw))
  assert scene.state.n < 160
  assert api.make_search(scene).method == "sorted_cells"


def test_a_force_probe_sampled_finer_than_a_million_points_is_refused():
  raw = _raw()
  raw["probes"]["force"] = [{"name": "F", "start": [3.22, 0.0], "end": [3.22, 1.0],
                             "spacing": 1e-12}]
  assert _validate_error(copy.deepcopy(raw)).startswith(
      "probes.force[F].spacing: 1e-12 m samples the patch at 1e+12 points, more than 1e+06")
  raw["probes"]["force"][0]["spacing"] = 1e-300
  assert "probes.force[F].spacing" in _validate_error(copy.deepcopy(raw))
  raw["probes"]["force"][0]["spacing"] = 1e-5          # 1e5 points: taken
  config.validate(raw)


def test_a_maxz_gauge_distance_beyond_a_kilometre_is_refused():
  raw = _raw()
  raw["probes"]["maxz"] = [{"name": "M", "point": [3.22, 0.0], "distlimit": 1e200}]
  assert _validate_error(raw).startswith("probes.maxz[0].distlimit: must be at most 1000, got 1e+200")


def test_a_fragment_nested_deeper_than_any_key_is_refused_by_its_name(tmp_path):
  frag = _write(tmp_path, "[" + ".".join(["a"] * 3000) + "]\nx = 1\n", "deep.toml")
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(_write(tmp_path, GOOD), fragments=[frag])
  assert str(info.value).startswith(f"a: {frag}: tables nested more than 8 deep")


def test_choice_out_of_range():
  raw = _raw()
  raw["scene"]["dim"] = 4
  assert _validate_error(raw) == "scene.dim: must be one of [2, 3], got 4"
  raw = _raw()
  raw["numerics"] = {"precision": "float16"}
  assert _validate_error(raw) == ("numerics.precision: must be one of ['float32', 'float64'], "
                                  "got 'float16'")


def test_float_for_integer_key():
  raw = _raw()
  raw["scene"]["boundary_layers"] = 2.5
  assert _validate_error(raw) == "scene.boundary_layers: must be an integer, got 2.5"


def test_bool_for_integer_key_message_grammar():
  raw = _raw()
  raw["scene"]["boundary_layers"] = True
  assert _validate_error(raw) == "scene.boundary_layers: must be an integer, got bool True"


def test_missing_file(tmp_path):
  path = str(tmp_path / "nope.toml")
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(path)
  assert str(info.value) == f"scene file not found: {path}"
  scene = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
  with pytest.raises(config.ConfigError) as info:      # a missing --with names itself
    config.read_scene(scene, fragments=[path])
  assert str(info.value) == f"fragment file not found: {path}"


def test_directory_instead_of_file(tmp_path):
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(str(tmp_path))
  assert str(info.value) == f"scene file is a directory: {tmp_path}"


def test_invalid_toml(tmp_path):
  err = _error(tmp_path, GOOD.replace("dp = 0.03", "dp = = 0.03"))
  assert "is not valid TOML" in str(err)
  assert "line 3" in str(err)   # tomllib's position of the error is kept


@pytest.mark.parametrize("value", ["nan", "inf", "-inf"])
def test_non_finite_number(tmp_path, value):
  err = _error(tmp_path, GOOD.replace("t_end = 0.5", f"t_end = {value}"))
  assert str(err).startswith("time.t_end: must be finite, got ")
  assert str(err).endswith(repr(float(value)))


def test_nan_in_a_vector(tmp_path):
  err = _error(tmp_path, GOOD.replace("tank = [3.22, 1.0]", "tank = [nan, 1.0]"))
  assert str(err) == "scene.tank[0]: must be finite, got nan"


def test_integer_beyond_float_range_is_a_config_error(tmp_path):
  _error(tmp_path, GOOD.replace("t_end = 0.5", "t_end = 1" + "0" * 400))


def test_huge_particle_count_refused_with_memory_estimate(tmp_path):
  err = _error(tmp_path, GOOD.replace("dp = 0.03", "dp = 0.0001"))
  msg = str(err)
  assert msg.startswith("scene.dp: dp = 0.0001 m gives about ")
  m = re.search(r"about ([\d,]+) particles \(about ([\d.]+) GiB\)", msg)
  assert m, msg
  n = int(m.group(1).replace(",", ""))
  # 32200 x 10000 fluid (air fills the tank) plus 4 wall layers
  assert n == 32200 * 10000 + (32208 * 10008 - 32200 * 10000)
  assert float(m.group(2)) == pytest.approx(n * config.BYTES_PER_PARTICLE / 2**30, abs=0.05)
  assert "raise dp" in msg


def test_max_particles_limit_refuses_small_scene(tmp_path):
  err = _error(tmp_path, GOOD + "\n[numerics]\nmax_particles = 1000\n")
  assert "numerics.max_particles = 1,000" in str(err)
  n = config.estimate_particles(config.load_scene(_write(tmp_path, GOOD, "ok.toml")))
  assert f"about {n:,} particles" in str(err)


def test_estimate_particles_single_phase_counts_only_water():
  cfg = config.validate(_raw())
  n_air = config.estimate_particles(cfg)
  raw = _raw()
  raw["scene"]["air"] = False
  n_water = config.estimate_particles(config.validate(raw))
  walls = (107 + 8) * (33 + 8) - 107 * 33       # round(3.22/0.03) = 107, round(1/0.03) = 33
  assert n_air == 107 * 33 + walls
  assert n_water == 40 * 20 + walls


def test_air_top_fills_the_air_to_its_height_and_is_refused_where_it_cannot_hold():
  """scene.air_top: the estimate counts the lattice below it (the water above it too),
  as scene.build lays it; refused without air, above the tank, thinner than two
  layers, and in an air stiffer than the water (its free surface does not stay put)."""
  soft = {"c_air_ratio": 1.0}
  for top, n in [(0.6, 107 * 20), (0.3, 107 * 10 + 40 * 10)]:
    raw = _raw()
    raw["scene"]["air_top"] = top
    raw["physics"] = dict(soft)
    cfg = config.validate(raw)
    walls = (107 + 8) * (33 + 8) - 107 * 33
    assert config.estimate_particles(cfg) == n + walls == api.build(cfg).state.n
  cases = [({"air": False}, soft, "it needs scene.air = true"),
           ({"air_top": 1.5}, soft, "1.5 m is above the tank's top (1 m)"),
           ({"air_top": 0.05}, soft, "less than two layers of air at dp = 0.03 m"),
           ({}, {}, "not c_air_rule = 'ideal_gas'"),
           ({}, {"c_air_ratio": 2.0}, "not c_air_ratio = 2"),
           ({}, {"c_air_rule": "equal_b"}, "not c_air_rule = 'equal_b'")]
  for scene, physics, words in cases:
    raw = _raw()
    raw["scene"].update({"air_top": 0.6, **scene})
    raw["physics"] = physics
    with pytest.raises(config.ConfigError) as info:
      config.validate(raw)
    assert str(info.value).startswith("scene.air_top: ") and words in str(info.value)


@pytest.mark.parametrize("snap", ["0.012", "0.001"])
def test_snapshot_every_not_a_multiple_of_every(tmp_path, snap):
  err = _error(tmp_path, GOOD.replace("snapshot_every = 0.05", f"snapshot_every = {snap}"))
  assert str(err) == "output.snapshot_every: must be a whole multiple of output.every = 0.005 s"


def test_duplicate_probe_names(tmp_path):
  err = _error(tmp_path, GOOD.replace('name = "H1"', 'name = "P"'))
  assert str(err) == "probes: probe name 'P' is used twice"


@pytest.mark.parametrize("name", ["t", "a,b", ""])
def test_bad_probe_names(name):
  raw = _raw()
  raw["probes"]["level"][0]["name"] = name
  assert _validate_error(raw) == (f"probes: probe name {name!r} must be letters, digits, "
                                  "_ or - (not 't')")


def test_health_band_must_bracket_one():
  raw = _raw()
  raw["health"] = {"water_band": [1.1, 1.2]}
  assert _validate_error(raw) == ("health.water_band: must be [lo, hi] with 0 < lo < 1 < hi, "
                                  "got [1.1, 1.2]")


def test_override_syntax_errors():
  with pytest.raises(config.ConfigError, match="an override must read KEY=VALUE"):
    config.parse_override("scene.dp")
  with pytest.raises(config.ConfigError, match="an override key must be section.key"):
    config.parse_override("dp=0.1")
  with pytest.raises(config.ConfigError, match="'dp' is not a table"):
    config.apply_overrides(_raw(), ["scene.dp.x=1"])


def test_bad_override_is_validated_like_the_file(tmp_path):
  err = _error(tmp_path, GOOD, ["scene.dpp=0.05"])
  assert str(err) == "scene.dpp: unknown key (did you mean 'dp'?)"
  err = _error(tmp_path, GOOD, ["scene.air=yes"])
  assert str(err) == "scene.air: must be true or false, got 'yes'"


# --------------------------------------------------------------------------- good path

def test_defaults_filled(tmp_path):
  cfg = config.load_scene(_write(tmp_path, GOOD))
  assert cfg["physics"]["delta"] == 0.1
  assert cfg["scene"]["h_factor"] == 2.0
  assert cfg["walls"]["model"] == "adami"
  assert cfg["physics"]["visc_alpha"] == 0.02
  assert cfg["physics"]["viscosity_form"] == "monaghan"
  assert cfg["scene"]["gravity"] == [0.0, -9.81]
  assert cfg["scene"]["boundary_layers"] == 4
  assert (cfg["time"]["scheme"], cfg["time"]["cfl"]) == ("kick_drift", 0.4)
  assert cfg["walls"]["confine"] == "air"
  assert cfg["numerics"]["precision"] == "float32"
  assert cfg["probes"]["front"] == [{"name": "front", "min_particles": 3}]
  assert cfg["health"]["water_band"] == [0.8, 1.25]
  assert set(cfg) == set(config.SCHEMA)
  for section, schema in config.SCHEMA.items():
    assert set(cfg[section]) == set(schema), section


def test_defaults_are_not_shared_between_loads():
  a = config.validate(_raw())
  a["health"]["water_band"].append(9.0)
  b = config.validate(_raw())
  assert b["health"]["water_band"] == [0.8, 1.25]
  assert config.SCHEMA["health"]["water_band"].default == [0.8, 1.25]


def test_gravity_default_in_3d():
  raw = _raw()
  raw["scene"].update(dim=3, tank=[1.0, 0.5, 0.6])
  raw["scene"]["water"] = [{"origin": [0.0, 0.0, 0.0], "size": [0.3, 0.5, 0.3]}]
  raw["probes"] = {}
  cfg = config.validate(raw)
  assert cfg["scene"]["gravity"] == [0.0, 0.0, -9.81]


def test_integers_become_floats_for_float_keys():
  raw = _raw()
  raw["scene"]["tank"] = [4, 1]
  raw["time"]["t_end"] = 1
  cfg = config.validate(raw)
  assert cfg["scene"]["tank"] == [4.0, 1.0] and isinstance(cfg["scene"]["tank"][0], float)
  assert isinstance(cfg["time"]["t_end"], float)


def test_overrides_parsed_as_toml(tmp_path):
  path = _write(tmp_path, GOOD)
  overrides = ["scene.tank=[3.22,1.2]", "scene.air=false", "numerics.precision=float64",
               "scene.dp = 0.06", 'physics.pressure_form="printed"', "time.chunk=16"]
  assert config.parse_override("scene.tank=[3.22,1.2]") == (["scene", "tank"], [3.22, 1.2])
  assert config.parse_override("scene.air=false") == (["scene", "air"], False)
  assert config.parse_override("numerics.precision=float64") == (
      ["numerics", "precision"], "float64")
  assert config.parse_override("time.chunk=16") == (["time", "chunk"], 16)
  cfg = config.load_scene(path, overrides)
  assert cfg["scene"]["tank"] == [3.22, 1.2]
  assert cfg["scene"]["air"] is False
  assert cfg["numerics"]["precision"] == "float64"
  assert cfg["scene"]["dp"] == 0.06
  assert cfg["physics"]["pressure_form"] == "printed"
  assert cfg["time"]["chunk"] == 16


def test_later_override_wins_and_raw_is_not_mutated():
  raw = _raw()
  before = copy.deepcopy(raw)
  out = config.apply_overrides(raw, ["scene.dp=0.05", "scene.dp=0.04", "physics.delta=0.2"])
  assert raw == before
  assert out["scene"]["dp"] == 0.04
  assert out["physics"] == {"delta": 0.2}


@pytest.mark.parametrize("path", [ZHOU, os.path.join(ROOT, "configs",
                                                     "zhou1999_single_phase.toml")])
def test_to_toml_round_trip(path):
  cfg = config.load_scene(path, ["scene.dp=0.05"])
  text = config.to_toml(cfg)
  back = config.validate(tomllib.loads(text))
  assert back == cfg
  # and the text is stable: a second round gives the same text
  assert config.to_toml(back) == text


def test_to_toml_round_trip_of_awkward_values():
  raw = _raw()
  raw["physics"] = {"p_background": 1e-7, "u_max": 123456789.0 / 1e6, "c_coef": 1.0}
  raw["numerics"] = {"max_particles": 10**10, "precision": "float64"}
  # a table-list item's unset key (None) is left out of the text, as a section's is
  raw["probes"] = {"level": [{"name": "a-b_1", "x": 1.0}],
                   "force": [{"name": "F", "start": [3.22, 0.0], "end": [3.22, 1.0]},
                             {"name": "G", "start": [0.0, 0.0], "end": [0.0, 1.0],
                              "spacing": 0.01}]}
  cfg = config.validate(raw)
  back = config.validate(tomllib.loads(config.to_toml(cfg)))
  assert back == cfg
  assert back["physics"]["p_background"] == 1e-7
  assert back["probes"]["pressure"] == [] and back["probes"]["front"] == []
  assert [f["spacing"] for f in back["probes"]["force"]] == [None, 0.01]


def test_zhou_config_values():
  cfg = config.load_scene(ZHOU)
  assert cfg["scene"]["air"] is True
  assert cfg["output"]["every"] == 0.005
  assert [p["name"] for p in cfg["probes"]["level"]] == ["H1", "S1"]
  # gauges 0.495 m and 0.992 m from the impact wall
  assert [round(3.22 - p["x"], 6) for p in cfg["probes"]["level"]] == [0.495, 0.992]
  assert math.isclose(cfg["probes"]["pressure"][0]["point"][1], 0.16)


def test_a_fragment_is_laid_over_the_scene_before_the_overrides(tmp_path):
  frag = tmp_path / "calibrated.toml"
  frag.write_text("[physics]\ngas_alpha = 0.37\ndelta = 0.05\n")
  cfg = config.load_scene(ZHOU, ["physics.delta=0.07"], fragments=[frag])
  assert cfg["physics"]["gas_alpha"] == 0.37 and cfg["physics"]["delta"] == 0.07
  assert cfg["scene"]["dp"] == config.load_scene(ZHOU)["scene"]["dp"]   # the rest kept


def test_a_bad_fragment_names_the_key_and_the_file(tmp_path):
  frag = tmp_path / "bad.toml"
  frag.write_text("[physics]\ngas_alpfa = 0.3\n")
  with pytest.raises(config.ConfigError, match="gas_alpha"):
    config.load_scene(ZHOU, fragments=[frag])
  frag.write_text("scene = 3\n")
  with pytest.raises(config.ConfigError, match="bad.toml"):
    config.load_scene(ZHOU, fragments=[frag])
  with pytest.raises(config.ConfigError, match="not found"):
    config.load_scene(ZHOU, fragments=[tmp_path / "missing.toml"])


def test_the_previous_defaults_fragment_restores_them_over_a_scene():
  """configs/fragments/previous_defaults.toml lays exactly the five settings that were the
  defaults until 2026-12-17 over a scene (the Zhou scenes name their wall model and alpha,
  so they are set back too) and keeps the rest."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  scene = os.path.join(root, "configs", "zhou1999_two_phase.toml")
  frag = os.path.join(root, "configs", "fragments", "previous_defaults.toml")
  base, cfg = config.load_scene(scene), config.load_scene(scene, [], [frag])
  assert (base["scene"]["h_factor"], base["scene"]["boundary_layers"]) == (2.0, 4)
  assert (cfg["scene"]["h_factor"], cfg["scene"]["boundary_layers"]) == (1.5, 3)
  assert (base["walls"]["model"], cfg["walls"]["model"]) == ("adami", "mirror")
  assert (cfg["physics"]["visc_alpha"], cfg["physics"]["viscosity_form"]) == (0.1, "all_pairs")
  changed = {(s, k) for s in base for k in base[s] if base[s][k] != cfg[s][k]}
  assert changed == {("scene", "h_factor"), ("scene", "boundary_layers"), ("walls", "model"),
                     ("physics", "visc_alpha"), ("physics", "viscosity_form"),
                     ("physics", "visc_alpha_air")}     # unset: it follows visc_alpha
  assert cfg["physics"]["visc_alpha_air"] == 0.1


def test_the_soft_air_fragment_lays_the_water_sound_speed_and_the_impedance_form():
  """configs/fragments/soft_air.toml over the two-phase Zhou scene: c_air = c_water
  (the rule "ratio" at 1), the impedance form, the air shifted and bounded at the
  tank's faces, the skin 0.3 h, the air's density band to 6 rho0; nothing else
  changes."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  scene = os.path.join(root, "configs", "zhou1999_two_phase.toml")
  frag = os.path.join(root, "configs", "fragments", "soft_air.toml")
  base, cfg = config.load_scene(scene), config.load_scene(scene, [], [frag])
  assert (cfg["physics"]["c_air_rule"], cfg["physics"]["c_air_ratio"]) == ("ratio", 1.0)
  assert (base["physics"]["pressure_form"], cfg["physics"]["pressure_form"]) == (
      "interface", "impedance")
  assert (base["numerics"]["skin"], cfg["numerics"]["skin"]) == (0.1, 0.3)
  assert (base["physics"]["shifting"], cfg["physics"]["shifting"]) == ("none", "air")
  # the fragment sets the bound itself (the soft air needs it whatever the default)
  assert (base["walls"]["confine"], cfg["walls"]["confine"]) == ("air", "air")
  assert (list(base["health"]["air_band"]), list(cfg["health"]["air_band"])) == (
      [0.3, 3.0], [0.3, 6.0])
  changed = {(s, k) for s in base for k in base[s] if base[s][k] != cfg[s][k]}
  assert changed == {("physics", "c_air_rule"), ("physics", "c_air_ratio"),
                     ("physics", "pressure_form"), ("physics", "shifting"),
                     ("numerics", "skin"), ("health", "air_band")}
  from sph2p_jax import api
  ph = api.build(cfg).physics
  assert float(ph.c0_air) == pytest.approx(float(ph.c0_water), rel=1e-6)
  # the bound is the tank as built (107 x 33 spacings of 0.03: 3.21 x 0.99 m), dp / 2 in
  assert ph.confine == "air"
  assert ph.confine_lo == pytest.approx((0.015, 0.015))
  assert ph.confine_hi == pytest.approx((3.195, 0.975))


def test_the_verlet_fragment_gives_back_the_papers_scheme_and_unbounded_walls():
  """configs/fragments/verlet.toml over the two-phase Zhou scene: the defaults until
  2026-12-25, the paper's Verlet at its cfl 0.2 and walls.confine = "none"; nothing
  else changes, and the Physics is the scheme's and the bound's."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  scene = os.path.join(root, "configs", "zhou1999_two_phase.toml")
  frag = os.path.join(root, "configs", "fragments", "verlet.toml")
  base, cfg = config.load_scene(scene), config.load_scene(scene, [], [frag])
  assert (base["time"]["scheme"], base["time"]["cfl"], base["walls"]["confine"]) == (
      "kick_drift", 0.4, "air")
  assert (cfg["time"]["scheme"], cfg["time"]["cfl"], cfg["walls"]["confine"]) == (
      "verlet", 0.2, "none")
  changed = {(s, k) for s in base for k in base[s] if base[s][k] != cfg[s][k]}
  assert changed == {("time", "scheme"), ("time", "cfl"), ("walls", "confine")}
  from sph2p_jax import api
  ph = api.build(cfg).physics
  assert (ph.scheme, ph.confine, ph.confine_lo) == ("verlet", "none", ())
  assert float(ph.cfl) == pytest.approx(0.2)


def test_air_rule_resolved_once_and_conflicts_refused():
  base = {"scene": {"dp": 0.05, "tank": [1.0, 0.5], "air": True,
                    "water": [{"origin": [0.0, 0.0], "size": [0.3, 0.2]}]},
          "time": {"t_end": 0.1}}
  assert config.validate(base)["physics"]["c_air_rule"] == config.DEFAULT_C_AIR_RULE
  ratio = config.validate({**base, "physics": {"c_air_ratio": 8.0}})["physics"]
  assert ratio["c_air_rule"] == "ratio" and ratio["c_air_ratio"] == 8.0
  # the resolved config validates to itself (run directories store it)
  import tomllib
  assert config.validate(tomllib.loads(config.to_toml(
      config.validate({**base, "physics": {"c_air_ratio": 8.0}}))))["physics"] == ratio
  with pytest.raises(config.ConfigError, match="physics.c_air_ratio.*needs c_air_ratio"):
    config.validate({**base, "physics": {"c_air_rule": "ratio"}})
  with pytest.raises(config.ConfigError, match="physics.c_air_ratio: applies only with"):
    config.validate({**base, "physics": {"c_air_rule": "ideal_gas", "c_air_ratio": 8.0}})
  with pytest.raises(config.ConfigError, match="physics.c_air_rule"):
    config.validate({**base, "physics": {"c_air_rule": "real"}})


def test_a_stored_config_from_before_the_air_rule_keeps_the_air_it_ran_with():
  """config.toml written before physics.c_air_rule existed (2026-12-17) lacks the key;
  that run had the paper's equal-B air, not today's default, and a resume or a metric
  of it must not switch its air."""
  import tomllib
  base = {"scene": {"dp": 0.05, "tank": [1.0, 0.5], "air": True,
                    "water": [{"origin": [0.0, 0.0], "size": [0.3, 0.2]}]},
          "time": {"t_end": 0.1}}
  old_text = "\n".join(line for line in config.to_toml(config.validate(base)).splitlines()
                       if not line.startswith("c_air_rule"))
  old = tomllib.loads(old_text)
  assert "c_air_rule" not in old["physics"]
  assert config.validate(old)["physics"]["c_air_rule"] == "ideal_gas"    # today's default
  assert config.validate(config.stored(old))["physics"]["c_air_rule"] == "equal_b"
  with_ratio = {**old, "physics": {**old["physics"], "c_air_ratio": 8.0}}
  assert config.validate(config.stored(with_ratio))["physics"]["c_air_rule"] == "ratio"
  new = tomllib.loads(config.to_toml(config.validate(base)))
  assert config.validate(config.stored(new))["physics"]["c_air_rule"] == "ideal_gas"


def test_the_memory_check_is_the_command_lines_not_validations(tmp_path):
  """validate gives the same answer on every machine (only numerics.max_particles
  bounds it); config.check_memory, which the command lines call, refuses what the
  machine's memory cannot hold, with the estimate and what is available."""
  cfg = config.load_scene(_write(tmp_path, GOOD.replace("dp = 0.03", "dp = 0.002"), "s.toml"))
  n = config.estimate_particles(cfg)
  assert n * config.BYTES_PER_PARTICLE > 2**30            # 1.6 GB: validates anyway
  config.check_memory(cfg, available=64 * 2**30)          # fits in 64 GiB
  with pytest.raises(config.ConfigError) as info:
    config.check_memory(cfg, available=2**30)
  msg = str(info.value)
  assert msg.startswith(f"scene.dp: dp = 0.002 m gives about {n:,} particles")
  assert "more than this machine can hold (1.0 GiB available): raise dp" in msg


@pytest.mark.parametrize("overrides", [(), ("physics.c_air_ratio=8",),
                                       ("numerics.skin=0.2", "physics.visc_alpha_air=0.05"),
                                       ('time.scheme="kick_drift"',)])
@pytest.mark.parametrize("scene", ["zhou1999_two_phase.toml", "zhou1999_single_phase.toml"])
def test_validation_is_idempotent(scene, overrides):
  """A validated config validates to itself (its None defaults included), so api.build
  can validate whatever it is given instead of guessing from its keys."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", scene), list(overrides))
  assert config.validate(copy.deepcopy(cfg)) == cfg


@pytest.mark.parametrize("overrides,cfl", [
    ((), 0.4), (('time.scheme="verlet"',), 0.2), (('time.scheme="symplectic"',), 0.2),
    (('time.scheme="kick_drift"',), 0.4),
    (('time.scheme="kick_drift"', "time.cfl=0.3"), 0.3), (("time.cfl=0.1",), 0.1)])
def test_cfl_defaults_by_scheme(overrides, cfl):
  """time.cfl unset is the scheme's (config.DEFAULT_CFL: each about half the smallest
  that failed, docs/stability.md); set, it is kept; the Physics made from it holds it."""
  cfg = config.load_scene(os.path.join(ROOT, "configs", "zhou1999_two_phase.toml"),
                          list(overrides))
  assert cfg["time"]["cfl"] == cfl
  from sph2p_jax.physics import params
  assert float(params.make_physics(dim=2, dp=0.03, gravity=(0.0, -9.81), water_depth=0.6,
                                   two_phase=True, scheme=cfg["time"]["scheme"]).cfl) == \
      pytest.approx(config.DEFAULT_CFL[cfg["time"]["scheme"]])


@pytest.mark.parametrize("start,end,message", [
    ([3.22, 0.0], [3.22, 1.4], "probes.force[F].end: component 1 = 1.4 m is outside the tank "
                               "[0, 1] m"),
    ([3.0, 0.0], [3.1, 0.5], "probes.force[F]: start and end must lie on one face of the tank "
                             "(one coordinate equal to 0 or the tank's size in both; got "
                             "[3.0, 0.0] and [3.1, 0.5])"),
    ([3.22, 0.3], [3.22, 0.3], "probes.force[F]: the patch is empty: start and end must "
                               "differ along every axis of the face"),
    ([3.22, 0.0, 0.1], [3.22, 1.0, 0.2], "probes.force[F].start: must have 2 components "
                                         "(scene.dim = 2), got 3"),
])
def test_force_probe_patch_must_lie_on_one_face(start, end, message):
  raw = _raw()
  raw["probes"]["force"] = [{"name": "F", "start": start, "end": end}]
  assert _validate_error(raw) == message


def test_force_probe_defaults_and_names_shared_with_the_other_probes():
  raw = _raw()
  raw["probes"]["force"] = [{"name": "F", "start": [3.22, 0.0], "end": [3.22, 1.0]}]
  cfg = config.validate(copy.deepcopy(raw))
  assert cfg["probes"]["force"] == [{"name": "F", "start": [3.22, 0.0], "end": [3.22, 1.0],
                                     "spacing": None, "clip_negative": True}]
  raw["probes"]["force"][0]["name"] = "P"
  assert _validate_error(raw) == "probes: probe name 'P' is used twice"


def test_the_impact_force_fragment_adds_one_force_probe_on_the_impact_wall():
  """configs/fragments/impact_force.toml over either Zhou scene: the probes it had and
  F, the impact wall's whole height (its face as built), nothing else changed."""
  from sph2p_jax import api
  from sph2p_jax.measure import probes
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  frag = os.path.join(root, "configs", "fragments", "impact_force.toml")
  for name in ("zhou1999_two_phase.toml", "zhou1999_single_phase.toml"):
    scene = os.path.join(root, "configs", name)
    base, cfg = config.load_scene(scene), config.load_scene(scene, [], [frag])
    assert cfg["probes"]["force"] == [{"name": "F", "start": [3.22, 0.0], "end": [3.22, 1.0],
                                       "spacing": None, "clip_negative": True}]
    assert {k: v for k, v in cfg["probes"].items() if k != "force"} == \
        {k: v for k, v in base["probes"].items() if k != "force"}
    assert {s: cfg[s] for s in cfg if s != "probes"} == {s: base[s] for s in base if s != "probes"}
  sc = api.build(cfg)
  assert set(probes.from_config(sc.config, sc.physics)) == {"P", "P_D90", "P2", "P006", "P030",
                                                            "P060", "H1", "S1", "runup", "front",
                                                            "F"}


@pytest.mark.parametrize("point, diameter, message", [
    ([3.0, 0.16], 0.09, "probes.pressure[P].diameter: a sensor face needs its point on one "
     "wall of the tank (one coordinate 0 or the tank's size); [3.0, 0.16] is on no wall: "
     "move the point, or set diameter = 0 for a point"),
    ([3.22, 0.0], 0.09, "probes.pressure[P].diameter: a sensor face needs its point on one "
     "wall of the tank (one coordinate 0 or the tank's size); [3.22, 0.0] is on a corner "
     "of the tank: move the point, or set diameter = 0 for a point"),
    ([3.22, 0.03], 0.09, "probes.pressure[P].diameter: the face of 0.09 m at [3.22, 0.03] "
     "reaches past the wall's edge along axis 1 (the tank spans [0, 1] m): make it smaller "
     "or move the point"),
    ([3.22, 0.16], -0.01, "probes.pressure[0].diameter: must be at least 0, got -0.01"),
])
def test_a_sensor_face_lies_on_one_wall(point, diameter, message):
  raw = _raw()
  raw["probes"]["pressure"] = [{"name": "P", "point": point, "diameter": diameter}]
  assert _validate_error(raw) == message


def test_faces_of_a_point_within_the_one_tolerance():
  """config.faces_of: the faces a point lies on, within face_tolerance (1e-9 of the
  tank's largest size, at least 1 m), the one test the checks and the probes' placing use."""
  tank = [3.22, 1.0]
  assert config.face_tolerance(tank) == pytest.approx(3.22e-9)
  assert config.face_tolerance([0.3, 0.2]) == pytest.approx(1e-9)
  assert config.faces_of([3.22, 0.16], tank) == [(0, 3.22)]
  assert config.faces_of([3.22, 0.0], tank) == [(0, 3.22), (1, 0.0)]
  assert config.faces_of([1.0, 1.0 + 3e-9], tank) == [(1, 1.0)]
  assert config.faces_of([1.0, 1.0 + 4e-9], tank) == []
  assert config.faces_of([0.0, 0.5, 0.2], [1.0, 1.0, 0.2]) == [(0, 0.0), (2, 0.2)]


def test_a_pressure_probe_is_a_point_unless_given_a_face():
  raw = _raw()
  raw["probes"]["pressure"] = [{"name": "P", "point": [3.22, 0.16]},
                               {"name": "PD", "point": [3.22, 0.16], "diameter": 0.09}]
  cfg = config.validate(copy.deepcopy(raw))
  assert [p["diameter"] for p in cfg["probes"]["pressure"]] == [0.0, 0.09]


def test_a_velocity_gauge_lies_in_the_tank_and_its_columns_are_new_names():
  raw = _raw()
  raw["probes"]["velocity"] = [{"name": "U", "point": [3.5, 0.2]}]
  assert _validate_error(raw) == ("probes.velocity[U].point: component 0 = 3.5 m is outside "
                                  "the tank [0, 3.22] m")
  raw["probes"]["velocity"] = [{"name": "U", "point": [2.0, 0.2]}]
  raw["probes"]["pressure"] = [{"name": "U_vely", "point": [3.22, 0.16]}]
  assert _validate_error(raw) == "probes: probe name 'U_vely' is used twice"
  raw["probes"]["pressure"] = [{"name": "P", "point": [3.22, 0.16]}]
  cfg = config.validate(copy.deepcopy(raw))
  assert cfg["probes"]["velocity"] == [{"name": "U", "point": [2.0, 0.2]}]
  assert config.velocity_columns("U", 3) == ["U_velx", "U_vely", "U_velz"]


def test_force_probe_on_the_top_needs_a_lid():
  raw = _raw()
  raw["scene"]["lid"] = False
  raw["scene"]["air"] = False
  raw["probes"]["force"] = [{"name": "F", "start": [0.0, 1.0], "end": [3.22, 1.0]}]
  assert _validate_error(raw) == ("probes.force[F]: lies on the tank's top, which has no "
                                  "wall with scene.lid = false: put it on a wall, or set "
                                  "scene.lid = true")
  raw["scene"]["lid"] = True
  assert config.validate(raw)["probes"]["force"][0]["name"] == "F"


def test_a_moving_block_is_refused_where_the_model_does_not_hold():
  """scene.moving: refused off the tank (from its start to its stop), over the water,
  thinner than dp, and with mdbc walls (their ghosts mirror the tank's faces only); a
  piston (moving across its thinnest side) is taken (tests/test_integrator.py)."""
  zhou = os.path.join(ROOT, "configs", "zhou1999_single_phase.toml")
  gate = lambda **kw: ("scene.moving=[{" + ", ".join(f"{k} = {v}" for k, v in {
      "origin": "[1.2, 0.0]", "size": "[0.06, 0.62]", "velocity": "[0.0, 1.5]",
      "duration": "0.2", **kw}.items()) + "}]")
  piston = config.load_scene(zhou, [gate(origin="[1.2, 0.0]", size="[0.12, 0.62]",
                                         velocity="[0.5, 0.0]")])
  assert piston["scene"]["moving"][0]["velocity"] == [0.5, 0.0]
  # across its faces it must be the kernel's support thick (2 h = 4 dp = 0.12 m here)
  with pytest.raises(config.ConfigError) as err:
    config.load_scene(zhou, [gate(origin="[1.2, 0.0]", velocity="[0.5, 0.0]")])
  assert str(err.value).startswith("scene.moving[0].size: 0.06 m along axis 0, which it "
                                   "moves along, is 2 dp: the fluid it pushes needs the "
                                   "kernel's support of wall behind the face, 2 h = 0.12 m")
  assert str(err.value).endswith("make it at least 0.12 m thick there, or dp at most 0.015 m")
  cfg = config.load_scene(zhou, [gate()])
  assert cfg["scene"]["moving"] == [{"origin": [1.2, 0.0], "size": [0.06, 0.62],
                                     "velocity": [0.0, 1.5], "start": 0.0, "duration": 0.2,
                                     "motion": "linear", "amplitude": None,
                                     "frequency": None, "phase": 0.0}]
  for kw, msg in (
      ({"duration": "0.3"}, "scene.moving[0]: leaves the tank: axis 1 spans [0, 1.07] m"),
      ({"origin": "[1.1, 0.0]"}, "scene.moving[0]: overlaps scene.water[0] at the start"),
      ({"size": "[0.01, 0.62]"}, "scene.moving[0].size: [0.01, 0.62] m: every side must be "
                                 "at least dp"),
      ({"velocity": "[0.0, 1.5, 0.0]"}, "scene.moving[0].velocity: must have 2 components")):
    with pytest.raises(config.ConfigError) as err:
      config.load_scene(zhou, [gate(**kw)])
    assert str(err.value).startswith(msg), str(err.value)
  with pytest.raises(config.ConfigError) as err:
    config.load_scene(zhou, [gate(), 'walls.model="mdbc"', 'numerics.neighbour_format="dense"'])
  assert "mdbc's ghost nodes mirror the tank's faces only" in str(err.value)


def test_a_sinusoidal_block_needs_its_amplitude_and_frequency_and_stays_in_the_tank():
  """scene.moving with motion = "sinusoidal" (DualSPHysics mvrectsinu): amplitude and
  frequency required, velocity refused (and the other way round for linear); refused
  where the motion's excursion, A [sin(theta) - sin(phase)] over the duration, leaves
  the tank: computed from its extremes, so a short motion that turns back in time is
  taken."""
  zhou = os.path.join(ROOT, "configs", "zhou1999_single_phase.toml")
  def paddle(**kw):              # a key given as None is left out
    keys = {"origin": "[1.25, 0.0]", "size": "[0.12, 0.62]", "motion": '"sinusoidal"',
            "amplitude": "[0.04, 0.0]", "frequency": "1.0", "duration": "2.0", **kw}
    return ("scene.moving=[{" + ", ".join(f"{k} = {v}" for k, v in keys.items()
                                          if v is not None) + "}]")
  cfg = config.load_scene(zhou, [paddle()])
  block = cfg["scene"]["moving"][0]
  assert (block["motion"], block["amplitude"], block["frequency"], block["phase"],
          block["velocity"]) == ("sinusoidal", [0.04, 0.0], 1.0, 0.0, None)
  # a phase of pi / 2 starts at rest and goes A (1 - 1) .. A (-1 - 1): 0.08 m back
  config.load_scene(zhou, [paddle(origin="[1.29, 0.0]", phase="1.5707963")])
  for kw, msg in (
      ({"amplitude": None}, "scene.moving[0].amplitude: is required for motion = "
                            "\"sinusoidal\""),
      ({"frequency": None}, "scene.moving[0].frequency: is required"),
      ({"velocity": "[0.5, 0.0]"}, "scene.moving[0].velocity: belongs to motion = "
                                   "\"linear\""),
      ({"motion": '"linear"', "velocity": "[0.5, 0.0]"},
       "scene.moving[0].amplitude: belongs to motion = \"sinusoidal\""),
      ({"motion": '"circular"'}, "scene.moving[0].motion: must be one of"),
      ({"amplitude": "[0.04]"}, "scene.moving[0].amplitude: must have 2 components"),
      ({"origin": "[1.18, 0.0]"}, "scene.moving[0]: overlaps scene.water[0]"),
      ({"amplitude": "[0.0, 0.5]"}, "scene.moving[0]: leaves the tank: axis 1 spans "
                                    "[-0.5, 1.12] m"),
      ({"size": "[0.09, 0.62]"}, "scene.moving[0].size: 0.09 m along axis 0, which it "
                                 "moves along, is 3 dp"),
      ({"frequency": "0.0"}, "scene.moving[0].frequency: must be greater than 0")):
    with pytest.raises(config.ConfigError) as err:
      config.load_scene(zhou, [paddle(**kw)])
    assert str(err.value).startswith(msg), (kw, str(err.value))
  # the excursion's extremes: a twentieth of a period goes A sin(18 deg) = -0.46 m
  # only, half a period the whole amplitude, -1.5 m, past the left wall
  config.load_scene(zhou, [paddle(amplitude="[-1.5, 0.0]", duration="0.05")])
  with pytest.raises(config.ConfigError, match=r"leaves the tank: axis 0 spans \[-0.25, "):
    config.load_scene(zhou, [paddle(amplitude="[-1.5, 0.0]", duration="0.5")])
  # a duration of many periods is read from one period, not from each extreme in turn
  # (1e300 s at 1 kHz never returned, its memory growing)
  block = config.load_scene(zhou, [paddle(frequency="1000.0", duration="1e300")])
  assert block["scene"]["moving"][0]["duration"] == 1e300
  assert config._excursion([0.04], 2 * math.pi * 1000.0, 0.0, 1e300) == ([-0.04], [0.04])
  assert config._excursion([1.0], 1.0, 0.0, math.pi) == ([0.0], [1.0])   # half a period


def test_every_shipped_scene_and_fragment_validates():
  """configs/*.toml, and each fragment laid over the single-phase Zhou scene."""
  folder = os.path.join(ROOT, "configs")
  scenes = sorted(f for f in os.listdir(folder) if f.endswith(".toml"))
  assert {"zhou1999_single_phase.toml", "zhou1999_two_phase.toml", "piston_bore.toml",
          "piston_waves.toml", "lobovsky2014.toml", "martin_moyce1952.toml"} <= set(scenes)
  for name in scenes:
    config.load_scene(os.path.join(folder, name))
  fragments = sorted(os.listdir(os.path.join(folder, "fragments")))
  assert "gate.toml" in fragments and "soft_air.toml" in fragments
  for name in fragments:
    base = "zhou1999_two_phase.toml" if "air" in name else "zhou1999_single_phase.toml"
    config.load_scene(os.path.join(folder, base), (),
                      [os.path.join(folder, "fragments", name)])
  piston = config.load_scene(os.path.join(folder, "piston_bore.toml"))
  assert piston["scene"]["moving"][0]["velocity"] == [0.3, 0.0]   # across its faces
  waves = config.load_scene(os.path.join(folder, "piston_waves.toml"))
  assert waves["scene"]["moving"][0]["motion"] == "sinusoidal"

