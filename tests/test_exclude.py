"""health.exclude: a particle out of its band or the domain is taken out of the run
(health.exclude, neighbours.without_excluded, run.py's records), as DualSPHysics
excludes particles (RhopOut, PartsOut), instead of stopping it.

The tiny two-phase dam break of test_health.py (252 particles, 96 fluid), exclude_max
raised to 0.05 (one particle is 1 % of its fluid).
"""
from __future__ import annotations

import copy
import dataclasses
import json
import os

import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api, run as run_mod
from sph2p_jax.io import config, output
from sph2p_jax.measure import post
from sph2p_jax.numerics import driver, health, neighbours
from sph2p_jax.physics.state import AIR, EXCLUDED, FLUID, WATER, counts

from helpers import tiny_dam_break

RAW = tiny_dam_break(0.02, every=0.0005, snapshot_every=0.001)


def _cfg(**health_keys):
  raw = copy.deepcopy(RAW)
  raw.setdefault("health", {}).update(health_keys)
  return config.validate(raw)


@pytest.fixture(scope="module")
def scene():
  return api.build(_cfg(exclude=True, exclude_max=0.05))


def _fluid_id(scene, phase=WATER, k=5) -> int:
  kind, ph = np.asarray(scene.state.kind), np.asarray(scene.state.phase)
  return int(np.nonzero((kind == FLUID) & (ph == phase))[0][k])


def _with_density(state, i, rho):
  return state.replace(density=state.density.at[i].set(rho),
                       density_prev=state.density_prev.at[i].set(rho))


def test_without_excluded_pads_every_pair_of_an_excluded_particle():
  kind = jnp.asarray([0, 2, 0, 1], jnp.int8)           # particle 1 excluded, n = 4
  dense = jnp.asarray([[1, 2, 3, 4], [0, 2, 4, 4], [0, 1, 3, 4], [0, 1, 2, 4],
                       [1, 2, 4, 4]])                   # row 4: a ghost node's (mDBC)
  got = np.asarray(neighbours.without_excluded(dense, kind, "dense"))
  np.testing.assert_array_equal(got, [[4, 2, 3, 4], [4, 4, 4, 4], [0, 4, 3, 4],
                                      [0, 4, 2, 4], [4, 2, 4, 4]])
  pairs = jnp.asarray([[0, 0, 1, 2, 4], [1, 2, 3, 3, 4]])
  got = np.asarray(neighbours.without_excluded(pairs, kind, "ordered_sparse"))
  np.testing.assert_array_equal(got, [[4, 0, 4, 2, 4], [4, 2, 4, 3, 4]])
  same = np.asarray(neighbours.without_excluded(dense, jnp.zeros(4, jnp.int8), "dense"))
  np.testing.assert_array_equal(same, np.asarray(dense))


def test_a_water_particle_out_of_its_band_is_excluded_and_the_run_goes_on(scene):
  i = _fluid_id(scene)
  rho = 1.5 * float(scene.physics.rho0_water)           # the band is [0.8, 1.25] rho0
  half = api.simulate(scene, 0.005, state=_with_density(scene.state, i, rho)).state
  sol = api.simulate(scene, 0.01, state=half)
  st = sol.state
  assert int(sol.health.cause) == 0 and float(st.time) == pytest.approx(0.01)
  kind = np.asarray(st.kind)
  assert kind[i] == EXCLUDED and np.sum(kind == EXCLUDED) == 1
  # frozen after the step that found it: the velocity zero, the density it failed with,
  # the position it had then (the same to the bit at 0.005 and 0.01 s)
  assert np.all(np.asarray(st.velocity[i]) == 0) and np.all(np.asarray(st.velocity_prev[i]) == 0)
  assert float(st.density[i]) == float(st.density_prev[i]) == float(half.density[i])
  assert abs(float(st.density[i]) / rho - 1) < 0.01
  np.testing.assert_array_equal(np.asarray(st.position[i]), np.asarray(half.position[i]))
  assert np.max(np.abs(np.asarray(st.position[i]) - np.asarray(scene.state.position[i]))) < 1e-3
  assert counts(st)["excluded"] == 1 and counts(scene.state).get("excluded") is None
  assert health.exclusion_causes(st, [i], scene.limits, scene.physics) == [
      "density outside its band"]


