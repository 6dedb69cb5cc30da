"""scene.py: the hydrostatic start uses each phase's own equation of state."""
import numpy as np
import pytest

from sph2p_jax import api
from sph2p_jax.state import AIR, BOUNDARY, FLUID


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
