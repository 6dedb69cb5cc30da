"""Hostile scene files: config.load_scene raises ConfigError and nothing else; the CLI
answers exit code 2 with one line on stderr and no traceback.

The property tests feed load_scene random TOML documents, mutations of the real Zhou
scene (wrong types, NaN/inf, huge, tiny and negative numbers, odd strings, unknown and
missing keys) and random --set overrides; any other exception, and a ConfigError whose
message is empty, spans lines or holds unprintable characters, fails the test. The bugs
of config.py found this way are fixed and kept as regression cases
(test_fixed_config_bugs_stay_fixed).

Examples are derandomized (the same ones each run, so CI is stable); set
SPH2P_FUZZ_EXPLORE=1 to draw fresh ones and SPH2P_FUZZ_EXAMPLES=N to draw more.
"""
from __future__ import annotations

import atexit
import datetime
import json
import math
import os
import shutil
import subprocess
import sys
import tempfile
import time
import tomllib
import tracemalloc

import pytest
from hypothesis import HealthCheck, event, given, settings, strategies as st

from sph2p_jax.io import config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCENE = os.path.join(ROOT, "configs", "zhou1999_two_phase.toml")
with open(SCENE, "rb") as _f:
  ZHOU = tomllib.load(_f)

SETTINGS = dict(deadline=None, database=None,
                derandomize=os.environ.get("SPH2P_FUZZ_EXPLORE") is None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                                       HealthCheck.filter_too_much])
N = int(os.environ.get("SPH2P_FUZZ_EXAMPLES", "200"))


def assert_one_line(err: config.ConfigError):
  """The message a user sees: one non-empty line of printable characters."""
  msg = str(err)
  assert msg and len(msg.splitlines()) == 1 and msg.isprintable(), repr(msg)


# ---------------------------------------------------------------------------------------
# a small TOML writer (values as inline TOML; keys always quoted)


def _string(s: str) -> str:
  return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def toml_value(v) -> str:
  if isinstance(v, bool):
    return "true" if v else "false"
  if isinstance(v, int):
    return str(v)
  if isinstance(v, float):
    if math.isnan(v):
      return "nan"
    if math.isinf(v):
      return "inf" if v > 0 else "-inf"
    return repr(v)
  if isinstance(v, str):
    return _string(v)
  if isinstance(v, (datetime.date, datetime.datetime)):
    return v.isoformat()
  if isinstance(v, list):
    return "[" + ", ".join(toml_value(x) for x in v) + "]"
  if isinstance(v, dict):
    return "{" + ", ".join(f"{_string(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
  raise TypeError(type(v))


def toml_document(doc: dict) -> str:
  """Top-level scalars first, then one [table] per dict; lists of dicts as [[...]]."""
  lines, tables = [], []
  for k, v in doc.items():
    (tables if isinstance(v, dict) or (isinstance(v, list) and v and
                                       all(isinstance(x, dict) for x in v)) else lines
     ).append((k, v))
  out = [f"{_string(k)} = {toml_value(v)}" for k, v in lines]
  for k, v in tables:
    if isinstance(v, dict):
      out.append(f"[{_string(k)}]")
      out += [f"{_string(a)} = {toml_value(b)}" for a, b in v.items()]
    else:
      for item in v:
        out.append(f"[[{_string(k)}]]")
        out += [f"{_string(a)} = {toml_value(b)}" for a, b in item.items()]
  return "\n".join(out) + "\n"


# ---------------------------------------------------------------------------------------
# strategies

odd_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=12)
names = st.sampled_from(sorted(config.SCHEMA) + [k for s in config.SCHEMA.values() for k in s]
                        + ["", "t", "dpp", "Scene", "scene.dp", "origin", "size", "point",
                           "x", "name", "\n", "é", "\x00", "\u2028"]) | odd_text
floats = (st.floats(allow_nan=True, allow_infinity=True)
          | st.sampled_from([0.0, -0.0, 5e-324, 1e-320, 1e-300, 1e-30, 1e-9, 1e10, 1e200,
                             1e300, 1.7976931348623157e308, -1e300, 0.5, 3.0]))
ints = (st.integers(min_value=-2**63, max_value=2**63 - 1)
        | st.sampled_from([0, -1, 1, 2, 3, 10**10, 10**10 + 1, 2**31, -2**63]))
dates = st.dates() | st.datetimes()
scalars = floats | ints | st.booleans() | odd_text | dates
values = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                      | st.dictionaries(names, inner, max_size=3), max_leaves=12)
documents = st.dictionaries(names, values | st.dictionaries(names, values, max_size=6),
                            max_size=6)


def _paths(node, prefix=()):
  """Every path into the Zhou scene dict (tables, table lists, vectors)."""
  out = [prefix] if prefix else []
  if isinstance(node, dict):
    for k, v in node.items():
      out += _paths(v, prefix + (k,))
  elif isinstance(node, list):
    for i, v in enumerate(node):
      out += _paths(v, prefix + (i,))
  return out


ZHOU_PATHS = _paths(ZHOU)


def _get(node, path):
  for p in path:
    node = node[p]
  return node


