"""The jax pin: 0.10.2 miscompiles on CPU (jax issue 39103), so it must not be installed,
and the compiled pair loop must give the numbers a plain NumPy evaluation gives."""
import importlib.metadata

import jax
import jax.numpy as jnp
import numpy as np


def _version(name):
  return tuple(int(x) for x in importlib.metadata.version(name).split(".")[:3])


def test_installed_jax_is_in_the_pinned_range():
  for pkg in ("jax", "jaxlib"):
    v = _version(pkg)
    assert v != (0, 10, 2), f"{pkg} 0.10.2 miscompiles on CPU"
    assert (0, 6, 0) <= v < (0, 10, 2)


def test_jitted_scatter_gather_scan_matches_numpy():
  """The operations the solver is made of (gather, segment_sum, scan), jitted on CPU,
  against NumPy: a miscompiled build gets these numbers wrong."""
  rng = np.random.default_rng(0)
  n, p = 500, 4000
  x = rng.normal(size=(n, 2))
  a = rng.integers(0, n, p)
  b = rng.integers(0, n, p)

  def step(carry, _):
    d = carry[a] - carry[b]
    f = d * jnp.exp(-jnp.sum(d * d, axis=1, keepdims=True))
    acc = jax.ops.segment_sum(f, a, num_segments=n) - jax.ops.segment_sum(f, b, num_segments=n)
    return carry + 1e-3 * acc, jnp.sum(acc**2)

  out, trace = jax.jit(lambda c: jax.lax.scan(step, c, None, length=20))(jnp.asarray(x))
  ref = x.copy()
  ref_trace = []
  for _ in range(20):
    d = ref[a] - ref[b]
    f = d * np.exp(-np.sum(d * d, axis=1, keepdims=True))
    acc = np.zeros_like(ref)
    np.add.at(acc, a, f)
    np.add.at(acc, b, -f)
    ref_trace.append(np.sum(acc**2))
    ref = ref + 1e-3 * acc
  np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-10, atol=1e-12)
  np.testing.assert_allclose(np.asarray(trace), ref_trace, rtol=1e-10)
