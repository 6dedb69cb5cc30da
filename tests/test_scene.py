"""scene.py: the hydrostatic start uses each phase's own equation of state; the
precision (float32 by default, as users run it, and float64)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID

from helpers import tiny_dam_break


@pytest.mark.parametrize("ratio", [None, 2.0])
def test_air_starts_in_balance_with_its_own_stiffness(ratio):
  cfg = {"scene": {"dp": 0.04, "tank": [0.4, 0.8], "air": True,
                   "water": [{"origin": [0.0, 0.0], "size": [0.4, 0.4]}]},
         "physics": {} if ratio is None else {"c_air_ratio": ratio},
         "time": {"t_end": 0.1}}
  sc = api.build(cfg)
  ph, st = sc.physics, sc.state
  x, rho = np.asarray(st.position, float), np.asarray(st.density, float)
  air = (np.asarray(st.kind) == FLUID) & (np.asarray(st.phase) == AIR)
  p = 1.29 * 9.81 * (0.8 - x[air, 1])                    # the air column above
  B_air = float(ph.B_air)
  expect = 1.29 * (p / B_air + 1.0) ** (1 / 1.4)
  np.testing.assert_allclose(rho[air], expect, rtol=1e-6)
  # the softer the air, the more its density departs from rho0 under the same column
  assert (rho[air].max() - 1.29) / 1.29 == pytest.approx(p.max() / (1.4 * B_air), rel=0.01)
  walls = np.asarray(st.kind) == BOUNDARY
  assert np.all(rho[walls] == pytest.approx(1000.0))      # mirror walls hold rho0


def test_air_top_lays_the_air_up_to_its_height_in_balance_under_its_own_column():
  """scene.air_top: air on the lattice below it only (none above, the water as it was),
  the air's column measured from air_top, the water's from its top plus that column."""
  base = {"scene": {"dp": 0.04, "tank": [0.4, 0.8], "air": True,
                    "water": [{"origin": [0.0, 0.0], "size": [0.4, 0.4]}]},
          "physics": {"c_air_ratio": 1.0}, "time": {"t_end": 0.1}}
  full = api.build(base)
  top = api.build({**base, "scene": {**base["scene"], "air_top": 0.6}})
  ph = top.physics
  def phases(sc):
    kind, phase = np.asarray(sc.state.kind), np.asarray(sc.state.phase)
    return (kind == FLUID) & (phase == AIR), (kind == FLUID) & (phase != AIR)
  (air, water), (full_air, full_water) = phases(top), phases(full)
  x = np.asarray(top.state.position, float)
  assert air.sum() == 10 * 5 and full_air.sum() == 10 * 10     # 5 of 10 rows of air
  assert x[air, 1].max() == pytest.approx(0.58) and x[air, 1].min() == pytest.approx(0.42)
  np.testing.assert_array_equal(x[water], np.asarray(full.state.position)[full_water])
  rho = np.asarray(top.state.density, float)
  p_air = 1.29 * 9.81 * (0.6 - x[air, 1])
  np.testing.assert_allclose(rho[air], 1.29 * (p_air / float(ph.B_air) + 1) ** (1 / 1.4),
                             rtol=1e-6)
  p_water = 1000 * 9.81 * (0.4 - x[water, 1]) + 1.29 * 9.81 * 0.2
  np.testing.assert_allclose(rho[water],
                             1000 * (p_water / float(ph.B) + 1) ** (1 / 7), rtol=1e-6)


def test_air_spacing_lays_the_air_on_its_own_coarser_lattice():
  """scene.air_spacing: the water as on the one lattice, the air on a lattice of about
  air_spacing dp (each side of the tank in whole spacings), at least dp from the water,
  half its spacing inside the tank's faces, each particle's mass its own cell's; the
  hydrostatic start as with one lattice; 1.0 is the one lattice itself."""
  from scipy.spatial import cKDTree
  from sph2p_jax.io import config
  from sph2p_jax.physics.state import WATER
  base = {"scene": {"dp": 0.02, "tank": [0.6, 0.4], "air": True,
                    "water": [{"origin": [0.0, 0.0], "size": [0.2, 0.2]}]},
          "time": {"t_end": 0.1}}
  one = api.build(base)
  coarse = api.build({**base, "scene": {**base["scene"], "air_spacing": 1.5}})
  same = api.build({**base, "scene": {**base["scene"], "air_spacing": 1.0}})
  for name in ("position", "mass", "density", "phase", "kind"):
    np.testing.assert_array_equal(np.asarray(getattr(same.state, name)),
                                  np.asarray(getattr(one.state, name)))

  def parts(sc):
    st = sc.state
    kind, phase = np.asarray(st.kind), np.asarray(st.phase)
    return (np.asarray(st.position, float), np.asarray(st.mass, float),
            np.asarray(st.density, float), (kind == FLUID) & (phase == AIR),
            (kind == FLUID) & (phase == WATER), kind == BOUNDARY)
  x, m, rho, air, water, wall = parts(coarse)
  x1, m1, _, air1, water1, wall1 = parts(one)
  # the water and the walls as on the one lattice (the fluid in the lattice's order)
  np.testing.assert_array_equal(x[water], x1[water1])
  np.testing.assert_array_equal(x[wall], x1[wall1])
  assert np.all(np.diff(x[:int((~wall).sum()), 0]) >= 0)
  # 0.6 / 0.03 = 20 and 0.4 / 0.03 -> 13 spacings: the air's lattice 0.03 x 0.4 / 13
  sx, sy = 0.03, 0.4 / 13
  assert air.sum() < air1.sum() / 2 and air1.sum() == 30 * 20 - 10 * 10
  np.testing.assert_allclose(m[air], 1.29 * sx * sy, rtol=1e-6)
  from sph2p_jax.io.scene import air_volume
  assert air_volume(coarse.spec) == pytest.approx(sx * sy) and air_volume(one.spec) == 0.02 ** 2
  np.testing.assert_allclose(m[water], m1[water1])
  assert np.isclose(x[air, 0].min(), sx / 2) and np.isclose(x[air, 1].max(), 0.4 - sy / 2)
  d_water = cKDTree(x[water]).query(x[air])[0]
  assert d_water.min() >= 0.02 * (1 - 1e-6) and d_water.min() < 0.02 + max(sx, sy)
  d_air = cKDTree(x[air]).query(x[air], k=2)[0][:, 1]
  np.testing.assert_allclose(d_air, min(sx, sy), rtol=1e-6)
  # every air cell that does not reach within dp of the water is filled: the air's
  # volume is the tank's less the water's, less at most one air spacing along the
  # water's two faces
  v_air = (m[air] / 1.29).sum()
  gap = 0.4 * 0.6 - 0.2 * 0.2 - v_air
  assert 0 <= gap < (0.2 + 0.2) * max(sx, sy)
  # the hydrostatic start, each particle at its own height
  p_air = 1.29 * 9.81 * (0.4 - x[air, 1])
  np.testing.assert_allclose(rho[air], 1.29 * (p_air / float(coarse.physics.B_air) + 1) ** (1 / 1.4),
                             rtol=1e-6)
  # refused: without air, and with fewer than 1.25 air spacings in h
  for scene, message in (({"air": False, "air_spacing": 1.5}, "needs scene.air = true"),
                         ({"air_spacing": 1.7}, "at most 1.6"),
                         ({"air_spacing": 1.3, "h_factor": 1.5}, "at most 1.2")):
    with pytest.raises(config.ConfigError, match=message):
      config.validate({**base, "scene": {**base["scene"], **scene}})


DAM = tiny_dam_break(0.01, every=0.0025,
                     probes={"pressure": [{"name": "P", "point": [0.0, 0.04]}],
                             "front": [{"name": "front"}]},
                     numerics={"neighbour_method": "all_pairs"})

FLOAT32_RUN = """
import json, sys
import jax
import numpy as np
from sph2p_jax import api
sol = api.simulate(api.build(json.loads(sys.argv[1])))
print(json.dumps({"x64": jax.config.jax_enable_x64, "cause": int(sol.health.cause),
                  "dtypes": sorted({str(x.dtype) for x in jax.tree.leaves(sol.state)}),
                  "step": int(sol.state.step), "times": sol.times.tolist(),
                  "probes": {k: v.tolist() for k, v in sol.probes.items()},
                  "position": np.asarray(sol.state.position).tolist()}))
