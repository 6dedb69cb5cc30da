"""Each failure mode stops the run with its own diagnostic (health.py, driver.py, cli.py).

A tiny two-phase dam break (252 particles, 96 fluid). Neighbour overflow, the one
recoverable failure, is tested in test_neighbours.py (test_driver_recovers_from_overflow_mid_run).
"""
from __future__ import annotations

import copy
import csv
import json
import math
import os

import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api, cli
from sph2p_jax.numerics import driver, health
from sph2p_jax.io import config, output
from sph2p_jax.physics.state import AIR, FLUID, WATER

from helpers import tiny_dam_break

RAW = tiny_dam_break(0.02, every=0.0005, snapshot_every=0.001)
DIAGNOSTIC_KEYS = {"time", "step", "cause", "cause_bits", "particles", "advice"}


def _cfg(**overrides):
  raw = copy.deepcopy(RAW)
  for key, value in overrides.items():
    section, name = key.split("__")
    raw.setdefault(section, {})[name] = value
  return config.validate(raw)


def _simulate(scene, state=None, runner=None, t_end=0.01, fresh=True):
  """Runs to t_end; returns (diagnostic or None, probe rows written before it).
  fresh=False: as a resumed run (a health record given), so that the state is not
  checked before the first step (driver.checked_start) and the steps' checks catch it."""
  rows = []
  record = lambda t, s, v: rows.append((t, v))
  try:
    if fresh:
      api.simulate(scene, t_end, state=state, runner=runner, on_output=record)
    else:
      driver.simulate(state, scene.physics, t_end, search=api.make_search(scene),
                      limits=scene.limits, every=scene.spec.output.every,
                      on_output=record, health=health.initial(float(state.time),
                                                              state.density.dtype))
  except health.SimulationUnstable as err:
    assert str(err).startswith("simulation unstable at t = ")
    return err.diagnostic, rows
  return None, rows


@pytest.fixture(scope="module")
def healthy():
  """The default scene (each run gets its own Runner: see test_runner_reuse_...)."""
  return api.build(_cfg())


def _fluid_id(scene, phase=WATER) -> int:
  kind, ph = np.asarray(scene.state.kind), np.asarray(scene.state.phase)
  return int(np.nonzero((kind == FLUID) & (ph == phase))[0][5])


def _check_diagnostic(d, bits, t_max, step_min=1):
  assert DIAGNOSTIC_KEYS <= set(d)
  assert d["cause_bits"] == bits, d
  assert d["cause"] == health.describe(bits) == health.CAUSES[bits]
  assert isinstance(d["step"], int) and d["step"] >= step_min
  assert isinstance(d["particles"], list)
  assert math.isfinite(d["time"]) and 0.0 <= d["time"] <= t_max


def test_cfl_3_stops_with_a_named_cause_via_api():
  scene = api.build(_cfg(time__cfl=3.0))
  d, rows = _simulate(scene, t_end=0.02)
  assert d is not None, "cfl = 3 must not run to the end"
  bits = d["cause_bits"]
  assert bits and not bits & health.NONFINITE, d   # caught before anything is NaN
  assert d["cause"] != "healthy" and d["cause"] == health.describe(bits)
  assert 0.0 < d["time"] < 0.02 and d["step"] >= 1
  assert d["particles"] and all(0 <= i < scene.state.n for i in d["particles"])
  assert rows and all(np.isfinite(v["P"]) for _, v in rows)
  assert all(t < d["time"] + 1e-9 for t, _ in rows)