@pytest.mark.parametrize("variant", ["dense", "ordered_sparse", "symplectic", "mdbc"])
def test_no_other_particle_sees_an_excluded_one(scene, variant):
  """Two runs whose one excluded particle holds other densities: every other particle
  ends the same to the bit (its pairs are padding to every pass): in a dense list, in
  jax-md's pairs listed once, with the Symplectic scheme's half step, and with mdbc
  walls' ghost rows (single-phase)."""
  fmt = variant if variant == "ordered_sparse" else "dense"
  if variant != "dense":
    raw = config.stored(scene.spec.to_config())
    raw["numerics"]["neighbour_format"] = fmt
    if variant == "symplectic":
      raw["time"]["scheme"] = "symplectic"
    if variant == "mdbc":
      raw["scene"]["air"] = False
      raw["walls"]["model"] = "mdbc"
    scene = api.build(raw)
  i = _fluid_id(scene)
  ends = []
  for factor in (1.5, 3.0):
    st = _with_density(scene.state, i, factor * float(scene.physics.rho0_water))
    st = st.replace(kind=st.kind.at[i].set(EXCLUDED))
    ends.append(api.simulate(scene, 0.005, state=st).state)
  for end in ends:        # the one excluded, no other (equal extra exclusions in both
    assert np.flatnonzero(np.asarray(end.kind) == EXCLUDED).tolist() == [i]  # runs pass)
  others = np.arange(scene.state.n) != i
  for name in ("position", "velocity", "density"):
    a, b = (np.asarray(getattr(e, name))[others] for e in ends)
    np.testing.assert_array_equal(a, b, err_msg=name)
  if fmt != "dense":
    return
  # and it is not the rest of the tank that ignores it: included, it changes them
  st = _with_density(scene.state, i, 1.2 * float(scene.physics.rho0_water))
  seen = api.simulate(scene, 0.005, state=st).state
  assert not np.array_equal(np.asarray(seen.density)[others],
                            np.asarray(ends[0].density)[others])


def test_a_batch_masks_an_excluded_particle_at_once_as_one_run_does(scene):
  """The landscape's batched step (integrator.make_batched_step, calibrate.Problem) takes
  each member's list from its step, which masks the pairs of a particle it excludes: no
  row lists it from that step on, as in one run. Before 2026-12-25 (thirty-seventh
  session) the batch kept the list it had given the step, and the excluded particle
  pushed on its neighbours with its frozen, out-of-band density until the next rebuild."""
  import jax
  from sph2p_jax.numerics import integrator
  i = _fluid_id(scene)
  st = _with_density(scene.state, i, 1.5 * float(scene.physics.rho0_water))
  search = api.make_search(scene)
  one = (st, search.allocate(st.position), health.initial(1.0, st.density.dtype))
  lead = lambda tree: jax.tree.map(lambda x: jnp.asarray(x)[None], tree)
  batch = tuple(lead(c) for c in one)
  step_one = jax.jit(integrator.make_step(scene.physics, search, scene.limits))
  step_batch = jax.jit(integrator.make_batched_step(lead(scene.physics), search,
                                                    scene.limits))
  one, batch = step_one(one), step_batch(batch)
  assert int(one[0].kind[i]) == EXCLUDED and int(batch[0].kind[0, i]) == EXCLUDED
  assert not bool(batch[1].did_buffer_overflow[0])
  idx = np.asarray(batch[1].idx[0])
  assert not np.any(idx == i)                        # padding in every row, its own too
  np.testing.assert_array_equal(idx, np.asarray(one[1].idx))
  for _ in range(4):
    one, batch = step_one(one), step_batch(batch)
  # both healthy (no driver checks these steps; NaN equals NaN to assert_allclose)
  assert int(one[2].cause) == 0 and int(batch[2].cause[0]) == 0
  assert np.isfinite(np.asarray(one[0].density)).all()
  np.testing.assert_allclose(np.asarray(batch[0].density[0]), np.asarray(one[0].density),
                             rtol=1e-6)


def test_a_particle_off_the_domain_is_excluded_where_it_is(scene):
  i = _fluid_id(scene, WATER)          # the air is bounded (walls.confine = "air")
  far = jnp.asarray([scene.hi[0] + 1.0, scene.hi[1] + 1.0], scene.dtype)
  st = scene.state.replace(position=scene.state.position.at[i].set(far))
  half = api.simulate(scene, 0.002, state=st).state
  sol = api.simulate(scene, 0.004, state=half)
  assert int(sol.health.cause) == 0
  assert int(sol.state.kind[i]) == EXCLUDED and np.all(np.asarray(sol.state.velocity[i]) == 0)
  np.testing.assert_array_equal(np.asarray(sol.state.position[i]),
                                np.asarray(half.position[i]))          # frozen there
  np.testing.assert_allclose(np.asarray(sol.state.position[i]), np.asarray(far), atol=1e-3)
  assert health.exclusion_causes(sol.state, [i], scene.limits, scene.physics) == [
      "particle outside the domain"]


def test_more_excluded_than_exclude_max_stops_the_run_naming_them():
  tight = api.build(_cfg(exclude=True, exclude_max=0.005))   # 1 of 96 is over 0.5 %
  i = _fluid_id(tight)
  st = _with_density(tight.state, i, 1.5 * float(tight.physics.rho0_water))
  with pytest.raises(health.SimulationUnstable) as err:
    api.simulate(tight, 0.01, state=st)
  d = err.value.diagnostic
  assert d["cause_bits"] == health.EXCLUDED_MAX and d["step"] == 1
  assert d["particles"] == [i]
  assert any("health.exclude_max = 0.005" in line for line in d["advice"])