NUMERIC_PATHS = [p for p in ZHOU_PATHS
                 if isinstance(_get(ZHOU, p), (int, float)) and not isinstance(_get(ZHOU, p), bool)]


@st.composite
def mutated_zhou(draw):
  """The Zhou scene with 1-3 edits: a value replaced, a key deleted or one added."""
  import copy
  doc = copy.deepcopy(ZHOU)
  for _ in range(draw(st.integers(1, 3))):
    path = draw(st.sampled_from(ZHOU_PATHS))
    node = doc
    try:
      for p in path[:-1]:
        node = node[p]
      last = path[-1]
      action = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add"]))
      if action == "replace":
        node[last] = draw(values)
      elif action == "delete":
        del node[last]
      elif isinstance(node, dict):
        node[draw(names)] = draw(values)
    except (KeyError, IndexError, TypeError):
      pass                        # the path went away with an earlier edit
  return doc


@st.composite
def numeric_zhou(draw):
  """The Zhou scene with 1-4 numbers replaced by hostile numbers (types stay numeric)."""
  import copy
  doc = copy.deepcopy(ZHOU)
  doc.setdefault("numerics", {})
  doc.setdefault("output", {})
  extra = [("numerics", "max_particles"), ("output", "checkpoint_every"),
           ("scene", "boundary_layers"), ("scene", "h_factor"), ("time", "chunk")]
  for _ in range(draw(st.integers(1, 4))):
    path = draw(st.sampled_from(NUMERIC_PATHS + extra))
    node = doc
    for p in path[:-1]:
      node = node[p]
    node[path[-1]] = draw(floats | ints)
  return doc


override_text = (st.builds(lambda k, v: f"{k}={v}",
                           st.sampled_from(["scene.dp", "time.t_end", "output.every",
                                            "numerics.precision", "scene.water",
                                            "scene.tank", "probes.level", "a.b.c", "scene"]),
                           odd_text | floats.map(repr) | ints.map(str))
                 | odd_text)

_TMP = tempfile.mkdtemp(prefix="sph2p_fuzz_")
atexit.register(shutil.rmtree, _TMP, ignore_errors=True)


def _write(text: str | bytes, name="scene.toml") -> str:
  path = os.path.join(_TMP, name)
  with open(path, "wb") as f:
    f.write(text.encode("utf-8") if isinstance(text, str) else text)
  return path


def check_load(text, overrides=()):
  """load_scene must return a config or raise ConfigError with a one-line message."""
  path = _write(text)
  try:
    cfg = config.load_scene(path, overrides)
  except config.ConfigError as err:
    assert_one_line(err)
    event(f"ConfigError in {err.key.split('.')[0].split('[')[0] or '(file)'}")
    return None
  assert set(cfg) == set(config.SCHEMA)
  event("valid scene")
  return cfg


# ---------------------------------------------------------------------------------------
# in process


@settings(max_examples=N, **SETTINGS)
@given(documents)
def test_random_documents_raise_only_config_error(doc):
  check_load(toml_document(doc))


@settings(max_examples=N, **SETTINGS)
@given(mutated_zhou())
def test_mutated_zhou_scenes_raise_only_config_error(doc):
  check_load(toml_document(doc))


@settings(max_examples=N, **SETTINGS)
@given(numeric_zhou())
def test_hostile_numbers_in_zhou_raise_only_config_error(doc):
  check_load(toml_document(doc))