"""


def test_default_float32_as_users_run_it_matches_float64():
  """The default precision in a fresh interpreter (the suite itself runs with x64 on):
  a tiny two-phase dam break stays healthy in float32, without anything turning x64 on,
  and agrees with the same run in float64 (measured: P within 0.02 Pa, positions 7e-7 m).
  All-pairs search: a cell list's first allocation costs seconds in a new process;
  test_cli.py runs the float32 command line with cell lists."""
  root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
  env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_")}
  env.update(PYTHONPATH=root, JAX_PLATFORMS="cpu")
  proc = subprocess.run([sys.executable, "-c", FLOAT32_RUN, json.dumps(DAM)], cwd=root,
                        env=env, capture_output=True, text=True, timeout=300)
  assert proc.returncode == 0, proc.stderr[-3000:]
  f32 = json.loads(proc.stdout.splitlines()[-1])
  assert f32["x64"] is False and f32["dtypes"] == ["float32", "int32", "int8"]
  assert f32["cause"] == 0 and f32["times"] == [0.0025, 0.005, 0.0075, 0.01]

  ref = api.simulate(api.build({**DAM, "numerics": {**DAM["numerics"], "precision": "float64"}}))
  assert ref.state.density.dtype == np.float64 and int(ref.health.cause) == 0
  assert abs(f32["step"] - int(ref.state.step)) <= 1 and f32["step"] > 100
  p = np.asarray(f32["probes"]["P"])
  np.testing.assert_allclose(p, ref.probes["P"], rtol=1e-3)
  np.testing.assert_allclose(f32["probes"]["front"], ref.probes["front"], atol=1e-4)
  assert np.abs(np.asarray(f32["position"]) - np.asarray(ref.state.position)).max() < 1e-4
  # the left wall 0.04 m above the floor, behind the released column: below rho g 0.16 m
  # and falling as the release wave passes (measured 0.75 rho g 0.16 m at 2.5 ms under the
  # kick-drift, 0.86 under Verlet, with c_coef 20; the wave runs at c0, so a softer water
  # reads more of the rest pressure)
  assert 0.65 * 1000.0 * 9.81 * 0.16 < p[0] < 1000.0 * 9.81 * 0.16 and np.all(np.diff(p) < 0)


def test_a_moving_block_is_wall_particles_after_the_tank_s_walls():
  """scene.moving: the lattice points inside the block become wall particles (no air
  nor water there), listed after the tank's walls, their range in Physics.moving with
  the velocity and the [start, stop) of the motion."""
  gate = {"origin": [0.16, 0.0], "size": [0.08, 0.24], "velocity": [0.0, 0.5],
          "start": 0.01, "duration": 0.1}
  sc = api.build(tiny_dam_break(0.1, scene={"moving": [gate]}))
  plain = api.build(tiny_dam_break(0.1))
  [(first, end, vel, start, stop, amplitude, omega, phase)] = sc.physics.moving
  assert (vel, start, stop) == ((0.0, 0.5), 0.01, pytest.approx(0.11))
  assert (amplitude, omega, phase) == ((), 0.0, 0.0)        # a linear motion
  assert end == sc.state.n and end - first == 2 * 6      # 2 x 6 points of 0.04 m
  kind, pos = np.asarray(sc.state.kind), np.asarray(sc.state.position)
  assert np.all(kind[first:] == BOUNDARY) and np.all(kind[:first][:np.sum(kind == FLUID)] == FLUID)
  assert np.allclose(np.unique(pos[first:, 0]), [0.18, 0.22])
  # the fluid there is gone (air in the tiny tank), the rest as without the block
  fluid = kind == FLUID
  inside = (pos[:, 0] > 0.16) & (pos[:, 0] < 0.24) & (pos[:, 1] < 0.24)
  assert not np.any(fluid & inside)
  assert np.sum(fluid) == np.sum(np.asarray(plain.state.kind) == FLUID) - 12
  assert plain.physics.moving == ()
