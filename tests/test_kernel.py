import jax
import jax.numpy as jnp
import numpy as np
import pytest

from sph2p_jax.physics import kernel


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_integral_is_one(dim):
  h = 1.0
  dx = 0.05 if dim < 3 else 0.1
  ax = np.arange(-2.0, 2.0 + 1e-9, dx)
  grid = np.stack(np.meshgrid(*([ax] * dim), indexing="ij"), -1).reshape(-1, dim)
  r = np.linalg.norm(grid, axis=1)
  total = float(np.sum(kernel.value(jnp.asarray(r), h, dim)) * dx**dim)
  assert abs(total - 1.0) < 1e-3


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_gradient_matches_autodiff(dim):
  h = 0.7
  rng = np.random.default_rng(dim)
  x = jnp.asarray(rng.uniform(-1.3, 1.3, size=(50, dim)))
  w = lambda v: kernel.value(jnp.sqrt(jnp.sum(v * v)), h, dim)
  auto = jax.vmap(jax.grad(w))(x)
  ours = kernel.gradient_factor(jnp.sum(x * x, axis=1), h, dim)[:, None] * x
  np.testing.assert_allclose(ours, auto, rtol=1e-10, atol=1e-12)


@pytest.mark.parametrize("dim", [1, 2, 3])
def test_compact_support(dim):
  h = 0.5
  r = jnp.asarray([2 * h, 2 * h + 1e-6, 3 * h, 10 * h])
  assert np.all(np.asarray(kernel.value(r, h, dim)) == 0.0)
  assert np.all(np.asarray(kernel.gradient_factor(r**2, h, dim)) == 0.0)
  assert float(kernel.value(jnp.asarray(0.0), h, dim)) == pytest.approx(
      kernel.normalisation(dim, h))


def test_gradient_finite_at_origin():
  assert np.isfinite(float(kernel.gradient_factor(jnp.asarray(0.0), 0.1, 2)))


def test_bad_dimension():
  with pytest.raises(ValueError, match="dimension"):
    kernel.normalisation(4, 1.0)
