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
