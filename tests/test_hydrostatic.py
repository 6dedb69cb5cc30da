"""Tanks at rest: after 0.3-1 s of settling the water holds rho g (H - y) and stays still."""
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.measure import probes
from sph2p_jax.physics.eos import particle_fields
from sph2p_jax.physics.state import AIR, FLUID, WATER

H = 0.3


def _settle(air: bool, dim: int = 2, t_end: float = 1.0, dp: float = 0.02,
            width: float = 0.6, probes_cfg=None, scheme: str = "verlet", **scene):
  tank = [width, 0.4] if dim == 2 else [0.2, 0.2, 0.2]
  depth = H if dim == 2 else 0.15
  size = [tank[0], depth] if dim == 2 else [0.2, 0.2, depth]
  walls = scene.pop("walls", {})
  cfg = {"scene": {"dim": dim, "dp": dp, "tank": tank, "air": air,
                   "water": [{"origin": [0.0] * dim, "size": size}], **scene},
         "time": {"t_end": t_end, "scheme": scheme}, "walls": walls,
         "probes": probes_cfg or {}}
  sc = api.build(cfg)
  sol = api.simulate(sc, t_end, probes={}, every=t_end / 4)
  return sc, sol, depth


def _check(sc, sol, depth, dp):
  s = sol.state
  p = np.asarray(particle_fields(s, sc.physics).pressure)
  x = np.asarray(s.position)
  kind, phase = np.asarray(s.kind), np.asarray(s.phase)
  water = (kind == FLUID) & (phase == WATER)
  air = (kind == FLUID) & (phase == AIR)
  p_ambient = p[air].mean() if air.any() else 0.0
  y = x[:, -1]
  sel = water & (y > 2 * dp) & (y < depth - 3 * dp)
  ref = 1000.0 * 9.81 * (depth - y[sel])
  err = np.abs(p[sel] - p_ambient - ref) / ref
  speed = np.linalg.norm(np.asarray(s.velocity), axis=1)
  lo, hi = np.asarray(sc.limits.lo) + sc.config["scene"]["boundary_layers"] * dp, \
      np.asarray(sc.limits.hi) - sc.config["scene"]["boundary_layers"] * dp
  inside = np.all((x[kind == FLUID] >= lo) & (x[kind == FLUID] <= hi), axis=1)
  return err, speed[water].max() / np.sqrt(9.81 * depth), inside.all()


# (95th percentile, mean) bounds of |p - rho g (H - y)| / (rho g (H - y)) per wall model.
# The mirror wall settled the column 3 % over hydrostatic in the bulk at h = 1.5 dp (DBC
# 1.2-2.3 %: docs/model.md); at h = 2 dp (the default since 2026-12-17) single-phase
# after 1 s: adami 0.9 % / 0.5 %, mirror 0.8 % / 0.4 %, DBC 0.8 % / 0.5 %; two-phase
# adami at dp 0.025: 2.9 % / 1.1 %. A wall sensor reads P within 2 % (test_walls.py).
REST_BOUNDS = {"dbc": (0.03, 0.02), "mirror": (0.04, 0.035), "adami": (0.035, 0.02)}


@pytest.mark.parametrize("model", ["dbc", "adami"])
def test_single_phase_tank_at_rest(model):
  sc, sol, depth = _settle(air=False, walls={"model": model})
  err, vmax, inside = _check(sc, sol, depth, 0.02)
  p95, mean = REST_BOUNDS[model]
  assert np.percentile(err, 95) < p95 and err.mean() < mean
  assert vmax < 0.02
  assert inside


# two-phase DBC and mirror at rest: tests/test_walls.py (the sensor reading), to keep the
# suite short; dp 0.025 and a tank 0.3 m wide for the same reason (whole spacings).
# Measured (adami, 95th percentile / mean): 0.6 m wide after 1 s 2.9 % / 1.1 %, after
# 0.7 s 2.4 % / 0.9 %; 0.3 m wide after 1 s 2.5 % / 0.8 %, after 0.7 s 2.5 % / 0.6 %
# (0.5 s: still 4.4 %). Mirror walls with h = 2 dp and alpha 0.02 do not settle here
# (95th percentile 39 % after 1 s). Those with the paper's equal-B air; with real air
# (the default since 2026-12-17, fifth session) 0.3 m wide after 0.7 s: 2.3 % / 0.6 %,
# largest speed 0.007 sqrt(gH), 23,237 steps. The kick-drift scheme at its cfl 0.4 (2026-12-24,
# thirty-first session): 2.5 % / 0.6 %, largest speed 0.007 sqrt(gH), 11,622 steps.
@pytest.mark.parametrize("model,scheme", [("adami", "verlet"), ("adami", "kick_drift")])
def test_two_phase_tank_at_rest(model, scheme):
  sc, sol, depth = _settle(air=True, dp=0.025, width=0.3, t_end=0.7,
                           walls={"model": model}, scheme=scheme)
  err, vmax, inside = _check(sc, sol, depth, 0.025)
  p95, mean = REST_BOUNDS[model]
  assert np.percentile(err, 95) < p95 and err.mean() < mean
  assert vmax < 0.02
  assert inside


def test_a_coarser_air_holds_the_water_at_rest():
  """scene.air_spacing 1.5 (the air on its own lattice, about 1.5 dp apart: 16 air
  particles in two rows here where the one lattice has 48 in four) under the defaults' scheme: the water settles to
  the same bounds as under the one lattice's air, and the air stays still."""
  sc, sol, depth = _settle(air=True, dp=0.025, width=0.3, t_end=0.7,
                           walls={"model": "adami"}, scheme="kick_drift", air_spacing=1.5)
  air = (np.asarray(sc.state.kind) == FLUID) & (np.asarray(sc.state.phase) == AIR)
  assert air.sum() == 16
  err, vmax, inside = _check(sc, sol, depth, 0.025)
  p95, mean = REST_BOUNDS["adami"]
  assert np.percentile(err, 95) < p95 and err.mean() < mean
  assert vmax < 0.02
  assert inside
  v_air = np.linalg.norm(np.asarray(sol.state.velocity)[air], axis=1)
  assert v_air.max() < 0.05 * np.sqrt(9.81 * depth)


