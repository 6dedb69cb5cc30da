"""Small scenes shared by the tests."""
import jax.numpy as jnp
import numpy as np

from sph2p_jax.params import make_physics
from sph2p_jax.state import AIR, BOUNDARY, FLUID, WATER, make_state


def random_cloud(n=120, dim=2, seed=0, two_phase=True, boundary=True, dtype=jnp.float64,
                 dp=0.02, speed=0.5):
  """A jittered lattice of mixed particles with random velocities and densities."""
  rng = np.random.default_rng(seed)
  side = int(np.ceil(n ** (1 / dim)))
  grid = np.stack(np.meshgrid(*[np.arange(side)] * dim, indexing="ij"), -1).reshape(-1, dim)[:n]
  x = (grid + 0.5) * dp + rng.uniform(-0.25, 0.25, size=(n, dim)) * dp
  phase = np.where(x[:, -1] > side * dp / 2, AIR, WATER) if two_phase else np.full(n, WATER)
  kind = np.where(x[:, 0] < 1.2 * dp, BOUNDARY, FLUID) if boundary else np.full(n, FLUID)
  phase = np.where(kind == BOUNDARY, WATER, phase)
  rho0 = np.where(phase == AIR, 1.29, 1000.0)
  rho = rho0 * (1 + rng.uniform(-0.01, 0.01, n))
  v = rng.normal(size=(n, dim)) * speed * (kind == FLUID)[:, None]
  m = rho0 * dp**dim
  return make_state(x, v, rho, m, phase, kind, dtype)


def physics_for(state, dp=0.02, **kw):
  dim = state.dim
  g = [0.0] * (dim - 1) + [-9.81]
  kw.setdefault("two_phase", bool(np.any(np.asarray(state.phase) == AIR)))
  kw.setdefault("u_max", 2.0)
  return make_physics(dim=dim, dp=dp, gravity=kw.pop("gravity", g), water_depth=0.3,
                      h_factor=kw.pop("h_factor", 1.5), dtype=state.density.dtype, **kw)