@settings(max_examples=max(N // 4, 10), **SETTINGS)
@given(st.lists(override_text, max_size=3))
def test_random_overrides_raise_only_config_error(overrides):
  with open(SCENE) as f:
    check_load(f.read(), overrides)


@settings(max_examples=max(N // 4, 10), **SETTINGS)
@given(st.binary(max_size=200))
def test_random_bytes_raise_only_config_error(data):
  check_load(data)


def _zhou_with(**edits):
  import copy
  doc = copy.deepcopy(ZHOU)
  for dotted, v in edits.items():
    node = doc
    *head, last = dotted.split("__")
    for p in head:
      node = node[p]
    node[last] = v
  return toml_document(doc)


@pytest.mark.parametrize("text", [
    "", "\x00", "[scene", "scene = 1", "[[scene]]\n", "[scene]\ndp = 'x'",
    "a = " + "[" * 5000 + "]" * 5000,                   # deep arrays: tomllib recursion
    "a = " + "{b = " * 3000 + "1" + "}" * 3000,           # deep inline tables
    "[" + ".".join(["a"] * 200) + "]\n",                  # deep tables, not too deep
    _zhou_with(scene__dp=float("nan")), _zhou_with(scene__dp=float("inf")),
    _zhou_with(scene__dp=-0.03), _zhou_with(scene__dp=10**30),
    _zhou_with(scene__dp=10**400), _zhou_with(time__t_end=-1.0),
    _zhou_with(scene__tank=[3.22]),
    _zhou_with(scene__tank="big"), _zhou_with(scene__water=[]),
    _zhou_with(scene__water=[1, 2]), _zhou_with(numerics={"precision": "float16"}),
    _zhou_with(numerics={"max_particles": 1.5}), _zhou_with(output__every=0.0),
    _zhou_with(health={"water_band": [1.0, 1.0]}), _zhou_with(scene__dim=4),
    _zhou_with(scene__dim=3), _zhou_with(scene__air="yes"),
    _zhou_with(scene__gravity=[float("nan"), -9.81]),
    _zhou_with(physics__pressure_form="\u202eprinted"),
    _zhou_with(output__checkpoint_every=-1.0),
])
def test_hostile_examples_raise_config_error(text):
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(_write(text))
  assert_one_line(info.value)


def test_invalid_utf8_raises_config_error():
  with pytest.raises(config.ConfigError, match="cannot read|not valid TOML"):
    config.load_scene(_write(b"[scene]\ndp = \"\xff\xfe\"\n"))


def test_a_scene_too_large_is_refused_before_allocation():
  tracemalloc.start()
  t0 = time.perf_counter()
  try:
    with pytest.raises(config.ConfigError) as info:
      config.load_scene(SCENE, ["scene.dp=0.0002"])
    _, peak = tracemalloc.get_traced_memory()
  finally:
    tracemalloc.stop()
  msg = str(info.value)
  n = 16108 * 5008                  # (3.22 m, 1 m) / dp, plus 4 wall layers each side
  assert msg.startswith("scene.dp: dp = 0.0002 m gives about ")
  assert f"{n:,} particles" in msg
  assert f"(about {n * config.BYTES_PER_PARTICLE / 2**30:.1f} GiB)" in msg
  assert "raise dp" in msg
  assert peak < 20 * 2**20, peak                    # nothing of the scene was allocated
  assert time.perf_counter() - t0 < 5.0


# ---------------------------------------------------------------------------------------
# bugs of config.py found by fuzzing, fixed: each example must give a one-line ConfigError

KNOWN_EXAMPLES = [
    pytest.param(_zhou_with(scene__dp=1e-320), (), id="estimate-overflow: dp=1e-320"),
    pytest.param(_zhou_with(output__every=1e-320), (), id="ratio-overflow: every=1e-320"),
    pytest.param(_zhou_with(scene__dp=1e-300), (), id="gib-overflow: dp=1e-300"),
    pytest.param(_zhou_with(scene__tank=[1e300, 1e300]), (),
                 id="gib-overflow: tank=[1e300, 1e300]"),
    pytest.param("[" + ".".join(["a"] * 3000) + "]\n", (), id="deepcopy-recursion"),
    pytest.param(open(SCENE).read(), ("scene.dp=" + "[" * 5000 + "]" * 5000,),
                 id="override-recursion"),
    pytest.param(_zhou_with(scene__dp=0.03) + '\n["bad\\nsection"]\nx = 1\n', (),
                 id="multi-line-message"),
]


@pytest.mark.parametrize("text,overrides", KNOWN_EXAMPLES)
def test_fixed_config_bugs_stay_fixed(text, overrides):
  with pytest.raises(config.ConfigError) as info:
    config.load_scene(_write(text), overrides)
  assert_one_line(info.value)


# ---------------------------------------------------------------------------------------
# the CLI: exit 2, one line on stderr, no traceback, no run directory

def _cli(*args):
  env = dict(os.environ)
  env["PYTHONPATH"] = ROOT + os.pathsep + env.get("PYTHONPATH", "")
  env["JAX_PLATFORMS"] = "cpu"
  return subprocess.run([sys.executable, "-m", "sph2p_jax", *args], cwd=ROOT, env=env,
                        capture_output=True, text=True, timeout=300)


CLI_EXAMPLES = [
    ("garbage", b"\x89PNG\r\n\x1a\n\x00\x00binary", (), "cannot read"),
    ("nul", b"[scene]\ndp = 0.03\x00\n", (), "not valid TOML"),
    ("nan-dp", _zhou_with(scene__dp=float("nan")), (), "scene.dp: must be finite"),
    ("newline-key", _zhou_with() + '\n["bad\\nsection"]\nx = 1\n', (), "unknown section"),
    ("deep", "a = " + "[" * 5000 + "]" * 5000, (), "nested too deeply"),
    ("tiny-dp", _zhou_with(scene__dp=1e-320), (), "raise dp"),
    ("too-large", _zhou_with(), ("--set", "scene.dp=0.0002"), "GiB"),
]


@pytest.mark.parametrize("name,text,extra,expect", CLI_EXAMPLES,
                         ids=[e[0] for e in CLI_EXAMPLES])
def test_cli_hostile_scene_exits_2_with_one_line(tmp_path, name, text, extra, expect):
  scene = tmp_path / "scene.toml"
  scene.write_bytes(text.encode() if isinstance(text, str) else text)
  out = tmp_path / "out"
  proc = _cli("run", str(scene), "--out", str(out), "--no-progress", *extra)
  assert proc.returncode == 2, proc.stderr[-2000:]
  assert "Traceback" not in proc.stderr
  lines = proc.stderr.splitlines()
  assert len(lines) == 1 and proc.stderr.endswith("\n"), proc.stderr
  assert lines[0].startswith("error: ") and expect in lines[0], lines[0]
  assert proc.stdout == ""
  assert not out.exists()