def test_advice_names_the_measured_limit_that_was_passed():
  """A failed run says which measured limit of docs/stability.md it passed and what to set;
  inside the limits (the float32 defaults 0.1 and 0.2 included) it says nothing. Verlet's
  limits first (the paper's scheme, configs/fragments/verlet.toml), then the kick-drift's."""
  ph = api.build(_cfg(time__scheme="verlet")).physics   # delta 0.1, cfl 0.2, every 40
  assert float(ph.delta) != 0.1 and ph.delta.dtype == jnp.float32
  for bits in (health.DENSITY, health.OUTSIDE, health.NONFINITE | health.DENSITY):
    assert health.advice(bits, ph) == []
  high = ph.replace(delta=jnp.float32(0.15))
  (line,) = health.advice(health.DENSITY, high)
  assert line.startswith("physics.delta = 0.15 is above 0.1") and "time.verlet_steps = 10" in line
  assert 'time.scheme = "symplectic"' in line and "every 40 Verlet steps" in line
  assert health.advice(health.OUTSIDE, high) == []          # not the diffusion's failure
  assert health.advice(health.DENSITY, high.replace(verlet_steps=10)) == []
  assert health.advice(health.DENSITY, high.replace(scheme="symplectic")) == []
  assert health.advice(0, high) == []
  fast = ph.replace(cfl=jnp.float32(0.3))
  (line,) = health.advice(health.OUTSIDE, fast)
  assert line.startswith("time.cfl = 0.3 is above 0.2") and line.endswith("lower time.cfl")
  assert len(health.advice(health.DENSITY, fast.replace(delta=jnp.float32(0.15)))) == 2
  kick = fast.replace(scheme="kick_drift")          # its own limit, measured higher
  assert health.advice(health.OUTSIDE, kick) == []
  assert health.advice(health.DENSITY, kick.replace(delta=jnp.float32(0.15))) == []
  (line,) = health.advice(health.OUTSIDE, kick.replace(cfl=jnp.float32(0.8)))
  assert line.startswith("time.cfl = 0.8 is above 0.7") and '"kick_drift"' in line


def test_a_differentiated_rollouts_failure_says_what_it_does_not_record():
  """calibrate's rollout keeps neither the step nor the failing ids (driver.failure's -1
  and []): the message says so instead of printing "step -1" and "particles []"."""
  ph = api.build(_cfg(time__scheme="verlet")).physics.replace(delta=jnp.float32(0.13))
  msg = str(health.SimulationUnstable(driver.failure(0.02, -1, health.DENSITY, [], ph)))
  assert msg.startswith("simulation unstable at t = 0.02 s (step and particles not "
                        "recorded in a differentiated rollout): density")
  assert "step -1" not in msg and "particles" not in msg.split("):")[1]
  assert "physics.delta = 0.13 is above 0.1" in msg
  msg = str(health.SimulationUnstable(driver.failure(0.02, 7, health.DENSITY, [3, 5], ph)))
  assert "(step 7): density" in msg and "; particles [3, 5]; physics.delta" in msg


def test_cfl_3_via_cli_exits_3_with_one_line_and_readable_outputs(tmp_path, capsys):
  scene_file = tmp_path / "cfl3.toml"
  scene_file.write_text(config.to_toml(_cfg(time__cfl=3.0)))
  out = str(tmp_path / "run")
  rc = cli.main(["run", str(scene_file), "--out", out, "--no-progress"])
  captured = capsys.readouterr()
  assert rc == 3
  assert captured.out == ""
  lines = captured.err.splitlines()
  assert len(lines) == 1 and captured.err.endswith("\n"), captured.err
  assert lines[0].startswith("unstable: simulation unstable at t = ")
  assert "(step " in lines[0] and "particles [" in lines[0]
  assert lines[0].endswith(f"outputs up to then are in {out}")
  assert "; time.cfl = 3 is above 0.7, the largest measured" in lines[0]   # kick-drift's
  assert "nan" not in lines[0].split("; outputs")[0].lower()
  assert "Traceback" not in captured.err

  with open(os.path.join(out, "summary.json")) as f:
    summary = json.load(f)
  assert summary["status"] == "unstable"
  d = summary["diagnostic"]
  assert DIAGNOSTIC_KEYS <= set(d) and d["cause"] in lines[0]
  assert len(d["advice"]) == 1 and d["advice"][0] in lines[0]
  assert f"(step {d['step']})" in lines[0] and 0.0 < d["time"] < 0.02
  with open(os.path.join(out, "probes.csv")) as f:
    rows = list(csv.reader(f))
  assert rows[0] == ["t", "P"] and len(rows) >= 2
  body = np.asarray([[float(x) for x in r] for r in rows[1:]])
  assert np.all(np.isfinite(body)) and body[-1, 0] <= d["time"] + 1e-9
  run = output.read_run(out)                    # results.h5 is closed and readable
  np.testing.assert_array_equal(run["probes"]["P"], body[:, 1])
  assert run["snapshots"] and run["snapshots"][0]["time"] == 0.0
  for snap in run["snapshots"]:
    assert np.all(np.isfinite(snap["position"])) and np.all(np.isfinite(snap["density"]))