def test_a_lone_failure_without_exclude_stops_and_advises_it():
  plain = api.build(_cfg())
  assert not plain.limits.exclude            # the default: a failure stops the run
  i = _fluid_id(plain)
  st = _with_density(plain.state, i, 1.5 * float(plain.physics.rho0_water))
  with pytest.raises(health.SimulationUnstable) as err:
    api.simulate(plain, 0.01, state=st)
  d = err.value.diagnostic
  assert d["cause_bits"] == health.DENSITY and d["particles"] == [i]
  assert d["step"] == 0 and d["advice"][0] == driver.START_ADVICE   # the input's fault
  assert any(line.startswith("1 particle(s) failed alone") and "health.exclude = true" in line
             for line in d["advice"]), d["advice"]
  assert health.advice(health.DENSITY, plain.physics, plain.limits, 40) == []   # not alone
  assert health.advice(health.NONFINITE | health.DENSITY, plain.physics, plain.limits,
                       1) == []                                                # a NaN


def test_a_run_records_its_excluded_particles_and_resumes_only_with_exclude(
    tmp_path, monkeypatch):
  """summary.json lists the excluded (id, cause, phase, the output instant first seen
  at), the snapshots mark them kind 2 and their walls' values do not see them, and a
  resume without health.exclude is refused."""
  raw = config.stored(_cfg(exclude=True, exclude_max=0.05))
  raw["time"]["t_end"] = 0.002
  spec = run_mod.spec_mod.of(raw)
  i = _fluid_id(api.build(spec))
  build = api.build
  runs = {}
  for factor in (1.5, 3.0):          # the scene's particle i excluded at the start
    def with_an_excluded_particle(s, factor=factor):
      sc = build(s)
      st = _with_density(sc.state, i, factor * float(sc.physics.rho0_water))
      return dataclasses.replace(sc, state=st.replace(kind=st.kind.at[i].set(EXCLUDED)))
    monkeypatch.setattr(api, "build", with_an_excluded_particle)
    out = str(tmp_path / f"run{factor}")
    runs[factor] = (out, run_mod.run(spec, out, progress=False))
  monkeypatch.undo()
  out, summary = runs[1.5]
  ex = summary["excluded"]
  assert summary["status"] == "completed" and ex["count"] == 1
  assert ex["particles"] == [{"id": i, "by_t_s": 0.0005, "cause": "density outside its band",
                              "phase": "water"}]
  assert ex["by_cause"] == {"density outside its band": 1} and ex["by_phase"] == {"water": 1}
  assert ex["first_by_t_s"] == 0.0005
  with open(os.path.join(out, "summary.json")) as f:
    assert json.load(f)["excluded"] == ex
  last = [output.read_run(o)["snapshots"][-1] for o, _ in runs.values()]
  assert all(int(snap["kind"][i]) == EXCLUDED for snap in last)
  others = np.arange(len(last[0]["kind"])) != i
  for name in ("position", "density", "pressure"):   # the walls' as their model reads them
    np.testing.assert_array_equal(last[0][name][others], last[1][name][others], err_msg=name)
  assert float(last[0]["density"][i]) != float(last[1]["density"][i])
  # measure DIR (post.py) reads the snapshots with the particle excluded: its P at the
  # snapshots is the run's own probes.csv P there
  got = post.measure(out)
  rows = np.genfromtxt(os.path.join(out, "probes.csv"), delimiter=",", names=True)
  for t, p in zip(got["t"][1:], got["P"][1:]):
    k = int(np.argmin(np.abs(rows["t"] - t)))
    assert abs(rows["t"][k] - t) < 1e-9 and p == pytest.approx(rows["P"][k], rel=1e-5, abs=1e-3)
  with pytest.raises(run_mod.ResumeError, match="health.exclude=true"):
    run_mod.resume(out, ["time.t_end=0.003", "health.exclude=false"], progress=False)
  again = run_mod.resume(out, ["time.t_end=0.003"], progress=False)
  assert again["status"] == "completed" and again["excluded"] == ex   # kept, not found anew
  # a run stopped by exclude_max records the particles excluded since its last instant
  tight = run_mod.spec_mod.of({**raw, "health": {"exclude": True, "exclude_max": 0.005}})

  def with_a_dense_particle(s):
    sc = build(s)
    return dataclasses.replace(
        sc, state=_with_density(sc.state, i, 1.5 * float(sc.physics.rho0_water)))
  monkeypatch.setattr(api, "build", with_a_dense_particle)
  with pytest.raises(health.SimulationUnstable):
    run_mod.run(tight, str(tmp_path / "tight"), progress=False)
  monkeypatch.undo()
  with open(os.path.join(str(tmp_path / "tight"), "summary.json")) as f:
    stopped = json.load(f)
  assert stopped["status"] == "unstable"
  assert stopped["diagnostic"]["cause_bits"] == health.EXCLUDED_MAX
  assert [r["id"] for r in stopped["excluded"]["particles"]] == [i]
  # without health.exclude a run records nothing of the kind
  plain = run_mod.run(run_mod.spec_mod.of({**raw, "health": {}}), str(tmp_path / "plain"),
                      progress=False)
  assert "excluded" not in plain
