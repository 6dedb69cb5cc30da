"""mixing.py: the entrapped air (its particles and area) on a built configuration with a
known pocket."""
import numpy as np
import pytest

from sph2p_jax.measure.mixing import entrapped_air_area
from sph2p_jax.physics.state import AIR, BOUNDARY, FLUID, WATER


def _box(dp=0.02, pocket=True, spray=False):
  """Water 0.4 m x 0.4 m with a 0.12 m x 0.12 m air pocket at (0.14-0.26, 0.14-0.26), air
  above up to 0.6 m, a wall row below; optionally one spray drop at 0.55 m."""
  xs = (np.arange(0, 0.4, dp) + dp / 2)
  ys = (np.arange(0, 0.6, dp) + dp / 2)
  X, Y = np.meshgrid(xs, ys, indexing="ij")
  pos = np.stack([X.ravel(), Y.ravel()], -1)
  in_pocket = (np.abs(pos[:, 0] - 0.2) < 0.06) & (np.abs(pos[:, 1] - 0.2) < 0.06)  # 6 x 6
  water = (pos[:, 1] < 0.4) & ~(in_pocket & pocket)
  phase = np.where(water, WATER, AIR)
  kind = np.full(len(pos), FLUID)
  if spray:
    k = np.argmin(np.sum((pos - [0.3, 0.55]) ** 2, axis=1))
    phase[k] = WATER
  wall = np.stack([xs, np.full_like(xs, -dp / 2)], -1)
  pos = np.concatenate([pos, wall])
  phase = np.concatenate([phase, np.full(len(xs), WATER)])
  kind = np.concatenate([kind, np.full(len(xs), BOUNDARY)])
  return pos, phase, kind, dp


def test_pocket_area_is_counted_and_free_air_is_not():
  assert entrapped_air_area(*_box()) == pytest.approx(0.12 * 0.12, rel=1e-9)
  assert entrapped_air_area(*_box(pocket=False)) == 0.0


def test_a_coarser_air_lattice_counts_each_pocket_particle_as_its_cell():
  """scene.air_spacing: the pocket's air on a lattice of 0.03 m (its 4 x 4 particles at
  0.155-0.245 m) in water on 0.02 m: the area is the particles' cells, 16 x 0.03^2, as
  io.scene.air_volume gives a run's cell."""
  pos, phase, kind, dp = _box(pocket=False)
  out = (np.abs(pos[:, 0] - 0.2) < 0.06) & (np.abs(pos[:, 1] - 0.2) < 0.06) & (kind == FLUID)
  g = 0.155 + 0.03 * np.arange(4)
  air = np.stack(np.meshgrid(g, g, indexing="ij"), -1).reshape(-1, 2)
  pos = np.concatenate([pos[~out], air])
  phase = np.concatenate([phase[~out], np.full(16, AIR)])
  kind = np.concatenate([kind[~out], np.full(16, FLUID)])
  assert entrapped_air_area(pos, phase, kind, dp, volume=0.03 ** 2) == pytest.approx(
      16 * 0.03 ** 2, rel=1e-9)
  assert entrapped_air_area(pos, phase, kind, dp) == pytest.approx(16 * dp ** 2, rel=1e-9)


def test_spray_above_free_air_does_not_make_it_entrapped():
  assert entrapped_air_area(*_box(pocket=False, spray=True)) == 0.0
  assert entrapped_air_area(*_box(spray=True)) == pytest.approx(0.12 * 0.12, rel=1e-9)


def test_entrapped_air_marks_the_pocket_particles_themselves():
  from sph2p_jax.measure.mixing import entrapped_air
  pos, phase, kind, dp = _box()
  inside = entrapped_air(pos, phase, kind, dp)
  pocket = (np.abs(pos[:, 0] - 0.2) < 0.06) & (np.abs(pos[:, 1] - 0.2) < 0.06) & (kind == FLUID)
  np.testing.assert_array_equal(inside, pocket)       # the 36 pocket particles, no other
  assert inside.sum() == 36


def test_interface_gap_of_the_lattice_and_of_an_air_lifted_off_it():
  """On the lattice the phases are dp apart (the surface's 20 pairs and the pocket's:
  every pair 1.0 dp); the air above the surface lifted by dp / 2 stands 1.5 dp off the
  surface's water (its 20 pairs); no air, no interface."""
  from sph2p_jax.measure.mixing import interface_gap
  pos, phase, kind, dp = _box()
  gap = interface_gap(pos, phase, kind, dp)
  assert (gap.median, gap.p10, gap.p90) == pytest.approx((1.0, 1.0, 1.0), abs=1e-9)
  assert gap.count >= 20 + 4 * 6 - 4                  # the surface and the pocket's sides
  pos, phase, kind, dp = _box(pocket=False)
  lifted = pos.copy()
  lifted[(kind == FLUID) & (phase == AIR), 1] += dp / 2
  gap = interface_gap(lifted, phase, kind, dp)
  assert gap.count == 20
  assert (gap.median, gap.p10, gap.p90) == pytest.approx((1.5, 1.5, 1.5), abs=1e-9)
  none = interface_gap(pos, np.full(len(pos), WATER), kind, dp)
  assert none.count == 0 and np.isnan(none.median)


def test_the_enclosed_void_is_read_from_the_water_alone():
  """mixing.enclosed_void_area: the pocket as the water encloses it, the same whether air
  fills it (two-phase) or nothing does (single-phase: the air particles dropped); the
  free surface, the gap under a spray drop, and a pocket open to the air above enclose
  nothing."""
  from sph2p_jax.measure.mixing import enclosed_void, enclosed_void_area
  pos, phase, kind, dp = _box()
  area, top = 0.12 * 0.12, 0.6
  assert enclosed_void_area(pos, phase, kind, dp, top=top) == pytest.approx(area, rel=1e-9)
  water_only = (phase == WATER) | (kind != FLUID)
  dry = (pos[water_only], phase[water_only], kind[water_only], dp)
  assert enclosed_void_area(*dry, top=top) == pytest.approx(area, rel=1e-9)
  pts = enclosed_void(*dry, top=top)
  assert np.all(np.abs(pts - 0.2) < 0.06)                  # inside the pocket, no other
  assert enclosed_void_area(*_box(pocket=False), top=top) == 0.0
  assert enclosed_void_area(*_box(pocket=False, spray=True), top=top) == 0.0
  assert enclosed_void_area(*_box(spray=True), top=top) == pytest.approx(area, rel=1e-9)
  # the pocket opened to the air by a channel 2 dp wide through the water above it
  chan = (np.abs(pos[:, 0] - 0.2) < 0.02) & (pos[:, 1] > 0.2) & (kind == FLUID)
  opened = np.where(chan, AIR, phase)
  assert enclosed_void_area(pos, opened, kind, dp, top=top) == 0.0
  # one particle missing inside the water is a gap, not a pocket (fewer than 2^d points)
  k = np.argmin(np.sum((pos - [0.31, 0.11]) ** 2, axis=1))
  holed = np.ones(len(pos), bool)
  holed[k] = False
  assert enclosed_void_area(pos[holed], phase[holed], kind[holed], dp, top=top) == \
      pytest.approx(area, rel=1e-9)
  # jittered water (a quarter of dp) is not read as void; the pocket still is
  rng = np.random.default_rng(0)
  jit = pos + rng.uniform(-0.125, 0.125, pos.shape) * dp * (kind == FLUID)[:, None]
  assert enclosed_void_area(jit, *_box(pocket=False)[1:], top=top) == 0.0
  assert enclosed_void_area(jit, phase, kind, dp, top=top) == pytest.approx(area, rel=0.35)