def test_a_band_the_scene_at_rest_does_not_fit_stops_at_step_0_via_cli(tmp_path, capsys):
  """A health band narrower than the scene's own hydrostatic densities is the input's
  fault: exit 3 at t = 0, step 0, the start's advice first, the t = 0 snapshot written."""
  scene_file = tmp_path / "band.toml"
  scene_file.write_text(config.to_toml(_cfg(health__water_band=[0.99, 1.001])))
  out = str(tmp_path / "run")
  rc = cli.main(["run", str(scene_file), "--out", out, "--no-progress"])
  err = capsys.readouterr().err
  assert rc == 3 and len(err.splitlines()) == 1, err
  assert err.startswith("unstable: simulation unstable at t = 0 s (step 0): density "
                        "outside its band; particles [")
  with open(os.path.join(out, "summary.json")) as f:
    d = json.load(f)["diagnostic"]
  assert d["step"] == 0 and d["time"] == 0.0 and d["cause_bits"] == health.DENSITY
  assert d["advice"][0] == driver.START_ADVICE and "health.water_band" in d["advice"][0]
  scene = api.build(_cfg())
  rho = np.asarray(scene.state.density)[d["particles"]] / float(scene.physics.rho0_water)
  assert np.all(rho > 1.001)                   # the ones named are the ones over the band
  run = output.read_run(out)
  assert [s["time"] for s in run["snapshots"]] == [0.0]


def _check_start_failure(d, bits, i, rows):
  """A state that fails before its first step: reported at step 0 as the input's fault."""
  _check_diagnostic(d, bits, 0.0, step_min=0)
  assert d["step"] == 0 and d["time"] == 0.0 and d["particles"] == [i] and rows == []
  assert d["advice"][0] == driver.START_ADVICE


@pytest.mark.parametrize("phase", [WATER, AIR])
def test_particle_outside_the_domain(healthy, phase):
  scene = healthy
  assert scene.physics.confine == "air"      # the air is bounded at the tank's faces
  i = _fluid_id(scene, phase)
  far = jnp.asarray([scene.hi[0] + 1.0, scene.hi[1] + 1.0], scene.dtype)
  st = scene.state.replace(position=scene.state.position.at[i].set(far))
  d, rows = _simulate(scene, st)            # a fresh start: the input is checked
  _check_start_failure(d, health.OUTSIDE, i, rows)
  d, rows = _simulate(scene, st, fresh=False)
  if phase == WATER:                        # the step's own check
    _check_diagnostic(d, health.OUTSIDE, 0.01)
    assert d["particles"] == [i] and d["step"] == 1 and rows == []
  else:                                     # the bound puts the air back: no failure
    assert d is None and rows


def test_density_out_of_band(healthy):
  scene = healthy
  i = _fluid_id(scene, WATER)
  rho = 1.5 * float(scene.physics.rho0_water)          # water band is [0.8, 1.25] rho0
  st = scene.state.replace(density=scene.state.density.at[i].set(rho),
                           density_prev=scene.state.density_prev.at[i].set(rho))
  d, rows = _simulate(scene, st)
  _check_start_failure(d, health.DENSITY, i, rows)
  d, _ = _simulate(scene, st, fresh=False)
  _check_diagnostic(d, health.DENSITY, 0.01)
  assert d["particles"] == [i] and d["step"] == 1


def test_air_density_band_is_the_air_one(healthy):
  """An air particle at 2 rho0_air is inside the air band [0.3, 3]: no failure from it."""
  scene = healthy
  i = _fluid_id(scene, AIR)
  bits = health.failing(scene.state.replace(
      density=scene.state.density.at[i].set(2.0 * scene.physics.rho0_air)),
      scene.limits, scene.physics)
  assert int(bits[i]) == 0
  bits = health.failing(scene.state.replace(
      density=scene.state.density.at[i].set(3.5 * scene.physics.rho0_air)),
      scene.limits, scene.physics)
  assert int(bits[i]) == health.DENSITY