# The 3-D code path (kernel normalisation, walls, cell list in 3-D) at h = 1.5 dp with 3
# wall layers: 2,616 particles, 2.4x fewer pairs a particle than at the default 2 dp with
# 4 layers (3,968 particles; 2.5x the time: 32 against 13 s alone). Measured 2026-12-18
# after 0.3 s: h = 1.5 dp mean error 1.2 %, 95th percentile 1.7 %, largest speed 0.006
# sqrt(gH); h = 2 dp 2.4 % / 3.8 % / 0.019. The default h in 3-D: test_kernel.py (the
# normalisation) and the 2-D tanks above (the same dim-generic code).
def test_three_d_box_at_rest():
  # the force probe in 3-D through the scene: a side wall's rectangle (x = 0.2 m, the
  # whole height, to the lid), the floor
  forces = {"force": [{"name": "side", "start": [0.2, 0.0, 0.0], "end": [0.2, 0.2, 0.2]},
                      {"name": "floor", "start": [0.0, 0.0, 0.0], "end": [0.2, 0.2, 0.0]}]}
  sc, sol, depth = _settle(air=False, dim=3, t_end=0.3, dp=0.025, h_factor=1.5,
                           boundary_layers=3, probes_cfg=forces)
  assert sc.state.dim == 3 and sc.state.n == 2616
  err, vmax, inside = _check(sc, sol, depth, 0.025)
  assert vmax < 0.012
  assert inside
  assert err.mean() < 0.025 and np.percentile(err, 95) < 0.035
  # the forces at rest (measured 2026-12-24: +2.0 % and +0.8 %, as the pressures' own
  # 2.5 % mean error here)
  fns = probes.from_config(sc.config, sc.physics)
  rho_g = 1000.0 * 9.81
  assert float(fns["side"](sol.state)) == pytest.approx(rho_g * depth ** 2 / 2 * 0.2, rel=0.03)
  assert float(fns["floor"](sol.state)) == pytest.approx(rho_g * depth * 0.2 * 0.2, rel=0.03)


def test_paper_h_factor_biases_pressure_by_lattice_normalisation():
  """With h = 1.25 dp (the printed value) the discrete gradient of a square lattice sums
  to 0.9665 instead of 1 (docs/model.md), so the column settles ~3.5% over hydrostatic
  (measured with DBC walls, which the departure was established with)."""
  sc, sol, depth = _settle(air=False, t_end=0.3, h_factor=1.25, walls={"model": "dbc"})
  err, _, _ = _check(sc, sol, depth, 0.02)
  s = sol.state
  p = np.asarray(particle_fields(s, sc.physics).pressure)
  y = np.asarray(s.position[:, 1])
  sel = (np.asarray(s.kind) == FLUID) & (y > 0.04) & (y < depth - 0.06)
  ratio = np.mean(p[sel] / (1000 * 9.81 * (depth - y[sel])))
  assert 1.01 < ratio < 1.08


def test_an_air_with_a_free_surface_stays_put_over_water_at_rest():
  """scene.air_top with the soft air (c_air = c_water, configs/fragments/soft_air.toml's
  physics): 0.3 m of water under two layers of air (to 0.36 m), the lid 0.04 m above
  it, dp 0.025, 0.7 s. Measured 2026-12-20: the water's pressure as under a full tank
  of air (95th percentile 1.32 % against 1.32 %, mean 0.95 % against 0.97 %), the
  air's surface 0.3375 -> 0.3383 m, no air particle moved more than 8.9 mm, the
  largest air speed 0.010 m/s. Stiffer air is refused with air_top
  (config._check_air_top, which quotes what it did here)."""
  cfg = {"scene": {"dp": 0.025, "tank": [0.3, 0.4], "air": True, "air_top": 0.36,
                   "water": [{"origin": [0.0, 0.0], "size": [0.3, H]}]},
         "time": {"t_end": 0.7}, "walls": {"model": "adami", "confine": "air"},
         "physics": {"c_air_ratio": 1.0, "pressure_form": "impedance", "shifting": "air"},
         "probes": {"pressure": [{"name": "P", "point": [0.3, 0.1]}]}}
  sc = api.build(cfg)
  sol = api.simulate(sc, 0.7, every=0.175)
  # the wall sensor 0.1 m up reads gauge pressure against the air's free surface:
  # rho g (0.3 - 0.1) m of water and 0.06 m of air (measured 1,979 Pa at 0.7 s)
  assert float(sol.probes["P"][-1]) == pytest.approx(1000 * 9.81 * 0.2 + 1.29 * 9.81 * 0.06,
                                                      rel=0.02)
  err, vmax, inside = _check(sc, sol, H, 0.025)
  assert np.percentile(err, 95) < 0.02 and err.mean() < 0.012
  assert vmax < 0.01 and inside
  kind, phase = np.asarray(sc.state.kind), np.asarray(sc.state.phase)
  air = (kind == FLUID) & (phase == AIR)
  x0, x = np.asarray(sc.state.position), np.asarray(sol.state.position)
  assert air.sum() == 24
  assert np.abs(x - x0)[air].max() < 0.015                     # measured 8.9 mm
  assert x[air, 1].max() < 0.345                               # the surface: 0.3375 m
  assert np.linalg.norm(np.asarray(sol.state.velocity), axis=1)[air].max() < 0.03