@pytest.fixture(scope="module")
def nan_run(healthy):
  scene = healthy
  i = _fluid_id(scene, WATER)
  st = scene.state.replace(velocity=scene.state.velocity.at[i, 0].set(jnp.nan))
  return _simulate(scene, st, fresh=False) + (_simulate(scene, st), i)


def test_nan_velocity_is_nonfinite(nan_run):
  d, rows, start, i = nan_run
  _check_diagnostic(d, health.NONFINITE, 0.01)
  assert d["step"] == 1 and d["particles"] and rows == []   # NaN spreads through dt to all
  _check_start_failure(start[0], health.NONFINITE, i, start[1])


def test_nan_velocity_diagnostic_time_is_finite(nan_run):
  d = nan_run[0]
  assert math.isfinite(d["time"]), d


def test_dt_collapse_with_a_tight_floor():
  """dt_floor = 0.999: the first decrease of the CFL step below 0.999 dt_first trips it."""
  scene = api.build(_cfg(health__dt_floor=0.999))
  d, _ = _simulate(scene)
  _check_diagnostic(d, health.DT_COLLAPSE, 0.01)
  assert d["particles"] == []          # a global failure: no particle is to blame


def test_healthy_run_reports_no_cause(healthy):
  d, rows = _simulate(healthy, t_end=0.002)
  assert d is None and len(rows) == 4
  assert health.describe(0) == "healthy"
  assert health.describe(health.DENSITY | health.OUTSIDE) == (
      "density outside its band, particle outside the domain")


def test_runner_reuse_across_simulate_calls(healthy):
  """A Runner given to a second simulate call reuses its compiled chunk (a fresh list of
  the same capacity matches it) and gives what a fresh runner gives, bit for bit."""
  runner = driver.Runner(healthy.physics, api.make_search(healthy), healthy.limits, 16)
  fresh = api.simulate(healthy, 0.001, runner=runner)        # the runner is fresh here
  fresh_step = int(fresh.state.step)
  compile_s = runner.stats.compile_s
  assert compile_s > 0.0
  again = api.simulate(healthy, 0.001, runner=runner)
  assert runner.stats.compile_s == compile_s, "the second call compiled its chunk again"
  assert int(again.health.cause) == 0 and int(again.state.step) == fresh_step > 0
  np.testing.assert_array_equal(again.times, fresh.times)
  assert again.probes.keys() == fresh.probes.keys() == {"P"}
  np.testing.assert_array_equal(again.probes["P"], fresh.probes["P"])
  for name in ("position", "velocity", "density", "time"):
    np.testing.assert_array_equal(np.asarray(getattr(again.state, name)),
                                  np.asarray(getattr(fresh.state, name)), err_msg=name)


def test_runner_runs_other_coefficients_with_its_compiled_chunk(healthy):
  """The compiled chunk takes the physics as an argument: a runner given other
  coefficients (delta, visc_alpha) runs them without compiling again, and gives what a
  fresh runner of those coefficients gives, bit for bit; other static fields compile."""
  runner = driver.Runner(healthy.physics, api.make_search(healthy), healthy.limits, 16)
  api.simulate(healthy, 0.001, runner=runner)
  compile_s = runner.stats.compile_s
  dt = healthy.dtype
  other = healthy.physics.replace(delta=jnp.asarray(0.05, dt),
                                  visc_alpha=jnp.asarray(0.3, dt))
  shared = api.simulate(healthy, 0.001, physics=other, runner=runner)
  assert runner.stats.compile_s == compile_s, "other coefficients compiled the chunk again"
  alone = api.simulate(healthy, 0.001, physics=other)
  default = api.simulate(healthy, 0.001)
  for name in ("position", "velocity", "density"):
    np.testing.assert_array_equal(np.asarray(getattr(shared.state, name)),
                                  np.asarray(getattr(alone.state, name)), err_msg=name)
  # the coefficients were used: the densities differ from the default run's
  assert np.max(np.abs(np.asarray(shared.state.density)
                       - np.asarray(default.state.density))) > 1e-3
  api.simulate(healthy, 0.001, physics=healthy.physics.replace(verlet_steps=7),
               runner=runner)
  assert runner.stats.compile_s > compile_s, "a static field must compile its own chunk"
